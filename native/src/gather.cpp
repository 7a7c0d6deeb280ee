// Gather and push-pull (Hanrahan, Salzman, Aupperle 1991, §3, "Gather" and
// "PushPull"). One sweep is a Jacobi step of B = E + rho * F B over the
// hierarchy: every element gathers along its links from the previous
// radiosities, then each quadtree pushes gathered irradiance down to its
// leaves (B = E + rho * H there) and pulls area-weighted radiosity up.
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>

#include "state.h"

namespace hirad {

namespace {

// Returns the element's new radiosity; records the largest change of any
// leaf below it in maxChange.
Rgb pushPull(std::vector<Element>& elements, int e, const Rgb& above, double& maxChange) {
    Element& el = elements[e];
    const Rgb h = above + el.gathered;
    Rgb b;
    if (el.leaf()) {
        el.irradiance = el.transportScale * h;
        b = el.emission + el.reflectance * el.irradiance;
        maxChange = std::max(maxChange, (b - el.radiosity).abs().maxCoeff());
    } else {
        b = Rgb::Zero();
        Rgb emission = Rgb::Zero();
        const int first = el.firstChild;
        for (int c = first; c < first + 4; ++c) {
            const Rgb bc = pushPull(elements, c, h, maxChange);
            const double w = elements[c].area / el.area;
            b += w * bc;
            emission += w * elements[c].emission;
        }
        elements[e].emission = emission;
    }
    elements[e].radiosity = b;
    return b;
}

}  // namespace

double gatherSweep(SolverState& st, tbb::task_arena& arena) {
    const int n = static_cast<int>(st.elements.size());
    std::vector<double> change(st.numRoots, 0.0);
    // The sources' radiosities side by side: the links read them in no
    // particular order, and whole elements would crowd them out of cache.
    thread_local std::vector<Rgb> radiosity;
    radiosity.resize(n);
    for (int e = 0; e < n; ++e) radiosity[e] = st.elements[e].radiosity;
    const Rgb* b = radiosity.data();
    arena.execute([&] {
        tbb::parallel_for(
            tbb::blocked_range<int>(0, n, 256), [&](const tbb::blocked_range<int>& range) {
                for (int r = range.begin(); r < range.end(); ++r) {
                    Rgb g = Rgb::Zero();
                    for (const Link& l : st.links[r]) {
                        g += (double(l.formFactor) * double(l.visibility)) * b[l.source];
                    }
                    st.elements[r].gathered = g;
                }
            });
        tbb::parallel_for(tbb::blocked_range<int>(0, st.numRoots, 1),
                          [&](const tbb::blocked_range<int>& range) {
                              for (int root = range.begin(); root < range.end(); ++root) {
                                  double c = 0;
                                  pushPull(st.elements, root, Rgb::Zero(), c);
                                  change[root] = c;
                              }
                          });
    });
    double maxChange = 0, maxB = 0;
    for (int root = 0; root < st.numRoots; ++root) maxChange = std::max(maxChange, change[root]);
    for (const Element& e : st.elements) {
        if (e.leaf()) maxB = std::max(maxB, e.radiosity.maxCoeff());
    }
    return maxB > 0 ? maxChange / maxB : 0.0;
}

}  // namespace hirad
