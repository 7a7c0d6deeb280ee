// Everything a solve builds, shared by the algorithm files (refine, gather,
// reconstruct). One owner: the Solver holds one SolverState per solution and
// replaces it whole when a new solve succeeds.
#pragma once

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <atomic>
#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "hierarchy.h"
#include "hirad/regions.h"
#include "hirad/scene.h"
#include "hirad/settings.h"
#include "hirad/solver.h"
#include "visibility.h"

namespace hirad {

struct RayCounter;  // sampling.h

// A dynamic light: emission on the part of one face its region covers.
struct LightRecord {
    int id = 0;
    int face = 0;
    std::string kind;           // "polygon" or "mask"
    std::vector<Vec3> polygon;  // polygon lights: the points as given
    std::shared_ptr<const Region> region;
    Rgb emission = Rgb::Zero();
};

// Node ids: a link's source, and a receiver during refinement, is an element
// (id >= 0) or a cluster (id < 0: cluster ~id).
inline bool isCluster(int node) { return node < 0; }

// A symmetric 3 x 3 matrix by its six entries, in float (a cluster's
// normal spread: a model, to a few digits).
struct SymmetricMatrix3f {
    float xx = 0, yy = 0, zz = 0, xy = 0, xz = 0, yz = 0;
    // += a n n^T
    void addOuter(double a, const Vec3& n) {
        xx += float(a * n.x() * n.x()), yy += float(a * n.y() * n.y());
        zz += float(a * n.z() * n.z()), xy += float(a * n.x() * n.y());
        xz += float(a * n.x() * n.z()), yz += float(a * n.y() * n.z());
    }
    SymmetricMatrix3f& operator+=(const SymmetricMatrix3f& m) {
        xx += m.xx, yy += m.yy, zz += m.zz, xy += m.xy, xz += m.xz, yz += m.yz;
        return *this;
    }
    // w^T M w
    double quadratic(const Vec3& w) const {
        return xx * w.x() * w.x() + yy * w.y() * w.y() + zz * w.z() * w.z() +
               2 * (xy * w.x() * w.y() + xz * w.x() * w.z() + yz * w.y() * w.z());
    }
};

// A cluster of root patches, a node of the cluster hierarchy above the
// quadtrees (Smits, Arvo, Greenberg 1994; Sillion 1995). It sends and
// receives as a whole along cluster links: as a source, its patches' power
// leaves its centroid with the intensity of their projected area; as a
// receiver, what it gathers is pushed down to every patch under it.
struct Cluster {
    Vec3 centroid = Vec3::Zero();      // area-weighted centroid of its patches
    double radius = 0;                 // of a sphere about centroid holding its patches
    double area = 0;                   // sum of its patches' (one-sided) areas
    Vec3 areaNormal = Vec3::Zero();    // sum of A_i n_i
    SymmetricMatrix3f normalSpread;    // sum of A_i n_i n_i^T
    float orientationUncertainty = 0;  // see cluster.h
    // Largest distance of a patch corner from the plane through the centroid
    // along areaNormal (0 for patches of one plane); scene units.
    float thickness = 0;
    // Smallest cosine between a patch's normal and areaNormal: 1 when all its
    // patches face the same way (a small patch facing the other way barely
    // moves areaNormal, but must not receive as the others do).
    float minNormalCosine = 1;
    Rgbf reflectance = Rgbf::Zero();  // the largest of its patches', per channel
    Rgb radiosity = Rgb::Zero();      // area mean of its patches' radiosity
    int parent = -1;                  // cluster id; -1 for the top cluster
    int firstChild = 0;               // children: SolverState::clusterChildren[first, first + num)
    int numChildren = 0;
    int firstRoot = 0;  // the root patches under it: SolverState::clusterRoots[first, first + num)
    int numRoots = 0;
    // Some patch under it touches or crosses another surface (Element::contact).
    bool contact = false;
};

// Values of SolverState::refineSource.
constexpr std::uint8_t kRefineNone = 0;
constexpr std::uint8_t kRefineReceiverOnly = 1;  // links may split their receivers only
constexpr std::uint8_t kRefineBoth = 2;

// AR's undo record (mesh folding, after Shaw 1997): what the refinement for
// the lights one AR update added changed, so that once they are all removed
// the mesh goes back as it was. Elements are only ever appended, so the old
// mesh is a prefix; the link lists of old receivers that changed are kept
// whole.
struct ArJournal {
    std::vector<int> lights;  // the ids the update added
    int elementsBefore = 0;
    std::vector<std::uint8_t> saved;         // per old element: its list is kept below
    std::vector<std::uint8_t> clusterSaved;  // the same for the clusters' link lists
    // The lists as they were, only those the update changed (a journal is
    // kept per AR update: a copy per element would be 24 bytes an element).
    struct SavedList {
        int node;  // element id, or ~cluster
        std::vector<Link> links;
    };
    std::vector<SavedList> lists;
    bool changed() const { return !lists.empty(); }
};

// SolverState::bounceCorrection: Solver::BounceCorrection's kAuto, kOn, kOff.
constexpr std::uint8_t kBouncesAuto = 0, kBouncesOn = 1, kBouncesOff = 2;

// SolverState::emissionChangedFaces: a face's emission changed since the
// last normalization, and at which reach the correction weighs it.
constexpr std::uint8_t kChangedCoarse = 1, kChangedFine = 2;

struct SolverState {
    Scene scene;
    SolverSettings settings;
    SolverStats stats;

