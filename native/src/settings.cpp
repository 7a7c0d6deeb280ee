#include "hirad/settings.h"

#include <cmath>
#include <sstream>

#include "hirad/types.h"

namespace hirad {

namespace {
[[noreturn]] void fail(const std::string& name, const std::string& rule, double value) {
    std::ostringstream s;
    s << "setting " << name << " = " << value << ": " << rule;
    throw InvalidInput(s.str());
}
}  // namespace

void SolverSettings::validate() const {
    if (!std::isfinite(bfEpsilon) || bfEpsilon < 0) fail("bf_epsilon", "must be >= 0", bfEpsilon);
    if (!std::isfinite(minArea) || minArea < 0)
        fail("min_area", "must be >= 0 (0 = automatic)", minArea);
    if (visibilityRays < 0 || visibilityRays > 1024) {
        fail("visibility_rays", "must be in [0, 1024]", visibilityRays);
    }
    if (maxIterations < 1 || maxIterations > 100000) {
        fail("max_iterations", "must be in [1, 100000]", maxIterations);
    }
    if (!std::isfinite(tolerance) || tolerance <= 0 || tolerance >= 1) {
        fail("tolerance", "must be in (0, 1)", tolerance);
    }
    if (threads < 0 || threads > 4096) fail("threads", "must be in [0, 4096]", threads);
}

std::string SolverSettings::ToString() const {
    std::ostringstream s;
    s << "SolverSettings(bf_epsilon=" << bfEpsilon << ", min_area=" << minArea
      << ", visibility_rays=" << visibilityRays << ", max_iterations=" << maxIterations
      << ", tolerance=" << tolerance << ", threads=" << threads << ", seed=" << seed
      << ", clustering="
      << (clustering == Clustering::kAuto ? "auto"
          : clustering == Clustering::kOn ? "on"
                                          : "off")
      << ")";
    return s.str();
}

}  // namespace hirad
