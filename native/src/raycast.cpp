// RayCaster (hirad/raycast.h): checks, and spreads packets of 16 rays over
// TBB; the packets are cast by visibility_embree.cpp (the one file that
// includes Embree).
#include "hirad/raycast.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <cmath>
#include <string>

#include "hirad/types.h"
#include "visibility.h"

namespace hirad {

namespace {

constexpr int kPacket = 16;
// Below this many rays one thread casts them all (a TBB dispatch costs more).
constexpr std::size_t kParallelMin = 4096;
// Packets per TBB task.
constexpr std::size_t kPacketsPerTask = 16;

}  // namespace

struct RayCaster::Impl {
    std::unique_ptr<RayPackets> packets;

    // Runs packet(start, count) over every packet of n rays, on `threads`
    // workers when n is large; every worker sets FTZ/DAZ.
    template <class Fn>
    void forPackets(std::size_t n, int threads, const Fn& packet) const {
        const std::size_t packets = (n + kPacket - 1) / kPacket;
        auto run = [&](std::size_t p0, std::size_t p1) {
            RayFpuScope fpu;
            for (std::size_t p = p0; p < p1; ++p) {
                const std::size_t start = p * kPacket;
                packet(start, int(std::min<std::size_t>(kPacket, n - start)));
            }
        };
        if (threads == 1 || n < kParallelMin) {
            run(0, packets);
            return;
        }
        tbb::task_arena arena(threads > 0 ? threads : tbb::task_arena::automatic);
        arena.execute([&] {
            tbb::parallel_for(
                tbb::blocked_range<std::size_t>(0, packets, kPacketsPerTask),
                [&](const tbb::blocked_range<std::size_t>& r) { run(r.begin(), r.end()); });
        });
    }
};

RayCaster::RayCaster(const std::vector<std::array<float, 3>>& vertices,
                     const std::vector<std::array<int, 3>>& triangles)
    : impl_(std::make_unique<Impl>()), numTriangles_(int(triangles.size())) {
    for (std::size_t v = 0; v < vertices.size(); ++v) {
        for (float c : vertices[v]) {
            if (!std::isfinite(c)) {
                throw InvalidInput("hirad: RayCaster vertex " + std::to_string(v) +
                                   " has a non-finite coordinate");
            }
        }
    }
    const long long nv = static_cast<long long>(vertices.size());
    for (std::size_t t = 0; t < triangles.size(); ++t) {
        for (int k : triangles[t]) {
            if (k < 0 || k >= nv) {
                throw InvalidInput("hirad: RayCaster triangle " + std::to_string(t) +
                                   " has vertex index " + std::to_string(k) + " outside [0, " +
                                   std::to_string(nv) + ")");
            }
        }
    }
    impl_->packets = makeEmbreeRayPackets(vertices, triangles);
}

RayCaster::~RayCaster() = default;

void RayCaster::occluded(const float* origins, const float* directions, float tNear,
                         const float* tFar, std::size_t n, std::uint8_t* out, int threads) const {
    if (n == 0) return;
    impl_->forPackets(n, threads, [&](std::size_t start, int count) {
        impl_->packets->occluded16(origins, directions, tNear, tFar, start, count, out);
    });
}

void RayCaster::intersect(const float* origins, const float* directions, float tNear,
                          const float* tFar, std::size_t n, float* tHit, std::int32_t* prim,
                          int threads) const {
    if (n == 0) return;
    impl_->forPackets(n, threads, [&](std::size_t start, int count) {
        impl_->packets->intersect16(origins, directions, tNear, tFar, start, count, tHit, prim);
    });
}

}  // namespace hirad