    // elements[0, numRoots) are the root patches, in face order; face f owns
    // roots [faceFirstRoot[f], faceFirstRoot[f] + faceNumRoots[f]).
    std::vector<Element> elements;
    int numRoots = 0;
    std::vector<int> faceFirstRoot, faceNumRoots;
    std::vector<double> faceArea;
    // Per face, the regions other faces cover (covered.h): points there have
    // no radiosity. Empty for most faces.
    std::vector<std::vector<std::shared_ptr<const Region>>> faceCovers;

    // links[r]: the links along which element r gathers.
    std::vector<std::vector<Link>> links;

    // The cluster hierarchy (cluster.h); all empty for an unclustered solve.
    // clusters[0] is the top; a cluster comes after its parent.
    std::vector<Cluster> clusters;
    std::vector<int> clusterChildren;     // node ids (root patches and clusters)
    std::vector<int> clusterRoots;        // root ids, each cluster's a contiguous range
    std::vector<double> clusterRootArea;  // prefix sums of root area over clusterRoots
    // The roots' corners and normals in clusterRoots order, in float: shadow
    // rays of cluster links sample them (side by side, unlike the elements).
    struct RootShape {
        float corners[4][3];
        float normal[3];
        int numCorners;
    };
    std::vector<RootShape> clusterRootShapes;
    std::vector<int> rootCluster;                   // per root patch: the cluster holding it
    std::vector<int> rootPosition;                  // per root patch: its index in clusterRoots
    std::vector<std::vector<Link>> clusterLinks;    // the links along which cluster c gathers
    std::vector<std::uint8_t> clusterRefineSource;  // as refineSource, per cluster
    // Per cluster, the largest radiosity (max channel) of its children, as of
    // the start of the refinement pass (refinePass): how far from uniform it
    // sends (a lamp among dark patches).
    std::vector<double> clusterMaxRadiosity;

    // The links as the gather reads them: per receiver (elements, then
    // clusters) the sources and F * V, side by side (8 bytes a link instead
    // of a Link's 24: a sweep streams a third of the memory). Rebuilt by the
    // next sweep whenever links change (gatherStale).
    struct GatherLink {
        int source;
        float weight;
    };
    std::vector<GatherLink> gatherLinks;
    std::vector<std::int64_t> gatherStart;
    bool gatherStale = true;

