// Scene helpers shared by the benchmark programs: the Cornell box pre-split into
// k x k quads, and fixed stratified sample points on the base faces, so that
// solutions of differently split scenes are compared at the same points.
#pragma once

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <map>
#include <tuple>
#include <vector>

#include "hirad/scene.h"

namespace hirad::bench {

using hirad::Rgb;
using hirad::Scene;
using hirad::Vec3;

inline Vec3 corner(const Scene& scene, int f, int k) {
    return scene.vertex(scene.faceVertex(f, k));
}

// Vector area (Newell): exact for planar polygons, the projected area otherwise.
inline Vec3 vectorArea(const std::vector<Vec3>& poly) {
    Vec3 sum = Vec3::Zero();
    for (size_t k = 0; k < poly.size(); ++k) sum += poly[k].cross(poly[(k + 1) % poly.size()]);
    return 0.5 * sum;
}

inline std::vector<Vec3> facePolygon(const Scene& scene, int f) {
    std::vector<Vec3> poly;
    for (int k = 0; k < scene.faceSize(f); ++k) poly.push_back(corner(scene, f, k));
    return poly;
}

// Bilinear map of quad c0 c1 c2 c3: (0,0) -> c0, (1,0) -> c1, (1,1) -> c2, (0,1) -> c3.
// For a planar quad, sub-quads of a bilinear split are again bilinear images, so a
// point's (u, v) names both its position and the sub-quad that contains it.
inline Vec3 bilinear(const Vec3 c[4], double u, double v) {
    return (1 - u) * (1 - v) * c[0] + u * (1 - v) * c[1] + u * v * c[2] + (1 - u) * v * c[3];
}

// A scene derived from the base one, and where each base face went.
struct Variant {
    Scene scene;
    std::vector<int> firstFace;  // per base face: its (first) face in `scene`
    std::vector<int> splitK;     // per base face: k of the k x k split, 1 = kept whole
};

// Splits the selected base quads into k x k sub-quads, mesh by mesh, keeping the
// winding (sub-quad corners run in the parent's order) and materials. Vertices
// on shared positions are merged within a mesh, so a mesh that was conforming
// along an edge between two split faces stays conforming.
inline Variant splitScene(const Scene& base, const std::vector<bool>& select, int k) {
    Variant out;
    out.firstFace.assign(base.numFaces(), -1);
    out.splitK.assign(base.numFaces(), 1);
    const Vec3 lo = base.boundsMin(), hi = base.boundsMax();
    const double quantum = 1e-7 * std::max(1.0, (hi - lo).norm());
    for (int m = 0; m < base.numMeshes(); ++m) {
        const hirad::MeshRange& range = base.mesh(m);
        std::vector<Vec3> vertices;
        std::map<std::tuple<long long, long long, long long>, int> vertexAt;
        auto vertexId = [&](const Vec3& p) {
            const auto key =
                std::make_tuple(std::llround(p.x() / quantum), std::llround(p.y() / quantum),
                                std::llround(p.z() / quantum));
            auto it = vertexAt.find(key);
            if (it != vertexAt.end()) return it->second;
            vertices.push_back(p);
            return vertexAt[key] = static_cast<int>(vertices.size()) - 1;
        };
        std::vector<int> sizes, indices;
        std::vector<Rgb> reflectance, emission;
        const int meshFirst = out.scene.numFaces();
        for (int f = range.firstFace; f < range.firstFace + range.numFaces; ++f) {
            out.firstFace[f] = meshFirst + static_cast<int>(sizes.size());
            const int n = select[f] ? k : 1;
            out.splitK[f] = n;
            if (n == 1) {
                sizes.push_back(base.faceSize(f));
                for (int c = 0; c < base.faceSize(f); ++c)
                    indices.push_back(vertexId(corner(base, f, c)));
                reflectance.push_back(base.reflectance(f));
                emission.push_back(base.emission(f));
                continue;
            }
            const Vec3 c[4] = {corner(base, f, 0), corner(base, f, 1), corner(base, f, 2),
                               corner(base, f, 3)};
            // Sub-quad (i, j) covers u in [i, i+1]/n, v in [j, j+1]/n; id j * n + i.
            for (int j = 0; j < n; ++j) {
                for (int i = 0; i < n; ++i) {
                    const double u0 = double(i) / n, u1 = double(i + 1) / n;
                    const double v0 = double(j) / n, v1 = double(j + 1) / n;
                    sizes.push_back(4);
                    indices.push_back(vertexId(bilinear(c, u0, v0)));
                    indices.push_back(vertexId(bilinear(c, u1, v0)));
                    indices.push_back(vertexId(bilinear(c, u1, v1)));
                    indices.push_back(vertexId(bilinear(c, u0, v1)));
                    reflectance.push_back(base.reflectance(f));
                    emission.push_back(base.emission(f));
                }
            }
        }
        out.scene.addMesh(vertices, sizes, indices, reflectance, emission);
    }
    return out;
}

// --- sample points ------------------------------------------------------------------

// splitmix64: a tiny fixed generator, so the sample set never changes.
struct SplitMix64 {
    std::uint64_t state;
    double uniform() {
        std::uint64_t z = (state += 0x9e3779b97f4a7c15ull);
        z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
        z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
        z ^= z >> 31;
        return double(z >> 11) * 0x1.0p-53;
    }
};

struct Sample {
    int baseFace = 0;
    double u = 0, v = 0;  // bilinear coordinates on a base quad (unused otherwise)
    Vec3 point = Vec3::Zero();
    double weight = 0;  // area the point stands for, scene units^2
};

// About `target` points, allotted to faces by area (at least 4 each) and
// jittered-stratified on each face: an m x m grid of (u, v) cells on quads, an
// m^2 split of each fan triangle elsewhere.
inline std::vector<Sample> makeSamples(const Scene& scene, int target) {
    double total = 0;
    std::vector<double> area(scene.numFaces());
    for (int f = 0; f < scene.numFaces(); ++f) {
        area[f] = vectorArea(facePolygon(scene, f)).norm();
        total += area[f];
    }
    std::vector<Sample> samples;
    SplitMix64 rng{12345};
    for (int f = 0; f < scene.numFaces(); ++f) {
        if (area[f] <= 0) continue;
        const double want = std::max(4.0, target * area[f] / total);
        const std::vector<Vec3> poly = facePolygon(scene, f);
        if (poly.size() == 4) {
            const int m = std::max(2, int(std::lround(std::sqrt(want))));
            const Vec3 c[4] = {poly[0], poly[1], poly[2], poly[3]};
            for (int j = 0; j < m; ++j) {
                for (int i = 0; i < m; ++i) {
                    Sample s;
                    s.baseFace = f;
                    s.u = (i + rng.uniform()) / m;
                    s.v = (j + rng.uniform()) / m;
                    s.point = bilinear(c, s.u, s.v);
                    const std::vector<Vec3> cell = {
                        bilinear(c, double(i) / m, double(j) / m),
                        bilinear(c, double(i + 1) / m, double(j) / m),
                        bilinear(c, double(i + 1) / m, double(j + 1) / m),
                        bilinear(c, double(i) / m, double(j + 1) / m)};
                    s.weight = vectorArea(cell).norm();
                    samples.push_back(s);
                }
            }
            continue;
        }
        // Fan triangles; each split into m^2 congruent sub-triangles of equal area,
        // one jittered point per sub-triangle.
        const int nTri = static_cast<int>(poly.size()) - 2;
        const int m = std::max(1, int(std::lround(std::sqrt(want / nTri))));
        for (int t = 0; t < nTri; ++t) {
            const Vec3 a = poly[0], b = poly[t + 1], c = poly[t + 2];
            const double triArea = 0.5 * (b - a).cross(c - a).norm();
            if (triArea <= 0) continue;
            // Lattice (i, j), i + j <= m: upright cells at i + j <= m - 1, inverted
            // ones (the point reflected through the cell's long edge) at i + j <= m - 2.
            for (int i = 0; i < m; ++i) {
                for (int j = 0; i + j < m; ++j) {
                    const int cells = i + j <= m - 2 ? 2 : 1;
                    for (int cell = 0; cell < cells; ++cell) {
                        double r1 = rng.uniform(), r2 = rng.uniform();
                        if (r1 + r2 > 1) r1 = 1 - r1, r2 = 1 - r2;
                        const double su = cell == 0 ? (i + r1) / m : (i + 1 - r1) / m;
                        const double sv = cell == 0 ? (j + r2) / m : (j + 1 - r2) / m;
                        Sample s;
                        s.baseFace = f;
                        s.point = a + su * (b - a) + sv * (c - a);
                        s.weight = triArea / (m * m);
                        samples.push_back(s);
                    }
                }
            }
        }
    }
    return samples;
}

// Face of `variant` that holds sample s.
inline int faceOfSample(const Variant& variant, const Sample& s) {
    const int k = variant.splitK[s.baseFace];
    if (k == 1) return variant.firstFace[s.baseFace];
    const int i = std::min(k - 1, int(s.u * k)), j = std::min(k - 1, int(s.v * k));
    return variant.firstFace[s.baseFace] + j * k + i;
}

// Non-emitting quads whose fourth corner lies on the plane of the first three: in the
// Cornell box, the room shell but the non-planar left wall, and the blocks (what
// bench_dynamic and bench_scale split).
inline std::vector<bool> planarQuadFaces(const Scene& scene) {
    const double tol = 1e-9 * std::max(1.0, (scene.boundsMax() - scene.boundsMin()).norm());
    std::vector<bool> split(scene.numFaces(), false);
    for (int f = 0; f < scene.numFaces(); ++f) {
        if (scene.faceSize(f) != 4 || (scene.emission(f) > 0).any()) continue;
        const Vec3 c0 = corner(scene, f, 0), c1 = corner(scene, f, 1), c2 = corner(scene, f, 2);
        const Vec3 n = (c1 - c0).cross(c2 - c0);
        if (n.norm() == 0) continue;
        split[f] = std::abs((corner(scene, f, 3) - c0).dot(n.normalized())) <= tol;
    }
    return split;
}

}  // namespace hirad::bench
