// The shape of a light on its face (seed paper §3: the region R of
// Intersection(R, Q)). Two kinds: a polygon in the face's plane, and a raster
// coverage mask over the face's UV coordinates.
#pragma once

#include <array>
#include <memory>
#include <string>
#include <vector>

#include "hirad/types.h"

namespace hirad {

// The paper's three outcomes of Intersection(R, Q) for a quadtree node Q.
enum class Overlap { kDisjoint, kContained, kPartial };

class Region {
  public:
    virtual ~Region() = default;

    // area(R ∩ Q) / area(Q) in [0, 1] for a convex polygon Q of `count`
    // (3 or 4) corners lying in the face's plane, counter-clockwise around
    // the face normal. For a mask: the mean coverage over Q.
    virtual double coverage(const Vec3* corners, int count) const = 0;

    // Disjoint when coverage <= tol, contained when >= 1 - tol, else partial
    // (paper Fig. 5: Disjoint(R, Q), Contained(R, Q)). tol = 1e-9.
    Overlap classify(const Vec3* corners, int count) const;
    // The same for a coverage already computed.
    static Overlap classifyCoverage(double coverage);

    // The region's coverage at one point of the face's plane (the point is
    // projected onto it): for a polygon 1 inside (boundary included) and 0
    // outside; for a mask the value of the pixel under the point, border
    // pixels extended outward. The mean of coverageAt over Q is coverage(Q).
    virtual double coverageAt(const Vec3& point) const = 0;

    // R ∩ Q as convex polygons, for a region with sharp edges: calls
    // piece(context, corners, count) for each (world points on the region's
    // plane, wound as Q is, at most 16 corners) and returns true. A region
    // whose coverage varies inside (a mask) returns false and calls nothing.
    using PieceFn = void (*)(void* context, const Vec3* corners, int count);
    virtual bool forEachPiece(const Vec3* corners, int count, PieceFn piece, void* context) const {
        (void)corners, (void)count, (void)piece, (void)context;
        return false;
    }

    virtual std::string ToString() const = 0;
};

// Polygon region: any simple polygon (convex or concave, either winding)
// given as world points on or near the plane (planePoint, planeNormal); they
// are projected onto the plane. Parts outside the face are not clipped here:
// coverage() is only ever asked about nodes of the face. Coverage is exact:
// Sutherland-Hodgman clipping of Q against each triangle of R's ear-clipped
// triangulation, areas summed. Throws InvalidInput when the polygon has
// fewer than 3 points, a non-finite point, zero area, or self-intersects.
std::unique_ptr<Region> makePolygonRegion(const std::vector<Vec3>& polygon, const Vec3& planePoint,
                                          const Vec3& planeNormal);

// The triangles of a polygon region's triangulation (world points on the
// plane), for building the naive solution's geometry. Same checks as above.
std::vector<std::array<Vec3, 3>> triangulateRegionPolygon(const std::vector<Vec3>& polygon,
                                                          const Vec3& planePoint,
                                                          const Vec3& planeNormal);

// Mask region: coverage in [0, 1] over the face's UV space.
//   mask: H x W values, row-major, mask[i * W + j] covers u in [j/W, (j+1)/W],
//         v in [i/H, (i+1)/H] (row 0 is v = 0, Blender's bottom-row-first).
//   faceCorners / uvs: the face's corners (world, counter-clockwise) and the
//         UV of each; UVs outside [0, 1] clamp to the border pixels.
// Coverage of Q = mean of the mask over Q's footprint in UV (the UV map is
// affine per triangle of the face's fan triangulation, ear clipping for a concave face; a
// summed-area table gives box footprints in O(1); other footprints are integrated exactly pixel by
// pixel). Throws InvalidInput for H or W < 1, a size mismatch, a non-finite value or one outside
// [0, 1], or a degenerate UV triangle.
std::unique_ptr<Region> makeMaskRegion(const std::vector<float>& mask, int height, int width,
                                       const std::vector<Vec3>& faceCorners,
                                       const std::vector<Vec2>& uvs);

}  // namespace hirad
