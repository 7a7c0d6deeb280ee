// Argument conversion shared by the _hirad module's files: numpy arrays in,
// checked, with ValueError naming the argument (see module.cpp's header).
#pragma once

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include <sstream>
#include <string>

namespace hirad_python {

namespace py = pybind11;

using DoubleArray = py::array_t<double, py::array::c_style | py::array::forcecast>;

inline std::string reprOf(py::handle obj) {
    try {
        std::string r = py::repr(obj);
        if (r.size() > 60) r = r.substr(0, 57) + "...";
        return r;
    } catch (const py::error_already_set&) {
        return "<unprintable>";
    }
}

// "(4, 2)", "(4,)", "()" as Python prints shapes.
inline std::string shapeString(const py::array& a) {
    std::string s = "(";
    for (py::ssize_t i = 0; i < a.ndim(); ++i) {
        if (i > 0) s += ", ";
        s += std::to_string(a.shape(i));
    }
    if (a.ndim() == 1) s += ",";
    return s + ")";
}

// numpy.asarray(obj), requiring a real dtype (bool, complex, strings, objects
// and ragged nestings are rejected). Conversion failures become ValueError
// naming `name`.
inline py::array asRealArray(py::handle obj, const std::string& name) {
    if (obj.is_none()) throw py::value_error(name + " must be an array of numbers, got None");
    py::object converted;
    try {
        converted = py::module_::import("numpy").attr("asarray")(obj);
    } catch (const py::error_already_set& e) {
        throw py::value_error(name + " cannot be converted to a numeric array: " + e.what());
    }
    py::array arr = py::reinterpret_borrow<py::array>(converted);
    const char kind = arr.dtype().kind();
    if (kind != 'i' && kind != 'u' && kind != 'f') {
        throw py::value_error(name + " must hold real numbers, got dtype " +
                              std::string(py::str(arr.dtype())));
    }
    return arr;
}

// A c-contiguous float64 view (copy if needed) of a real array.
inline DoubleArray asDoubles(const py::array& arr, const std::string& name) {
    DoubleArray d = DoubleArray::ensure(arr);
    if (!d) {
        PyErr_Clear();
        throw py::value_error(name + " cannot be converted to float64");
    }
    return d;
}

// Requires shape (n, cols); n = -1 accepts any row count. An empty input
// (e.g. []) counts as zero rows when n allows it.
inline DoubleArray asMatrix(py::handle obj, const std::string& name, py::ssize_t n,
                            py::ssize_t cols, const char* rowsName) {
    py::array arr = asRealArray(obj, name);
    const bool emptyOk = arr.size() == 0 && (n == -1 || n == 0);
    if (!emptyOk && (arr.ndim() != 2 || arr.shape(1) != cols || (n >= 0 && arr.shape(0) != n))) {
        std::ostringstream s;
        s << name << " must have shape (" << rowsName;
        if (n >= 0) s << " = " << n;
        s << ", " << cols << "), got " << shapeString(arr);
        throw py::value_error(s.str());
    }
    return asDoubles(arr, name);
}

}  // namespace hirad_python
