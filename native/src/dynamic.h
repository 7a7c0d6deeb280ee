// Dynamic lights (seed paper: "Dynamic light sources in hierarchical
// radiosity", §3): the emission invariant, adaptive refine of the source
// quadtree, the incremental solve and the naive geometry.
#pragma once

#include <tbb/task_arena.h>

#include <functional>
#include <vector>

#include "patches.h"
#include "state.h"

namespace hirad {

// Sets the emission of every leaf of the given faces to the face's own
// emission plus, for each light on the face, coverage(leaf) x its emission.
// This is the invariant every update restores, so removing or changing a
// light is the same computation. Updates s.emittedPower (once, whatever the
// number of faces).
void setFacesEmission(SolverState& s, const std::vector<int>& faces,
                      const std::vector<LightRecord>& lights);

// The same for the leaves from element firstNew on (children made since the
// last call): after a split only they change, the parents take the area mean
// of their children at the next pull.
void setNewLeavesEmission(SolverState& s, int firstNew, const std::vector<LightRecord>& lights);

// Refreshes the radiosity of the given faces' elements from their emission
// and last gathered irradiance (B = E + rho * H at leaves, area-weighted
// above), and the clusters', without a gather: what the oracle needs after
// the emission changed.
void pullFacesRadiosity(SolverState& s, const std::vector<int>& faces);

// Recomputes s.emittedPower from the leaves.
void updateEmittedPower(SolverState& s);

// Adaptive refine (§3.1, Fig. 5): Intersection(R, Q) over the face's
// quadtrees; partially covered leaves are split down to the minimum element
// area. Flags in s.refineSource (adding to flags already there) the sources
// whose links the oracle may refine next: kRefineBoth for the nodes the
// light partly covers and the nodes created; kRefineReceiverOnly for the
// nodes it covers wholly (their form factors are exact whatever they emit,
// so only the receivers may gain; used when receivers may split). Returns
// the number of elements created.
int refineForLight(SolverState& s, const LightRecord& light);

// Incremental solve after emission changed on `faces`: Jacobi sweeps from the
// current radiosities (the delta propagates through the existing links).
// With refineSources, links from the sources flagged by refineForLight
// refine first by the BF oracle (AR: only the source side, unless
// refineReceivers). Clears s.refineSource. Unless coarseCorrection (FE), the
// faces get the fine leaf-resolution correction from now on (see
// correctTransportForEmission). alongsideSweeps, when given, runs in the
// arena while the sweeps run (they are serial below kSerialSweepLinks, and
// leave a core free): work that reads neither radiosity nor irradiance.
// correction, when given, is the + pass of the update's transport
// correction (its - pass ran before the update changed anything); without
// it the correction is evaluated whole.
void incrementalSolve(SolverState& s, tbb::task_arena& arena, const std::vector<int>& faces,
                      bool refineSources, bool refineReceivers,
                      const std::vector<LightRecord>& lights, bool coarseCorrection = false,
                      const std::function<void()>& alongsideSweeps = {},
                      const TransportUpdate* correction = nullptr);

// Mesh folding (Shaw 1997, "Hierarchical radiosity for dynamic
// environments"): an empty journal for the AR lights `lights` (the ones an
// update adds) on the current mesh; point s.journal at it while their
// refinement runs.
ArJournal beginJournal(const SolverState& s, const std::vector<int>& lights);

// Puts the mesh back as it was when journal j began: the old receivers' link
// lists, the element prefix, leaves for the nodes split since; the faces
// whose leaves came back get their emission invariant again. Radiosities are
// left for the sweeps that follow. Returns the elements that are leaves
// again.
std::vector<int> foldJournal(SolverState& s, ArJournal& j, const std::vector<LightRecord>& lights);

// Naive: the root patches of face f split along the light polygons' edges,
// so each lies wholly inside or outside every light (convex pieces, fan
// triangulated). Returns false when the face has zero area.
bool naiveFacePatches(const Scene& scene, int f, const std::vector<LightRecord>& lights,
                      std::vector<RootPatch>& out);

}  // namespace hirad
