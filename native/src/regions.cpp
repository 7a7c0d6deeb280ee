// Light regions on a face: the region R of the seed paper's Intersection(R, Q)
// (§3.1, Fig. 5: Disjoint(R, Q), Contained(R, Q)) and the overlap fraction that
// fractional emissivity assigns to a node (§3.2), computed by Sutherland-Hodgman
// clipping (Sutherland and Hodgman 1974, "Reentrant polygon clipping", CACM 17(1),
// the paper's reference [5]). Concave polygons are ear-clipped (Meisters 1975,
// "Polygons have ears") so that every clip is convex against convex.
#include "hirad/regions.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <sstream>
#include <utility>

namespace hirad {

Overlap Region::classify(const Vec3* corners, int count) const {
    return classifyCoverage(coverage(corners, count));
}

Overlap Region::classifyCoverage(double c) {
    // Seed paper Fig. 5. The tolerance absorbs the rounding of summed clip
    // areas, so a node exactly equal to (or exactly beside) a light classifies
    // as contained (disjoint) rather than partial.
    constexpr double kTol = 1e-9;
    if (c <= kTol) return Overlap::kDisjoint;
    if (c >= 1 - kTol) return Overlap::kContained;
    return Overlap::kPartial;
}

namespace {

// Lengths and areas below kRelTol times the input's extent (squared) count as zero.
constexpr double kRelTol = 1e-12;
// A quadtree node has 3 or 4 corners; a few more are accepted.
constexpr int kMaxQueryCorners = 8;
// Convex pieces of a mask's face are kept small so that a clipped node fits a Poly2.
constexpr int kMaxPieceCorners = 16;
constexpr int kPolyCapacity = 64;

// A small polygon on the stack: clipping runs once per quadtree node and per
// pixel, and must not allocate. Convex clipping adds at most one corner per
// clip line, so kMaxQueryCorners + kMaxPieceCorners + 4 pixel lines fit.
struct Poly2 {
    std::array<Vec2, kPolyCapacity> p;
    int n = 0;
    void push(const Vec2& q) {
        if (n < kPolyCapacity) p[n++] = q;
    }
};

struct Box2 {
    Vec2 lo, hi;
    double area() const { return (hi - lo).prod(); }
    bool contains(const Vec2& x, double tol) const {
        return x.x() >= lo.x() - tol && x.x() <= hi.x() + tol && x.y() >= lo.y() - tol &&
               x.y() <= hi.y() + tol;
    }
    bool disjoint(const Box2& o) const {
        return hi.x() < o.lo.x() || o.hi.x() < lo.x() || hi.y() < o.lo.y() || o.hi.y() < lo.y();
    }
};

Box2 boxOf(const Vec2* p, int n) {
    Box2 b{p[0], p[0]};
    for (int i = 1; i < n; ++i) {
        b.lo = b.lo.cwiseMin(p[i]);
        b.hi = b.hi.cwiseMax(p[i]);
    }
    return b;
}

double cross2(const Vec2& a, const Vec2& b, const Vec2& c) {
    return (b - a).x() * (c - a).y() - (b - a).y() * (c - a).x();
}

// Shoelace area, positive for counter-clockwise; relative to p[0] so that far
// coordinates (pixels of a big mask, a light far from the plane point) keep digits.
double signedArea(const Vec2* p, int n) {
    double s = 0;
    for (int i = 1; i + 1 < n; ++i) s += cross2(p[0], p[i], p[i + 1]);
    return 0.5 * s;
}

bool finite(const Vec3& p) { return p.allFinite(); }

// One Sutherland-Hodgman stage: keeps the part of `in` where side(p) >= 0
// (side affine in p). With axis >= 0 the cut points get coordinate `axis`
// set to exactly `at`, so that neighbouring pixel pieces share their edges.
template <class Side>
void clipStage(const Poly2& in, Side side, Poly2& out, int axis = -1, double at = 0) {
    out.n = 0;
    if (in.n == 0) return;
    auto cut = [&](const Vec2& a, const Vec2& b, double sa, double sb) {
        Vec2 x = a + (b - a) * (sa / (sa - sb));
        if (axis >= 0) x[axis] = at;
        out.push(x);
    };
    const Vec2* prev = &in.p[in.n - 1];
    double sp = side(*prev);
    for (int i = 0; i < in.n; ++i) {
        const Vec2& cur = in.p[i];
        const double sc = side(cur);
        if (sc >= 0) {
            if (sp < 0 && sc > 0) cut(*prev, cur, sp, sc);
            out.push(cur);
        } else if (sp > 0) {
            cut(*prev, cur, sp, sc);
        }
        prev = &cur;
        sp = sc;
    }
}

// The part of `in` with coordinate `axis` <= at (below) or >= at (!below).
void clipAxis(const Poly2& in, int axis, double at, bool below, Poly2& out) {
    const auto under = [&](const Vec2& p) { return at - p[axis]; };
    const auto over = [&](const Vec2& p) { return p[axis] - at; };
    if (below) {
        clipStage(in, under, out, axis, at);
    } else {
        clipStage(in, over, out, axis, at);
    }
}

// `subject` clipped against the convex polygon `clip` (counter-clockwise).
void clipConvex(const Poly2& subject, const Vec2* clip, int m, Poly2& out) {
    Poly2 tmp;
    const Poly2* src = &subject;
    Poly2* dst = (m % 2 == 1) ? &out : &tmp;  // the last stage writes `out`
    for (int k = 0; k < m; ++k) {
        const Vec2 a = clip[k], b = clip[(k + 1) % m];
        const auto inside = [&](const Vec2& p) { return cross2(a, b, p); };
        clipStage(*src, inside, *dst);
        if (dst->n < 3) {
            out.n = 0;
            return;
        }
        src = dst;
        dst = (dst == &out) ? &tmp : &out;
    }
}

// Orthonormal frame of a plane: 2D coordinates (u, v) with u x v = n, so
// counter-clockwise in 2D is counter-clockwise around n.
// How far x lies outside a convex counter-clockwise polygon: the largest
// signed distance to an edge line (<= 0 inside).
double distanceOutside(const std::vector<Vec2>& poly, const Vec2& x) {
    double worst = -std::numeric_limits<double>::infinity();
    const size_t n = poly.size();
    for (size_t k = 0; k < n; ++k) {
        const Vec2 e = poly[(k + 1) % n] - poly[k];
        const double len = e.norm();
        if (!(len > 0)) continue;
        worst = std::max(worst, -(e.x() * (x - poly[k]).y() - e.y() * (x - poly[k]).x()) / len);
    }
    return worst;
}

struct Frame {
    Vec3 origin, u, v, n;
    Vec2 to2(const Vec3& p) const {
        const Vec3 d = p - origin;
        return Vec2(d.dot(u), d.dot(v));
    }
    Vec3 to3(const Vec2& q) const { return origin + q.x() * u + q.y() * v; }
};

Frame makeFrame(const Vec3& origin, const Vec3& normal) {
    Frame f;
    f.n = normal.normalized();
    f.u = f.n.unitOrthogonal();
    f.v = f.n.cross(f.u);
    f.origin = origin;
    return f;
}

// Q's corners in the frame's 2D coordinates; returns |area(Q)|.
double projectQuery(const Frame& frame, const Vec3* corners, int count, Poly2& q) {
    if (corners == nullptr || count < 3 || count > kMaxQueryCorners) {
        throw InvalidInput("hirad: Region::coverage needs 3 to " +
                           std::to_string(kMaxQueryCorners) + " corners, got " +
                           std::to_string(count));
    }
    q.n = 0;
    for (int i = 0; i < count; ++i) q.push(frame.to2(corners[i]));
    return std::abs(signedArea(q.p.data(), q.n));
}

double extentOf(const std::vector<Vec2>& p) {
    const Box2 b = boxOf(p.data(), static_cast<int>(p.size()));
    return (b.hi - b.lo).norm();
}

// Ear clipping (Meisters 1975) of a counter-clockwise polygon; returns index
// triples, counter-clockwise. Flat corners (collinear neighbours) are never
// ear tips. If rounding leaves no clean ear, a flat corner is dropped or the
// most convex corner is clipped, so the loop always ends.
std::vector<std::array<int, 3>> earClip(const std::vector<Vec2>& q, double extent) {
    const double flat = kRelTol * extent * extent;
    std::vector<int> idx(q.size());
    for (size_t i = 0; i < idx.size(); ++i) idx[i] = static_cast<int>(i);
    std::vector<std::array<int, 3>> tris;
    auto inTriangle = [&](const Vec2& p, const Vec2& a, const Vec2& b, const Vec2& c) {
        return cross2(a, b, p) >= 0 && cross2(b, c, p) >= 0 && cross2(c, a, p) >= 0;
    };
    size_t start = 0;
    while (idx.size() > 3) {
        const size_t m = idx.size();
        int ear = -1;
        for (size_t s = 0; s < m && ear < 0; ++s) {
            const size_t i = (start + s) % m;
            const int a = idx[(i + m - 1) % m], b = idx[i], c = idx[(i + 1) % m];
            if (cross2(q[a], q[b], q[c]) <= flat) continue;  // reflex or flat
            bool empty = true;
            for (int k : idx) {
                if (k != a && k != b && k != c && inTriangle(q[k], q[a], q[b], q[c])) {
                    empty = false;
                    break;
                }
            }
            if (empty) ear = static_cast<int>(i);
        }
        bool emit = true;
        if (ear < 0) {
            double best = -std::numeric_limits<double>::infinity();
            for (size_t i = 0; i < m; ++i) {
                const double c = cross2(q[idx[(i + m - 1) % m]], q[idx[i]], q[idx[(i + 1) % m]]);
                if (std::abs(c) <= flat) {
                    ear = static_cast<int>(i);
                    emit = false;
                    break;
                }
                if (c > best) {
                    best = c;
                    ear = static_cast<int>(i);
                }
            }
        }
        const size_t i = static_cast<size_t>(ear);
        if (emit) tris.push_back({idx[(i + m - 1) % m], idx[i], idx[(i + 1) % m]});
        idx.erase(idx.begin() + ear);
        start = i % idx.size();  // continue here: O(n^2) for typical polygons
    }
    if (cross2(q[idx[0]], q[idx[1]], q[idx[2]]) > flat) tris.push_back({idx[0], idx[1], idx[2]});
    return tris;
}

// Signed orientation of c against the line a-b, snapped to 0 within `tol` (a distance).
int orient(const Vec2& a, const Vec2& b, const Vec2& c, double tol) {
    const double o = cross2(a, b, c);
    if (std::abs(o) <= tol * (b - a).norm()) return 0;
    return o > 0 ? 1 : -1;
}

bool onSegment(const Vec2& a, const Vec2& b, const Vec2& p, double tol) {
    return p.x() >= std::min(a.x(), b.x()) - tol && p.x() <= std::max(a.x(), b.x()) + tol &&
           p.y() >= std::min(a.y(), b.y()) - tol && p.y() <= std::max(a.y(), b.y()) + tol;
}

// Closed segments a-b and c-d meet (crossing, touching or overlapping).
bool segmentsMeet(const Vec2& a, const Vec2& b, const Vec2& c, const Vec2& d, double tol) {
    const int o1 = orient(c, d, a, tol), o2 = orient(c, d, b, tol);
    const int o3 = orient(a, b, c, tol), o4 = orient(a, b, d, tol);
    if (o1 * o2 < 0 && o3 * o4 < 0) return true;
    return (o1 == 0 && onSegment(c, d, a, tol)) || (o2 == 0 && onSegment(c, d, b, tol)) ||
           (o3 == 0 && onSegment(a, b, c, tol)) || (o4 == 0 && onSegment(a, b, d, tol));
}

// Throws unless the closed polygon is simple: no two non-adjacent edges meet
// and no edge doubles back along its neighbour. O(n^2) pairs; lights have few points.
void checkSimple(const std::vector<Vec2>& p, double extent) {
    const int n = static_cast<int>(p.size());
    const double tol = kRelTol * extent;
    for (int i = 0; i < n; ++i) {
        const Vec2 &a = p[i], &b = p[(i + 1) % n], &c = p[(i + 2) % n];
        if (orient(a, b, c, tol) == 0 && (b - a).dot(c - b) < 0) {
            throw InvalidInput("hirad: light polygon self-intersects (it doubles back at point " +
                               std::to_string((i + 1) % n) + ")");
        }
        for (int j = i + 2; j < n; ++j) {
            if (i == 0 && j == n - 1) continue;  // adjacent through the closing edge
            if (segmentsMeet(a, b, p[j], p[(j + 1) % n], tol)) {
                throw InvalidInput("hirad: light polygon self-intersects (edges " +
                                   std::to_string(i) + " and " + std::to_string(j) + ")");
            }
        }
    }
}

// A light polygon projected onto its plane: 2D points (counter-clockwise,
// without repeated or collinear points) and their ear-clipped triangles.
struct PlanarPolygon {
    Frame frame;
    std::vector<Vec2> points;
    std::vector<std::array<int, 3>> triangles;
    double area = 0;
    int inputPoints = 0;
};

PlanarPolygon preparePolygon(const std::vector<Vec3>& polygon, const Vec3& planePoint,
                             const Vec3& planeNormal) {
    const int n = static_cast<int>(polygon.size());
    if (n < 3) {
        throw InvalidInput("hirad: light polygon has " + std::to_string(n) +
                           " points, needs at least 3");
    }
    for (int i = 0; i < n; ++i) {
        if (!finite(polygon[i])) {
            throw InvalidInput("hirad: light polygon point " + std::to_string(i) +
                               " is not finite");
        }
    }
    if (!finite(planePoint) || !finite(planeNormal)) {
        throw InvalidInput("hirad: light polygon's plane point or normal is not finite");
    }
    const double nn = planeNormal.norm();
    if (!(nn > 0) || !std::isfinite(nn)) {
        throw InvalidInput("hirad: light polygon's plane normal is zero");
    }
    PlanarPolygon out;
    out.inputPoints = n;
    const Vec3 unit = planeNormal / nn;
    const Vec3 origin = polygon[0] - (polygon[0] - planePoint).dot(unit) * unit;
    out.frame = makeFrame(origin, unit);

    std::vector<Vec2> q(n);
    for (int i = 0; i < n; ++i) q[i] = out.frame.to2(polygon[i]);  // projects onto the plane
    const double extent = extentOf(q);
    // Repeated points (a closing copy of the first, say) make zero-length edges.
    std::vector<Vec2> p;
    for (const Vec2& x : q) {
        if (p.empty() || (x - p.back()).norm() > kRelTol * extent) p.push_back(x);
    }
    while (p.size() > 1 && (p.back() - p.front()).norm() <= kRelTol * extent) p.pop_back();
    const double area = p.size() < 3 ? 0 : signedArea(p.data(), static_cast<int>(p.size()));
    if (!(std::abs(area) > kRelTol * extent * extent)) {
        throw InvalidInput("hirad: light polygon has zero area in its plane");
    }
    checkSimple(p, extent);
    if (area < 0) std::reverse(p.begin(), p.end());

    // Collinear points add nothing to the region; removing them keeps ears clean.
    bool removed = true;
    while (removed && p.size() > 3) {
        removed = false;
        for (size_t i = 0; i < p.size() && p.size() > 3; ++i) {
            const Vec2 &a = p[(i + p.size() - 1) % p.size()], &b = p[i], &c = p[(i + 1) % p.size()];
            if (orient(a, c, b, kRelTol * extent) == 0) {
                p.erase(p.begin() + static_cast<std::ptrdiff_t>(i));
                removed = true;
                break;
            }
        }
    }
    out.area = std::abs(area);
    out.triangles = earClip(p, extent);
    out.points = std::move(p);
    return out;
}

std::string vecString(const Vec3& v) {
    std::ostringstream s;
    s << "[" << v.x() << ", " << v.y() << ", " << v.z() << "]";
    return s.str();
}

class PolygonRegion final : public Region {
  public:
    explicit PolygonRegion(PlanarPolygon poly) : poly_(std::move(poly)) {
        for (const auto& t : poly_.triangles) {
            Triangle tri;
            for (int k = 0; k < 3; ++k) tri.p[k] = poly_.points[t[k]];
            tri.box = boxOf(tri.p.data(), 3);
            triangles_.push_back(tri);
        }
        box_ = boxOf(poly_.points.data(), static_cast<int>(poly_.points.size()));
        extent_ = extentOf(poly_.points);
        tol_ = kRelTol * extent_;
    }

