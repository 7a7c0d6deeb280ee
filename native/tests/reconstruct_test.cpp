// The smooth reconstruction (native/src/reconstruct.h): an incremental update
// after elements split, or were folded back, must give exactly what a
// reconstruction built anew gives, since AR updates rely on it.
#include "reconstruct.h"

#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <random>
#include <string>
#include <vector>

#include "patches.h"

namespace hirad {
namespace {

// Two coplanar unit quads side by side on z = 0 (their shared edge makes
// T-vertices across faces) and a wall standing on the first one's far edge.
Scene floorAndWall() {
    Scene s;
    const std::vector<Vec3> v = {{0, 0, 0}, {1, 0, 0}, {2, 0, 0}, {0, 1, 0},
                                 {1, 1, 0}, {2, 1, 0}, {0, 1, 1}, {1, 1, 1}};
    s.addMesh(v, {4, 4, 4}, {0, 1, 4, 3, 1, 2, 5, 4, 3, 4, 7, 6},
              {Rgb(0.5, 0.5, 0.5), Rgb(0.6, 0.4, 0.3), Rgb(0.7, 0.7, 0.7)});
    return s;
}

std::unique_ptr<SolverState> makeState(const Scene& scene) {
    auto st = std::make_unique<SolverState>();
    st->scene = scene;
    std::vector<RootPatch> roots;
    st->faceFirstRoot.assign(scene.numFaces(), 0);
    st->faceNumRoots.assign(scene.numFaces(), 0);
    for (int f = 0; f < scene.numFaces(); ++f) {
        st->faceFirstRoot[f] = static_cast<int>(roots.size());
        facePatches(scene, f, roots);
        st->faceNumRoots[f] = static_cast<int>(roots.size()) - st->faceFirstRoot[f];
    }
    st->numRoots = static_cast<int>(roots.size());
    std::vector<std::array<Vec3, 3>> triangles;
    for (const RootPatch& r : roots) {
        Element e;
        e.numCorners = r.numCorners;
        for (int k = 0; k < r.numCorners; ++k) e.corners[k] = r.corners[k];
        e.face = r.face;
        e.reflectance = scene.reflectance(r.face).cast<float>();
        updateGeometry(e);
        st->elements.push_back(e);
        triangles.push_back({r.corners[0], r.corners[1], r.corners[2]});
        triangles.push_back({r.corners[0], r.corners[2], r.corners[3]});
    }
    st->minArea = 1e-4;
    st->visibility = makeEmbreeVisibility(triangles);
    return st;
}

// Irradiance that differs per leaf, so that any averaging difference shows.
void setIrradiance(SolverState& st) {
    for (Element& e : st.elements) {
        const Vec3& c = e.centroid;
        e.irradiance = Rgb(1 + c.x() + 2 * c.y() * c.y(), 2 + std::sin(3 * c.x()), 1 + c.z());
    }
}

void splitLeavesNear(SolverState& st, const Vec3& p, double r) {
    const int n = static_cast<int>(st.elements.size());
    for (int e = 0; e < n; ++e) {
        if (st.elements[e].leaf() && (st.elements[e].centroid - p).norm() < r) {
            subdivide(st.elements, e);
        }
    }
}

// Mesh folding as foldJournal does it: the elements from `count` on go, and
// the elements split since become leaves again.
void foldTo(SolverState& st, int count) {
    for (int e = 0; e < count; ++e) {
        if (st.elements[e].firstChild >= count) st.elements[e].firstChild = -1;
    }
    st.elements.resize(count);
}

// Bitwise the same radiosity at the points of a 41 x 41 grid on each face.
void expectSameEverywhere(const Scene& scene, const Reconstruction& a, const Reconstruction& b) {
    for (int f = 0; f < scene.numFaces(); ++f) {
        for (int i = 0; i <= 40; ++i) {
            for (int j = 0; j <= 40; ++j) {
                const double s = i / 40.0, t = j / 40.0;
                const Vec3 x = f == 0 ? Vec3(s, t, 0) : f == 1 ? Vec3(1 + s, t, 0) : Vec3(s, 1, t);
                const Rgb u = a.radiosityAt(f, x), v = b.radiosityAt(f, x);
                ASSERT_TRUE((u == v).all()) << "face " << f << " at " << x.transpose();
            }
        }
    }
}

TEST(Reconstruction, UpdateAfterSplitsEqualsRebuild) {
    const Scene scene = floorAndWall();
    auto st = makeState(scene);
    tbb::task_arena arena(2);
    // Uneven levels: everything twice, then a corner region near the shared edge
    // (x = 1) three more times, partly under the wall (y = 1).
    for (int k = 0; k < 2; ++k) splitLeavesNear(*st, Vec3(1, 0.5, 0), 10);
    setIrradiance(*st);
    Reconstruction incremental(*st, arena);
    for (int k = 0; k < 3; ++k) splitLeavesNear(*st, Vec3(0.9, 0.8, 0), 0.35);
    setIrradiance(*st);
    incremental.update(arena);
    expectSameEverywhere(scene, incremental, Reconstruction(*st, arena));
}

TEST(Reconstruction, UpdateAfterFoldEqualsRebuild) {
    // Split, fold back, split again and fold again, updating after each step
    // as light updates do: each time the same as a reconstruction built anew,
    // and the boundaries' storage does not grow over the cycles.
    const Scene scene = floorAndWall();
    auto st = makeState(scene);
    tbb::task_arena arena(2);
    for (int k = 0; k < 2; ++k) splitLeavesNear(*st, Vec3(1, 0.5, 0), 10);
    const int base = static_cast<int>(st->elements.size());
    setIrradiance(*st);
    Reconstruction incremental(*st, arena);
    std::size_t slots = 0;
    for (int cycle = 0; cycle < 3; ++cycle) {
        for (int k = 0; k < 3; ++k) splitLeavesNear(*st, Vec3(0.9, 0.8, 0), 0.35);
        setIrradiance(*st);
        incremental.update(arena);
        SCOPED_TRACE("cycle " + std::to_string(cycle) + ", split");
        expectSameEverywhere(scene, incremental, Reconstruction(*st, arena));
        foldTo(*st, base);
        setIrradiance(*st);
        incremental.update(arena);
        SCOPED_TRACE("cycle " + std::to_string(cycle) + ", folded");
        expectSameEverywhere(scene, incremental, Reconstruction(*st, arena));
        if (cycle == 0) slots = incremental.boundarySlots();
        EXPECT_EQ(incremental.boundarySlots(), slots);
    }
}

TEST(Reconstruction, LocateLeafFindsTheLeafHoldingThePoint) {
    // locateLeaf descends by the point's parametric coordinates in its root: on a
    // trapezoid (no parallelogram: its bilinear map is not affine) and a triangle, split
    // unevenly, the leaf it finds holds the point, as a search over all the face's leaves
    // by insideScore (the geometric test) finds.
    Scene scene;
    const std::vector<Vec3> v = {{0, 0, 0}, {3, 0, 0},   {2.2, 1.5, 0}, {0.4, 1, 0},
                                 {4, 0, 0}, {6, 0.5, 0}, {4.5, 2, 0}};
    scene.addMesh(v, {4, 3}, {0, 1, 2, 3, 4, 5, 6}, {Rgb(0.5, 0.5, 0.5), Rgb(0.5, 0.5, 0.5)});
    auto st = makeState(scene);
    tbb::task_arena arena(2);
    for (int k = 0; k < 3; ++k) splitLeavesNear(*st, Vec3(1, 0.4, 0), 10);
    for (int k = 0; k < 3; ++k) splitLeavesNear(*st, Vec3(2.0, 1.0, 0), 0.6);
    for (int k = 0; k < 4; ++k) splitLeavesNear(*st, Vec3(4.6, 1.2, 0), 0.5);
    setIrradiance(*st);
    const Reconstruction recon(*st, arena);
    std::mt19937_64 rng(7);
    std::uniform_real_distribution<double> uni(0, 1);
    int checked = 0;
    for (int f = 0; f < 2; ++f) {
        for (int i = 0; i < 4000; ++i) {
            const double a = uni(rng), b = uni(rng);
            Vec3 x;
            if (f == 0) {  // a point of the trapezoid by its bilinear map
                x = (1 - a) * (1 - b) * v[0] + a * (1 - b) * v[1] + a * b * v[2] +
                    (1 - a) * b * v[3];
            } else {
                const double r = std::sqrt(a);
                x = (1 - r) * v[4] + r * (1 - b) * v[5] + r * b * v[6];
            }
            const int found = recon.locateLeaf(f, x);
            double bestScore = -1e300;
            for (const Element& e : st->elements) {
                if (e.face == f && e.leaf()) bestScore = std::max(bestScore, insideScore(e, x));
            }
            ASSERT_EQ(st->elements[found].face, f);
            ASSERT_TRUE(st->elements[found].leaf());
            // Inside (or on the edge of) the leaf found, as inside as the best leaf.
            ASSERT_GE(insideScore(st->elements[found], x), std::min(bestScore, 0.0) - 1e-9)
                << "face " << f << " point " << x.transpose();
            ++checked;
        }
    }
    EXPECT_EQ(checked, 8000);
}

}  // namespace
}  // namespace hirad
