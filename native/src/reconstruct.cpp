#include "reconstruct.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <Eigen/Geometry>
#include <algorithm>
#include <cmath>
#include <limits>

namespace hirad {

namespace {
// Corners of surfaces whose normals differ by less than ~37 degrees share
// one averaged value (a little above Blender's 30-degree auto-smooth angle).
constexpr double kSmoothCos = 0.8;
constexpr int kMaxEdgeDepth = 30;

// Chords between neighbouring leaves are lifted off the surface by this
// fraction of the smaller leaf's size: enough to clear a convex bend of up to
// the smoothing angle, small enough that a wall on the floor blocks it.
constexpr double kChordLift = 0.25;
}  // namespace

Reconstruction::Reconstruction(const SolverState& st, tbb::task_arena& arena) : st_(st) {
    const double diag = (st.scene.boundsMax() - st.scene.boundsMin()).norm();
    // Corners computed by the same midpoint arithmetic are bitwise equal; the
    // quantum only needs to merge those, and near-equal copies from
    // different meshes.
    quantum_ = diag > 0 ? diag * 1e-9 : 1e-9;
    minEdge_ = 0.25 * std::sqrt(st.minArea);
    const int n = static_cast<int>(st.elements.size());
    boundaryOf_.assign(n, -1);
    int leaves = 0;
    for (int e = 0; e < n; ++e) {
        const Element& el = st.elements[e];
        if (!el.leaf()) continue;
        boundaryOf_[e] = leaves++;
        addCorners(e);
    }
    // Room for a light update's new leaves (as the solver keeps for its
    // elements): growing these would move every boundary and rehash every
    // corner, and the first touch of new pages is most of that cost here.
    const size_t room = std::max<size_t>(1024, leaves / 32);
    boundaries_.reserve(leaves + room);
    boundaries_.resize(leaves);
    boundaryOf_.reserve(n + 4 * room);
    corners_.reserve(corners_.size() + 4 * room);
    arena.execute([&] {
        tbb::parallel_for(tbb::blocked_range<int>(0, n, 64), [&](const tbb::blocked_range<int>& r) {
            RayFpuScope fpu;
            for (int e = r.begin(); e < r.end(); ++e) {
                if (boundaryOf_[e] >= 0) boundaries_[boundaryOf_[e]] = buildBoundary(e, true);
            }
        });
    });
}

void Reconstruction::addCorners(int leaf) {
    const Element& el = st_.elements[leaf];
    for (int k = 0; k < el.numCorners; ++k) corners_[key(el.corners[k])].push_back(leaf);
}

void Reconstruction::removeCorners(int leaf) {
    const Element& el = st_.elements[leaf];
    for (int k = 0; k < el.numCorners; ++k) removeCornerAt(leaf, el.corners[k]);
}

void Reconstruction::removeCornerAt(int leaf, const Vec3& p) {
    auto it = corners_.find(key(p));
    if (it == corners_.end()) return;
    std::vector<int>& v = it->second;
    v.erase(std::remove(v.begin(), v.end(), leaf), v.end());
    if (v.empty()) corners_.erase(it);
}

int Reconstruction::takeSlot() {
    if (freeSlots_.empty()) {
        boundaries_.emplace_back();
        return static_cast<int>(boundaries_.size()) - 1;
    }
    const int slot = freeSlots_.back();
    freeSlots_.pop_back();
    return slot;
}

void Reconstruction::freeSlot(int slot) {
    boundaries_[slot] = Boundary{};
    freeSlots_.push_back(slot);
}

namespace {

using Box = Eigen::AlignedBox3d;

Box boxOf(const Vec3* p, int count) {
    Box b(p[0]);
    for (int k = 1; k < count; ++k) b.extend(p[k]);
    return b;
}

// Boxes in a uniform grid of cells as large as the largest box, so each lies
// in at most 8 cells: which of them a query box overlaps, in time for the
// boxes near it rather than all of them.
class BoxGrid {
  public:
    explicit BoxGrid(std::vector<Box> boxes) : boxes_(std::move(boxes)) {
        for (const Box& b : boxes_) {
            cell_ = std::max(cell_, b.sizes().maxCoeff());
            all_.extend(b);
        }
        if (!(cell_ > 0)) cell_ = 1;
        for (int i = 0; i < static_cast<int>(boxes_.size()); ++i) {
            forCells(boxes_[i], [&](const GridKey& c) { cells_[c].push_back(i); });
        }
    }

