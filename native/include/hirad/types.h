// Basic types shared by the whole library.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>  // cross products
#include <stdexcept>
#include <string>

namespace hirad {

// Geometry is double precision: Blender scenes mix millimetre detail with
// kilometre terrain, and form factors of near pairs lose digits fast in float.
using Vec3 = Eigen::Vector3d;
using Vec2 = Eigen::Vector2d;

// Radiometric triple (RGB). Units are radiance, W sr^-1 m^-2, the units of
// Blender's Emission shader (color x strength).
using Rgb = Eigen::Array3d;
// The same in float, for what is stored per element and only read back
// (reflectance, emission, scale factors): the sums stay in double.
using Rgbf = Eigen::Array3f;

// Thrown for input that fails validation (bad values, shapes, indices,
// settings). The message names the offending face, vertex or setting.
// pybind11 maps std::invalid_argument to Python's ValueError.
class InvalidInput : public std::invalid_argument {
  public:
    explicit InvalidInput(const std::string& what) : std::invalid_argument(what) {}
};

// Thrown when a progress callback asks a solve to stop. The solver state is
// left as it was before the call.
class Cancelled : public std::runtime_error {
  public:
    Cancelled() : std::runtime_error("hirad: solve cancelled") {}
};

}  // namespace hirad