    // Exact area(R ∩ Q) / area(Q): Q clipped against each of R's triangles
    // (seed paper §3.2 by Sutherland-Hodgman); 0 for a Q of zero area.
    double coverage(const Vec3* corners, int count) const override {
        Poly2 q;
        const double areaQ = projectQuery(poly_.frame, corners, count, q);
        if (!(areaQ > 0)) return 0;
        const Box2 qb = boxOf(q.p.data(), q.n);
        if (qb.disjoint(box_)) return 0;
        double inside = 0;
        Poly2 piece;
        for (const Triangle& t : triangles_) {
            if (qb.disjoint(t.box)) continue;
            clipConvex(q, t.p.data(), 3, piece);
            if (piece.n >= 3) inside += std::abs(signedArea(piece.p.data(), piece.n));
        }
        return std::clamp(inside / areaQ, 0.0, 1.0);
    }

    // Q clipped against each of R's triangles, the pieces mapped back to the
    // region's plane and wound as Q.
    bool forEachPiece(const Vec3* corners, int count, PieceFn fn, void* context) const override {
        Poly2 q;
        const double areaQ = projectQuery(poly_.frame, corners, count, q);
        if (!(areaQ > 0)) return true;
        const Box2 qb = boxOf(q.p.data(), q.n);
        if (qb.disjoint(box_)) return true;
        const bool ccw = signedArea(q.p.data(), q.n) > 0;
        Poly2 piece;
        std::array<Vec3, kMaxPieceCorners> world;
        for (const Triangle& t : triangles_) {
            if (qb.disjoint(t.box)) continue;
            clipConvex(q, t.p.data(), 3, piece);
            if (piece.n < 3 || piece.n > kMaxPieceCorners) continue;
            const double a = signedArea(piece.p.data(), piece.n);
            if (!(std::abs(a) > 0)) continue;
            const bool same = (a > 0) == ccw;
            for (int k = 0; k < piece.n; ++k) {
                world[k] = poly_.frame.to3(piece.p[same ? k : piece.n - 1 - k]);
            }
            fn(context, world.data(), piece.n);
        }
        return true;
    }

