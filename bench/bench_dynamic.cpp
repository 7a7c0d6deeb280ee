// bench_dynamic: the seed paper's §4 experiment (dynamic lights in hierarchical
// radiosity) on the Cornell box: naive, AR and FE light updates side by side.
// Prints tables; never asserts times.
//
//   bench_dynamic [scene.obj] [--quick] [--bf-epsilon X] [--threads N] [--samples N]
//                 [--band X] [--split K]
//
// The experiment (seed paper §4, Figs. 8-10), lights of radiance (8, 8, 6):
//   base    the box lit by its ceiling light (one solve())
//   step 1  a quadrilateral light appears on the back wall
//   step 2  a pentagon light appears on the right (green) wall
//   step 3  the quadrilateral goes off
//   then    the pentagon goes off too: the incremental solutions should be back at base
// The lights are those of tests/python/test_dynamic.py. Then step 1 again with the
// quadrilateral painted as a 64 x 64 mask, and (unless --quick) on the box with every
// planar quad pre-split k x k so that it has >= 5,000 input faces, the quad shrunk into
// the back-wall sub-face holding its centre (emitting the quad's power).
//
// Per step and method: seconds of the update (naive: a fresh Solver given the current
// lights by addLight(kNaive), each call a full solve; the last one, with all the lights,
// is timed. AR, FE: stats().lastUpdateSeconds of one solver per method that went through
// the steps in order), elements, links, and the relative L2 error against naive of the
// same step, sqrt(sum_p w_p |B_p - Bnaive_p|^2 / sum_p w_p |Bnaive_p|^2), RGB combined,
// of radiosityAt() at
//   all     ~2000 fixed area-weighted sample points on all faces, as in bench_solve;
//   band    a jittered grid of points on the lit face within d of the light polygon's
//           edges, d = 5% (--band) of that face's diagonal;
//   others  the "all" points less those on faces with a light on: transport only,
//           without the light's own (per-element constant) emission.
// "vs base" is the "all" difference from the base solution: how much the lights matter.
// "again" is the speedup of the same AR or FE update undone and redone (the fastest of
// kRedo redos; see there): the update's cost with its data warm.
// "naive s+1" is naive again with the next seed (other shadow-ray jitter), compared with
// naive: the floor, how far apart two equally valid ground truths are.
// Everything runs in this process (the incremental solvers must live across steps), so
// there is no per-solve peak-memory column as in bench_solve.

#include <unistd.h>

#include <Eigen/Geometry>  // Vec3::cross
#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <map>
#include <memory>
#include <stdexcept>
#include <string>
#include <thread>
#include <tuple>
#include <vector>

#include "bench_scenes.h"
#include "hirad/obj_io.h"
#include "hirad/scene.h"
#include "hirad/settings.h"
#include "hirad/solver.h"

#ifndef HIRAD_SCENES_DIR
#define HIRAD_SCENES_DIR "scenes"
#endif

