// Solver settings. Every field has a default that suits a Blender room scene.
#pragma once

#include <cstdint>
#include <string>

namespace hirad {

// Whether the solve builds a cluster hierarchy above the root patches
// (Smits, Arvo, Greenberg 1994; Sillion 1995) instead of linking every pair of
// root patches first. kAuto clusters scenes of more than autoClusterPatches()
// root patches.
enum class Clustering : std::uint8_t { kAuto = 0, kOff = 1, kOn = 2 };

struct SolverSettings {
    // BF refinement threshold, relative: a link is refined when the power it
    // carries, rho_r * B_s * F_rs * A_r, times its uncertainty (the relative
    // variation of the form factor across receiver or source, or 1 for a
    // partly blocked link), exceeds bfEpsilon times the scene's emitted power
    // sum(E * A). Scale-free. 0 means "refine every link down to minArea"
    // (a uniform mesh: the reference solution, quadratic cost).
    double bfEpsilon = 1e-3;

    // Smallest element area, scene units squared. 0 means automatic:
    // minAreaFraction() times the total area of all faces.
    double minArea = 0.0;

    // Shadow rays per link (jittered, stratified). 0 disables visibility
    // (everything sees everything: only for analytic tests).
    int visibilityRays = 16;

    // Cap on refinement passes interleaved with gather/push-pull.
    int maxIterations = 100;

    // Convergence: the largest radiosity change of a gather sweep, relative
    // to the largest radiosity, must fall below this.
    double tolerance = 1e-4;

    // Worker threads; 0 means all cores. Results do not depend on it.
    int threads = 0;

    // Seed of the jittered visibility samples. Same seed, same result.
    std::uint64_t seed = 1;

    // Cluster hierarchy above the root patches; see Clustering.
    Clustering clustering = Clustering::kAuto;

    // Throws InvalidInput naming the first setting out of range.
    void validate() const;

    static constexpr double minAreaFraction() { return 2e-5; }
    static constexpr int autoClusterPatches() { return 1000; }

    std::string ToString() const;
};

}  // namespace hirad
