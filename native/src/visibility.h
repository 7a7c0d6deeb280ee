// Ray-cast visibility between points, behind a small interface so the ray
// tracer can be swapped by touching one file (visibility_embree.cpp).
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <vector>

#include "hirad/types.h"

namespace hirad {

class Visibility {
  public:
    virtual ~Visibility() = default;

    // Number of segments origins[i] -> targets[i], i < n, that no triangle
    // blocks. Segment ends are used as given (callers offset them off their
    // surfaces). Thread safe.
    virtual int unblockedCount(const Vec3* origins, const Vec3* targets, int n) const = 0;

    // unblocked[i] = 1 when segment i is not blocked, else 0.
    virtual void unblocked(const Vec3* origins, const Vec3* targets, int n,
                           std::uint8_t* unblocked) const = 0;
};

// Builds the Embree scene over the given triangles (3 corners each).
std::unique_ptr<Visibility> makeEmbreeVisibility(const std::vector<std::array<Vec3, 3>>& triangles);

// Packets of up to 16 rays over an indexed triangle mesh, both sides of each
// triangle, for RayCaster (hirad/raycast.h). Rays [start, start + count),
// count <= 16, of arrays of 3 floats per ray (directions not necessarily
// unit), over t in [tNear, tFar[i]]. Thread safe.
class RayPackets {
  public:
    virtual ~RayPackets() = default;
    // out[i] = 1 when ray i hits a triangle within its interval, else 0.
    virtual void occluded16(const float* origins, const float* directions, float tNear,
                            const float* tFar, std::size_t start, int count,
                            std::uint8_t* out) const = 0;
    // tHit[i] / prim[i]: the nearest hit's t and triangle, or +inf / -1.
    virtual void intersect16(const float* origins, const float* directions, float tNear,
                             const float* tFar, std::size_t start, int count, float* tHit,
                             std::int32_t* prim) const = 0;
};

// vertices and triangles as RayCaster takes them (indices checked by it).
std::unique_ptr<RayPackets> makeEmbreeRayPackets(const std::vector<std::array<float, 3>>& vertices,
                                                 const std::vector<std::array<int, 3>>& triangles);

// A bounding volume hierarchy over axis-aligned boxes, built by Embree's SAH
// builder (rtcBuildBVH). nodes[0] is the root, and every node comes after its
// parent (preorder). Node k's children are items[first, first + count): an
// item >= 0 is a box index, an item < 0 is node ~item. Every box is the child
// of exactly one node; a node has 2 or more children (with one box the root
// holds it alone). Empty for no boxes.
struct BoxTree {
    struct Node {
        int first = 0;
        int count = 0;
    };
    std::vector<Node> nodes;
    std::vector<int> items;
};

// boxes: per box lower x, y, z then upper x, y, z (scene units). maxLeafSize
// in [1, 32]: the most boxes that may sit under one node side by side.
BoxTree buildBoxTree(const std::vector<std::array<float, 6>>& boxes, int maxLeafSize);

// Sets flush-to-zero / denormals-are-zero for the ray caster on this thread
// and restores the previous FPU mode when it goes out of scope, so the host
// (Python, Blender) never sees a changed mode.
class RayFpuScope {
  public:
    RayFpuScope();
    ~RayFpuScope();
    RayFpuScope(const RayFpuScope&) = delete;
    RayFpuScope& operator=(const RayFpuScope&) = delete;

  private:
    unsigned int saved_;
};

}  // namespace hirad
