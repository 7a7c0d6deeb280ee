// Light regions (native/include/hirad/regions.h): the seed paper's
// Intersection(R, Q) outcomes (§3.1, Fig. 5) and the overlap fraction of
// fractional emissivity (§3.2). Every expected number is derived in the
// comment next to it.
#include "hirad/regions.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

namespace hirad {
namespace {

constexpr double kPi = 3.14159265358979323846;

using Poly = std::vector<Vec3>;

// Axis-aligned rectangle at z = 0, counter-clockwise around +z.
Poly rect(double x0, double y0, double x1, double y1) {
    return {Vec3(x0, y0, 0), Vec3(x1, y0, 0), Vec3(x1, y1, 0), Vec3(x0, y1, 0)};
}

// Child k of a quadtree node, made by hand the way hierarchy.cpp splits: a
// quad's child k is the quarter at corner k, a triangle's children are the
// three corner triangles and the centre one.
Poly child(const Poly& p, int k) {
    const Vec3 m01 = 0.5 * (p[0] + p[1]), m12 = 0.5 * (p[1] + p[2]);
    if (p.size() == 4) {
        const Vec3 m23 = 0.5 * (p[2] + p[3]), m30 = 0.5 * (p[3] + p[0]);
        const Vec3 c = 0.25 * (p[0] + p[1] + p[2] + p[3]);
        const Poly q[4] = {
            {p[0], m01, c, m30}, {m01, p[1], m12, c}, {c, m12, p[2], m23}, {m30, c, m23, p[3]}};
        return q[k];
    }
    const Vec3 m20 = 0.5 * (p[2] + p[0]);
    const Poly q[4] = {{p[0], m01, m20}, {m01, p[1], m12}, {m20, m12, p[2]}, {m01, m12, m20}};
    return q[k];
}

double area(const Poly& p) {
    Vec3 s = Vec3::Zero();
    for (size_t i = 0; i < p.size(); ++i) s += p[i].cross(p[(i + 1) % p.size()]);
    return 0.5 * s.norm();
}

double cov(const Region& r, const Poly& q) {
    return r.coverage(q.data(), static_cast<int>(q.size()));
}

Overlap cls(const Region& r, const Poly& q) {
    return r.classify(q.data(), static_cast<int>(q.size()));
}

const Vec3 kOrigin = Vec3::Zero();
const Vec3 kUp(0, 0, 1);

std::unique_ptr<Region> polygonXY(const std::vector<Vec2>& pts) {
    Poly p;
    for (const Vec2& q : pts) p.push_back(Vec3(q.x(), q.y(), 0));
    return makePolygonRegion(p, kOrigin, kUp);
}

// The L: a 2 x 2 square without its 1 x 1 top-right quarter, area 4 - 1 = 3.
const std::vector<Vec2> kL = {{0, 0}, {2, 0}, {2, 1}, {1, 1}, {1, 2}, {0, 2}};

// 5-pointed star, outer radius 1 (a tip on +y), inner radius 0.4: ten
// triangles (centre, outer, inner) of area 0.5 * 1 * 0.4 * sin 36 deg each.
std::vector<Vec2> star() {
    std::vector<Vec2> p;
    for (int k = 0; k < 10; ++k) {
        const double a = kPi / 2 + k * kPi / 5, r = (k % 2 == 0) ? 1.0 : 0.4;
        p.push_back(Vec2(r * std::cos(a), r * std::sin(a)));
    }
    return p;
}
const double kStarArea = 5 * 1.0 * 0.4 * std::sin(kPi / 5);

// Mean of coverageAt over the midpoints of an N x N grid on the node's box
// that fall inside the (convex, counter-clockwise) node, in the z = 0 plane.
double meanAt(const Region& r, const Poly& node, int samples) {
    auto cross = [](const Vec3& a, const Vec3& b, const Vec3& c) {
        return (b - a).x() * (c - a).y() - (b - a).y() * (c - a).x();
    };
    Vec3 lo = node[0], hi = node[0];
    for (const Vec3& p : node) {
        lo = lo.cwiseMin(p);
        hi = hi.cwiseMax(p);
    }
    double sum = 0;
    int count = 0;
    for (int a = 0; a < samples; ++a) {
        for (int b = 0; b < samples; ++b) {
            const Vec3 x(lo.x() + (hi.x() - lo.x()) * (a + 0.5) / samples,
                         lo.y() + (hi.y() - lo.y()) * (b + 0.5) / samples, 0);
            bool inside = true;
            for (size_t k = 0; k < node.size(); ++k) {
                if (cross(node[k], node[(k + 1) % node.size()], x) < 0) inside = false;
            }
            if (!inside) continue;
            sum += r.coverageAt(x);
            ++count;
        }
    }
    return sum / count;
}

// The call throws InvalidInput whose message contains `what`.
template <class F>
void expectThrowNaming(F f, const std::string& what) {
    try {
        f();
        ADD_FAILURE() << "no exception, expected one naming \"" << what << "\"";
    } catch (const InvalidInput& e) {
        EXPECT_NE(std::string(e.what()).find(what), std::string::npos) << e.what();
    }
}

// ---------------------------------------------------------------- polygons

TEST(RegionPolygon, PiecesTileTheCoveredPart) {
    // The star over the unit square, the square's children and a skewed quad:
    // the pieces' areas add up to coverage x area(Q), each wound as Q.
    const auto r = polygonXY(star());
    std::vector<Poly> queries = {
        rect(-1, -1, 1, 1),
        rect(0, 0, 1, 1),
        child(rect(-1, -1, 1, 1), 2),
        {Vec3(-0.3, -0.9, 0), Vec3(0.8, -0.2, 0), Vec3(0.2, 0.7, 0), Vec3(-0.9, 0.1, 0)}};
    for (size_t k = 0; k < queries.size(); ++k) {
        const Poly& q = queries[k];
        struct Total {
            double area = 0;
            int wrong = 0;
        } total;
        auto add = [](void* context, const Vec3* corners, int count) {
            Total& t = *static_cast<Total*>(context);
            double a = 0;  // signed, in the z = 0 plane (Q is counter-clockwise)
            for (int i = 0; i < count; ++i) {
                const Vec3 &p = corners[i], &n = corners[(i + 1) % count];
                a += 0.5 * (p.x() * n.y() - n.x() * p.y());
            }
            t.area += a;
            t.wrong += a < 0;
        };
        EXPECT_TRUE(r->forEachPiece(q.data(), static_cast<int>(q.size()), add, &total));
        EXPECT_NEAR(total.area, cov(*r, q) * area(q), 1e-12) << "query " << k;
        EXPECT_EQ(total.wrong, 0) << "query " << k;
    }
}

TEST(RegionPolygon, ClassifiesQuadtreeOfTwoChildren) {
    // R covers children 0 and 1 of the unit square (the bottom half, y <= 0.5):
    // the root is half covered, children 0 and 1 and their children lie inside
    // R, children 2 and 3 and theirs only touch R's top edge.
    const auto r = polygonXY({{0, 0}, {1, 0}, {1, 0.5}, {0, 0.5}});
    const Poly root = rect(0, 0, 1, 1);
    EXPECT_NEAR(cov(*r, root), 0.5, 1e-15);
    EXPECT_EQ(cls(*r, root), Overlap::kPartial);
    for (int k = 0; k < 4; ++k) {
        const Overlap want = k < 2 ? Overlap::kContained : Overlap::kDisjoint;
        const Poly c = child(root, k);
        EXPECT_EQ(cls(*r, c), want) << "child " << k;
        EXPECT_NEAR(cov(*r, c), k < 2 ? 1.0 : 0.0, 1e-15) << "child " << k;
        for (int g = 0; g < 4; ++g) {
            EXPECT_EQ(cls(*r, child(c, g)), want) << "grandchild " << k << "." << g;
        }
    }
}

TEST(RegionPolygon, ConvexQuadExactOverlap) {
    // The diamond |x - 0.5| + |y - 0.5| <= 0.4 has area 2 * 0.4^2 = 0.32.
    const auto r = polygonXY({{0.5, 0.1}, {0.9, 0.5}, {0.5, 0.9}, {0.1, 0.5}});
    const Poly root = rect(0, 0, 1, 1);
    EXPECT_NEAR(cov(*r, root), 0.32, 1e-15);
    // Each quarter holds a quarter of it: 0.08 / 0.25.
    for (int k = 0; k < 4; ++k) EXPECT_NEAR(cov(*r, child(root, k)), 0.32, 1e-15);
    // [0.25, 0.5]^2 (grandchild 0.2): 0.25^2 less the corner dx + dy > 0.4,
    // a right triangle of legs 0.1: (0.0625 - 0.005) / 0.0625 = 0.92.
    const Poly g = child(child(root, 0), 2);
    EXPECT_NEAR(cov(*r, g), 0.92, 1e-14);
    // [0, 0.25]^2: dx + dy >= 0.5 there, outside the diamond.
    EXPECT_EQ(cls(*r, child(child(root, 0), 0)), Overlap::kDisjoint);
}

TEST(RegionPolygon, ConcaveLShape) {
    const auto r = polygonXY(kL);
    const Poly root = rect(0, 0, 2, 2);
    EXPECT_NEAR(cov(*r, root), 3.0 / 4.0, 1e-15);
    // The notch is child 2 (the quarter at corner (2, 2)).
    for (int k = 0; k < 4; ++k) {
        EXPECT_EQ(cls(*r, child(root, k)), k == 2 ? Overlap::kDisjoint : Overlap::kContained);
    }
    // [0.5, 1.5]^2 loses the notch's [1, 1.5]^2: 1 - 0.25.
    EXPECT_NEAR(cov(*r, rect(0.5, 0.5, 1.5, 1.5)), 0.75, 1e-15);
    // Triangle (0,0), (2,0), (2,2), area 2, loses half the notch: 1.5 / 2.
    const Poly tri = {Vec3(0, 0, 0), Vec3(2, 0, 0), Vec3(2, 2, 0)};
    EXPECT_NEAR(cov(*r, tri), 0.75, 1e-15);
}

TEST(RegionPolygon, FivePointStar) {
    const auto r = polygonXY(star());
    const Poly root = rect(-1, -1, 1, 1);
    EXPECT_NEAR(cov(*r, root), kStarArea / 4, 1e-15);
    // The star is symmetric about x = 0: the right half [0, 1] x [-1, 1] holds half.
    EXPECT_NEAR(cov(*r, rect(0, -1, 1, 1)), kStarArea / 2 / 2, 1e-15);
    // Conservation: children's coverage x area sums to the parent's, two levels down.
    double sum1 = 0, sum2 = 0;
    for (int k = 0; k < 4; ++k) {
        const Poly c = child(root, k);
        sum1 += cov(*r, c) * area(c);
        for (int g = 0; g < 4; ++g) sum2 += cov(*r, child(c, g)) * area(child(c, g));
    }
    EXPECT_NEAR(sum1, kStarArea, 1e-15);
    EXPECT_NEAR(sum2, kStarArea, 1e-15);
}

TEST(RegionPolygon, CoverageAtIsTheIndicator) {
    const auto r = polygonXY(star());
    EXPECT_EQ(r->coverageAt(Vec3(0, 0, 0)), 1.0);      // centre
    EXPECT_EQ(r->coverageAt(Vec3(0, 0.9, 0)), 1.0);    // inside the top tip
    EXPECT_EQ(r->coverageAt(Vec3(0.5, 0.6, 0)), 0.0);  // between two tips
    EXPECT_EQ(r->coverageAt(Vec3(0, 1.01, 0)), 0.0);   // just past the top tip
    EXPECT_EQ(r->coverageAt(Vec3(0, 0.9, 0.3)), 1.0);  // off the plane: projected
    // A vertex and an edge point count as inside.
    EXPECT_EQ(r->coverageAt(Vec3(0, 1, 0)), 1.0);
    const double a = kPi / 2 + kPi / 5;  // the inner vertex left of the top tip
    EXPECT_EQ(r->coverageAt(Vec3(0.5 * 0.4 * std::cos(a), 0.5 * (1 + 0.4 * std::sin(a)), 0)), 1.0);
    // The mean of the indicator over a node is the node's coverage: the grid
    // error is O(perimeter / N), about 1e-3 for N = 400.
    const Poly root = rect(-1, -1, 1, 1);
    EXPECT_NEAR(meanAt(*r, root, 400), cov(*r, root), 2e-3);
    const auto l = polygonXY(kL);
    EXPECT_NEAR(meanAt(*l, rect(0.5, 0.5, 1.5, 1.5), 400), 0.75, 2e-3);  // L covers 3 of 4
}

TEST(RegionPolygon, ManyPointConcaveConserves) {
    // A radial polygon (angle increasing, radius varying): simple and concave,
    // 60 points, every third one collinear with its neighbours' midpoint.
    std::vector<Vec2> p;
    uint32_t seed = 12345;
    for (int k = 0; k < 60; ++k) {
        seed = seed * 1664525u + 1013904223u;
        const double a = 2 * kPi * k / 60, r = 0.3 + 0.6 * (seed >> 8) / double(1 << 24);
        p.push_back(Vec2(r * std::cos(a), r * std::sin(a)));
    }
    for (int k = 2; k < 60; k += 3) p[k] = 0.5 * (p[k - 1] + p[(k + 1) % 60]);
    double shoelace = 0;  // the polygon's area by the shoelace formula
    for (int k = 0; k < 60; ++k)
        shoelace += 0.5 * (p[k].x() * p[(k + 1) % 60].y() - p[(k + 1) % 60].x() * p[k].y());
    const auto r = polygonXY(p);
    const Poly root = rect(-1, -1, 1, 1);
    EXPECT_NEAR(cov(*r, root) * 4, shoelace, 1e-14);
    double sum = 0;
    for (int a = 0; a < 4; ++a) {
        for (int b = 0; b < 4; ++b) {
            for (int c = 0; c < 4; ++c) {
                const Poly q = child(child(child(root, a), b), c);
                sum += cov(*r, q) * area(q);
            }
        }
    }
    EXPECT_NEAR(sum, shoelace, 1e-14);
    double tris = 0;
    for (const auto& t : triangulateRegionPolygon(
             [&] {
                 Poly w;
                 for (const Vec2& q : p) w.push_back(Vec3(q.x(), q.y(), 0));
                 return w;
             }(),
             kOrigin, kUp)) {
        const double s = 0.5 * (t[1] - t[0]).cross(t[2] - t[0]).dot(kUp);
        EXPECT_GT(s, 0);
        tris += s;
    }
    EXPECT_NEAR(tris, shoelace, 1e-14);
}

TEST(RegionPolygon, PartlyOffTheFace) {
    // R = [0.5, 1.5] x [0.25, 0.75]; on the unit face only [0.5, 1] x [0.25, 0.75]
    // (area 0.25), and coverage counts only that.
    const auto r = polygonXY({{0.5, 0.25}, {1.5, 0.25}, {1.5, 0.75}, {0.5, 0.75}});
    const Poly root = rect(0, 0, 1, 1);
    EXPECT_NEAR(cov(*r, root), 0.25, 1e-15);
    // Child 1 = [0.5, 1] x [0, 0.5] holds [0.5, 1] x [0.25, 0.5]: 0.125 / 0.25.
    EXPECT_NEAR(cov(*r, child(root, 1)), 0.5, 1e-15);
    EXPECT_NEAR(cov(*r, child(root, 2)), 0.5, 1e-15);
    EXPECT_EQ(cls(*r, child(root, 0)), Overlap::kDisjoint);  // touches x = 0.5 only
}

TEST(RegionPolygon, LightEqualToAnElement) {
    // The paper's Fig. 4(a): the light is exactly a node.
    const Poly root = rect(0, 0, 1, 1);
    const Poly c2 = child(root, 2);
    const auto r = makePolygonRegion(c2, kOrigin, kUp);
    EXPECT_NEAR(cov(*r, c2), 1.0, 1e-15);
    EXPECT_EQ(cls(*r, c2), Overlap::kContained);
    for (int g = 0; g < 4; ++g) EXPECT_EQ(cls(*r, child(c2, g)), Overlap::kContained);
    for (int k : {0, 1, 3}) {
        EXPECT_NEAR(cov(*r, child(root, k)), 0.0, 1e-15);
        EXPECT_EQ(cls(*r, child(root, k)), Overlap::kDisjoint);
    }
    EXPECT_NEAR(cov(*r, root), 0.25, 1e-15);
}

TEST(RegionPolygon, EitherWindingSameCoverage) {
    std::vector<Vec2> rev(kL.rbegin(), kL.rend());
    const auto a = polygonXY(kL), b = polygonXY(rev);
    const Poly qs[] = {rect(0, 0, 2, 2), rect(0.5, 0.5, 1.5, 1.5), rect(0.9, 0.2, 1.7, 1.9)};
    for (const Poly& q : qs) {
        EXPECT_NEAR(cov(*a, q), cov(*b, q), 1e-15);
        const Poly cw(q.rbegin(), q.rend());  // a clockwise node as well
        EXPECT_NEAR(cov(*a, cw), cov(*a, q), 1e-15);
    }
    // The plane normal flipped: the same region, triangles wound around -z.
    Poly l;
    for (const Vec2& q : kL) l.push_back(Vec3(q.x(), q.y(), 0));
    const auto down = makePolygonRegion(l, kOrigin, -kUp);
    EXPECT_NEAR(cov(*down, rect(0.5, 0.5, 1.5, 1.5)), 0.75, 1e-15);
    double sum = 0;
    for (const auto& t : triangulateRegionPolygon(l, kOrigin, -kUp)) {
        const double s = 0.5 * (t[1] - t[0]).cross(t[2] - t[0]).dot(-kUp);
        EXPECT_GT(s, 0);
        sum += s;
    }
    EXPECT_NEAR(sum, 3.0, 1e-15);
}

TEST(RegionPolygon, OffPlanePointsAreProjected) {
    Poly l;
    for (size_t k = 0; k < kL.size(); ++k) {
        l.push_back(Vec3(kL[k].x(), kL[k].y(), (k % 2 ? 1e-3 : -2e-3)));
    }
    const auto r = makePolygonRegion(l, kOrigin, kUp);
    EXPECT_NEAR(cov(*r, rect(0.5, 0.5, 1.5, 1.5)), 0.75, 1e-15);
    const auto tris = triangulateRegionPolygon(l, kOrigin, kUp);
    EXPECT_EQ(tris.size(), 4u);  // a simple hexagon has 6 - 2 ears
    double sum = 0;
    for (const auto& t : tris) {
        for (const Vec3& p : t) EXPECT_NEAR(p.z(), 0.0, 1e-15);
        sum += 0.5 * (t[1] - t[0]).cross(t[2] - t[0]).z();
    }
    EXPECT_NEAR(sum, 3.0, 1e-15);

    // The same L and node on a tilted, shifted plane.
    const Eigen::Matrix3d rot = Eigen::AngleAxisd(0.7, Vec3(1, 2, 3).normalized()).matrix();
    const Vec3 shift(10, -20, 5);
    Poly lt, qt;
    for (const Vec3& p : l) lt.push_back(rot * p + shift);
    for (const Vec3& p : rect(0.5, 0.5, 1.5, 1.5)) qt.push_back(rot * p + shift);
    const auto rt = makePolygonRegion(lt, shift + rot * Vec3(3, 3, 0), rot * kUp);
    EXPECT_NEAR(cov(*rt, qt), 0.75, 1e-12);
}

TEST(RegionPolygon, CollinearPointsAreFine) {
    // The unit square with a point in the middle of each side: area 1.
    const auto r =
        polygonXY({{0, 0}, {0.5, 0}, {1, 0}, {1, 0.5}, {1, 1}, {0.5, 1}, {0, 1}, {0, 0.5}, {0, 0}});
    EXPECT_NEAR(cov(*r, rect(0, 0, 1, 1)), 1.0, 1e-15);
    EXPECT_NEAR(cov(*r, rect(0.5, 0.5, 1.5, 1.5)), 0.25, 1e-15);
}

TEST(RegionPolygon, BadInputThrows) {
    EXPECT_THROW(polygonXY({{0, 0}, {1, 0}}), InvalidInput);
    EXPECT_THROW(polygonXY({{0, 0}, {1, 0}, {std::nan(""), 1}}), InvalidInput);
    EXPECT_THROW(polygonXY({{0, 0}, {1, 0}, {2, 0}, {3, 0}}), InvalidInput);  // zero area
    // A symmetric bow-tie has zero signed area; a lopsided one does not, and
    // is caught by the edge-pair test (edges 0 and 2 cross at (2, 2/3)).
    EXPECT_THROW(polygonXY({{0, 0}, {1, 1}, {1, 0}, {0, 1}}), InvalidInput);
    expectThrowNaming([] { polygonXY({{0, 0}, {3, 1}, {3, 0}, {0, 2}}); }, "self-intersects");
    // A point of one edge touching another edge (the polygon pinches).
    const auto pinched = [] { polygonXY({{0, 0}, {2, 0}, {2, 2}, {1, 0}, {0, 2}}); };
    expectThrowNaming(pinched, "self-intersects");
    // An edge doubling back along its neighbour (a spike).
    const auto spike = [] { polygonXY({{0, 0}, {1, 0}, {1, 1}, {1, 2}, {1, 0.5}, {0, 1}}); };
    expectThrowNaming(spike, "self-intersects");
    // A polygon standing on edge to the plane projects to a segment.
    const Poly vertical = {Vec3(0, 0, 0), Vec3(1, 0, 0), Vec3(1, 0, 1), Vec3(0, 0, 1)};
    EXPECT_THROW(makePolygonRegion(vertical, kOrigin, kUp), InvalidInput);
    EXPECT_THROW(makePolygonRegion(rect(0, 0, 1, 1), kOrigin, Vec3::Zero()), InvalidInput);
    EXPECT_THROW(triangulateRegionPolygon(
                     {Vec3(0, 0, 0), Vec3(1, 1, 0), Vec3(1, 0, 0), Vec3(0, 1, 0)}, kOrigin, kUp),
                 InvalidInput);
    const auto r = polygonXY(kL);
    const Vec3 two[2] = {Vec3(0, 0, 0), Vec3(1, 0, 0)};
    EXPECT_THROW(r->coverage(two, 2), InvalidInput);
}

TEST(RegionPolygon, ToStringNamesTheRegion) {
    const std::string s = polygonXY(kL)->ToString();
    EXPECT_NE(s.find("PolygonRegion"), std::string::npos) << s;
    EXPECT_NE(s.find("triangles=4"), std::string::npos) << s;
}

// ------------------------------------------------------------------- masks

const std::vector<Vec2> kUnitUvs = {{0, 0}, {1, 0}, {1, 1}, {0, 1}};

TEST(RegionMask, AllOnesCoversEverything) {
    const std::vector<float> ones(3 * 5, 1.0f);
    const Poly root = rect(0, 0, 1, 1);
    // Axis-aligned UVs (box integrals) and rotated ones (pixel-by-pixel).
    const std::vector<Vec2> rotated = {{0.5, -0.2}, {1.2, 0.5}, {0.5, 1.2}, {-0.2, 0.5}};
    for (const auto& uvs : {kUnitUvs, rotated}) {
        const auto m = makeMaskRegion(ones, 3, 5, root, uvs);
        EXPECT_NEAR(cov(*m, root), 1.0, 1e-15);
        for (int k = 0; k < 4; ++k) {
            const Poly c = child(root, k);
            EXPECT_EQ(cls(*m, c), Overlap::kContained);
            for (int g = 0; g < 4; ++g) {
                for (int h = 0; h < 4; ++h) {
                    EXPECT_NEAR(cov(*m, child(child(c, g), h)), 1.0, 1e-14);
                }
            }
        }
    }
}

TEST(RegionMask, HalfMask) {
    // 4 x 4, columns 0 and 1 (u < 0.5) are 1: the left half of the unit face.
    std::vector<float> mask(16, 0.0f);
    for (int i = 0; i < 4; ++i) mask[i * 4] = mask[i * 4 + 1] = 1.0f;
    const Poly root = rect(0, 0, 1, 1);
    const auto m = makeMaskRegion(mask, 4, 4, root, kUnitUvs);
    EXPECT_NEAR(cov(*m, root), 0.5, 1e-15);
    EXPECT_EQ(cls(*m, root), Overlap::kPartial);
    // Children 0 and 3 (corners (0,0) and (0,1)) are left, 1 and 2 right.
    const double want[4] = {1, 0, 0, 1};
    for (int k = 0; k < 4; ++k) EXPECT_NEAR(cov(*m, child(root, k)), want[k], 1e-15) << k;
    EXPECT_NEAR(cov(*m, rect(0.25, 0, 0.75, 0.5)), 0.5, 1e-15);
    // Triangular node (0,0), (1,0), (0,1): u < 0.5 holds 1/2 - 1/8 of its 1/2.
    const Poly tri = {Vec3(0, 0, 0), Vec3(1, 0, 0), Vec3(0, 1, 0)};
    EXPECT_NEAR(cov(*m, tri), 0.75, 1e-15);
    EXPECT_NE(m->ToString().find("MaskRegion(4x4"), std::string::npos) << m->ToString();
}

TEST(RegionMask, MatchesPolygonRegionOfARasterisedTriangle) {
    const int n = 256;
    const std::vector<Vec2> corners = {{0.1, 0.15}, {0.9, 0.3}, {0.4, 0.85}};
    const auto tri = polygonXY(corners);
    const Poly root = rect(0, 0, 1, 1);
    // (a) Each pixel holds the triangle's exact share of it. Every node down
    // to level 4 is a union of whole pixels (1/16 = 16/256), so the mask's
    // integral is the exact area up to the float rounding of the values (2^-24).
    // (b) Each pixel is 1 when its centre is inside: off by at most the
    // pixels the edges cross (~perimeter x 256 of them); the errors of
    // those pixels cancel in the mean, and the root's stays within 1/256.
    std::vector<float> exact(n * n), centre(n * n);
    for (int i = 0; i < n; ++i) {
        for (int j = 0; j < n; ++j) {
            exact[i * n + j] = static_cast<float>(cov(
                *tri, rect(double(j) / n, double(i) / n, double(j + 1) / n, double(i + 1) / n)));
            const Vec2 c((j + 0.5) / n, (i + 0.5) / n);
            bool in = true;
            for (int k = 0; k < 3; ++k) {
                const Vec2 a = corners[k], b = corners[(k + 1) % 3];
                if ((b - a).x() * (c - a).y() - (b - a).y() * (c - a).x() < 0) in = false;
            }
            centre[i * n + j] = in ? 1.0f : 0.0f;
        }
    }
    const auto a = makeMaskRegion(exact, n, n, root, kUnitUvs);
    const auto b = makeMaskRegion(centre, n, n, root, kUnitUvs);
    const double areaTri = 0.5 * std::abs((0.9 - 0.1) * (0.85 - 0.15) - (0.4 - 0.1) * (0.3 - 0.15));
    EXPECT_NEAR(cov(*tri, root), areaTri, 1e-15);
    EXPECT_NEAR(cov(*a, root), areaTri, 1e-7);
    EXPECT_NEAR(cov(*b, root), areaTri, areaTri / n);
    for (int k = 0; k < 4; ++k) {
        const Poly c = child(root, k);
        for (int g = 0; g < 4; ++g) {
            const Poly q = child(c, g);
            EXPECT_NEAR(cov(*a, q), cov(*tri, q), 1e-6) << k << "." << g;
        }
    }
}

// 8 x 8 deterministic pseudo-random values in [0, 1].
std::vector<float> noise(int h, int w) {
    std::vector<float> m(h * w);
    uint32_t seed = 2024;
    for (float& v : m) {
        seed = seed * 1664525u + 1013904223u;
        v = static_cast<float>((seed >> 8) / double(1 << 24));
    }
    return m;
}

// Fine-grid estimate of the mask's mean over a convex node of the face
// (corners, uvs) = quad fan (0,1,2), (0,2,3), mask border-extended: the
// midpoints of an N x N grid over the node's box that fall inside the node.
double bruteForce(const std::vector<float>& mask, int h, int w, const Poly& face,
                  const std::vector<Vec2>& uvs, const Poly& node, int samples) {
    auto xy = [](const Vec3& p) { return Vec2(p.x(), p.y()); };
    auto cross = [](const Vec2& a, const Vec2& b, const Vec2& c) {
        return (b - a).x() * (c - a).y() - (b - a).y() * (c - a).x();
    };
    Vec2 lo = xy(node[0]), hi = lo;
    for (const Vec3& p : node) {
        lo = lo.cwiseMin(xy(p));
        hi = hi.cwiseMax(xy(p));
    }
    double sum = 0;
    int count = 0;
    for (int a = 0; a < samples; ++a) {
        for (int b = 0; b < samples; ++b) {
            const Vec2 x =
                lo + (hi - lo).cwiseProduct(Vec2((a + 0.5) / samples, (b + 0.5) / samples));
            bool inside = true;
            for (size_t k = 0; k < node.size(); ++k) {
                if (cross(xy(node[k]), xy(node[(k + 1) % node.size()]), x) < 0) inside = false;
            }
            if (!inside) continue;
            for (int t = 1; t + 1 < static_cast<int>(face.size()); ++t) {
                const Vec2 p0 = xy(face[0]), p1 = xy(face[t]), p2 = xy(face[t + 1]);
                const double d = cross(p0, p1, p2);
                const double l1 = cross(p0, x, p2) / d, l2 = cross(p0, p1, x) / d;
                if (l1 < -1e-12 || l2 < -1e-12 || l1 + l2 > 1 + 1e-12) continue;
                const Vec2 uv = uvs[0] + l1 * (uvs[t] - uvs[0]) + l2 * (uvs[t + 1] - uvs[0]);
                const int j = std::clamp(static_cast<int>(std::floor(uv.x() * w)), 0, w - 1);
                const int i = std::clamp(static_cast<int>(std::floor(uv.y() * h)), 0, h - 1);
                sum += mask[i * w + j];
                ++count;
                break;
            }
        }
    }
    return sum / count;
}

TEST(RegionMask, SkewedUvsMatchFineGrid) {
    // A convex quad face with UVs that are no parallelogram (two affine maps),
    // rotated and reaching outside [0, 1] (border-extended).
    const Poly face = {Vec3(0, 0, 0), Vec3(2, 0, 0), Vec3(2.2, 1.5, 0), Vec3(-0.1, 1.2, 0)};
    const std::vector<Vec2> uvs = {{0.1, -0.1}, {0.95, 0.2}, {0.8, 1.1}, {-0.05, 0.7}};
    const int h = 8, w = 8;
    const std::vector<float> mask = noise(h, w);
    const auto m = makeMaskRegion(mask, h, w, face, uvs);
    // The midpoint grid's error is set by the samples near the mask's cell
    // edges and the node's edges: O(1/N), at most ~1e-3 for N = 400 (measured
    // differences <= 1e-4); 2e-3 is the tolerance.
    const int samples = 400;
    EXPECT_NEAR(cov(*m, face), bruteForce(mask, h, w, face, uvs, face, samples), 2e-3);
    double sum = 0;
    for (int k = 0; k < 4; ++k) {
        const Poly c = child(face, k);
        EXPECT_NEAR(cov(*m, c), bruteForce(mask, h, w, face, uvs, c, samples), 2e-3) << k;
        sum += cov(*m, c) * area(c);
    }
    EXPECT_NEAR(sum, cov(*m, face) * area(face), 1e-13);  // conservation
}

TEST(RegionMask, CoverageAtIsThePixelUnderThePoint) {
    // Same face as above: the per-point value is the pixel its UV falls in,
    // so the grid mean of coverageAt is the brute-force mean of the same
    // points (up to the few points on the fan's diagonal, where the two UV
    // maps meet) and the node's exact coverage to O(1/N).
    const Poly face = {Vec3(0, 0, 0), Vec3(2, 0, 0), Vec3(2.2, 1.5, 0), Vec3(-0.1, 1.2, 0)};
    const std::vector<Vec2> uvs = {{0.1, -0.1}, {0.95, 0.2}, {0.8, 1.1}, {-0.05, 0.7}};
    const int h = 8, w = 8;
    const std::vector<float> mask = noise(h, w);
    const auto m = makeMaskRegion(mask, h, w, face, uvs);
    const int samples = 400;
    EXPECT_NEAR(meanAt(*m, face, samples), bruteForce(mask, h, w, face, uvs, face, samples), 1e-4);
    EXPECT_NEAR(meanAt(*m, face, samples), cov(*m, face), 2e-3);
    // Corner 0 has UV (0.1, -0.1): clamped to row 0, column 0.
    EXPECT_NEAR(m->coverageAt(Vec3(1e-6, 1e-6, 0)), mask[0], 1e-9);
}

TEST(RegionMask, RotatedFootprintConservesAcrossLevels) {
    // 64 x 64 values under UVs turned by 0.3 rad and reaching past [0, 1]:
    // big nodes take whole cells from the table, small ones clip every cell;
    // children's coverage x area must still sum to the parent's.
    const int h = 64, w = 64;
    const std::vector<float> mask = noise(h, w);
    const Poly face = {Vec3(0, 0, 0), Vec3(1, 0, 0), Vec3(1, 1, 0), Vec3(0, 1, 0)};
    const double c = std::cos(0.3), s = std::sin(0.3);
    std::vector<Vec2> uvs;
    for (const Vec2& p : kUnitUvs) {
        const Vec2 d = 1.2 * (p - Vec2(0.5, 0.5));
        uvs.push_back(Vec2(0.5, 0.5) + Vec2(c * d.x() - s * d.y(), s * d.x() + c * d.y()));
    }
    const auto m = makeMaskRegion(mask, h, w, face, uvs);
    const double root = cov(*m, face);
    double level1 = 0, level3 = 0;
    for (int a = 0; a < 4; ++a) {
        const Poly ca = child(face, a);
        level1 += cov(*m, ca) * area(ca);
        for (int b = 0; b < 4; ++b) {
            for (int d = 0; d < 4; ++d) {
                const Poly q = child(child(ca, b), d);
                level3 += cov(*m, q) * area(q);
            }
        }
    }
    EXPECT_NEAR(level1, root, 1e-14);
    EXPECT_NEAR(level3, root, 1e-14);
    EXPECT_NEAR(root, bruteForce(mask, h, w, face, uvs, face, 400), 2e-3);
}

TEST(RegionMask, BoxAndPixelPathsAgree) {
    // UVs turned by exactly 90 degrees map nodes to boxes (summed-area table);
    // turned by a further 1e-5 they do not (pixel-by-pixel: past the float32
    // tolerance of the box test). Coverage moves by O(1e-5) at most.
    const int h = 8, w = 8;
    const std::vector<float> mask = noise(h, w);
    const Poly root = rect(0, 0, 1, 1);
    auto uvsTurned = [](double angle) {
        std::vector<Vec2> uv;
        for (const Vec2& p : kUnitUvs) {
            const Vec2 d = p - Vec2(0.5, 0.5);
            uv.push_back(Vec2(0.5, 0.5) + Vec2(std::cos(angle) * d.x() - std::sin(angle) * d.y(),
                                               std::sin(angle) * d.x() + std::cos(angle) * d.y()));
        }
        return uv;
    };
    std::vector<Vec2> exact90 = {{1, 0}, {1, 1}, {0, 1}, {0, 0}};  // (u, v) = (1 - y, x)
    const auto box = makeMaskRegion(mask, h, w, root, exact90);
    const auto pix = makeMaskRegion(mask, h, w, root, uvsTurned(kPi / 2 + 1e-5));
    for (int k = 0; k < 4; ++k) {
        for (int g = 0; g < 4; ++g) {
            const Poly q = child(child(root, k), g);
            EXPECT_NEAR(cov(*box, q), cov(*pix, q), 1e-5) << k << "." << g;
        }
    }
    // Under the 90 degree map node [0, 0.25]^2 is u in [0.75, 1], v in [0, 0.25]:
    // the mean of rows 0-1, columns 6-7.
    const double want =
        (mask[0 * 8 + 6] + mask[0 * 8 + 7] + mask[1 * 8 + 6] + mask[1 * 8 + 7]) / 4.0;
    EXPECT_NEAR(cov(*box, rect(0, 0, 0.25, 0.25)), want, 1e-15);
}

// The exact mean of the border-extended mask over world polygon q (convex,
// in the z = 0 plane) under the UV map uv = m * xy + t: q mapped to pixels
// and clipped against every pixel cell (the border cells reaching out to
// +-1e9), value times clipped area summed. Independent of MaskRegion.
double cellByCellMean(const std::vector<float>& mask, int h, int w, const Eigen::Matrix2d& m,
                      const Vec2& t, const Poly& q) {
    std::vector<Vec2> px;
    for (const Vec3& x : q) {
        const Vec2 uv = m * Vec2(x.x(), x.y()) + t;
        px.push_back(Vec2(uv.x() * w, uv.y() * h));
    }
    auto shoelace = [](const std::vector<Vec2>& p) {
        double a = 0;
        for (size_t k = 0; k < p.size(); ++k) {
            const Vec2 &u = p[k], &v = p[(k + 1) % p.size()];
            a += u.x() * v.y() - v.x() * u.y();
        }
        return 0.5 * a;
    };
    // Keeps the part of p with coordinate `axis` >= at (keep_above) or <= at.
    auto clip = [](const std::vector<Vec2>& p, int axis, double at, bool keepAbove) {
        std::vector<Vec2> out;
        for (size_t k = 0; k < p.size(); ++k) {
            const Vec2 &a = p[k], &b = p[(k + 1) % p.size()];
            const double da = keepAbove ? a[axis] - at : at - a[axis];
            const double db = keepAbove ? b[axis] - at : at - b[axis];
            if (da >= 0) out.push_back(a);
            if ((da >= 0) != (db >= 0)) out.push_back(a + (b - a) * (da / (da - db)));
        }
        return out;
    };
    double sum = 0;
    for (int i = 0; i < h; ++i) {
        for (int j = 0; j < w; ++j) {
            std::vector<Vec2> c = px;
            c = clip(c, 0, j == 0 ? -1e9 : j, true);
            c = clip(c, 0, j == w - 1 ? 1e9 : j + 1, false);
            c = clip(c, 1, i == 0 ? -1e9 : i, true);
            c = clip(c, 1, i == h - 1 ? 1e9 : i + 1, false);
            if (c.size() >= 3) sum += mask[i * w + j] * std::abs(shoelace(c));
        }
    }
    return sum / std::abs(shoelace(px));
}

TEST(RegionMask, RotatedFootprintsMatchCellByCellIntegration) {
    // A turned and sheared UV map that reaches outside [0, 1] (border pixels
    // extend): every node's footprint is a rotated polygon, integrated by
    // edge integrals over the summed-area and moment tables. Against the
    // cell-by-cell reference, for nodes down three levels and for random
    // convex quads and triangles inside the face.
    const int h = 11, w = 13;
    const std::vector<float> mask = noise(h, w);
    const Poly face = rect(0, 0, 1, 1);
    Eigen::Matrix2d m;
    m << 1.1 * std::cos(0.3), -0.9 * std::sin(0.3) + 0.2, 1.1 * std::sin(0.3), 0.9 * std::cos(0.3);
    const Vec2 t(-0.12, -0.05);
    std::vector<Vec2> uvs;
    for (const Vec3& x : face) uvs.push_back(m * Vec2(x.x(), x.y()) + t);
    const auto r = makeMaskRegion(mask, h, w, face, uvs);
    std::vector<Poly> queries = {face};
    for (int k = 0; k < 4; ++k) {
        queries.push_back(child(face, k));
        for (int g = 0; g < 4; ++g) queries.push_back(child(child(child(face, k), g), (k + g) % 4));
    }
    uint32_t seed = 7;
    auto next = [&] {
        seed = seed * 1664525u + 1013904223u;
        return (seed >> 8) / double(1 << 24);
    };
    for (int n = 0; n < 40; ++n) {
        // A triangle, or a quad made convex by its corners' order around the centre.
        const double cx = 0.1 + 0.8 * next(), cy = 0.1 + 0.8 * next(), size = 0.02 + 0.3 * next();
        Poly q;
        const int corners = n % 2 == 0 ? 3 : 4;
        for (int k = 0; k < corners; ++k) {
            const double a = 2 * kPi * (k + 0.6 * next()) / corners;
            q.push_back(Vec3(std::clamp(cx + size * std::cos(a), 0.0, 1.0),
                             std::clamp(cy + size * std::sin(a), 0.0, 1.0), 0));
        }
        if (area(q) > 1e-6) queries.push_back(q);
    }
    for (size_t k = 0; k < queries.size(); ++k) {
        EXPECT_NEAR(cov(*r, queries[k]), cellByCellMean(mask, h, w, m, t, queries[k]), 1e-12)
            << "query " << k;
    }
    // A trapezoid face (the Cornell box's back wall is one) under UVs = xy:
    // its nodes are no boxes, and their edges run along pixel lines.
    const Poly trapezoid = {Vec3(0, 0, 0), Vec3(0.97, 0, 0), Vec3(1, 1, 0), Vec3(0, 1, 0)};
    const std::vector<float> big = noise(16, 16);
    std::vector<Vec2> xy;
    for (const Vec3& x : trapezoid) xy.push_back(Vec2(x.x(), x.y()));
    const auto tr = makeMaskRegion(big, 16, 16, trapezoid, xy);
    const Eigen::Matrix2d identity = Eigen::Matrix2d::Identity();
    std::vector<Poly> nodes = {trapezoid};
    for (int k = 0; k < 4; ++k) {
        nodes.push_back(child(trapezoid, k));
        for (int g = 0; g < 4; ++g) nodes.push_back(child(child(trapezoid, k), g));
    }
    for (size_t k = 0; k < nodes.size(); ++k) {
        EXPECT_NEAR(cov(*tr, nodes[k]),
                    cellByCellMean(big, 16, 16, identity, Vec2::Zero(), nodes[k]), 1e-12)
            << "trapezoid node " << k;
    }
}

TEST(RegionMask, Float32UvsOfABoxFaceStayOnePiece) {
    // Blender's UVs are float32: an axis-aligned quad's UVs rounded to float
    // are a parallelogram only to ~1e-7. Its fan triangles still merge into
    // one piece (nodes map to boxes: the summed-area table), and coverage
    // equals that of the exact UVs to the rounding.
    const int h = 64, w = 64;
    const std::vector<float> mask = noise(h, w);
    const Poly face = rect(-0.278, 0, 0.278, 0.5488);
    std::vector<Vec2> rounded;
    for (const Vec2& uv : {Vec2(0.1, 0.3), Vec2(0.7, 0.3), Vec2(0.7, 0.9), Vec2(0.1, 0.9)}) {
        rounded.push_back(Vec2(float(uv.x() + 1.0 / 3), float(uv.y() + 1.0 / 7)));
    }
    const auto m = makeMaskRegion(mask, h, w, face, rounded);
    EXPECT_NE(m->ToString().find("pieces=1,"), std::string::npos) << m->ToString();
    std::vector<Vec2> unrounded;
    for (const Vec2& uv : {Vec2(0.1, 0.3), Vec2(0.7, 0.3), Vec2(0.7, 0.9), Vec2(0.1, 0.9)}) {
        unrounded.push_back(Vec2(uv.x() + 1.0 / 3, uv.y() + 1.0 / 7));
    }
    const auto e = makeMaskRegion(mask, h, w, face, unrounded);
    for (int k = 0; k < 4; ++k) {
        for (int g = 0; g < 4; ++g) {
            const Poly q = child(child(face, k), g);
            EXPECT_NEAR(cov(*m, q), cov(*e, q), 1e-5) << k << "." << g;
        }
    }
}

TEST(RegionMask, UvsOutsideClampToBorder) {
    // 2 x 2 mask, rows bottom first: (a b) at v < 0.5, (c d) above. UVs
    // u in [-1, 1] over the unit face: u < 0 repeats column 0, so column 0
    // weighs 3/4 and column 1 1/4: (3 (a + c) + (b + d)) / 8 = 0.425.
    const std::vector<float> mask = {0.2f, 0.6f, 0.4f, 1.0f};
    const Poly root = rect(0, 0, 1, 1);
    const auto m = makeMaskRegion(mask, 2, 2, root, {{-1, 0}, {1, 0}, {1, 1}, {-1, 1}});
    const double a = mask[0], b = mask[1], c = mask[2], d = mask[3];
    EXPECT_NEAR(cov(*m, root), (3 * (a + c) + (b + d)) / 8, 1e-15);
    // Child 0 maps to u in [-1, 0], v in [0, 0.5]: all pixel a.
    EXPECT_NEAR(cov(*m, child(root, 0)), a, 1e-15);
    // Far outside on both axes: the corner pixel d.
    const auto far = makeMaskRegion(mask, 2, 2, root, {{5, 5}, {9, 5}, {9, 9}, {5, 9}});
    EXPECT_NEAR(cov(*far, root), d, 1e-15);
    // And with a non-box footprint (a triangle node): still the corner pixel.
    const Poly tri = {Vec3(0, 0, 0), Vec3(1, 0, 0), Vec3(0, 1, 0)};
    EXPECT_NEAR(cov(*far, tri), d, 1e-15);
}

TEST(RegionMask, TriangleFace) {
    // Face (0,0,0), (2,0,0), (0,2,0), UVs (0,0), (1,0), (0,1): u = x / 2. Mask
    // 1 x 2 = (1, 0): the face's part u < 0.5 is all but the corner triangle
    // of legs 0.5 in UV: (0.5 - 0.125) / 0.5 = 0.75.
    const Poly face = {Vec3(0, 0, 0), Vec3(2, 0, 0), Vec3(0, 2, 0)};
    const auto m = makeMaskRegion({1.0f, 0.0f}, 1, 2, face, {{0, 0}, {1, 0}, {0, 1}});
    EXPECT_NEAR(cov(*m, face), 0.75, 1e-15);
    // Children: corner 0, corner 1 (x >= 1, u >= 0.5), corner 2, centre (x <= 1).
    const double want[4] = {1, 0, 1, 1};
    for (int k = 0; k < 4; ++k) EXPECT_NEAR(cov(*m, child(face, k)), want[k], 1e-15) << k;
}

TEST(RegionMask, ConcaveFaceIsNotFanned) {
    // The L face listed from corner (2, 1), which does not see corner (1, 2):
    // its fan would fold over itself. UV = xy / 2, mask (1, 0): lit where x < 1.
    const std::vector<Vec2> order = {{2, 1}, {1, 1}, {1, 2}, {0, 2}, {0, 0}, {2, 0}};
    Poly face;
    std::vector<Vec2> uvs;
    for (const Vec2& p : order) {
        face.push_back(Vec3(p.x(), p.y(), 0));
        uvs.push_back(p / 2);
    }
    // All ones: the L fills 3 of the 4 of [0, 2]^2 and nothing of the notch
    // [1, 2]^2 (a fan from (2, 1) would count area 4, part of it in the notch).
    const auto ones = makeMaskRegion({1.0f, 1.0f}, 1, 2, face, uvs);
    EXPECT_NEAR(cov(*ones, rect(0, 0, 2, 2)), 0.75, 1e-15);
    EXPECT_NEAR(cov(*ones, rect(1, 1, 2, 2)), 0.0, 1e-15);
    const auto m = makeMaskRegion({1.0f, 0.0f}, 1, 2, face, uvs);
    // [0, 2]^2: lit part of the L is [0, 1] x [0, 2], area 2 of the node's 4.
    EXPECT_NEAR(cov(*m, rect(0, 0, 2, 2)), 0.5, 1e-15);
    EXPECT_NEAR(cov(*m, rect(0, 1, 1, 2)), 1.0, 1e-15);
    EXPECT_NEAR(cov(*m, rect(1, 0, 2, 1)), 0.0, 1e-15);
}

TEST(RegionMask, HasNoPieces) {
    const auto m = makeMaskRegion({0.5f}, 1, 1, rect(0, 0, 1, 1), kUnitUvs);
    const Poly q = rect(0, 0, 1, 1);
    int calls = 0;
    auto count = [](void* context, const Vec3*, int) { ++*static_cast<int*>(context); };
    EXPECT_FALSE(m->forEachPiece(q.data(), 4, count, &calls));
    EXPECT_EQ(calls, 0);
}

TEST(RegionMask, BadInputThrows) {
    const Poly root = rect(0, 0, 1, 1);
    const std::vector<float> ok(4, 0.5f);
    EXPECT_NO_THROW(makeMaskRegion(ok, 2, 2, root, kUnitUvs));
    EXPECT_THROW(makeMaskRegion({0.5f, std::nanf(""), 0.5f, 0.5f}, 2, 2, root, kUnitUvs),
                 InvalidInput);
    EXPECT_THROW(makeMaskRegion({0.5f, 1.5f, 0.5f, 0.5f}, 2, 2, root, kUnitUvs), InvalidInput);
    EXPECT_THROW(makeMaskRegion({0.5f, -0.1f, 0.5f, 0.5f}, 2, 2, root, kUnitUvs), InvalidInput);
    EXPECT_THROW(makeMaskRegion(ok, 2, 3, root, kUnitUvs), InvalidInput);  // size mismatch
    EXPECT_THROW(makeMaskRegion(ok, 0, 4, root, kUnitUvs), InvalidInput);
    EXPECT_THROW(makeMaskRegion(ok, 2, 2, root, {{0, 0}, {1, 0}, {1, 1}}), InvalidInput);
    EXPECT_THROW(makeMaskRegion(ok, 2, 2, {root[0], root[1]}, {{0, 0}, {1, 0}}), InvalidInput);
    // Degenerate UVs: all one point; all on a line; one triangle flat.
    EXPECT_THROW(makeMaskRegion(ok, 2, 2, root, {{0.3, 0.3}, {0.3, 0.3}, {0.3, 0.3}, {0.3, 0.3}}),
                 InvalidInput);
    EXPECT_THROW(makeMaskRegion(ok, 2, 2, root, {{0, 0}, {0.5, 0.5}, {1, 1}, {0.2, 0.2}}),
                 InvalidInput);
    EXPECT_THROW(makeMaskRegion(ok, 2, 2, root, {{0, 0}, {1, 0}, {2, 0}, {0, 1}}), InvalidInput);
    Poly bad = root;
    bad[2].x() = std::nan("");
    EXPECT_THROW(makeMaskRegion(ok, 2, 2, bad, kUnitUvs), InvalidInput);
    const Poly flat = {Vec3(0, 0, 0), Vec3(1, 0, 0), Vec3(2, 0, 0), Vec3(3, 0, 0)};
    EXPECT_THROW(makeMaskRegion(ok, 2, 2, flat, kUnitUvs), InvalidInput);
}

}  // namespace
}  // namespace hirad
