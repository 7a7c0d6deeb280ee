#include "hirad/solver.h"

#include <sys/resource.h>
#include <tbb/blocked_range.h>
#include <tbb/info.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cctype>
#include <chrono>
#include <cmath>
#include <iterator>
#include <sstream>

#include "cluster.h"
#include "covered.h"
#include "dynamic.h"
#include "reconstruct.h"
#include "solver_impl.h"
#include "state.h"

namespace hirad {

namespace {

using Clock = std::chrono::steady_clock;

// How many AR updates back mesh folding can undo (see applyLightUpdate).
constexpr size_t kMaxJournals = 32;

double secondsSince(Clock::time_point t) {
    return std::chrono::duration<double>(Clock::now() - t).count();
}

// The process's peak resident set, bytes (Linux reports ru_maxrss in KiB).
std::int64_t peakResidentBytes() {
    rusage usage{};
    if (getrusage(RUSAGE_SELF, &usage) != 0) return 0;
    return static_cast<std::int64_t>(usage.ru_maxrss) * 1024;
}

// Room left after a solve for the elements that light updates add: at
// least kUpdateRoom, or 1/kUpdateRoomDivisor of the elements. Without it the
// first AR update copied the whole element array to grow it (a Cornell-box
// add: 1.6 MB, up to 5 ms on this machine, whose first touch of a page costs
// about 12 us; 600 MB at a million faces).
constexpr size_t kUpdateRoom = 1024;
constexpr size_t kUpdateRoomDivisor = 32;

// Capacity exactly size() + room (an allocation of its own when it holds
// more).
template <class T>
void keepRoom(std::vector<T>& v, size_t room) {
    if (v.capacity() > v.size() + room) {
        std::vector<T> exact;
        exact.reserve(v.size() + room);
        std::move(v.begin(), v.end(), std::back_inserter(exact));
        v.swap(exact);
    } else {
        v.reserve(v.size() + room);
    }
}

// Element, leaf, link and ray counts and the storage they take.
void countStats(const SolverState& st, SolverStats& s) {
    s.elements = static_cast<std::int64_t>(st.elements.size());
    s.leaves = 0;
    for (const Element& e : st.elements) s.leaves += e.leaf() ? 1 : 0;
    s.links = 0;
    std::int64_t linkCapacity = 0;
    for (const auto* lists : {&st.links, &st.clusterLinks}) {
        for (const auto& l : *lists) {
            s.links += static_cast<std::int64_t>(l.size());
            linkCapacity += static_cast<std::int64_t>(l.capacity());
        }
    }
    s.clusters = static_cast<std::int64_t>(st.clusters.size());
    s.rays = st.rays.load();
    s.visibilityCacheBytes = 0;
    for (const auto& cache : st.patchVisibility) {
        s.visibilityCacheBytes += static_cast<std::int64_t>(cache.capacity() * sizeof(cache[0]));
        for (const auto& known : cache) {
            s.visibilityCacheBytes +=
                static_cast<std::int64_t>(known.capacity() * sizeof(known[0]));
        }
    }
    s.elementBytes =
        s.visibilityCacheBytes +
        static_cast<std::int64_t>(st.elements.capacity() * sizeof(Element) +
                                  st.links.capacity() * sizeof(std::vector<Link>) +
                                  st.clusters.capacity() * sizeof(Cluster) +
                                  st.clusterLinks.capacity() * sizeof(std::vector<Link>) +
                                  (st.clusterChildren.capacity() + st.clusterRoots.capacity() +
                                   st.rootCluster.capacity() + st.rootPosition.capacity()) *
                                      sizeof(int) +
                                  st.clusterRootArea.capacity() * sizeof(double) +
                                  st.clusterRootShapes.capacity() * sizeof(SolverState::RootShape) +
                                  st.gatherStart.capacity() * sizeof(std::int64_t) +
                                  (st.baseEmission.capacity() + st.transportAdd.capacity() +
                                   st.baseReflected.capacity() + st.reflectedAdd.capacity()) *
                                      sizeof(Eigen::Array3f) +
                                  st.clusterMaxRadiosity.capacity() * sizeof(double) +
                                  st.emissionChangedFaces.capacity());
    // A link is kept twice: as a Link on its receiver (for refinement and
    // updates) and as a GatherLink (what sweeps read).
    s.linkBytes =
        linkCapacity * static_cast<std::int64_t>(sizeof(Link)) +
        static_cast<std::int64_t>(st.gatherLinks.capacity() * sizeof(SolverState::GatherLink));
    s.peakMemoryBytes = peakResidentBytes();
}

// Builds the root patches, their Embree scene and the scale-dependent
// constants of a solve.
std::unique_ptr<SolverState> buildState(const Scene& scene, const SolverSettings& settings,
                                        const std::vector<LightRecord>& lights) {
    auto st = std::make_unique<SolverState>();
    st->scene = scene;
    st->settings = settings;
    st->stats.inputFaces = scene.numFaces();

    std::vector<RootPatch> roots, coveredPatches;
    const auto covers = findCovers(scene);
    st->faceCovers.assign(scene.numFaces(), {});
    st->faceFirstRoot.assign(scene.numFaces(), 0);
    st->faceNumRoots.assign(scene.numFaces(), 0);
    st->faceArea.assign(scene.numFaces(), 0.0);
    for (int f = 0; f < scene.numFaces(); ++f) {
        st->faceFirstRoot[f] = static_cast<int>(roots.size());
        bool polygonLit = false;
        for (const LightRecord& l : lights) polygonLit |= l.face == f && l.kind == "polygon";
        // Naive: a face under polygon lights is split along their edges.
        // (A covered face keeps its covered part then.)
        bool made;
        if (polygonLit) {
            made = naiveFacePatches(scene, f, lights, roots);
        } else if (!covers[f].empty()) {
            const size_t before = coveredPatches.size();
            made = uncoveredFacePatches(scene, f, covers[f], roots, coveredPatches);
            st->faceCovers[f] = coverRegions(scene, f, covers[f]);
            ++st->stats.coveredFaces;
            for (size_t k = before; k < coveredPatches.size(); ++k) {
                const RootPatch& r = coveredPatches[k];
                st->stats.coveredArea +=
                    polygonArea(std::vector<Vec3>(r.corners, r.corners + r.numCorners));
            }
        } else {
            made = facePatches(scene, f, roots);
        }
        if (!made) ++st->stats.skippedFaces;
        st->faceNumRoots[f] = static_cast<int>(roots.size()) - st->faceFirstRoot[f];
    }

    st->numRoots = static_cast<int>(roots.size());
    st->elements.resize(roots.size());
    std::vector<std::array<Vec3, 3>> triangles;
    double totalArea = 0;
    for (size_t i = 0; i < roots.size(); ++i) {
        Element& e = st->elements[i];
        const RootPatch& r = roots[i];
        e.numCorners = r.numCorners;
        for (int k = 0; k < r.numCorners; ++k) e.corners[k] = r.corners[k];
        e.face = r.face;
        updateGeometry(e);
        e.reflectance = scene.reflectance(r.face).cast<float>();
        e.emission = scene.emission(r.face).cast<float>();
        e.radiosity = e.emission.cast<double>();
        st->faceArea[r.face] += e.area;
        totalArea += e.area;
        st->emittedPower += e.emission.maxCoeff() * e.area;
        triangles.push_back({r.corners[0], r.corners[1], r.corners[2]});
        if (r.numCorners == 4) triangles.push_back({r.corners[0], r.corners[2], r.corners[3]});
    }
    // Covered parts still block rays.
    for (const RootPatch& r : coveredPatches) {
        triangles.push_back({r.corners[0], r.corners[1], r.corners[2]});
        if (r.numCorners == 4) triangles.push_back({r.corners[0], r.corners[2], r.corners[3]});
    }
    st->stats.rootPatches = st->numRoots;
    st->emittedArea = totalArea;
    st->links.assign(st->elements.size(), {});
    st->minArea =
        settings.minArea > 0 ? settings.minArea : SolverSettings::minAreaFraction() * totalArea;
    const double diag = (scene.boundsMax() - scene.boundsMin()).norm();
    st->rayOffset = 1e-5 * diag;
    st->visibility = makeEmbreeVisibility(triangles);
    markContacts(*st, 0, st->numRoots);
    if (wantsClusters(settings, st->numRoots)) buildClusters(*st);

    // Naive for masks: the face's quadtrees refined uniformly to the finest
    // element size, each leaf emitting its coverage of the mask.
    for (const LightRecord& l : lights) {
        if (l.kind != "mask") continue;
        const int before = static_cast<int>(st->elements.size());
        std::vector<int> stack;
        for (int r = st->faceFirstRoot[l.face];
             r < st->faceFirstRoot[l.face] + st->faceNumRoots[l.face]; ++r) {
            stack.push_back(r);
        }
        while (!stack.empty()) {
            const int e = stack.back();
            stack.pop_back();
            if (st->elements[e].area < 4 * st->minArea) continue;
            if (st->elements[e].leaf()) subdivide(st->elements, e);
            for (int c = st->elements[e].firstChild; c < st->elements[e].firstChild + 4; ++c) {
                stack.push_back(c);
            }
        }
        markContacts(*st, before, static_cast<int>(st->elements.size()));
    }
    std::vector<int> litFaces;
    for (const LightRecord& l : lights) litFaces.push_back(l.face);
    std::sort(litFaces.begin(), litFaces.end());
    litFaces.erase(std::unique(litFaces.begin(), litFaces.end()), litFaces.end());
    setFacesEmission(*st, litFaces, lights);
    for (Element& e : st->elements) e.radiosity = e.emission.cast<double>();
    pullClusters(*st);
    return st;
}

}  // namespace

Solver::Solver(const Scene& scene, const SolverSettings& settings) : impl_(new Impl) {
    settings.validate();
    impl_->scene = scene;
    impl_->settings = settings;
}

Solver::~Solver() = default;

namespace {

// A full hierarchical solve of the scene with the given lights as geometry.
std::unique_ptr<SolverState> solveFromScratch(const Scene& scene, const SolverSettings& set,
                                              const std::vector<LightRecord>& lights,
                                              const ProgressCallback& progress,
                                              std::unique_ptr<Reconstruction>& reconOut) {
    const auto start = Clock::now();
    const int threads = set.threads > 0 ? set.threads : tbb::info::default_concurrency();
    tbb::task_arena arena(threads);

    std::unique_ptr<SolverState> st = buildState(scene, set, lights);
    st->stats.threads = threads;
    st->stats.minArea = st->minArea;

    double reported = 0;
    if (progress) {
        // Long passes (root linking, refinement, the transport correction)
        // poll between chunks; the fraction does not move there.
        st->poll = [&] {
            if (!progress(reported)) throw Cancelled();
        };
    }
    auto linkStart = Clock::now();
    linkRoots(*st, arena);
    double linkSeconds = secondsSince(linkStart), gatherSeconds = 0;

    // Refinement interleaved with gather/push-pull until nothing refines and
    // the change of a sweep is under tolerance (Hanrahan et al. 1991, §4).
    constexpr int kMaxSweeps = 5000;
    double change = 1;
    bool refining = true;
    int normalizations = 0;
    // A clustered solve corrects once: a second correction with the
    // converged radiosities moved the closed box of 1,536 faces by 0.15% and
    // the split Cornell box by 0.01%, for about 15% of the solve's time.
    const bool clustered = !st->clusters.empty();
    while (true) {
        auto t = Clock::now();
        change = gatherSweep(*st, arena);
        gatherSeconds += secondsSince(t);
        ++st->stats.sweeps;

        bool refined = false;
        if (refining && st->stats.iterations < set.maxIterations && st->emittedPower > 0) {
            t = Clock::now();
            refined = refinePass(*st, arena);
            linkSeconds += secondsSince(t);
            if (refined) ++st->stats.iterations;
        }
        if (refining && !refined) {
            // The mesh is final: correct the transport at leaf resolution.
            refining = false;
            t = Clock::now();
            normalizeTransport(*st, arena);
            linkSeconds += secondsSince(t);
            continue;
        }
        if (!refining && !refined && change < set.tolerance && normalizations < 2 && !clustered) {
            // Converged with the correction of the previous radiosities:
            // correct once more with the converged ones.
            ++normalizations;
            if (normalizations == 2) break;
            t = Clock::now();
            normalizeTransport(*st, arena);
            linkSeconds += secondsSince(t);
            continue;
        }
        if (!refined && change < set.tolerance) break;
        if (st->stats.sweeps >= kMaxSweeps) break;
        if (progress) {
            // Refinement passes fill [0, 0.9), convergence [0.9, 1); never backwards.
            const double done = refined ? 0.9 * st->stats.iterations / (st->stats.iterations + 4.0)
                                        : 0.9 + 0.1 * std::min(1.0, set.tolerance / change);
            reported = std::max(reported, std::min(done, 0.999));
            if (!progress(reported)) throw Cancelled();
        }
    }
    if (progress && !progress(1.0)) throw Cancelled();
    st->poll = nullptr;

    // The mesh is final: give back the link lists' growth slack (up to half
    // of their storage), but leave the element arrays room for the light
    // updates' new nodes (see kUpdateRoom).
    for (auto& l : st->links) l.shrink_to_fit();
    for (auto& l : st->clusterLinks) l.shrink_to_fit();
    const size_t room = std::max(kUpdateRoom, st->elements.size() / kUpdateRoomDivisor);
    keepRoom(st->links, room);
    keepRoom(st->elements, room);
    // The sweeps' copy of the links likewise, for the links an update adds:
    // an update's first sweep rebuilds it in place rather than into fresh
    // pages (a Cornell-box AR add makes about 2,000 links; in a new process
    // its first sweep took 170 page faults, about 2 ms here, to rebuild it).
    keepRoom(st->gatherLinks, std::max(kUpdateRoom, st->gatherLinks.size() / kUpdateRoomDivisor));
    SolverStats& s = st->stats;
    countStats(*st, s);
    s.rayCpuSeconds = 1e-9 * double(st->rayNanoseconds.load());
    s.lastChange = change;
    s.linkSeconds = linkSeconds;
    s.gatherSeconds = gatherSeconds;

    reconOut = std::make_unique<Reconstruction>(*st, arena);
    s.seconds = secondsSince(start);
    return st;
}

}  // namespace

void Solver::solve(const ProgressCallback& progress) {
    std::unique_ptr<Reconstruction> recon;
    auto st = solveFromScratch(impl_->scene, impl_->settings, impl_->lights, progress, recon);
    impl_->state = std::move(st);
    impl_->reconstruction = std::move(recon);
    impl_->journals.clear();
    impl_->newSolution();
}

bool Solver::solved() const { return impl_->state != nullptr; }

UpdateMethod parseUpdateMethod(const std::string& name) {
    std::string n = name;
    for (char& c : n) c = char(std::tolower(static_cast<unsigned char>(c)));
    if (n == "naive") return UpdateMethod::kNaive;
    if (n == "ar") return UpdateMethod::kAR;
    if (n == "fe") return UpdateMethod::kFE;
    throw InvalidInput("method '" + name + "' is not one of 'naive', 'ar', 'fe'");
}

std::string updateMethodName(UpdateMethod m) {
    return m == UpdateMethod::kNaive ? "naive" : m == UpdateMethod::kAR ? "ar" : "fe";
}

namespace {

void checkEmission(const Rgb& e, const std::string& what) {
    if (!e.allFinite() || (e < 0).any()) {
        std::ostringstream s;
        s << what << ": emission (" << e[0] << ", " << e[1] << ", " << e[2]
          << ") must be finite and >= 0";
        throw InvalidInput(s.str());
    }
}

// The face's plane: its Newell normal through its centroid.
void facePlane(const Scene& scene, int f, Vec3& point, Vec3& normal, double& size) {
    const int n = scene.faceSize(f);
    std::vector<Vec3> p(n);
    point = Vec3::Zero();
    for (int k = 0; k < n; ++k) {
        p[k] = scene.vertex(scene.faceVertex(f, k));
        point += p[k] / n;
    }
    normal = newellNormal(p.data(), n).normalized();
    size = 0;
    for (int k = 0; k < n; ++k) size = std::max(size, (p[k] - point).norm());
}

}  // namespace

void Solver::setRefineReceivers(bool on) { impl_->refineReceivers = on; }

void Solver::setCorrectionByParts(bool on) { impl_->correctionByParts = on; }
void Solver::setBounceCorrection(BounceCorrection mode) { impl_->bounceCorrection = mode; }

void Solver::setFoldOnRemove(bool on) {
    impl_->foldOnRemove = on;
    if (!on) impl_->journals.clear();
}

std::vector<LightInfo> Solver::lights() const {
    std::vector<LightInfo> out;
    for (const LightRecord& l : impl_->lights) out.push_back({l.id, l.face, l.kind, l.emission});
    return out;
}

namespace {
// The transport correction by parts for one light update (TransportUpdate):
// the light of the links from the update's faces' sources out before the
// update changes anything, back in once it is done (incrementalSolve); the
// other faces' part stays. Returns false where the update may change other
// faces' links or elements, and the correction is evaluated whole: clusters
// (a cluster link carries all its faces' light), receiver splits, a fold of
// elements on other faces (foldFrom: the first element the folds remove, or
// -1). An update that changes no link, element or reach (FE; AR without
// refinement or fold, every face at AR's fine reach) takes one pass, for its
// own change of emission from `emissionBefore` (the correction is linear in
// it). The - pass is skipped when the faces had no change yet, or when no
// face will be off its base emission after the update.
bool beginCorrectionByParts(SolverState& st, tbb::task_arena& arena, const std::vector<int>& faces,
                            const std::vector<LightRecord>& lights, UpdateMethod method,
                            bool refines, bool receiverSplits, int foldFrom,
                            TransportUpdate& correction,
                            std::vector<Eigen::Array3f>& emissionBefore) {
    if (!st.clusters.empty() || (refines && receiverSplits)) return false;
    correction.faces.assign(st.scene.numFaces(), 0);
    for (int f : faces) correction.faces[f] = 1;
    for (int e = foldFrom; foldFrom >= 0 && e < static_cast<int>(st.elements.size()); ++e) {
        if (!correction.faces[st.elements[e].face]) return false;
    }
    bool oldPart = false, sameReach = true;
    for (int f : faces) {
        oldPart = oldPart || st.emissionChangedFaces[f] != 0;
        sameReach = sameReach && st.emissionChangedFaces[f] != kChangedCoarse;
    }
    if (!refines && foldFrom < 0 && (method == UpdateMethod::kFE || sameReach)) {
        emissionBefore.resize(st.elements.size());
        for (size_t e = 0; e < st.elements.size(); ++e) emissionBefore[e] = st.elements[e].emission;
        correction.from = &emissionBefore;
        return true;
    }
    // After the update no face off its base: the + pass clears it all.
    bool lastLightsGone = true;
    for (const LightRecord& l : lights)
        lastLightsGone = lastLightsGone && !correction.faces[l.face];
    for (size_t f = 0; lastLightsGone && f < correction.faces.size(); ++f) {
        lastLightsGone = correction.faces[f] || !st.emissionChangedFaces[f];
    }
    if (oldPart && !lastLightsGone) {
        correction.sign = -1;
        correctTransportForEmission(st, arena, &correction);
        correction.sign = 1;
    }
    return true;
}
}  // namespace

// Applies impl_->lights (already changed) to the solution by `method`: the
// lights on `faces` changed; `refined` are the lights added or changed (AR
// refines their quadtrees first); `removed` says whether a light went (the
// AR refinement of lights now all gone may fold); `foldable` are the ids of
// the lights added or changed (their refinement folds once they are all
// gone).
void Solver::applyLightUpdate(const std::vector<int>& faces,
                              const std::vector<const LightRecord*>& refined, UpdateMethod method,
                              bool removed, const std::vector<int>& foldable) {
    const auto start = Clock::now();
    const std::int64_t elementsBefore =
        impl_->state ? static_cast<std::int64_t>(impl_->state->elements.size()) : 0;
    const std::int64_t linksBefore = impl_->state ? impl_->state->stats.links : 0;
    if (method == UpdateMethod::kNaive) {
        std::unique_ptr<Reconstruction> recon;
        auto st = solveFromScratch(impl_->scene, impl_->settings, impl_->lights, {}, recon);
        impl_->state = std::move(st);
        impl_->reconstruction = std::move(recon);
        impl_->journals.clear();
        impl_->newSolution();
    } else {
        SolverState& st = *impl_->state;
        tbb::task_arena& arena = impl_->workers(st.stats.threads > 0 ? st.stats.threads : 1);
        std::vector<ArJournal>& journals = impl_->journals;
        // The journals a removal folds: the latest AR lights first, while
        // they are gone.
        size_t keep = journals.size();
        if (removed && impl_->foldOnRemove) {
            while (keep > 0 && !impl_->hasAnyLight(journals[keep - 1].lights)) --keep;
        }
        const bool ar = method == UpdateMethod::kAR && !refined.empty();
        TransportUpdate correction;
        std::vector<Eigen::Array3f> emissionBefore;
        const bool byParts =
            impl_->correctionByParts &&
            beginCorrectionByParts(st, arena, faces, impl_->lights, method, ar,
                                   impl_->refineReceivers,
                                   keep < journals.size() ? journals[keep].elementsBefore : -1,
                                   correction, emissionBefore);
        bool folded = false;
        while (journals.size() > keep) {
            ++impl_->folds;
            impl_->lowestFolded = std::min(impl_->lowestFolded, journals.back().elementsBefore);
            for (int e : foldJournal(st, journals.back(), impl_->lights)) {
                if (static_cast<size_t>(e) >= correction.whole.size()) {
                    correction.whole.resize(e + 1, 0);
                }
                correction.whole[e] = 1;
            }
            journals.pop_back();
            folded = true;
        }
        const size_t elementsAtStart = st.elements.size();
        correction.firstNew = static_cast<int>(elementsAtStart);
        ArJournal journal;
        if (ar) {
            journal = beginJournal(st, foldable);
            st.journal = &journal;
            for (const LightRecord* l : refined) refineForLight(st, *l);
        }
        setFacesEmission(st, faces, impl_->lights);
        // The reconstruction's mesh part (new boundaries where the mesh
        // changed) runs beside the sweeps, once the refinement is done; a
        // fold followed by new splits reuses the folded ids: built anew
        // after.
        Reconstruction& recon = *impl_->reconstruction;
        auto meshChanged = [&] { return folded || st.elements.size() != elementsAtStart; };
        auto rebuildRecon = [&] { return folded && st.elements.size() > elementsAtStart; };
        auto reconMesh = [&] {
            if (meshChanged() && !rebuildRecon()) recon.updateMesh(arena);
        };
        st.bounceCorrection = impl_->bounceCorrection == BounceCorrection::kOn    ? kBouncesOn
                              : impl_->bounceCorrection == BounceCorrection::kOff ? kBouncesOff
                                                                                  : kBouncesAuto;
        incrementalSolve(st, arena, faces, ar, impl_->refineReceivers, impl_->lights,
                         method == UpdateMethod::kFE,
                         ar || folded ? std::function<void()>(reconMesh) : nullptr,
                         byParts ? &correction : nullptr);
        st.journal = nullptr;
        if (ar && (st.elements.size() > elementsAtStart || journal.changed())) {
            // Foldable once the lights it refined for are all gone.
            if (!foldable.empty() && impl_->foldOnRemove) {
                impl_->journals.push_back(std::move(journal));
                // Each journal keeps copies of the link lists it changed: past
                // kMaxJournals the oldest goes, and its refinement stays for
                // good (the ones above it still fold, latest first).
                if (impl_->journals.size() > kMaxJournals) {
                    impl_->journals.erase(impl_->journals.begin());
                }
            } else {
                impl_->journals.clear();
            }
        }
        countStats(st, st.stats);
        if (rebuildRecon()) {
            impl_->reconstruction = std::make_unique<Reconstruction>(st, arena);
        } else {
            recon.refreshValues(arena);  // the mesh part ran beside the sweeps
        }
    }
    ++impl_->revision;
    SolverStats& s = impl_->state->stats;
    s.lastUpdateSeconds = secondsSince(start);
    s.lastUpdateMethod = updateMethodName(method);
    s.elementsAdded = s.elements - elementsBefore;
    s.linksAdded = s.links - linksBefore;
}

LightRecord Solver::makeLight(const NewLight& nl, int id, const std::string& what) const {
    const Scene& scene = impl_->scene;
    const int face = nl.face;
    LightRecord l;
    l.id = id;
    l.face = face;
    l.emission = nl.emission;
    if (nl.mask.empty() && nl.maskHeight == 0) {
        Vec3 point, normal;
        double size;
        facePlane(scene, face, point, normal, size);
        if (!normal.allFinite() || size == 0) {
            throw InvalidInput(what + ": face " + std::to_string(face) + " has zero area");
        }
        for (size_t k = 0; k < nl.polygon.size(); ++k) {
            if (!nl.polygon[k].allFinite()) {
                throw InvalidInput(what + ": polygon point " + std::to_string(k) +
                                   " is not finite");
            }
            const double off = std::abs((nl.polygon[k] - point).dot(normal));
            if (off > 1e-3 * size) {
                throw InvalidInput(what + ": polygon point " + std::to_string(k) + " is " +
                                   std::to_string(off) + " off the plane of face " +
                                   std::to_string(face));
            }
        }
        l.kind = "polygon";
        l.polygon = nl.polygon;
        l.region = makePolygonRegion(nl.polygon, point, normal);  // throws for bad shapes
    } else {
        if (static_cast<int>(nl.uvs.size()) != scene.faceSize(face)) {
            throw InvalidInput(what + ": " + std::to_string(nl.uvs.size()) + " uvs for face " +
                               std::to_string(face) + " with " +
                               std::to_string(scene.faceSize(face)) + " corners");
        }
        std::vector<Vec3> corners;
        for (int k = 0; k < scene.faceSize(face); ++k) {
            corners.push_back(scene.vertex(scene.faceVertex(face, k)));
        }
        l.kind = "mask";
        l.region = makeMaskRegion(nl.mask, nl.maskHeight, nl.maskWidth, corners,
                                  nl.uvs);  // throws for bad masks
    }
    checkOverlap(l, what);
    return l;
}

int Solver::addLight(int face, const std::vector<Vec3>& polygon, const Rgb& emission,
                     UpdateMethod method) {
    LightEdits e;
    e.add.push_back({face, polygon, {}, 0, 0, {}, emission});
    return editLightsAs(e, method, "add_light").front();
}

int Solver::addMaskLight(int face, const std::vector<float>& mask, int height, int width,
                         const std::vector<Vec2>& uvs, const Rgb& emission, UpdateMethod method) {
    LightEdits e;
    e.add.push_back({face, {}, mask, height, width, uvs, emission});
    return editLightsAs(e, method, "add_mask_light").front();
}

void Solver::removeLight(int light, UpdateMethod method) {
    LightEdits e;
    e.remove.push_back(light);
    editLightsAs(e, method, "remove_light");
}

void Solver::setLightEmission(int light, const Rgb& emission, UpdateMethod method) {
    LightEdits e;
    e.setEmission.push_back({light, emission});
    editLightsAs(e, method, "set_light_emission");
}

std::vector<int> Solver::editLights(const LightEdits& edits, UpdateMethod method) {
    return editLightsAs(edits, method, "edit_lights");
}

std::vector<int> Solver::editLightsAs(const LightEdits& edits, UpdateMethod method,
                                      const std::string& call) {
    const bool single = edits.add.size() + edits.remove.size() + edits.setEmission.size() == 1;
    auto item = [&](const char* list, size_t k) {
        return single ? call : call + ": " + list + "[" + std::to_string(k) + "]";
    };
    // Everything is checked before anything changes.
    std::vector<LightRecord> added;
    for (size_t k = 0; k < edits.add.size(); ++k) {
        const NewLight& nl = edits.add[k];
        checkLightCall(nl.face, nl.emission, method, item("add", k));
        added.push_back(makeLight(nl, impl_->nextLightId + static_cast<int>(k), item("add", k)));
    }
    std::vector<int> removeAt;
    for (size_t k = 0; k < edits.remove.size(); ++k) {
        const int i = findLight(edits.remove[k]);
        checkLightCall(impl_->lights[i].face, Rgb::Zero(), method, item("remove", k));
        if (std::find(removeAt.begin(), removeAt.end(), i) != removeAt.end()) {
            throw InvalidInput(item("remove", k) + ": light " + std::to_string(edits.remove[k]) +
                               " is removed twice");
        }
        removeAt.push_back(i);
    }
    std::vector<int> changeAt;
    for (size_t k = 0; k < edits.setEmission.size(); ++k) {
        const int i = findLight(edits.setEmission[k].first);
        checkLightCall(impl_->lights[i].face, edits.setEmission[k].second, method,
                       item("set_emission", k));
        if (std::find(removeAt.begin(), removeAt.end(), i) != removeAt.end() ||
            std::find(changeAt.begin(), changeAt.end(), i) != changeAt.end()) {
            throw InvalidInput(item("set_emission", k) + ": light " +
                               std::to_string(edits.setEmission[k].first) +
                               " is also removed or changed in this call");
        }
        changeAt.push_back(i);
    }

    // Commit: the light list first, then one update for all of it.
    std::vector<int> faces;
    std::vector<int> changedIds;
    for (size_t k = 0; k < changeAt.size(); ++k) {
        LightRecord& l = impl_->lights[changeAt[k]];
        l.emission = edits.setEmission[k].second;
        faces.push_back(l.face);
        changedIds.push_back(l.id);
    }
    std::sort(removeAt.begin(), removeAt.end());
    for (auto it = removeAt.rbegin(); it != removeAt.rend(); ++it) {
        faces.push_back(impl_->lights[*it].face);
        impl_->lights.erase(impl_->lights.begin() + *it);
    }
    std::vector<int> ids;
    for (LightRecord& l : added) {
        faces.push_back(l.face);
        ids.push_back(l.id);
        impl_->lights.push_back(std::move(l));
    }
    impl_->nextLightId += static_cast<int>(ids.size());
    std::sort(faces.begin(), faces.end());
    faces.erase(std::unique(faces.begin(), faces.end()), faces.end());
    std::vector<const LightRecord*> refined;
    for (const LightRecord& l : impl_->lights) {
        const bool isNew = std::find(ids.begin(), ids.end(), l.id) != ids.end();
        const bool isChanged =
            std::find(changedIds.begin(), changedIds.end(), l.id) != changedIds.end();
        if (isNew || isChanged) refined.push_back(&l);
    }
    // The added and changed lights' refinement folds once they are all gone
    // (a changed light's older refinement sits in an earlier journal).
    std::vector<int> foldable = ids;
    foldable.insert(foldable.end(), changedIds.begin(), changedIds.end());
    applyLightUpdate(faces, refined, method, !removeAt.empty(), foldable);
    return ids;
}

void Solver::checkLightCall(int face, const Rgb& emission, UpdateMethod method,
                            const std::string& what) const {
    if (!impl_->state && method != UpdateMethod::kNaive) {
        throw std::logic_error("hirad: " + what + ": call solve() first (or use method 'naive')");
    }
    if (face < 0 || face >= impl_->scene.numFaces()) {
        throw InvalidInput(what + ": face " + std::to_string(face) + " outside [0, " +
                           std::to_string(impl_->scene.numFaces()) + ")");
    }
    checkEmission(emission, what);
}

void Solver::checkOverlap(const LightRecord& l, const std::string& what) const {
    // Polygon off its face: no part of the face is covered.
    std::vector<RootPatch> roots;
    facePatches(impl_->scene, l.face, roots);
    double covered = 0;
    for (const RootPatch& r : roots) covered += l.region->coverage(r.corners, r.numCorners);
    if (!(covered > 0)) {
        throw InvalidInput(what + ": the " + l.kind + " covers nothing of face " +
                           std::to_string(l.face));
    }
}

int Solver::findLight(int light) const {
    for (size_t i = 0; i < impl_->lights.size(); ++i) {
        if (impl_->lights[i].id == light) return static_cast<int>(i);
    }
    throw InvalidInput("light " + std::to_string(light) + " does not exist");
}

// Throws InvalidInput naming the first bad query of `call`: counts that
// differ, an unknown face, a point that is not finite.
void checkPointQueries(const SolverState& st, const std::vector<int>& faces,
                       const std::vector<Vec3>& points, const std::string& call) {
    if (faces.size() != points.size()) {
        throw InvalidInput(call + ": " + std::to_string(faces.size()) + " face ids for " +
                           std::to_string(points.size()) + " points");
    }
    for (size_t i = 0; i < faces.size(); ++i) {
        if (faces[i] < 0 || faces[i] >= st.scene.numFaces()) {
            throw InvalidInput(call + ": point " + std::to_string(i) + ": face id " +
                               std::to_string(faces[i]) + " outside [0, " +
                               std::to_string(st.scene.numFaces()) + ")");
        }
        if (!points[i].allFinite()) {
            throw InvalidInput(call + ": point " + std::to_string(i) + " is not finite");
        }
    }
}

// The emission at x on face f evaluated exactly (the face's own plus every
// light's coverageAt there), not taken from the leaf: an FE or AR leaf that
// a light's edge crosses emits its mean, but the light's edge is known and
// stays sharp. lightsOn[f]: the lights on face f.
Rgb emissionAt(const SolverState& st, const std::vector<std::vector<const LightRecord*>>& lightsOn,
               int f, const Vec3& x) {
    Rgb e = st.scene.emission(f);
    for (const LightRecord* l : lightsOn[f]) e += l->region->coverageAt(x) * l->emission;
    return e;
}

int gatherRays(const SolverState& st, int raysPerLink, const std::string& call) {
    if (raysPerLink < -1 || raysPerLink > 256) {
        throw InvalidInput(call + ": rays per link " + std::to_string(raysPerLink) +
                           " outside [-1, 256]");
    }
    return raysPerLink < 0 ? st.settings.visibilityRays : raysPerLink;
}

bool coveredAt(const SolverState& st, int f, const Vec3& x) {
    for (const auto& r : st.faceCovers[f]) {
        if (r->coverageAt(x) > 0) return true;
    }
    return false;
}

std::vector<std::vector<const LightRecord*>> lightsByFace(const SolverState& st,
                                                          const std::vector<LightRecord>& lights) {
    std::vector<std::vector<const LightRecord*>> lightsOn(st.scene.numFaces());
    for (const LightRecord& l : lights) lightsOn[l.face].push_back(&l);
    return lightsOn;
}

namespace {

// The outgoing radiance at point p of face f by the final gather: the
// emission there plus rho times what the links of its leaf bring to it, p
// clamped onto the leaf first (onto the face: the leaf is the one holding
// p's clamped coordinates).
Rgb gatherPoint(const SolverState& st, const Reconstruction& recon,
                const std::vector<std::vector<const LightRecord*>>& lightsOn,
                const LightSampling& sampling, int f, const Vec3& p, int rays) {
    if (coveredAt(st, f, p)) return Rgb::Zero();
    if (st.faceNumRoots[f] == 0 || !(st.scene.reflectance(f).maxCoeff() > 0)) {
        return emissionAt(st, lightsOn, f, p);
    }
    const int li = recon.locateLeaf(f, p);
    const Vec3 x = gatherPointOn(st.elements[li], p);
    return emissionAt(st, lightsOn, f, x) +
           st.scene.reflectance(f) *
               gatheredAt(st, sampling, lightsOn, li, x, rays, gatherPointKey(f, x));
}

}  // namespace

std::vector<Rgb> Solver::radiosityAt(const std::vector<int>& faces,
                                     const std::vector<Vec3>& points) const {
    const SolverState& st = impl_->solvedState();
    checkPointQueries(st, faces, points, "radiosity_at");
    // The emission is exact at the point; the reflected part comes from the
    // mesh.
    const auto lightsOn = lightsByFace(st, impl_->lights);
    std::vector<Rgb> out(faces.size());
    tbb::task_arena& arena = impl_->workers(st.stats.threads > 0 ? st.stats.threads : 1);
    arena.execute([&] {
        tbb::parallel_for(
            tbb::blocked_range<size_t>(0, faces.size(), 1024),
            [&](const tbb::blocked_range<size_t>& range) {
                for (size_t i = range.begin(); i < range.end(); ++i) {
                    const int f = faces[i];
                    if (coveredAt(st, f, points[i])) {
                        out[i] = Rgb::Zero();
                        continue;
                    }
                    const Rgb e = hirad::emissionAt(st, lightsOn, f, points[i]);
                    out[i] = st.faceNumRoots[f] > 0
                                 ? Rgb(e + impl_->reconstruction->reflectedAt(f, points[i]))
                                 : e;
                }
            });
    });
    return out;
}

std::vector<Rgb> Solver::emissionAt(const std::vector<int>& faces,
                                    const std::vector<Vec3>& points) const {
    const SolverState& st = impl_->solvedState();
    checkPointQueries(st, faces, points, "emission_at");
    const auto lightsOn = lightsByFace(st, impl_->lights);
    std::vector<Rgb> out(faces.size());
    for (size_t i = 0; i < faces.size(); ++i) {
        out[i] = coveredAt(st, faces[i], points[i])
                     ? Rgb(Rgb::Zero())
                     : hirad::emissionAt(st, lightsOn, faces[i], points[i]);
    }
    return out;
}

std::vector<Rgb> Solver::gatherAt(const std::vector<int>& faces, const std::vector<Vec3>& points,
                                  int raysPerLink) const {
    const SolverState& st = impl_->solvedState();
    checkPointQueries(st, faces, points, "radiosity_at (gather)");
    const int rays = gatherRays(st, raysPerLink, "radiosity_at (gather)");
    const auto lightsOn = lightsByFace(st, impl_->lights);
    // Where the shadow rays to each source go: by the sources' light.
    const LightSampling sampling = radiositySampling(st);
    const Reconstruction& recon = *impl_->reconstruction;
    std::vector<Rgb> out(faces.size());
    tbb::task_arena& arena = impl_->workers(st.stats.threads > 0 ? st.stats.threads : 1);
    arena.execute([&] {
        tbb::parallel_for(tbb::blocked_range<size_t>(0, faces.size(), 16),
                          [&](const tbb::blocked_range<size_t>& range) {
                              RayFpuScope fpu;
                              for (size_t i = range.begin(); i < range.end(); ++i) {
                                  out[i] = gatherPoint(st, recon, lightsOn, sampling, faces[i],
                                                       points[i], rays);
                              }
                          });
    });
    return out;
}

std::vector<Rgb> Solver::faceRadiosity() const {
    const SolverState& st = impl_->solvedState();
    std::vector<Rgb> out(st.scene.numFaces());
    for (int f = 0; f < st.scene.numFaces(); ++f) {
        const int first = st.faceFirstRoot[f], count = st.faceNumRoots[f];
        if (count == 0) {
            // Skipped (no area) or covered whole.
            out[f] = st.faceCovers[f].empty() ? st.scene.emission(f) : Rgb::Zero();
            continue;
        }
        Rgb sum = Rgb::Zero();
        for (int r = first; r < first + count; ++r) {
            sum += st.elements[r].area * st.elements[r].radiosity;
        }
        out[f] = sum / st.faceArea[f];
    }
    return out;
}

std::vector<Rgb> Solver::vertexRadiosity(int mesh) const {
    const SolverState& st = impl_->solvedState();
    if (mesh < 0 || mesh >= st.scene.numMeshes()) {
        throw InvalidInput("vertex_radiosity: mesh " + std::to_string(mesh) + " outside [0, " +
                           std::to_string(st.scene.numMeshes()) + ")");
    }
    const MeshRange& m = st.scene.mesh(mesh);
    std::vector<int> faces;
    std::vector<Vec3> points;
    std::vector<int> vertexOf;
    for (int f = m.firstFace; f < m.firstFace + m.numFaces; ++f) {
        for (int k = 0; k < st.scene.faceSize(f); ++k) {
            const int v = st.scene.faceVertex(f, k);
            faces.push_back(f);
            points.push_back(st.scene.vertex(v));
            vertexOf.push_back(v - m.firstVertex);
        }
    }
    const std::vector<Rgb> values = radiosityAt(faces, points);
    std::vector<Rgb> sum(m.numVertices, Rgb::Zero());
    std::vector<int> count(m.numVertices, 0);
    for (size_t i = 0; i < values.size(); ++i) {
        sum[vertexOf[i]] += values[i];
        ++count[vertexOf[i]];
    }
    for (int v = 0; v < m.numVertices; ++v) {
        if (count[v] > 0) sum[v] /= count[v];
    }
    return sum;
}

const SolverStats& Solver::stats() const {
    return impl_->state ? impl_->state->stats : impl_->emptyStats;
}

const SolverSettings& Solver::settings() const { return impl_->settings; }

std::vector<ElementInfo> Solver::elementInfo() const {
    const SolverState& st = impl_->solvedState();
    std::vector<ElementInfo> out(st.elements.size());
    for (size_t i = 0; i < st.elements.size(); ++i) {
        const Element& e = st.elements[i];
        ElementInfo& o = out[i];
        o.face = e.face;
        o.parent = e.parent;
        o.level = e.level;
        o.area = e.area;
        o.centroid = e.centroid;
        o.normal = e.normal;
        o.radiosity = e.radiosity;
        o.emission = e.emission.cast<double>();
        o.leaf = e.leaf();
        o.transportScale = e.transportScale.cast<double>();
        o.numCorners = e.numCorners;
        for (int k = 0; k < e.numCorners; ++k) o.corners[k] = e.corners[k];
    }
    return out;
}

std::vector<LinkInfo> Solver::linkInfo() const {
    const SolverState& st = impl_->solvedState();
    std::vector<LinkInfo> out;
    for (size_t r = 0; r < st.links.size(); ++r) {
        for (const Link& l : st.links[r]) {
            if (isCluster(l.source)) continue;  // patch links only: ids index elementInfo()
            out.push_back(LinkInfo{static_cast<int>(r), l.source, l.formFactor, l.visibility});
        }
    }
    return out;
}

std::string SolverStats::ToString() const {
    std::ostringstream s;
    s << "SolverStats(input_faces=" << inputFaces << ", skipped_faces=" << skippedFaces
      << ", covered_faces=" << coveredFaces << ", covered_area=" << coveredArea
      << ", root_patches=" << rootPatches << ", elements=" << elements << ", leaves=" << leaves
      << ", links=" << links << ", rays=" << rays << ", iterations=" << iterations
      << ", sweeps=" << sweeps << ", seconds=" << seconds << ", link_seconds=" << linkSeconds
      << ", gather_seconds=" << gatherSeconds << ", ray_cpu_seconds=" << rayCpuSeconds
      << ", min_area=" << minArea << ", last_change=" << lastChange << ", threads=" << threads
      << ")";
    return s.str();
}

}  // namespace hirad
