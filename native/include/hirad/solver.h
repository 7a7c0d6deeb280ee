// Hierarchical radiosity solver (Hanrahan, Salzman, Aupperle, SIGGRAPH 1991).
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "hirad/regions.h"
#include "hirad/scene.h"
#include "hirad/settings.h"
#include "hirad/types.h"

namespace hirad {

struct SolverStats {
    std::int64_t inputFaces = 0;
    std::int64_t skippedFaces = 0;  // zero-area faces, never patches
    // Faces that another face covers in part or whole (a painting on a wall):
    // their covered part is cut away, and its area (scene units squared).
    std::int64_t coveredFaces = 0;
    double coveredArea = 0;
    std::int64_t rootPatches = 0;
    std::int64_t elements = 0;  // all quadtree nodes, roots included
    std::int64_t leaves = 0;
    std::int64_t links = 0;       // patch and cluster links
    std::int64_t clusters = 0;    // cluster nodes above the root patches (0: unclustered)
    std::int64_t rays = 0;        // shadow rays cast by the last solve
    std::int64_t iterations = 0;  // refinement passes
    std::int64_t sweeps = 0;      // gather + push-pull sweeps
    double seconds = 0;           // wall time of the last solve()
    double linkSeconds = 0;       // of which: form factors + visibility
    double gatherSeconds = 0;     // of which: gather + push-pull
    double rayCpuSeconds = 0;     // time in the ray caster, summed over threads
                                  // (rays / rayCpuSeconds = rays per second per core)
    double minArea = 0;           // the element area limit in force
    double lastChange = 0;        // relative radiosity change of the final sweep
    int threads = 0;
    // The last light update (add, remove, change); see Solver::addLight.
    double lastUpdateSeconds = 0;
    std::string lastUpdateMethod;
    std::int64_t elementsAdded = 0;  // by the last update
    std::int64_t linksAdded = 0;     // by the last update (net)
    // Memory, after the last solve or update: the element array and each
    // element's link-list header (allocated capacity), the links themselves,
    // and the peak resident set of the whole process (getrusage; inside
    // Blender that includes Blender).
    std::int64_t elementBytes = 0;
    // Of them, the light updates' kept visibilities of partly blocked links.
    std::int64_t visibilityCacheBytes = 0;
    std::int64_t linkBytes = 0;
    std::int64_t peakMemoryBytes = 0;
    std::string ToString() const;
};

// How a light update reaches the solution (seed paper §3).
enum class UpdateMethod {
    kNaive,  // rebuild from scratch with the lights as geometry: the ground truth
    kAR,     // adaptive refine of the source quadtree (§3.1, Fig. 5), then an incremental solve
    kFE,     // fractional emissivity on the existing nodes (§3.2), then an incremental solve
};

// "naive", "ar" or "fe" (any case); throws InvalidInput naming the method.
UpdateMethod parseUpdateMethod(const std::string& name);
std::string updateMethodName(UpdateMethod m);

struct LightInfo {
    int id = 0;
    int face = 0;
    std::string kind;  // "polygon" or "mask"
    Rgb emission = Rgb::Zero();
};

// One link as seen from outside (for tests and inspection): the receiver
// gathers F * V * B(source); each leaf then multiplies the total it gets
// through its chain of links by its transport correction (ElementInfo::
// transportScale, the leaf-resolution final gather) and by rho.
// Element ids index elementInfo().
struct LinkInfo {
    int receiver = 0;
    int source = 0;
    double formFactor = 0;  // F receiver <- source, unoccluded
    double visibility = 0;  // fraction of unblocked shadow rays, in [0, 1]
};

struct ElementInfo {
    int face = 0;     // input face
    int parent = -1;  // -1 for a root patch
    int level = 0;
    double area = 0;
    Vec3 centroid = Vec3::Zero();
    Vec3 normal = Vec3::Zero();
    Rgb radiosity = Rgb::Zero();
    Rgb emission = Rgb::Zero();
    bool leaf = true;
    Rgb transportScale = Rgb::Ones();  // leaves: leaf-resolution transport correction
    int numCorners = 3;                // 3 or 4
    Vec3 corners[4];                   // counter-clockwise around normal
};

class Solver;

// Prepared samples (Solver::samplePoints): points whose final gather is kept
// as weights, so that a light update refreshes them by a sparse product.
// Each sample keeps, per link that reaches it, the link's identity and the
// light it brought as a linear form of the radiosities it read (node,
// coefficient x visibility), and the exact-coverage light of the dynamic
// lights on element sources (light id, coefficient). radiance() then takes
// the current radiosities and emissions: a link still there keeps its
// weights; a new one (AR's refinement, a receiver split) is gathered from
// the point with its shadow rays, and so is a link to an element on whose
// face a light was added since (the new light's exact coverage, and rays
// drawn by the new light: a cluster source's keep theirs); a sample whose
// leaf split, or
// whose elements a fold removed, and every sample after a new solution
// (solve, naive) is gathered again whole. A point's own emission is always
// exact. Holds a pointer to its solver: destroy it first.
class SamplePoints {
  public:
    ~SamplePoints();
    SamplePoints(const SamplePoints&) = delete;
    SamplePoints& operator=(const SamplePoints&) = delete;

