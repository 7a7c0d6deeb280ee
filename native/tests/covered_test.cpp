// Covered surfaces: which faces cover which (findCovers) and what is left of
// a covered face (uncoveredFacePatches), native/src/covered.h.
#include "covered.h"

#include <gtest/gtest.h>

#include <vector>

#include "hirad/scene.h"

namespace hirad {
namespace {

// Adds one face with the given corners (in order) as its own mesh; returns its id.
int addFace(Scene& scene, const std::vector<Vec3>& corners) {
    std::vector<int> idx(corners.size());
    for (size_t i = 0; i < idx.size(); ++i) idx[i] = static_cast<int>(i);
    return scene.addMesh(corners, {static_cast<int>(corners.size())}, idx, {Rgb::Constant(0.5)});
}

// The square [x0, x1] x [y0, y1] at height z, facing +z (up: true) or -z.
int addSquare(Scene& scene, double x0, double x1, double y0, double y1, double z, bool up = true) {
    std::vector<Vec3> c{{x0, y0, z}, {x1, y0, z}, {x1, y1, z}, {x0, y1, z}};
    if (!up) std::swap(c[1], c[3]);
    return addFace(scene, c);
}

double area(const std::vector<RootPatch>& ps) {
    double a = 0;
    for (const RootPatch& p : ps) a += 0.5 * newellNormal(p.corners, p.numCorners).norm();
    return a;
}

// A unit wall and a far corner that sets the scene's diagonal to sqrt(3) (the
// cover gap 2e-3 of it: 3.5e-3).
Scene wallScene() {
    Scene scene;
    addSquare(scene, 0, 1, 0, 1, 0);
    addFace(scene, {{0, 0, 1}, {0.01, 0, 1}, {0, 0.01, 1}});  // a speck at z = 1
    return scene;
}

TEST(Covers, ACoplanarSmallerFaceCoversTheLargerOne) {
    Scene scene = wallScene();
    const int decal = addSquare(scene, 0.25, 0.75, 0.25, 0.5, 0);
    const auto covers = findCovers(scene);
    ASSERT_EQ(covers[0].size(), 1u);
    EXPECT_TRUE(covers[decal].empty());
    std::vector<RootPatch> out, covered;
    ASSERT_TRUE(uncoveredFacePatches(scene, 0, covers[0], out, covered));
    EXPECT_NEAR(area(covered), 0.125, 1e-12);
    EXPECT_NEAR(area(out), 0.875, 1e-12);
    for (const RootPatch& p : out) EXPECT_EQ(p.face, 0);
}

TEST(Covers, AFaceInFrontWithinTheGapCoversOnlyWhereItOverlaps) {
    Scene scene = wallScene();
    addSquare(scene, 0.5, 1.5, 0.5, 1.5, 3e-3);  // a quarter over the wall, 3 mm in front
    addSquare(scene, 0.0, 0.2, 0.0, 0.2, 6e-3);  // past the gap (4.7e-3 here): covers nothing
    const auto covers = findCovers(scene);
    ASSERT_EQ(covers[0].size(), 1u);
    std::vector<RootPatch> out, covered;
    ASSERT_TRUE(uncoveredFacePatches(scene, 0, covers[0], out, covered));
    EXPECT_NEAR(area(covered), 0.25, 1e-12);
    EXPECT_NEAR(area(out), 0.75, 1e-12);
}

TEST(Covers, ACoverOverAFineTessellationCoversEachTile) {
    // A decal of 0.25 x 0.25, 1 mm up, over a floor of 16 x 16 tiles, half a tile off
    // their grid in x: it covers 5 x 4 tiles, the outer ones by half, each tile cut on
    // its own.
    Scene scene;
    std::vector<Vec3> v;
    std::vector<int> sizes, idx;
    for (int i = 0; i < 16; ++i) {
        for (int j = 0; j < 16; ++j) {
            const int base = static_cast<int>(v.size());
            v.insert(v.end(), {{i / 16.0, j / 16.0, 0},
                               {(i + 1) / 16.0, j / 16.0, 0},
                               {(i + 1) / 16.0, (j + 1) / 16.0, 0},
                               {i / 16.0, (j + 1) / 16.0, 0}});
            sizes.push_back(4);
            for (int k = 0; k < 4; ++k) idx.push_back(base + k);
        }
    }
    scene.addMesh(v, sizes, idx, std::vector<Rgb>(256, Rgb::Constant(0.5)));
    addFace(scene, {{0, 0, 1}, {0.01, 0, 1}, {0, 0.01, 1}});
    addSquare(scene, 0.25 + 1 / 32.0, 0.5 + 1 / 32.0, 0.25, 0.5, 1e-3);
    const auto covers = findCovers(scene);
    double covered = 0;
    int tiles = 0;
    for (int f = 0; f < 256; ++f) {
        if (covers[f].empty()) continue;
        ++tiles;
        std::vector<RootPatch> out, in;
        ASSERT_TRUE(uncoveredFacePatches(scene, f, covers[f], out, in));
        covered += area(in);
        EXPECT_NEAR(area(in) + area(out), 1 / 256.0, 1e-12);
    }
    EXPECT_EQ(tiles, 5 * 4);
    EXPECT_NEAR(covered, 0.0625, 1e-12);
}

TEST(Covers, FacesSideBySideFacingAwayOrTiltedCoverNothing) {
    Scene scene = wallScene();
    addSquare(scene, 1, 2, 0, 1, 0);                 // beside it, an edge shared
    addSquare(scene, 0.2, 0.4, 0.2, 0.4, 0, false);  // facing the other way
    addFace(scene, {{0.5, 0.5, 1e-3},
                    {0.7, 0.5, 1e-3 + 0.2 * 0.1},
                    {0.7, 0.7, 1e-3 + 0.02},
                    {0.5, 0.7, 1e-3}});  // tilted about 6 degrees
    for (const auto& c : findCovers(scene)) EXPECT_TRUE(c.empty());
}

TEST(Covers, AFaceAddedTwiceCoversNothingInItsPlane) {
    Scene scene = wallScene();
    addSquare(scene, 0, 1, 0, 1, 0);
    for (const auto& c : findCovers(scene)) EXPECT_TRUE(c.empty());
}

TEST(Covers, AFaceOfTheWallsSizeInFrontCoversItWhole) {
    Scene scene = wallScene();
    addSquare(scene, 0, 1, 0, 1, 1e-3);
    const auto covers = findCovers(scene);
    ASSERT_EQ(covers[0].size(), 1u);
    std::vector<RootPatch> out, covered;
    ASSERT_TRUE(uncoveredFacePatches(scene, 0, covers[0], out, covered));
    EXPECT_NEAR(area(out), 0.0, 1e-12);
    EXPECT_NEAR(area(covered), 1.0, 1e-12);
}

}  // namespace
}  // namespace hirad
