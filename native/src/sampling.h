// Deterministic sampling for the shadow rays of links, shared by the patch
// links (refine.cpp) and the cluster links (cluster.cpp).
#pragma once

#include <chrono>
#include <cstdint>
#include <utility>

namespace hirad {

// SplitMix64 (Steele, Lea, Flood 2014): a tiny, well-mixed deterministic RNG.
struct SplitMix64 {
    std::uint64_t x;
    std::uint64_t next() {
        std::uint64_t z = (x += 0x9E3779B97F4A7C15ull);
        z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
        z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
        return z ^ (z >> 31);
    }
    double uniform() { return (next() >> 11) * (1.0 / 9007199254740992.0); }
};

// Stratified N-rooks samples in [0,1)^2: one per row and column.
inline void nRooks(SplitMix64& rng, int n, double* s, double* t) {
    int perm[1024];
    for (int i = 0; i < n; ++i) perm[i] = i;
    // A uniform index in [0, i] by a multiply and shift (Lemire 2019), not
    // a division.
    for (int i = n - 1; i > 0; --i) {
        const auto j = static_cast<int>((unsigned __int128)(rng.next()) * unsigned(i + 1) >> 64);
        std::swap(perm[i], perm[j]);
    }
    for (int i = 0; i < n; ++i) {
        s[i] = (i + rng.uniform()) / n;
        t[i] = (perm[i] + rng.uniform()) / n;
    }
}

// Per-task tallies, added to the solver's atomics once per task.
struct RayCounter {
    std::int64_t count = 0;
    std::int64_t nanoseconds = 0;
};

// The jitter of the shadow rays of link receiver <- source: seeded by
// (seed, receiver, source), so results do not depend on threads or order;
// `salt` tells the kinds of links apart.
inline SplitMix64 linkRng(std::uint64_t seed, std::uint64_t salt, int receiver, int source) {
    SplitMix64 rng{seed * salt ^
                   (std::uint64_t(std::uint32_t(receiver)) << 32 | std::uint32_t(source))};
    rng.next();
    return rng;
}

// visibility.unblocked(origins, targets, n, open), counted and timed in rays.
template <class Visibility, class Vec>
void castShadowRays(const Visibility& visibility, const Vec* origins, const Vec* targets, int n,
                    std::uint8_t* open, RayCounter& rays) {
    rays.count += n;
    const auto t0 = std::chrono::steady_clock::now();
    visibility.unblocked(origins, targets, n, open);
    rays.nanoseconds +=
        std::chrono::duration_cast<std::chrono::nanoseconds>(std::chrono::steady_clock::now() - t0)
            .count();
}

}  // namespace hirad
