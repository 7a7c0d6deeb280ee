#include "covered.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <utility>

#include "hirad/settings.h"

namespace hirad {

namespace {

// What the cover search needs of a face.
struct FaceFrame {
    std::vector<Vec3> corners;
    Vec3 normal = Vec3::Zero();  // unit; zero for a face of no area
    Vec3 centroid = Vec3::Zero();
    double area = 0;
    Vec3 lo, hi;  // bounds
};

FaceFrame faceFrame(const Scene& scene, int f) {
    FaceFrame fr;
    const int n = scene.faceSize(f);
    for (int k = 0; k < n; ++k) fr.corners.push_back(scene.vertex(scene.faceVertex(f, k)));
    const Vec3 nn = newellNormal(fr.corners.data(), n);
    fr.area = 0.5 * nn.norm();
    if (fr.area > 0) fr.normal = nn.normalized();
    fr.lo = fr.hi = fr.corners[0];
    for (const Vec3& p : fr.corners) {
        fr.centroid += p / n;
        fr.lo = fr.lo.cwiseMin(p);
        fr.hi = fr.hi.cwiseMax(p);
    }
    return fr;
}

// Heights of a's corners over b's plane: min and max.
std::pair<double, double> heightsOver(const FaceFrame& a, const FaceFrame& b) {
    double lo = std::numeric_limits<double>::infinity(), hi = -lo;
    for (const Vec3& p : a.corners) {
        const double h = (p - b.centroid).dot(b.normal);
        lo = std::min(lo, h);
        hi = std::max(hi, h);
    }
    return {lo, hi};
}

// a's corners projected onto b's plane.
std::vector<Vec3> projectOnto(const FaceFrame& a, const FaceFrame& b) {
    std::vector<Vec3> out;
    for (const Vec3& p : a.corners) out.push_back(p - (p - b.centroid).dot(b.normal) * b.normal);
    return out;
}

// The area of face b that outline (on b's plane) covers; 0 when the outline
// is degenerate.
double coveredArea(const Scene& scene, int b, const FaceFrame& fb,
                   const std::vector<Vec3>& outline) {
    std::unique_ptr<Region> region;
    try {
        region = makePolygonRegion(outline, fb.centroid, fb.normal);
    } catch (const InvalidInput&) {
        return 0.0;  // no area, or a self-intersecting outline: covers nothing
    }
    std::vector<RootPatch> patches;
    facePatches(scene, b, patches);
    double area = 0;
    for (const RootPatch& r : patches) {
        area += region->coverage(r.corners, r.numCorners) *
                polygonArea(std::vector<Vec3>(r.corners, r.corners + r.numCorners));
    }
    return area;
}

// Whether `front` covers `back` (see findCovers); the outline if so.
// meshArea: per mesh, the area of its faces.
bool covers(const Scene& scene, const std::vector<double>& meshArea, int front, const FaceFrame& ff,
            int back, const FaceFrame& fb, double gap, double coplanar, double minCover,
            std::vector<Vec3>& outline) {
    if (ff.normal.dot(fb.normal) < kCoverCosine) return false;
    const auto [lo, hi] = heightsOver(ff, fb);
    if (lo < -coplanar || hi > gap) return false;
    const auto [backLo, backHi] = heightsOver(fb, ff);
    if (hi <= coplanar && backLo >= -coplanar && backHi <= coplanar) {
        // In one plane: the smaller mesh covers the larger (a rug of large
        // quads over a floor of small ones is still the rug); faces of one
        // mesh, or of meshes of one area (a mesh added twice), none.
        const double a = meshArea[scene.meshOfFace(front)], b = meshArea[scene.meshOfFace(back)];
        if (!(a < b * (1 - 1e-9))) return false;
    }
    outline = projectOnto(ff, fb);
    const double area = coveredArea(scene, back, fb, outline);
    return area > std::min(minCover, 1e-3 * fb.area) && area > 1e-9 * fb.area;
}

}  // namespace

std::vector<std::vector<std::vector<Vec3>>> findCovers(const Scene& scene) {
    const int nf = scene.numFaces();
    std::vector<std::vector<std::vector<Vec3>>> out(nf);
    if (nf < 2) return out;
    const double diag = (scene.boundsMax() - scene.boundsMin()).norm();
    if (!(diag > 0)) return out;
    const double gap = kCoverGapFraction * diag, coplanar = 1e-6 * diag;
    std::vector<FaceFrame> frames(nf);
    std::vector<double> extents, meshArea(scene.numMeshes(), 0.0);
    for (int f = 0; f < nf; ++f) {
        frames[f] = faceFrame(scene, f);
        meshArea[scene.meshOfFace(f)] += frames[f].area;
        if (frames[f].area > 0) extents.push_back((frames[f].hi - frames[f].lo).maxCoeff());
    }
    if (extents.empty()) return out;
    // Covers of less than the solve's smallest element (its default) are
    // left where they overlap a small part of the face: they change nothing
    // the solve could resolve, and their cut would leave slivers around them.
    double totalArea = 0;
    for (const FaceFrame& fr : frames) totalArea += fr.area;
    const double minCover = SolverSettings::minAreaFraction() * totalArea;
    // Cells of twice the median face's extent, and of the gap (at least 1/256
    // of the diagonal): a face's bounds, grown by half the gap, meet at most
    // 2 a side, and a large face at most 256.
    std::nth_element(extents.begin(), extents.begin() + extents.size() / 2, extents.end());
    const double cell = std::max({2 * extents[extents.size() / 2], 2 * gap, diag / 256});
    const Vec3 origin = scene.boundsMin() - Vec3::Constant(gap);
    using Cell = std::array<std::int64_t, 3>;
    auto cellOf = [&](const Vec3& p) {
        return Cell{std::int64_t(std::floor((p.x() - origin.x()) / cell)),
                    std::int64_t(std::floor((p.y() - origin.y()) / cell)),
                    std::int64_t(std::floor((p.z() - origin.z()) / cell))};
    };
    // 21 bits a coordinate: the scene spans at most 256 + 2 cells a side.
    auto key = [](const Cell& c) {
        return std::uint64_t(c[0]) << 42 | std::uint64_t(c[1]) << 21 | std::uint64_t(c[2]);
    };
    // (cell, face) for every cell that a face's bounds, grown by half the
    // gap, meet: two faces at most the gap apart share one.
    std::vector<std::pair<std::uint64_t, int>> entries;
    std::vector<Cell> faceLo(nf), faceHi(nf);
    const Vec3 half = Vec3::Constant(0.5 * gap);
    for (int f = 0; f < nf; ++f) {
        if (!(frames[f].area > 0)) continue;
        faceLo[f] = cellOf(frames[f].lo - half);
        faceHi[f] = cellOf(frames[f].hi + half);
        for (std::int64_t x = faceLo[f][0]; x <= faceHi[f][0]; ++x) {
            for (std::int64_t y = faceLo[f][1]; y <= faceHi[f][1]; ++y) {
                for (std::int64_t z = faceLo[f][2]; z <= faceHi[f][2]; ++z) {
                    entries.push_back({key(Cell{x, y, z}), f});
                }
            }
        }
    }
    std::sort(entries.begin(), entries.end());
    std::vector<Vec3> outline;
    for (size_t begin = 0; begin < entries.size();) {
        size_t end = begin;
        while (end < entries.size() && entries[end].first == entries[begin].first) ++end;
        const std::uint64_t here = entries[begin].first;
        for (size_t i = begin; i < end; ++i) {
            for (size_t j = i + 1; j < end; ++j) {
                const int a = entries[i].second, b = entries[j].second;
                // Each pair once: in the first cell both meet.
                const Cell meet{std::max(faceLo[a][0], faceLo[b][0]),
                                std::max(faceLo[a][1], faceLo[b][1]),
                                std::max(faceLo[a][2], faceLo[b][2])};
                if (key(meet) != here) continue;
                if (covers(scene, meshArea, a, frames[a], b, frames[b], gap, coplanar, minCover,
                           outline)) {
                    out[b].push_back(outline);
                } else if (covers(scene, meshArea, b, frames[b], a, frames[a], gap, coplanar,
                                  minCover, outline)) {
                    out[a].push_back(outline);
                }
            }
        }
        begin = end;
    }
    return out;
}

bool uncoveredFacePatches(const Scene& scene, int f, const std::vector<std::vector<Vec3>>& covers,
                          std::vector<RootPatch>& out, std::vector<RootPatch>& covered) {
    std::vector<RootPatch> roots;
    if (!facePatches(scene, f, roots)) return false;
    // A convex piece as root patches: its corners where the outline turns
    // (the cuts leave points on straight edges), one patch for 3 or 4 of
    // them, else a fan of triangles.
    auto emit = [&](const std::vector<Vec3>& all, std::vector<RootPatch>& to) {
        std::vector<Vec3> piece;
        const size_t m = all.size();
        for (size_t k = 0; k < m; ++k) {
            const Vec3 e0 = all[k] - all[(k + m - 1) % m], e1 = all[(k + 1) % m] - all[k];
            if (e0.cross(e1).norm() > 1e-9 * e0.norm() * e1.norm()) piece.push_back(all[k]);
        }
        if (piece.size() < 3) return;
        if (piece.size() <= 4) {
            RootPatch r;
            r.face = f;
            r.numCorners = static_cast<int>(piece.size());
            for (size_t k = 0; k < piece.size(); ++k) r.corners[k] = piece[k];
            to.push_back(r);
            return;
        }
        for (size_t k = 1; k + 1 < piece.size(); ++k) {
            RootPatch t;
            t.face = f;
            t.corners[0] = piece[0];
            t.corners[1] = piece[k];
            t.corners[2] = piece[k + 1];
            to.push_back(t);
        }
    };
    for (const RootPatch& root : roots) {
        const Vec3 n = newellNormal(root.corners, root.numCorners).normalized();
        const double minPiece =
            1e-9 * polygonArea(std::vector<Vec3>(root.corners, root.corners + root.numCorners));
        // The uncovered convex pieces, each cover's triangles cut out in
        // turn: a piece's parts outside a triangle's three edges stay, its
        // part inside is covered.
        std::vector<std::vector<Vec3>> pieces{
            std::vector<Vec3>(root.corners, root.corners + root.numCorners)};
        std::vector<Vec3> left, right;
        for (const auto& outline : covers) {
            std::vector<std::array<Vec3, 3>> triangles;
            try {
                triangles = triangulateRegionPolygon(outline, root.corners[0], n);
            } catch (const InvalidInput&) {
                continue;  // no area, or self-intersecting: covers nothing
            }
            for (auto tri : triangles) {
                if ((tri[1] - tri[0]).cross(tri[2] - tri[0]).dot(n) < 0) std::swap(tri[1], tri[2]);
                std::vector<std::vector<Vec3>> next;
                for (std::vector<Vec3> rest : pieces) {
                    for (int k = 0; k < 3 && polygonArea(rest) > minPiece; ++k) {
                        splitConvex(rest, tri[k], tri[(k + 1) % 3], n, left, right);
                        if (polygonArea(right) > minPiece) next.push_back(right);
                        rest = left;
                    }
                    if (polygonArea(rest) > minPiece) emit(rest, covered);
                }
                pieces.swap(next);
            }
        }
        for (const auto& piece : pieces) emit(piece, out);
    }
    return true;
}

std::vector<std::shared_ptr<const Region>> coverRegions(
    const Scene& scene, int f, const std::vector<std::vector<Vec3>>& covers) {
    const FaceFrame fr = faceFrame(scene, f);
    std::vector<std::shared_ptr<const Region>> out;
    for (const auto& outline : covers) {
        try {
            out.push_back(makePolygonRegion(outline, fr.centroid, fr.normal));
        } catch (const InvalidInput&) {
        }
    }
    return out;
}

}  // namespace hirad
