// pybind11 module `_hirad`: numpy in, numpy out.
//
// The boundary of the library for Python callers (the Blender add-on, tests).
// Shapes and dtypes are checked here; value checks (indices, reflectance
// range, non-finite coordinates, setting ranges) live in the C++ core, which
// throws hirad::InvalidInput (-> ValueError) naming the offending face, vertex
// or setting. Every C++ exception is translated by pybind11, so nothing thrown
// below can abort the interpreter.
//
// Arrays come in as anything numpy.asarray accepts with a real (integer or
// floating) dtype and go out as float64 (radiometric values, coordinates) or
// int64 (ids) numpy arrays. No per-element Python work happens anywhere.

#include <pybind11/functional.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <atomic>
#include <climits>
#include <cmath>
#include <cstdint>
#include <memory>
#include <mutex>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

#include "arrays.h"
#include "hirad/formfactor.h"
#include "hirad/obj_io.h"
#include "hirad/scene.h"
#include "hirad/settings.h"
#include "hirad/solver.h"
#include "hirad/types.h"

namespace py = pybind11;

namespace {

using hirad::Rgb;
using hirad::Vec3;

using hirad_python::asDoubles;
using hirad_python::asMatrix;
using hirad_python::asRealArray;
using hirad_python::DoubleArray;
using hirad_python::reprOf;
using hirad_python::shapeString;

// ---------------------------------------------------------------------------
// numpy conversion helpers (the shared ones are in arrays.h)
// ---------------------------------------------------------------------------

std::vector<Vec3> toVec3s(const DoubleArray& a) {
    const py::ssize_t n = a.size() / 3;
    const double* d = a.data();
    std::vector<Vec3> out(static_cast<size_t>(n));
    for (py::ssize_t i = 0; i < n; ++i) out[i] = Vec3(d[3 * i], d[3 * i + 1], d[3 * i + 2]);
    return out;
}

std::vector<Rgb> toRgbs(const DoubleArray& a) {
    const py::ssize_t n = a.size() / 3;
    const double* d = a.data();
    std::vector<Rgb> out(static_cast<size_t>(n));
    for (py::ssize_t i = 0; i < n; ++i) out[i] = Rgb(d[3 * i], d[3 * i + 1], d[3 * i + 2]);
    return out;
}

// A 1-D array of integers that fit a C int. Integral floats (3.0) are
// accepted; 2.5, nan and 1e12 are not. Integers beyond 2^53 lose precision
// in the float64 copy but are out of int range either way.
std::vector<int> asIntVector(py::handle obj, const std::string& name) {
    py::array arr = asRealArray(obj, name);
    if (arr.ndim() != 1 && !(arr.size() == 0)) {
        throw py::value_error(name + " must be one-dimensional, got shape " + shapeString(arr));
    }
    DoubleArray d = asDoubles(arr, name);
    const double* p = d.data();
    std::vector<int> out(static_cast<size_t>(d.size()));
    for (py::ssize_t i = 0; i < d.size(); ++i) {
        const double v = p[i];
        if (!std::isfinite(v) || v != std::floor(v)) {
            std::ostringstream s;
            s << name << "[" << i << "] = " << v << " is not an integer";
            throw py::value_error(s.str());
        }
        if (v < INT_MIN || v > INT_MAX) {
            std::ostringstream s;
            s << name << "[" << i << "] = " << v << " does not fit a 32-bit int";
            throw py::value_error(s.str());
        }
        out[i] = static_cast<int>(v);
    }
    return out;
}

// A 0-d real value (Python or numpy number), finite.
double asReal(py::handle obj, const std::string& name) {
    py::array arr;
    try {
        arr = asRealArray(obj, name);
    } catch (const py::value_error&) {
        throw py::value_error(name + " must be a real number, got " + reprOf(obj));
    }
    if (arr.ndim() != 0) throw py::value_error(name + " must be a number, got " + reprOf(obj));
    const double v = asDoubles(arr, name).data()[0];
    if (!std::isfinite(v)) throw py::value_error(name + " must be finite, got " + reprOf(obj));
    return v;
}

std::string rangeError(const std::string& name, py::handle obj, long long lo, long long hi) {
    return name + " = " + reprOf(obj) + " is out of range [" + std::to_string(lo) + ", " +
           std::to_string(hi) + "]";
}

// A Python int (not bool) of any size, taken as is: numpy would turn one beyond 64 bits
// into an object array.
bool isPythonInt(py::handle obj) { return PyLong_Check(obj.ptr()) && !PyBool_Check(obj.ptr()); }

// A 0-d integral value in [lo, hi]; integral floats (16.0) are accepted.
long long asInteger(py::handle obj, const std::string& name, long long lo, long long hi) {
    if (isPythonInt(obj)) {
        int overflow = 0;
        const long long v = PyLong_AsLongLongAndOverflow(obj.ptr(), &overflow);
        if (overflow != 0 || v < lo || v > hi) throw py::value_error(rangeError(name, obj, lo, hi));
        return v;
    }
    py::array arr;
    try {
        arr = asRealArray(obj, name);
    } catch (const py::value_error&) {
        throw py::value_error(name + " must be an integer, got " + reprOf(obj));
    }
    if (arr.ndim() != 0) throw py::value_error(name + " must be an integer, got " + reprOf(obj));
    long long v = 0;
    if (arr.dtype().kind() == 'f') {
        const double d = asDoubles(arr, name).data()[0];
        if (!std::isfinite(d) || d != std::floor(d)) {
            throw py::value_error(name + " must be an integer, got " + reprOf(obj));
        }
        if (d < static_cast<double>(lo) || d > static_cast<double>(hi)) {
            throw py::value_error(rangeError(name, obj, lo, hi));
        }
        v = static_cast<long long>(d);
    } else {
        py::int_ i = arr.attr("item")();
        int overflow = 0;
        v = PyLong_AsLongLongAndOverflow(i.ptr(), &overflow);
        if (overflow != 0 || v < lo || v > hi) throw py::value_error(rangeError(name, obj, lo, hi));
    }
    return v;
}

// A seed: an integer in [0, 2^64).
std::uint64_t asSeed(py::handle obj, const std::string& name) {
    py::int_ i;
    if (isPythonInt(obj)) {
        i = py::reinterpret_borrow<py::int_>(obj);
    } else {
        py::array arr;
        try {
            arr = asRealArray(obj, name);
        } catch (const py::value_error&) {
            throw py::value_error(name + " must be an integer, got " + reprOf(obj));
        }
        if (arr.ndim() != 0) {
            throw py::value_error(name + " must be an integer, got " + reprOf(obj));
        }
        if (arr.dtype().kind() == 'f') {
            return static_cast<std::uint64_t>(asInteger(obj, name, 0, LLONG_MAX));
        }
        i = arr.attr("item")();
    }
    if (PyObject_RichCompareBool(i.ptr(), py::int_(0).ptr(), Py_LT) == 1) {
        throw py::value_error(name + " must be >= 0, got " + reprOf(obj));
    }
    const unsigned long long v = PyLong_AsUnsignedLongLong(i.ptr());
    if (PyErr_Occurred()) {
        PyErr_Clear();
        throw py::value_error(name + " = " + reprOf(obj) + " does not fit 64 bits");
    }
    return v;
}

Vec3 asPoint(py::handle obj, const std::string& name) {
    py::array arr = asRealArray(obj, name);
    if (arr.size() != 3 || arr.ndim() != 1) {
        throw py::value_error(name + " must have shape (3,), got " + shapeString(arr));
    }
    const double* d = asDoubles(arr, name).data();
    const Vec3 p(d[0], d[1], d[2]);
    if (!p.allFinite()) throw py::value_error(name + " must be finite");
    return p;
}

py::array_t<double> matrixArray(py::ssize_t rows, py::ssize_t cols) {
    return py::array_t<double>(std::vector<py::ssize_t>{rows, cols});
}

py::array_t<double> rgbArray(const std::vector<Rgb>& v) {
    py::array_t<double> out = matrixArray(static_cast<py::ssize_t>(v.size()), 3);
    double* d = out.mutable_data();
    for (size_t i = 0; i < v.size(); ++i) {
        for (int c = 0; c < 3; ++c) d[3 * i + c] = v[i][c];
    }
    return out;
}

template <class T>
py::array_t<T> vectorArray(size_t n) {
    return py::array_t<T>(std::vector<py::ssize_t>{static_cast<py::ssize_t>(n)});
}

// ---------------------------------------------------------------------------
// Solver wrapper
// ---------------------------------------------------------------------------

// The hirad::Solver plus what the boundary needs to validate calls without
// the scene (the solver copied the scene; the Python Scene may change later)
// and a lock: solve() runs without the GIL, so another Python thread could
// otherwise read the solver while it is being written.
struct PySolver {
    std::unique_ptr<hirad::Solver> solver;
    int numFaces = 0;
    std::vector<hirad::MeshRange> meshes;
    std::mutex busy;
    std::atomic<bool> solving{false};  // readable without the lock, e.g. by a UI poll
};

// Held by every call that touches the solver; fails fast instead of waiting
// (waiting with the GIL held could deadlock a solve() whose progress callback
// needs the GIL).
class BusyGuard {
  public:
    explicit BusyGuard(PySolver& s) : lock_(s.busy, std::try_to_lock) {
        if (!lock_.owns_lock()) {
            throw std::runtime_error("hirad: the solver is busy: solve() runs in another thread");
        }
    }

