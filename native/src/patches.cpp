#include "patches.h"

#include <algorithm>
#include <cmath>

namespace hirad {

Vec3 newellNormal(const Vec3* p, int n) {
    Vec3 s = Vec3::Zero();
    for (int i = 0; i < n; ++i) s += p[i].cross(p[(i + 1) % n]);
    return s;
}

namespace {

double longestEdge2(const Vec3* p, int n) {
    double l = 0;
    for (int i = 0; i < n; ++i) l = std::max(l, (p[(i + 1) % n] - p[i]).squaredNorm());
    return l;
}

bool zeroArea(const Vec3* p, int n) {
    const double l2 = longestEdge2(p, n);
    return l2 == 0 || 0.5 * newellNormal(p, n).norm() <= 1e-12 * l2;
}

void pushTriangle(int face, const Vec3& a, const Vec3& b, const Vec3& c,
                  std::vector<RootPatch>& out) {
    const Vec3 t[3] = {a, b, c};
    if (zeroArea(t, 3)) return;
    RootPatch r;
    r.face = face;
    r.numCorners = 3;
    r.corners[0] = a;
    r.corners[1] = b;
    r.corners[2] = c;
    out.push_back(r);
}

// 2D coordinates of the corners in the plane with normal n.
std::vector<Vec2> project(const std::vector<Vec3>& p, const Vec3& n) {
    const Vec3 u = n.unitOrthogonal(), v = n.normalized().cross(u);
    std::vector<Vec2> q(p.size());
    for (size_t i = 0; i < p.size(); ++i) q[i] = Vec2(p[i].dot(u), p[i].dot(v));
    return q;
}

double cross2(const Vec2& a, const Vec2& b, const Vec2& c) {
    return (b - a).x() * (c - a).y() - (b - a).y() * (c - a).x();
}

bool inTriangle(const Vec2& p, const Vec2& a, const Vec2& b, const Vec2& c) {
    return cross2(a, b, p) >= 0 && cross2(b, c, p) >= 0 && cross2(c, a, p) >= 0;
}

// Ear clipping (Meisters 1975) of a simple polygon, counter-clockwise in 2D.
void earClip(int face, const std::vector<Vec3>& p, const std::vector<Vec2>& q,
             std::vector<RootPatch>& out) {
    std::vector<int> idx(p.size());
    for (size_t i = 0; i < idx.size(); ++i) idx[i] = static_cast<int>(i);
    while (idx.size() > 3) {
        const int m = static_cast<int>(idx.size());
        bool clipped = false;
        for (int i = 0; i < m && !clipped; ++i) {
            const int a = idx[(i + m - 1) % m], b = idx[i], c = idx[(i + 1) % m];
            if (cross2(q[a], q[b], q[c]) <= 0) continue;  // reflex or flat
            bool empty = true;
            for (int k : idx) {
                if (k == a || k == b || k == c) continue;
                if (inTriangle(q[k], q[a], q[b], q[c])) {
                    empty = false;
                    break;
                }
            }
            if (!empty) continue;
            pushTriangle(face, p[a], p[b], p[c], out);
            idx.erase(idx.begin() + i);
            clipped = true;
        }
        if (!clipped) {
            // Self-intersecting or numerically flat input: fall back to a fan
            // so the face still takes part (its area is then approximate).
            for (size_t k = 1; k + 1 < idx.size(); ++k) {
                pushTriangle(face, p[idx[0]], p[idx[k]], p[idx[k + 1]], out);
            }
            return;
        }
    }
    pushTriangle(face, p[idx[0]], p[idx[1]], p[idx[2]], out);
}

}  // namespace

bool facePatches(const Scene& scene, int f, std::vector<RootPatch>& out) {
    const int n = scene.faceSize(f);
    std::vector<Vec3> p(n);
    for (int k = 0; k < n; ++k) p[k] = scene.vertex(scene.faceVertex(f, k));
    if (zeroArea(p.data(), n)) return false;
    const size_t before = out.size();

    if (n == 3) {
        pushTriangle(f, p[0], p[1], p[2], out);
    } else if (n == 4) {
        const Vec3 nn = newellNormal(p.data(), 4).normalized();
        const Vec3 centre = 0.25 * (p[0] + p[1] + p[2] + p[3]);
        const double diag = std::max((p[2] - p[0]).norm(), (p[3] - p[1]).norm());
        double offPlane = 0;
        bool convex = true;
        for (int k = 0; k < 4; ++k) {
            offPlane = std::max(offPlane, std::abs((p[k] - centre).dot(nn)));
            const Vec3 e0 = p[k] - p[(k + 3) % 4], e1 = p[(k + 1) % 4] - p[k];
            if (e0.cross(e1).dot(nn) <= 1e-9 * e0.norm() * e1.norm()) convex = false;
        }
        if (convex && offPlane <= 1e-4 * diag) {
            RootPatch r;
            r.face = f;
            r.numCorners = 4;
            for (int k = 0; k < 4; ++k) r.corners[k] = p[k];
            out.push_back(r);
        } else {
            // Diagonal 0-2 is inside the face when corners 1 and 3 lie on
            // opposite sides of it in the face's plane; likewise 1-3.
            auto side = [&](int a, int b, int c) {
                return (p[b] - p[a]).cross(p[c] - p[a]).dot(nn);
            };
            const bool ok02 = side(0, 2, 1) < 0 && side(0, 2, 3) > 0;
            const bool ok13 = side(1, 3, 2) < 0 && side(1, 3, 0) > 0;
            const bool use02 =
                ok02 && (!ok13 || (p[2] - p[0]).squaredNorm() <= (p[3] - p[1]).squaredNorm());
            if (use02) {
                pushTriangle(f, p[0], p[1], p[2], out);
                pushTriangle(f, p[0], p[2], p[3], out);
            } else {
                pushTriangle(f, p[1], p[2], p[3], out);
                pushTriangle(f, p[1], p[3], p[0], out);
            }
        }
    } else {
        const Vec3 nn = newellNormal(p.data(), n);
        earClip(f, p, project(p, nn), out);
    }
    return out.size() > before;
}

// Splits a convex polygon by the line through a, b (in the plane with normal
// n) into the parts left and right of it.
void splitConvex(const std::vector<Vec3>& poly, const Vec3& a, const Vec3& b, const Vec3& n,
                 std::vector<Vec3>& left, std::vector<Vec3>& right) {
    const Vec3 side = n.cross(b - a);  // points to the left of a -> b
    left.clear();
    right.clear();
    const size_t m = poly.size();
    for (size_t i = 0; i < m; ++i) {
        const Vec3& p = poly[i];
        const Vec3& q = poly[(i + 1) % m];
        const double dp = (p - a).dot(side), dq = (q - a).dot(side);
        if (dp >= 0) left.push_back(p);
        if (dp <= 0) right.push_back(p);
        if ((dp > 0 && dq < 0) || (dp < 0 && dq > 0)) {
            const Vec3 x = p + dp / (dp - dq) * (q - p);
            left.push_back(x);
            right.push_back(x);
        }
    }
}

double polygonArea(const std::vector<Vec3>& p) {
    return p.size() < 3 ? 0.0 : 0.5 * newellNormal(p.data(), static_cast<int>(p.size())).norm();
}

}  // namespace hirad