    double coverageAt(const Vec3& point) const override {
        const Vec2 x = poly_.frame.to2(point);
        if (!box_.contains(x, tol_)) return 0;
        for (const Triangle& t : triangles_) {
            if (!t.box.contains(x, tol_)) continue;
            // Counter-clockwise or clockwise: inside when the three edge tests agree.
            const double a = cross2(t.p[0], t.p[1], x), b = cross2(t.p[1], t.p[2], x),
                         c = cross2(t.p[2], t.p[0], x);
            const double edgeTol = tol_ * extent_;
            if ((a >= -edgeTol && b >= -edgeTol && c >= -edgeTol) ||
                (a <= edgeTol && b <= edgeTol && c <= edgeTol)) {
                return 1;
            }
        }
        return 0;
    }

    std::string ToString() const override {
        std::ostringstream s;
        s << "PolygonRegion(points=" << poly_.inputPoints << ", corners=" << poly_.points.size()
          << ", triangles=" << triangles_.size() << ", area=" << poly_.area
          << ", origin=" << vecString(poly_.frame.origin) << ", normal=" << vecString(poly_.frame.n)
          << ")";
        return s.str();
    }

  private:
    struct Triangle {
        std::array<Vec2, 3> p;
        Box2 box;
    };
    PlanarPolygon poly_;
    std::vector<Triangle> triangles_;
    Box2 box_;
    double extent_ = 0;
    double tol_ = 0;  // lengths below it count as zero
};

// Mask values are summed as integers in units of 2^-32, so that box sums of
// the summed-area table are exact whatever the table's size: a node far from
// the table's origin still gets coverage exactly 1 inside an all-ones area.
constexpr double kMaskScale = 4294967296.0;  // 2^32
constexpr int64_t kMaxMaskPixels = int64_t{1} << 30;
// UVs come from Blender as float32: an axis-aligned face's UVs are then a box
// only to about 1e-7 of the map, and its fan triangles' affine maps agree to
// about that times the mask's size in pixels. A footprint filling its bounding
// box to kBoxTol is integrated as that box (the value differs by at most kBoxTol
// of the footprint's mean), and fan triangles whose maps agree to kUvTol of the
// mask's pixel extent merge into one piece (so that nodes map to boxes): both
// far below a pixel, where the pixel-by-pixel path costs a face's whole
// boundary of cells per query.
constexpr double kBoxTol = 1e-6;
// Masks up to this many pixels a side get the moment tables of MaskRegion::edgeIntegral
// (2 x 8 bytes a pixel more); a moment sums at most 2^12 x 2^12 x 2^32 = 2^56.
constexpr int kMaxEdgeTableSide = 4096;
constexpr double kUvTol = 1e-6;

class MaskRegion final : public Region {
  public:
    // A convex part of the face on which world -> pixel is one affine map.
    struct Piece {
        std::vector<Vec2> poly;  // world 2D, counter-clockwise
        Box2 box;
        Eigen::Matrix2d pixelFromWorld;
        Vec2 offset;  // pixel = pixelFromWorld * world + offset
    };

