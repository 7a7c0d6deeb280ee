// Covered surfaces: the part of a face that another face, facing the same
// way, covers from a small distance in front (a painting on a wall, a rug on
// a floor, a poster, a skirting board, a decal) is cut out of its root
// patches. It receives and re-emits nothing, and is no source: left in, a
// coplanar cover's rays start in front of both and it was lit as if bare.
#pragma once

#include <memory>
#include <vector>

#include "hirad/regions.h"
#include "hirad/scene.h"
#include "patches.h"

namespace hirad {

// How far in front of a face another face may lie and still cover it, as a
// fraction of the scene's bounding-box diagonal: 5 mm in a room of 5 m
// (diagonal 8 m: 8 mm), 1 mm in the Cornell box. A poster, a rug or a decal
// lies within it; light that reaches the face behind a thicker cover comes in
// at grazing angles through the gap, and the solve's shadow rays see it.
constexpr double kCoverGapFraction = 2e-3;

// Two faces may cover each other when their normals are within this cosine
// (about 2.6 degrees): nearly coplanar.
constexpr double kCoverCosine = 0.999;

// Per face, the outlines (world points, the covering face's corners projected
// onto this face's plane) of the faces that cover part of it; empty for most.
// A face covers another when it faces the same way (kCoverCosine), every
// corner lies in front of the other's plane by at most kCoverGapFraction of
// the scene's diagonal, and they overlap by more than the solve's default
// smallest element (SolverSettings::minAreaFraction of all faces' area) or
// 1/1000 of the covered face. Of faces in
// one plane (within 1e-6 of the diagonal) the face of the smaller mesh covers
// the other (a decal on a wall, a rug on a floor); faces of one mesh, or of
// meshes of equal area (a mesh added twice), do not cover each other there.
// Candidate pairs come from a uniform grid over the faces' bounds.
std::vector<std::vector<std::vector<Vec3>>> findCovers(const Scene& scene);

// Face f's root patches (facePatches) with the parts that `covers` (outlines
// on its plane) cover cut away: the uncovered convex pieces are appended to
// `out` (a quad or a triangle each, larger pieces fan-triangulated), the
// covered ones to `covered` (the same shapes: they still block rays). Returns
// false when the face has zero area.
bool uncoveredFacePatches(const Scene& scene, int f, const std::vector<std::vector<Vec3>>& covers,
                          std::vector<RootPatch>& out, std::vector<RootPatch>& covered);

// Regions (polygon regions on face f's plane) for the covers of one face: to
// tell whether a point of the face is covered.
std::vector<std::shared_ptr<const Region>> coverRegions(
    const Scene& scene, int f, const std::vector<std::vector<Vec3>>& covers);

}  // namespace hirad
