// `_hirad.RayCaster`: hirad::RayCaster (hirad/raycast.h) for Python, numpy
// in, numpy out. Every argument is checked here (shape, dtype, NaN, index
// range, zero directions) and a bad one raises ValueError naming it; the
// casts then run without the GIL.

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <array>
#include <cmath>
#include <cstdint>
#include <limits>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#include "arrays.h"
#include "hirad/raycast.h"

namespace py = pybind11;

namespace {

using hirad_python::asDoubles;
using hirad_python::asMatrix;
using hirad_python::asRealArray;
using hirad_python::DoubleArray;
using hirad_python::shapeString;

// Requires shape (rows, 3) (rows = -1: any); an empty input is (0, 3).
DoubleArray rows3(py::handle obj, const std::string& name, py::ssize_t rows) {
    return asMatrix(obj, name, rows, 3, "N");
}

// A real number or array, as float64.
DoubleArray realArray(py::handle obj, const std::string& name) {
    return asDoubles(asRealArray(obj, name), name);
}

py::ssize_t numRows(const DoubleArray& a) { return a.size() == 0 ? 0 : a.shape(0); }

// (N, 3) finite coordinates as float32 (Embree's precision); a value beyond
// the float range is rejected too.
std::vector<float> finiteFloats(const DoubleArray& a, const std::string& name) {
    const double* p = a.data();
    std::vector<float> out(static_cast<size_t>(a.size()));
    for (py::ssize_t i = 0; i < a.size(); ++i) {
        out[i] = static_cast<float>(p[i]);
        if (!std::isfinite(p[i]) || !std::isfinite(out[i])) {
            std::ostringstream s;
            s << name << "[" << i / 3 << "] = (" << p[3 * (i / 3)] << ", " << p[3 * (i / 3) + 1]
              << ", " << p[3 * (i / 3) + 2] << ") is not finite in float32";
            throw py::value_error(s.str());
        }
    }
    return out;
}

std::vector<std::array<int, 3>> triangleIndices(py::handle obj, py::ssize_t numVertices) {
    DoubleArray a = rows3(obj, "triangles", -1);
    const double* p = a.data();
    const py::ssize_t n = numRows(a);
    std::vector<std::array<int, 3>> out(static_cast<size_t>(n));
    for (py::ssize_t i = 0; i < 3 * n; ++i) {
        const double v = p[i];
        if (!std::isfinite(v) || v != std::floor(v) || v < 0 || v >= double(numVertices)) {
            std::ostringstream s;
            s << "triangles[" << i / 3 << "] has vertex index " << v << ", not an integer in [0, "
              << numVertices << ")";
            throw py::value_error(s.str());
        }
        out[i / 3][i % 3] = static_cast<int>(v);
    }
    return out;
}

struct Rays {
    std::vector<float> origins, directions, tFar;
    float tNear = 0.0f;
    size_t n = 0;
};

Rays checkRays(py::handle origins, py::handle directions, py::handle tFar, py::handle tNear) {
    Rays r;
    DoubleArray o = rows3(origins, "origins", -1);
    const py::ssize_t n = numRows(o);
    DoubleArray d = rows3(directions, "directions", n);
    r.n = static_cast<size_t>(n);
    r.origins = finiteFloats(o, "origins");
    r.directions = finiteFloats(d, "directions");
    for (size_t i = 0; i < r.n; ++i) {
        const float* v = &r.directions[3 * i];
        if (v[0] == 0.0f && v[1] == 0.0f && v[2] == 0.0f) {
            throw py::value_error("directions[" + std::to_string(i) + "] is zero");
        }
    }
    DoubleArray tn = realArray(tNear, "t_near");
    if (tn.ndim() != 0 || !std::isfinite(tn.data()[0]) || tn.data()[0] < 0.0) {
        throw py::value_error("t_near must be a finite number >= 0, got " +
                              std::string(py::repr(tNear)));
    }
    r.tNear = static_cast<float>(tn.data()[0]);
    DoubleArray tf = realArray(tFar, "t_far");
    if (tf.ndim() != 0 && !(tf.ndim() == 1 && tf.shape(0) == n)) {
        throw py::value_error("t_far must be a number or have shape (" + std::to_string(n) +
                              ",), got " + shapeString(tf));
    }
    r.tFar.resize(r.n);
    const double* t = tf.data();
    for (size_t i = 0; i < r.n; ++i) {
        const double v = tf.ndim() == 0 ? t[0] : t[i];
        if (std::isnan(v) || v < double(r.tNear)) {
            std::ostringstream s;
            s << "t_far" << (tf.ndim() == 0 ? "" : "[" + std::to_string(i) + "]") << " = " << v
              << " must be >= t_near = " << r.tNear;
            throw py::value_error(s.str());
        }
        r.tFar[i] = static_cast<float>(v);  // +inf stays inf
    }
    return r;
}

int threadCount(int threads) {
    if (threads < 0) throw py::value_error("threads must be >= 0 (0 = all cores)");
    return threads;
}

}  // namespace

