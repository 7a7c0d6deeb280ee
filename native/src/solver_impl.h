// The Solver's state behind its interface, shared by solver.cpp and
// sample_points.cpp.
#pragma once

#include <limits>
#include <memory>
#include <string>
#include <vector>

#include "dynamic.h"
#include "reconstruct.h"
#include "state.h"

namespace hirad {

struct Solver::Impl {
    Scene scene;
    SolverSettings settings;
    std::vector<LightRecord> lights;
    int nextLightId = 0;
    bool refineReceivers = false;
    bool foldOnRemove = true;
    bool correctionByParts = true;
    Solver::BounceCorrection bounceCorrection = Solver::BounceCorrection::kAuto;
    // AR adds that can still be folded, oldest first (see setFoldOnRemove).
    std::vector<ArJournal> journals;
    bool hasLight(int id) const {
        for (const LightRecord& l : lights) {
            if (l.id == id) return true;
        }
        return false;
    }
    bool hasAnyLight(const std::vector<int>& ids) const {
        for (int id : ids) {
            if (hasLight(id)) return true;
        }
        return false;
    }
    std::unique_ptr<SolverState> state;
    std::unique_ptr<Reconstruction> reconstruction;
    // For prepared samples (SamplePoints): `revision` counts every change
    // of the solution, `generation` the new solutions (solve, naive), and
    // `folds` the folds since, which removed elements from `lowestFolded` on.
    std::uint64_t revision = 0;
    std::uint64_t generation = 0;
    std::uint64_t folds = 0;
    int lowestFolded = std::numeric_limits<int>::max();
    void newSolution() {
        ++revision, ++generation;
        folds = 0;
        lowestFolded = std::numeric_limits<int>::max();
    }
    SolverStats emptyStats;
    // One arena for the solver's lifetime: light updates take milliseconds,
    // and a new arena per call costs a noticeable part of that.
    mutable std::unique_ptr<tbb::task_arena> arena;
    tbb::task_arena& workers(int threads) const {
        if (!arena || arena->max_concurrency() != threads) {
            arena = std::make_unique<tbb::task_arena>(threads);
        }
        return *arena;
    }

    const SolverState& solvedState() const {
        if (!state) throw std::logic_error("hirad: call solve() first");
        return *state;
    }
};

// Throws InvalidInput naming the first bad query of `call`: counts that
// differ, an unknown face, a point that is not finite.
void checkPointQueries(const SolverState& st, const std::vector<int>& faces,
                       const std::vector<Vec3>& points, const std::string& call);

// The emission at x on face f evaluated exactly (the face's own plus every
// light's coverageAt there), not taken from the leaf. lightsOn[f]: the
// lights on face f.
Rgb emissionAt(const SolverState& st, const std::vector<std::vector<const LightRecord*>>& lightsOn,
               int f, const Vec3& x);

// The shadow rays a gather casts per link for raysPerLink (-1: the solve's
// visibilityRays); throws InvalidInput naming `call` outside [-1, 256].
int gatherRays(const SolverState& st, int raysPerLink, const std::string& call);

// Whether another face covers face f at x (covered.h): nothing there, no
// radiosity nor emission.
bool coveredAt(const SolverState& st, int f, const Vec3& x);

// The lights on each face.
std::vector<std::vector<const LightRecord*>> lightsByFace(const SolverState& st,
                                                          const std::vector<LightRecord>& lights);

}  // namespace hirad
