// Form factors. Point-to-polygon: Lambert's contour formula (Lambert 1760;
// see Cohen & Wallace, "Radiosity and Realistic Image Synthesis", §4.9).
// Rectangle pairs: Howell, "A Catalog of Radiation Heat Transfer
// Configuration Factors", C-11 and C-14.
#include "hirad/formfactor.h"

#include <cmath>
#include <vector>

#include "formfactor_internal.h"

namespace hirad {

namespace {
constexpr double kPi = 3.14159265358979323846;
}

namespace {

// atan2(y, x) for y >= 0, to double precision: Cephes' atan (Moshier 1984:
// a rational minimax fit after reduction to |t| <= tan(pi/8)). About three
// times faster than the C library's, whose correctly rounded path the form
// factors do not need; it is their inner loop.
double atan2NonNegative(double y, double x) {
    constexpr double kPio2 = 1.57079632679489661923, kPio4 = 0.78539816339744830962;
    constexpr double kTan3Pi8 = 2.41421356237309504880, kMoreBits = 6.123233995736765886130e-17;
    if (x == 0) return kPio2;
    double t = y / std::abs(x);  // >= 0
    double base = 0, extra = 0;
    if (t > kTan3Pi8) {
        base = kPio2, extra = kMoreBits, t = -1 / t;
    } else if (t > 0.66) {
        base = kPio4, extra = 0.5 * kMoreBits, t = (t - 1) / (t + 1);
    }
    const double z = t * t;
    constexpr double kP[] = {-8.750608600031904122785e-1, -1.615753718733365076637e1,
                             -7.500855792314704667340e1, -1.228866684490136173410e2,
                             -6.485021904942025371773e1};
    constexpr double kQ[] = {1.0,
                             2.485846490142306297962e1,
                             1.650270098316988542046e2,
                             4.328810604912902668951e2,
                             4.853903996359136964868e2,
                             1.945506571482613964425e2};
    double p = kP[0], q = kQ[0];
    for (int k = 1; k < 5; ++k) p = p * z + kP[k];
    for (int k = 1; k < 6; ++k) q = q * z + kQ[k];
    const double a = base + (t * (z * p / q) + t + extra);
    return x > 0 ? a : kPi - a;
}

// Lambert's formula on the part of the polygon above x's tangent plane;
// `r` has room for 2 * count corners (one-plane clipping emits at most two
// per edge).
double clippedLambert(const Vec3& x, const Vec3& n, const Vec3* poly, int count,
                      const Vec3& polyNormal, Vec3* r) {
    // One-sided source: only its front side radiates.
    if ((x - poly[0]).dot(polyNormal) <= 0) return 0.0;

    // Clip to the upper half-space of x's tangent plane (Sutherland &
    // Hodgman 1974, one plane); most polygons lie wholly above it.
    // Small polygons (all the solver's) use the stack; the scratch vectors
    // serve the Python entry point's polygons of any size.
    double dStack[16];
    Vec3 relStack[16];
    std::vector<double> dHeap;
    std::vector<Vec3> relHeap;
    if (count > 16) dHeap.resize(count), relHeap.resize(count);
    double* d = count > 16 ? dHeap.data() : dStack;
    bool whole = true;
    for (int i = 0; i < count; ++i) {
        r[i] = poly[i] - x;
        d[i] = r[i].dot(n);
        whole = whole && d[i] >= 0;
    }
    int m = count;
    if (!whole) {
        Vec3* rel = count > 16 ? relHeap.data() : relStack;
        for (int i = 0; i < count; ++i) rel[i] = r[i];
        m = 0;
        for (int i = 0; i < count; ++i) {
            const int j = i + 1 < count ? i + 1 : 0;
            if (d[i] >= 0) r[m++] = rel[i];
            if ((d[i] >= 0) != (d[j] >= 0)) {
                const double t = d[i] / (d[i] - d[j]);
                r[m++] = rel[i] + t * (rel[j] - rel[i]);
            }
        }
    }
    if (m < 3) return 0.0;

    // F = 1/(2 pi) sum_k gamma_k n . (R_k x R_k+1) / |R_k x R_k+1|.
    double sum = 0;
    for (int k = 0; k < m; ++k) {
        const Vec3& a = r[k];
        const Vec3& b = r[k + 1 < m ? k + 1 : 0];
        const Vec3 c = a.cross(b);
        const double cn = c.norm();
        if (cn <= 1e-300) continue;  // collinear with x: no contribution
        const double gamma = atan2NonNegative(cn, a.dot(b));
        sum += gamma * n.dot(c) / cn;
    }
    return std::abs(sum) / (2 * kPi);
}

}  // namespace

double pointToPolygonFormFactor(const Vec3& x, const Vec3& n, const Vec3* poly, int count,
                                const Vec3& polyNormal) {
    Vec3 r[32];
    return count <= 16 ? clippedLambert(x, n, poly, count, polyNormal, r) : 0.0;
}

double pointToPolygonFormFactor(const Vec3& x, const Vec3& n, const std::vector<Vec3>& polygon) {
    if (polygon.size() < 3) return 0.0;
    Vec3 s = Vec3::Zero();
    for (size_t i = 0; i < polygon.size(); ++i) {
        s += polygon[i].cross(polygon[(i + 1) % polygon.size()]);
    }
    if (s.squaredNorm() == 0 || n.squaredNorm() == 0) return 0.0;
    std::vector<Vec3> scratch(2 * polygon.size());
    return clippedLambert(x, n.normalized(), polygon.data(), static_cast<int>(polygon.size()),
                          s.normalized(), scratch.data());
}

double parallelRectanglesFormFactor(double a, double b, double c) {
    const double X = a / c, Y = b / c;
    const double X2 = X * X, Y2 = Y * Y;
    const double t = std::log(std::sqrt((1 + X2) * (1 + Y2) / (1 + X2 + Y2))) +
                     X * std::sqrt(1 + Y2) * std::atan(X / std::sqrt(1 + Y2)) +
                     Y * std::sqrt(1 + X2) * std::atan(Y / std::sqrt(1 + X2)) - X * std::atan(X) -
                     Y * std::atan(Y);
    return 2.0 / (kPi * X * Y) * t;
}

double perpendicularRectanglesFormFactor(double l, double w, double h) {
    // Howell C-14: from the w x l rectangle to the h x l rectangle.
    const double H = h / l, W = w / l;
    const double H2 = H * H, W2 = W * W;
    const double a = W * std::atan(1 / W) + H * std::atan(1 / H) -
                     std::sqrt(H2 + W2) * std::atan(1 / std::sqrt(H2 + W2));
    const double b1 = (1 + W2) * (1 + H2) / (1 + W2 + H2);
    const double b2 = W2 * (1 + W2 + H2) / ((1 + W2) * (W2 + H2));
    const double b3 = H2 * (1 + H2 + W2) / ((1 + H2) * (H2 + W2));
    const double b = 0.25 * std::log(b1 * std::pow(b2, W2) * std::pow(b3, H2));
    return (a + b) / (kPi * W);
}

}  // namespace hirad