    std::unique_ptr<Visibility> visibility;
    double minArea = 0;       // element area limit in force, scene units^2
    double rayOffset = 0;     // shadow-ray end offset along normals, scene units
    double emittedPower = 0;  // sum over faces of max-channel E * A
    double emittedArea = 0;   // total area of all root patches
    // Refinement restrictions for AR updates: when not empty, only links
    // whose source is flagged here refine (children of a flagged element are
    // flagged when it splits); receivers split only if allowed.
    std::vector<std::uint8_t> refineSource;  // kRefineNone, kRefineReceiverOnly, kRefineBoth
    bool receiverSplits = true;
    // When refineLimited (incremental updates), refinement passes visit only
    // these receivers (node ids): the ones with links from flagged sources,
    // and those that received links from them since. The flags say which
    // nodes are in the list.
    bool refineLimited = false;
    std::vector<int> refineCandidates;
    std::vector<std::uint8_t> candidateElement, candidateCluster;
    // The emission normalizeTransport() saw, per element then (elements
    // added since look up their ancestor), per face whether it changed
    // since, and per element the additive correction for that change
    // (correctTransportForEmission; empty: none).
    std::vector<Eigen::Array3f> baseEmission, transportAdd;
    // The reflected radiosity B - E normalizeTransport() saw, and per element
    // the additive correction for its change since, of the last light update
    // (correctTransportForReflection; empty: none).
    std::vector<Eigen::Array3f> baseReflected, reflectedAdd;
    // Per leaf, the visibility the update corrections' own rays found of its
    // partly blocked links' sources (source id, visibility): [0] by the
    // sources' area, [1] by their reflected radiosity at the normalization
    // (cleared by it). Geometry and that sampling alone decide them.
    std::vector<std::vector<std::pair<int, float>>> patchVisibility[2];
    // Which light updates correct the bounced light (Solver::setBounceCorrection).
    std::uint8_t bounceCorrection = kBouncesAuto;
    std::vector<std::uint8_t> emissionChangedFaces;  // 0, kChangedCoarse or kChangedFine
    // When set, refinement records the old link lists it replaces here.
    ArJournal* journal = nullptr;
    // When set, long parallel loops call it on the calling thread between
    // chunks (it may throw Cancelled): a full solve stays cancellable.
    std::function<void()> poll;

