// Prepared samples: the final gather at fixed points, kept as weights so
// that a light update refreshes the points by a sparse product instead of a
// new gather (see SamplePoints in hirad/solver.h).
//
// A sample holds, per link that reaches its leaf, the link's identity (the
// list it is on, its source and form factor) and what it brought as a
// linear form: (node, coefficient x visibility) pairs over the radiosities
// the light model read (pointLinkLinearLight), and (light, coefficient x
// visibility) pairs for the dynamic lights on an element source, integrated
// over their exact coverage less the mean coverage the source's parts emit.
// radiance() is then the point's exact emission plus rho times the sum of
// the pairs over the current radiosities and light emissions, evaluated as
// gatheredAt evaluates the links, up to rounding.
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstring>
#include <mutex>

#include "cluster.h"
#include "formfactor_internal.h"
#include "sampling.h"
#include "solver_impl.h"
#include "state.h"

namespace hirad {

namespace {

struct Term {
    int node;
    float weight;
};

struct LightTerm {
    int light;
    float weight;
};

// A link the sample gathered. `dark`: it brought no light when gathered, so
// its rays were not cast; its terms are the light model's coefficients
// alone, and it is gathered (visibility included) once its source has light.
struct LinkRecord {
    int node;    // the list it is on (an element, or ~cluster)
    int source;  // with formFactor, what identifies the link on that list
    float formFactor;
    float visibility;  // of its rays when gathered (1 for a dark one)
    int numTerms;
    int numLights;
    bool dark;
};

bool sameLink(const LinkRecord& r, int node, const Link& l) {
    return r.node == node && r.source == l.source &&
           std::memcmp(&r.formFactor, &l.formFactor, sizeof(float)) == 0;
}

}  // namespace

struct SampleRecord {
    int face = 0;
    Vec3 point = Vec3::Zero();  // as given
    bool covered = false;       // another face covers the point: nothing there
    int leaf = -1;              // -1: a face without patches (emission only)
    Vec3 x = Vec3::Zero();      // point on the leaf
    std::uint64_t key = 0;
    std::uint64_t generation = 0, folds = 0;
    int maxElement = -1;  // the largest element id the records read
    int lightsSeen = 0;   // the lights it has weights for: ids below this
    std::vector<LinkRecord> links;
    std::vector<Term> terms;
    std::vector<LightTerm> lights;
};

struct SamplePoints::Data {
    std::vector<SampleRecord> samples;
    int rays = 0;
    bool exactNewLights = true;
    bool newLightShapes = false;
    std::uint64_t revision = 0;
    bool fresh = false;  // radiance holds the values of `revision`
    std::vector<Rgb> radiance;
    Stats last;
};

namespace {

using Clock = std::chrono::steady_clock;

// What one refresh reads: the solution, its lights, and (made on first use,
// by the first link that casts rays) where the shadow rays go.
struct RefreshContext {
    const SolverState& st;
    const Solver::Impl& impl;
    std::vector<std::vector<const LightRecord*>> lightsOn;
    std::vector<Rgb> lightEmission;  // by light id; zero for ids gone
    // The radiosities the terms read, compact: a refresh reads millions.
    std::vector<Eigen::Array3f> elementValue, clusterValue;
    int rays = 0;
    bool exactNewLights = true;
    bool newLightShapes = false;
    mutable std::once_flag samplingOnce;
    mutable LightSampling sampling;
    const LightSampling& lightSampling() const {
        std::call_once(samplingOnce, [&] { sampling = radiositySampling(st); });
        return sampling;
    }
    RefreshContext(const SolverState& s, const Solver::Impl& i, int r)
        : st(s), impl(i), lightsOn(lightsByFace(s, i.lights)), rays(r) {
        int maxId = -1;
        for (const LightRecord& l : i.lights) maxId = std::max(maxId, l.id);
        lightEmission.assign(static_cast<size_t>(maxId + 1), Rgb::Zero());
        for (const LightRecord& l : i.lights) lightEmission[l.id] = l.emission;
        elementValue.resize(s.elements.size());
        for (size_t e = 0; e < s.elements.size(); ++e) {
            elementValue[e] = s.elements[e].radiosity.cast<float>();
        }
        clusterValue.resize(s.clusters.size());
        for (size_t k = 0; k < s.clusters.size(); ++k) {
            clusterValue[k] = s.clusters[k].radiosity.cast<float>();
        }
    }
    const Eigen::Array3f& value(int node) const {
        return node >= 0 ? elementValue[node] : clusterValue[~node];
    }
    Rgb emissionOf(int light) const {
        return light >= 0 && light < static_cast<int>(lightEmission.size()) ? lightEmission[light]
                                                                            : Rgb::Zero();
    }
};

// Per-task tallies of a refresh.
struct RefreshCounts {
    std::int64_t regathered = 0, relinked = 0, linksGathered = 0;
};

// The light that records' terms and light terms bring (visibility
// included, except for a dark record's).
Rgb termsLight(const RefreshContext& c, const Term* terms, int numTerms, const LightTerm* lights,
               int numLights) {
    Eigen::Array3f sum = Eigen::Array3f::Zero();
    for (int k = 0; k < numTerms; ++k) sum += terms[k].weight * c.value(terms[k].node);
    Rgb out = sum.cast<double>();
    for (int k = 0; k < numLights; ++k)
        out += double(lights[k].weight) * c.emissionOf(lights[k].light);
    return out;
}

// Gathers link l of list `node` for sample s (point `at` on leaf li):
// appends its record and terms to the output vectors.
void gatherLink(const RefreshContext& c, const SampleRecord& s, const Element& at, int node,
                const Link& l, std::vector<LinkRecord>& links, std::vector<Term>& terms,
                std::vector<LightTerm>& lights, RayCounter& counter, int& maxElement) {
    const SolverState& st = c.st;
    const Element& leaf = st.elements[s.leaf];
    double f = 0;
    LinearLight light = pointLinkLinearLight(st, at, leaf, l, &f);
    // The lights on an element source: over their exact coverage, less the
    // mean coverage that the source's parts emit in their radiosities.
    std::vector<std::pair<int, double>> lightWeights;
    Rgb total = light.rgb;
    if (!isCluster(l.source)) {
        const Element& src = st.elements[l.source];
        for (const LightRecord* lr : c.lightsOn[src.face]) {
            const double w = lightPartWeight(st, at, l, f, *lr);
            total += w * lr->emission;
            lightWeights.emplace_back(lr->id, w);
        }
    }
    // As gatheredAt: a link that brings no light casts no rays.
    const bool dark = !(total.maxCoeff() > 0);
    const double v =
        dark ? 1.0 : gatherVisibility(st, c.lightSampling(), at, s.leaf, l, c.rays, s.key, counter);
    for (const auto& [n, w] : light.terms) {
        terms.push_back({n, float(v * w)});
        maxElement = std::max(maxElement, n);
    }
    for (const auto& [id, w] : lightWeights) lights.push_back({id, float(v * w)});
    maxElement = std::max(maxElement, l.source);
    links.push_back({node, l.source, l.formFactor, float(v), static_cast<int>(light.terms.size()),
                     static_cast<int>(lightWeights.size()), dark});
}

// Gathers sample s whole at its point, locating its leaf first.
void gatherSample(const RefreshContext& c, SampleRecord& s, RayCounter& counter) {
    const SolverState& st = c.st;
    s.generation = c.impl.generation;
    s.folds = c.impl.folds;
    s.lightsSeen = c.impl.nextLightId;
    s.links.clear();
    s.terms.clear();
    s.lights.clear();
    s.leaf = -1;
    s.maxElement = -1;
    s.covered = coveredAt(st, s.face, s.point);
    if (s.covered) return;
    // A face without patches, or one that reflects nothing, has its emission alone.
    if (st.faceNumRoots[s.face] == 0 || !(st.scene.reflectance(s.face).maxCoeff() > 0)) return;
    s.leaf = c.impl.reconstruction->locateLeaf(s.face, s.point);
    s.x = gatherPointOn(st.elements[s.leaf], s.point);
    s.key = gatherPointKey(s.face, s.x);
    s.maxElement = s.leaf;
    const Element at = gatherPointElement(st, st.elements[s.leaf], s.x);
    forEachChainList(st, s.leaf, [&](int node, const std::vector<Link>& list) {
        for (const Link& l : list) {
            gatherLink(c, s, at, node, l, s.links, s.terms, s.lights, counter, s.maxElement);
        }
    });
    s.links.shrink_to_fit();
    s.terms.shrink_to_fit();
    s.lights.shrink_to_fit();
}

// Whether sample s's records still read elements of this solution: not
// after a new solution, nor after a fold removed elements it read, nor when
// its leaf is no longer a leaf.
bool recordsValid(const RefreshContext& c, const SampleRecord& s) {
    if (s.generation != c.impl.generation) return false;
    if (s.folds != c.impl.folds && s.maxElement >= c.impl.lowestFolded) return false;
    if (s.leaf < 0) return true;
    return s.leaf < static_cast<int>(c.st.elements.size()) && c.st.elements[s.leaf].leaf();
}

// Whether a light added since sample s's gather lies on element source's
// face: the link's light then changed in kind, not only in amount.
bool lightNewOn(const RefreshContext& c, const SampleRecord& s, int source) {
    if (isCluster(source)) return false;
    for (const LightRecord* lr : c.lightsOn[c.st.elements[source].face]) {
        if (lr->id >= s.lightsSeen) return true;
    }
    return false;
}

// Whether a light added since sample s's gather lies on the face of one of
// its element sources (see relinkSample).
bool newLightOnSources(const RefreshContext& c, const SampleRecord& s) {
    if (s.lightsSeen >= c.impl.nextLightId) return false;
    for (const LinkRecord& r : s.links) {
        if (!r.dark && lightNewOn(c, s, r.source)) return true;
    }
    return false;
}

// The lights added since sample s's gather on element source l.source's
// face, by their exact coverage of it (lightPartWeight) times the visibility
// the link's rays found when gathered: appended to the light terms of its
// record `rec` (the last one). No rays: the light's shape at the point, with
// the shadows as they were.
void addNewLightShapes(const RefreshContext& c, const SampleRecord& s, const Element& at,
                       const Link& l, LinkRecord& rec, std::vector<LightTerm>& lights) {
    const SolverState& st = c.st;
    const Element& src = st.elements[l.source];
    const double f =
        pointToPolygonFormFactor(at.centroid, at.normal, src.corners, src.numCorners, src.normal);
    for (const LightRecord* lr : c.lightsOn[src.face]) {
        if (lr->id < s.lightsSeen) continue;
        const double w = lightPartWeight(st, at, l, f, *lr);
        if (w == 0) continue;
        lights.push_back({lr->id, float(rec.visibility * w)});
        ++rec.numLights;
    }
}

// Brings sample s's records up to the current links: a link still on its
// list keeps its records, but for a dark one that has light now and one
// from an element source on whose face a light was added since (its rays
// went where the light was, and the new light's exact coverage needs its
// weights): those are gathered again, as a new link is; one gone is
// dropped. Returns whether any link was gathered.
bool relinkSample(const RefreshContext& c, SampleRecord& s, RefreshCounts& counts,
                  RayCounter& counter) {
    const SolverState& st = c.st;
    const bool anyNew = newLightOnSources(c, s);
    const bool newLights = c.exactNewLights && anyNew;
    const bool newShapes = !c.exactNewLights && c.newLightShapes && anyNew;
    // The fast path: every list as it was, no dark record lit, no new light.
    bool same = !newLights && !newShapes;
    {
        size_t r = 0, t = 0, g = 0;
        forEachChainList(st, s.leaf, [&](int node, const std::vector<Link>& list) {
            for (const Link& l : list) {
                if (!same) return;
                if (r >= s.links.size() || !sameLink(s.links[r], node, l)) {
                    same = false;
                    return;
                }
                const LinkRecord& rec = s.links[r++];
                if (rec.dark &&
                    termsLight(c, &s.terms[t], rec.numTerms, &s.lights[g], rec.numLights)
                            .maxCoeff() > 0) {
                    same = false;
                    return;
                }
                t += rec.numTerms, g += rec.numLights;
            }
        });
        if (same && r == s.links.size()) {
            s.lightsSeen = c.impl.nextLightId;
            return false;
        }
    }
    // Where each old record's terms start.
    std::vector<size_t> termAt(s.links.size() + 1, 0), lightAt(s.links.size() + 1, 0);
    for (size_t r = 0; r < s.links.size(); ++r) {
        termAt[r + 1] = termAt[r] + s.links[r].numTerms;
        lightAt[r + 1] = lightAt[r] + s.links[r].numLights;
    }
    std::vector<LinkRecord> links;
    std::vector<Term> terms;
    std::vector<LightTerm> lights;
    links.reserve(s.links.size());
    terms.reserve(s.terms.size());
    lights.reserve(s.lights.size());
    int maxElement = s.leaf;
    const Element at = gatherPointElement(st, st.elements[s.leaf], s.x);
    size_t from = 0;  // old records of lists before this one are passed
    const std::int64_t gatheredBefore = counts.linksGathered;
    forEachChainList(st, s.leaf, [&](int node, const std::vector<Link>& list) {
        size_t end = from;
        while (end < s.links.size() && s.links[end].node == node) ++end;
        for (const Link& l : list) {
            size_t r = from;
            while (r < end && !sameLink(s.links[r], node, l)) ++r;
            const bool kept =
                r < end && !(newLights && lightNewOn(c, s, l.source)) &&
                !(s.links[r].dark && termsLight(c, &s.terms[termAt[r]], s.links[r].numTerms,
                                                &s.lights[lightAt[r]], s.links[r].numLights)
                                             .maxCoeff() > 0);
            if (!kept) {
                gatherLink(c, s, at, node, l, links, terms, lights, counter, maxElement);
                ++counts.linksGathered;
                continue;
            }
            links.push_back(s.links[r]);
            terms.insert(terms.end(), s.terms.begin() + termAt[r], s.terms.begin() + termAt[r + 1]);
            lights.insert(lights.end(), s.lights.begin() + lightAt[r],
                          s.lights.begin() + lightAt[r + 1]);
            if (newShapes && !s.links[r].dark && lightNewOn(c, s, l.source)) {
                addNewLightShapes(c, s, at, l, links.back(), lights);
            }
            maxElement = std::max(maxElement, s.links[r].source);
            for (size_t k = termAt[r]; k < termAt[r + 1]; ++k) {
                maxElement = std::max(maxElement, s.terms[k].node);
            }
        }
        from = end;
    });
    s.links.swap(links);
    s.terms.swap(terms);
    s.lights.swap(lights);
    s.maxElement = maxElement;
    s.lightsSeen = c.impl.nextLightId;
    return counts.linksGathered > gatheredBefore;
}

Rgb sampleRadiance(const RefreshContext& c, const SampleRecord& s) {
    if (s.covered) return Rgb::Zero();
    const Vec3& x = s.leaf >= 0 ? s.x : s.point;
    const Rgb e = emissionAt(c.st, c.lightsOn, s.face, x);
    if (s.leaf < 0) return e;
    return e + c.st.scene.reflectance(s.face) *
                   termsLight(c, s.terms.data(), static_cast<int>(s.terms.size()), s.lights.data(),
                              static_cast<int>(s.lights.size()));
}

}  // namespace

SamplePoints::SamplePoints(const Solver& solver, std::unique_ptr<Data> data)
    : solver_(&solver), data_(std::move(data)) {}

SamplePoints::~SamplePoints() = default;

int SamplePoints::size() const { return static_cast<int>(data_->samples.size()); }

void SamplePoints::refresh(bool whole) {
    const auto start = Clock::now();
    const Solver::Impl& impl = *solver_->impl_;
    const SolverState& st = impl.solvedState();
    RefreshContext c(st, impl, data_->rays);
    c.exactNewLights = data_->exactNewLights;
    c.newLightShapes = data_->newLightShapes;
    std::vector<SampleRecord>& samples = data_->samples;
    data_->radiance.resize(samples.size());
    std::atomic<std::int64_t> regathered{0}, relinked{0}, linksGathered{0};
    tbb::task_arena& arena = impl.workers(st.stats.threads > 0 ? st.stats.threads : 1);
    arena.execute([&] {
        tbb::parallel_for(tbb::blocked_range<size_t>(0, samples.size(), 64),
                          [&](const tbb::blocked_range<size_t>& range) {
                              RayFpuScope fpu;
                              RayCounter counter;
                              RefreshCounts counts;
                              for (size_t i = range.begin(); i < range.end(); ++i) {
                                  SampleRecord& s = samples[i];
                                  if (whole || !recordsValid(c, s)) {
                                      gatherSample(c, s, counter);
                                      ++counts.regathered;
                                  } else if (s.leaf >= 0 && relinkSample(c, s, counts, counter)) {
                                      ++counts.relinked;
                                  }
                                  data_->radiance[i] = sampleRadiance(c, s);
                              }
                              regathered += counts.regathered;
                              relinked += counts.relinked;
                              linksGathered += counts.linksGathered;
                          });
    });
    data_->revision = impl.revision;
    data_->fresh = true;
    Stats& last = data_->last;
    last.regathered = regathered;
    last.relinked = relinked;
    last.linksGathered = linksGathered;
    last.refreshSeconds = std::chrono::duration<double>(Clock::now() - start).count();
}

std::vector<Rgb> SamplePoints::radiance() {
    if (!data_->fresh || data_->revision != solver_->impl_->revision) refresh(false);
    return data_->radiance;
}

void SamplePoints::regather() { refresh(true); }

SamplePoints::Stats SamplePoints::stats() const {
    Stats s = data_->last;
    s.samples = static_cast<std::int64_t>(data_->samples.size());
    s.links = s.terms = s.lightTerms = 0;
    s.bytes = static_cast<std::int64_t>(data_->samples.capacity() * sizeof(SampleRecord) +
                                        data_->radiance.capacity() * sizeof(Rgb));
    for (const SampleRecord& r : data_->samples) {
        s.links += static_cast<std::int64_t>(r.links.size());
        s.terms += static_cast<std::int64_t>(r.terms.size());
        s.lightTerms += static_cast<std::int64_t>(r.lights.size());
        s.bytes += static_cast<std::int64_t>(r.links.capacity() * sizeof(LinkRecord) +
                                             r.terms.capacity() * sizeof(Term) +
                                             r.lights.capacity() * sizeof(LightTerm));
    }
    return s;
}

std::unique_ptr<SamplePoints> Solver::samplePoints(const std::vector<int>& faces,
                                                   const std::vector<Vec3>& points, int raysPerLink,
                                                   bool exactNewLights, bool newLightShapes) const {
    const SolverState& st = impl_->solvedState();
    checkPointQueries(st, faces, points, "sample_points");
    auto data = std::make_unique<SamplePoints::Data>();
    data->rays = gatherRays(st, raysPerLink, "sample_points");
    data->exactNewLights = exactNewLights;
    data->newLightShapes = newLightShapes;
    data->samples.resize(faces.size());
    for (size_t i = 0; i < faces.size(); ++i) {
        data->samples[i].face = faces[i];
        data->samples[i].point = points[i];
    }
    std::unique_ptr<SamplePoints> samples(new SamplePoints(*this, std::move(data)));
    samples->refresh(true);
    return samples;
}

}  // namespace hirad