void bindRayCaster(py::module_& m) {
    py::class_<hirad::RayCaster, std::shared_ptr<hirad::RayCaster>>(
        m, "RayCaster",
        "Embree ray caster over triangles (both sides count). RayCaster(vertices (V, 3) "
        "float, triangles (T, 3) int): coordinates are cast in float32. Thread safe; casts "
        "release the GIL.")
        .def(py::init([](py::handle vertices, py::handle triangles) {
                 DoubleArray v = rows3(vertices, "vertices", -1);
                 std::vector<float> flat = finiteFloats(v, "vertices");
                 std::vector<std::array<float, 3>> verts(flat.size() / 3);
                 for (size_t i = 0; i < verts.size(); ++i) {
                     verts[i] = {flat[3 * i], flat[3 * i + 1], flat[3 * i + 2]};
                 }
                 auto tris = triangleIndices(triangles, numRows(v));
                 py::gil_scoped_release release;
                 return std::make_shared<hirad::RayCaster>(verts, tris);
             }),
             py::arg("vertices"), py::arg("triangles"))
        .def_property_readonly("num_triangles", &hirad::RayCaster::numTriangles)
        .def(
            "occluded",
            [](const hirad::RayCaster& self, py::handle origins, py::handle directions,
               py::handle tFar, py::handle tNear, int threads) {
                Rays r = checkRays(origins, directions, tFar, tNear);
                threads = threadCount(threads);
                std::vector<std::uint8_t> hit(r.n);
                {
                    py::gil_scoped_release release;
                    self.occluded(r.origins.data(), r.directions.data(), r.tNear, r.tFar.data(),
                                  r.n, hit.data(), threads);
                }
                py::array_t<bool> out(static_cast<py::ssize_t>(r.n));
                bool* p = out.mutable_data();
                for (size_t i = 0; i < r.n; ++i) p[i] = hit[i] != 0;
                return out;
            },
            py::arg("origins"), py::arg("directions"),
            py::arg("t_far") = std::numeric_limits<double>::infinity(), py::arg("t_near") = 0.0,
            py::arg("threads") = 0,
            "(N,) bool: ray i (origins[i] + t directions[i], t in [t_near, t_far]) hits a "
            "triangle. origins, directions (N, 3); t_far a number or (N,), in units of each "
            "direction's length; threads 0 = all cores.")
        .def(
            "intersect",
            [](const hirad::RayCaster& self, py::handle origins, py::handle directions,
               py::handle tFar, py::handle tNear, int threads) {
                Rays r = checkRays(origins, directions, tFar, tNear);
                threads = threadCount(threads);
                std::vector<float> t(r.n);
                std::vector<std::int32_t> prim(r.n);
                {
                    py::gil_scoped_release release;
                    self.intersect(r.origins.data(), r.directions.data(), r.tNear, r.tFar.data(),
                                   r.n, t.data(), prim.data(), threads);
                }
                py::array_t<double> tOut(static_cast<py::ssize_t>(r.n));
                py::array_t<std::int64_t> primOut(static_cast<py::ssize_t>(r.n));
                double* tp = tOut.mutable_data();
                std::int64_t* pp = primOut.mutable_data();
                for (size_t i = 0; i < r.n; ++i) {
                    tp[i] = t[i];
                    pp[i] = prim[i];
                }
                return py::make_tuple(tOut, primOut);
            },
            py::arg("origins"), py::arg("directions"),
            py::arg("t_far") = std::numeric_limits<double>::infinity(), py::arg("t_near") = 0.0,
            py::arg("threads") = 0,
            "(t (N,) float64, prim (N,) int64): the nearest hit of each ray within [t_near, "
            "t_far] (hit point origins[i] + t[i] directions[i]) and its triangle index; a miss "
            "gives t = inf, prim = -1.")
        .def("__repr__", [](const hirad::RayCaster& self) {
            return "<_hirad.RayCaster with " + std::to_string(self.numTriangles()) + " triangles>";
        });
}
