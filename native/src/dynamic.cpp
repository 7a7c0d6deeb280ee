#include "dynamic.h"

#include <tbb/task_group.h>

#include <algorithm>
#include <cmath>

#include "cluster.h"

namespace hirad {

namespace {

// Leaves of the subtree under e.
void collectLeaves(const SolverState& s, int e, std::vector<int>& out) {
    const Element& el = s.elements[e];
    if (el.leaf()) {
        out.push_back(e);
        return;
    }
    for (int c = el.firstChild; c < el.firstChild + 4; ++c) collectLeaves(s, c, out);
}

// Sweep extrapolation (incrementalSolve): at most this many per solve, when
// two successive change ratios agree to this fraction, and below this ratio.
constexpr int kMaxExtrapolations = 3;
constexpr double kStableRatio = 0.1;
constexpr double kMaxExtrapolatedRatio = 0.9;

double gatherChange(SolverState& s, tbb::task_arena& arena) {
    ++s.stats.sweeps;
    return gatherSweep(s, arena, true);
}

}  // namespace

void updateEmittedPower(SolverState& s) {
    double power = 0;
    for (const Element& e : s.elements) {
        if (e.leaf()) power += e.emission.maxCoeff() * e.area;
    }
    s.emittedPower = power;
}

namespace {

// B = E + rho * H at the leaves below e (H as last gathered), area-weighted
// up the tree, as push-pull leaves them.
Rgb pullRadiosity(std::vector<Element>& elements, int e) {
    Element& el = elements[e];
    if (el.leaf()) {
        el.radiosity = el.emission.cast<double>() + el.reflectance.cast<double>() * el.irradiance;
        return el.radiosity;
    }
    Rgb b = Rgb::Zero(), emission = Rgb::Zero();
    for (int c = el.firstChild; c < el.firstChild + 4; ++c) {
        const double w = elements[c].area / el.area;
        b += w * pullRadiosity(elements, c);
        emission += w * elements[c].emission.cast<double>();
    }
    elements[e].radiosity = b;
    elements[e].emission = emission.cast<float>();
    return b;
}

}  // namespace

void pullFacesRadiosity(SolverState& s, const std::vector<int>& faces) {
    for (int face : faces) {
        for (int r = s.faceFirstRoot[face]; r < s.faceFirstRoot[face] + s.faceNumRoots[face]; ++r) {
            pullRadiosity(s.elements, r);
        }
    }
    pullClusters(s);
}

namespace {

// The lights in order of their faces, to find each face's once: a window
// painted over a finely split wall is thousands of lights on as many faces.
std::vector<int> lightsByFace(const std::vector<LightRecord>& lights) {
    std::vector<int> order(lights.size());
    for (size_t k = 0; k < lights.size(); ++k) order[k] = static_cast<int>(k);
    std::sort(order.begin(), order.end(),
              [&](int a, int b) { return lights[a].face < lights[b].face; });
    return order;
}

std::vector<int>::const_iterator firstLightOf(const std::vector<LightRecord>& lights,
                                              const std::vector<int>& order, int face) {
    return std::lower_bound(order.begin(), order.end(), face,
                            [&](int k, int f) { return lights[k].face < f; });
}

// Leaf e's emission: its face's own plus each light's on the face times the
// light's coverage of e. `first` is the face's first light in `order`.
void setLeafEmission(SolverState& s, int e, const std::vector<LightRecord>& lights,
                     const std::vector<int>& order, std::vector<int>::const_iterator first) {
    Element& el = s.elements[e];
    Rgb emission = s.scene.emission(el.face);
    for (auto it = first; it != order.end() && lights[*it].face == el.face; ++it) {
        const LightRecord& l = lights[*it];
        const double c = l.region->coverage(el.corners, el.numCorners);
        if (c > 0) emission += c * l.emission;
    }
    el.emission = emission.cast<float>();
}

}  // namespace

void setFacesEmission(SolverState& s, const std::vector<int>& faces,
                      const std::vector<LightRecord>& lights) {
    const std::vector<int> order = lightsByFace(lights);
    std::vector<int> leaves;
    for (int face : faces) {
        if (!s.emissionChangedFaces.empty()) {
            s.emissionChangedFaces[face] = std::max(s.emissionChangedFaces[face], kChangedCoarse);
        }
        const auto first = firstLightOf(lights, order, face);
        leaves.clear();
        for (int r = s.faceFirstRoot[face]; r < s.faceFirstRoot[face] + s.faceNumRoots[face]; ++r) {
            collectLeaves(s, r, leaves);
        }
        for (int li : leaves) setLeafEmission(s, li, lights, order, first);
    }
    updateEmittedPower(s);
}

void setNewLeavesEmission(SolverState& s, int firstNew, const std::vector<LightRecord>& lights) {
    const std::vector<int> order = lightsByFace(lights);
    for (int e = firstNew; e < static_cast<int>(s.elements.size()); ++e) {
        if (!s.elements[e].leaf()) continue;
        setLeafEmission(s, e, lights, order, firstLightOf(lights, order, s.elements[e].face));
    }
    updateEmittedPower(s);
}

namespace {

void flagSubtree(SolverState& s, int e, std::uint8_t flag) {
    s.refineSource[e] = std::max(s.refineSource[e], flag);
    const Element& el = s.elements[e];
    if (el.leaf()) return;
    for (int c = el.firstChild; c < el.firstChild + 4; ++c) flagSubtree(s, c, flag);
}

}  // namespace

int refineForLight(SolverState& s, const LightRecord& light) {
    // Intersection(R, Q), seed paper Fig. 5, creating the nodes HR had not.
    const int before = static_cast<int>(s.elements.size());
    s.refineSource.resize(s.elements.size(), 0);  // adds to other lights' flags
    std::vector<int> stack;
    for (int r = s.faceFirstRoot[light.face];
         r < s.faceFirstRoot[light.face] + s.faceNumRoots[light.face]; ++r) {
        stack.push_back(r);
    }
    while (!stack.empty()) {
        const int q = stack.back();
        stack.pop_back();
        const Overlap o = light.region->classify(s.elements[q].corners, s.elements[q].numCorners);
        if (o == Overlap::kDisjoint) continue;
        if (o == Overlap::kContained) {
            // Q takes E. Its links may still refine their receivers (when
            // allowed): its light is new to them. Its own source side is
            // exact, uniform emission over an exact form factor.
            flagSubtree(s, q, kRefineReceiverOnly);
            continue;
        }
        s.refineSource.resize(s.elements.size(), 0);
        s.refineSource[q] = kRefineBoth;
        if (s.elements[q].leaf()) {
            if (s.elements[q].area < 4 * s.minArea) continue;  // finest: fractional
            subdivide(s.elements, q);
            s.refineSource.resize(s.elements.size(), kRefineBoth);
        }
        const int c0 = s.elements[q].firstChild;
        for (int c = c0; c < c0 + 4; ++c) stack.push_back(c);
    }
    if (!s.clusters.empty()) {
        // The clusters holding the face now send more: their links may refine
        // toward it (their other children's links are made as they split).
        s.clusterRefineSource.resize(s.clusters.size(), kRefineNone);
        for (int r = s.faceFirstRoot[light.face];
             r < s.faceFirstRoot[light.face] + s.faceNumRoots[light.face]; ++r) {
            for (int c = s.rootCluster[r]; c >= 0; c = s.clusters[c].parent) {
                s.clusterRefineSource[c] = kRefineBoth;
            }
        }
    }
    const int after = static_cast<int>(s.elements.size());
    s.links.resize(after);
    if (after > before) s.gatherStale = true;
    markContacts(s, before, after);
    return after - before;
}

void incrementalSolve(SolverState& s, tbb::task_arena& arena, const std::vector<int>& faces,
                      bool refineSources, bool refineReceivers,
                      const std::vector<LightRecord>& lights, bool coarseCorrection,
                      const std::function<void()>& alongsideSweeps,
                      const TransportUpdate* correction) {
    if (refineSources && !s.refineSource.empty()) {
        // The new nodes' links refine by the normal oracle now that they are
        // bright (§3.1); other quadtrees stay unless allowed. The oracle
        // needs the sources' radiosity only: the face's is refreshed after
        // each pass (new children, new emission) without a full sweep.
        s.receiverSplits = refineReceivers;
        pullFacesRadiosity(s, faces);
        beginLimitedRefinement(s, arena);
        for (int pass = 0; pass < s.settings.maxIterations; ++pass) {
            const int before = static_cast<int>(s.elements.size());
            if (!refinePass(s, arena)) break;
            // The new source nodes' emission: the invariant.
            setNewLeavesEmission(s, before, lights);
            pullFacesRadiosity(s, faces);
        }
        endLimitedRefinement(s);
        s.receiverSplits = true;
    }
    s.refineSource.clear();
    s.clusterRefineSource.clear();
    constexpr int kMaxSweeps = 5000;
    // The sweeps' change shrinks geometrically. Jacobi's alternates between
    // two ratios (light going back and forth between facing walls: the
    // eigenvalues of rho F come in +- pairs), so over two sweeps it shrinks by
    // one ratio; Gauss-Seidel's by one ratio a sweep. Once two successive
    // ratios (over two sweeps, or one) agree, the rest of the geometric
    // series along the step they span is added at once (Aitken's
    // extrapolation). Sweeps go on until the change is under the tolerance,
    // so the fixed point is the same. On the paper's FE step 1 the one-sweep
    // ratio settles at 0.31 after 5 sweeps (the two-sweep one after 6): 6
    // sweeps instead of 7.
    auto converge = [&] {
        std::vector<Rgb> older, old;  // radiosities two sweeps and one sweep back
        std::vector<Rgb> olderClusters, oldClusters;
        auto snapshot = [&](std::vector<Rgb>& b, std::vector<Rgb>& bc) {
            b.resize(s.elements.size());
            bc.resize(s.clusters.size());
            for (size_t e = 0; e < s.elements.size(); ++e) b[e] = s.elements[e].radiosity;
            for (size_t c = 0; c < s.clusters.size(); ++c) bc[c] = s.clusters[c].radiosity;
        };
        double changes[3] = {0, 0, 0};  // this sweep's, the previous, the one before
        double ratio = 0;               // the last ratio
        int sweeps = 0, extrapolations = 0;
        double change = s.settings.tolerance;
        while (sweeps < kMaxSweeps && change >= s.settings.tolerance) {
            const bool mayExtrapolate = extrapolations < kMaxExtrapolations;
            if (mayExtrapolate) {
                std::swap(older, old);
                std::swap(olderClusters, oldClusters);
                snapshot(old, oldClusters);
            }
            change = gatherChange(s, arena);
            ++sweeps;
            changes[2] = changes[1], changes[1] = changes[0], changes[0] = change;
            const int span = sweepsInOrder(s) ? 1 : 2;
            if (change < s.settings.tolerance || !(changes[span] > 0)) continue;
            const double r = changes[0] / changes[span];
            if (mayExtrapolate && ratio > 0 && std::abs(r - ratio) < kStableRatio * r &&
                r < kMaxExtrapolatedRatio) {
                const double w = r / (1 - r);
                const std::vector<Rgb>& from = span == 1 ? old : older;
                const std::vector<Rgb>& fromClusters = span == 1 ? oldClusters : olderClusters;
                for (size_t e = 0; e < s.elements.size(); ++e) {
                    Element& el = s.elements[e];
                    el.radiosity += w * (el.radiosity - from[e]);
                }
                for (size_t c = 0; c < s.clusters.size(); ++c) {
                    Cluster& cl = s.clusters[c];
                    cl.radiosity += w * (cl.radiosity - fromClusters[c]);
                }
                ++extrapolations;
                ratio = 0;
                changes[0] = changes[1] = changes[2] = 0;  // fresh ratios before the next
                continue;
            }
            ratio = r;
        }
        return change;
    };
    // The leaf-resolution transport correction for the new emission, then
    // the sweeps.
    // FE asked for the bounced light's correction takes AR's reach for the
    // emission too (chosen when FE's coarse reach took sources by their point
    // kernel out to half their distance, which with the pass gained 1.4% of
    // window_room's reflected power; at the coarse reach of now, 0.3, the pass
    // measured as well as the fine one).
    const bool bouncesOn = s.bounceCorrection == kBouncesOn;
    if ((!coarseCorrection || bouncesOn) && !s.emissionChangedFaces.empty()) {
        for (int f : faces) s.emissionChangedFaces[f] = kChangedFine;
    }
    correctTransportForEmission(s, arena, correction);
    // The bounced light's correction is of the update's radiosities: none
    // until they converged, then made anew (AR, FE asked for it, or FE after
    // an AR update made one: kept as it was, it would stay when the light it
    // corrects goes). Off: none.
    const bool correctBounces = s.bounceCorrection != kBouncesOff &&
                                (bouncesOn || !coarseCorrection || !s.reflectedAdd.empty());
    s.reflectedAdd.clear();
    // The pattern oneTBB documents for work beside the calling thread: the
    // group's task goes to the arena, whose other thread takes it (or this
    // one, at the wait). The group must be waited for, whatever happens.
    tbb::task_group group;
    if (alongsideSweeps) arena.execute([&] { group.run(alongsideSweeps); });
    auto join = [&] {
        if (alongsideSweeps) arena.execute([&] { group.wait(); });
    };
    try {
        s.stats.lastChange = converge();
        // Once, on the converged radiosities (a second pass moves the
        // paper's quad's reflected light on the leaves by 0.3% more). Not
        // in a clustered solve: there every leaf's chain reaches the
        // clusters, and the pass over them all cost the update 20 times its
        // time (bench_scale, room 100k: FE 0.49 -> 9.3 s). Not FE by
        // default: it costs about what AR's pass does (about 20 ms on the
        // Cornell box, several times FE's update) for FE 2.69 / 1.75 / 1.67% ->
        // 1.83 / 1.31 / 1.49% from Cycles on the validation states.
        if (correctBounces && !s.baseReflected.empty() && s.clusters.empty()) {
            correctTransportForReflection(s, arena);
            s.stats.lastChange = converge();
        }
    } catch (...) {
        join();
        throw;
    }
    join();
}

ArJournal beginJournal(const SolverState& s, const std::vector<int>& lights) {
    ArJournal j;
    j.lights = lights;
    j.elementsBefore = static_cast<int>(s.elements.size());
    j.saved.assign(s.elements.size(), 0);
    j.clusterSaved.assign(s.clusters.size(), 0);
    return j;
}

std::vector<int> foldJournal(SolverState& s, ArJournal& j, const std::vector<LightRecord>& lights) {
    const int before = j.elementsBefore;
    std::vector<int> leavesAgain;
    s.gatherStale = true;
    for (ArJournal::SavedList& l : j.lists) {
        (isCluster(l.node) ? s.clusterLinks[~l.node] : s.links[l.node]) = std::move(l.links);
    }
    std::vector<int> faces;
    for (int e = 0; e < before; ++e) {
        Element& el = s.elements[e];
        if (el.firstChild >= before) {
            el.firstChild = -1;
            faces.push_back(el.face);
            leavesAgain.push_back(e);
        }
    }
    s.elements.resize(before);
    s.links.resize(before);
    // The folded ids come back for new elements: their visibilities go.
    for (auto& cache : s.patchVisibility) {
        if (cache.size() > static_cast<size_t>(before)) cache.resize(before);
        for (auto& known : cache) {
            known.erase(std::remove_if(known.begin(), known.end(),
                                       [&](const auto& kv) { return kv.first >= before; }),
                        known.end());
        }
    }
    std::sort(faces.begin(), faces.end());
    faces.erase(std::unique(faces.begin(), faces.end()), faces.end());
    setFacesEmission(s, faces, lights);
    return leavesAgain;
}

bool naiveFacePatches(const Scene& scene, int f, const std::vector<LightRecord>& lights,
                      std::vector<RootPatch>& out) {
    std::vector<RootPatch> roots;
    if (!facePatches(scene, f, roots)) return false;
    for (const RootPatch& root : roots) {
        const Vec3 n = newellNormal(root.corners, root.numCorners).normalized();
        std::vector<std::vector<Vec3>> pieces{
            std::vector<Vec3>(root.corners, root.corners + root.numCorners)};
        const double minPiece = 1e-12 * polygonArea(pieces[0]);
        for (const LightRecord& l : lights) {
            if (l.face != f || l.kind != "polygon") continue;
            for (const auto& tri : triangulateRegionPolygon(l.polygon, root.corners[0], n)) {
                for (int k = 0; k < 3; ++k) {
                    std::vector<std::vector<Vec3>> next;
                    std::vector<Vec3> left, right;
                    for (const auto& piece : pieces) {
                        splitConvex(piece, tri[k], tri[(k + 1) % 3], n, left, right);
                        if (polygonArea(left) > minPiece) next.push_back(left);
                        if (polygonArea(right) > minPiece) next.push_back(right);
                    }
                    pieces.swap(next);
                }
            }
        }
        for (const auto& piece : pieces) {
            for (size_t k = 1; k + 1 < piece.size(); ++k) {
                RootPatch t;
                t.face = f;
                t.numCorners = 3;
                t.corners[0] = piece[0];
                t.corners[1] = piece[k];
                t.corners[2] = piece[k + 1];
                if (0.5 * newellNormal(t.corners, 3).norm() > minPiece) out.push_back(t);
            }
        }
    }
    return true;
}

}  // namespace hirad