    MaskRegion(const std::vector<float>& mask, int height, int width, Frame frame,
               std::vector<Piece> pieces, int numCorners)
        : h_(height),
          w_(width),
          mask_(mask),
          frame_(frame),
          pieces_(std::move(pieces)),
          numCorners_(numCorners),
          sat_(static_cast<size_t>(height + 1) * (width + 1), 0) {
        // sat_(i, j) = sum of rows < i and columns < j.
        for (int i = 0; i < h_; ++i) {
            int64_t row = 0;
            for (int j = 0; j < w_; ++j) {
                row += std::llround(double(mask_[size_t(i) * w_ + j]) * kMaskScale);
                sat_[size_t(i + 1) * (w_ + 1) + j + 1] = sat_[size_t(i) * (w_ + 1) + j + 1] + row;
            }
        }
        mean_ = double(sat_.back()) / kMaskScale / (double(h_) * w_);
        if (std::max(h_, w_) <= kMaxEdgeTableSide) {
            rowMoment_.assign(static_cast<size_t>(h_) * (w_ + 1), 0);
            colMoment_.assign(static_cast<size_t>(h_ + 1) * w_, 0);
            for (int i = 0; i < h_; ++i) {
                for (int j = 0; j < w_; ++j) {
                    const int64_t v = std::llround(double(mask_[size_t(i) * w_ + j]) * kMaskScale);
                    rowMoment_[size_t(i) * (w_ + 1) + j + 1] =
                        rowMoment_[size_t(i) * (w_ + 1) + j] + j * v;
                    colMoment_[size_t(i + 1) * w_ + j] = colMoment_[size_t(i) * w_ + j] + i * v;
                }
            }
        }
    }

    // Mean of the mask over Q: Q is clipped against each piece of the face,
    // each clipped part mapped to pixels and integrated (a box by the
    // summed-area table, anything else exactly pixel by pixel), and the
    // means weighted by the parts' world areas; 0 for a Q of zero area.
    double coverage(const Vec3* corners, int count) const override {
        Poly2 q;
        const double areaQ = projectQuery(frame_, corners, count, q);
        if (!(areaQ > 0)) return 0;
        const Box2 qb = boxOf(q.p.data(), q.n);
        double weighted = 0;
        Poly2 part, px;
        for (const Piece& piece : pieces_) {
            if (qb.disjoint(piece.box)) continue;
            clipConvex(q, piece.poly.data(), static_cast<int>(piece.poly.size()), part);
            if (part.n < 3) continue;
            const double worldArea = std::abs(signedArea(part.p.data(), part.n));
            if (!(worldArea > 0)) continue;
            px.n = 0;
            for (int k = 0; k < part.n; ++k) {
                px.push(piece.pixelFromWorld * part.p[k] + piece.offset);
            }
            const double pixelArea = std::abs(signedArea(px.p.data(), px.n));
            if (!(pixelArea > 0)) continue;
            const Box2 pb = boxOf(px.p.data(), px.n);
            // A convex polygon filling its bounding box to 1e-12 is that box.
            const double integral = pixelArea >= (1 - kBoxTol) * pb.area() ? boxIntegral(pb)
                                    : rowMoment_.empty()                   ? polygonIntegral(px, pb)
                                                                           : edgeIntegral(px);
            weighted += worldArea * integral / pixelArea;
        }
        return std::clamp(weighted / areaQ, 0.0, 1.0);
    }