namespace {

using hirad::Rgb;
using hirad::Scene;
using hirad::Solver;
using hirad::SolverSettings;
using hirad::UpdateMethod;
using hirad::Vec2;
using hirad::Vec3;
using namespace hirad::bench;
using Clock = std::chrono::steady_clock;

// Each AR or FE update is undone and redone this many times after it is measured;
// the "again" column has the fastest redo. The measured update comes after the
// step's naive solve and the other chains' updates: its data is cold (the pentagon's
// AR refinement took 8.4 ms measured, 5.8 ms redone, the same links made, with almost
// no page faults). A redo shows the cost a user's next edits pay.
constexpr int kRedo = 2;

double secondsSince(Clock::time_point t) {
    return std::chrono::duration<double>(Clock::now() - t).count();
}

Vec3 unitNormal(const std::vector<Vec3>& poly) { return vectorArea(poly).normalized(); }

// Area centroid of a planar simple polygon (fan triangles with signed areas).
Vec3 polygonCentroid(const std::vector<Vec3>& poly) {
    const Vec3 n = unitNormal(poly);
    Vec3 sum = Vec3::Zero();
    double area = 0;
    for (size_t k = 1; k + 1 < poly.size(); ++k) {
        const double a = 0.5 * (poly[k] - poly[0]).cross(poly[k + 1] - poly[0]).dot(n);
        sum += a * (poly[0] + poly[k] + poly[k + 1]) / 3.0;
        area += a;
    }
    return sum / area;
}

double faceDiagonal(const std::vector<Vec3>& quad) {
    return std::max((quad[2] - quad[0]).norm(), (quad[3] - quad[1]).norm());
}

double segmentDistance(const Vec3& p, const Vec3& a, const Vec3& b) {
    const Vec3 ab = b - a;
    const double t = std::clamp((p - a).dot(ab) / ab.squaredNorm(), 0.0, 1.0);
    return (p - (a + t * ab)).norm();
}

double boundaryDistance(const std::vector<Vec3>& poly, const Vec3& p) {
    double d = INFINITY;
    for (size_t k = 0; k < poly.size(); ++k) {
        d = std::min(d, segmentDistance(p, poly[k], poly[(k + 1) % poly.size()]));
    }
    return d;
}

// Crossing test in the coordinate plane that the normal is most nearly perpendicular to.
bool insidePolygon(const std::vector<Vec3>& poly, const Vec3& normal, const Vec3& p) {
    int drop = 0;
    normal.cwiseAbs().maxCoeff(&drop);
    const int a = (drop + 1) % 3, b = (drop + 2) % 3;
    bool inside = false;
    for (size_t i = 0, j = poly.size() - 1; i < poly.size(); j = i++) {
        const Vec3 &pi = poly[i], &pj = poly[j];
        if ((pi[b] > p[b]) != (pj[b] > p[b]) &&
            p[a] < (pj[a] - pi[a]) * (p[b] - pi[b]) / (pj[b] - pi[b]) + pi[a]) {
            inside = !inside;
        }
    }
    return inside;
}

// World point at `uv` on a face whose corners carry `uvs`: affine on each triangle
// (0, k, k + 1) of the face's fan, the map regions.h gives mask regions.
Vec3 worldAtUv(const std::vector<Vec3>& corners, const std::vector<Vec2>& uvs, const Vec2& uv) {
    Vec3 best = corners[0];
    double bestMin = -INFINITY;
    for (size_t k = 1; k + 1 < corners.size(); ++k) {
        const Vec2 e1 = uvs[k] - uvs[0], e2 = uvs[k + 1] - uvs[0], q = uv - uvs[0];
        const double det = e1.x() * e2.y() - e1.y() * e2.x();
        const double s = (q.x() * e2.y() - q.y() * e2.x()) / det;
        const double t = (e1.x() * q.y() - e1.y() * q.x()) / det;
        const double worst = std::min({s, t, 1 - s - t});
        if (worst > bestMin) {  // the triangle holding uv, or the nearest miss
            bestMin = worst;
            best = corners[0] + s * (corners[k] - corners[0]) + t * (corners[k + 1] - corners[0]);
        }
    }
    return best;
}

// An H x W coverage mask (row i covers v in [i/H, (i+1)/H], regions.h) of `polygon` on
// the face: the fraction of ss x ss point samples per pixel that land inside it.
std::vector<float> rasterizePolygon(const std::vector<Vec3>& corners, const std::vector<Vec2>& uvs,
                                    const std::vector<Vec3>& polygon, int height, int width,
                                    int ss) {
    const Vec3 n = unitNormal(corners);
    std::vector<float> mask(static_cast<size_t>(height) * width, 0.0f);
    for (int i = 0; i < height; ++i) {
        for (int j = 0; j < width; ++j) {
            int hits = 0;
            for (int a = 0; a < ss; ++a) {
                for (int b = 0; b < ss; ++b) {
                    const Vec2 uv((j + (b + 0.5) / ss) / width, (i + (a + 0.5) / ss) / height);
                    hits += insidePolygon(polygon, n, worldAtUv(corners, uvs, uv)) ? 1 : 0;
                }
            }
            mask[static_cast<size_t>(i) * width + j] = float(hits) / float(ss * ss);
        }
    }
    return mask;
}

// `shape` scaled about its centroid and moved to the centroid of the convex face `face`,
// so that it lies well inside it (within 60% of the centroid's distance to the edges).
std::vector<Vec3> fitInside(const std::vector<Vec3>& shape, const std::vector<Vec3>& face) {
    const Vec3 n = unitNormal(face);
    const Vec3 shapeCentre = polygonCentroid(shape), faceCentre = polygonCentroid(face);
    double inradius = INFINITY, radius = 0;
    for (size_t k = 0; k < face.size(); ++k) {
        const Vec3 edge = (face[(k + 1) % face.size()] - face[k]).normalized();
        const Vec3 inward = n.cross(edge);
        inradius = std::min(inradius, (faceCentre - face[k]).dot(inward));
    }
    for (const Vec3& q : shape) radius = std::max(radius, (q - shapeCentre).norm());
    const double scale = 0.6 * inradius / radius;
    std::vector<Vec3> out;
    for (const Vec3& q : shape) {
        out.push_back(faceCentre + scale * (q - shapeCentre));
        if (!insidePolygon(face, n, out.back())) {
            throw std::runtime_error("fitInside: the scaled light leaves its face");
        }
    }
    return out;
}

// --- probes: the points where solutions are compared ---------------------------------

struct Probe {
    std::vector<int> faces;
    std::vector<Vec3> points;
    std::vector<double> weights;  // area each point stands for, scene units^2

