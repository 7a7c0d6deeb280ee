// The cluster hierarchy above the root patches, and links to and from its
// clusters (Smits, Arvo, Greenberg, "A clustering algorithm for radiosity in
// complex environments", SIGGRAPH 1994; Sillion, "A unified hierarchical
// algorithm for global illumination with scattering volumes and object
// clusters", IEEE TVCG 1995). Clusters replace the all-pairs linking of the
// root patches: a solve starts from the top cluster's link to itself and
// refines it, so distant groups of patches exchange light over one link.
#pragma once

#include <vector>

#include "sampling.h"
#include "state.h"

namespace hirad {

// Whether a solve with these settings clusters a scene of numRoots root
// patches (Clustering::kAuto: above SolverSettings::autoClusterPatches()).
bool wantsClusters(const SolverSettings& settings, int numRoots);

// Builds s.clusters, clusterChildren, clusterRoots, clusterRootArea and
// rootCluster over the root patches s.elements[0, s.numRoots), with Embree's
// SAH builder; sets each cluster's geometry, reflectance and radiosity.
// Leaves them empty for fewer than two root patches.
void buildClusters(SolverState& s);

// A node's area (m^2), centroid, bounding radius about the centroid,
// radiosity and (clusters: largest) reflectance.
double nodeArea(const SolverState& s, int node);
Vec3 nodeCentroid(const SolverState& s, int node);
double nodeRadius(const SolverState& s, int node);
const Rgb& nodeRadiosity(const SolverState& s, int node);
const Rgbf& nodeReflectance(const SolverState& s, int node);

// The links along which a node gathers.
std::vector<Link>& nodeLinks(SolverState& s, int node);
const std::vector<Link>& nodeLinks(const SolverState& s, int node);

// Writes a node's children (node ids) to out (room for 32) and returns how
// many: a cluster's, an interior element's four, none for a leaf element.
int nodeChildren(const SolverState& s, int node, int* out);

// The node's projected area toward unit direction w (m^2), for one-sided
// patches: A max(0, n.w) for an element. For a cluster, the sum of its
// patches' A_i max(0, n_i.w) = (N.w + sum A_i |n_i.w|) / 2 with N = sum A_i
// n_i, the absolute part approximated by sqrt(A w^T (sum A_i n_i n_i^T) w):
// exact for one patch and for coplanar patches, never below the truth for
// the faces of a box (at most 73% above it).
double projectedArea(const SolverState& s, int node, const Vec3& w);

// How far the projected-area model of a node may be off: 0 for a patch or a
// cluster of coplanar patches, 1 - |N| / A otherwise (1 for a closed box).
double orientationUncertainty(const SolverState& s, int node);

// A link receiver <- source where either node (or both) is a cluster. Its
// form factor is the mean irradiance over the receiver's patches per unit
// source radiosity, by the projected areas toward each other's centroids:
// F = P_s(-w) P_r(w) / (pi d^2 A_r), w the unit vector from the receiver's
// centroid to the source's at distance d (the point form factor for two
// patches). receiverVariation and sourceVariation hold the relative
// uncertainty of that estimate (the kernel's spread over both spheres plus
// each side's orientationUncertainty), visibility the fraction of shadow rays
// between area-sampled points of their patches that arrive (horizon set when
// no sampled pair faced each other). A cluster's link to itself has F = 0
// and only refines. Returns false when the two cannot exchange light (a
// patch's plane has the other wholly behind it).
bool makeClusterLink(const SolverState& s, int receiver, int source, Link& out, RayCounter& rays);

// The kernel's relative spread between two nodes whose bounding spheres,
// radii summing to `radii`, are `distance` apart: ((d + r) / (d - r))^2 - 1,
// infinite when the spheres meet.
double sphereVariation(double distance, double radii);

// The visibility at a leaf's centre of the light that node `source` sends
// it: the kernel-weighted fraction of `samples` shadow rays that arrive (the
// kernel cos cos / r^2 at each ray's end). The ends are drawn in proportion
// to the light they send, light[e] per element (its area times its
// radiosity, or its change of emission, summed over channels): a cluster's
// root patch by rootLight (prefix sums of the roots' light over
// clusterRoots, as clusterRootArea), then down the patch's quadtree child by
// child (by area where all are dark), and uniformly on the leaf reached; an
// element source from its own quadtree. So dark and hidden parts draw none,
// where the link's own visibility averages over all of both nodes' patches
// alike. -1 when the source sends nothing or no sample faces the leaf.
// With overLeaf the rays start at stratified points over the leaf instead
// of its centre: its mean visibility, for a leaf that a shadow or another
// surface may cross.
double leafSourceVisibility(const SolverState& s, const Element& leaf, int source,
                            const std::vector<float>& light, const std::vector<double>& rootLight,
                            int samples, SplitMix64& rng, RayCounter& rays, bool overLeaf = false);

// Radiosity of every cluster from its children's (area mean), children
// first: after the patches' radiosities changed.
void pullClusters(SolverState& s);

}  // namespace hirad
