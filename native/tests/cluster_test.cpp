// The cluster hierarchy: the rules stated in native/src/cluster.h and
// visibility.h (BoxTree).
#include "cluster.h"

#include <gtest/gtest.h>

#include <cmath>
#include <memory>
#include <random>
#include <vector>

#include "hirad/obj_io.h"
#include "hirad/solver.h"
#include "visibility.h"

namespace hirad {
namespace {

// A unit square in the plane with normal n (one of the axes, either sign),
// centred at c.
Element square(const Vec3& c, const Vec3& n, double side = 1.0) {
    Vec3 u = std::abs(n.x()) > 0.5 ? Vec3::UnitY() : Vec3::UnitX();
    Vec3 v = n.cross(u);
    u = v.cross(n);
    Element e;
    e.numCorners = 4;
    const double h = 0.5 * side;
    e.corners[0] = c - h * u - h * v;
    e.corners[1] = c + h * u - h * v;
    e.corners[2] = c + h * u + h * v;
    e.corners[3] = c - h * u + h * v;
    updateGeometry(e);
    e.reflectance = Rgbf::Constant(0.5f);
    return e;
}

std::unique_ptr<SolverState> stateOf(const std::vector<Element>& roots) {
    auto s = std::make_unique<SolverState>();
    s->elements = roots;
    s->numRoots = static_cast<int>(roots.size());
    return s;
}

// The cluster of four roots above z = 5 (the tests' sources at z = 10), or -1.
int upperFour(const SolverState& s) {
    for (size_t c = 0; c < s.clusters.size(); ++c) {
        if (s.clusters[c].numRoots == 4 && s.clusters[c].centroid.z() > 5) return int(c);
    }
    return -1;
}

TEST(BoxTreeTest, EveryBoxOnceAndNodesAfterTheirParents) {
    std::mt19937 rng(3);
    std::uniform_real_distribution<float> u(0, 10);
    for (int n : {1, 2, 3, 17, 1000}) {
        std::vector<std::array<float, 6>> boxes(n);
        for (auto& b : boxes) {
            for (int a = 0; a < 3; ++a) {
                b[a] = u(rng);
                b[3 + a] = b[a] + 0.1f;
            }
        }
        const BoxTree tree = buildBoxTree(boxes, 4);
        std::vector<int> seen(n, 0), parent(tree.nodes.size(), -1);
        for (size_t k = 0; k < tree.nodes.size(); ++k) {
            const BoxTree::Node& node = tree.nodes[k];
            EXPECT_GE(node.count, n == 1 ? 1 : 2) << "node " << k;
            for (int i = node.first; i < node.first + node.count; ++i) {
                const int item = tree.items[i];
                if (item >= 0) {
                    ++seen[item];
                } else {
                    EXPECT_GT(~item, static_cast<int>(k)) << "a child node comes after its parent";
                    EXPECT_EQ(parent[~item], -1) << "one parent per node";
                    parent[~item] = static_cast<int>(k);
                }
            }
        }
        for (int i = 0; i < n; ++i) EXPECT_EQ(seen[i], 1) << "box " << i << " of " << n;
        for (size_t k = 1; k < tree.nodes.size(); ++k) EXPECT_GE(parent[k], 0);
    }
}

TEST(ClusterTest, ProjectedAreaIsExactForCoplanarPatches) {
    // Nine unit squares of a 3 x 3 wall facing +z: the cluster's projected
    // area toward w is 9 max(0, w.z), as for one 3 x 3 patch.
    std::vector<Element> roots;
    for (int i = 0; i < 3; ++i) {
        for (int j = 0; j < 3; ++j) roots.push_back(square(Vec3(i, j, 0), Vec3::UnitZ()));
    }
    auto state = stateOf(roots);
    SolverState& s = *state;
    buildClusters(s);
    ASSERT_FALSE(s.clusters.empty());
    EXPECT_NEAR(s.clusters[0].area, 9.0, 1e-12);
    EXPECT_NEAR(orientationUncertainty(s, ~0), 0.0, 1e-12);
    for (const Vec3& w : {Vec3(0, 0, 1), Vec3(0.6, 0, 0.8), Vec3(0, 0.8, -0.6), Vec3(1, 0, 0)}) {
        EXPECT_NEAR(projectedArea(s, ~0, w), 9.0 * std::max(0.0, w.z()), 1e-9) << w.transpose();
    }
}

TEST(ClusterTest, ProjectedAreaOfABoxIsNeverBelowTheTruth) {
    // The six outward faces of a unit cube: the true projected area toward w
    // is |w.x| + |w.y| + |w.z|, in [1, sqrt(3)]; the model gives sqrt(3)
    // (cluster.h: at most 73% above, never below).
    std::vector<Element> roots;
    for (int a = 0; a < 3; ++a) {
        for (int sign : {-1, 1}) {
            Vec3 n = Vec3::Zero();
            n[a] = sign;
            roots.push_back(square(0.5 * n, n));
        }
    }
    auto state = stateOf(roots);
    SolverState& s = *state;
    buildClusters(s);
    EXPECT_NEAR(orientationUncertainty(s, ~0), 1.0, 1e-12);
    std::mt19937 rng(5);
    std::normal_distribution<double> g;
    for (int k = 0; k < 100; ++k) {
        const Vec3 w = Vec3(g(rng), g(rng), g(rng)).normalized();
        const double truth = w.cwiseAbs().sum();
        const double model = projectedArea(s, ~0, w);
        EXPECT_GE(model, truth - 1e-9);
        EXPECT_LE(model, 1.7321 * truth);
    }
}

TEST(ClusterTest, GeometryAndRootRangesAddUp) {
    std::vector<Element> roots;
    for (int i = 0; i < 40; ++i) {
        roots.push_back(
            square(Vec3(i % 7, i / 7, 0.1 * i), Vec3(0, 0, i % 2 ? 1 : -1), 0.5 + 0.01 * i));
        roots.back().contact = i % 9 == 4;  // something stands on it
    }
    auto state = stateOf(roots);
    SolverState& s = *state;
    buildClusters(s);
    ASSERT_EQ(s.rootCluster.size(), roots.size());
    double total = 0;
    for (const Element& e : roots) total += e.area;
    EXPECT_NEAR(s.clusters[0].area, total, 1e-9);
    EXPECT_EQ(s.clusters[0].numRoots, 40);
    for (size_t c = 0; c < s.clusters.size(); ++c) {
        const Cluster& cl = s.clusters[c];
        double area = 0;
        for (int k = cl.firstRoot; k < cl.firstRoot + cl.numRoots; ++k) {
            const Element& e = s.elements[s.clusterRoots[k]];
            area += e.area;
            // Every patch lies inside the cluster's sphere.
            for (int j = 0; j < e.numCorners; ++j) {
                EXPECT_LE((e.corners[j] - cl.centroid).norm(), cl.radius + 1e-9);
            }
        }
        EXPECT_NEAR(area, cl.area, 1e-9) << "cluster " << c;
        // A cluster is in contact when any of its patches is (it may then
        // not receive as a whole).
        bool contact = false;
        for (int k = cl.firstRoot; k < cl.firstRoot + cl.numRoots; ++k) {
            contact = contact || s.elements[s.clusterRoots[k]].contact;
        }
        EXPECT_EQ(cl.contact, contact) << "cluster " << c;
        EXPECT_NEAR(s.clusterRootArea[cl.firstRoot + cl.numRoots] - s.clusterRootArea[cl.firstRoot],
                    cl.area, 1e-9);
    }
    // Each root's parent cluster holds it in its range.
    for (int r = 0; r < s.numRoots; ++r) {
        const Cluster& cl = s.clusters[s.rootCluster[r]];
        bool found = false;
        for (int k = cl.firstRoot; k < cl.firstRoot + cl.numRoots; ++k)
            found |= s.clusterRoots[k] == r;
        EXPECT_TRUE(found) << "root " << r;
    }
}

TEST(ClusterTest, LinkFormFactorIsThePointFormFactorFromAfar) {
    // A small square facing four others 10 away (more roots than a BVH leaf
    // holds, so the four get a cluster of their own): the patch <- cluster
    // form factor is the point form factor A cos cos / (pi d^2) of the four.
    std::vector<Element> roots = {square(Vec3(0, 0, 0), Vec3::UnitZ(), 0.1)};
    for (int i = 0; i < 2; ++i) {
        for (int j = 0; j < 2; ++j) {
            roots.push_back(square(Vec3(0.2 * i, 0.2 * j, 10), -Vec3::UnitZ(), 0.1));
        }
    }
    auto state = stateOf(roots);
    SolverState& s = *state;
    s.settings.visibilityRays = 0;
    buildClusters(s);
    const int upper = upperFour(s);
    ASSERT_GE(upper, 0);
    Link l;
    RayCounter rays;
    ASSERT_TRUE(makeClusterLink(s, 0, ~upper, l, rays));
    const Vec3 d = s.clusters[upper].centroid - roots[0].centroid;
    const double cosine = 10.0 / d.norm();
    const double expected = 0.04 * cosine * cosine / (M_PI * d.squaredNorm());
    EXPECT_NEAR(l.formFactor, expected, 1e-6 * expected);
    EXPECT_EQ(l.visibility, 1.0f);
    EXPECT_GT(l.receiverVariation, 0.0f);  // the kernel's spread over the spheres
    // A patch wholly behind the receiver's plane: no link.
    roots.push_back(square(Vec3(0, 0, -5), Vec3::UnitZ(), 0.1));
    auto other = stateOf(roots);
    SolverState& t = *other;
    buildClusters(t);
    EXPECT_FALSE(makeClusterLink(t, 0, 5, l, rays));
}

TEST(ClusterTest, LeafVisibilityFollowsTheSourcesLight) {
    // A small square under a cluster of four, two of them behind a blocker
    // (the ones at x = +1: a ray to them crosses z = 5 at x = 0.5, where the
    // blocker is; to the others at x = -0.5). The link's rays spread over
    // all four patches: about half arrive. The leaf's rays go where the
    // light is: none arrive when the blocked two are the bright ones, all
    // when they are the dark ones.
    std::vector<Element> roots = {square(Vec3(0, 0, 0), Vec3::UnitZ(), 0.1)};
    for (double x : {-1.0, 1.0}) {
        for (double y : {-0.2, 0.2}) roots.push_back(square(Vec3(x, y, 10), -Vec3::UnitZ(), 0.3));
    }
    auto state = stateOf(roots);
    SolverState& s = *state;
    s.settings.visibilityRays = 16;
    s.rayOffset = 1e-6;
    std::vector<std::array<Vec3, 3>> triangles;
    const Vec3 b0(0.2, -2, 5), b1(2, -2, 5), b2(2, 2, 5), b3(0.2, 2, 5);  // the blocker
    triangles.push_back({b0, b1, b2});
    triangles.push_back({b0, b2, b3});
    s.visibility = makeEmbreeVisibility(triangles);
    buildClusters(s);
    const int upper = upperFour(s);
    ASSERT_GE(upper, 0);
    Link l;
    RayCounter rays;
    ASSERT_TRUE(makeClusterLink(s, 0, ~upper, l, rays));
    EXPECT_GT(l.visibility, 0.25f);
    EXPECT_LT(l.visibility, 0.75f);
    for (bool blockedBright : {true, false}) {
        std::vector<float> light(s.elements.size(), 0.0f);
        for (int r = 1; r < 5; ++r) {
            const bool blocked = s.elements[r].centroid.x() > 0;
            light[r] = blocked == blockedBright ? float(s.elements[r].area) : 0.0f;
        }
        std::vector<double> rootLight(s.clusterRoots.size() + 1, 0.0);
        for (size_t k = 0; k < s.clusterRoots.size(); ++k) {
            rootLight[k + 1] = rootLight[k] + light[s.clusterRoots[k]];
        }
        SplitMix64 rng{7};
        const double v =
            leafSourceVisibility(s, s.elements[0], ~upper, light, rootLight, 16, rng, rays);
        EXPECT_EQ(v, blockedBright ? 0.0 : 1.0);
    }
    // A source that sends nothing: no estimate.
    std::vector<float> dark(s.elements.size(), 0.0f);
    std::vector<double> none(s.clusterRoots.size() + 1, 0.0);
    SplitMix64 rng{7};
    EXPECT_EQ(leafSourceVisibility(s, s.elements[0], ~upper, dark, none, 16, rng, rays), -1.0);
}

TEST(ClusterTest, SphereVariation) {
    EXPECT_TRUE(std::isinf(sphereVariation(1.0, 1.0)));
    EXPECT_NEAR(sphereVariation(3.0, 1.0), 3.0, 1e-12);  // (4/2)^2 - 1
    EXPECT_NEAR(sphereVariation(1e6, 1.0), 4e-6, 1e-9);
}

TEST(ClusterTest, WantsClusters) {
    SolverSettings s;
    EXPECT_FALSE(wantsClusters(s, SolverSettings::autoClusterPatches()));
    EXPECT_TRUE(wantsClusters(s, SolverSettings::autoClusterPatches() + 1));
    s.clustering = Clustering::kOn;
    EXPECT_TRUE(wantsClusters(s, 2));
    EXPECT_FALSE(wantsClusters(s, 1));
    s.clustering = Clustering::kOff;
    EXPECT_FALSE(wantsClusters(s, 1000000));
}

// The solver with clustering on, end to end (also what the sanitizer build
// runs): the Cornell box against the unclustered solve, and an AR light added
// and removed.
TEST(ClusteredSolve, CornellBoxMatchesUnclusteredAndUpdatesReturn) {
    Scene scene;
    loadObj(std::string(HIRAD_SCENES_DIR) + "/cornell_box.obj", scene);
    SolverSettings settings;
    settings.bfEpsilon = 3e-3;
    settings.clustering = Clustering::kOff;
    Solver plain(scene, settings);
    plain.solve();
    settings.clustering = Clustering::kOn;
    Solver clustered(scene, settings);
    clustered.solve();
    EXPECT_GT(clustered.stats().clusters, 0);
    // Area-weighted relative L2 of the face radiosities; measured 0.12%
    // (tests/python/test_clustering.py).
    auto error = [&](const std::vector<Rgb>& a, const std::vector<Rgb>& b) {
        double num = 0, den = 0;
        std::vector<double> area(scene.numFaces(), 0.0);
        for (const ElementInfo& e : plain.elementInfo()) {
            if (e.parent < 0) area[e.face] += e.area;
        }
        for (int f = 0; f < scene.numFaces(); ++f) {
            num += area[f] * (a[f] - b[f]).square().sum();
            den += area[f] * b[f].square().sum();
        }
        return std::sqrt(num / den);
    };
    const std::vector<Rgb> base = clustered.faceRadiosity();
    EXPECT_LT(error(base, plain.faceRadiosity()), 5e-3);
    // A quad light on the back wall (z = 559.2), added and removed by AR.
    int back = -1;
    for (int f = 0; f < scene.numFaces(); ++f) {
        bool onBack = scene.faceSize(f) == 4;
        for (int k = 0; k < scene.faceSize(f); ++k) {
            onBack = onBack && std::abs(scene.vertex(scene.faceVertex(f, k)).z() - 559.2) < 1e-6;
        }
        if (onBack) back = f;
    }
    ASSERT_GE(back, 0);
    const std::vector<Vec3> quad = {Vec3(150, 150, 559.2), Vec3(420, 120, 559.2),
                                    Vec3(380, 330, 559.2), Vec3(180, 300, 559.2)};
    const int light = clustered.addLight(back, quad, Rgb(8, 8, 6), UpdateMethod::kAR);
    EXPECT_GT(clustered.stats().linksAdded, 0);
    const std::vector<Rgb> lit = clustered.faceRadiosity();
    EXPECT_GT(error(lit, base), 0.5);  // the light matters
    clustered.removeLight(light, UpdateMethod::kAR);
    EXPECT_LT(error(clustered.faceRadiosity(), base), 5e-3);  // measured 4e-4
}

}  // namespace
}  // namespace hirad
