// Input faces -> root patches (the roots of the HR quadtrees).
//
// The rule (documented in README, "Scene"):
//   * A face whose area is below 1e-12 of its longest edge squared is skipped
//     (counted in SolverStats::skippedFaces).
//   * A triangle is one triangular root patch.
//   * A quad that is planar (every corner within 1e-4 of the diagonal length of
//     the Newell plane) and strictly convex is one quad root patch.
//   * Any other quad (non-planar, like the Cornell red wall, or concave) is two
//     triangles, cut along the diagonal that keeps both inside the face
//     (the shorter one when both do).
//   * An n-gon (n >= 5) is ear-clipped in its Newell plane into n - 2 triangles.
// Triangles of zero area produced by the split are dropped.
#pragma once

#include <vector>

#include "hirad/scene.h"

namespace hirad {

struct RootPatch {
    int face = 0;
    int numCorners = 3;  // 3 or 4
    Vec3 corners[4];     // counter-clockwise around `normal`
};

// Appends the root patches of face `f` to `out`. Returns false when the face
// has zero area and makes no patch.
bool facePatches(const Scene& scene, int f, std::vector<RootPatch>& out);

// Newell normal (length = twice the area for a planar polygon).
Vec3 newellNormal(const Vec3* corners, int n);

// Splits a convex polygon by the line through a, b (in the plane with normal
// n) into the parts left and right of it.
void splitConvex(const std::vector<Vec3>& poly, const Vec3& a, const Vec3& b, const Vec3& n,
                 std::vector<Vec3>& left, std::vector<Vec3>& right);

// Area of a planar polygon (0 below 3 corners).
double polygonArea(const std::vector<Vec3>& p);

}  // namespace hirad