    // (K) outgoing radiance, emission included, refreshed first if the
    // solver changed since the last call.
    std::vector<Rgb> radiance();
    // Gathers every sample again from the current solution.
    void regather();
    int size() const;

    struct Stats {
        std::int64_t samples = 0;
        std::int64_t links = 0;       // link records over all samples
        std::int64_t terms = 0;       // (node, weight) pairs
        std::int64_t lightTerms = 0;  // (light, weight) pairs
        std::int64_t bytes = 0;       // memory held, allocated capacity
        // The last refresh: samples gathered whole, samples with some new
        // links (and how many links were gathered), its wall time.
        std::int64_t regathered = 0;
        std::int64_t relinked = 0;
        std::int64_t linksGathered = 0;
        double refreshSeconds = 0;
    };
    Stats stats() const;

  private:
    friend class Solver;
    struct Data;
    SamplePoints(const Solver& solver, std::unique_ptr<Data> data);
    void refresh(bool whole);
    const Solver* solver_;
    std::unique_ptr<Data> data_;
};

// Called between refinement passes on the calling thread with progress in
// [0, 1]; return false to cancel (solve() then throws Cancelled and the
// solver keeps its previous solution).
using ProgressCallback = std::function<bool(double)>;

class Solver {
  public:
    // Copies what it needs from the scene. Throws InvalidInput for bad
    // settings.
    Solver(const Scene& scene, const SolverSettings& settings = {});
    ~Solver();
    Solver(const Solver&) = delete;
    Solver& operator=(const Solver&) = delete;

    // Full hierarchical solve: link roots, then alternate gather/push-pull
    // sweeps with BF refinement until nothing refines and the change is under
    // tolerance (or maxIterations passes).
    void solve(const ProgressCallback& progress = {});
    bool solved() const;

    // Outgoing radiance (emission included) at world points on given faces.
    // Points off the face are clamped onto it. Throws InvalidInput for a bad
    // face id or a non-finite point. Smooth across elements and across faces
    // that share an edge and are nearly coplanar (irradiance is averaged at
    // vertices, then multiplied by each face's own reflectance). The emission
    // is exact at the point: the face's own plus each light's coverage there
    // (a polygon's edge stays sharp whatever the mesh; a mask gives its pixel).
    std::vector<Rgb> radiosityAt(const std::vector<int>& faces,
                                 const std::vector<Vec3>& points) const;

    // The same by a final gather: the reflected part is computed at each
    // point from the links that reach its leaf (its own, its ancestors' and
    // the clusters' above its root), each re-evaluated from the point: the
    // source's radiosity times the point's form factor to the source, times
    // the visibility of raysPerLink shadow rays from the point to the
    // source (-1: the solve's visibilityRays; 0: none, all unblocked; at
    // most 256). The emission is exact as in radiosityAt; the leaves'
    // transport correction is not applied (the gather is what it stands in
    // for). Deterministic for the solve's seed, whatever the threads.
    // Throws InvalidInput as radiosityAt does, or for raysPerLink out of
    // range.
    std::vector<Rgb> gatherAt(const std::vector<int>& faces, const std::vector<Vec3>& points,
                              int raysPerLink = -1) const;

    // The emission alone at the points, exact as in radiosityAt (the faces'
    // own plus each light's coverage there). Checked as radiosityAt.
    std::vector<Rgb> emissionAt(const std::vector<int>& faces,
                                const std::vector<Vec3>& points) const;

    // Prepared samples at the points (checked as gatherAt checks them),
    // gathered now; see SamplePoints. exactNewLights false: a light added
    // later reaches the samples through the radiosities alone (its mean
    // coverage of the sources' parts, the rays kept), a sparse product even
    // then: for sequences whose lights change at every frame; with
    // newLightShapes also by its exact coverage of each source (its shape
    // at the point), times the visibility the link's rays found when
    // gathered: still no rays (live previews).
    std::unique_ptr<SamplePoints> samplePoints(const std::vector<int>& faces,
                                               const std::vector<Vec3>& points,
                                               int raysPerLink = -1, bool exactNewLights = true,
                                               bool newLightShapes = false) const;

    // Area-weighted mean outgoing radiance per input face (F entries; skipped
    // faces get their emission). This and the other queries throw
    // std::logic_error before the first solve().
    std::vector<Rgb> faceRadiosity() const;