    bool overlapsAny(const Box& q) const {
        if (!all_.intersects(q)) return false;
        const Eigen::Array3d span = (q.sizes() / cell_).array() + 2;
        if (span.prod() > 8.0 * boxes_.size()) {  // a query much larger than the boxes
            for (const Box& b : boxes_) {
                if (b.intersects(q)) return true;
            }
            return false;
        }
        bool found = false;
        forCells(q, [&](const GridKey& c) {
            if (found) return;
            auto it = cells_.find(c);
            if (it == cells_.end()) return;
            for (int i : it->second) found = found || boxes_[i].intersects(q);
        });
        return found;
    }

  private:
    template <class F>
    void forCells(const Box& b, const F& f) const {
        const Eigen::Array3d lo = (b.min() / cell_).array().floor();
        const Eigen::Array3d hi = (b.max() / cell_).array().floor();
        for (double x = lo.x(); x <= hi.x(); ++x)
            for (double y = lo.y(); y <= hi.y(); ++y)
                for (double z = lo.z(); z <= hi.z(); ++z)
                    f(GridKey{std::int64_t(x), std::int64_t(y), std::int64_t(z)});
    }

    std::vector<Box> boxes_;
    Box all_;  // the bounds of them all (empty to start)
    double cell_ = 0;
    std::unordered_map<GridKey, std::vector<int>, GridKeyHash> cells_;
};

}  // namespace

void Reconstruction::updateMesh(tbb::task_arena& arena) {
    const int before = static_cast<int>(boundaryOf_.size());
    const int n = static_cast<int>(st_.elements.size());
    // Where the mesh changed: the split leaves (their children cover the
    // same), the leaves folded away and the parents that are leaves again.
    // Only the old leaves touching one of them can have a new boundary: a
    // T-vertex more or less on an edge they share, or other partners at a
    // corner.
    std::vector<Box> changed;
    const Vec3 pad = Vec3::Constant(4 * quantum_);
    auto addChanged = [&](Box b) {
        b.min() -= pad;
        b.max() += pad;
        changed.push_back(b);
    };
    // Leaves gone with their elements (mesh folding truncates the element
    // array): their own corners are kept in their boundaries.
    for (int e = n; e < before; ++e) {
        if (boundaryOf_[e] < 0) continue;
        const Boundary& b = boundaries_[boundaryOf_[e]];
        std::vector<Vec3> own;
        for (size_t v = 0; v < b.position.size(); ++v) {
            if (!b.isCorner[v]) continue;
            removeCornerAt(e, b.position[v]);
            own.push_back(b.position[v]);
        }
        if (!own.empty()) addChanged(boxOf(own.data(), static_cast<int>(own.size())));
        freeSlot(boundaryOf_[e]);
    }
    boundaryOf_.resize(n, -1);
    const int kept = std::min(before, n);
    for (int e = 0; e < kept; ++e) {
        if (boundaryOf_[e] < 0 || st_.elements[e].leaf()) continue;
        removeCorners(e);
        addChanged(boxOf(st_.elements[e].corners, st_.elements[e].numCorners));
        freeSlot(boundaryOf_[e]);
        boundaryOf_[e] = -1;
    }
    // New leaves: appended, or old elements that are leaves again.
    std::vector<int> rebuild;
    std::vector<std::uint8_t> queued(n, 0);
    for (int e = 0; e < n; ++e) {
        const Element& el = st_.elements[e];
        if (!el.leaf() || boundaryOf_[e] >= 0) continue;
        boundaryOf_[e] = takeSlot();
        addCorners(e);
        rebuild.push_back(e);
        queued[e] = 1;
        if (e < kept) addChanged(boxOf(el.corners, el.numCorners));
    }
    if (!changed.empty()) {
        const BoxGrid grid(std::move(changed));
        for (int e = 0; e < kept; ++e) {
            if (boundaryOf_[e] < 0 || queued[e]) continue;
            const Element& el = st_.elements[e];
            if (grid.overlapsAny(boxOf(el.corners, el.numCorners))) rebuild.push_back(e);
        }
    }
    arena.execute([&] {
        tbb::parallel_for(tbb::blocked_range<size_t>(0, rebuild.size(), 16),
                          [&](const tbb::blocked_range<size_t>& r) {
                              RayFpuScope fpu;
                              for (size_t i = r.begin(); i < r.end(); ++i) {
                                  const int e = rebuild[i];
                                  boundaries_[boundaryOf_[e]] = buildBoundary(e, false);
                              }
                          });
    });
}

Reconstruction::Key Reconstruction::key(const Vec3& p) const {
    return Key{std::llround(p.x() / quantum_), std::llround(p.y() / quantum_),
               std::llround(p.z() / quantum_)};
}

const std::vector<int>* Reconstruction::cornerLeaves(const Vec3& p) const {
    auto it = corners_.find(key(p));
    return it == corners_.end() ? nullptr : &it->second;
}

bool Reconstruction::hasCompatibleCorner(const Vec3& p, const Vec3& n) const {
    const std::vector<int>* leaves = cornerLeaves(p);
    if (!leaves) return false;
    for (int c : *leaves) {
        if (st_.elements[c].normal.dot(n) >= kSmoothCos) return true;
    }
    return false;
}

void Reconstruction::collectEdge(const Vec3& a, const Vec3& b, const Vec3& n, int depth,
                                 std::vector<Vec3>& pos) const {
    // A finer neighbour splits this edge at dyadic points; a corner at 1/4
    // implies one at 1/2, so recursing on found midpoints finds all of them.
    if (depth >= kMaxEdgeDepth || (b - a).norm() < minEdge_) return;
    const Vec3 m = 0.5 * (a + b);
    if (!hasCompatibleCorner(m, n)) return;
    collectEdge(a, m, n, depth + 1, pos);
    pos.push_back(m);
    collectEdge(m, b, n, depth + 1, pos);
}

Reconstruction::Boundary Reconstruction::buildBoundary(int li, bool values) const {
    const Element& leaf = st_.elements[li];
    Boundary b;
    for (int k = 0; k < leaf.numCorners; ++k) {
        b.position.push_back(leaf.corners[k]);
        collectEdge(leaf.corners[k], leaf.corners[(k + 1) % leaf.numCorners], leaf.normal, 0,
                    b.position);
    }

    // Candidate neighbours at each boundary vertex, and the chords to test.
    struct Candidate {
        int vertex;
        int leaf;
    };
    std::vector<Candidate> candidates;
    std::vector<Vec3> from, to;
    const double liftLeaf = kChordLift * std::sqrt(leaf.area);
    for (int v = 0; v < static_cast<int>(b.position.size()); ++v) {
        const std::vector<int>* leaves = cornerLeaves(b.position[v]);
        if (!leaves) continue;
        for (int c : *leaves) {
            const Element& other = st_.elements[c];
            if (c == li || other.normal.dot(leaf.normal) < kSmoothCos) continue;
            const double lift = std::min(liftLeaf, kChordLift * std::sqrt(other.area));
            candidates.push_back({v, c});
            from.push_back(leaf.centroid + lift * leaf.normal);
            to.push_back(other.centroid + lift * other.normal);
        }
    }
    std::vector<std::uint8_t> seen(candidates.size(), 1);
    if (!candidates.empty()) {
        st_.visibility->unblocked(from.data(), to.data(), static_cast<int>(from.size()),
                                  seen.data());
    }

    // The leaf itself counts at each of its corners, not at its T-vertices
    // (there its own value is not a corner value).
    const int m = static_cast<int>(b.position.size());
    b.isCorner.assign(m, 0);
    std::vector<std::vector<int>> who(m);
    for (int v = 0; v < m; ++v) {
        for (int k = 0; k < leaf.numCorners; ++k) {
            if (b.position[v] == leaf.corners[k]) {
                b.isCorner[v] = 1;
                who[v].push_back(li);
            }
        }
    }
    for (size_t i = 0; i < candidates.size(); ++i) {
        if (seen[i]) who[candidates[i].vertex].push_back(candidates[i].leaf);
    }
    b.first.assign(1, 0);
    for (int v = 0; v < m; ++v) {
        // In id order: the sums do not depend on the order the corner lists
        // were filled in (a fold puts parents back at their ends).
        std::sort(who[v].begin(), who[v].end());
        b.leaves.insert(b.leaves.end(), who[v].begin(), who[v].end());
        b.first.push_back(static_cast<int>(b.leaves.size()));
    }
    if (values) computeValues(li, b);
    return b;
}

void Reconstruction::computeValues(int li, Boundary& b, const Rgb* irr) const {
    const Element& leaf = st_.elements[li];
    const int m = static_cast<int>(b.position.size());
    b.value.resize(m);
    b.centre = Rgb::Zero();
    int corners = 0;
    for (int v = 0; v < m; ++v) {
        Rgb sum = Rgb::Zero();
        for (int i = b.first[v]; i < b.first[v + 1]; ++i)
            sum += irr ? irr[b.leaves[i]] : st_.elements[b.leaves[i]].irradiance;
        const int count = b.first[v + 1] - b.first[v];
        b.value[v] = count > 0 ? Rgb(sum / count) : leaf.irradiance;
        if (b.isCorner[v]) {
            b.centre += b.value[v];
            ++corners;
        }
    }
    b.centre = corners > 0 ? Rgb(b.centre / corners) : leaf.irradiance;
}

void Reconstruction::refreshValues(tbb::task_arena& arena) {
    const int n = static_cast<int>(boundaryOf_.size());
    // The leaves' irradiance side by side first: each is read by every
    // boundary around it, and whole elements would crowd the cache.
    thread_local std::vector<Rgb> irradiance;
    std::vector<Rgb>& irr = irradiance;
    irr.resize(st_.elements.size());
    arena.execute([&] {
        tbb::parallel_for(tbb::blocked_range<int>(0, static_cast<int>(irr.size()), 1024),
                          [&](const tbb::blocked_range<int>& r) {
                              for (int e = r.begin(); e < r.end(); ++e) {
                                  irr[e] = st_.elements[e].irradiance;
                              }
                          });
        tbb::parallel_for(tbb::blocked_range<int>(0, n, 256),
                          [&](const tbb::blocked_range<int>& r) {
                              for (int e = r.begin(); e < r.end(); ++e) {
                                  if (boundaryOf_[e] >= 0)
                                      computeValues(e, boundaries_[boundaryOf_[e]], irr.data());
                              }
                          });
    });
}

namespace {

// (u, v) of x in a planar quad's bilinear map p0 + u (p1 - p0) + v (p3 - p0)
// + u v (p0 - p1 + p2 - p3), the one elementPoint uses (Quilez's inverse,
// in the quad's plane). False when x is too far off the quad to tell.
bool inverseBilinear(const Element& e, const Vec3& x, double& u, double& v) {
    const Vec3* p = e.corners;
    const Vec3 ax = (p[1] - p[0]).normalized(), ay = e.normal.cross(ax);
    auto flat = [&](const Vec3& q) {
        return Eigen::Vector2d((q - p[0]).dot(ax), (q - p[0]).dot(ay));
    };
    const Eigen::Vector2d b = flat(p[1]), c = flat(p[2]), d = flat(p[3]), h = flat(x);
    const Eigen::Vector2d ev = b, fv = d, gv = c - b - d;  // a = 0
    auto cross2 = [](const Eigen::Vector2d& m, const Eigen::Vector2d& n) {
        return m.x() * n.y() - m.y() * n.x();
    };
    const double k2 = cross2(gv, fv), k1 = cross2(ev, fv) + cross2(h, gv), k0 = cross2(h, ev);
    const double scale = std::abs(cross2(ev, fv));
    auto uOf = [&](double vv) {
        const Eigen::Vector2d dir = ev + gv * vv;
        const double n2 = dir.squaredNorm();
        return n2 > 0 ? (h - fv * vv).dot(dir) / n2 : 0.5;
    };
    if (!(scale > 0)) return false;
    if (std::abs(k2) <= 1e-12 * scale) {  // a parallelogram (or a trapezoid's edge pair)
        if (k1 == 0) return false;
        v = -k0 / k1;
    } else {
        const double w = k1 * k1 - 4 * k0 * k2;
        if (w < 0) return false;
        const double r = std::sqrt(w);
        const double v1 = (-k1 - r) / (2 * k2), v2 = (-k1 + r) / (2 * k2);
        // The root inside [0, 1] (the other lies where the map folds over).
        v = std::abs(v1 - 0.5) <= std::abs(v2 - 0.5) ? v1 : v2;
    }
    u = uOf(v);
    return std::isfinite(u) && std::isfinite(v);
}

}  // namespace

int Reconstruction::locateLeaf(int face, const Vec3& x) const {
    const int first = st_.faceFirstRoot[face], count = st_.faceNumRoots[face];
    int best = first;
    double bestScore = -std::numeric_limits<double>::infinity();
    for (int r = first; r < first + count; ++r) {
        // For a split non-planar face, also prefer the root nearest in depth.
        const Element& e = st_.elements[r];
        const double score = insideScore(e, x) - std::abs((x - e.centroid).dot(e.normal)) * 1e-3;
        if (score > bestScore) {
            bestScore = score;
            best = r;
        }
    }
    // Down the quadtree by x's parametric coordinates in the root: children
    // are the (u, v) quarters of a quad (elementPoint's map restricted to
    // each) and the corner and middle triangles of a triangle's barycentric
    // split, so each level is a comparison, not a geometric test.
    const Element& root = st_.elements[best];
    int e = best;
    if (root.numCorners == 4) {
        double u, v;
        if (inverseBilinear(root, x, u, v)) {
            u = std::clamp(u, 0.0, 1.0), v = std::clamp(v, 0.0, 1.0);
            while (!st_.elements[e].leaf()) {
                // Children 0..3 hold the quarters at corners 0..3 (childCorners).
                const bool right = u >= 0.5, up = v >= 0.5;
                const int k = up ? (right ? 2 : 3) : (right ? 1 : 0);
                e = st_.elements[e].firstChild + k;
                u = right ? 2 * u - 1 : 2 * u;
                v = up ? 2 * v - 1 : 2 * v;
            }
            return e;
        }
    } else {
        const Vec3* p = root.corners;
        const double twice = (p[1] - p[0]).cross(p[2] - p[0]).dot(root.normal);
        if (twice > 0) {
            double l[3] = {(p[1] - x).cross(p[2] - x).dot(root.normal) / twice,
                           (p[2] - x).cross(p[0] - x).dot(root.normal) / twice, 0};
            l[0] = std::max(l[0], 0.0), l[1] = std::max(l[1], 0.0);
            l[2] = std::max(1 - l[0] - l[1], 0.0);
            const double sum = l[0] + l[1] + l[2];
            for (double& c : l) c /= sum;
            while (!st_.elements[e].leaf()) {
                // Children: the triangles at corners 0, 1, 2, then the middle one.
                int k = 3;
                for (int j = 0; j < 3; ++j) {
                    if (l[j] > 0.5) k = j;
                }
                e = st_.elements[e].firstChild + k;
                if (k < 3) {
                    for (int j = 0; j < 3; ++j) l[j] = j == k ? 2 * l[j] - 1 : 2 * l[j];
                } else {
                    const double a = 1 - 2 * l[2], b = 1 - 2 * l[0], c = 1 - 2 * l[1];
                    l[0] = a, l[1] = b, l[2] = c;
                }
            }
            return e;
        }
    }
    // A degenerate root: the child x is most inside of, level by level.
    while (!st_.elements[e].leaf()) {
        const int c0 = st_.elements[e].firstChild;
        int pick = c0;
        double ps = -std::numeric_limits<double>::infinity();
        for (int c = c0; c < c0 + 4; ++c) {
            const double sc = insideScore(st_.elements[c], x);
            if (sc > ps) {
                ps = sc;
                pick = c;
            }
        }
        e = pick;
    }
    return e;
}

Rgb Reconstruction::radiosityAt(int face, const Vec3& x) const {
    return st_.elements[locateLeaf(face, x)].emission.cast<double>() + reflectedAt(face, x);
}

Rgb Reconstruction::reflectedAt(int face, const Vec3& x) const {
    const int li = locateLeaf(face, x);
    const Element& leaf = st_.elements[li];
    const Boundary& b = boundaries_[boundaryOf_[li]];
    const Vec3& n = leaf.normal;

    // Fan of triangles around the centroid; linear along every boundary
    // segment, so neighbours that share the segment agree on it.
    const Vec3& c = leaf.centroid;
    const int m = static_cast<int>(b.position.size());
    double bestMin = -std::numeric_limits<double>::infinity();
    Rgb best = b.centre;
    for (int k = 0; k < m; ++k) {
        const Vec3& p = b.position[k];
        const Vec3& q = b.position[(k + 1) % m];
        const double area = (p - c).cross(q - c).dot(n);
        if (area <= 0) continue;
        double lc = (p - x).cross(q - x).dot(n) / area;
        double lp = (q - x).cross(c - x).dot(n) / area;
        double lq = (c - x).cross(p - x).dot(n) / area;
        const double mn = std::min({lc, lp, lq});
        if (mn <= bestMin) continue;
        bestMin = mn;
        lc = std::max(lc, 0.0);
        lp = std::max(lp, 0.0);
        lq = std::max(lq, 0.0);
        const double sum = lc + lp + lq;
        best = sum > 0 ? Rgb((lc * b.centre + lp * b.value[k] + lq * b.value[(k + 1) % m]) / sum)
                       : b.centre;
    }
    return leaf.reflectance.cast<double>() * best;
}

}  // namespace hirad
