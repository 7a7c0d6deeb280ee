// Smooth reconstruction of radiosity from the element hierarchy, as
// radiosity renderers do for display (Cohen & Wallace 1993, §8.3). The
// irradiance of the leaves is averaged at their corners: across elements and
// across faces sharing an edge, among corners at the same position whose
// surfaces are nearly coplanar and that see each other (a chord between the
// two leaves, lifted off the surface, is not blocked: a wall standing on a
// floor keeps the dark side dark). A leaf with T-vertices on its edges
// (corners of finer neighbours) uses them too, so the interpolant is
// continuous wherever the surface is. The radiosity at a point is
// E(leaf) + rho(face) * H(point): emission stays sharp and each face keeps
// its own colour.
#pragma once

#include <cstdint>
#include <unordered_map>
#include <vector>

#include "state.h"

namespace hirad {

// A cell of an integer grid (quantized coordinates), and its hash.
struct GridKey {
    std::int64_t x, y, z;
    bool operator==(const GridKey& o) const { return x == o.x && y == o.y && z == o.z; }
};
struct GridKeyHash {
    size_t operator()(const GridKey& k) const {
        std::uint64_t h = std::uint64_t(k.x) * 0x9E3779B97F4A7C15ull;
        h ^= std::uint64_t(k.y) * 0xC2B2AE3D27D4EB4Full + (h << 6) + (h >> 2);
        h ^= std::uint64_t(k.z) * 0x165667B19E3779F9ull + (h << 6) + (h >> 2);
        return size_t(h);
    }
};

class Reconstruction {
  public:
    // Precomputes every leaf's boundary values (parallel in `arena`).
    Reconstruction(const SolverState& st, tbb::task_arena& arena);

    // Outgoing radiance at x on face `face` (x is clamped onto the face).
    // The face must have root patches. Thread safe.
    Rgb radiosityAt(int face, const Vec3& x) const;

    // The reflected part alone, rho(face) * H(x): what radiosityAt adds to
    // the leaf's emission (for callers that evaluate the emission exactly).
    Rgb reflectedAt(int face, const Vec3& x) const;

    // Recomputes every boundary value from the leaves' current irradiance
    // (the mesh must be unchanged since construction).
    void refreshValues(tbb::task_arena& arena);

    // Brings the reconstruction up to date after elements were split
    // (appended) or folded (the element array truncated to what it was at an
    // earlier update, the split elements leaves again), not both at once:
    // the boundaries of the new leaves, and of the old leaves near the
    // changed ones (their T-vertices and averaging partners may have
    // changed), are rebuilt; every value is refreshed. Equivalent to
    // constructing anew, at a cost proportional to the changed region.
    void update(tbb::task_arena& arena) {
        updateMesh(arena);
        refreshValues(arena);
    }

    // update() less the values: the boundaries, their vertices and who is
    // averaged at each. It reads only the elements' geometry and tree, so it
    // may run while a sweep changes their radiosity; refreshValues after.
    void updateMesh(tbb::task_arena& arena);

    // The leaf of face `face` that contains x (or is nearest to it).
    int locateLeaf(int face, const Vec3& x) const;

    // Boundary slots held, in use or free (for tests: folds reuse them).
    std::size_t boundarySlots() const { return boundaries_.size(); }

  private:
    using Key = GridKey;
    using KeyHash = GridKeyHash;
    // A leaf's boundary: its corners with the T-vertices between them, in
    // order, with the averaged irradiance at each; and the value at its
    // centroid (the mean of its corners' values).
    struct Boundary {
        std::vector<Vec3> position;
        std::vector<Rgb> value;
        Rgb centre = Rgb::Zero();
        // Who is averaged at each vertex: leaves[first[v] .. first[v + 1]).
        // Kept so that an emission-only update refreshes values without
        // casting the chord rays again.
        std::vector<int> first;
        std::vector<int> leaves;
        std::vector<std::uint8_t> isCorner;  // vertex is one of the leaf's own corners
    };
    // irr: the leaves' irradiance side by side (refreshValues), or null to
    // read it from the elements.
    void computeValues(int leaf, Boundary& b, const Rgb* irr = nullptr) const;
    void addCorners(int leaf);
    void removeCorners(int leaf);
    void removeCornerAt(int leaf, const Vec3& p);
    // A free slot of boundaries_ (reused after a fold), and giving one back.
    int takeSlot();
    void freeSlot(int slot);

    Key key(const Vec3& p) const;
    // Leaves with a corner at p on a surface compatible with normal n.
    const std::vector<int>* cornerLeaves(const Vec3& p) const;
    bool hasCompatibleCorner(const Vec3& p, const Vec3& n) const;
    void collectEdge(const Vec3& a, const Vec3& b, const Vec3& n, int depth,
                     std::vector<Vec3>& pos) const;
    // Without values (update's) or with them (the constructor's).
    Boundary buildBoundary(int leaf, bool values) const;

    const SolverState& st_;
    double quantum_ = 1;
    double minEdge_ = 0;
    std::unordered_map<Key, std::vector<int>, KeyHash> corners_;
    std::vector<int> boundaryOf_;  // element -> index into boundaries_, -1 for interior
    std::vector<Boundary> boundaries_;
    std::vector<int> freeSlots_;
};

}  // namespace hirad