    // The piece holding the point (the nearest piece for a point off the
    // face) maps it to pixels; the pixel index is clamped to the border.
    double coverageAt(const Vec3& point) const override {
        const Vec2 x = frame_.to2(point);
        const Piece* best = nullptr;
        double bestOutside = std::numeric_limits<double>::infinity();
        for (const Piece& piece : pieces_) {
            const double outside = distanceOutside(piece.poly, x);
            if (outside < bestOutside) {
                bestOutside = outside;
                best = &piece;
            }
            if (outside <= 0) break;
        }
        if (best == nullptr) return 0;
        const Vec2 px = best->pixelFromWorld * x + best->offset;
        const int j = static_cast<int>(std::clamp(std::floor(px.x()), 0.0, w_ - 1.0));
        const int i = static_cast<int>(std::clamp(std::floor(px.y()), 0.0, h_ - 1.0));
        return value(i, j);
    }

    std::string ToString() const override {
        std::ostringstream s;
        s << "MaskRegion(" << h_ << "x" << w_ << ", mean=" << mean_ << ", corners=" << numCorners_
          << ", pieces=" << pieces_.size() << ", origin=" << vecString(frame_.origin)
          << ", normal=" << vecString(frame_.n) << ")";
        return s.str();
    }

  private:
    // A run of cells [begin, end) along one axis, each overlapped by length w.
    struct Run {
        int begin, end;
        double w;
    };

    // The cells of [a, b] along an axis of n cells, the image being extended
    // by its border: cell 0 reaches to -inf and cell n-1 to +inf.
    static int runs(double a, double b, int n, Run out[3]) {
        const int ja = static_cast<int>(std::clamp(std::floor(a), 0.0, n - 1.0));
        const int jb = static_cast<int>(std::clamp(std::floor(b), 0.0, n - 1.0));
        if (ja == jb) {
            out[0] = {ja, ja + 1, b - a};
            return 1;
        }
        int k = 0;
        out[k++] = {ja, ja + 1, (ja + 1) - a};
        if (jb > ja + 1) out[k++] = {ja + 1, jb, 1.0};
        out[k++] = {jb, jb + 1, b - jb};
        return k;
    }

    int64_t blockSum(int i0, int i1, int j0, int j1) const {
        auto at = [&](int i, int j) { return sat_[size_t(i) * (w_ + 1) + j]; };
        return at(i1, j1) - at(i0, j1) - at(i1, j0) + at(i0, j0);
    }

    // The value the table sums (rounded to 2^-32), so both integration paths agree.
    double value(int i, int j) const {
        return double(std::llround(double(mask_[size_t(i) * w_ + j]) * kMaskScale)) / kMaskScale;
    }

    // Integral of the border-extended image over a box in pixel units, from
    // at most 3 x 3 exact block sums with fractional edge weights.
    double boxIntegral(const Box2& b) const {
        Run rx[3], ry[3];
        const int nx = runs(b.lo.x(), b.hi.x(), w_, rx);
        const int ny = runs(b.lo.y(), b.hi.y(), h_, ry);
        double sum = 0;
        for (int a = 0; a < ny; ++a) {
            for (int c = 0; c < nx; ++c) {
                const int64_t s = blockSum(ry[a].begin, ry[a].end, rx[c].begin, rx[c].end);
                if (s != 0) sum += ry[a].w * rx[c].w * (double(s) / kMaskScale);
            }
        }
        return sum;
    }

    // Exact integral of the border-extended image over a polygon in pixel
    // units, by Green's theorem: with G(x, y) the integral of the image up
    // the column through x from y = 0 to y (linear beyond the image, as the
    // border extends it), the area integral is -(sum over the edges of the
    // integral of G dx). Along an edge G is piecewise linear in x, its pieces
    // cut where the edge crosses a row line (the row changes) or a column line
    // (the column does); a run of whole columns within one row sums in O(1)
    // from the summed-area table and the row moment table. An edge that
    // crosses more row lines than column lines is integrated the other way,
    // over H dy (H: the integral along the row), less the change of the
    // image's double integral Phi between its ends (dPhi = G dx + H dy, so
    // both forms agree edge by edge). Each edge costs O(1 + the fewer of the
    // row and column lines it crosses); the sign follows the winding.
    double edgeIntegral(const Poly2& poly) const {
        double sum = 0;
        for (int k = 0; k < poly.n; ++k) {
            const Vec2& a = poly.p[k];
            const Vec2& b = poly.p[(k + 1) % poly.n];
            const double rows = std::abs(std::floor(std::clamp(b.y(), 0.0, double(h_))) -
                                         std::floor(std::clamp(a.y(), 0.0, double(h_))));
            const double cols = std::abs(std::floor(std::clamp(b.x(), 0.0, double(w_))) -
                                         std::floor(std::clamp(a.x(), 0.0, double(w_))));
            if (rows <= cols) {
                sum -= lineIntegral<false>(a.x(), a.y(), b.x(), b.y());
            } else {
                sum += lineIntegral<true>(a.y(), a.x(), b.y(), b.x()) - (phi(b) - phi(a));
            }
        }
        return signedArea(poly.p.data(), poly.n) < 0 ? -sum : sum;
    }

