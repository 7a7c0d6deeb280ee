// RayCaster (native/include/hirad/raycast.h): analytic hits on a unit square
// at z = 1 made of two triangles, misses, intervals, both sides, grazing and
// shared edges (Embree's robust mode is watertight), threads.
#include "hirad/raycast.h"

#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <vector>

#include "hirad/types.h"

namespace hirad {
namespace {

constexpr float kInf = std::numeric_limits<float>::infinity();

// The square [0, 1]^2 at z = 1: triangle 0 = (0,0)(1,0)(1,1) (x > y),
// triangle 1 = (0,0)(1,1)(0,1) (x < y); their shared edge is x = y.
RayCaster unitSquare() {
    return RayCaster({{0, 0, 1}, {1, 0, 1}, {1, 1, 1}, {0, 1, 1}}, {{0, 1, 2}, {0, 2, 3}});
}

struct Hit {
    float t;
    std::int32_t prim;
    bool occluded;
};

Hit cast(const RayCaster& rc, std::array<float, 3> o, std::array<float, 3> d, float tFar = kInf,
         float tNear = 0.0f) {
    Hit h{};
    std::uint8_t occ = 0;
    rc.intersect(o.data(), d.data(), tNear, &tFar, 1, &h.t, &h.prim);
    rc.occluded(o.data(), d.data(), tNear, &tFar, 1, &occ);
    h.occluded = occ != 0;
    return h;
}

TEST(RayCaster, HitsAtTheAnalyticDistance) {
    const RayCaster rc = unitSquare();
    EXPECT_EQ(rc.numTriangles(), 2);
    // From z = 0 straight up: the plane z = 1 is at t = 1, exactly in float.
    Hit h = cast(rc, {0.75f, 0.25f, 0.0f}, {0, 0, 1});
    EXPECT_EQ(h.t, 1.0f);
    EXPECT_EQ(h.prim, 0);
    EXPECT_TRUE(h.occluded);
    h = cast(rc, {0.25f, 0.75f, 0.0f}, {0, 0, 1});
    EXPECT_EQ(h.t, 1.0f);
    EXPECT_EQ(h.prim, 1);
    // t is in units of the direction's length: |d| = 4 reaches z = 1 at 1/4.
    h = cast(rc, {0.75f, 0.25f, 0.0f}, {0, 0, 4});
    EXPECT_EQ(h.t, 0.25f);
    // Oblique: from (0, 0.5, 0) along (0.5, 0, 1) the plane is at t = 1, the
    // point (0.5, 0.5, 1) on the shared edge x = y: one of the two is hit.
    h = cast(rc, {0.0f, 0.5f, 0.0f}, {0.5f, 0, 1});
    EXPECT_FLOAT_EQ(h.t, 1.0f);
    EXPECT_TRUE(h.prim == 0 || h.prim == 1);
}

TEST(RayCaster, BothSidesCount) {
    const RayCaster rc = unitSquare();
    const Hit h = cast(rc, {0.75f, 0.25f, 3.0f}, {0, 0, -1});
    EXPECT_EQ(h.t, 2.0f);
    EXPECT_EQ(h.prim, 0);
}

TEST(RayCaster, MissesOutsideAndAway) {
    const RayCaster rc = unitSquare();
    for (auto o : {std::array<float, 3>{1.5f, 0.5f, 0}, {0.5f, -0.5f, 0}, {-1e-3f, 0.5f, 0}}) {
        const Hit h = cast(rc, o, {0, 0, 1});
        EXPECT_EQ(h.t, kInf);
        EXPECT_EQ(h.prim, -1);
        EXPECT_FALSE(h.occluded);
    }
    // Pointing away from the square.
    const Hit h = cast(rc, {0.5f, 0.25f, 0}, {0, 0, -1});
    EXPECT_EQ(h.prim, -1);
    EXPECT_FALSE(h.occluded);
}

TEST(RayCaster, IntervalBoundsTheHit) {
    const RayCaster rc = unitSquare();
    EXPECT_FALSE(cast(rc, {0.75f, 0.25f, 0}, {0, 0, 1}, 0.999f).occluded);
    EXPECT_TRUE(cast(rc, {0.75f, 0.25f, 0}, {0, 0, 1}, 1.001f).occluded);
    EXPECT_EQ(cast(rc, {0.75f, 0.25f, 0}, {0, 0, 1}, 0.999f).prim, -1);
    // t_near past the plane: no hit.
    EXPECT_FALSE(cast(rc, {0.75f, 0.25f, 0}, {0, 0, 1}, kInf, 1.001f).occluded);
}

TEST(RayCaster, GrazingAndSharedEdges) {
    const RayCaster rc = unitSquare();
    // A ray in the square's own plane: parallel, Embree reports no hit.
    EXPECT_FALSE(cast(rc, {-1.0f, 0.5f, 1.0f}, {1, 0, 0}).occluded);
    // Rays through the shared diagonal x = y: watertight, every one hits one
    // of the two triangles at t = 1.
    for (int k = 1; k < 64; ++k) {
        const float s = float(k) / 64.0f;
        const Hit h = cast(rc, {s, s, 0}, {0, 0, 1});
        EXPECT_EQ(h.t, 1.0f) << "s = " << s;
        EXPECT_TRUE(h.prim == 0 || h.prim == 1);
    }
    // Just inside and just outside the outer edge x = 1.
    EXPECT_TRUE(cast(rc, {1.0f - 1e-5f, 0.5f, 0}, {0, 0, 1}).occluded);
    EXPECT_FALSE(cast(rc, {1.0f + 1e-5f, 0.5f, 0}, {0, 0, 1}).occluded);
}

TEST(RayCaster, ThreadsGiveTheSameAnswers) {
    const RayCaster rc = unitSquare();
    // 20000 rays on a 200 x 100 grid over [-0.5, 1.5] x [0, 1] (more than one
    // packet, more than the parallel threshold), half of them on the square.
    const int nx = 200, ny = 100, n = nx * ny;
    std::vector<float> o(3 * n), d(3 * n), tFar(n, kInf);
    for (int j = 0; j < ny; ++j) {
        for (int i = 0; i < nx; ++i) {
            const int r = j * nx + i;
            o[3 * r] = -0.5f + 2.0f * (i + 0.5f) / nx;
            o[3 * r + 1] = (j + 0.5f) / ny;
            o[3 * r + 2] = 0.0f;
            d[3 * r + 2] = 2.0f;
        }
    }
    std::vector<std::uint8_t> serial(n), parallel(n);
    std::vector<float> t(n);
    std::vector<std::int32_t> prim(n);
    rc.occluded(o.data(), d.data(), 0.0f, tFar.data(), n, serial.data(), 1);
    rc.occluded(o.data(), d.data(), 0.0f, tFar.data(), n, parallel.data(), 0);
    rc.intersect(o.data(), d.data(), 0.0f, tFar.data(), n, t.data(), prim.data(), 2);
    int hits = 0;
    for (int r = 0; r < n; ++r) {
        const float x = o[3 * r], y = o[3 * r + 1];
        const bool inside = x > 0.0f && x < 1.0f;
        ASSERT_EQ(serial[r], parallel[r]) << r;
        ASSERT_EQ(serial[r] != 0, inside) << r;
        if (inside) {
            ASSERT_EQ(t[r], 0.5f);
            // Off the diagonal (where float rounding decides), the side of x = y.
            if (std::fabs(x - y) > 1e-5f) ASSERT_EQ(prim[r], x > y ? 0 : 1);
        } else {
            ASSERT_EQ(prim[r], -1);
        }
        hits += serial[r];
    }
    EXPECT_EQ(hits, n / 2);
}

TEST(RayCaster, EmptySceneMissesEverything) {
    const RayCaster rc({}, {});
    const Hit h = cast(rc, {0, 0, 0}, {0, 0, 1});
    EXPECT_EQ(h.prim, -1);
    EXPECT_FALSE(h.occluded);
}

TEST(RayCaster, RejectsBadTriangles) {
    EXPECT_THROW(RayCaster({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}}, {{0, 1, 3}}), InvalidInput);
    EXPECT_THROW(RayCaster({{0, 0, 0}, {1, 0, 0}, {0, 1, 0}}, {{0, -1, 2}}), InvalidInput);
    EXPECT_THROW(RayCaster({{0, 0, std::nanf("")}, {1, 0, 0}, {0, 1, 0}}, {{0, 1, 2}}),
                 InvalidInput);
}

}  // namespace
}  // namespace hirad
