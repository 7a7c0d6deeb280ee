// The final gather: the light reflected at a sample point computed from the
// point itself rather than read off its element. Every link that reaches the
// point's leaf (the leaf's own, its ancestors', the clusters' above its
// root) is evaluated again from the point: the source's radiosity times the
// point form factor, times the visibility of shadow rays cast from the point
// to the source. Direct light then has the point's own form factors and
// shadows, and the indirect light is one gather of the hierarchical solution.
#include <algorithm>
#include <cmath>
#include <cstring>

#include "cluster.h"
#include "formfactor_internal.h"
#include "sampling.h"
#include "state.h"

namespace hirad {

namespace {

// Salt of the gather's shadow-ray jitter (linkRng), apart from the links'.
constexpr std::uint64_t kGatherSalt = 0x8BB84B93962EACC9ull;

// How deep regionFormFactor splits a source cell that a mask partly covers
// (its coverage varies inside, so that every cell splits): to 1/8 of the
// source's side. A polygon light needs no splits: its pieces on the cell are
// polygons, whose point form factors are exact.
constexpr int kMaskRegionDepth = 3;

// A cell whose radius is under this fraction of its distance from the point
// is not split: the kernel varies by about this ratio squared across it,
// and its mean coverage times its form factor is as good (at 0.05 the
// first-order error along a light's edge reached 0.2% of its direct light).
constexpr double kRegionFarRatio = 0.01;

double cellRadius(const Element& cell, const Vec3& centre) {
    double r2 = 0;
    for (int k = 0; k < cell.numCorners; ++k) {
        r2 = std::max(r2, (cell.corners[k] - centre).squaredNorm());
    }
    return std::sqrt(r2);
}

// The form factor from point `at` to the part of cell `cell` (a source
// element or a piece of one) that region `r` covers, weighted by the
// coverage: the cell's exact point form factor where r contains it, by
// quadtree splits where r covers it in part, and at the depth limit the
// cell's form factor times its mean coverage.
double regionFormFactor(const Element& at, const Element& cell, const Region& r, int depth) {
    // One coverage per cell: it classifies the cell and weighs it.
    const double c = r.coverage(cell.corners, cell.numCorners);
    const Overlap overlap = Region::classifyCoverage(c);
    if (overlap == Overlap::kDisjoint) return 0.0;
    const double f = pointToPolygonFormFactor(at.centroid, at.normal, cell.corners, cell.numCorners,
                                              cell.normal);
    if (overlap == Overlap::kContained || !(f > 0)) return f;
    if (depth == 0) return c * f;
    Vec3 centre = Vec3::Zero();
    for (int k = 0; k < cell.numCorners; ++k) centre += cell.corners[k];
    centre /= cell.numCorners;
    if (cellRadius(cell, centre) < kRegionFarRatio * (centre - at.centroid).norm()) return c * f;
    double sum = 0;
    for (int k = 0; k < 4; ++k) {
        Element piece;
        piece.numCorners = cell.numCorners;
        childCorners(cell, k, piece.corners);
        piece.normal = cell.normal;
        sum += regionFormFactor(at, piece, r, depth - 1);
    }
    return sum;
}

}  // namespace

double lightFormFactor(const Element& at, const Element& source, const LightRecord& light) {
    // A region with sharp edges (a polygon): the form factor to each piece of
    // it on the source, by Lambert's formula.
    struct Sum {
        const Element& at;
        const Element& source;
        double value = 0;
    } sum{at, source};
    auto add = [](void* context, const Vec3* corners, int count) {
        Sum& s = *static_cast<Sum*>(context);
        s.value +=
            pointToPolygonFormFactor(s.at.centroid, s.at.normal, corners, count, s.source.normal);
    };
    if (light.region->forEachPiece(source.corners, source.numCorners, add, &sum)) {
        return sum.value;
    }
    return regionFormFactor(at, source, *light.region, kMaskRegionDepth);
}

double lightPartWeight(const SolverState& st, const Element& at, const Link& l, double f,
                       const LightRecord& light) {
    // Wholly in or out of the light, the source's parts all emit it alike:
    // their mean is exact.
    const Element& src = st.elements[l.source];
    if (light.region->classify(src.corners, src.numCorners) != Overlap::kPartial) return 0;
    auto coverage = [&](int e) {
        const Element& el = st.elements[e];
        return light.region->coverage(el.corners, el.numCorners);
    };
    return lightFormFactor(at, st.elements[l.source], light) -
           pointLinkWeighted(st, at, l, f, coverage);
}

namespace {

// What the dynamic lights on element source l.source bring to `at` beyond
// the mean coverage its parts emit in their radiosities: each light's
// emission over its exact coverage of the source, less its coverage of the
// parts as pointLinkLight weighs them (pointLinkWeighted: the coverage of a
// part, not its emission, which only leaves keep current); f is the point
// form factor to the source. 0 for a source without lights on its face.
Rgb lightsCorrection(const SolverState& st,
                     const std::vector<std::vector<const LightRecord*>>& lightsOn,
                     const Element& at, const Link& l, double f) {
    const Element& src = st.elements[l.source];
    Rgb sum = Rgb::Zero();
    for (const LightRecord* light : lightsOn[src.face]) {
        sum += lightPartWeight(st, at, l, f, *light) * light->emission;
    }
    return sum;
}

}  // namespace

Vec3 gatherPointOn(const Element& leaf, const Vec3& p) {
    // A hair inside the leaf: on a face's edge where another surface meets it
    // (a room's floor and wall), that surface is seen edge-on and half the
    // hemisphere lies behind it; the point takes the limit from inside its
    // face instead, as a texel or vertex means.
    constexpr double kInside = 1e-6;
    const Vec3 x = closestPointOn(leaf, p);
    return x + kInside * (leaf.centroid - x);
}

Element gatherPointElement(const SolverState& st, const Element& leaf, const Vec3& x) {
    // The point as an element of no size, lifted off its surface by the
    // shadow rays' offset: the patches in its own plane (its own root, and
    // others of a cluster that holds it) then lie below its tangent plane
    // and send it nothing, whatever the rounding of x.
    Element at;
    at.normal = leaf.normal;
    at.centroid = x + st.rayOffset * leaf.normal;
    at.area = 0;
    return at;
}

double gatherVisibility(const SolverState& st, const LightSampling& sampling, const Element& at,
                        int li, const Link& l, int rays, std::uint64_t key, RayCounter& counter) {
    if (rays <= 0) return 1;
    // Every link casts the point's own rays, even one whose own rays all
    // arrived: those spread over a receiver that may be much larger than the
    // point's leaf, and a link refined while its source was dark (a light
    // painted on it later) is coarse. Taking such links as open put the
    // office's screens 8.3% from Cycles by AR and FE, against 2.9%.
    const int source = l.source;
    SplitMix64 rng = linkRng(st.settings.seed ^ key, kGatherSalt, li, source);
    const double visibility =
        leafSourceVisibility(st, at, source, sampling.element, sampling.roots, rays, rng, counter);
    // No sample faces the point: what little the source sends there is
    // taken as unblocked.
    return visibility < 0 ? 1 : visibility;
}

std::uint64_t gatherPointKey(int face, const Vec3& x) {
    SplitMix64 h{std::uint64_t(std::uint32_t(face))};
    std::uint64_t key = h.next();
    for (int k = 0; k < 3; ++k) {
        std::uint64_t bits;
        std::memcpy(&bits, &x[k], sizeof bits);
        h.x ^= bits;
        key ^= h.next();
    }
    return key;
}

Rgb gatheredAt(const SolverState& st, const LightSampling& sampling,
               const std::vector<std::vector<const LightRecord*>>& lightsOn, int li, const Vec3& x,
               int rays, std::uint64_t key) {
    const Element& leaf = st.elements[li];
    const Element at = gatherPointElement(st, leaf, x);
    RayCounter counter;  // the solve's statistics count the solve's rays only
    Rgb sum = Rgb::Zero();
    forEachChainList(st, li, [&](int, const std::vector<Link>& links) {
        for (const Link& l : links) {
            double f = 0;
            Rgb light = pointLinkLight(st, at, leaf, l, &f);
            if (!isCluster(l.source)) light += lightsCorrection(st, lightsOn, at, l, f);
            if (!(light.maxCoeff() > 0)) continue;
            sum += gatherVisibility(st, sampling, at, li, l, rays, key, counter) * light;
        }
    });
    return sum;
}

}  // namespace hirad