    // Clamped cell index of coordinate t along an axis of n cells (the image
    // extends by its border cells).
    static int cellOf(double t, int n) {
        return static_cast<int>(std::clamp(std::floor(t), 0.0, n - 1.0));
    }

    // The tables along either axis. Not transposed (G dx): `along` is x
    // (columns j), `across` is y (rows i); transposed (H dy) the reverse.
    // prefix(a, c): sum over across-cells < a at along-cell c (column prefix
    // down column c; transposed: row prefix along row c). runSum(a, c0, c1):
    // sum over along-cells [c0, c1) of prefix(a, .) (the summed-area table).
    // cellSum / momentSum: sums over along-cells [c0, c1) in across-cell a of
    // the value and of the value times the along index.
    template <bool T>
    double prefix(int a, int c) const {
        return T ? double(satAt(c + 1, a) - satAt(c, a)) / kMaskScale
                 : double(satAt(a, c + 1) - satAt(a, c)) / kMaskScale;
    }
    template <bool T>
    double runSum(int a, int c0, int c1) const {
        return T ? double(satAt(c1, a) - satAt(c0, a)) / kMaskScale
                 : double(satAt(a, c1) - satAt(a, c0)) / kMaskScale;
    }
    template <bool T>
    double cellSum(int a, int c0, int c1) const {
        return T ? double((satAt(c1, a + 1) - satAt(c1, a)) - (satAt(c0, a + 1) - satAt(c0, a))) /
                       kMaskScale
                 : double((satAt(a + 1, c1) - satAt(a, c1)) - (satAt(a + 1, c0) - satAt(a, c0))) /
                       kMaskScale;
    }
    template <bool T>
    double momentSum(int a, int c0, int c1) const {
        return T ? double(colMoment_[size_t(c1) * w_ + a] - colMoment_[size_t(c0) * w_ + a]) /
                       kMaskScale
                 : double(rowMoment_[size_t(a) * (w_ + 1) + c1] -
                          rowMoment_[size_t(a) * (w_ + 1) + c0]) /
                       kMaskScale;
    }
    template <bool T>
    double cellValue(int a, int c) const {
        return T ? value(c, a) : value(a, c);
    }

    int64_t satAt(int i, int j) const { return sat_[size_t(i) * (w_ + 1) + j]; }

    // Integral over u from u0 to u1 (signed) of F(u, v(u)) along the segment
    // (u0, v0) - (u1, v1), F being the image integrated across from 0 to v at
    // along-coordinate u. Not transposed u = x, v = y, F = G; transposed
    // u = y, v = x, F = H.
    template <bool T>
    double lineIntegral(double u0, double v0, double u1, double v1) const {
        if (u0 == u1) return 0;
        double sign = 1;
        if (u0 > u1) {
            std::swap(u0, u1);
            std::swap(v0, v1);
            sign = -1;
        }
        const int nAlong = T ? h_ : w_, nAcross = T ? w_ : h_;
        const double slope = (v1 - v0) / (u1 - u0);
        auto vAt = [&](double u) { return v0 + slope * (u - u0); };
        // The across-lines 1 .. nAcross-1 the segment crosses, in order of u.
        const double vlo = std::min(v0, v1), vhi = std::max(v0, v1);
        const int k0 = std::max(1, static_cast<int>(std::ceil(vlo)));
        const int k1 = std::min(nAcross - 1, static_cast<int>(std::floor(vhi)));
        double sum = 0, ul = u0;
        // (A segment along a line crosses none: its cell is the one it runs on.)
        const int count = k1 >= k0 && vhi > vlo ? k1 - k0 + 1 : 0;
        for (int m = 0; m <= count; ++m) {
            double ur = u1;
            if (m < count) {
                const int line = slope > 0 ? k0 + m : k1 - m;
                ur = std::clamp(u0 + (line - v0) / slope, ul, u1);
            }
            if (ur > ul) {
                const int a = cellOf(vAt(0.5 * (ul + ur)), nAcross);
                sum += pieceIntegral<T>(a, ul, ur, vAt, slope, nAlong);
            }
            ul = ur;
        }
        return sign * sum;
    }

    // The integral over u in [ul, ur] within across-cell a: sum over the
    // along-cells c it meets of prefix(a, c) + value(a, c) (v(u) - a), in O(1)
    // for the whole cells between the two end cells.
    template <bool T, typename VAt>
    double pieceIntegral(int a, double ul, double ur, const VAt& vAt, double slope,
                         int nAlong) const {
        auto part = [&](int c, double lo, double hi) {
            const double len = hi - lo;
            return len * (prefix<T>(a, c) + cellValue<T>(a, c) * (vAt(0.5 * (lo + hi)) - a));
        };
        const int cl = cellOf(ul, nAlong);
        const int cr = static_cast<int>(std::clamp(std::ceil(ur) - 1, 0.0, nAlong - 1.0));
        if (cr <= cl) return part(cl, ul, ur);
        double sum = part(cl, ul, cl + 1) + part(cr, cr, ur);
        if (cr > cl + 1) {
            // Whole cells c in (cl, cr): v at their middle is q + slope c.
            const double q = vAt(0.5) - a;  // vAt(c + 0.5) - a = q + slope * c
            sum += runSum<T>(a, cl + 1, cr) + q * cellSum<T>(a, cl + 1, cr) +
                   slope * momentSum<T>(a, cl + 1, cr);
        }
        return sum;
    }

    // Phi(x, y): the image's integral over [0, x] x [0, y] (signed, the image
    // extended by its border).
    double phi(const Vec2& p) const {
        const int r = cellOf(p.y(), h_), c = cellOf(p.x(), w_);
        const double fy = p.y() - r, fx = p.x() - c;
        return double(satAt(r, c)) / kMaskScale + fx * prefix<false>(r, c) +
               fy * prefix<true>(c, r) + fx * fy * value(r, c);
    }

