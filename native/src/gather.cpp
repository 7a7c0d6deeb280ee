// Gather and push-pull (Hanrahan, Salzman, Aupperle 1991, §3, "Gather" and
// "PushPull"). One sweep is a Jacobi step of B = E + rho * F B over the
// hierarchy: every element gathers along its links from the previous
// radiosities, then each quadtree pushes gathered irradiance down to its
// leaves (B = E + rho * H there) and pulls area-weighted radiosity up.
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>
#include <cstddef>

#include "cluster.h"
#include "state.h"

namespace hirad {

namespace {

// The largest radiosity change of a sweep and the largest radiosity, over
// the leaves below a root.
struct SweepChange {
    double change = 0;
    double radiosity = 0;
};

// Returns the element's new radiosity; records in `seen` the leaves below it.
// add, reflectedAdd: SolverState::transportAdd and reflectedAdd (either may
// be empty or shorter than elements); gathered(e): the irradiance element e
// gathers over its own links this sweep; published(e, b): e's new radiosity
// b, once its subtree is done.
template <class Gathered, class Published>
Rgb pushPull(std::vector<Element>& elements, const std::vector<Eigen::Array3f>& add,
             const std::vector<Eigen::Array3f>& reflectedAdd, const Gathered& gathered,
             const Published& published, int e, const Rgb& above, SweepChange& seen) {
    Element& el = elements[e];
    const Rgb h = above + gathered(e);
    Rgb b;
    if (el.leaf()) {
        el.irradiance = el.transportScale.cast<double>() * h;
        const bool added = e < static_cast<int>(add.size()),
                   reflected = e < static_cast<int>(reflectedAdd.size());
        if (added) el.irradiance += add[e].cast<double>();
        if (reflected) el.irradiance += reflectedAdd[e].cast<double>();
        if (added || reflected) el.irradiance = el.irradiance.max(0.0);
        b = el.emission.cast<double>() + el.reflectance.cast<double>() * el.irradiance;
        seen.change = std::max(seen.change, (b - el.radiosity).abs().maxCoeff());
        seen.radiosity = std::max(seen.radiosity, b.maxCoeff());
    } else {
        b = Rgb::Zero();
        Rgb emission = Rgb::Zero();
        const int first = el.firstChild;
        for (int c = first; c < first + 4; ++c) {
            const Rgb bc = pushPull(elements, add, reflectedAdd, gathered, published, c, h, seen);
            const double w = elements[c].area / el.area;
            b += w * bc;
            emission += w * elements[c].emission.cast<double>();
        }
        elements[e].emission = emission.cast<float>();
    }
    elements[e].radiosity = b;
    published(e, b);
    return b;
}

}  // namespace

namespace {

// Fills st.gatherLinks and gatherStart from the link lists.
void buildGatherLinks(SolverState& st, tbb::task_arena& arena) {
    const int n = static_cast<int>(st.elements.size());
    const int nc = static_cast<int>(st.clusters.size());
    auto listOf = [&](int i) -> const std::vector<Link>& {
        return i < n ? st.links[i] : st.clusterLinks[i - n];
    };
    st.gatherStart.assign(n + nc + 1, 0);
    for (int i = 0; i < n + nc; ++i) {
        st.gatherStart[i + 1] = st.gatherStart[i] + static_cast<std::int64_t>(listOf(i).size());
    }
    // All of it is rewritten below: a larger array starts empty (the old one
    // goes first, nothing is copied) with an eighth to spare for the next
    // rebuilds; a solve trims it at its end.
    const auto need = static_cast<std::size_t>(st.gatherStart[n + nc]);
    if (need > st.gatherLinks.capacity()) {
        st.gatherLinks = {};
        st.gatherLinks.reserve(need + need / 8);
    }
    st.gatherLinks.resize(need);
    arena.execute([&] {
        tbb::parallel_for(
            tbb::blocked_range<int>(0, n + nc, 256), [&](const tbb::blocked_range<int>& range) {
                for (int i = range.begin(); i < range.end(); ++i) {
                    SolverState::GatherLink* out = st.gatherLinks.data() + st.gatherStart[i];
                    for (const Link& l : listOf(i)) {
                        *out++ = {l.source, l.formFactor * l.visibility};
                    }
                }
            });
    });
    st.gatherStale = false;
}

}  // namespace

// Below this many links a sweep runs on the calling thread: starting the
// parallel loops costs more than they save. On this machine (2 cores) the
// sweeps of a Cornell-box light update (88k links) took 1.7 ms serial against
// 2.5 ms in parallel, FE on the 5,510-face box (239k) 6.6 ms against 7.5, and
// at 365k-765k links (bench_scale, 10k faces) both were about the same.
constexpr std::int64_t kSerialSweepLinks = 500000;

bool sweepsInOrder(const SolverState& s) {
    return static_cast<std::int64_t>(s.gatherLinks.size()) < kSerialSweepLinks;
}

double gatherSweep(SolverState& st, tbb::task_arena& arena, bool gaussSeidel) {
    const int n = static_cast<int>(st.elements.size());
    const int nc = static_cast<int>(st.clusters.size());
    // New elements (AR's Intersection splits nodes before any link changes)
    // move the clusters' receiver slots: rebuild then too.
    if (st.gatherStale || st.gatherStart.size() != size_t(n + nc + 1)) {
        buildGatherLinks(st, arena);
    }
    std::vector<SweepChange> change(st.numRoots);
    // The sources' radiosities side by side, in float: the links read them
    // in no particular order, and whole elements (or doubles) would crowd
    // them out of cache. Padded to four floats: a link is one aligned load
    // and one multiply-add, its sum in float (over N links off by about
    // sqrt(N) x 6e-8 of it, 6e-6 at 10,000 links, against the sweeps'
    // tolerance of 1e-4). An FE update of the Cornell box 8% faster than
    // with the sums in double (3% with the padding alone).
    // b[e] is element e's, b[~c] = b[-1 - c] cluster c's.
    using Rgb4f = Eigen::Array4f;
    thread_local std::vector<Rgb4f, Eigen::aligned_allocator<Rgb4f>> radiosity;
    radiosity.resize(nc + n);
    Rgb4f* b = radiosity.data() + nc;
    auto padded = [](const Rgb& v) { return Rgb4f(float(v[0]), float(v[1]), float(v[2]), 0.0f); };
    auto gather = [&st, b](int i) {
        const SolverState::GatherLink* l = st.gatherLinks.data() + st.gatherStart[i];
        const SolverState::GatherLink* end = st.gatherLinks.data() + st.gatherStart[i + 1];
        // Two sums, the even and the odd links: one add's latency per two
        // links instead of one.
        Rgb4f g = Rgb4f::Zero(), g2 = Rgb4f::Zero();
        for (; end - l >= 2; l += 2) {
            g += l[0].weight * b[l[0].source];
            g2 += l[1].weight * b[l[1].source];
        }
        if (l != end) g += l->weight * b[l->source];
        g += g2;
        return Rgb(g[0], g[1], g[2]);
    };
    // What each element, then each cluster, gathers over its own links, and
    // what each cluster pushes down to the patches under it: its own and its
    // ancestors' gathered irradiance. (A thread_local is each thread's own:
    // the workers below must reach the caller's through a reference.)
    thread_local std::vector<Rgb> gatheredStore;
    std::vector<Rgb>& gathered = gatheredStore;
    gathered.resize(n + nc);
    std::vector<Rgb> above(nc);
    // Per position of clusterRoots: the root's power A * B after the push,
    // then its prefix sums (a cluster's roots are one range of them).
    thread_local std::vector<Rgb> rootPowerStore;
    std::vector<Rgb>& rootPower = rootPowerStore;
    rootPower.assign(nc > 0 ? st.clusterRoots.size() + 1 : 0, Rgb::Zero());
    // Each loop's iterations are independent: the serial and parallel sweeps
    // give the same numbers.
    const bool serial = sweepsInOrder(st);
    auto forRange = [serial](const tbb::blocked_range<int>& range, const auto& f) {
        if (serial) {
            f(range);
        } else {
            tbb::parallel_for(range, f);
        }
    };
    // Gauss-Seidel (serial sweeps only): each element gathers as push-pull
    // reaches it and its new radiosity is read from then on, by the rest of
    // its quadtree and the roots after it. The clusters gather first, from
    // the sweep's start. Same fixed point as Jacobi, in fewer sweeps.
    const bool inOrder = serial && gaussSeidel;
    auto gatheredNow = [&](int e) { return gather(e); };
    auto publishNow = [&](int e, const Rgb& radiosity) { b[e] = padded(radiosity); };
    auto gatheredBefore = [&](int e) -> const Rgb& { return gathered[e]; };
    auto publishLater = [](int, const Rgb&) {};
    auto sweep = [&] {
        forRange(tbb::blocked_range<int>(0, n + nc, 1024),
                 [&](const tbb::blocked_range<int>& range) {
                     for (int i = range.begin(); i < range.end(); ++i) {
                         if (i < n) {
                             b[i] = padded(st.elements[i].radiosity);
                         } else {
                             b[~(i - n)] = padded(st.clusters[i - n].radiosity);
                         }
                     }
                 });
        forRange(tbb::blocked_range<int>(inOrder ? n : 0, n + nc, 256),
                 [&](const tbb::blocked_range<int>& range) {
                     for (int i = range.begin(); i < range.end(); ++i) gathered[i] = gather(i);
                 });
        for (int c = 0; c < nc; ++c) {
            const int p = st.clusters[c].parent;
            above[c] = (p >= 0 ? above[p] : Rgb::Zero()) + gathered[n + c];
        }
        forRange(
            tbb::blocked_range<int>(0, st.numRoots, 16), [&](const tbb::blocked_range<int>& range) {
                for (int root = range.begin(); root < range.end(); ++root) {
                    const Rgb h = nc > 0 ? above[st.rootCluster[root]] : Rgb::Zero();
                    const Rgb br =
                        inOrder ? pushPull(st.elements, st.transportAdd, st.reflectedAdd,
                                           gatheredNow, publishNow, root, h, change[root])
                                : pushPull(st.elements, st.transportAdd, st.reflectedAdd,
                                           gatheredBefore, publishLater, root, h, change[root]);
                    if (nc > 0) {
                        rootPower[st.rootPosition[root] + 1] = st.elements[root].area * br;
                    }
                }
            });
        if (nc > 0) {
            // Cluster radiosity: the area mean of its roots'.
            for (size_t k = 1; k < rootPower.size(); ++k) rootPower[k] += rootPower[k - 1];
            forRange(tbb::blocked_range<int>(0, nc, 1024),
                     [&](const tbb::blocked_range<int>& range) {
                         for (int c = range.begin(); c < range.end(); ++c) {
                             Cluster& cl = st.clusters[c];
                             const Rgb p =
                                 rootPower[cl.firstRoot + cl.numRoots] - rootPower[cl.firstRoot];
                             cl.radiosity = cl.area > 0 ? Rgb(p / cl.area) : Rgb::Zero();
                         }
                     });
        }
    };
    if (serial) {
        sweep();
    } else {
        arena.execute(sweep);
    }
    double maxChange = 0, maxB = 0;
    for (const SweepChange& c : change) {
        maxChange = std::max(maxChange, c.change);
        maxB = std::max(maxB, c.radiosity);
    }
    return maxB > 0 ? maxChange / maxB : 0.0;
}

}  // namespace hirad
