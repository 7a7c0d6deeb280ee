// Linking and BF refinement (Hanrahan, Salzman, Aupperle, "A Rapid
// Hierarchical Radiosity Algorithm", SIGGRAPH 1991, §3-4).
//
// Refinement runs in passes so that it is parallel and still deterministic:
//   1. every link decides, in parallel, whether to stay, split its receiver or
//      split its source (the larger of the two that may still split);
//   2. the elements to split get their children serially, in element order,
//      so element ids do not depend on the thread count;
//   3. the split links are replaced, in parallel per receiver, by links to
//      or from the children, each with its own form factor and visibility.
// A pass refines one level; passes interleave with gather sweeps, so the
// oracle always sees the current radiosity.
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <limits>
#include <stdexcept>
#include <type_traits>

#include "cluster.h"
#include "formfactor_internal.h"
#include "sampling.h"
#include "state.h"

namespace hirad {

namespace {

// kSplitBoth: a cluster's link to itself becomes its children's links to
// each other.
enum Action : std::uint8_t { kKeep = 0, kSplitReceiver = 1, kSplitSource = 2, kSplitBoth = 3 };

// Point form factors at an element's quadrature points: to `target` from
// e's points (toTarget) and the spread of those values.
struct PointFactors {
    double mean = 0, min = 0, max = 0;
};

// e's sample points: its quadrature points (weights summing to 1) and, with
// spread, its centre and its corners pulled in a little, off shared edges
// (weight 0). The quadrature points are symmetric, so a kernel symmetric
// about the element's centre (an opposed wall) looks constant there; the
// others show the variation.
int samplePoints(const Element& e, bool spread, Vec3 pts[9], double w[9]) {
    int n = formFactorPoints(e, pts, w);
    if (!spread) return n;
    pts[n] = e.centroid;
    w[n++] = 0;
    for (int k = 0; k < e.numCorners; ++k) {
        pts[n] = e.corners[k] + 0.05 * (e.centroid - e.corners[k]);
        w[n++] = 0;
    }
    return n;
}

PointFactors pointFactors(const Element& e, const Element& target, bool spread) {
    Vec3 pts[9];
    double w[9];
    const int n = samplePoints(e, spread, pts, w);
    PointFactors pf;
    pf.min = std::numeric_limits<double>::infinity();
    pf.max = 0;
    for (int k = 0; k < n; ++k) {
        const double f = pointToPolygonFormFactor(pts[k], e.normal, target.corners,
                                                  target.numCorners, target.normal);
        pf.mean += w[k] * f;
        pf.min = std::min(pf.min, f);
        pf.max = std::max(pf.max, f);
    }
    return pf;
}

// Mean form factor F(receiver <- source) by the receiver's quadrature rule
// applied on its four (virtual) children: 16 points on quads, 12 on
// triangles. Used for near pairs, where the point form factor varies fast.
double fineFormFactor(const Element& r, const Element& s) {
    double f = 0;
    Element child;
    child.numCorners = r.numCorners;
    for (int k = 0; k < 4; ++k) {
        childCorners(r, k, child.corners);
        updateGeometry(child);
        child.normal = r.normal;
        f += child.area * pointFactors(child, s, false).mean;
    }
    return r.area > 0 ? f / r.area : 0.0;
}

// Whether one of the points pointFactors(e, target, true) samples lies on or
// behind target's plane, where the one-sided target gives it nothing: its
// min == 0 test for a pair that faces at all, without the form factors.
bool samplesBehind(const Element& e, const Element& target) {
    Vec3 pts[9];
    double w[9];
    const int n = samplePoints(e, true, pts, w);
    for (int k = 0; k < n; ++k) {
        if ((pts[k] - target.corners[0]).dot(target.normal) <= 0) return true;
    }
    return false;
}

// Past a variation of 1/4 the 4-point mean is off by percents: refine the
// quadrature (Gauss on the four quarters).
constexpr double kFineQuadratureVariation = 0.25;

// Fills the link's form factor F(receiver <- source) and its variation:
// the exact point-to-polygon form factor (accurate for near and far pairs)
// integrated over the receiver; its spread over the receiver's points and,
// by the reverse form factor, over the source's points estimate how much the
// kernel varies across either element (the refinement oracle uses it). A
// source that may not split needs no spread of its own (0: nothing reads it
// for a leaf at the area limit), only whether part of it is behind the
// receiver.
void linkFormFactor(const Element& r, const Element& s, bool sourceMaySplit, Link& l) {
    const PointFactors atR = pointFactors(r, s, true);
    if (!(atR.max > 0)) {
        l.formFactor = 0;
        return;
    }
    const double varR = (atR.max - atR.min) / atR.mean;
    double varS = 0;
    bool sourceHorizon = false;
    if (sourceMaySplit) {
        const PointFactors atS = pointFactors(s, r, true);
        varS = atS.max > 0 ? (atS.max - atS.min) / atS.mean : 0.0;
        sourceHorizon = atS.min == 0;
    } else {
        sourceHorizon = samplesBehind(s, r);
    }
    l.formFactor = float(varR > kFineQuadratureVariation ? fineFormFactor(r, s) : atR.mean);
    l.receiverVariation = float(varR);
    l.sourceVariation = float(varS);
    // Part of one element behind the other's plane (or below its horizon)
    // sees nothing of it: a visibility edge like a shadow's, e.g. the floor
    // under a wall's plane, which must not get the wall's light.
    l.horizon = atR.min == 0 || sourceHorizon;
    l.edgeOnReceiver = atR.min == 0;
}

// The same mean form factor without the variation estimates.
double meanFormFactor(const Element& r, const Element& s) {
    const PointFactors atR = pointFactors(r, s, false);
    if (!(atR.max > 0)) return 0.0;
    const double varR = (atR.max - atR.min) / atR.mean;
    return varR > kFineQuadratureVariation ? fineFormFactor(r, s) : atR.mean;
}

// Quadrant (0..3) of a sample in the (s, t) square: which part of the
// element it lies in, to tell on which side a shadow boundary runs.
int quadrant(double s, double t) { return (s >= 0.5 ? 1 : 0) + (t >= 0.5 ? 2 : 0); }

// Spread (max - min) of the unblocked fraction over the quadrants that got
// at least one ray.
double quadrantSpread(const int* hit, const int* total) {
    double lo = 1, hi = 0;
    for (int q = 0; q < 4; ++q) {
        if (total[q] == 0) continue;
        const double f = double(hit[q]) / total[q];
        lo = std::min(lo, f);
        hi = std::max(hi, f);
    }
    return hi > lo ? hi - lo : 0.0;
}

// Sets the link's visibility: the fraction of jittered shadow rays between
// the two elements that arrive. Rays whose ends face away from each other
// carry no energy and are not counted. Where the rays disagree, the side
// whose quadrants disagree more holds the shadow boundary (a wall standing
// on a floor element, rather than the penumbra of a large light).
// Deterministic: the jitter is seeded by (seed, receiver, source).
void linkVisibility(const SolverState& st, int ri, int si, Link& l, RayCounter& rays) {
    const int n = st.settings.visibilityRays;
    l.visibility = 1;
    if (n == 0) return;
    const Element& r = st.elements[ri];
    const Element& s = st.elements[si];
    SplitMix64 rng = linkRng(st.settings.seed, 0x9E3779B97F4A7C15ull, ri, si);
    double rs[1024], rt[1024], ss[1024], sst[1024];
    nRooks(rng, n, rs, rt);
    nRooks(rng, n, ss, sst);
    Vec3 origins[1024], targets[1024];
    std::uint8_t quad[1024], open[1024];
    int valid = 0;
    for (int i = 0; i < n; ++i) {
        const Vec3 x = elementPoint(r, rs[i], rt[i]);
        const Vec3 y = elementPoint(s, ss[i], sst[i]);
        const Vec3 d = y - x;
        if (d.dot(r.normal) <= 0 || d.dot(s.normal) >= 0) continue;
        origins[valid] = x + st.rayOffset * r.normal;
        targets[valid] = y + st.rayOffset * s.normal;
        quad[valid] = std::uint8_t(quadrant(rs[i], rt[i]) | quadrant(ss[i], sst[i]) << 2);
        ++valid;
    }
    if (valid == 0) {
        l.visibility = 0;
        return;
    }
    castShadowRays(*st.visibility, origins, targets, valid, open, rays);
    int unblocked = 0, hitR[4] = {0}, totR[4] = {0}, hitS[4] = {0}, totS[4] = {0};
    for (int i = 0; i < valid; ++i) {
        unblocked += open[i];
        hitR[quad[i] & 3] += open[i];
        ++totR[quad[i] & 3];
        hitS[quad[i] >> 2] += open[i];
        ++totS[quad[i] >> 2];
    }
    l.visibility = float(double(unblocked) / valid);
    if (l.visibility > 0 && l.visibility < 1) {
        l.edgeOnReceiver = quadrantSpread(hitR, totR) >= quadrantSpread(hitS, totS);
    }
}

bool canSplit(const SolverState& st, const Element& e) { return e.area >= 4 * st.minArea; }

bool makeLink(const SolverState& st, int ri, int si, Link& out, RayCounter& rays) {
    linkFormFactor(st.elements[ri], st.elements[si], canSplit(st, st.elements[si]), out);
    if (!(out.formFactor > 0)) return false;
    out.source = si;
    linkVisibility(st, ri, si, out, rays);
    return true;
}

// A link receiver <- source between any two nodes (elements or clusters).
bool makeNodeLink(const SolverState& st, int ri, int si, Link& out, RayCounter& rays) {
    if (isCluster(ri) || isCluster(si)) return makeClusterLink(st, ri, si, out, rays);
    return makeLink(st, ri, si, out, rays);
}

// True when some corner of b lies strictly in front of a's plane.
bool anyCornerInFront(const Element& a, const Element& b) {
    const double tol = 1e-9 * std::sqrt(std::max(a.area, b.area));
    for (int k = 0; k < b.numCorners; ++k) {
        if ((b.corners[k] - a.centroid).dot(a.normal) > tol) return true;
    }
    return false;
}

bool canSplitNode(const SolverState& st, int node) {
    return isCluster(node) || canSplit(st, st.elements[node]);
}

// The refinement oracle: BF refinement (Hanrahan et al. 1991, §4) weighted
// by each link's uncertainty. A link's error estimate is the power it brings
// to its receiver, rho_r * B_s * F * A_r, times its uncertainty: the relative
// variation of the point form factor across the receiver or the source, or 1
// where the shadow rays disagree or part of one element sees nothing of the
// other (a shadow boundary crosses the pair). It is refined when that exceeds
// bfEpsilon times the emitted power, on the side its error comes from: the
// element across which the kernel varies, or for a shadow the one across
// which the rays' outcome varies.
//
// Weighting by A_r bounds the area-weighted error; a radiance-only criterion
// would refine every concave edge down to min_area, since adjacent elements
// keep F ~ 0.2 at every scale. The coherent errors that leaves at corners are
// removed by normalizeTransport(). Shadows on contact elements (something
// stands on or cuts through them, like a wall on a floor) are the exception:
// they are refined to the radiance error, since a light leak along a contact
// is a thin strip but plain to see.
struct LinkError {
    double error;
    Action action;
    double receiverShadow;  // the part of error that a receiver split removes
};

// In an incremental update, a shadow that crosses a link from the changed
// face splits the link's source only while the source has at least this many
// min-area cells: the finer levels are there to give the light its outline,
// and with the receivers' mesh kept (AR), splitting such a small source for a
// shadow changes what the receiver gets by nothing measurable. bench_dynamic
// (AR, Cornell box; links after step 1; rel L2 against naive at steps 1, 2):
// no cap 95.5k, 1.755%, 1.968%; 16: 90.4k, same errors; 64: 89.2k, 1.756%,
// 1.969%; 256: 88.9k, 1.757%, 1.970%; 1024: 88.8k, 1.769%, 1.984%; no
// shadow splits at all: 88.7k, 1.772%, 2.224%. The update took half the time.
constexpr double kShadowSplitMinCells = 64;

// Whether a shadow across a link may split its source s (see above).
bool shadowSplitsSource(const SolverState& st, const Element& s) {
    return st.refineSource.empty() || s.area >= kShadowSplitMinCells * st.minArea;
}

LinkError linkError(const SolverState& st, const Element& r, const Link& l) {
    const Element& s = st.elements[l.source];
    const bool splitR = canSplit(st, r), splitS = canSplit(st, s);
    LinkError e{0.0, kKeep, 0.0};
    if (!splitR && !splitS) return e;
    const double power =
        (r.reflectance.cast<double>() * s.radiosity).maxCoeff() * l.formFactor * r.area;
    const bool partly = l.visibility > 0 && l.visibility < 1;
    const bool shadow = partly || l.horizon;
    const double shadowErr = shadow ? (r.contact ? power * st.emittedArea / r.area : power) : 0.0;
    const double errR = splitR ? power * l.receiverVariation : 0.0;
    const double errS = splitS ? power * l.sourceVariation : 0.0;
    const Action larger = splitR && (!splitS || r.area >= s.area) ? kSplitReceiver : kSplitSource;
    if (st.settings.bfEpsilon == 0) {
        // Uniform refinement: split the larger element until both are small.
        e.error = std::numeric_limits<double>::infinity();
        e.action = larger;
    } else if (shadowErr >= std::max(errR, errS)) {
        e.error = shadowErr;
        e.action = (l.edgeOnReceiver && splitR) || !splitS ? kSplitReceiver : kSplitSource;
        if (e.action == kSplitReceiver) e.receiverShadow = shadowErr;
        if (e.action == kSplitSource && !shadowSplitsSource(st, s)) e.action = kKeep;
    } else {
        e.error = std::max(errR, errS);
        e.action = errR >= errS ? kSplitReceiver : kSplitSource;
    }
    return e;
}

// The largest thickness, relative to its radius, of a cluster that may
// receive light as a whole (see flatReceiver).
constexpr double kFlatReceiver = 0.05;

// Whether a cluster may receive light as a whole: every patch faces within
// about 18 degrees of its mean normal, they lie in one plane to within
// kFlatReceiver of its radius, and no other surface stands on or cuts
// through any of them (one visibility for a box's top in and out of the box
// that crosses it lit the part inside).
bool flatReceiver(const Cluster& c) {
    return c.minNormalCosine >= 0.95 && c.thickness <= kFlatReceiver * c.radius && !c.contact;
}

// How much more a partly blocked cluster link to a contact patch counts in
// the oracle. Measured on test_large_inputs' intersecting boxes and chairs
// and bench_scale's 10k room, max hidden B / mean visible B (boxes, chairs)
// and links: 1 (no boost) 0.0216, 0.0143, 775k; 4: 0.0130, 0.0118, 778k;
// 16: 0.0122, 0.0107, 819k; 64: 0.0122, 0.0082, 862k; unbounded, as patch
// links' emitted area / patch area: 0.0122, 0.0082, 2.45M (2.6 x the time).
constexpr double kContactClusterBoost = 16;

// The oracle for a link with a cluster at either end. Its transfer is
// bounded by rho_r * B_s * A_r * min(1, A_s / (pi g^2)), g the gap between
// the two bounding spheres (every cosine taken as 1), and its uncertainty is
// the link's variation (the kernel's spread over the spheres plus the
// clusters' orientation models), or 1 where the shadow rays disagree or no
// sampled pair faced: the error is their product, capped at the bound.
// Spheres that meet cannot be linked, nor can a receiving cluster whose
// patches face different ways. The larger node splits (a cluster into
// its children), or the other where the larger is a patch at the area limit.
LinkError clusterLinkError(const SolverState& st, int r, const Link& l) {
    const int s = l.source;
    if (r == s) return {std::numeric_limits<double>::infinity(), kSplitBoth, 0.0};
    const bool splitR = canSplitNode(st, r), splitS = canSplitNode(st, s);
    const double rr = nodeRadius(st, r), rs = nodeRadius(st, s);
    const Action larger = splitR && (!splitS || rr >= rs) ? kSplitReceiver : kSplitSource;
    const double gap = (nodeCentroid(st, s) - nodeCentroid(st, r)).norm() - rr - rs;
    if (gap <= 0 || st.settings.bfEpsilon == 0) {
        return {std::numeric_limits<double>::infinity(), larger, 0.0};
    }
    const double bound = (nodeReflectance(st, r).cast<double>() * nodeRadiosity(st, s)).maxCoeff() *
                         nodeArea(st, r) * std::min(1.0, nodeArea(st, s) / (M_PI * gap * gap));
    if (isCluster(r) && !flatReceiver(st.clusters[~r])) {
        // A receiving cluster hands the same irradiance to all its patches:
        // only right when they face the same way in one plane (parallel
        // patches at other heights, like a chair leg's top inside its seat,
        // see different things). Mixed ones split however
        // little they get (with them, the leaf correction made for the base
        // lighting put a side-wall light 7% off naive in FE, 2.3% without).
        return {std::numeric_limits<double>::infinity(), kSplitReceiver, 0.0};
    }
    const bool shadow = (l.visibility > 0 && l.visibility < 1) || l.horizon;
    const double u =
        shadow ? 1.0 : std::min(1.0, double(std::max(l.receiverVariation, l.sourceVariation)));
    if (isCluster(s) && splitS && !st.clusterMaxRadiosity.empty()) {
        // A source cluster sends its mean radiosity, right only where the
        // kernel is the same across it: a lamp among dark ceiling patches
        // lights the floor below more than the ceiling's mean does. The error
        // of the mean is at most the kernel's variation across the source
        // times how far its brightest part is above the mean. Without this
        // term the clustered 16 x 16 room's lamp delivered 96.5% of its power
        // (all-pairs 100.0%) and the room absorbed 0.992 of what it emitted;
        // with it 100.6% and 0.997.
        const double spread = st.clusterMaxRadiosity[~s] - nodeRadiosity(st, s).maxCoeff();
        const double nonUniform = nodeReflectance(st, r).maxCoeff() * spread * nodeArea(st, r) *
                                  std::min(1.0, nodeArea(st, s) / (M_PI * gap * gap)) *
                                  std::min(1.0, double(l.sourceVariation));
        if (nonUniform > bound * u) return {nonUniform, kSplitSource, 0.0};
    }
    if (shadow && splitR && !isCluster(r) && st.elements[r].contact) {
        // A patch that another surface stands on or cuts through, partly
        // seen: the shadow's edge is likely the contact line across it (a
        // floor patch half inside a box, whose inside must stay dark). Its
        // links refine further, toward the larger end as any, so the
        // source keeps its accuracy (splitting the patch first starved the
        // source's refinement: instanced chairs 12.9% apart).
        const double error = bound * u * kContactClusterBoost;
        return {error, larger, larger == kSplitReceiver ? error : 0.0};
    }
    return {bound * u, larger, 0.0};
}

// The refinement flag of a link's source in an incremental update.
std::uint8_t sourceFlag(const SolverState& st, int node) {
    if (!isCluster(node)) return st.refineSource[node];
    return st.clusterRefineSource.empty() ? kRefineNone : st.clusterRefineSource[~node];
}

// Fills actions (one per link of receiver ri; left empty when all stay).
// Shadow boundaries crossing a receiver are coherent across its links (one
// wall blocks every piece of a finely split light), so they also count
// together: when their sum is over the threshold, all of them split the
// receiver.
void decideReceiver(const SolverState& st, int ri, std::vector<std::uint8_t>& actions) {
    const bool clusterReceiver = isCluster(ri);
    const std::vector<Link>& ls = nodeLinks(st, ri);
    const double threshold = st.settings.bfEpsilon * st.emittedPower;
    const bool incremental = !st.refineSource.empty();
    if (incremental) {
        // An incremental update refines only the flagged sources' links.
        bool any = false;
        for (const Link& l : ls) any = any || sourceFlag(st, l.source) != kRefineNone;
        if (!any) return;
    }
    const bool receiverLeaf = !clusterReceiver && st.elements[ri].leaf();
    thread_local std::vector<LinkError> errs;
    errs.resize(ls.size());
    double shadowSum = 0;
    for (size_t k = 0; k < ls.size(); ++k) {
        const std::uint8_t flag = incremental ? sourceFlag(st, ls[k].source) : kRefineBoth;
        // A cluster receiver splits into nodes that exist: always allowed.
        const bool receiverMay = st.receiverSplits || clusterReceiver;
        if (flag == kRefineNone || (flag == kRefineReceiverOnly && !receiverMay)) {
            errs[k] = LinkError{0.0, kKeep, 0.0};
            continue;
        }
        errs[k] = clusterReceiver || isCluster(ls[k].source)
                      ? clusterLinkError(st, ri, ls[k])
                      : linkError(st, st.elements[ri], ls[k]);
        if (flag == kRefineReceiverOnly && errs[k].action != kSplitReceiver) {
            errs[k] = LinkError{0.0, kKeep, 0.0};
            continue;
        }
        if (!st.receiverSplits && errs[k].action == kSplitReceiver && receiverLeaf) {
            // AR keeps the other patches' quadtrees as they are (paper §3.1),
            // but its links may move onto children they already have: no new
            // elements, and the light reaches them at the base's resolution
            // (bench_dynamic: AR's point error 3.0% -> 2.3% on step 1).
            const int source = ls[k].source;
            const bool forShadow = errs[k].receiverShadow > 0;
            const bool may =
                canSplitNode(st, source) &&
                (!forShadow || isCluster(source) || shadowSplitsSource(st, st.elements[source]));
            errs[k].action = may ? kSplitSource : kKeep;
            errs[k].receiverShadow = 0;
        }
        shadowSum += errs[k].receiverShadow;
    }
    const bool shadowSplit = shadowSum > threshold;
    for (size_t k = 0; k < ls.size(); ++k) {
        const LinkError& e = errs[k];
        const bool refine =
            e.action != kKeep && (e.error > threshold || (shadowSplit && e.receiverShadow > 0));
        if (!refine) continue;
        if (actions.empty()) actions.assign(ls.size(), kKeep);
        actions[k] = e.action;
    }
}

}  // namespace

void markContacts(SolverState& st, int first, int last) {
    RayFpuScope fpu;
    for (int e = first; e < last; ++e) {
        Element& el = st.elements[e];
        // Segments across the element just above it: blocked when another
        // surface stands on or passes through it.
        const double lift = st.rayOffset + 1e-3 * std::sqrt(el.area);
        Vec3 from[4], to[4];
        int n = 0;
        auto inset = [&](const Vec3& p) {
            return Vec3(p + 0.01 * (el.centroid - p) + lift * el.normal);
        };
        if (el.numCorners == 4) {
            from[n] = inset(el.corners[0]), to[n++] = inset(el.corners[2]);
            from[n] = inset(el.corners[1]), to[n++] = inset(el.corners[3]);
            from[n] = inset(0.5 * (el.corners[0] + el.corners[1]));
            to[n++] = inset(0.5 * (el.corners[2] + el.corners[3]));
            from[n] = inset(0.5 * (el.corners[1] + el.corners[2]));
            to[n++] = inset(0.5 * (el.corners[3] + el.corners[0]));
        } else {
            for (int k = 0; k < 3; ++k) {
                from[n] = inset(el.corners[k]);
                to[n++] = inset(0.5 * (el.corners[(k + 1) % 3] + el.corners[(k + 2) % 3]));
            }
        }
        el.contact = st.visibility->unblockedCount(from, to, n) < n;
    }
}

void linkRoots(SolverState& st, tbb::task_arena& arena) {
    const int n = st.numRoots;
    st.gatherStale = true;
    st.links.assign(st.elements.size(), {});
    if (!st.clusters.empty()) {
        // Clustered: everything starts as the top cluster's light onto itself.
        st.clusterLinks.assign(st.clusters.size(), {});
        Link self;
        RayCounter rays;
        makeClusterLink(st, ~0, ~0, self, rays);
        st.clusterLinks[0].push_back(self);
        return;
    }
    chunkedFor(st, arena, n, 1, [&](const tbb::blocked_range<int>& range) {
        RayFpuScope fpu;
        RayCounter rays;
        for (int ri = range.begin(); ri < range.end(); ++ri) {
            const Element& r = st.elements[ri];
            for (int si = 0; si < n; ++si) {
                if (si == ri) continue;
                const Element& s = st.elements[si];
                if (!anyCornerInFront(r, s) || !anyCornerInFront(s, r)) continue;
                Link l;
                if (makeLink(st, ri, si, l, rays)) st.links[ri].push_back(l);
            }
        }
        st.rays += rays.count;
        st.rayNanoseconds += rays.nanoseconds;
    });
}

namespace {

// Keeps node r's link list in the journal before its first change. Not
// thread safe: call it serially.
void saveLinks(SolverState& st, int r) {
    ArJournal* j = st.journal;
    if (j == nullptr) return;
    if (isCluster(r)) {
        if (j->clusterSaved[~r]) return;
        j->clusterSaved[~r] = 1;
        j->lists.push_back({r, st.clusterLinks[~r]});
        return;
    }
    if (r >= j->elementsBefore || j->saved[r]) return;
    j->saved[r] = 1;
    j->lists.push_back({r, st.links[r]});
}

// SolverState::clusterMaxRadiosity from the nodes' current radiosity.
void updateClusterMaxRadiosity(SolverState& st) {
    const int nc = static_cast<int>(st.clusters.size());
    st.clusterMaxRadiosity.assign(nc, 0.0);
    for (int c = nc - 1; c >= 0; --c) {  // children after their parents
        const Cluster& cl = st.clusters[c];
        double m = 0;
        for (int k = cl.firstChild; k < cl.firstChild + cl.numChildren; ++k) {
            const int child = st.clusterChildren[k];
            m = std::max(m, isCluster(child) ? st.clusterMaxRadiosity[~child]
                                             : st.elements[child].radiosity.maxCoeff());
        }
        st.clusterMaxRadiosity[c] = m;
    }
}

}  // namespace

bool refinePass(SolverState& st, tbb::task_arena& arena) {
    updateClusterMaxRadiosity(st);
    // Receivers are the elements [0, n) and then the clusters: receiver i is
    // node nodeOf(i). A pass decides for every receiver, or in a limited
    // refinement for the candidates only; then everything it does costs in
    // proportion to what it decided, not to the mesh (a light update's
    // passes split a few hundred links of a mesh of any size).
    const int n = static_cast<int>(st.elements.size());
    const int nc = static_cast<int>(st.clusters.size());
    auto nodeOf = [n](int i) { return i < n ? i : ~(i - n); };
    const int count = st.refineLimited ? static_cast<int>(st.refineCandidates.size()) : n + nc;
    auto receiverOf = [&](int j) {
        if (!st.refineLimited) return j;
        const int node = st.refineCandidates[j];
        return isCluster(node) ? n + ~node : node;
    };

    // 1. Decide, per receiver (or per candidate): actions[j] for receiver
    // receiverOf(j), one per link.
    std::vector<std::vector<std::uint8_t>> actions(count);
    // Whether a link splits its receiver or its source: the element to split.
    auto splitTarget = [&](int ri, const Link& l, std::uint8_t action) {
        if (action == kKeep || action == kSplitBoth) return -1;
        const int target = action == kSplitReceiver ? ri : l.source;
        // Clusters have their children already.
        return !isCluster(target) && st.elements[target].leaf() ? target : -1;
    };
    // A full pass flags the elements to split as it decides (a list would
    // need sorting); a limited one lists them after.
    std::vector<std::atomic<std::uint8_t>> split(st.refineLimited ? 0 : n);
    for (auto& a : split) a.store(0, std::memory_order_relaxed);
    arena.execute([&] {
        tbb::parallel_for(tbb::blocked_range<int>(0, count, 64),
                          [&](const tbb::blocked_range<int>& range) {
                              for (int j = range.begin(); j < range.end(); ++j) {
                                  const int ri = nodeOf(receiverOf(j));
                                  decideReceiver(st, ri, actions[j]);
                                  if (split.empty()) continue;
                                  const auto& ls = nodeLinks(st, ri);
                                  for (size_t k = 0; k < actions[j].size(); ++k) {
                                      const int target = splitTarget(ri, ls[k], actions[j][k]);
                                      if (target >= 0)
                                          split[target].store(1, std::memory_order_relaxed);
                                  }
                              }
                          });
    });
    // The receivers with something to split, in receiver order (candidates
    // are in no particular order), and the elements to split.
    std::vector<int> work;
    for (int j = 0; j < count; ++j) {
        if (!actions[j].empty()) work.push_back(j);
    }
    if (work.empty()) return false;
    if (st.refineLimited) {
        std::sort(work.begin(), work.end(),
                  [&](int a, int b) { return receiverOf(a) < receiverOf(b); });
    }
    st.gatherStale = true;
    std::vector<int> toSplit;
    if (split.empty()) {
        for (int j : work) {
            const int ri = nodeOf(receiverOf(j));
            const auto& ls = nodeLinks(st, ri);
            for (size_t k = 0; k < actions[j].size(); ++k) {
                const int target = splitTarget(ri, ls[k], actions[j][k]);
                if (target >= 0) toSplit.push_back(target);
            }
        }
        std::sort(toSplit.begin(), toSplit.end());
        toSplit.erase(std::unique(toSplit.begin(), toSplit.end()), toSplit.end());
    } else {
        for (int e = 0; e < n; ++e) {
            if (split[e].load(std::memory_order_relaxed)) toSplit.push_back(e);
        }
    }

    // 2. Create children serially, in element order. The arrays grow by
    // what this pass needs plus an eighth, not by doubling: at a million
    // faces the element array is 600 MB, and a doubled one held as much
    // again unused through the rest of the solve.
    const std::size_t need = st.elements.size() + 4 * toSplit.size();
    if (need > st.elements.capacity()) {
        st.elements.reserve(need + need / 8);
        st.links.reserve(need + need / 8);
    }
    for (int e : toSplit) {
        subdivide(st.elements, e);
        if (!st.refineSource.empty()) {
            st.refineSource.resize(st.elements.size(), st.refineSource[e]);
        }
    }
    markContacts(st, n, static_cast<int>(st.elements.size()));
    st.links.resize(st.elements.size());

    // 3. Replace split links, per receiver. Receiver r's task writes only r's
    // list and pushed[w] (w: r's place in `work`): the links for r's own
    // children, whose only parent is r. They join their receivers' lists
    // after the parallel loop, since an older child may be a receiver being
    // rewritten by another task.
    struct Pushed {
        int receiver;
        Link link;
    };
    std::vector<std::vector<Pushed>> pushed(work.size());
    for (int j : work) saveLinks(st, nodeOf(receiverOf(j)));
    // Only the receivers with something to split, one at a time: their
    // costs differ by orders of magnitude and bunch up in id order.
    chunkedFor(
        st, arena, static_cast<int>(work.size()), 1, [&](const tbb::blocked_range<int>& range) {
            RayFpuScope fpu;
            RayCounter rays;
            int kids[32], sourceKids[32];
            for (int w = range.begin(); w < range.end(); ++w) {
                const int j = work[w];
                const int ri = nodeOf(receiverOf(j));
                std::vector<Link>& list = nodeLinks(st, ri);
                std::vector<Link> kept;
                std::vector<Link> old = std::move(list);
                kept.reserve(old.size());
                auto pushTo = [&](int node, const Link& l) { pushed[w].push_back({node, l}); };
                for (size_t k = 0; k < old.size(); ++k) {
                    const Link& l = old[k];
                    Link nl;
                    switch (actions[j][k]) {
                        case kKeep:
                            kept.push_back(l);
                            break;
                        case kSplitReceiver: {
                            const int m = nodeChildren(st, ri, kids);
                            for (int c = 0; c < m; ++c) {
                                if (makeNodeLink(st, kids[c], l.source, nl, rays))
                                    pushTo(kids[c], nl);
                            }
                            break;
                        }
                        case kSplitSource: {
                            const int m = nodeChildren(st, l.source, sourceKids);
                            for (int c = 0; c < m; ++c) {
                                if (makeNodeLink(st, ri, sourceKids[c], nl, rays))
                                    kept.push_back(nl);
                            }
                            break;
                        }
                        case kSplitBoth: {
                            // A cluster's light onto itself: its children's onto
                            // each other (a planar patch does not see itself).
                            const int m = nodeChildren(st, ri, kids);
                            for (int a = 0; a < m; ++a) {
                                for (int b = 0; b < m; ++b) {
                                    if (a == b && !isCluster(kids[a])) continue;
                                    if (makeNodeLink(st, kids[a], kids[b], nl, rays))
                                        pushTo(kids[a], nl);
                                }
                            }
                            break;
                        }
                    }
                }
                list = std::move(kept);
            }
            st.rays += rays.count;
            st.rayNanoseconds += rays.nanoseconds;
        });
    auto addCandidate = [&](int node) {
        if (!st.refineLimited) return;
        std::uint8_t& flag =
            isCluster(node) ? st.candidateCluster[~node] : st.candidateElement[node];
        if (!flag) st.refineCandidates.push_back(node);
        flag = 1;
    };
    if (st.refineLimited) {
        // The next pass decides again only for the receivers whose lists
        // changed: a link's decision depends on the link and on its source's
        // radiosity, and no sweep runs between the passes (the new nodes'
        // links are new).
        for (int node : st.refineCandidates) {
            (isCluster(node) ? st.candidateCluster[~node] : st.candidateElement[node]) = 0;
        }
        std::vector<int> changed;
        changed.reserve(work.size());
        for (int j : work) changed.push_back(nodeOf(receiverOf(j)));
        st.refineCandidates.clear();
        st.candidateElement.resize(st.elements.size(), 0);
        for (int node : changed) addCandidate(node);
    }
    // The pushed links, receiver by receiver in node order (elements, then
    // clusters), each receiver's in the order they were made.
    std::vector<Pushed> all;
    for (const auto& p : pushed) all.insert(all.end(), p.begin(), p.end());
    std::stable_sort(all.begin(), all.end(), [](const Pushed& a, const Pushed& b) {
        // Elements (>= 0) first, in id order, then clusters (~c) in c order.
        const bool ca = isCluster(a.receiver), cb = isCluster(b.receiver);
        if (ca != cb) return cb;
        return ca ? ~a.receiver < ~b.receiver : a.receiver < b.receiver;
    });
    for (size_t k = 0; k < all.size();) {
        const int r = all[k].receiver;
        saveLinks(st, r);
        std::vector<Link>& list = nodeLinks(st, r);
        for (; k < all.size() && all[k].receiver == r; ++k) list.push_back(all[k].link);
        addCandidate(r);
    }
    return true;
}

void beginLimitedRefinement(SolverState& st, tbb::task_arena& arena) {
    const int n = static_cast<int>(st.elements.size());
    const int nc = static_cast<int>(st.clusters.size());
    st.candidateElement.assign(n, 0);
    st.candidateCluster.assign(nc, 0);
    arena.execute([&] {
        tbb::parallel_for(
            tbb::blocked_range<int>(0, n + nc, 1024), [&](const tbb::blocked_range<int>& range) {
                for (int i = range.begin(); i < range.end(); ++i) {
                    const int node = i < n ? i : ~(i - n);
                    bool any = false;
                    for (const Link& l : nodeLinks(st, node)) {
                        if (sourceFlag(st, l.source) != kRefineNone) {
                            any = true;
                            break;
                        }
                    }
                    (i < n ? st.candidateElement[i] : st.candidateCluster[i - n]) = any ? 1 : 0;
                }
            });
    });
    st.refineCandidates.clear();
    for (int i = 0; i < n; ++i) {
        if (st.candidateElement[i]) st.refineCandidates.push_back(i);
    }
    for (int c = 0; c < nc; ++c) {
        if (st.candidateCluster[c]) st.refineCandidates.push_back(~c);
    }
    st.refineLimited = true;
}

void endLimitedRefinement(SolverState& st) {
    st.refineLimited = false;
    st.refineCandidates.clear();
    st.refineCandidates.shrink_to_fit();
    st.candidateElement = {};
    st.candidateCluster = {};
}

// Below this relative variation across a receiver, a link's mean form factor
// is taken as exact for every part of the receiver.
constexpr double kSmoothKernelVariation = 0.1;

// How many levels below a link's source the correction looks for the
// source's radiosity distribution (see exactFrom below).
constexpr int kSourceDepth = 3;

// Below this ratio of a cluster's radius to its distance from a leaf, its
// light at the leaf is taken from its centroid (see clusterLightAt); below
// kLeafFarRatio of the leaf's radius to a patch's distance, a patch's light is
// taken at the leaf's centre rather than averaged over the leaf. Chosen on
// the closed box of 1,536 faces (tests/python/test_clustering.py): 0.15 and
// 0.3 leave 0.6% of error there, 0.3 and 0.15 1.5%, at a similar cost.
constexpr double kFarRadiusRatio = 0.15;
constexpr double kLeafFarRatio = 0.3;

// Nearer clusters are still taken whole when the estimated error of doing so
// is under this fraction of the leaf's irradiance: in the full correction,
// and (larger) in a light update's. bench_scale's window light, clustered,
// update budget 1e-4 against 3e-3: room 10k FE 1.655% -> 1.587%, AR 1.544%
// -> 1.475% against naive; Cornell 10k FE 1.353% -> 1.374%, AR 1.263% ->
// 1.292%; Cornell 300k FE 1.11 -> 0.80 s, AR 1.63 -> 1.20 s.
constexpr double kClusterPartError = 1e-4;
constexpr double kUpdateClusterPartError = 3e-3;

namespace {

// The point kernel cos cos A / r^2 (pi times the point form factor) of a
// part at `centroid` with `normal` and `area`, seen from the leaf's centre;
// 0 behind either plane.
double kernelWeight(const Element& leaf, const Vec3& centroid, const Vec3& normal, double area) {
    const Vec3 d = centroid - leaf.centroid;
    const double r2 = d.squaredNorm();
    return std::max(0.0, d.dot(leaf.normal)) * std::max(0.0, -d.dot(normal)) * area / (r2 * r2);
}

// Patch e's mean form factor over the leaf, as cheap as the distance allows:
// the mean over the leaf's points when the leaf's radius is at least
// nearLeaf times the distance; else from the leaf's centre, exactly when e's
// radius is at least nearSource times it, by the point kernel otherwise.
double leafFormFactor(const Element& leaf, double leafRadius, const Element& e, double eRadius,
                      double nearLeaf, double nearSource) {
    const Vec3 d = e.centroid - leaf.centroid;
    const double dist = d.norm();
    // A leaf of no size (a point: pointLinkLight) has no mean to take.
    if (leafRadius > 0 && leafRadius >= nearLeaf * dist) return meanFormFactor(leaf, e);
    if (eRadius >= nearSource * dist) {
        return pointToPolygonFormFactor(leaf.centroid, leaf.normal, e.corners, e.numCorners,
                                        e.normal);
    }
    const double cosR = leaf.normal.dot(d), cosS = -e.normal.dot(d);
    if (cosR <= 0 || cosS <= 0) return 0.0;
    const double d2 = dist * dist;
    return cosR * cosS * e.area / (M_PI * d2 * d2);
}

// The largest channel of a light: of its colour, without the form factor
// that a four-channel light carries beside it (see clusterLightAt).
inline double lightMax(const Rgb& light) { return light.abs().maxCoeff(); }
inline double lightMax(const Eigen::Array4d& light) { return light.head<3>().abs().maxCoeff(); }

// The light (per unit radiosity times radiosity: irradiance in radiance
// units) that node `node` sends to the leaf's centroid, facing along the
// leaf's normal, visibility left out, for the node values value(node)
// (radiosity, or a change of emission; a cluster's is the area mean of its
// children's). A cluster far enough away sends from its centroid by its
// projected area; a nearer one sums its children's, but for those that
// active(node) says send nothing; a patch sends by its mean form factor over
// the leaf. value() returns an Rgb, or an Eigen::Array4d whose fourth
// channel is 1: then the fourth channel of the result is the node's form
// factor at the leaf.
template <class Value, class Active>
auto clusterLightAt(const SolverState& st, const Element& leaf, double leafRadius, double budget,
                    int node, const Value& value, const Active& active)
    -> std::decay_t<decltype(value(node))> {
    using Light = std::decay_t<decltype(value(node))>;
    if (!isCluster(node)) {
        // From afar the kernel hardly varies over the leaf: its centre will
        // do; farther still, over the patch too: the point kernel.
        return leafFormFactor(leaf, leafRadius, st.elements[node], nodeRadius(st, node),
                              kLeafFarRatio, kFarRadiusRatio) *
               value(node);
    }
    const Cluster& c = st.clusters[~node];
    const Vec3 d = c.centroid - leaf.centroid;
    const double dist = d.norm();
    const double ratio = dist > 0 ? c.radius / dist : std::numeric_limits<double>::infinity();
    // The projected-area model is exact for coplanar patches only: mixed
    // orientations must be further off.
    const double far = c.orientationUncertainty > 0.01 ? 0.5 * kFarRadiusRatio : kFarRadiusRatio;
    if (ratio < 1) {
        const Vec3 w = d / dist;
        const double cosR = leaf.normal.dot(w);
        const Light model =
            cosR > 0
                ? Light(projectedArea(st, node, -w) * cosR / (M_PI * dist * dist) * value(node))
                : Light(Light::Zero());
        if (ratio < far) return model;
        // Nearer, the model's error grows as ratio^2 (the kernel's curvature
        // across the cluster) plus its orientation error: good enough when
        // that is a small part of what the leaf receives, unless the
        // cluster reaches across the leaf's horizon.
        const bool straddles = std::abs(d.dot(leaf.normal)) < c.radius;
        if (!straddles && lightMax(model) * (ratio * ratio + c.orientationUncertainty) < budget) {
            return model;
        }
    }
    Light sum = Light::Zero();
    for (int k = c.firstChild; k < c.firstChild + c.numChildren; ++k) {
        const int child = st.clusterChildren[k];
        if (active(child))
            sum += clusterLightAt(st, leaf, leafRadius, budget, child, value, active);
    }
    return sum;
}

// What link l brings to `leaf` with the leaf's own mean form factor fLeaf,
// visibility left out. A coarse source's mean radiosity is right on average
// but not for every receiver: the point kernel from the leaf weights the
// source's parts unequally, and in a room the two correlate (the bright
// middle of a floor sees more of the ceiling than its dim edges), so the
// plain mean loses energy link by link (4% of the indirect light of an empty
// Cornell box). Where the kernel varies across a source with children, its
// descendants down to kSourceDepth levels (or leaves) weight their
// radiosities by the point kernel from the leaf's centre, normalised to
// fLeaf. Uniform radiosity is left as it is (a closed room still gives
// E / (1 - rho)).
// exactFrom below for the source values value(e) (an Rgb per element).
// The values may be any type that adds and scales as light (LinearLight
// records which nodes a light comes from).
template <class Value>
auto exactFromValues(const SolverState& st, const Element& leaf, const Link& l, double fLeaf,
                     const Value& value) -> std::decay_t<decltype(value(l.source))> {
    using Light = std::decay_t<decltype(value(l.source))>;
    const Element& src = st.elements[l.source];
    // Seen from a point (a leaf of no size: the final gather), a part far
    // enough away that the kernel hardly varies across it is taken whole:
    // its mean radiosity is what its parts' kernel-weighted one would be.
    auto farFromPoint = [&](int e) {
        return leaf.area == 0 &&
               nodeRadius(st, e) <
                   kFarRadiusRatio * (st.elements[e].centroid - leaf.centroid).norm();
    };
    if (src.leaf() || l.sourceVariation < kSmoothKernelVariation || farFromPoint(l.source)) {
        return Light(fLeaf * value(l.source));
    }
    Light t = Light::Zero();
    double wsum = 0;
    int stack[4 * kSourceDepth], depth[4 * kSourceDepth], top = 0;
    for (int c = src.firstChild; c < src.firstChild + 4; ++c) stack[top] = c, depth[top++] = 1;
    while (top > 0) {
        --top;
        const int c = stack[top], level = depth[top];
        const Element& part = st.elements[c];
        if (!part.leaf() && level < kSourceDepth && !farFromPoint(c)) {
            for (int k = part.firstChild; k < part.firstChild + 4; ++k) {
                stack[top] = k, depth[top++] = level + 1;
            }
            continue;
        }
        const double w = kernelWeight(leaf, part.centroid, part.normal, part.area);
        t += w * value(c);
        wsum += w;
    }
    return wsum > 0 ? Light(fLeaf / wsum * t) : Light(fLeaf * value(l.source));
}

Rgb exactFrom(const SolverState& st, const Element& leaf, const Link& l, double fLeaf) {
    return exactFromValues(st, leaf, l, fLeaf,
                           [&](int e) -> const Rgb& { return st.elements[e].radiosity; });
}

// What the links along leaf li's chain (its own, its ancestors' and the
// clusters' above its root) bring. Patch links whose source take(source)
// accepts add, for the source values value(e), to `hierarchical` with the
// links' form factors and to `exact` at the leaf's resolution: exactOf(link,
// own, leafF) with leafF() the leaf's own mean form factor (the link's, own,
// where the kernel hardly varies across the receiver, else leafFactor(leaf,
// source)), computed only if exactOf calls it.
// Visibility included. Cluster-source links, and all the clusters' links, go
// to onCluster(link). Link lists of the nodes that visit(node) rejects are
// skipped.
template <class Value, class Take, class LeafFactor, class ExactOf, class Visit, class OnCluster>
void leafChainLight(const SolverState& st, int li, const Value& value, const Take& take,
                    const LeafFactor& leafFactor, const ExactOf& exactOf, const Visit& visit,
                    const OnCluster& onCluster, Rgb& hierarchical, Rgb& exact) {
    const Element& leaf = st.elements[li];
    forEachChainList(st, li, [&](int node, const std::vector<Link>& links) {
        if (!visit(node)) return;
        for (const Link& l : links) {
            if (isCluster(node) || isCluster(l.source)) {
                onCluster(l);
                continue;
            }
            if (!take(l.source)) continue;
            hierarchical += double(l.formFactor) * l.visibility * value(l.source);
            // The leaf's own links are at its resolution; where the kernel
            // hardly varies across an ancestor, its mean is the leaf's too:
            // skip the evaluation.
            const bool own = node == li || l.receiverVariation < kSmoothKernelVariation;
            auto leafF = [&] {
                return own ? double(l.formFactor) : leafFactor(leaf, st.elements[l.source]);
            };
            exact += double(l.visibility) * exactOf(l, own, leafF);
        }
    });
}

constexpr double kMinTransportScale = 0.5, kMaxTransportScale = 2.0;

// Shadow rays per leaf, per visibility ray of a link, for the leaf's own
// visibility of its partly blocked cluster links (normalizeTransport).
constexpr int kLeafVisibilityRays = 8;
// A link's share of them under this many: too few to tell its visibility at
// the leaf from its own (its estimate would be noise), it keeps its own.
constexpr int kMinLeafVisibilityRays = 4;
// The same in an AR update's correction, of the change's light. bench_scale,
// clustered, AR against naive with 1 / 2 / none: room 1k 1.19% / 1.15% /
// 1.25%, 10k 2.15% / 2.11% / 2.35%; Cornell 10k 1.35% / 1.33% / 1.38%. AR at
// 100k faces took 0.45 s with 1 (room; Cornell 0.43 s; 0.44 / 0.41 s
// without), 0.63-0.74 s with 2 (a busier machine).
constexpr int kUpdateLeafVisibilityRays = 1;
// Shadow rays per partly blocked link from a source with children, at a leaf,
// in a light update's corrections (correctTransport).
constexpr int kPatchLinkRays = 8;

// Whether the light link l brings is off by the correlation of its
// visibility with its source's radiosity: a partly blocked link from an
// element with children (their radiosities differ). The link's visibility
// is the fraction of rays to points spread evenly over the source, but
// where the source is hidden (the floor under a block that stands on it,
// the floor in the block's shadow) it is also dark, so mean radiosity times
// mean visibility counts that darkness twice. Such a link takes the leaf's
// own visibility of the source's light (rays to points drawn by A * B), as
// every partly blocked cluster link does. In the closed Cornell box (a black
// front wall) the leaves absorbed 0.981 of the emitted power at bf_epsilon
// 3e-3 and 0.992 at 1e-4 with the links' own visibility, 1.000 and 1.001
// with the leaf's (tests/python/test_energy.py). A leaf source is uniform:
// the link's own rays, spread over the receiver too, are the better
// estimate there.
bool radiosityCorrelated(const SolverState& st, const Link& l) {
    return l.visibility > 0 && l.visibility < 1 && !isCluster(l.source) &&
           !st.elements[l.source].leaf();
}

// A leaf's partly blocked link (radiosityCorrelated): its light and form
// factor at the leaf, visibility left out, and its visibility at the leaf.
struct PartialLink {
    const Link* link;
    Rgb light;
    double formFactor;
    double visibility = 0;
};

template <class Value>
LightSampling lightSampling(const SolverState& st, const Value& value) {
    LightSampling ls;
    const int n = static_cast<int>(st.elements.size());
    ls.element.resize(n);
    for (int e = 0; e < n; ++e) {
        ls.element[e] = float(st.elements[e].area * value(e).abs().sum());
    }
    ls.roots.assign(st.clusterRoots.size() + 1, 0.0);
    for (size_t k = 0; k < st.clusterRoots.size(); ++k) {
        ls.roots[k + 1] = ls.roots[k] + ls.element[st.clusterRoots[k]];
    }
    return ls;
}

// A partly blocked cluster link's visibility is an average over all the
// patches of both nodes, the hidden ones too (a box top's patches and the
// box's bottom inside the floor alike): at the leaf, rays from its centre to
// the source's light say how much of it arrives (with overLeaf, rays from
// points over it). leafRays of them, shared among the leaf's partly blocked
// links by their light (stratified); a link whose share is under
// kMinLeafVisibilityRays keeps its own visibility and casts none. Sets each
// link's visibility.
void partialVisibility(const SolverState& st, const Element& leaf, int li,
                       std::vector<PartialLink>& partial, const LightSampling& ls, int leafRays,
                       RayCounter& rays, bool overLeaf = false) {
    if (partial.empty()) return;
    double total = 0;
    for (const PartialLink& p : partial) total += p.light.abs().sum();
    SplitMix64 rng = linkRng(st.settings.seed, 0xA0761D6478BD642Full, li, li);
    const double step = total / leafRays;
    double next = rng.uniform() * step, before = 0;
    for (PartialLink& p : partial) {
        before += p.light.abs().sum();
        int samples = 0;
        for (; next < before && samples < leafRays; next += step) ++samples;
        double v = -1;
        if (samples >= kMinLeafVisibilityRays) {
            SplitMix64 at = linkRng(st.settings.seed, 0xE7037ED1A0B428DBull, li, p.link->source);
            v = leafSourceVisibility(st, leaf, p.link->source, ls.element, ls.roots, samples, at,
                                     rays, overLeaf);
        }
        p.visibility = v >= 0 ? v : double(p.link->visibility);
    }
}

// A leaf's form factors may sum past 1 by this much (quadrature) before the
// correction takes it for a surface counted twice.
constexpr double kMaxClosure = 1.25;

// Below this ratio of radius to distance the incremental correction takes a
// leaf's mean form factor from its centre, a source's by its point kernel,
// and a varying source's parts by their first moments (with the height over
// the leaf at least momentHeight radii); see correctTransportForEmission.
// Fine for AR, coarse for FE, whose error budget is larger (5% against 2%).
// bench_dynamic, FE rel L2 against naive at steps 1, 2, 3 and the mask:
// fine 2.07%, 2.65%, 2.13%, 2.01%; coarse 2.25%, 2.89%, 2.37%, 2.19%. An FE
// add took about half the CPU time with the coarse reach (1 thread,
// repeated: 3.2-4.1 ms against 6.4-8.9 ms on a busy machine). AR with the
// coarse one: 1.80% and 1.99% at steps 1 and 2, too near its 2%. A source
// is taken by its point kernel below sourceRatio (at the coarse reach
// narrower than nearRatio): the point kernel overstates a source that faces
// the leaf (a disc of radius half the distance, on axis: 0.25 for 0.20), and
// at 0.5 FE's light updates gained light where a light is near its
// receivers; at 0.3 the validation states' FE went 3.04 / 1.75 / 1.55% ->
// 2.69 / 1.75 / 1.67% from Cycles (cornell_painted / office / window_room),
// window_room's reflected power 1.0045 -> 0.9935 of Cycles', the Cornell
// box's FE redo 10-20% longer (a loaded machine).
struct CorrectionReach {
    double nearRatio, momentHeight, sourceRatio;
};
constexpr CorrectionReach kFineCorrection{0.15, 3.0, 0.15}, kCoarseCorrection{0.5, 1.5, 0.3};
// How many levels below a varying source the incremental correction weighs
// its parts. On the paper's steps (bench_dynamic) 3 levels, as the full
// correction, gave AR 1.74% and FE 2.02% against naive on step 1, 2 levels
// 1.76% and 2.07% in about two thirds of the time.
constexpr int kCorrectionSourceDepth = 2;

}  // namespace

void normalizeTransport(SolverState& st, tbb::task_arena& arena) {
    const int n = static_cast<int>(st.elements.size());
    auto radiosity = [&](int node) -> const Rgb& { return nodeRadiosity(st, node); };
    // The same with a fourth channel of 1: a cluster's light and form factor
    // at a leaf in one evaluation.
    auto radiosityAndOne = [&](int node) {
        const Rgb& b = nodeRadiosity(st, node);
        return Eigen::Array4d(b[0], b[1], b[2], 1.0);
    };
    auto every = [](int) { return true; };
    const int leafRays = kLeafVisibilityRays * st.settings.visibilityRays;
    const bool leafVisibility = leafRays > 0;
    const LightSampling sampling = leafVisibility ? radiositySampling(st) : LightSampling{};
    chunkedFor(st, arena, n, 64, [&](const tbb::blocked_range<int>& range) {
        RayCounter rays;
        std::vector<PartialLink> partial;  // the leaf's partly blocked cluster links
        // Its radiosityCorrelated patch links. Their rays start at points
        // over the leaf: from its centre, a chair leg's top inside the seat
        // (test_large_inputs), its centre in the plane of the chair back's
        // face that crosses it, saw light along that plane, 0.023 of the
        // visible faces' mean B (0.013 from points over it, 0.011 before).
        std::vector<PartialLink> partialPatch;
        for (int li = range.begin(); li < range.end(); ++li) {
            Element& leaf = st.elements[li];
            if (!leaf.leaf()) continue;
            Rgb hierarchical = Rgb::Zero(), exact = Rgb::Zero();
            // The leaf's form factors summed over its chain (cluster links
            // by their own): at most 1 for a leaf that sees each surface
            // once.
            double closure = 0;
            // A link radiosityCorrelated takes the leaf's own visibility.
            auto exactOf = [&](const Link& l, bool, const auto& leafF) {
                const double f = leafF();
                if (leafVisibility && radiosityCorrelated(st, l)) {
                    partialPatch.push_back({&l, exactFrom(st, leaf, l, f), f});
                    return Rgb(Rgb::Zero());  // added with its visibility below
                }
                closure += double(l.visibility) * f;
                return exactFrom(st, leaf, l, f);
            };
            // A cluster's light at the leaf's own point and normal: a
            // receiving cluster gives all its patches the same irradiance,
            // whichever way they face, and a source cluster's projected-area
            // model is only right from afar.
            const double leafRadius = st.rootCluster.empty() ? 0.0 : nodeRadius(st, li);
            // How far off a part of a cluster may be taken, per part: a
            // small fraction of what the leaf received last.
            const double budget = kClusterPartError * leaf.irradiance.maxCoeff();
            // What a cluster link brings at visibility v: its light, and
            // its form factor at the leaf (the link's own, the
            // projected-area model's, may be well above it). The form
            // factor is the cluster's light at the leaf for a radiosity of
            // 1 (the fourth channel), not light / B: a cluster whose bright
            // parts face the leaf (a lit floor and box tops under a
            // ceiling) has a mean B well below theirs, and light / B then
            // counted up to 1.3 times the hemisphere, which the closure
            // rule below took for a double count.
            auto addCluster = [&](const Rgb& light, double formFactor, double v) {
                exact += v * light;
                closure += v * formFactor;
            };
            partial.clear();
            partialPatch.clear();
            auto fromCluster = [&](const Link& l) {
                hierarchical += double(l.formFactor) * l.visibility * nodeRadiosity(st, l.source);
                const Eigen::Array4d light4 =
                    clusterLightAt(st, leaf, leafRadius, budget, l.source, radiosityAndOne, every);
                const Rgb light = light4.head<3>();
                if (l.visibility > 0 && l.visibility < 1 && leafVisibility) {
                    partial.push_back({&l, light, light4[3]});
                } else {
                    addCluster(light, light4[3], l.visibility);
                }
            };
            leafChainLight(st, li, radiosity, every, meanFormFactor, exactOf, every, fromCluster,
                           hierarchical, exact);
            // Measured (clustered, absorbed / emitted and face error
            // against all-pairs, tests/python/test_large_inputs.py): the
            // room with intersecting boxes of 1,824 faces 0.9597 and 6.0%
            // before, 0.9839 and 2.1% with this and the cluster links' own
            // form factors in the closure (above).
            partialVisibility(st, leaf, li, partial, sampling, leafRays, rays);
            partialVisibility(st, leaf, li, partialPatch, sampling, leafRays, rays, true);
            for (const PartialLink& p : partial) addCluster(p.light, p.formFactor, p.visibility);
            for (const PartialLink& p : partialPatch) {
                addCluster(p.light, p.formFactor, p.visibility);
            }
            // More than the whole hemisphere: a shadow the coarse links'
            // rays missed (an ancestor's link to a floor that a block right
            // under this leaf hides) counts a surface twice. Scale it back.
            if (closure > kMaxClosure) exact /= closure;
            for (int c = 0; c < 3; ++c) {
                const double scale = hierarchical[c] > 1e-300 ? exact[c] / hierarchical[c] : 1.0;
                leaf.transportScale[c] = std::clamp(scale, kMinTransportScale, kMaxTransportScale);
            }
        }
        st.rays += rays.count;
        st.rayNanoseconds += rays.nanoseconds;
    });
    // The emission the incremental correction starts from.
    st.baseEmission.resize(n);
    st.baseReflected.resize(n);
    for (int e = 0; e < n; ++e) {
        const Element& el = st.elements[e];
        st.baseEmission[e] = el.emission;
        st.baseReflected[e] = (el.radiosity - el.emission.cast<double>()).cast<float>();
    }
    st.emissionChangedFaces.assign(st.scene.numFaces(), 0);
    st.transportAdd.clear();
    st.reflectedAdd.clear();
    st.patchVisibility[1].clear();  // drawn by the base's reflected radiosity
}

LightSampling radiositySampling(const SolverState& st) {
    return lightSampling(st, [&](int e) -> const Rgb& { return st.elements[e].radiosity; });
}

namespace {

// pointLinkLight for the node values value(node): an Rgb, or a LinearLight.
template <class Value>
auto pointLinkLightOf(const SolverState& st, const Element& at, const Element& leaf, const Link& l,
                      double* formFactor, const Value& value)
    -> std::decay_t<decltype(value(l.source))> {
    if (isCluster(l.source)) {
        auto every = [](int) { return true; };
        const double budget = kClusterPartError * leaf.irradiance.maxCoeff();
        return clusterLightAt(st, at, 0.0, budget, l.source, value, every);
    }
    const Element& src = st.elements[l.source];
    const double f =
        pointToPolygonFormFactor(at.centroid, at.normal, src.corners, src.numCorners, src.normal);
    if (formFactor) *formFactor = f;
    return exactFromValues(st, at, l, f, value);
}

}  // namespace

Rgb pointLinkLight(const SolverState& st, const Element& at, const Element& leaf, const Link& l,
                   double* formFactor) {
    auto radiosity = [&](int node) -> const Rgb& { return nodeRadiosity(st, node); };
    return pointLinkLightOf(st, at, leaf, l, formFactor, radiosity);
}

LinearLight pointLinkLinearLight(const SolverState& st, const Element& at, const Element& leaf,
                                 const Link& l, double* formFactor) {
    auto node = [&](int n) { return LinearLight::of(n, nodeRadiosity(st, n)); };
    return pointLinkLightOf(st, at, leaf, l, formFactor, node);
}

double pointLinkWeighted(const SolverState& st, const Element& at, const Link& l, double f,
                         const std::function<double(int)>& value) {
    return exactFromValues(st, at, l, f, [&](int e) { return Rgb(Rgb::Constant(value(e))); })(0);
}

namespace {

// correctTransportForEmission (reflected false) and
// correctTransportForReflection (true): one evaluation, of the change of
// emission since the normalization or of the reflected radiosity's.
void correctTransport(SolverState& st, tbb::task_arena& arena, const TransportUpdate* update,
                      bool reflected) {
    // Each source at its face's reach: fine once an AR update changed the
    // face (until it is back at its base emission), so that an FE update
    // after AR ones leaves their lights as AR corrected them (a coarse pass
    // moved them by 0.4%).
    auto reachOf = [&](const Element& source) -> const CorrectionReach& {
        if (reflected) return kFineCorrection;
        return st.emissionChangedFaces[source.face] == kChangedFine ? kFineCorrection
                                                                    : kCoarseCorrection;
    };
    const int known = static_cast<int>(st.baseEmission.size());
    if (known == 0) return;  // never normalized
    if (reflected && update) {
        throw std::logic_error("correctTransportForReflection: evaluated whole only");
    }
    // An update's part (TransportUpdate) splits the light by source face;
    // a cluster's mixes faces.
    if (update && !st.clusters.empty()) {
        throw std::logic_error("correctTransportForEmission: an update's part needs no clusters");
    }
    const bool partial = update != nullptr;
    const bool adding = !partial || update->sign > 0;
    // The change from the emission before the update, not from the base.
    const std::vector<Eigen::Array3f>* from = partial ? update->from : nullptr;
    // Nothing recorded: the old part is nothing (the last pass found no
    // change, or no link from one).
    if (!adding && st.transportAdd.empty()) return;
    auto inUpdate = [&](int face) { return !partial || update->faces[face] != 0; };
    const int n = static_cast<int>(st.elements.size());
    auto wholeLeaf = [&](int e) {
        return !partial ||
               (adding && (e >= update->firstNew ||
                           (e < static_cast<int>(update->whole.size()) && update->whole[e] != 0)));
    };
    // Some leaf is evaluated whole: new elements (their leaves), or leaves
    // again after a fold (or their new children).
    const bool anyWhole =
        !partial ||
        (adding && (update->firstNew < n || std::find(update->whole.begin(), update->whole.end(),
                                                      1) != update->whole.end()));
    // The element, or its nearest ancestor, as it was at the normalization
    // (an element added since lies inside one that was a leaf then).
    auto atBase = [&](int e) {
        while (e >= known) e = st.elements[e].parent;
        return e;
    };
    // Before an adding pass: which of the faces it reads are back at their
    // base emission. They lose their flag after it (no correction, no reach
    // to keep); with no face off its base, no correction at all.
    std::vector<int> atBaseFaces;
    bool anyChanged = false;
    std::vector<int> stack;
    for (int f = 0; adding && !reflected && f < st.scene.numFaces(); ++f) {
        if (!st.emissionChangedFaces[f]) continue;
        bool changed = !inUpdate(f);
        if (!changed) {
            stack.assign(st.faceNumRoots[f], 0);
            for (int k = 0; k < st.faceNumRoots[f]; ++k) stack[k] = st.faceFirstRoot[f] + k;
        }
        while (!changed && !stack.empty()) {
            const int e = stack.back();
            stack.pop_back();
            const Element& el = st.elements[e];
            if (!el.leaf()) {
                for (int c = el.firstChild; c < el.firstChild + 4; ++c) stack.push_back(c);
            } else {
                changed = (el.emission != st.baseEmission[atBase(e)]).any();
            }
        }
        if (!changed) atBaseFaces.push_back(f);
        anyChanged = anyChanged || changed;
    }
    auto finish = [&] {
        for (int f : atBaseFaces) st.emissionChangedFaces[f] = 0;
    };
    // The reflected radiosity changes wherever the light bounces: every face.
    std::vector<Eigen::Array3f>& out = reflected ? st.reflectedAdd : st.transportAdd;
    if (reflected) anyChanged = true;
    if (adding && !anyChanged) {
        st.transportAdd.clear();  // exactly the normalized solution's transport
        finish();
        return;
    }
    // The change of emission on the changed faces (the leaves' own, the
    // interior nodes' area mean), and how it lies over each element: none
    // anywhere (most of a face with a small light on it: its links bring
    // nothing new), the same all over, or varying.
    std::vector<Rgb> delta;
    auto change = [&](int e) -> const Rgb& { return delta[e]; };
    enum : std::uint8_t { kNoChange = 0, kUniformChange = 1, kVaryingChange = 2 };
    std::vector<std::uint8_t> kind(n, kNoChange);
    // Per element, whether its face is one of the update's (what a leaf
    // that is not whole takes), set as the faces are classified.
    std::vector<std::uint8_t> updateFace(n, 0);
    std::uint8_t classifying = 0;  // the face being classified is the update's
    auto classify = [&](auto& self, int e) -> void {
        const Element& el = st.elements[e];
        updateFace[e] = classifying;
        if (el.leaf()) {
            if (reflected) {
                delta[e] = el.radiosity - el.emission.cast<double>() -
                           st.baseReflected[atBase(e)].cast<double>();
            } else {
                delta[e] =
                    (el.emission - (from ? (*from)[e] : st.baseEmission[atBase(e)])).cast<double>();
            }
            kind[e] = (delta[e] != 0).any() ? kUniformChange : kNoChange;
            return;
        }
        Rgb mean = Rgb::Zero();
        for (int c = el.firstChild; c < el.firstChild + 4; ++c) {
            self(self, c);
            mean += st.elements[c].area / el.area * delta[c];
        }
        delta[e] = mean;
        bool same = true;
        for (int c = el.firstChild; c < el.firstChild + 4; ++c) {
            same = same && kind[c] != kVaryingChange && (delta[c] == delta[el.firstChild]).all();
        }
        kind[e] = !same ? kVaryingChange : (mean != 0).any() ? kUniformChange : kNoChange;
    };
    delta.assign(n, Rgb::Zero());
    for (int f = 0; f < st.scene.numFaces(); ++f) {
        // The faces the pass reads: the update's, unless a leaf is whole.
        if (!reflected && (!st.emissionChangedFaces[f] || (!anyWhole && !inUpdate(f)))) {
            continue;
        }
        classifying = inUpdate(f) ? 1 : 0;
        for (int r = st.faceFirstRoot[f]; r < st.faceFirstRoot[f] + st.faceNumRoots[f]; ++r) {
            classify(classify, r);
        }
    }
    // The clusters' change: the area mean of their children's, and whether
    // any part of them changed (children first: a cluster comes after its
    // parent).
    const int nc = static_cast<int>(st.clusters.size());
    std::vector<Rgb> clusterDelta(nc, Rgb::Zero());
    std::vector<std::uint8_t> clusterActive(nc, 0);
    auto nodeDelta = [&](int node) -> const Rgb& {
        return isCluster(node) ? clusterDelta[~node] : delta[node];
    };
    auto nodeActive = [&](int node) {
        return isCluster(node) ? clusterActive[~node] != 0 : kind[node] != kNoChange;
    };
    for (int c = nc - 1; c >= 0; --c) {
        const Cluster& cl = st.clusters[c];
        Rgb sum = Rgb::Zero();
        for (int k = cl.firstChild; k < cl.firstChild + cl.numChildren; ++k) {
            const int child = st.clusterChildren[k];
            if (!nodeActive(child)) continue;
            clusterActive[c] = 1;
            sum += nodeArea(st, child) * nodeDelta(child);
        }
        clusterDelta[c] = cl.area > 0 ? Rgb(sum / cl.area) : Rgb::Zero();
    }
    // The receivers with a link from a changed source: a leaf reads only
    // their lists along its chain (the top clusters' lists are on every
    // leaf's chain). None at all: nothing to correct.
    auto activeList = [&](const std::vector<Link>& ls) {
        for (const Link& l : ls) {
            if (nodeActive(l.source)) return true;
        }
        return false;
    };
    std::vector<std::uint8_t> visitNode(n + nc, 0);  // elements, then clusters
    std::atomic<bool> anyActive{false};
    arena.execute([&] {
        tbb::parallel_for(
            tbb::blocked_range<int>(0, n + nc, 256), [&](const tbb::blocked_range<int>& r) {
                for (int i = r.begin(); i < r.end(); ++i) {
                    const bool a =
                        i < n ? activeList(st.links[i]) : activeList(st.clusterLinks[i - n]);
                    if (!a) continue;
                    visitNode[i] = 1;
                    anyActive.store(true, std::memory_order_relaxed);
                }
            });
    });
    // The leaves' entries: all anew (whole), or the old ones, the new
    // elements' zero.
    if (!partial) {
        out.assign(n, Eigen::Array3f::Zero());
    } else if (adding) {
        out.resize(n, Eigen::Array3f::Zero());
        for (int e = 0; e < n; ++e) {
            if (wholeLeaf(e)) out[e] = Eigen::Array3f::Zero();
        }
    }
    if (!anyActive.load()) {
        if (!partial) out.clear();
        finish();
        return;
    }
    auto visit = [&](int node) { return visitNode[isCluster(node) ? n + ~node : node] != 0; };
    // The leaves' own visibility of partly blocked cluster links, as the
    // solve's correction measures it, of the change's light: at the fine
    // reach only (a face an AR update changed). An FE update keeps the links'
    // visibility (bench_scale, room 10k, FE against naive 2.04% with the
    // rays, 2.38% without; at 100k FE 0.56 s with them, 0.32 s without).
    const int leafRays = kUpdateLeafVisibilityRays * st.settings.visibilityRays;
    const bool leafVisibility =
        !st.clusters.empty() && leafRays > 0 && !reflected &&
        std::find(st.emissionChangedFaces.begin(), st.emissionChangedFaces.end(), kChangedFine) !=
            st.emissionChangedFaces.end();
    const LightSampling sampling = leafVisibility ? lightSampling(st, change) : LightSampling{};
    // A partly blocked link from a source with children: its visibility is
    // a mean over the whole source, where the change may lie in one part of
    // it (a lamp painted on a wall, lighting the floor past a block). The
    // leaf's own rays, drawn by the change's light, say how much of that
    // part it sees, as the solve's correction does for the radiosity. The
    // paper's quad on the Cornell box: its reflected light on the leaves
    // 0.976 of naive's by AR, 0.955 by FE, with the link's visibility;
    // 0.990 and 0.978 with these rays (both passes), 0.996 and 0.984 with 8
    // times as many. bench_prepared against naive: AR 2.05% -> 1.55%, FE
    // 3.57% -> 2.51%.
    // The rays are drawn by values that move only when lights do: the
    // sources' emission, or their reflected radiosity at the normalization.
    // Not by the change: a source's rays do not depend on how the change is
    // split into updates, so an update's - pass takes back exactly what an
    // earlier + pass added; nor by the radiosity: a change of 1e-6 would move
    // rays, and two equal solutions reached two ways would differ by their
    // noise.
    const int patchRays = st.settings.visibilityRays > 0 ? kPatchLinkRays : 0;
    auto& visibilityCache = st.patchVisibility[reflected ? 1 : 0];
    if (patchRays > 0 && visibilityCache.size() < static_cast<size_t>(n)) {
        visibilityCache.resize(n);
    }
    LightSampling patchSampling;
    if (patchRays > 0 && reflected) {
        patchSampling = lightSampling(
            st, [&](int e) { return Rgb(st.baseReflected[atBase(e)].cast<double>()); });
    } else if (patchRays > 0) {
        patchSampling = lightSampling(st, [&](int) { return Rgb(Rgb::Ones()); });
    }
    // For a varying change, its parts as exactFrom weighs them (descendants
    // down to kCorrectionSourceDepth levels, or leaves) side by side, and
    // their area moments:
    // the area, sum A dE and per channel sum A dE (c - centroid). From afar
    // the kernel's weights are linear across the source, and the moments
    // give exactFrom's weighted mean in O(1); nearer, the parts do.
    // The parts go four to a pack, in float, their centroids relative to
    // the source's (exact enough for a weight, whatever the scene's
    // coordinates): exactOf weighs four at once (SSE), the last pack padded
    // with parts of no area.
    struct PartPack {
        Eigen::Array4f x, y, z, nx, ny, nz, area, r, g, b;
    };
    struct Moments {
        double area = 0;
        Rgb first = Rgb::Zero();
        Eigen::Matrix3d second = Eigen::Matrix3d::Zero();  // column c: channel c
        int firstPack = 0, endPack = 0;
        double partRadius = 0;  // of the largest part, sqrt(A / pi)
    };
    std::vector<int> momentOf(n, -1);
    std::vector<Moments> moments;
    std::vector<PartPack, Eigen::aligned_allocator<PartPack>> packs;
    for (int e = 0; e < n; ++e) {
        if (kind[e] != kVaryingChange) continue;
        const Element& src = st.elements[e];
        momentOf[e] = static_cast<int>(moments.size());
        Moments m;
        m.firstPack = static_cast<int>(packs.size());
        int inPack = 4;  // parts in the last pack
        auto add = [&](auto& self, int c, int level) -> void {
            const Element& part = st.elements[c];
            if (!part.leaf() && level < kCorrectionSourceDepth) {
                for (int k = part.firstChild; k < part.firstChild + 4; ++k) {
                    self(self, k, level + 1);
                }
                return;
            }
            const Rgb d = change(c);
            if (inPack == 4) {
                PartPack empty;
                for (Eigen::Array4f* a : {&empty.x, &empty.y, &empty.z, &empty.nx, &empty.ny,
                                          &empty.nz, &empty.area, &empty.r, &empty.g, &empty.b}) {
                    a->setZero();
                }
                packs.push_back(empty);
                inPack = 0;
            }
            PartPack& pack = packs.back();
            const Vec3 offset = part.centroid - src.centroid;
            pack.x[inPack] = float(offset.x()), pack.y[inPack] = float(offset.y());
            pack.z[inPack] = float(offset.z());
            pack.nx[inPack] = float(part.normal.x()), pack.ny[inPack] = float(part.normal.y());
            pack.nz[inPack] = float(part.normal.z());
            pack.area[inPack] = float(part.area);
            pack.r[inPack] = float(d[0]), pack.g[inPack] = float(d[1]),
            pack.b[inPack] = float(d[2]);
            ++inPack;
            m.partRadius = std::max(m.partRadius, std::sqrt(part.area / M_PI));
            m.area += part.area;
            m.first += part.area * d;
            for (int k = 0; k < 3; ++k) {
                m.second.col(k) += part.area * d[k] * (part.centroid - src.centroid);
            }
        };
        for (int c = src.firstChild; c < src.firstChild + 4; ++c) add(add, c, 1);
        m.endPack = static_cast<int>(packs.size());
        moments.push_back(m);
    }
    arena.execute([&] {
        tbb::parallel_for(tbb::blocked_range<int>(0, n, 64), [&](const tbb::blocked_range<int>& r) {
            RayCounter rays;
            std::vector<PartialLink> partial, partialPatch;
            for (int li = r.begin(); li < r.end(); ++li) {
                Element& leaf = st.elements[li];
                if (!leaf.leaf() || li >= static_cast<int>(out.size())) continue;
                // A whole leaf takes every changed source, the others the
                // update's.
                const bool whole = wholeLeaf(li);
                auto take = [&](int source) {
                    return nodeActive(source) && (whole || updateFace[source] != 0);
                };
                Rgb hierarchical = Rgb::Zero(), exact = Rgb::Zero();
                const double leafRadius = nodeRadius(st, li);
                // The leaf's mean form factor, from its centre when it is
                // small for the distance (at the fine reach the kernel's
                // curvature across it is then under about 2%), by the point
                // kernel when the source is small too.
                auto leafFactor = [&](const Element& at, const Element& src) {
                    const CorrectionReach& reach = reachOf(src);
                    return leafFormFactor(at, leafRadius, src, std::sqrt(src.area / M_PI),
                                          reach.nearRatio, reach.sourceRatio);
                };
                // As exactFrom, on the change. A uniform change (no moments)
                // or a smooth kernel: the mean.
                auto exactOfLink = [&](const Link& l, bool own, const auto& leafF) -> Rgb {
                    const int src = l.source;
                    if (momentOf[src] < 0 || l.sourceVariation < kSmoothKernelVariation) {
                        return leafF() * change(src);
                    }
                    const Moments& m = moments[momentOf[src]];
                    const Element& s = st.elements[src];
                    const Vec3 d = s.centroid - leaf.centroid;
                    const double r2 = d.squaredNorm(), height = d.dot(leaf.normal);
                    const double radius = std::sqrt(s.area / M_PI);
                    const CorrectionReach& reach = reachOf(s);
                    if (radius < reach.nearRatio * std::sqrt(r2) &&
                        height > reach.momentHeight * radius) {
                        // The weights to first order about the source's
                        // centroid: it is small for its distance and height
                        // over the leaf.
                        const Vec3 g = leaf.normal / height - 4.0 * d / r2;
                        Rgb mean;
                        for (int c = 0; c < 3; ++c) {
                            mean[c] = (m.first[c] + g.dot(m.second.col(c))) / m.area;
                        }
                        return leafF() * mean;
                    }
                    // kernelWeight for each part, four at a time.
                    const Eigen::Array4f dx(float(d.x())), dy(float(d.y())), dz(float(d.z()));
                    const Eigen::Array4f lx(float(leaf.normal.x())), ly(float(leaf.normal.y())),
                        lz(float(leaf.normal.z()));
                    Eigen::Array4f tr = Eigen::Array4f::Zero(), tg = tr, tb = tr, ws = tr;
                    for (int p = m.firstPack; p < m.endPack; ++p) {
                        const PartPack& q = packs[p];
                        const Eigen::Array4f x = dx + q.x, y = dy + q.y, z = dz + q.z;
                        const Eigen::Array4f r2 = x * x + y * y + z * z;
                        const Eigen::Array4f w = (x * lx + y * ly + z * lz).max(0.0f) *
                                                 (-(x * q.nx + y * q.ny + z * q.nz)).max(0.0f) *
                                                 q.area / (r2 * r2);
                        tr += w * q.r, tg += w * q.g, tb += w * q.b, ws += w;
                    }
                    const Rgb t(tr.sum(), tg.sum(), tb.sum());
                    const double wsum = ws.sum();
                    // Parts small enough for their point kernels (as
                    // leafFormFactor judges a source), seen from a leaf small
                    // for the distance, the source above its horizon: the
                    // kernels' sum is the leaf's form factor (pi F = sum of
                    // cos cos A / r^2), no polygon form factor needed. The
                    // paper's steps, against naive: AR the same to 4 digits,
                    // FE 2.25% -> 2.20% (step 1), 2.89% -> 2.85% (step 2); the
                    // pentagon's AR correction about 0.9 ms shorter.
                    const double dist = std::sqrt(r2);
                    if (!own && leafRadius < reach.nearRatio * dist && height > radius &&
                        m.partRadius < reach.nearRatio * (dist - radius)) {
                        return Rgb(t / M_PI);
                    }
                    const double f = leafF();
                    return wsum > 0 ? Rgb(f / wsum * t) : Rgb(f * change(src));
                };
                partialPatch.clear();
                auto exactOf = [&](const Link& l, bool own, const auto& leafF) -> Rgb {
                    const Rgb light = exactOfLink(l, own, leafF);
                    if (patchRays > 0 && radiosityCorrelated(st, l)) {
                        partialPatch.push_back({&l, light, 0.0});
                        return Rgb::Zero();  // added with its visibility below
                    }
                    return light;
                };
                // Cluster links from clusters holding a change, at the leaf
                // (as normalizeTransport evaluates them).
                const double budget = kUpdateClusterPartError * leaf.irradiance.maxCoeff();
                partial.clear();
                auto fromCluster = [&](const Link& l) {
                    if (!nodeActive(l.source)) return;
                    hierarchical += double(l.formFactor) * l.visibility * nodeDelta(l.source);
                    const Rgb light = clusterLightAt(st, leaf, leafRadius, budget, l.source,
                                                     nodeDelta, nodeActive);
                    if (l.visibility > 0 && l.visibility < 1 && leafVisibility) {
                        partial.push_back({&l, light, 0.0});
                    } else {
                        exact += double(l.visibility) * light;
                    }
                };
                leafChainLight(st, li, change, take, leafFactor, exactOf, visit, fromCluster,
                               hierarchical, exact);
                partialVisibility(st, leaf, li, partial, sampling, leafRays, rays);
                for (const PartialLink& p : partial) exact += p.visibility * p.light;
                // Each link its own rays: shared among the leaf's links by
                // their light, a link's count would depend on which others
                // the pass reads. What they find depends on the geometry
                // and the sampling alone: kept for the next update.
                for (PartialLink& p : partialPatch) {
                    auto& known = visibilityCache[li];
                    auto hit = std::find_if(known.begin(), known.end(), [&](const auto& kv) {
                        return kv.first == p.link->source;
                    });
                    if (hit == known.end()) {
                        // Whatever the link's light now: what is kept serves later updates.
                        SplitMix64 at =
                            linkRng(st.settings.seed, 0xE7037ED1A0B428DBull, li, p.link->source);
                        const double v = leafSourceVisibility(
                            st, leaf, p.link->source, patchSampling.element, patchSampling.roots,
                            kPatchLinkRays, at, rays, true);
                        known.emplace_back(p.link->source,
                                           float(v >= 0 ? v : double(p.link->visibility)));
                        hit = known.end() - 1;
                    }
                    exact += double(hit->second) * p.light;
                }
                Eigen::Array3f add = Eigen::Array3f::Zero();
                for (int c = 0; c < 3; ++c) {
                    add[c] = float(exact[c] - leaf.transportScale[c] * hierarchical[c]);
                }
                if (whole) {
                    out[li] = add;
                } else {
                    out[li] += float(update->sign) * add;
                }
            }
            st.rays += rays.count;
            st.rayNanoseconds += rays.nanoseconds;
        });
    });
    finish();
}

}  // namespace

void correctTransportForEmission(SolverState& st, tbb::task_arena& arena,
                                 const TransportUpdate* update) {
    correctTransport(st, arena, update, false);
}

void correctTransportForReflection(SolverState& st, tbb::task_arena& arena) {
    correctTransport(st, arena, nullptr, true);
}

}  // namespace hirad