    // Exact integral of the border-extended image over a convex polygon in
    // pixel units, for masks too large for the moment tables: the polygon is cut into column strips
    // (Sutherland-Hodgman against the cell lines); in each strip the run of cells the strip covers
    // whole comes from the summed-area table, and the cells its boundary
    // crosses are clipped one by one and summed as value x area. The cost is
    // the number of columns plus the number of boundary cells.
    double polygonIntegral(const Poly2& poly, const Box2& b) const {
        const int j0 = static_cast<int>(std::clamp(std::floor(b.lo.x()), 0.0, w_ - 1.0));
        const int j1 = static_cast<int>(std::clamp(std::floor(b.hi.x()), 0.0, w_ - 1.0));
        double sum = 0;
        Poly2 restA = poly, restB, strip, part;
        Poly2 *rest = &restA, *spare = &restB;
        for (int j = j0; j <= j1 && rest->n >= 3; ++j) {
            const Poly2* s = rest;
            if (j < j1) {
                clipAxis(*rest, 0, j + 1, true, strip);
                clipAxis(*rest, 0, j + 1, false, *spare);
                std::swap(rest, spare);
                s = &strip;
            }
            if (s->n < 3) continue;
            const Box2 sb = boxOf(s->p.data(), s->n);
            const int i0 = static_cast<int>(std::clamp(std::floor(sb.lo.y()), 0.0, h_ - 1.0));
            const int i1 = static_cast<int>(std::clamp(std::floor(sb.hi.y()), 0.0, h_ - 1.0));
            int f0 = 0, f1 = 0;  // rows [f0, f1) whose cell lies inside the strip
            fullRows(*s, sb, j, f0, f1);
            if (f1 > f0) {
                clipAxis(*s, 1, f0, true, part);
                sum += rowsIntegral(part, i0, f0 - 1, j);
                sum += double(blockSum(f0, f1, j, j + 1)) / kMaskScale;
                clipAxis(*s, 1, f1, false, part);
                sum += rowsIntegral(part, f1, i1, j);
            } else {
                sum += rowsIntegral(*s, i0, i1, j);
            }
        }
        return sum;
    }

    // Rows [f0, f1) whose cell [j, j+1] x [i, i+1] lies inside the convex strip
    // s: the rows between both cell sides' spans in s (a cell is the hull of
    // its corners). Border cells reaching outside the image are left to clipping.
    void fullRows(const Poly2& s, const Box2& sb, int j, int& f0, int& f1) const {
        f0 = f1 = 0;
        if ((j == 0 && sb.lo.x() < 0) || (j == w_ - 1 && sb.hi.x() > w_)) return;
        double lo0, hi0, lo1, hi1;
        if (!verticalSpan(s, j, lo0, hi0) || !verticalSpan(s, j + 1, lo1, hi1)) return;
        int a = static_cast<int>(std::ceil(std::max(lo0, lo1)));
        int c = static_cast<int>(std::floor(std::min(hi0, hi1)));
        a = std::max(a, sb.lo.y() < 0 ? 1 : 0);
        c = std::min(c, sb.hi.y() > h_ ? h_ - 1 : h_);
        if (c > a) {
            f0 = a;
            f1 = c;
        }
    }

    // The y-interval [lo, hi] where the line x = at meets the convex polygon s.
    static bool verticalSpan(const Poly2& s, double at, double& lo, double& hi) {
        lo = std::numeric_limits<double>::infinity();
        hi = -lo;
        for (int k = 0; k < s.n; ++k) {
            const Vec2 &p = s.p[k], &q = s.p[(k + 1) % s.n];
            if ((p.x() - at) * (q.x() - at) > 0) continue;
            if (p.x() == q.x()) {
                lo = std::min({lo, p.y(), q.y()});
                hi = std::max({hi, p.y(), q.y()});
            } else {
                const double y = p.y() + (at - p.x()) * (q.y() - p.y()) / (q.x() - p.x());
                lo = std::min(lo, y);
                hi = std::max(hi, y);
            }
        }
        return lo <= hi;
    }

    // Integral over the part of column j's strip in rows i0..i1 (the last row
    // takes everything above, the image being border-extended), cell by cell.
    double rowsIntegral(const Poly2& strip, int i0, int i1, int j) const {
        if (i1 < i0 || strip.n < 3) return 0;
        double sum = 0;
        Poly2 restA = strip, restB, cell;
        Poly2 *rest = &restA, *spare = &restB;
        for (int i = i0; i <= i1 && rest->n >= 3; ++i) {
            const Poly2* c = rest;
            if (i < i1) {
                clipAxis(*rest, 1, i + 1, true, cell);
                clipAxis(*rest, 1, i + 1, false, *spare);
                std::swap(rest, spare);
                c = &cell;
            }
            const double v = value(i, j);
            if (v != 0 && c->n >= 3) sum += v * std::abs(signedArea(c->p.data(), c->n));
        }
        return sum;
    }

