#include "cluster.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <limits>

namespace hirad {

namespace {

// Root patches per BVH leaf: at most this many sit side by side under one
// cluster (Embree's builder decides by its SAH).
constexpr int kMaxRootsPerLeaf = 4;

double elementRadius(const Element& e) {
    double r2 = 0;
    for (int k = 0; k < e.numCorners; ++k) {
        r2 = std::max(r2, (e.corners[k] - e.centroid).squaredNorm());
    }
    return std::sqrt(r2);
}

// Collects the root patches under cluster c into s.clusterRoots, depth first,
// so that every cluster's roots are one contiguous range.
void collectRoots(SolverState& s, int c) {
    // Recursion depth is the BVH's (at most 64).
    Cluster& cl = s.clusters[c];
    cl.firstRoot = static_cast<int>(s.clusterRoots.size());
    for (int k = cl.firstChild; k < cl.firstChild + cl.numChildren; ++k) {
        const int child = s.clusterChildren[k];
        if (isCluster(child)) {
            collectRoots(s, ~child);
        } else {
            s.clusterRoots.push_back(child);
        }
    }
    s.clusters[c].numRoots = static_cast<int>(s.clusterRoots.size()) - s.clusters[c].firstRoot;
}

}  // namespace

bool wantsClusters(const SolverSettings& settings, int numRoots) {
    if (numRoots < 2) return false;
    switch (settings.clustering) {
        case Clustering::kOn:
            return true;
        case Clustering::kOff:
            return false;
        case Clustering::kAuto:
            break;
    }
    return numRoots > SolverSettings::autoClusterPatches();
}

void buildClusters(SolverState& s) {
    s.clusters.clear();
    s.clusterChildren.clear();
    s.clusterRoots.clear();
    s.clusterRootArea.clear();
    s.clusterRootShapes.clear();
    s.rootCluster.assign(s.numRoots, -1);
    s.rootPosition.clear();
    s.clusterLinks.clear();
    if (s.numRoots < 2) return;

    std::vector<std::array<float, 6>> boxes(s.numRoots);
    for (int r = 0; r < s.numRoots; ++r) {
        const Element& e = s.elements[r];
        Vec3 lo = e.corners[0], hi = e.corners[0];
        for (int k = 1; k < e.numCorners; ++k) {
            lo = lo.cwiseMin(e.corners[k]);
            hi = hi.cwiseMax(e.corners[k]);
        }
        for (int a = 0; a < 3; ++a) {
            boxes[r][a] = float(lo[a]);
            boxes[r][3 + a] = float(hi[a]);
        }
    }
    const BoxTree tree = buildBoxTree(boxes, kMaxRootsPerLeaf);
    s.clusters.resize(tree.nodes.size());
    s.clusterChildren = tree.items;  // the tree's item encoding is the node-id encoding
    for (size_t c = 0; c < tree.nodes.size(); ++c) {
        Cluster& cl = s.clusters[c];
        cl.firstChild = tree.nodes[c].first;
        cl.numChildren = tree.nodes[c].count;
        for (int k = cl.firstChild; k < cl.firstChild + cl.numChildren; ++k) {
            const int child = s.clusterChildren[k];
            if (isCluster(child)) {
                s.clusters[~child].parent = static_cast<int>(c);
            } else {
                s.rootCluster[child] = static_cast<int>(c);
            }
        }
    }
    collectRoots(s, 0);
    s.clusterRootArea.assign(s.clusterRoots.size() + 1, 0.0);
    s.clusterRootShapes.resize(s.clusterRoots.size());
    s.rootPosition.assign(s.numRoots, -1);
    for (size_t k = 0; k < s.clusterRoots.size(); ++k) {
        s.rootPosition[s.clusterRoots[k]] = static_cast<int>(k);
        const Element& e = s.elements[s.clusterRoots[k]];
        s.clusterRootArea[k + 1] = s.clusterRootArea[k] + e.area;
        SolverState::RootShape& shape = s.clusterRootShapes[k];
        shape.numCorners = e.numCorners;
        for (int c = 0; c < 4; ++c) {
            const Vec3& p = e.corners[std::min(c, e.numCorners - 1)];
            for (int a = 0; a < 3; ++a) shape.corners[c][a] = float(p[a]);
        }
        for (int a = 0; a < 3; ++a) shape.normal[a] = float(e.normal[a]);
    }

    // Geometry, children first (a cluster comes after its parent).
    for (int c = static_cast<int>(s.clusters.size()) - 1; c >= 0; --c) {
        Cluster& cl = s.clusters[c];
        cl.area = 0;
        cl.centroid = Vec3::Zero();
        cl.areaNormal = Vec3::Zero();
        cl.normalSpread = SymmetricMatrix3f();
        cl.reflectance = Rgbf::Zero();
        cl.contact = false;
        for (int k = cl.firstChild; k < cl.firstChild + cl.numChildren; ++k) {
            const int child = s.clusterChildren[k];
            if (isCluster(child)) {
                const Cluster& cc = s.clusters[~child];
                cl.area += cc.area;
                cl.centroid += cc.area * cc.centroid;
                cl.areaNormal += cc.areaNormal;
                cl.normalSpread += cc.normalSpread;
                cl.reflectance = cl.reflectance.max(cc.reflectance);
                cl.contact = cl.contact || cc.contact;
            } else {
                const Element& e = s.elements[child];
                cl.area += e.area;
                cl.centroid += e.area * e.centroid;
                cl.areaNormal += e.area * e.normal;
                cl.normalSpread.addOuter(e.area, e.normal);
                cl.reflectance = cl.reflectance.max(e.reflectance);
                cl.contact = cl.contact || e.contact;
            }
        }
        cl.centroid = cl.area > 0 ? Vec3(cl.centroid / cl.area) : Vec3::Zero();
        cl.orientationUncertainty =
            float(cl.area > 0 ? std::clamp(1.0 - cl.areaNormal.norm() / cl.area, 0.0, 1.0) : 0.0);
        const double nn = cl.areaNormal.norm();
        double thickness = 0, minCosine = nn > 0 ? 1.0 : -1.0;
        if (nn > 0) {
            const Vec3 axis = cl.areaNormal / nn;
            for (int k = cl.firstRoot; k < cl.firstRoot + cl.numRoots; ++k) {
                const Element& e = s.elements[s.clusterRoots[k]];
                minCosine = std::min(minCosine, e.normal.dot(axis));
                for (int j = 0; j < e.numCorners; ++j) {
                    thickness =
                        std::max(thickness, std::abs((e.corners[j] - cl.centroid).dot(axis)));
                }
            }
        }
        cl.thickness = float(thickness);
        cl.minNormalCosine = float(minCosine);
        cl.radius = 0;
        for (int k = cl.firstChild; k < cl.firstChild + cl.numChildren; ++k) {
            const int child = s.clusterChildren[k];
            cl.radius = std::max(
                cl.radius, (nodeCentroid(s, child) - cl.centroid).norm() + nodeRadius(s, child));
        }
    }
    s.clusterLinks.assign(s.clusters.size(), {});
    pullClusters(s);
}

double nodeArea(const SolverState& s, int node) {
    return isCluster(node) ? s.clusters[~node].area : s.elements[node].area;
}

Vec3 nodeCentroid(const SolverState& s, int node) {
    return isCluster(node) ? s.clusters[~node].centroid : s.elements[node].centroid;
}

double nodeRadius(const SolverState& s, int node) {
    return isCluster(node) ? s.clusters[~node].radius : elementRadius(s.elements[node]);
}

const Rgb& nodeRadiosity(const SolverState& s, int node) {
    return isCluster(node) ? s.clusters[~node].radiosity : s.elements[node].radiosity;
}

const Rgbf& nodeReflectance(const SolverState& s, int node) {
    return isCluster(node) ? s.clusters[~node].reflectance : s.elements[node].reflectance;
}

std::vector<Link>& nodeLinks(SolverState& s, int node) {
    return isCluster(node) ? s.clusterLinks[~node] : s.links[node];
}

const std::vector<Link>& nodeLinks(const SolverState& s, int node) {
    return isCluster(node) ? s.clusterLinks[~node] : s.links[node];
}

int nodeChildren(const SolverState& s, int node, int* out) {
    if (isCluster(node)) {
        const Cluster& c = s.clusters[~node];
        for (int k = 0; k < c.numChildren; ++k) out[k] = s.clusterChildren[c.firstChild + k];
        return c.numChildren;
    }
    const Element& e = s.elements[node];
    if (e.leaf()) return 0;
    for (int k = 0; k < 4; ++k) out[k] = e.firstChild + k;
    return 4;
}

double projectedArea(const SolverState& s, int node, const Vec3& w) {
    if (!isCluster(node)) {
        const Element& e = s.elements[node];
        return e.area * std::max(0.0, e.normal.dot(w));
    }
    const Cluster& c = s.clusters[~node];
    const double absPart = std::sqrt(std::max(0.0, c.area * c.normalSpread.quadratic(w)));
    return std::max(0.0, 0.5 * (c.areaNormal.dot(w) + absPart));
}

double orientationUncertainty(const SolverState& s, int node) {
    if (!isCluster(node)) return 0.0;
    return s.clusters[~node].orientationUncertainty;
}

double sphereVariation(double distance, double radii) {
    if (distance <= radii) return std::numeric_limits<double>::infinity();
    const double q = (distance + radii) / (distance - radii);
    return q * q - 1.0;
}

namespace {

// A point on the node for shadow sample (u, a, b) in [0,1)^3 and the normal
// there: on a cluster, the root patch at area fraction u of its range, then
// point (a, b) on it; on an element, point (a, b).
// The position in clusterRoots of cluster c's root at fraction u in [0, 1)
// of `prefix` (prefix sums over clusterRoots, as clusterRootArea), and in
// `within` where u falls inside that root's share, in [0, 1].
int rootAt(const Cluster& c, const std::vector<double>& prefix, double u, double* within) {
    const double* first = prefix.data() + c.firstRoot;
    const double target = first[0] + u * (first[c.numRoots] - first[0]);
    const int k =
        static_cast<int>(std::upper_bound(first + 1, first + c.numRoots, target) - (first + 1));
    if (within) {
        const double width = first[k + 1] - first[k];
        *within = width > 0 ? std::clamp((target - first[k]) / width, 0.0, 1.0) : 0.5;
    }
    return c.firstRoot + k;
}

void samplePoint(const SolverState& s, int node, double u, double a, double b, Vec3& x, Vec3& n) {
    if (!isCluster(node)) {
        const Element& el = s.elements[node];
        x = elementPoint(el, a, b);
        n = el.normal;
        return;
    }
    const SolverState::RootShape& r =
        s.clusterRootShapes[rootAt(s.clusters[~node], s.clusterRootArea, u, nullptr)];
    auto corner = [&](int k) { return Vec3(r.corners[k][0], r.corners[k][1], r.corners[k][2]); };
    // As elementPoint: bilinear on quads, the area-preserving warp on triangles.
    if (r.numCorners == 4) {
        x = (1 - a) * (1 - b) * corner(0) + a * (1 - b) * corner(1) + a * b * corner(2) +
            (1 - a) * b * corner(3);
    } else {
        const double q = std::sqrt(a);
        x = (1 - q) * corner(0) + q * (1 - b) * corner(1) + q * b * corner(2);
    }
    n = Vec3(r.normal[0], r.normal[1], r.normal[2]);
}

// False when sphere (c, r) lies wholly behind the plane of element e.
bool inFrontOf(const Element& e, const Vec3& c, double r) {
    return (c - e.centroid).dot(e.normal) > -r;
}

}  // namespace

bool makeClusterLink(const SolverState& s, int receiver, int source, Link& out, RayCounter& rays) {
    const Vec3 cr = nodeCentroid(s, receiver), cs = nodeCentroid(s, source);
    const double rr = nodeRadius(s, receiver), rs = nodeRadius(s, source);
    if (!isCluster(receiver) && !inFrontOf(s.elements[receiver], cs, rs)) return false;
    if (!isCluster(source) && !inFrontOf(s.elements[source], cr, rr)) return false;
    out = Link{};
    out.source = source;
    if (receiver == source) {
        // A cluster's own interreflection: carried by its children's links.
        out.formFactor = 0;
        out.visibility = 1;
        out.receiverVariation = out.sourceVariation = std::numeric_limits<float>::infinity();
        return true;
    }
    const Vec3 d = cs - cr;
    const double dist = d.norm();
    const double spread = sphereVariation(dist, rr + rs);
    if (dist > 0 && std::isfinite(spread)) {
        const Vec3 w = d / dist;
        const double f = projectedArea(s, source, -w) * projectedArea(s, receiver, w) /
                         (M_PI * dist * dist * nodeArea(s, receiver));
        out.formFactor = float(std::min(f, 1.0));
    }
    out.receiverVariation = float(spread + orientationUncertainty(s, receiver));
    out.sourceVariation = float(spread + orientationUncertainty(s, source));

    const int n = s.settings.visibilityRays;
    out.visibility = 1;
    if (n == 0) return true;
    SplitMix64 rng = linkRng(s.settings.seed, 0xD1B54A32D192ED03ull, receiver, source);
    double ra[1024], rb[1024], sa[1024], sb[1024];
    nRooks(rng, n, ra, rb);
    nRooks(rng, n, sa, sb);
    Vec3 origins[1024], targets[1024];
    std::uint8_t open[1024];
    int valid = 0;
    for (int i = 0; i < n; ++i) {
        Vec3 x, nx, y, ny;
        samplePoint(s, receiver, (i + rng.uniform()) / n, ra[i], rb[i], x, nx);
        samplePoint(s, source, (n - 1 - i + rng.uniform()) / n, sa[i], sb[i], y, ny);
        const Vec3 xy = y - x;
        if (xy.dot(nx) <= 0 || xy.dot(ny) >= 0) continue;
        origins[valid] = x + s.rayOffset * nx;
        targets[valid] = y + s.rayOffset * ny;
        ++valid;
    }
    if (valid == 0) {
        // No sampled pair faces: little or nothing passes, but unsure.
        out.visibility = 0;
        out.horizon = true;
        return true;
    }
    castShadowRays(*s.visibility, origins, targets, valid, open, rays);
    int unblocked = 0;
    for (int i = 0; i < valid; ++i) unblocked += open[i];
    out.visibility = float(double(unblocked) / valid);
    return true;
}

double leafSourceVisibility(const SolverState& s, const Element& leaf, int source,
                            const std::vector<float>& light, const std::vector<double>& rootLight,
                            int samples, SplitMix64& rng, RayCounter& rays, bool overLeaf) {
    constexpr int kMax = 256;
    samples = std::min(samples, kMax);
    if (isCluster(source)) {
        const Cluster& c = s.clusters[~source];
        if (!(rootLight[c.firstRoot + c.numRoots] - rootLight[c.firstRoot] > 0)) return -1;
    }
    // The points on the parts (a, b) and the light fractions (u) in strata
    // of their own, shuffled against each other: u in order beside a in order
    // kept the samples on each part of the source to one strip of it (the
    // first quarter of the rays, all on the first of four children, had a in
    // [0, 1/4)), and a shadow across the parts was then seen through strips.
    double a[kMax], b[kMax], fraction[kMax], unused[kMax];
    nRooks(rng, samples, a, b);
    nRooks(rng, samples, unused, fraction);
    // The rays' starts on the leaf, in strata of their own.
    double la[kMax], lb[kMax];
    if (overLeaf) nRooks(rng, samples, la, lb);
    Vec3 origins[kMax], targets[kMax];
    double weight[kMax];
    std::uint8_t open[kMax];
    const Vec3 centre = leaf.centroid + s.rayOffset * leaf.normal;
    int valid = 0;
    for (int i = 0; i < samples; ++i) {
        // u in [0, 1): which part of the source's light the sample stands
        // for, spent level by level (the root, then down its quadtree).
        double u = fraction[i];
        int e = isCluster(source) ? s.clusterRoots[rootAt(s.clusters[~source], rootLight, u, &u)]
                                  : source;
        // Down to a leaf, each child in proportion to its light (its area
        // where none has any): the dark parts of a patch that another
        // surface cuts through draw no rays.
        while (!s.elements[e].leaf()) {
            const Element& el = s.elements[e];
            double w[4], sum = 0;
            for (int k = 0; k < 4; ++k) {
                w[k] = light[el.firstChild + k];
                sum += w[k];
            }
            if (!(sum > 0)) {
                for (int k = 0; k < 4; ++k) w[k] = s.elements[el.firstChild + k].area;
                sum = el.area;
            }
            int k = 0;
            double at = u * sum;
            while (k < 3 && at >= w[k]) at -= w[k++];
            u = w[k] > 0 ? std::clamp(at / w[k], 0.0, 1.0) : 0.5;
            e = el.firstChild + k;
        }
        const Element& part = s.elements[e];
        const Vec3 y = elementPoint(part, a[i], b[i]);
        const Vec3& ny = part.normal;
        const Vec3 x = overLeaf ? elementPoint(leaf, la[i], lb[i]) : leaf.centroid;
        const Vec3 d = y - x;
        const double r2 = d.squaredNorm();
        const double w = std::max(0.0, d.dot(leaf.normal)) * std::max(0.0, -d.dot(ny)) / (r2 * r2);
        if (!(w > 0)) continue;
        origins[valid] = overLeaf ? Vec3(x + s.rayOffset * leaf.normal) : centre;
        targets[valid] = y + s.rayOffset * ny;
        weight[valid++] = w;
    }
    if (valid == 0) return -1;
    castShadowRays(*s.visibility, origins, targets, valid, open, rays);
    double seen = 0, all = 0;
    for (int i = 0; i < valid; ++i) {
        all += weight[i];
        seen += open[i] * weight[i];
    }
    return seen / all;
}

void pullClusters(SolverState& s) {
    for (int c = static_cast<int>(s.clusters.size()) - 1; c >= 0; --c) {
        Cluster& cl = s.clusters[c];
        Rgb b = Rgb::Zero();
        for (int k = cl.firstChild; k < cl.firstChild + cl.numChildren; ++k) {
            const int child = s.clusterChildren[k];
            b += nodeArea(s, child) * nodeRadiosity(s, child);
        }
        cl.radiosity = cl.area > 0 ? Rgb(b / cl.area) : Rgb::Zero();
    }
}

}  // namespace hirad