    std::atomic<std::int64_t> rays{0};
    std::atomic<std::int64_t> rayNanoseconds{0};  // summed over threads
};

// Runs body(range) over [0, n) in parallel, as a few consecutive chunks
// with s.poll (if set) called between them. The chunking changes no result.
template <class Body>
void chunkedFor(const SolverState& s, tbb::task_arena& arena, int n, int grain, const Body& body) {
    const int chunks = s.poll ? std::max(1, std::min(16, n / std::max(1, 8 * grain))) : 1;
    for (int c = 0; c < chunks; ++c) {
        const int lo = static_cast<int>(std::int64_t{n} * c / chunks);
        const int hi = static_cast<int>(std::int64_t{n} * (c + 1) / chunks);
        arena.execute([&] { tbb::parallel_for(tbb::blocked_range<int>(lo, hi, grain), body); });
        if (s.poll && c + 1 < chunks) s.poll();
    }
}

// Calls f(node, links) for each list of links that reaches leaf li: its
// own, its ancestors' (leaf first), then those of the clusters above its
// root (nearest first). A leaf gathers along all of them.
template <class F>
void forEachChainList(const SolverState& s, int li, const F& f) {
    int root = li;
    for (int a = li; a >= 0; a = s.elements[a].parent) {
        root = a;
        f(a, s.links[a]);
    }
    if (s.rootCluster.empty()) return;
    for (int c = s.rootCluster[root]; c >= 0; c = s.clusters[c].parent) f(~c, s.clusterLinks[c]);
}

// refine.cpp: sets Element::contact for elements [first, last) by casting a
// few segments across each, just above its surface.
void markContacts(SolverState& s, int first, int last);

// refine.cpp: the initial links. Unclustered, between all root pairs that
// can face each other; clustered, the top cluster's link to itself.
void linkRoots(SolverState& s, tbb::task_arena& arena);

// refine.cpp: one pass of BF refinement over every link (Hanrahan et al.
// 1991, §4 "BF refinement"), or the links of s.refineCandidates when
// s.refineLimited. Returns true when anything was refined.
bool refinePass(SolverState& s, tbb::task_arena& arena);

// refine.cpp: starts a limited refinement (see SolverState::refineLimited):
// the candidates are the receivers with a link from a source flagged in
// s.refineSource or s.clusterRefineSource.
void beginLimitedRefinement(SolverState& s, tbb::task_arena& arena);
void endLimitedRefinement(SolverState& s);

// refine.cpp: leaf-resolution correction of the hierarchical transport. A
// leaf gathers through its own links and its ancestors'; an ancestor's form
// factor is the mean over the ancestor, not over the leaf, and near corners
// those errors add up coherently (every source is seen obliquely from a
// corner). Each leaf gets transportScale = (what its chain of links brings
// with the leaf's own mean form factors) / (what it brings with the links'),
// per channel, with the current radiosities and the links' visibility: a
// final gather at leaf resolution, kept as a factor so that further sweeps
// stay O(links). A closed room then gives B = E / (1 - rho) at every leaf.
// Called once refinement has stopped, and again after convergence.
void normalizeTransport(SolverState& s, tbb::task_arena& arena);

// Where a leaf's (or a point's) shadow rays to a source go
// (leafSourceVisibility): per element its light, area times |value(e)|
// summed over channels, and the roots' as prefix sums over clusterRoots.
struct LightSampling {
    std::vector<float> element;
    std::vector<double> roots;
};

// refine.cpp: the LightSampling of the elements' current radiosity.
LightSampling radiositySampling(const SolverState& s);

// refine.cpp: the light (irradiance, radiance units) that link l's source
// sends to a point, visibility left out, evaluated at the point as
// normalizeTransport evaluates it at a leaf: an element source by its exact
// point form factor from there, its parts' radiosities weighted by the
// point kernel where the kernel varies across it; a cluster source by its
// projected area from afar, its children's light when near. `at` is the
// point as an element of no size (centroid and normal only); `leaf` the
// leaf holding it, whose last irradiance bounds how coarsely near clusters
// may be taken.
// For an element source, *formFactor (when given) gets the point form
// factor to it.
Rgb pointLinkLight(const SolverState& s, const Element& at, const Element& leaf, const Link& l,
                   double* formFactor = nullptr);

// A light as a linear form of node radiosities: rgb its value for the
// current ones, terms each node's coefficient (a node may appear more than
// once). It adds and scales as an Rgb does, so that the light models that
// evaluate a link (pointLinkLight) can record what they read.
struct LinearLight {
    Rgb rgb = Rgb::Zero();
    std::vector<std::pair<int, double>> terms;
    static LinearLight Zero() { return {}; }
    static LinearLight of(int node, const Rgb& value) { return {value, {{node, 1.0}}}; }
    LinearLight& operator+=(const LinearLight& o) {
        rgb += o.rgb;
        terms.insert(terms.end(), o.terms.begin(), o.terms.end());
        return *this;
    }
};
inline LinearLight operator*(double s, LinearLight l) {
    l.rgb *= s;
    for (auto& t : l.terms) t.second *= s;
    return l;
}
inline double lightMax(const LinearLight& light) { return light.rgb.abs().maxCoeff(); }

// refine.cpp: pointLinkLight as a linear form of the node radiosities it
// reads (its rgb is pointLinkLight's value, up to rounding).
LinearLight pointLinkLinearLight(const SolverState& s, const Element& at, const Element& leaf,
                                 const Link& l, double* formFactor = nullptr);

// refine.cpp: the weighting of pointLinkLight for element source l.source
// applied to one value per element (e.g. a light's coverage of it): what
// the source's parts of value(e) bring to `at` with point form factor f.
double pointLinkWeighted(const SolverState& s, const Element& at, const Link& l, double f,
                         const std::function<double(int)>& value);

// final_gather.cpp: the irradiance (radiance units; times rho it is the
// reflected radiance) that the links reaching leaf li bring to point x on
// it, each evaluated from x (pointLinkLight) with the visibility of `rays`
// shadow rays from x to its source, drawn by `sampling` (none: unblocked).
// Deterministic: the rays' jitter is seeded by the solve's seed, `key`, the
// leaf and the source.
// lightsOn[f]: the dynamic lights on face f, whose emission on a source is
// integrated over their exact coverage of it (regionFormFactor).
Rgb gatheredAt(const SolverState& s, const LightSampling& sampling,
               const std::vector<std::vector<const LightRecord*>>& lightsOn, int li, const Vec3& x,
               int rays, std::uint64_t key);

// final_gather.cpp: the pieces of gatheredAt that prepared samples
// (sample_points.cpp) share. Where the gather evaluates point p of leaf
// `leaf` (on it, a hair inside); the point x on the leaf as the element of
// no size that gathers; the visibility of link l from it (by `rays` shadow
// rays to its source where the link is partly blocked; 1 when none can be
// cast); the form factor from it to the part of
// element `source` that a light covers, weighted by the coverage.
Vec3 gatherPointOn(const Element& leaf, const Vec3& p);
Element gatherPointElement(const SolverState& s, const Element& leaf, const Vec3& x);
double gatherVisibility(const SolverState& s, const LightSampling& sampling, const Element& at,
                        int li, const Link& l, int rays, std::uint64_t key, RayCounter& counter);
double lightFormFactor(const Element& at, const Element& source, const LightRecord& light);
// final_gather.cpp: the weight of a light's emission in what element source
// l.source brings to `at` beyond the mean coverage its parts emit: the
// light's exact-coverage form factor less its coverage of the parts as
// pointLinkLight weighs them; f: the point form factor to the source.
double lightPartWeight(const SolverState& s, const Element& at, const Link& l, double f,
                       const LightRecord& light);

// final_gather.cpp: a point's part of the gather's seed, from its face and
// the bits of its coordinates: a point's value does not depend on the batch
// it comes in, nor on the threads.
std::uint64_t gatherPointKey(int face, const Vec3& x);

// One light update's part of the correction below: the light of the links
// from the sources on the update's faces. Subtracted before the update
// changes anything (sign -1) and added after it (sign +1), it moves
// transportAdd from the old emission and links to the new ones as a whole
// evaluation would, as long as the update changed no other face's links or
// elements (see Solver::applyLightUpdate). The + pass evaluates whole the
// leaves it did not see before: the update's new elements and those flagged
// in `whole` (leaves again after a fold).
struct TransportUpdate {
    std::vector<std::uint8_t> faces;  // per face: its emission changes in this update
    int sign = 1;
    int firstNew = 0;                 // elements from here on are new
    std::vector<std::uint8_t> whole;  // per element below firstNew (may be shorter: the rest 0)
    // When set (per element), one pass alone: the change from this emission,
    // the update's, for an update that changed no link, element or reach
    // (the correction is linear in the change).
    const std::vector<Eigen::Array3f>* from = nullptr;
};

// refine.cpp: the correction above for the emission changed since it ran
// (light updates), without a full evaluation and linear in the change: each
// leaf gets transportAdd = X(dE) - s H(dE), the light that the links from
// the faces whose emission changed bring for the change dE at leaf
// resolution (X) beyond the leaf's scale s times their hierarchical share
// (H). A leaf then gathers s h + transportAdd. The bounced part of the
// change keeps s. Call it after the emission changed, before the sweeps.
// Faces flagged kChangedFine in emissionChangedFaces get the fine reach,
// the others the coarse one: cheaper, further from the exact leaf light
// (FE's; see CorrectionReach in refine.cpp). With `update`, only that
// update's part (TransportUpdate), its cost that of the update's faces, not
// of every face changed since the normalization. A + pass (or a whole one)
// clears the flags of the faces found back at their base emission.
void correctTransportForEmission(SolverState& s, tbb::task_arena& arena,
                                 const TransportUpdate* update = nullptr);

// refine.cpp: the same for the bounced part of a light update, which the
// correction above leaves at the base scale s: each leaf gets reflectedAdd
// = X(dR) - s H(dR) for the change dR of the reflected radiosity B - E
// since the normalization, over every link (the new light's bounces reach
// every face). Linear in the change, so with transportAdd a leaf gathers
// what a normalization at the current radiosities would give it. The scale
// s was fitted to the base light's distribution over each source: where the
// new light lies otherwise (a lamp on the back wall lighting the floor next
// to it, not the floor's middle), s H(dR) loses the light the kernel's weight
// on the bright parts brings (the paper's quad on the Cornell box: the
// quad's reflected light 3.4% short by AR, 6.3% by FE, on the leaves).
// At the fine reach. AR updates call it (see incrementalSolve). Call it on
// converged radiosities, then sweep again.
void correctTransportForReflection(SolverState& s, tbb::task_arena& arena);

// gather.cpp: one sweep, gather along all links then push-pull (Hanrahan et
// al. 1991, §3). Returns the largest radiosity change relative to the largest
// radiosity. A Jacobi step, or with gaussSeidel and few links (a serial
// sweep) a Gauss-Seidel one: each element gathers as push-pull reaches it,
// reading the radiosities this sweep has already updated.
double gatherSweep(SolverState& s, tbb::task_arena& arena, bool gaussSeidel = false);

// Whether gatherSweep(s, arena, true) sweeps in order (Gauss-Seidel) as the
// links stand: their change then shrinks by one ratio a sweep, without the
// Jacobi sweeps' alternation.
bool sweepsInOrder(const SolverState& s);

}  // namespace hirad