    // Per-vertex outgoing radiance of mesh `mesh`: the mean over the faces
    // using the vertex of the reconstruction there.
    std::vector<Rgb> vertexRadiosity(int mesh) const;

    // Dynamic lights (seed paper §3-4). A light adds emission (radiance,
    // Blender's color x strength) on the part of face `face` that its region
    // covers. Each call updates the current solution by `method` and returns
    // or changes nothing else; after any error the solver is unchanged.
    // A solve() must have happened first (naive may be the first call).
    //   polygon: world points on (or projected onto) the face's plane, any
    //   simple polygon, either winding; parts off the face are ignored.
    int addLight(int face, const std::vector<Vec3>& polygon, const Rgb& emission,
                 UpdateMethod method);
    //   mask: H x W row-major coverage in [0, 1], row 0 at v = 0; uvs: the UV
    //   of each corner of the face, in the face's corner order.
    int addMaskLight(int face, const std::vector<float>& mask, int height, int width,
                     const std::vector<Vec2>& uvs, const Rgb& emission, UpdateMethod method);
    void removeLight(int light, UpdateMethod method);
    void setLightEmission(int light, const Rgb& emission, UpdateMethod method);
    std::vector<LightInfo> lights() const;

    // Many edits, one update: every item is checked first (any error throws
    // and changes nothing), then the lights change and the solution is
    // updated once by `method` (one naive solve, or one incremental solve
    // over all the faces touched). Returns the ids of the added lights, in
    // order. An AR batch folds like one light: once all the lights it added or
    // changed are gone (see setFoldOnRemove).
    struct NewLight {
        int face = 0;
        std::vector<Vec3> polygon;  // a polygon light, or (when maskHeight > 0) ...
        std::vector<float> mask;    // ... a mask light: maskHeight x maskWidth values
        int maskHeight = 0, maskWidth = 0;
        std::vector<Vec2> uvs;
        Rgb emission = Rgb::Zero();
    };
    struct LightEdits {
        std::vector<NewLight> add;
        std::vector<int> remove;
        std::vector<std::pair<int, Rgb>> setEmission;
    };
    std::vector<int> editLights(const LightEdits& edits, UpdateMethod method);

    // AR option: the new light's links may also refine their receivers
    // (sharper new shadows, at a cost). Off by default, as in the paper.
    void setRefineReceivers(bool on);

    // Mesh folding (Shaw 1997): removing a light that AR refined for puts
    // the mesh back as it was before the light (its nodes and links go), if
    // no later AR update changed the mesh after it; else its refinement is
    // kept. Folding happens as soon as every later AR light is gone too. On
    // by default; off keeps every AR refinement (the mesh only grows).
    void setFoldOnRemove(bool on);

    // A light update corrects the leaves' transport (see ElementInfo::
    // transportScale) for the change on its own faces: the old light of
    // their links out, the new in, the other faces' part kept, at a cost
    // that does not grow with the lights already there. Unclustered scenes;
    // an update that may change other faces' links (clusters, receiver
    // splits, a fold of them) evaluates every face changed since the last
    // solve, as this does when off (the reference for tests). On by default.
    void setCorrectionByParts(bool on);
    // The bounced light's correction after a light update (unclustered
    // scenes): the leaf transport of the change of reflected radiosity at
    // leaf resolution, then sweeps again (see correctTransportForReflection).
    // kAuto (the default): AR updates, and FE ones after an AR one (its
    // correction kept as it was would stay when the light it corrects goes);
    // kOn: FE
    // updates too, with AR's fine reach for their emission's correction
    // (5 to 15 times FE's update time, the validation states 1.3-1.9% from
    // Cycles instead of 1.7-2.7%); kOff: none, FE at its coarse reach.
    enum class BounceCorrection { kAuto, kOn, kOff };
    void setBounceCorrection(BounceCorrection mode);

    const SolverStats& stats() const;
    const SolverSettings& settings() const;

    // Inspection.
    std::vector<ElementInfo> elementInfo() const;
    std::vector<LinkInfo> linkInfo() const;

    // Opaque: the state behind this interface (src/solver_impl.h).
    struct Impl;

  private:
    friend class SamplePoints;
    std::unique_ptr<Impl> impl_;
    void applyLightUpdate(const std::vector<int>& faces,
                          const std::vector<const struct LightRecord*>& refined,
                          UpdateMethod method, bool removed, const std::vector<int>& foldable);
    struct LightRecord makeLight(const NewLight& light, int id, const std::string& what) const;
    std::vector<int> editLightsAs(const LightEdits& edits, UpdateMethod method,
                                  const std::string& call);
    void checkOverlap(const struct LightRecord& light, const std::string& what) const;
    void checkLightCall(int face, const Rgb& emission, UpdateMethod method,
                        const std::string& what) const;
    int findLight(int light) const;
};

}  // namespace hirad