    void add(int face, const Vec3& p, double w) {
        faces.push_back(face);
        points.push_back(p);
        weights.push_back(w);
    }
    void append(const Probe& other) {
        for (size_t i = 0; i < other.faces.size(); ++i) {
            add(other.faces[i], other.points[i], other.weights[i]);
        }
    }
    double area() const {
        double a = 0;
        for (double w : weights) a += w;
        return a;
    }
};

Probe probeOfSamples(const Variant& variant, const std::vector<Sample>& samples) {
    Probe p;
    for (const Sample& s : samples) p.add(faceOfSample(variant, s), s.point, s.weight);
    return p;
}

// Jittered-stratified m x m (u, v) grid on quad face `face`, kept where a point lies
// within `distance` of the polygon's boundary (either side).
Probe bandProbe(const Scene& scene, int face, const std::vector<Vec3>& polygon, double distance,
                int m, std::uint64_t seed) {
    if (scene.faceSize(face) != 4) {
        throw std::runtime_error("band probe: face " + std::to_string(face) + " is not a quad");
    }
    const std::vector<Vec3> q = facePolygon(scene, face);
    const Vec3 c[4] = {q[0], q[1], q[2], q[3]};
    SplitMix64 rng{seed};
    Probe p;
    for (int j = 0; j < m; ++j) {
        for (int i = 0; i < m; ++i) {
            const Vec3 point = bilinear(c, (i + rng.uniform()) / m, (j + rng.uniform()) / m);
            if (boundaryDistance(polygon, point) > distance) continue;
            const std::vector<Vec3> cell = {bilinear(c, double(i) / m, double(j) / m),
                                            bilinear(c, double(i + 1) / m, double(j) / m),
                                            bilinear(c, double(i + 1) / m, double(j + 1) / m),
                                            bilinear(c, double(i) / m, double(j + 1) / m)};
            p.add(face, point, vectorArea(cell).norm());
        }
    }
    if (p.faces.empty()) throw std::runtime_error("band probe: no point within the band");
    return p;
}

// Over the probe's points, leaving out those on faces in `skip`.
double relativeL2(const Probe& probe, const std::vector<Rgb>& b, const std::vector<Rgb>& ref,
                  const std::vector<int>& skip = {}) {
    double num = 0, den = 0;
    for (size_t i = 0; i < probe.weights.size(); ++i) {
        if (std::find(skip.begin(), skip.end(), probe.faces[i]) != skip.end()) continue;
        num += probe.weights[i] * (b[i] - ref[i]).square().sum();
        den += probe.weights[i] * ref[i].square().sum();
    }
    return den > 0 ? std::sqrt(num / den) : std::nan("");
}

// --- the experiment -------------------------------------------------------------------

struct LightSpec {
    std::string name;
    int face = -1;
    std::vector<Vec3> polygon;  // a polygon light; empty for a mask light
    std::vector<float> mask;
    int height = 0, width = 0;
    std::vector<Vec2> uvs;
    Rgb emission = Rgb::Zero();
};

int addLight(Solver& solver, const LightSpec& l, UpdateMethod method) {
    if (l.polygon.empty()) {
        return solver.addMaskLight(l.face, l.mask, l.height, l.width, l.uvs, l.emission, method);
    }
    return solver.addLight(l.face, l.polygon, l.emission, method);
}

struct Step {
    std::string label;
    int add = -1;              // light spec switched on, or -1
    int remove = -1;           // light spec switched off, or -1
    int band = 1;              // probe of the band error (probe 0 is "all")
    bool againstBase = false;  // compare with the chain's own base solution, not naive
};

struct Method {
    std::string label;
    UpdateMethod method = UpdateMethod::kAR;
    bool refineReceivers = false;
    int steps = 1 << 30;  // runs the first `steps` steps only
    bool fold = true;     // Solver::setFoldOnRemove
};

struct Experiment {
    std::string title;
    const Scene* scene = nullptr;
    SolverSettings settings;
    std::vector<Probe> probes;  // [0]: all faces; then bands
    std::vector<LightSpec> lights;
    std::vector<Step> steps;
    std::vector<Method> methods;
};

struct Row {
    std::string experiment, step, method;
    bool compared = false;  // has errors against naive
    bool againstBase = false;
    double seconds = 0, speedup = 0, errAll = 0, errBand = 0, errOthers = 0;
    double againSpeedup = 0;  // the same update redone (see kRedo); 0: not redone
};

using Snapshot = std::vector<std::vector<Rgb>>;  // radiosityAt, per probe

Snapshot snapshot(const Solver& solver, const std::vector<Probe>& probes) {
    Snapshot s;
    for (const Probe& p : probes) s.push_back(solver.radiosityAt(p.faces, p.points));
    return s;
}

void printHeader() {
    std::printf("%-21s %-8s %9s %8s %9s %9s %10s %10s %10s %10s %8s %8s\n", "step", "method",
                "seconds", "elements", "links", "+elements", "rel L2 all", "band", "others",
                "vs base", "speedup", "again");
}

std::string fmtError(double e) {
    char buf[32];
    std::snprintf(buf, sizeof(buf), "%.3e", e);
    return buf;
}

// The three errors, or none for a row that is not compared.
struct Errors {
    bool have = false;
    double all = 0, band = 0, others = 0;
};

// speedup <= 0: none (a naive row); added < 0: no "+elements"; again <= 0: not
// redone.
void printRow(const std::string& step, const std::string& method, double seconds,
              const hirad::SolverStats& s, long long added, const Errors& e, double vsBase,
              double speedup, double again = 0) {
    char up[32] = "-", plus[32] = "-", redo[32] = "-";
    if (speedup > 0) std::snprintf(up, sizeof(up), "%.1fx", speedup);
    if (again > 0) std::snprintf(redo, sizeof(redo), "%.1fx", again);
    if (added >= 0) std::snprintf(plus, sizeof(plus), "%lld", added);
    const std::string none = "-";
    std::printf("%-21s %-8s %9.3f %8lld %9lld %9s %10s %10s %10s %10s %8s %8s\n", step.c_str(),
                method.c_str(), seconds, static_cast<long long>(s.elements),
                static_cast<long long>(s.links), plus, (e.have ? fmtError(e.all) : none).c_str(),
                (e.have ? fmtError(e.band) : none).c_str(),
                (e.have ? fmtError(e.others) : none).c_str(), fmtError(vsBase).c_str(), up, redo);
    std::fflush(stdout);
}

void printFailure(const std::string& step, const std::string& method, const std::string& what) {
    std::printf("%-21s %-8s FAILED: %s\n", step.c_str(), method.c_str(), what.c_str());
    std::fflush(stdout);
}

// The lights on after steps [0, upTo], in the order they were switched on.
std::vector<int> lightsAfter(const Experiment& ex, size_t upTo) {
    std::vector<int> on;
    for (size_t i = 0; i <= upTo; ++i) {
        if (ex.steps[i].add >= 0) on.push_back(ex.steps[i].add);
        if (ex.steps[i].remove >= 0) {
            on.erase(std::remove(on.begin(), on.end(), ex.steps[i].remove), on.end());
        }
    }
    return on;
}

struct ExperimentResult {
    std::vector<Row> rows;        // the compared rows
    std::vector<Snapshot> naive;  // per step; empty where naive did not run
};

ExperimentResult runExperiment(const Experiment& ex) {
    std::printf("\n== %s\n", ex.title.c_str());
    printHeader();
    ExperimentResult result;
    result.naive.resize(ex.steps.size());
    std::vector<Row>& rows = result.rows;

    // One solver per method, each going through the steps in order.
    struct Chain {
        const Method* method = nullptr;
        std::unique_ptr<Solver> solver;
        std::string failed;  // non-empty: the chain stopped
        std::vector<int> ids;
        Snapshot base;
    };
    std::vector<Chain> chains(ex.methods.size());
    Snapshot base;  // the first chain's base solution
    double baseSeconds = 0;
    for (size_t c = 0; c < chains.size(); ++c) {
        Chain& ch = chains[c];
        ch.method = &ex.methods[c];
        ch.ids.assign(ex.lights.size(), -1);
        try {
            ch.solver = std::make_unique<Solver>(*ex.scene, ex.settings);
            const auto start = Clock::now();
            ch.solver->solve();
            const double seconds = secondsSince(start);
            ch.solver->setRefineReceivers(ch.method->refineReceivers);
            ch.solver->setFoldOnRemove(ch.method->fold);
            ch.base = snapshot(*ch.solver, ex.probes);
            if (base.empty()) {
                base = ch.base;
                baseSeconds = seconds;
                printRow("base (ceiling light)", "solve()", seconds, ch.solver->stats(), -1, {},
                         0.0, 0.0);
                std::printf(
                    "%-21s (%lld input faces, %lld root patches, min area %g, %d threads)\n", "",
                    static_cast<long long>(ch.solver->stats().inputFaces),
                    static_cast<long long>(ch.solver->stats().rootPatches),
                    ch.solver->stats().minArea, ch.solver->stats().threads);
            } else {
                const double d = relativeL2(ex.probes[0], ch.base[0], base[0]);
                if (d != 0) {
                    std::printf("note: the %s chain's base solve differs from the first by %s\n",
                                ch.method->label.c_str(), fmtError(d).c_str());
                }
            }
        } catch (const std::exception& e) {
            ch.failed = e.what();
            printFailure("base (ceiling light)", ch.method->label + " chain", ch.failed);
        }
    }

    for (size_t i = 0; i < ex.steps.size(); ++i) {
        const Step& step = ex.steps[i];
        const Probe& band = ex.probes[step.band];
        std::vector<int> litFaces;  // faces with a light on after this step
        for (int l : lightsAfter(ex, i)) litFaces.push_back(ex.lights[l].face);
        // The row's errors of `now` against `ref`: all points, the band, the faces without
        // a light.
        auto compare = [&](const Snapshot& now, const Snapshot& ref, Row& row) {
            Errors e;
            row.compared = e.have = true;
            row.errAll = e.all = relativeL2(ex.probes[0], now[0], ref[0]);
            row.errBand = e.band = relativeL2(band, now[step.band], ref[step.band]);
            row.errOthers = e.others = relativeL2(ex.probes[0], now[0], ref[0], litFaces);
            return e;
        };

        // Naive: a fresh solver given the current lights; its last addLight is the full
        // solve with all of them (an earlier one solves with fewer, and is not counted).
        Snapshot naive;
        double naiveSeconds = 0;
        if (!step.againstBase) {
            // One naive path: returns the solver after its last full solve and the seconds
            // of that solve; `pathSeconds` gets the whole path's.
            auto naivePath = [&](const SolverSettings& settings, double& seconds,
                                 double& pathSeconds) {
                const auto pathStart = Clock::now();
                auto solver = std::make_unique<Solver>(*ex.scene, settings);
                const std::vector<int> on = lightsAfter(ex, i);
                auto start = Clock::now();
                if (on.empty()) solver->solve();
                for (int l : on) {
                    start = Clock::now();
                    addLight(*solver, ex.lights[l], UpdateMethod::kNaive);
                }
                seconds = secondsSince(start);
                pathSeconds = secondsSince(pathStart);
                return solver;
            };
            try {
                double pathSeconds = 0;
                const auto solver = naivePath(ex.settings, naiveSeconds, pathSeconds);
                naive = snapshot(*solver, ex.probes);
                const double vsBase =
                    base.empty() ? std::nan("") : relativeL2(ex.probes[0], naive[0], base[0]);
                printRow(step.label, "naive", naiveSeconds, solver->stats(), -1, {}, vsBase, 0.0);
                const size_t on = lightsAfter(ex, i).size();
                if (on > 1) {
                    std::printf(
                        "%-21s (naive path: %zu full solves, %.3f s in all; the table "
                        "counts the last)\n",
                        "", on, pathSeconds);
                }
                // The floor: naive again with the next seed (other shadow-ray jitter). Two
                // equally valid ground truths differ by this much; no update can be
                // measured closer to naive than that.
                SolverSettings other = ex.settings;
                other.seed += 1;
                double otherSeconds = 0;
                const auto again = naivePath(other, otherSeconds, pathSeconds);
                const Snapshot floor = snapshot(*again, ex.probes);
                Row row;
                row.experiment = ex.title;
                row.step = step.label;
                row.method = "naive s+1";
                row.seconds = otherSeconds;
                row.speedup = naiveSeconds / otherSeconds;
                const Errors e = compare(floor, naive, row);
                rows.push_back(row);
                printRow(step.label, row.method, otherSeconds, again->stats(), -1, e,
                         base.empty() ? std::nan("") : relativeL2(ex.probes[0], floor[0], base[0]),
                         0.0);
            } catch (const std::exception& e) {
                printFailure(step.label, "naive", e.what());
            }
            result.naive[i] = naive;
        }

        for (Chain& ch : chains) {
            if (static_cast<int>(i) >= ch.method->steps) continue;
            const std::string& label = ch.method->label;
            if (!ch.failed.empty()) {
                printFailure(step.label, label, "chain stopped earlier: " + ch.failed);
                continue;
            }
            try {
                Solver& s = *ch.solver;
                if (step.add >= 0)
                    ch.ids[step.add] = addLight(s, ex.lights[step.add], ch.method->method);
                if (step.remove >= 0) s.removeLight(ch.ids[step.remove], ch.method->method);
                const double seconds = s.stats().lastUpdateSeconds;
                const Snapshot now = snapshot(s, ex.probes);
                const Snapshot& ref = step.againstBase ? ch.base : naive;
                Row row;
                row.experiment = ex.title;
                row.step = step.label;
                row.method = label;
                row.againstBase = step.againstBase;
                row.seconds = seconds;
                const double refSeconds = step.againstBase ? baseSeconds : naiveSeconds;
                row.speedup = refSeconds > 0 && seconds > 0 ? refSeconds / seconds : 0.0;
                Errors e;
                if (!ref.empty()) e = compare(now, ref, row);
                const double vsBase =
                    base.empty() ? std::nan("") : relativeL2(ex.probes[0], now[0], base[0]);
                const hirad::SolverStats stats = s.stats();
                // Again: undo the update and redo it, kRedo times; the fastest redo.
                double again = 0;
                for (int r = 0; r < kRedo; ++r) {
                    if (step.add >= 0) {
                        s.removeLight(ch.ids[step.add], ch.method->method);
                        ch.ids[step.add] = addLight(s, ex.lights[step.add], ch.method->method);
                    } else {
                        const int back = addLight(s, ex.lights[step.remove], ch.method->method);
                        s.removeLight(back, ch.method->method);
                    }
                    const double t = s.stats().lastUpdateSeconds;
                    again = r == 0 ? t : std::min(again, t);
                }
                row.againSpeedup = refSeconds > 0 && again > 0 ? refSeconds / again : 0.0;
                if (!ref.empty()) rows.push_back(row);
                printRow(step.label, label, seconds, stats, stats.elementsAdded, e, vsBase,
                         ref.empty() ? 0.0 : row.speedup, ref.empty() ? 0.0 : row.againSpeedup);
            } catch (const std::exception& e) {
                ch.failed = e.what();
                printFailure(step.label, label, ch.failed);
            }
        }
    }
    return result;
}

// --- command line ---------------------------------------------------------------------

const char kUsage[] =
    "usage: bench_dynamic [scene.obj] [options]\n"
    "  --quick          skip the pre-split scene of >= 5,000 faces\n"
    "  --bf-epsilon X   BF refinement threshold (default: SolverSettings's)\n"
    "  --threads N      solver threads (default 0 = all cores)\n"
    "  --samples N      sample points of the all-faces error (default 2000)\n"
    "  --band X         band half-width, fraction of the lit face's diagonal (default 0.05)\n"
    "  --split K        k of the k x k pre-split (default: the smallest k giving >= 5,000\n"
    "                   input faces)\n";

struct Options {
    std::string scenePath = std::string(HIRAD_SCENES_DIR) + "/cornell_box.obj";
    bool quick = false;
    double bfEpsilon = SolverSettings().bfEpsilon;
    int threads = 0;
    int samples = 2000;
    double band = 0.05;
    int split = 0;  // 0 = automatic
};

[[noreturn]] void usageError(const std::string& msg) {
    std::fprintf(stderr, "bench_dynamic: %s\n\n%s", msg.c_str(), kUsage);
    std::exit(2);
}

double numberArg(int argc, char** argv, int& i) {
    if (i + 1 >= argc) usageError(std::string(argv[i]) + " needs a value");
    const char* text = argv[++i];
    char* end = nullptr;
    errno = 0;
    const double v = std::strtod(text, &end);
    if (*text == '\0' || *end != '\0' || errno == ERANGE || !std::isfinite(v)) {
        usageError(std::string(argv[i - 1]) + ": '" + text + "' is not a number");
    }
    return v;
}

int intArg(int argc, char** argv, int& i, int lo) {
    const double v = numberArg(argc, argv, i);
    if (v != std::floor(v) || v < lo || v > 1e9) {
        usageError(std::string(argv[i - 1]) + ": expected an integer >= " + std::to_string(lo));
    }
    return static_cast<int>(v);
}

Options parseArgs(int argc, char** argv) {
    Options o;
    bool haveScene = false;
    for (int i = 1; i < argc; ++i) {
        const std::string a = argv[i];
        if (a == "-h" || a == "--help") {
            std::fputs(kUsage, stdout);
            std::exit(0);
        } else if (a == "--quick") {
            o.quick = true;
        } else if (a == "--bf-epsilon") {
            o.bfEpsilon = numberArg(argc, argv, i);
        } else if (a == "--threads") {
            o.threads = intArg(argc, argv, i, 0);
        } else if (a == "--samples") {
            o.samples = intArg(argc, argv, i, 1);
        } else if (a == "--band") {
            o.band = numberArg(argc, argv, i);
            if (!(o.band > 0)) usageError("--band: expected a number > 0");
        } else if (a == "--split") {
            o.split = intArg(argc, argv, i, 1);
        } else if (!a.empty() && a[0] == '-') {
            usageError("unknown option " + a);
        } else if (!haveScene) {
            o.scenePath = a;
            haveScene = true;
        } else {
            usageError("more than one scene given");
        }
    }
    return o;
}

// --- main -----------------------------------------------------------------------------

// The Cornell box's lights (tests/python/test_dynamic.py), millimetres.
const Rgb kLight(8.0, 8.0, 6.0);
const std::vector<Vec3> kBackQuad = {
    {150, 150, 559.2}, {420, 120, 559.2}, {380, 330, 559.2}, {180, 300, 559.2}};
const std::vector<Vec3> kSidePentagon = {
    {0, 120, 100}, {0, 100, 300}, {0, 260, 380}, {0, 330, 250}, {0, 220, 90}};

constexpr int kBandGrid = 128;  // band probe: points on a kBandGrid^2 grid of the lit face
constexpr int kMaskSize = 64;
constexpr int kMaskSupersample = 8;
constexpr int kLargeFaces = 5000;

std::string fmtPoints(const std::vector<Vec3>& poly) {
    std::string s;
    char buf[96];
    for (const Vec3& p : poly) {
        std::snprintf(buf, sizeof(buf), "%s(%.4g, %.4g, %.4g)", s.empty() ? "" : " ", p.x(), p.y(),
                      p.z());
        s += buf;
    }
    return s;
}

int faceOfMesh(const Scene& scene, const hirad::ObjInfo& info, const std::string& name) {
    for (int m = 0; m < info.meshes; ++m) {
        if (info.meshNames[m] == name) return scene.mesh(m).firstFace;
    }
    throw std::runtime_error("the scene has no mesh named '" + name + "'");
}

void printSummary(const std::vector<Row>& rows) {
    std::printf("\nsummary over the steps compared with naive (worst case, and where):\n");
    std::vector<std::string> methods;
    for (const Row& r : rows) {
        if (std::find(methods.begin(), methods.end(), r.method) == methods.end()) {
            methods.push_back(r.method);
        }
    }
    for (const std::string& m : methods) {
        const Row *slowest = nullptr, *slowestAgain = nullptr, *worstAll = nullptr,
                  *worstBand = nullptr, *worstOthers = nullptr, *worstBack = nullptr;
        int n = 0;
        for (const Row& r : rows) {
            if (r.method != m || !r.compared) continue;
            if (r.againstBase) {
                if (!worstBack || r.errAll > worstBack->errAll) worstBack = &r;
                continue;
            }
            ++n;
            if (!slowest || r.speedup < slowest->speedup) slowest = &r;
            if (r.againSpeedup > 0 &&
                (!slowestAgain || r.againSpeedup < slowestAgain->againSpeedup))
                slowestAgain = &r;
            if (!worstAll || r.errAll > worstAll->errAll) worstAll = &r;
            if (!worstBand || r.errBand > worstBand->errBand) worstBand = &r;
            if (!worstOthers || r.errOthers > worstOthers->errOthers) worstOthers = &r;
        }
        if (n == 0) continue;
        auto where = [](const Row* r) {
            return r->experiment.substr(0, r->experiment.find(':')) + ", " + r->step;
        };
        std::printf(
            "%-8s over %d steps: speedup >= %.1fx [%s]; rel L2 all <= %s [%s]; "
            "band <= %s [%s]; others <= %s [%s]",
            m.c_str(), n, slowest->speedup, where(slowest).c_str(),
            fmtError(worstAll->errAll).c_str(), where(worstAll).c_str(),
            fmtError(worstBand->errBand).c_str(), where(worstBand).c_str(),
            fmtError(worstOthers->errOthers).c_str(), where(worstOthers).c_str());
        if (slowestAgain) {
            std::printf("; again >= %.1fx [%s]", slowestAgain->againSpeedup,
                        where(slowestAgain).c_str());
        }
        if (worstBack) {
            std::printf("; back to base <= %s", fmtError(worstBack->errAll).c_str());
        }
        std::printf("\n");
    }
}

int run(const Options& opt) {
    Scene base;
    const hirad::ObjInfo info = hirad::loadObj(opt.scenePath, base);
    for (const std::string& w : info.warnings) std::printf("warning: %s\n", w.c_str());
    SolverSettings settings;
    settings.bfEpsilon = opt.bfEpsilon;
    settings.threads = opt.threads;
    settings.validate();

    std::printf("bench_dynamic: seed paper §4 on %s (%d meshes, %d faces)\n", opt.scenePath.c_str(),
                info.meshes, info.faces);
    std::printf(
        "machine: %u hardware threads (std::thread::hardware_concurrency), "
        "%ld online cores (sysconf)\n",
        std::thread::hardware_concurrency(), sysconf(_SC_NPROCESSORS_ONLN));
    std::printf("settings: %s\n", settings.ToString().c_str());

    const int back = faceOfMesh(base, info, "back_wall");
    const int right = faceOfMesh(base, info, "right_wall");
    const std::vector<Vec3> backCorners = facePolygon(base, back);
    const double backBand = opt.band * faceDiagonal(backCorners);
    const double rightBand = opt.band * faceDiagonal(facePolygon(base, right));

    const std::vector<Sample> samples = makeSamples(base, opt.samples);
    const Variant plain = splitScene(base, std::vector<bool>(base.numFaces(), false), 1);
    const Probe all = probeOfSamples(plain, samples);
    const Probe backBandProbe = bandProbe(base, back, kBackQuad, backBand, kBandGrid, 777);
    const Probe rightBandProbe = bandProbe(base, right, kSidePentagon, rightBand, kBandGrid, 778);
    Probe bothBands = backBandProbe;
    bothBands.append(rightBandProbe);
    std::printf("error (all): %zu sample points on all faces (area %.6g)\n", all.faces.size(),
                all.area());
    std::printf(
        "error (band): points of a %d^2 jittered grid on the lit face within d of the "
        "light's edges, d = %g x the face's diagonal\n",
        kBandGrid, opt.band);
    std::printf(
        "  back wall (face %d): d = %.4g, %zu points; right wall (face %d): d = %.4g, %zu "
        "points\n",
        back, backBand, backBandProbe.faces.size(), right, rightBand, rightBandProbe.faces.size());
    std::printf(
        "error (others): the all-faces points less those on faces with a light on "
        "(transport only, no emission edge)\n");
    std::printf(
        "vs base: rel L2 all of the row's solution against the base solution (how much "
        "the lights change it)\n");
    std::printf(
        "seconds: naive = the full solve with the step's lights; ar, fe = "
        "stats().lastUpdateSeconds\n");

    LightSpec quad;
    quad.name = "quad";
    quad.face = back;
    quad.polygon = kBackQuad;
    quad.emission = kLight;
    LightSpec pentagon;
    pentagon.name = "pentagon";
    pentagon.face = right;
    pentagon.polygon = kSidePentagon;
    pentagon.emission = kLight;
    std::printf(
        "lights: quad on the back wall %s; pentagon on the right wall %s; radiance "
        "(%g, %g, %g)\n",
        fmtPoints(kBackQuad).c_str(), fmtPoints(kSidePentagon).c_str(), kLight[0], kLight[1],
        kLight[2]);

    const Method ar{"ar", UpdateMethod::kAR, false};
    const Method fe{"fe", UpdateMethod::kFE, false};
    std::vector<Row> rows;
    Snapshot quadNaive;  // naive with the quad light: probes all, back-wall band

    // The paper's sequence.
    {
        Experiment ex;
        ex.title = "box: the paper's sequence (steps 1-3, then the second light off too)";
        ex.scene = &plain.scene;
        ex.settings = settings;
        ex.probes = {all, backBandProbe, rightBandProbe, bothBands};
        ex.lights = {quad, pentagon};
        ex.steps = {{"1 quad on (back)", 0, -1, 1, false},
                    {"2 pentagon on (right)", 1, -1, 2, false},
                    {"3 quad off", -1, 0, 1, false},
                    {"removal back to base", -1, 1, 3, true}};
        ex.methods = {ar,
                      fe,
                      {"ar+recv", UpdateMethod::kAR, true, 1},
                      {"ar keep", UpdateMethod::kAR, false, 1 << 30, false}};
        const ExperimentResult r = runExperiment(ex);
        rows.insert(rows.end(), r.rows.begin(), r.rows.end());
        quadNaive = r.naive[0];
        std::printf(
            "ar+recv: AR with setRefineReceivers(true). ar keep: AR with setFoldOnRemove(false)\n"
            "  (ar folds: the last removal puts the mesh back). removal row: errors against the "
            "chain's own base\n  solution, speedup against the base solve().\n");
        std::printf(
            "paper §4 (Pentium III): step 1 naive 126.28 s, AR 3.08 s (41x), FE 0.82 s "
            "(154x); step 2 172 / 4 / 0.8 s;\n  step 3 92 / 1.5 / 0.8 s\n");
    }

    // Step 1 with the quadrilateral painted as a mask.
    {
        LightSpec mask;
        mask.name = "mask";
        mask.face = back;
        mask.emission = kLight;
        mask.height = mask.width = kMaskSize;
        mask.uvs = {{0, 0}, {1, 0}, {1, 1}, {0, 1}};  // in the face's corner order
        if (backCorners.size() != 4) throw std::runtime_error("the back wall is not a quad");
        mask.mask = rasterizePolygon(backCorners, mask.uvs, kBackQuad, kMaskSize, kMaskSize,
                                     kMaskSupersample);
        double covered = 0;
        for (float c : mask.mask) covered += c;
        Experiment ex;
        ex.title = "mask: step 1 with the quad painted as a 64 x 64 mask on the back wall";
        ex.scene = &plain.scene;
        ex.settings = settings;
        ex.probes = {all, backBandProbe};
        ex.lights = {mask};
        ex.steps = {{"1 mask on (back)", 0, -1, 1, false}};
        ex.methods = {ar, fe};
        std::printf(
            "\nmask: uvs (0,0) (1,0) (1,1) (0,1) at the back wall's corners %s; %d x %d "
            "samples per pixel; mean coverage %.4f\n",
            fmtPoints(backCorners).c_str(), kMaskSupersample, kMaskSupersample,
            covered / mask.mask.size());
        const ExperimentResult r = runExperiment(ex);
        rows.insert(rows.end(), r.rows.begin(), r.rows.end());
        // The raster against the polygon it paints: naive with each (same probes).
        if (!quadNaive.empty() && !r.naive[0].empty()) {
            std::printf(
                "mask naive vs quad naive (the raster against its polygon): rel L2 all %s, "
                "band %s, others %s\n",
                fmtError(relativeL2(all, r.naive[0][0], quadNaive[0])).c_str(),
                fmtError(relativeL2(backBandProbe, r.naive[0][1], quadNaive[1])).c_str(),
                fmtError(relativeL2(all, r.naive[0][0], quadNaive[0], {back})).c_str());
        }
    }

    // Many lights, one after another: what each update costs as lights pile up, with the
    // transport correction by parts (each update re-evaluates its own faces' part) and whole
    // (every face lit since the solve), and how far apart the two end.
    {
        std::vector<LightSpec> lights;
        for (const char* name : {"floor", "back_wall", "right_wall", "ceiling"}) {
            const int first = faceOfMesh(base, info, name);
            const std::vector<Vec3> corners = facePolygon(base, first);
            const Vec3 c = polygonCentroid(corners);
            // Two quads a face: a quarter of the face's size, either side of its centre.
            for (const double side : {-0.22, 0.22}) {
                LightSpec l;
                l.name = std::string(name) + (side < 0 ? " a" : " b");
                l.face = first;
                const Vec3 shift = side * (corners[1] - corners[0]);
                for (const Vec3& p : corners) l.polygon.push_back(c + shift + 0.25 * (p - c));
                l.emission = kLight;
                lights.push_back(l);
            }
        }
        std::printf(
            "\n== many lights: %zu quads (a quarter of the face's size, two a face on the "
            "floor, the back and right walls and a ceiling quad) added one by one\n",
            lights.size());
        std::printf("%-14s %-6s %12s %12s %8s\n", "light", "method", "by parts s", "whole s",
                    "ratio");
        for (const Method& m : {ar, fe}) {
            Solver parts(plain.scene, settings), whole(plain.scene, settings);
            whole.setCorrectionByParts(false);
            parts.solve();
            whole.solve();
            double sumParts = 0, sumWhole = 0;
            for (const LightSpec& l : lights) {
                addLight(parts, l, m.method);
                addLight(whole, l, m.method);
                const double a = parts.stats().lastUpdateSeconds;
                const double b = whole.stats().lastUpdateSeconds;
                sumParts += a, sumWhole += b;
                std::printf("%-14s %-6s %12.4f %12.4f %7.2fx\n", l.name.c_str(), m.label.c_str(), a,
                            b, b / a);
            }
            const Snapshot sa = snapshot(parts, {all}), sb = snapshot(whole, {all});
            std::printf("%-14s %-6s %12.4f %12.4f %7.2fx  rel L2 all, by parts vs whole: %s\n",
                        "all", m.label.c_str(), sumParts, sumWhole, sumWhole / sumParts,
                        fmtError(relativeL2(all, sa[0], sb[0])).c_str());
        }
    }

    // Step 1 on the pre-split box.
    if (!opt.quick) {
        const std::vector<bool> select = planarQuadFaces(base);
        const int nSelect = static_cast<int>(std::count(select.begin(), select.end(), true));
        if (nSelect == 0 || !select[back]) {
            throw std::runtime_error("pre-split: the back wall is not a planar quad");
        }
        // The smallest k giving kLargeFaces input faces, unless --split.
        int k = opt.split;
        if (k == 0) {
            k = 1;
            while (nSelect * k * k + base.numFaces() - nSelect < kLargeFaces) ++k;
        }
        const Variant big = splitScene(base, select, k);
        // The sub-face of the back wall holding the quad's centre, and a copy of the quad
        // shrunk to fit inside it, emitting the same power as the quad.
        const Vec3 centre = polygonCentroid(kBackQuad);
        int lit = -1;
        for (int f = big.firstFace[back]; f < big.firstFace[back] + k * k; ++f) {
            if (insidePolygon(facePolygon(big.scene, f), unitNormal(backCorners), centre)) lit = f;
        }
        if (lit < 0) throw std::runtime_error("pre-split: no back-wall sub-face holds the light");
        const std::vector<Vec3> litCorners = facePolygon(big.scene, lit);
        LightSpec small;
        small.name = "small quad";
        small.face = lit;
        small.polygon = fitInside(kBackQuad, litCorners);
        small.emission = kLight * vectorArea(kBackQuad).norm() / vectorArea(small.polygon).norm();
        const double smallBand = opt.band * faceDiagonal(litCorners);
        const Probe smallBandProbe =
            bandProbe(big.scene, lit, small.polygon, smallBand, kBandGrid, 779);
        std::printf(
            "\npre-split: %d planar quads (room shell and blocks) split %d x %d: %d input "
            "faces\n",
            nSelect, k, k, big.scene.numFaces());
        std::printf(
            "  light: the quad shrunk into sub-face %d (the one holding the quad's "
            "centre) %s,\n  radiance (%.4g, %.4g, %.4g) so that it emits the quad's "
            "power; band d = %.4g, %zu points\n",
            lit, fmtPoints(small.polygon).c_str(), small.emission[0], small.emission[1],
            small.emission[2], smallBand, smallBandProbe.faces.size());
        Experiment ex;
        ex.title = "pre-split: step 1 on the box split to " + std::to_string(big.scene.numFaces()) +
                   " input faces";
        ex.scene = &big.scene;
        ex.settings = settings;
        ex.probes = {probeOfSamples(big, samples), smallBandProbe};
        ex.lights = {small};
        ex.steps = {{"1 small quad on", 0, -1, 1, false}};
        ex.methods = {ar, fe};
        const auto start = Clock::now();
        const ExperimentResult r = runExperiment(ex);
        rows.insert(rows.end(), r.rows.begin(), r.rows.end());
        std::printf("(pre-split experiment: %.1f s of wall time)\n", secondsSince(start));
    }

    printSummary(rows);
    return 0;
}

}  // namespace

int main(int argc, char** argv) {
    const Options opt = parseArgs(argc, argv);
    try {
        return run(opt);
    } catch (const std::exception& e) {
        std::fflush(stdout);
        std::fprintf(stderr, "bench_dynamic: error: %s\n", e.what());
        return 1;
    }
}