  private:
    std::unique_lock<std::mutex> lock_;
};

// A method setting one of the solver's switches, under the busy guard.
auto switchSetter(void (hirad::Solver::*set)(bool)) {
    return [set](PySolver& s, bool on) {
        BusyGuard guard(s);
        (s.solver.get()->*set)(on);
    };
}

void requireSolved(const PySolver& s, const char* what) {
    if (!s.solver->solved()) throw std::runtime_error(std::string(what) + ": solve() first");
}

const char* const kSettingNames =
    "bf_epsilon, min_area, visibility_rays, max_iterations, tolerance, threads, seed, clustering";

hirad::SolverSettings settingsFromKwargs(const py::kwargs& kwargs) {
    hirad::SolverSettings s;
    for (auto item : kwargs) {
        const std::string key = py::str(item.first);
        const py::handle v = item.second;
        if (key == "bf_epsilon") {
            s.bfEpsilon = asReal(v, key);
        } else if (key == "min_area") {
            if (v.is_none()) {
                s.minArea = 0.0;  // automatic
            } else {
                s.minArea = asReal(v, key);
                // 0 means automatic in C++; from Python that is spelled None, so an
                // explicit 0 is most likely a mistake.
                if (!(s.minArea > 0)) {
                    throw py::value_error("setting min_area = " + reprOf(v) +
                                          ": must be > 0 (or None for automatic)");
                }
            }
        } else if (key == "visibility_rays") {
            s.visibilityRays = static_cast<int>(asInteger(v, key, INT_MIN, INT_MAX));
        } else if (key == "max_iterations") {
            s.maxIterations = static_cast<int>(asInteger(v, key, INT_MIN, INT_MAX));
        } else if (key == "tolerance") {
            s.tolerance = asReal(v, key);
        } else if (key == "threads") {
            s.threads = static_cast<int>(asInteger(v, key, INT_MIN, INT_MAX));
        } else if (key == "seed") {
            s.seed = asSeed(v, key);
        } else if (key == "clustering") {
            if (py::isinstance<py::bool_>(v)) {
                s.clustering = v.cast<bool>() ? hirad::Clustering::kOn : hirad::Clustering::kOff;
            } else if (py::isinstance<py::str>(v) && v.cast<std::string>() == "auto") {
                s.clustering = hirad::Clustering::kAuto;
            } else {
                throw py::value_error("setting clustering = " + reprOf(v) +
                                      ": must be True, False or 'auto'");
            }
        } else {
            throw py::value_error("unknown setting '" + key + "'; settings are: " + kSettingNames);
        }
    }
    s.validate();
    return s;
}

py::dict settingsDict(const hirad::SolverSettings& s) {
    py::dict d;
    d["bf_epsilon"] = s.bfEpsilon;
    d["min_area"] = s.minArea > 0 ? py::object(py::float_(s.minArea)) : py::object(py::none());
    d["visibility_rays"] = s.visibilityRays;
    d["max_iterations"] = s.maxIterations;
    d["tolerance"] = s.tolerance;
    d["threads"] = s.threads;
    d["seed"] = s.seed;
    d["clustering"] = s.clustering == hirad::Clustering::kAuto
                          ? py::object(py::str("auto"))
                          : py::object(py::bool_(s.clustering == hirad::Clustering::kOn));
    return d;
}

py::dict statsDict(const hirad::SolverStats& s) {
    py::dict d;
    d["input_faces"] = s.inputFaces;
    d["skipped_faces"] = s.skippedFaces;
    d["covered_faces"] = s.coveredFaces;
    d["covered_area"] = s.coveredArea;
    d["root_patches"] = s.rootPatches;
    d["elements"] = s.elements;
    d["leaves"] = s.leaves;
    d["links"] = s.links;
    d["clusters"] = s.clusters;
    d["rays"] = s.rays;
    d["iterations"] = s.iterations;
    d["sweeps"] = s.sweeps;
    d["seconds"] = s.seconds;
    d["link_seconds"] = s.linkSeconds;
    d["gather_seconds"] = s.gatherSeconds;
    d["ray_cpu_seconds"] = s.rayCpuSeconds;
    d["min_area"] = s.minArea;
    d["last_change"] = s.lastChange;
    d["threads"] = s.threads;
    d["last_update_seconds"] = s.lastUpdateSeconds;
    d["last_update_method"] = s.lastUpdateMethod;
    d["elements_added"] = s.elementsAdded;
    d["links_added"] = s.linksAdded;
    d["element_bytes"] = s.elementBytes;
    d["visibility_cache_bytes"] = s.visibilityCacheBytes;
    d["link_bytes"] = s.linkBytes;
    d["bytes_per_element"] = s.elements > 0 ? double(s.elementBytes) / double(s.elements) : 0.0;
    d["bytes_per_link"] = s.links > 0 ? double(s.linkBytes) / double(s.links) : 0.0;
    d["peak_memory_bytes"] = s.peakMemoryBytes;
    return d;
}

std::unique_ptr<PySolver> makeSolver(const hirad::Scene& scene, const py::kwargs& kwargs) {
    const hirad::SolverSettings settings = settingsFromKwargs(kwargs);
    auto s = std::make_unique<PySolver>();
    s->solver = std::make_unique<hirad::Solver>(scene, settings);
    s->numFaces = scene.numFaces();
    for (int m = 0; m < scene.numMeshes(); ++m) s->meshes.push_back(scene.mesh(m));
    return s;
}

// Runs the solve without the GIL. The progress callback (and a check for
// Ctrl-C) runs with the GIL re-acquired. A Python exception raised there
// cancels the solve and is re-raised here instead of Cancelled.
void solve(PySolver& self, const py::object& progress) {
    if (!progress.is_none() && !PyCallable_Check(progress.ptr())) {
        throw py::type_error("progress must be callable or None, got " + reprOf(progress));
    }
    BusyGuard guard(self);
    struct SolvingFlag {
        std::atomic<bool>& flag;
        explicit SolvingFlag(std::atomic<bool>& f) : flag(f) { flag = true; }
        ~SolvingFlag() { flag = false; }
    } solvingFlag(self.solving);
    std::unique_ptr<py::error_already_set> pending;  // touched only with the GIL held
    const hirad::ProgressCallback callback = [&progress, &pending](double fraction) -> bool {
        py::gil_scoped_acquire gil;
        try {
            if (PyErr_CheckSignals() != 0) throw py::error_already_set();
            if (progress.is_none()) return true;
            const py::object result = progress(fraction);
            if (result.is_none()) return true;  // a callback that only reports
            const int truth = PyObject_IsTrue(result.ptr());
            if (truth < 0) throw py::error_already_set();
            return truth == 1;
        } catch (py::error_already_set& e) {
            if (!pending) pending = std::make_unique<py::error_already_set>(std::move(e));
            return false;
        } catch (const std::exception& e) {
            if (!pending) {
                PyErr_SetString(PyExc_RuntimeError, e.what());
                pending = std::make_unique<py::error_already_set>();
            }
            return false;
        }
    };
    try {
        py::gil_scoped_release release;
        self.solver->solve(callback);
    } catch (const hirad::Cancelled&) {
        if (pending) throw py::error_already_set(*pending);
        throw;
    }
    if (pending) throw py::error_already_set(*pending);
}

// The (face id, point) pairs of a point query `call` (radiosity_at,
// sample_points), checked: ids in range, points finite.
std::pair<std::vector<int>, std::vector<Vec3>> pointQuery(const PySolver& self, py::handle faceIds,
                                                          py::handle points,
                                                          const std::string& call) {
    const DoubleArray p = asMatrix(points, "points", -1, 3, "K");
    const py::ssize_t k = p.size() / 3;
    std::vector<int> faces;
    py::array idArr = asRealArray(faceIds, "face_ids");
    if (idArr.ndim() == 0) {
        // One face for all points.
        faces.assign(static_cast<size_t>(k),
                     static_cast<int>(asInteger(faceIds, "face_ids", INT_MIN, INT_MAX)));
    } else {
        faces = asIntVector(idArr, "face_ids");
    }
    if (static_cast<py::ssize_t>(faces.size()) != k) {
        throw py::value_error("face_ids has " + std::to_string(faces.size()) +
                              " entries but points has " + std::to_string(k) + " rows");
    }
    // Checked here too (the core documents the same checks): an out-of-range
    // id must never reach an array index.
    for (size_t i = 0; i < faces.size(); ++i) {
        if (faces[i] < 0 || faces[i] >= self.numFaces) {
            throw py::value_error(call + ": face_ids[" + std::to_string(i) + "]: face " +
                                  std::to_string(faces[i]) + " outside [0, " +
                                  std::to_string(self.numFaces) + ")");
        }
    }
    const std::vector<Vec3> pts = toVec3s(p);
    for (size_t i = 0; i < pts.size(); ++i) {
        if (!pts[i].allFinite()) {
            throw py::value_error(call + ": points[" + std::to_string(i) + "] is not finite");
        }
    }
    return {faces, pts};
}

py::array_t<double> radiosityAt(PySolver& self, py::handle faceIds, py::handle points,
                                bool gather) {
    const auto [faces, pts] = pointQuery(self, faceIds, points, "radiosity_at");
    BusyGuard guard(self);
    requireSolved(self, "radiosity_at");
    if (!gather) return rgbArray(self.solver->radiosityAt(faces, pts));
    std::vector<hirad::Rgb> values;
    {
        // Seconds for thousands of points: other Python threads may run.
        py::gil_scoped_release release;
        values = self.solver->gatherAt(faces, pts);
    }
    return rgbArray(values);
}

// Prepared samples of a solver (hirad::SamplePoints); keeps the solver alive.
struct PySamplePoints {
    std::unique_ptr<hirad::SamplePoints> samples;
    PySolver* solver = nullptr;
};

PySamplePoints samplePoints(PySolver& self, py::handle faceIds, py::handle points,
                            bool exactNewLights, bool newLightShapes) {
    const auto [faces, pts] = pointQuery(self, faceIds, points, "sample_points");
    BusyGuard guard(self);
    requireSolved(self, "sample_points");
    PySamplePoints out;
    out.solver = &self;
    py::gil_scoped_release release;
    out.samples = self.solver->samplePoints(faces, pts, -1, exactNewLights, newLightShapes);
    return out;
}

py::dict samplePointsStats(const hirad::SamplePoints::Stats& s) {
    py::dict d;
    d["samples"] = s.samples;
    d["links"] = s.links;
    d["terms"] = s.terms;
    d["light_terms"] = s.lightTerms;
    d["bytes"] = s.bytes;
    d["bytes_per_sample"] = s.samples > 0 ? double(s.bytes) / double(s.samples) : 0.0;
    d["regathered"] = s.regathered;
    d["relinked"] = s.relinked;
    d["links_gathered"] = s.linksGathered;
    d["refresh_seconds"] = s.refreshSeconds;
    return d;
}

py::array_t<double> vertexRadiosity(PySolver& self, py::handle mesh) {
    const long long m = asInteger(mesh, "mesh", LLONG_MIN, LLONG_MAX);
    if (m < 0 || m >= static_cast<long long>(self.meshes.size())) {
        throw py::value_error("vertex_radiosity: mesh " + std::to_string(m) + " outside [0, " +
                              std::to_string(self.meshes.size()) + ")");
    }
    BusyGuard guard(self);
    requireSolved(self, "vertex_radiosity");
    return rgbArray(self.solver->vertexRadiosity(static_cast<int>(m)));
}

py::dict elementsDict(PySolver& self) {
    BusyGuard guard(self);
    const std::vector<hirad::ElementInfo> el = self.solver->elementInfo();
    const size_t n = el.size();
    auto face = vectorArray<std::int64_t>(n), parent = vectorArray<std::int64_t>(n),
         level = vectorArray<std::int64_t>(n);
    auto area = vectorArray<double>(n);
    auto leaf = vectorArray<bool>(n);
    auto centroid = matrixArray(n, 3), normal = matrixArray(n, 3), radiosity = matrixArray(n, 3),
         emission = matrixArray(n, 3), scale = matrixArray(n, 3);
    std::int64_t *pf = face.mutable_data(), *pp = parent.mutable_data(), *pl = level.mutable_data();
    double* pa = area.mutable_data();
    bool* pleaf = leaf.mutable_data();
    double *pc = centroid.mutable_data(), *pn = normal.mutable_data(),
           *pr = radiosity.mutable_data(), *pe = emission.mutable_data(),
           *ps = scale.mutable_data();
    for (size_t i = 0; i < n; ++i) {
        pf[i] = el[i].face;
        pp[i] = el[i].parent;
        pl[i] = el[i].level;
        pa[i] = el[i].area;
        pleaf[i] = el[i].leaf;
        for (int c = 0; c < 3; ++c) {
            pc[3 * i + c] = el[i].centroid[c];
            pn[3 * i + c] = el[i].normal[c];
            pr[3 * i + c] = el[i].radiosity[c];
            pe[3 * i + c] = el[i].emission[c];
            ps[3 * i + c] = el[i].transportScale[c];
        }
    }
    py::dict d;
    d["face"] = face;
    d["parent"] = parent;
    d["level"] = level;
    d["area"] = area;
    d["centroid"] = centroid;
    d["normal"] = normal;
    d["radiosity"] = radiosity;
    d["emission"] = emission;
    d["leaf"] = leaf;
    d["transport_scale"] = scale;
    return d;
}

py::dict linksDict(PySolver& self) {
    BusyGuard guard(self);
    const std::vector<hirad::LinkInfo> links = self.solver->linkInfo();
    const size_t n = links.size();
    auto receiver = vectorArray<std::int64_t>(n), source = vectorArray<std::int64_t>(n);
    auto ff = vectorArray<double>(n), vis = vectorArray<double>(n);
    std::int64_t *pr = receiver.mutable_data(), *ps = source.mutable_data();
    double *pf = ff.mutable_data(), *pv = vis.mutable_data();
    for (size_t i = 0; i < n; ++i) {
        pr[i] = links[i].receiver;
        ps[i] = links[i].source;
        pf[i] = links[i].formFactor;
        pv[i] = links[i].visibility;
    }
    py::dict d;
    d["receiver"] = receiver;
    d["source"] = source;
    d["form_factor"] = ff;
    d["visibility"] = vis;
    return d;
}

// --- dynamic lights (seed paper §3) -----------------------------------------

hirad::Rgb asEmission(py::handle obj, const std::string& name) {
    const DoubleArray a = asDoubles(asRealArray(obj, name), name);
    if (a.size() != 3) {
        throw py::value_error(name + " must have shape (3,), got " + shapeString(a));
    }
    return hirad::Rgb(a.data()[0], a.data()[1], a.data()[2]);
}

hirad::UpdateMethod asMethod(py::handle obj) {
    if (!py::isinstance<py::str>(obj)) {
        throw py::value_error("method must be 'naive', 'ar' or 'fe', got " + reprOf(obj));
    }
    return hirad::parseUpdateMethod(obj.cast<std::string>());
}

int checkedFace(const PySolver& self, py::handle face, const char* what) {
    const long long f = asInteger(face, "face_id", LLONG_MIN, LLONG_MAX);
    if (f < 0 || f >= self.numFaces) {
        throw py::value_error(std::string(what) + ": face " + std::to_string(f) + " outside [0, " +
                              std::to_string(self.numFaces) + ")");
    }
    return static_cast<int>(f);
}

int addLight(PySolver& self, py::handle face, py::handle polygon, py::handle emission,
             py::handle method) {
    const int f = checkedFace(self, face, "add_light");
    const std::vector<Vec3> poly = toVec3s(asMatrix(polygon, "polygon", -1, 3, "M"));
    const hirad::Rgb e = asEmission(emission, "emission");
    const hirad::UpdateMethod m = asMethod(method);
    BusyGuard guard(self);
    py::gil_scoped_release release;
    return self.solver->addLight(f, poly, e, m);
}

// A (H, W) float mask in [0, 1] and the face's (n, 2) UVs, checked.
struct MaskInput {
    std::vector<float> values;
    int height = 0, width = 0;
    std::vector<hirad::Vec2> uvs;
};

MaskInput asMask(py::handle mask, py::handle uvs, const std::string& where) {
    py::array arr = asRealArray(mask, where + "mask");
    if (arr.dtype().kind() != 'f') {
        throw py::value_error(where + "mask must be a float array, got dtype " +
                              std::string(py::str(arr.dtype())));
    }
    if (arr.ndim() != 2 || arr.shape(0) < 1 || arr.shape(1) < 1) {
        throw py::value_error(where + "mask must have shape (H, W), got " + shapeString(arr));
    }
    MaskInput in;
    const DoubleArray md = asDoubles(arr, where + "mask");
    in.values.resize(static_cast<size_t>(md.size()));
    for (py::ssize_t i = 0; i < md.size(); ++i) {
        const double v = md.data()[i];
        if (!std::isfinite(v) || v < 0 || v > 1) {
            throw py::value_error(where + "mask value " + std::to_string(v) + " at flat index " +
                                  std::to_string(i) + " is not in [0, 1]");
        }
        in.values[static_cast<size_t>(i)] = static_cast<float>(v);
    }
    const DoubleArray uv = asMatrix(uvs, (where + "uvs").c_str(), -1, 2, "n");
    for (py::ssize_t i = 0; i < uv.size() / 2; ++i) {
        in.uvs.emplace_back(uv.data()[2 * i], uv.data()[2 * i + 1]);
        if (!in.uvs.back().allFinite()) {
            throw py::value_error(where + "uvs[" + std::to_string(i) + "] is not finite");
        }
    }
    in.height = static_cast<int>(arr.shape(0));
    in.width = static_cast<int>(arr.shape(1));
    return in;
}

int addMaskLight(PySolver& self, py::handle face, py::handle mask, py::handle uvs,
                 py::handle emission, py::handle method) {
    const int f = checkedFace(self, face, "add_mask_light");
    const MaskInput in = asMask(mask, uvs, "");
    const hirad::Rgb e = asEmission(emission, "emission");
    const hirad::UpdateMethod m = asMethod(method);
    BusyGuard guard(self);
    py::gil_scoped_release release;
    return self.solver->addMaskLight(f, in.values, in.height, in.width, in.uvs, e, m);
}

// edit_lights(add=[{"face", "polygon" | "mask" + "uvs", "emission"}, ...],
//             remove=[id, ...], set_emission=[(id, emission), ...], method)
py::list editLights(PySolver& self, py::handle add, py::handle remove, py::handle setEmission,
                    py::handle method) {
    hirad::Solver::LightEdits edits;
    if (!add.is_none()) {
        size_t k = 0;
        for (py::handle item : py::iter(add)) {
            const std::string where = "add[" + std::to_string(k++) + "]: ";
            if (!py::isinstance<py::dict>(item)) {
                throw py::type_error(where +
                                     "expected a dict with face, emission and polygon "
                                     "or mask + uvs");
            }
            const py::dict d = py::reinterpret_borrow<py::dict>(item);
            auto field = [&](const char* name) -> py::object {
                if (!d.contains(name)) throw py::value_error(where + "missing \"" + name + "\"");
                return d[name];
            };
            hirad::Solver::NewLight nl;
            nl.face = checkedFace(self, field("face"), "edit_lights");
            nl.emission = asEmission(field("emission"), (where + "emission").c_str());
            const bool polygon = d.contains("polygon"), masked = d.contains("mask");
            if (polygon == masked) {
                throw py::value_error(where + "give either \"polygon\" or \"mask\" (+ \"uvs\")");
            }
            if (polygon) {
                nl.polygon =
                    toVec3s(asMatrix(d["polygon"], (where + "polygon").c_str(), -1, 3, "M"));
            } else {
                MaskInput in = asMask(d["mask"], field("uvs"), where);
                nl.mask = std::move(in.values);
                nl.maskHeight = in.height;
                nl.maskWidth = in.width;
                nl.uvs = std::move(in.uvs);
            }
            edits.add.push_back(std::move(nl));
        }
    }
    if (!remove.is_none()) {
        size_t k = 0;
        for (py::handle id : py::iter(remove)) {
            const std::string where = "remove[" + std::to_string(k++) + "]";
            edits.remove.push_back(
                static_cast<int>(asInteger(id, where.c_str(), INT_MIN, INT_MAX)));
        }
    }
    if (!setEmission.is_none()) {
        size_t k = 0;
        for (py::handle pair : py::iter(setEmission)) {
            const std::string where = "set_emission[" + std::to_string(k++) + "]";
            const py::tuple t = py::reinterpret_borrow<py::object>(pair).cast<py::tuple>();
            if (t.size() != 2) throw py::value_error(where + ": expected (light id, emission)");
            edits.setEmission.emplace_back(
                static_cast<int>(asInteger(t[0], where.c_str(), INT_MIN, INT_MAX)),
                asEmission(t[1], (where + " emission").c_str()));
        }
    }
    const hirad::UpdateMethod m = asMethod(method);
    std::vector<int> ids;
    {
        BusyGuard guard(self);
        py::gil_scoped_release release;
        ids = self.solver->editLights(edits, m);
    }
    py::list out;
    for (int id : ids) out.append(id);
    return out;
}

void removeLight(PySolver& self, py::handle light, py::handle method) {
    const long long id = asInteger(light, "light", INT_MIN, INT_MAX);
    const hirad::UpdateMethod m = asMethod(method);
    BusyGuard guard(self);
    py::gil_scoped_release release;
    self.solver->removeLight(static_cast<int>(id), m);
}

void setLightEmission(PySolver& self, py::handle light, py::handle emission, py::handle method) {
    const long long id = asInteger(light, "light", INT_MIN, INT_MAX);
    const hirad::Rgb e = asEmission(emission, "emission");
    const hirad::UpdateMethod m = asMethod(method);
    BusyGuard guard(self);
    py::gil_scoped_release release;
    self.solver->setLightEmission(static_cast<int>(id), e, m);
}

py::list lightsList(PySolver& self) {
    BusyGuard guard(self);
    py::list out;
    for (const hirad::LightInfo& l : self.solver->lights()) {
        py::dict d;
        d["id"] = l.id;
        d["face"] = l.face;
        d["kind"] = l.kind;
        d["emission"] = rgbArray({l.emission}).attr("reshape")(3);
        out.append(d);
    }
    return out;
}

std::string solverRepr(PySolver& self) {
    std::unique_lock<std::mutex> lock(self.busy, std::try_to_lock);
    if (!lock.owns_lock()) return "Solver(<solving>)";  // repr must not raise
    return "Solver(" + self.solver->settings().ToString() +
           ", solved=" + (self.solver->solved() ? "True" : "False") + ", " +
           self.solver->stats().ToString() + ")";
}

// ---------------------------------------------------------------------------
// Scene
// ---------------------------------------------------------------------------

int addMesh(hirad::Scene& scene, py::handle vertices, py::handle faceSizes, py::handle faceIndices,
            py::handle reflectance, py::handle emission) {
    const DoubleArray v = asMatrix(vertices, "vertices", -1, 3, "V");
    const std::vector<int> sizes = asIntVector(faceSizes, "face_sizes");
    const std::vector<int> indices = asIntVector(faceIndices, "face_indices");
    const auto nF = static_cast<py::ssize_t>(sizes.size());
    const DoubleArray r = asMatrix(reflectance, "reflectance", nF, 3, "F");
    std::vector<Rgb> e;
    if (!emission.is_none()) e = toRgbs(asMatrix(emission, "emission", nF, 3, "F"));
    return scene.addMesh(toVec3s(v), sizes, indices, toRgbs(r), e);
}

int checkedMesh(const hirad::Scene& scene, py::handle mesh, const char* what) {
    const long long m = asInteger(mesh, "mesh", LLONG_MIN, LLONG_MAX);
    if (m < 0 || m >= scene.numMeshes()) {
        throw py::value_error(std::string(what) + ": mesh " + std::to_string(m) + " outside [0, " +
                              std::to_string(scene.numMeshes()) + ")");
    }
    return static_cast<int>(m);
}

py::dict meshRangeDict(const hirad::MeshRange& r) {
    py::dict d;
    d["first_vertex"] = r.firstVertex;
    d["num_vertices"] = r.numVertices;
    d["first_face"] = r.firstFace;
    d["num_faces"] = r.numFaces;
    return d;
}

py::array_t<double> vec3Array(const Vec3& p) {
    auto out = vectorArray<double>(3);
    for (int c = 0; c < 3; ++c) out.mutable_data()[c] = p[c];
    return out;
}

std::string asPath(py::handle obj) {
    try {
        return py::str(py::module_::import("os").attr("fspath")(obj));
    } catch (const py::error_already_set&) {
        throw py::value_error("path must be a str or os.PathLike, got " + reprOf(obj));
    }
}

// ---------------------------------------------------------------------------
// Registrations, one area each
// ---------------------------------------------------------------------------

void registerExceptions(py::module_& m) {
    py::register_exception<hirad::Cancelled>(m, "Cancelled");
    // A ValueError, so callers may catch either.
    py::register_exception<hirad::InvalidInput>(m, "InvalidInput", PyExc_ValueError);
}

void registerScene(py::module_& m) {
    py::class_<hirad::Scene>(m, "Scene",
                             "Meshes of one-sided polygonal faces with per-face reflectance "
                             "and emitted radiance.")
        .def(py::init<>())
        .def("add_mesh", &addMesh, py::arg("vertices"), py::arg("face_sizes"),
             py::arg("face_indices"), py::arg("reflectance"), py::arg("emission") = py::none(),
             R"doc(Adds a mesh; returns the scene-wide id of its first face.

vertices:     (V, 3) float, world space (scene units, e.g. metres).
face_sizes:   (F,) int, corner count of each face, each >= 3.
face_indices: (sum(face_sizes),) int in [0, V), face after face, counter-clockwise
              seen from the lit side.
reflectance:  (F, 3) float, each channel in [0, 1).
emission:     (F, 3) float radiance >= 0 (W sr^-1 m^-2), or None for none.
Face ids run on across meshes. Raises ValueError naming the offending array, face or
vertex; the scene is unchanged after an error.)doc")
        .def_property_readonly("num_faces", &hirad::Scene::numFaces)
        .def_property_readonly("num_meshes", &hirad::Scene::numMeshes)
        .def_property_readonly("num_vertices", &hirad::Scene::numVertices)
        .def(
            "mesh_range",
            [](const hirad::Scene& s, py::handle mesh) {
                return meshRangeDict(s.mesh(checkedMesh(s, mesh, "mesh_range")));
            },
            py::arg("mesh"),
            "Dict first_vertex, num_vertices, first_face, num_faces of mesh number `mesh` "
            "(scene-wide indices).")
        .def(
            "mesh_of_face",
            [](const hirad::Scene& s, py::handle face) {
                const long long f = asInteger(face, "face", LLONG_MIN, LLONG_MAX);
                if (f < 0 || f >= s.numFaces()) {
                    throw py::value_error("mesh_of_face: face " + std::to_string(f) +
                                          " outside [0, " + std::to_string(s.numFaces()) + ")");
                }
                return s.meshOfFace(static_cast<int>(f));
            },
            py::arg("face"), "The mesh number that scene-wide face id `face` belongs to.")
        .def(
            "bounds_min", [](const hirad::Scene& s) { return vec3Array(s.boundsMin()); },
            "(3,) axis-aligned lower bound of all vertices (zeros for an empty scene).")
        .def(
            "bounds_max", [](const hirad::Scene& s) { return vec3Array(s.boundsMax()); },
            "(3,) axis-aligned upper bound of all vertices (zeros for an empty scene).")
        .def("__repr__", &hirad::Scene::ToString);
}

void registerSolver(py::module_& m) {
    const hirad::SolverSettings defaults;
    std::ostringstream initDoc;
    initDoc << "Solver(scene, **settings)\n\n"
               "Copies what it needs from `scene` (later changes to the scene do not reach "
               "it).\nKeyword settings and defaults:\n"
            << "  bf_epsilon=" << defaults.bfEpsilon
            << "      BF refinement threshold, relative to the emitted power; 0 = uniform\n"
            << "  min_area=None       smallest element area (scene units^2); None = automatic\n"
            << "  visibility_rays=" << defaults.visibilityRays
            << "  shadow rays per link; 0 = no occlusion\n"
            << "  max_iterations=" << defaults.maxIterations << "  refinement passes cap\n"
            << "  tolerance=" << defaults.tolerance << "      convergence, relative change\n"
            << "  threads=" << defaults.threads << "           worker threads; 0 = all cores\n"
            << "  seed=" << defaults.seed << "              visibility jitter seed\n"
            << "  clustering='auto'   True, False, or 'auto' (cluster above "
            << hirad::SolverSettings::autoClusterPatches() << " root patches)\n"
            << "Unknown or out-of-range settings raise ValueError naming the setting.";

    py::class_<PySamplePoints>(m, "SamplePoints",
                               "Prepared samples of a Solver (Solver.sample_points).")
        .def(
            "radiance",
            [](PySamplePoints& p) {
                BusyGuard guard(*p.solver);
                std::vector<hirad::Rgb> values;
                {
                    py::gil_scoped_release release;
                    values = p.samples->radiance();
                }
                return rgbArray(values);
            },
            "(K, 3) float64 outgoing radiance (emission included) at the points, refreshed "
            "first if the solver changed since the last call.")
        .def(
            "regather",
            [](PySamplePoints& p) {
                BusyGuard guard(*p.solver);
                py::gil_scoped_release release;
                p.samples->regather();
            },
            "Gathers every point again from the current solution (new lights then get their "
            "exact coverage).")
        .def(
            "stats", [](const PySamplePoints& p) { return samplePointsStats(p.samples->stats()); },
            "Dict: samples, links, terms, light_terms, bytes, bytes_per_sample, and of the last "
            "refresh: regathered (points gathered whole), relinked (points with new links), "
            "links_gathered, refresh_seconds.")
        .def("__len__", [](const PySamplePoints& p) { return p.samples->size(); });

    py::class_<PySolver>(m, "Solver",
                         "Hierarchical radiosity solver (Hanrahan, Salzman, "
                         "Aupperle, SIGGRAPH 1991).")
        .def(py::init(&makeSolver), py::arg("scene"), initDoc.str().c_str())
        .def("solve", &solve, py::arg("progress") = py::none(),
             R"doc(Full hierarchical solve. Runs without the GIL.

progress: optional callable, called between refinement passes (with the GIL) with a float
in [0, 1]; returning False cancels and raises _hirad.Cancelled (an exception raised by the
callback, or Ctrl-C, cancels too and is re-raised). After a cancel the solver keeps its
previous solution.)doc")
        .def_property_readonly("solved",
                               [](PySolver& s) {
                                   BusyGuard guard(s);
                                   return s.solver->solved();
                               })
        .def("add_light", &addLight, py::arg("face_id"), py::arg("polygon"), py::arg("emission"),
             py::arg("method") = "ar",
             "Adds a polygon light on face face_id (polygon (M, 3) world points on its "
             "plane; emission (3,) radiance; method 'naive', 'ar' or 'fe'). Returns its id.")
        .def("add_mask_light", &addMaskLight, py::arg("face_id"), py::arg("mask"), py::arg("uvs"),
             py::arg("emission"), py::arg("method") = "ar",
             "Adds a light painted as a coverage mask (H, W) in [0, 1] over the face's UVs "
             "(uvs (n, 2): one per face corner; row 0 of the mask is v = 0). Returns its id.")
        .def("remove_light", &removeLight, py::arg("light"), py::arg("method") = "ar")
        .def("edit_lights", &editLights, py::arg("add") = py::none(),
             py::arg("remove") = py::none(), py::arg("set_emission") = py::none(),
             py::arg("method") = "fe",
             "Many light edits, one update. add: dicts {face, emission, polygon} or {face, "
             "emission, mask, uvs}; remove: light ids; set_emission: (id, emission) pairs. All "
             "are checked first (any error raises and changes nothing), then the solution is "
             "updated once by `method`. Returns the ids of the added lights, in order.")
        .def("set_light_emission", &setLightEmission, py::arg("light"), py::arg("emission"),
             py::arg("method") = "ar")
        .def("lights", &lightsList, "List of dicts: id, face, kind, emission.")
        .def("set_refine_receivers", switchSetter(&hirad::Solver::setRefineReceivers),
             py::arg("on"),
             "AR option: the new light's links may also refine their receivers (sharper new "
             "shadows).")
        .def("set_fold_on_remove", switchSetter(&hirad::Solver::setFoldOnRemove), py::arg("on"),
             "Mesh folding (on by default): removing a light that AR refined for puts the mesh "
             "back as it was before it, once every later AR light is gone too. Off keeps AR's "
             "refinement.")
        .def("set_correction_by_parts", switchSetter(&hirad::Solver::setCorrectionByParts),
             py::arg("on"),
             "On by default: a light update re-evaluates the leaf transport correction for its "
             "own faces only (unclustered scenes). Off re-evaluates it for every face changed "
             "since the last solve: the reference the default is tested against.")
        .def(
            "set_bounce_correction",
            [](PySolver& s, py::handle mode) {
                BusyGuard guard(s);
                using B = hirad::Solver::BounceCorrection;
                B m;
                if (py::isinstance<py::bool_>(mode)) {
                    m = mode.cast<bool>() ? B::kOn : B::kOff;
                } else if (py::isinstance<py::str>(mode) && mode.cast<std::string>() == "auto") {
                    m = B::kAuto;
                } else {
                    throw py::value_error(
                        "set_bounce_correction: mode must be True, False or "
                        "'auto', got " +
                        reprOf(mode));
                }
                s.solver->setBounceCorrection(m);
            },
            py::arg("mode"),
            "The bounced light's correction after a light update (unclustered scenes): the "
            "change of the reflected light evaluated at leaf resolution, then swept again, so "
            "the new light's bounces keep their energy. 'auto' (the default): AR updates, and "
            "FE updates after an AR one. True: FE updates too, at AR's "
            "reach (5 to 15 times FE's "
            "update time, more accurate). False: none (faster, loses some light).")
        .def("radiosity_at", &radiosityAt, py::arg("face_ids"), py::arg("points"),
             py::arg("gather") = true,
             R"doc(Outgoing radiance (emission included) at world points on given faces.

face_ids: (K,) int scene-wide face ids (or one int for all points).
points:   (K, 3) float world points; points off the face are clamped onto it.
gather:   True (default): a final gather at each point, every link that
          reaches the point's element re-evaluated from the point (its own form
          factors and shadow rays, settings' visibility_rays per link). False:
          the smooth reconstruction read off the elements, much faster and
          further from the true light.
Returns (K, 3) float64 radiance. Raises RuntimeError before solve().)doc")
        .def(
            "emission_at",
            [](PySolver& self, py::handle faceIds, py::handle points) {
                const auto [faces, pts] = pointQuery(self, faceIds, points, "emission_at");
                BusyGuard guard(self);
                requireSolved(self, "emission_at");
                return rgbArray(self.solver->emissionAt(faces, pts));
            },
            py::arg("face_ids"), py::arg("points"),
            "(K, 3) float64: the emission alone at the points (the faces' own plus each "
            "light's coverage there, exact as in radiosity_at; 0 where another face covers the "
            "face). Arguments as radiosity_at.")
        .def("sample_points", &samplePoints, py::arg("face_ids"), py::arg("points"),
             py::arg("exact_new_lights") = true, py::arg("new_light_shapes") = false,
             py::keep_alive<0, 1>(),
             R"doc(Prepared samples: the final gather at fixed points, kept current.

face_ids, points: as radiosity_at. Gathers the points now (as radiosity_at with
gather=True) and keeps each link's weights, so that after add_light,
edit_lights, remove_light or set_light_emission (any method) radiance()
refreshes them by a sparse product over the new radiosities: a link still
there keeps its weights; a new one (AR's refinement), and one to an element
of a face that got a new light (its exact coverage, rays drawn by its light),
is gathered from the point; every point is gathered again after a naive
update or solve(). A point's own emission is always exact.
exact_new_lights=False: a light added later reaches the points through the
radiosities alone (its mean coverage of the sources' elements; the links'
rays kept), a sparse product even then: for sequences whose lights change
at every frame. new_light_shapes=True (with exact_new_lights=False): such a
light also brings its exact coverage of each source (its shape at the
point) times the visibility the link's rays found when gathered: no new
rays (live previews). Returns a SamplePoints.)doc")
        .def(
            "face_radiosity",
            [](PySolver& s) {
                BusyGuard guard(s);
                requireSolved(s, "face_radiosity");
                return rgbArray(s.solver->faceRadiosity());
            },
            "(F, 3) float64: area-weighted mean outgoing radiance per input face (skipped "
            "faces get their emission). Raises RuntimeError before solve().")
        .def("vertex_radiosity", &vertexRadiosity, py::arg("mesh"),
             "(V, 3) float64 outgoing radiance at the vertices of mesh number `mesh`. Raises "
             "RuntimeError before solve().")
        .def(
            "stats",
            [](PySolver& s) {
                BusyGuard guard(s);
                return statsDict(s.solver->stats());
            },
            "Dict of the last solve's statistics (snake_case SolverStats fields).")
        .def(
            "settings",
            [](PySolver& s) {
                BusyGuard guard(s);
                return settingsDict(s.solver->settings());
            },
            "Dict of the settings in force; Solver(scene, **solver.settings()) rebuilds it.")
        .def("elements", &elementsDict,
             "Dict of arrays over the N quadtree nodes: face, parent (-1 for roots), level "
             "(N,) int64; area (N,); centroid, normal, radiosity, emission (N, 3) float64; "
             "leaf (N,) bool.")
        .def("links", &linksDict,
             "Dict of arrays over the L links: receiver, source (L,) int64 element ids (index "
             "elements()); form_factor (unoccluded, receiver <- source), visibility in [0, 1] "
             "(L,) float64.")
        .def_property_readonly(
            "busy", [](const PySolver& s) { return s.solving.load(); },
            "True while solve() runs (in another thread); other calls then raise RuntimeError.")
        .def_property_readonly("num_faces", [](const PySolver& s) { return s.numFaces; })
        .def("__repr__", &solverRepr);

    m.def(
        "default_settings", [] { return settingsDict(hirad::SolverSettings{}); },
        "Dict of the default solver settings (the keyword arguments of Solver).");
}

void registerFormFactors(py::module_& m) {
    m.def(
        "point_to_polygon_form_factor",
        [](py::handle x, py::handle n, py::handle polygon) {
            const Vec3 px = asPoint(x, "x");
            Vec3 pn = asPoint(n, "n");
            if (!(pn.norm() > 0)) throw py::value_error("n must be a nonzero normal");
            pn.normalize();
            const DoubleArray poly = asMatrix(polygon, "polygon", -1, 3, "P");
            const std::vector<Vec3> corners = toVec3s(poly);
            if (corners.size() < 3) {
                throw py::value_error("polygon needs >= 3 corners, got " +
                                      std::to_string(corners.size()));
            }
            for (size_t i = 0; i < corners.size(); ++i) {
                if (!corners[i].allFinite()) {
                    throw py::value_error("polygon corner " + std::to_string(i) + " is not finite");
                }
            }
            return hirad::pointToPolygonFormFactor(px, pn, corners);
        },
        py::arg("x"), py::arg("n"), py::arg("polygon"),
        "Lambert's differential-area-to-polygon form factor from point x (3,) with normal n "
        "(3,; normalized here) to a one-sided polygon (P, 3), P >= 3, counter-clockwise seen "
        "from its radiating side. Unoccluded.");

    const auto positive = [](py::handle v, const char* name) {
        const double d = asReal(v, name);
        if (!(d > 0)) throw py::value_error(std::string(name) + " must be > 0, got " + reprOf(v));
        return d;
    };
    m.def(
        "parallel_rectangles_form_factor",
        [positive](py::handle a, py::handle b, py::handle c) {
            return hirad::parallelRectanglesFormFactor(positive(a, "a"), positive(b, "b"),
                                                       positive(c, "c"));
        },
        py::arg("a"), py::arg("b"), py::arg("c"),
        "Form factor between directly opposed parallel a x b rectangles at distance c "
        "(Howell's catalogue, C-11).");
    m.def(
        "perpendicular_rectangles_form_factor",
        [positive](py::handle l, py::handle w, py::handle h) {
            return hirad::perpendicularRectanglesFormFactor(positive(l, "l"), positive(w, "w"),
                                                            positive(h, "h"));
        },
        py::arg("l"), py::arg("w"), py::arg("h"),
        "Form factor from a l x w rectangle to a l x h rectangle perpendicular to it, "
        "sharing the edge of length l (Howell's catalogue, C-14).");
}

void registerObjIo(py::module_& m) {
    m.def(
        "load_obj",
        [](py::handle path) {
            const std::string p = asPath(path);
            hirad::Scene scene;
            hirad::ObjInfo info;
            {
                py::gil_scoped_release release;
                info = hirad::loadObj(p, scene);
            }
            py::dict d;
            d["meshes"] = info.meshes;
            d["faces"] = info.faces;
            d["mesh_names"] = info.meshNames;
            d["warnings"] = info.warnings;
            return py::make_tuple(py::cast(std::move(scene)), d);
        },
        py::arg("path"),
        "Reads a Wavefront OBJ (+ MTL) file: returns (Scene, info) with info a dict meshes, "
        "faces, mesh_names, warnings. Kd is the reflectance, Ke the emitted radiance. Raises "
        "ValueError naming the file and line on failure.");
    m.def(
        "write_ply",
        [](py::handle path, const hirad::Scene& scene, PySolver& solver, py::handle exposure) {
            const std::string p = asPath(path);
            const double ex = asReal(exposure, "exposure");
            if (scene.numFaces() != solver.numFaces ||
                scene.numMeshes() != static_cast<int>(solver.meshes.size())) {
                throw py::value_error("write_ply: scene and solver do not match (" +
                                      std::to_string(scene.numFaces()) + " vs " +
                                      std::to_string(solver.numFaces) + " faces)");
            }
            BusyGuard guard(solver);
            requireSolved(solver, "write_ply");
            py::gil_scoped_release release;
            hirad::writePly(p, scene, *solver.solver, ex);
        },
        py::arg("path"), py::arg("scene"), py::arg("solver"), py::arg("exposure") = 1.0,
        "Writes the solved scene as a binary PLY with per-vertex float radiance and an 8-bit "
        "sRGB display color (radiance x exposure). `scene` must be the one the solver was "
        "built from.");
}

}  // namespace

void bindRayCaster(py::module_& m);  // raycast_bindings.cpp

PYBIND11_MODULE(_hirad, m) {
    m.doc() = "HiRad: hierarchical radiosity (numpy in, numpy out; radiance units).";
    registerExceptions(m);
    registerScene(m);
    registerSolver(m);
    registerFormFactors(m);
    registerObjIo(m);
    bindRayCaster(m);
}