    int h_, w_;
    std::vector<float> mask_;
    Frame frame_;
    std::vector<Piece> pieces_;
    int numCorners_;
    std::vector<int64_t> sat_;
    // rowMoment_(i, j) = sum over j' < j of j' v(i, j'), H x (W + 1);
    // colMoment_(i, j) = sum over i' < i of i' v(i', j), (H + 1) x W; in
    // units of 2^-32 like sat_. Empty for masks of more than
    // kMaxEdgeTableSide pixels a side (their footprints are integrated cell by cell).
    std::vector<int64_t> rowMoment_, colMoment_;
    double mean_ = 0;
};

// The affine map pixel = A * world + t of a world triangle with pixel corners.
bool affineMap(const Vec2 w[3], const Vec2 p[3], Eigen::Matrix2d& a, Vec2& t) {
    Eigen::Matrix2d wm, pm;
    wm.col(0) = w[1] - w[0];
    wm.col(1) = w[2] - w[0];
    pm.col(0) = p[1] - p[0];
    pm.col(1) = p[2] - p[0];
    const double det = wm.determinant();
    if (det == 0) return false;
    a = pm * wm.inverse();
    t = p[0] - a * w[0];
    return true;
}

}  // namespace

std::unique_ptr<Region> makePolygonRegion(const std::vector<Vec3>& polygon, const Vec3& planePoint,
                                          const Vec3& planeNormal) {
    return std::make_unique<PolygonRegion>(preparePolygon(polygon, planePoint, planeNormal));
}

std::vector<std::array<Vec3, 3>> triangulateRegionPolygon(const std::vector<Vec3>& polygon,
                                                          const Vec3& planePoint,
                                                          const Vec3& planeNormal) {
    const PlanarPolygon poly = preparePolygon(polygon, planePoint, planeNormal);
    std::vector<std::array<Vec3, 3>> out;
    out.reserve(poly.triangles.size());
    for (const auto& t : poly.triangles) {
        out.push_back({poly.frame.to3(poly.points[t[0]]), poly.frame.to3(poly.points[t[1]]),
                       poly.frame.to3(poly.points[t[2]])});
    }
    return out;
}

std::unique_ptr<Region> makeMaskRegion(const std::vector<float>& mask, int height, int width,
                                       const std::vector<Vec3>& faceCorners,
                                       const std::vector<Vec2>& uvs) {
    if (height < 1 || width < 1) {
        throw InvalidInput("hirad: light mask is " + std::to_string(height) + " x " +
                           std::to_string(width) + ", needs at least 1 x 1");
    }
    const int64_t pixels = int64_t{height} * width;
    if (pixels > kMaxMaskPixels) {
        throw InvalidInput("hirad: light mask has " + std::to_string(pixels) +
                           " pixels, more than 2^30");
    }
    if (static_cast<int64_t>(mask.size()) != pixels) {
        throw InvalidInput("hirad: light mask has " + std::to_string(mask.size()) +
                           " values, expected " + std::to_string(height) + " x " +
                           std::to_string(width));
    }
    for (size_t i = 0; i < mask.size(); ++i) {
        if (!std::isfinite(mask[i]) || mask[i] < 0 || mask[i] > 1) {
            throw InvalidInput("hirad: light mask value " + std::to_string(i) + " (row " +
                               std::to_string(i / width) + ", column " + std::to_string(i % width) +
                               ") is " + std::to_string(mask[i]) + ", not in [0, 1]");
        }
    }
    const int n = static_cast<int>(faceCorners.size());
    if (n < 3 || uvs.size() != faceCorners.size()) {
        throw InvalidInput("hirad: light mask face has " + std::to_string(n) + " corners and " +
                           std::to_string(uvs.size()) + " UVs, needs the same number >= 3");
    }
    for (int k = 0; k < n; ++k) {
        if (!finite(faceCorners[k]) || !uvs[k].allFinite()) {
            throw InvalidInput("hirad: light mask face corner " + std::to_string(k) +
                               " or its UV is not finite");
        }
    }
    Vec3 normal = Vec3::Zero();  // Newell's normal
    for (int k = 0; k < n; ++k) normal += faceCorners[k].cross(faceCorners[(k + 1) % n]);
    if (!(normal.norm() > 0)) throw InvalidInput("hirad: light mask face has zero area");
    const Frame frame = makeFrame(faceCorners[0], normal);

    std::vector<Vec2> w(n), p(n), uv(uvs);
    for (int k = 0; k < n; ++k) {
        w[k] = frame.to2(faceCorners[k]);
        p[k] = Vec2(uvs[k].x() * width, uvs[k].y() * height);
    }
    const double extent = extentOf(w), uvExtent = extentOf(uv);
    if (!(std::abs(signedArea(w.data(), n)) > kRelTol * extent * extent)) {
        throw InvalidInput("hirad: light mask face has zero area");
    }

    // Fan triangles (corner 0, k, k+1) for a convex face; a concave face's fan
    // would overlap itself, so it is ear-clipped instead.
    bool convex = true;
    for (int k = 0; k < n; ++k) {
        if (cross2(w[(k + n - 1) % n], w[k], w[(k + 1) % n]) < -kRelTol * extent * extent) {
            convex = false;
        }
    }
    std::vector<std::array<int, 3>> tris;
    if (convex) {
        for (int k = 1; k + 1 < n; ++k) tris.push_back({0, k, k + 1});
    } else {
        tris = earClip(w, extent);
    }

    // Consecutive fan triangles sharing one affine map (a parallelogram
    // face with affine UVs, say) merge into one convex piece, so that a node
    // inside it maps to one UV polygon: a box for axis-aligned UVs.
    std::vector<MaskRegion::Piece> pieces;
    const double pixelTol = kUvTol * extentOf(p);
    for (size_t t = 0; t < tris.size(); ++t) {
        const auto& tri = tris[t];
        const Vec2 tw[3] = {w[tri[0]], w[tri[1]], w[tri[2]]};
        const Vec2 tp[3] = {p[tri[0]], p[tri[1]], p[tri[2]]};
        const Vec2 tuv[3] = {uv[tri[0]], uv[tri[1]], uv[tri[2]]};
        if (!(std::abs(signedArea(tw, 3)) > kRelTol * extent * extent)) continue;  // flat
        if (!(std::abs(signedArea(tuv, 3)) > kRelTol * uvExtent * uvExtent)) {
            throw InvalidInput("hirad: light mask face triangle (" + std::to_string(tri[0]) + ", " +
                               std::to_string(tri[1]) + ", " + std::to_string(tri[2]) +
                               ") has degenerate UVs");
        }
        if (convex && !pieces.empty() && tri[1] + 1 == tri[2] &&
            pieces.back().poly.back() == tw[1] &&
            static_cast<int>(pieces.back().poly.size()) < kMaxPieceCorners) {
            MaskRegion::Piece& last = pieces.back();
            if ((last.pixelFromWorld * tw[2] + last.offset - tp[2]).norm() <= pixelTol) {
                last.poly.push_back(tw[2]);
                last.box = boxOf(last.poly.data(), static_cast<int>(last.poly.size()));
                continue;
            }
        }
        MaskRegion::Piece piece;
        piece.poly.assign(tw, tw + 3);
        if (signedArea(tw, 3) < 0) std::reverse(piece.poly.begin(), piece.poly.end());
        piece.box = boxOf(tw, 3);
        if (!affineMap(tw, tp, piece.pixelFromWorld, piece.offset)) continue;
        pieces.push_back(std::move(piece));
    }
    return std::make_unique<MaskRegion>(mask, height, width, frame, std::move(pieces), n);
}

}  // namespace hirad
