// bench_solve: timing, size and accuracy tables for the hierarchical solver on
// the Cornell box. Prints tables; never asserts times.
//
//   bench_solve [scene.obj] [--quick] [--max-split N] [--samples N] [--threads N]
//               [--ref-bf-epsilon X] [--ref-min-area X] [--ref-rays N] [--timeout S]
//               [--no-fork]
//
// Tables:
//   reference  the converged fine solve every error is measured against
//   pre-split  the box with its room-shell quads (planar, non-emitting, lying in a
//              face of the bounding box: floor, ceiling pieces, back and right
//              wall) split bilinearly into k x k quads, k = 1, 2, 4, 8, 16
//   epsilon    bf_epsilon sweep on the plain box
//   threads    the default solve on 1 and 2 threads
//
// Error: relative L2, area-weighted, RGB combined, of radiosityAt() over a fixed
// set of jittered-stratified sample points on the base box's faces:
//   sqrt(sum_p w_p |B_p - Bref_p|^2 / sum_p w_p |Bref_p|^2).
// Points, not faces, so scenes with different face sets stay comparable: a
// point's (u, v) on its base quad names the sub-quad that holds it.
//
// Each solve runs in a forked child (unless --no-fork), so the memory column is
// that solve's own peak resident set (wait4 ru_maxrss), not the process's
// running maximum.
#include <sys/prctl.h>
#include <sys/resource.h>
#include <sys/time.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <unistd.h>

#include <Eigen/Geometry>  // Vec3::cross
#include <algorithm>
#include <cerrno>
#include <cmath>
#include <csignal>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <map>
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
using hirad::SolverSettings;
using hirad::SolverStats;
using hirad::Vec3;
using namespace hirad::bench;

// --- geometry helpers ------------------------------------------------------------

// Faces we pre-split: quads that do not emit and lie in one face plane of the
// scene's bounding box (so they are planar). In the Cornell box that is the
// room shell: floor, ceiling pieces, back wall, right wall. The left wall is not
// planar, and the light and the blocks stay whole.
std::vector<bool> shellQuads(const Scene& scene) {
    const Vec3 lo = scene.boundsMin(), hi = scene.boundsMax();
    const double tol = 1e-9 * std::max(1.0, (hi - lo).norm());
    std::vector<bool> split(scene.numFaces(), false);
    for (int f = 0; f < scene.numFaces(); ++f) {
        if (scene.faceSize(f) != 4 || (scene.emission(f) > 0).any()) continue;
        for (int axis = 0; axis < 3 && !split[f]; ++axis) {
            for (double plane : {lo[axis], hi[axis]}) {
                bool on = true;
                for (int k = 0; k < 4; ++k)
                    on = on && std::abs(corner(scene, f, k)[axis] - plane) <= tol;
                if (on) split[f] = true;
            }
        }
    }
    return split;
}

double relativeL2(const std::vector<Sample>& samples, const std::vector<Rgb>& b,
                  const std::vector<Rgb>& ref) {
    double num = 0, den = 0;
    for (size_t p = 0; p < samples.size(); ++p) {
        num += samples[p].weight * (b[p] - ref[p]).square().sum();
        den += samples[p].weight * ref[p].square().sum();
    }
    return den > 0 ? std::sqrt(num / den) : std::nan("");
}

// --- running one solve ----------------------------------------------------------------

struct RunResult {
    bool ok = false;
    std::string error;
    SolverStats stats;
    std::vector<Rgb> values;  // radiosityAt the sample points
    double peakMb = 0;
    bool peakIsProcessMax = false;  // --no-fork: the process's running peak
};

// The fields of SolverStats we report, as plain data for the pipe.
struct StatsPod {
    std::int64_t inputFaces, elements, leaves, links, rays, iterations, sweeps;
    double seconds, linkSeconds, gatherSeconds, minArea, lastChange;
    int threads;
};

StatsPod toPod(const SolverStats& s) {
    return {s.inputFaces, s.elements,   s.leaves,  s.links,       s.rays,
            s.iterations, s.sweeps,     s.seconds, s.linkSeconds, s.gatherSeconds,
            s.minArea,    s.lastChange, s.threads};
}

SolverStats fromPod(const StatsPod& p) {
    SolverStats s;
    s.inputFaces = p.inputFaces;
    s.elements = p.elements;
    s.leaves = p.leaves;
    s.links = p.links;
    s.rays = p.rays;
    s.iterations = p.iterations;
    s.sweeps = p.sweeps;
    s.seconds = p.seconds;
    s.linkSeconds = p.linkSeconds;
    s.gatherSeconds = p.gatherSeconds;
    s.minArea = p.minArea;
    s.lastChange = p.lastChange;
    s.threads = p.threads;
    return s;
}

RunResult solveInProcess(const Scene& scene, const SolverSettings& settings,
                         const std::vector<int>& faces, const std::vector<Vec3>& points) {
    RunResult r;
    try {
        hirad::Solver solver(scene, settings);
        solver.solve();
        r.stats = solver.stats();
        r.values = solver.radiosityAt(faces, points);
        r.ok = true;
    } catch (const std::exception& e) {
        r.error = e.what();
    }
    return r;
}

bool writeAll(int fd, const void* data, size_t n) {
    const char* p = static_cast<const char*>(data);
    while (n > 0) {
        const ssize_t w = ::write(fd, p, n);
        if (w < 0 && errno == EINTR) continue;
        if (w <= 0) return false;
        p += w;
        n -= static_cast<size_t>(w);
    }
    return true;
}

// timeoutSeconds > 0: the child is killed by SIGALRM after that much wall time.
RunResult solveForked(const Scene& scene, const SolverSettings& settings,
                      const std::vector<int>& faces, const std::vector<Vec3>& points,
                      unsigned timeoutSeconds) {
    RunResult r;
    int fds[2];
    if (::pipe(fds) != 0) {
        r.error = std::string("pipe: ") + std::strerror(errno);
        return r;
    }
    std::fflush(stdout);
    std::fflush(stderr);
    const pid_t parent = ::getpid();
    const pid_t pid = ::fork();
    if (pid < 0) {
        r.error = std::string("fork: ") + std::strerror(errno);
        ::close(fds[0]);
        ::close(fds[1]);
        return r;
    }
    if (pid == 0) {
        // Child: solve, send results, _exit (no destructors, no stdio flush of the
        // parent's buffers).
        ::close(fds[0]);
        // Die with the bench (Ctrl-C, timeout(1)) instead of solving on as an orphan.
        ::prctl(PR_SET_PDEATHSIG, SIGKILL);
        if (::getppid() != parent) ::_exit(4);
        if (timeoutSeconds > 0) ::alarm(timeoutSeconds);
        const RunResult c = solveInProcess(scene, settings, faces, points);
        const char ok = c.ok ? 1 : 0;
        bool good = writeAll(fds[1], &ok, 1);
        if (c.ok) {
            const StatsPod pod = toPod(c.stats);
            const std::uint64_t n = c.values.size();
            good = good && writeAll(fds[1], &pod, sizeof(pod)) && writeAll(fds[1], &n, sizeof(n));
            for (const Rgb& v : c.values) {
                const double d[3] = {v[0], v[1], v[2]};
                good = good && writeAll(fds[1], d, sizeof(d));
            }
        } else {
            good = good && writeAll(fds[1], c.error.data(), c.error.size());
        }
        ::close(fds[1]);
        ::_exit(good ? 0 : 3);
    }
    ::close(fds[1]);
    std::string data;
    char buf[1 << 16];
    for (;;) {
        const ssize_t n = ::read(fds[0], buf, sizeof(buf));
        if (n < 0 && errno == EINTR) continue;
        if (n <= 0) break;
        data.append(buf, static_cast<size_t>(n));
    }
    ::close(fds[0]);
    int status = 0;
    struct rusage usage;
    std::memset(&usage, 0, sizeof(usage));
    while (::wait4(pid, &status, 0, &usage) < 0 && errno == EINTR) {
    }
    r.peakMb = usage.ru_maxrss / 1024.0;  // Linux: kilobytes
    if (WIFSIGNALED(status) && WTERMSIG(status) == SIGALRM) {
        r.error = "timed out after " + std::to_string(timeoutSeconds) + " s (--timeout)";
        return r;
    }
    if (WIFSIGNALED(status)) {
        r.error = "solve crashed with signal " + std::to_string(WTERMSIG(status)) + " (" +
                  strsignal(WTERMSIG(status)) + ")";
        return r;
    }
    if (data.empty()) {
        r.error =
            "child exited with status " + std::to_string(WEXITSTATUS(status)) + " and no result";
        return r;
    }
    if (data[0] == 0) {
        r.error = data.substr(1);
        return r;
    }
    size_t at = 1;
    StatsPod pod;
    std::uint64_t n = 0;
    if (data.size() < at + sizeof(pod) + sizeof(n)) {
        r.error = "truncated result from child";
        return r;
    }
    std::memcpy(&pod, data.data() + at, sizeof(pod));
    at += sizeof(pod);
    std::memcpy(&n, data.data() + at, sizeof(n));
    at += sizeof(n);
    if (data.size() != at + n * 3 * sizeof(double)) {
        r.error = "truncated result from child";
        return r;
    }
    r.values.resize(n);
    for (std::uint64_t p = 0; p < n; ++p) {
        double d[3];
        std::memcpy(d, data.data() + at, sizeof(d));
        at += sizeof(d);
        r.values[p] = Rgb(d[0], d[1], d[2]);
    }
    r.stats = fromPod(pod);
    r.ok = true;
    return r;
}

struct Bench {
    bool fork = true;
    unsigned timeoutSeconds = 0;
    std::vector<Sample> samples;
    std::vector<Rgb> reference;  // empty until the reference ran

    RunResult run(const Variant& variant, const SolverSettings& settings) const {
        std::vector<int> faces;
        std::vector<Vec3> points;
        for (const Sample& s : samples) {
            faces.push_back(faceOfSample(variant, s));
            points.push_back(s.point);
        }
        if (fork) return solveForked(variant.scene, settings, faces, points, timeoutSeconds);
        RunResult r = solveInProcess(variant.scene, settings, faces, points);
        struct rusage usage;
        getrusage(RUSAGE_SELF, &usage);
        r.peakMb = usage.ru_maxrss / 1024.0;
        r.peakIsProcessMax = true;
        return r;
    }
};

// --- printing -------------------------------------------------------------------------

void printHeader(const char* first) {
    std::printf("%-18s %7s %9s %10s %11s %9s %5s %8s %8s %10s %4s\n", first, "faces", "elements",
                "links", "rays", "Mrays/s", "iter", "seconds", "peak MB", "rel L2", "thr");
}

void printRow(const std::string& label, const RunResult& r, const std::vector<Sample>& samples,
              const std::vector<Rgb>& reference) {
    if (!r.ok) {
        std::printf("%-18s FAILED: %s\n", label.c_str(), r.error.c_str());
        std::fflush(stdout);
        return;
    }
    const SolverStats& s = r.stats;
    const double raysPerSecond = s.linkSeconds > 0 ? s.rays / s.linkSeconds : 0.0;
    char err[32];
    if (reference.empty()) {
        std::snprintf(err, sizeof(err), "%s", "-");
    } else {
        std::snprintf(err, sizeof(err), "%.3e", relativeL2(samples, r.values, reference));
    }
    std::printf("%-18s %7lld %9lld %10lld %11lld %9.2f %5lld %8.3f %7.1f%s %10s %4d\n",
                label.c_str(), static_cast<long long>(s.inputFaces),
                static_cast<long long>(s.elements), static_cast<long long>(s.links),
                static_cast<long long>(s.rays), raysPerSecond * 1e-6,
                static_cast<long long>(s.iterations), s.seconds, r.peakMb,
                r.peakIsProcessMax ? "*" : " ", err, s.threads);
    std::fflush(stdout);
}

// --- command line ---------------------------------------------------------------------

const char kUsage[] =
    "usage: bench_solve [scene.obj] [options]\n"
    "  --quick               small sizes only (split up to 16 quads per face)\n"
    "  --max-split N         largest pre-split, quads per face (4, 16, 64, 256; default 256)\n"
    "  --samples N           error sample points on the base scene (default 2000)\n"
    "  --threads N           threads for all rows but the threads table (default 0 = all)\n"
    "  --ref-bf-epsilon X    reference bf_epsilon (default 3e-6; --quick 1e-5)\n"
    "  --ref-min-area X      reference min_area, scene units^2 (default 10; --quick 20)\n"
    "  --ref-rays N          reference visibility rays per link (default 128; --quick 64)\n"
    "  --clustering C        pre-split rows all-pairs (off), clustered (on) or both (default)\n"
    "  --timeout S           give up on a solve after S seconds of wall time (default none)\n"
    "  --no-fork             solve in this process (peak MB is then the running maximum;\n"
    "                        --timeout does not apply)\n";

struct Options {
    std::string scenePath = std::string(HIRAD_SCENES_DIR) + "/cornell_box.obj";
    bool quick = false;
    int maxSplitQuads = 256;
    bool maxSplitGiven = false;
    int samples = 2000;
    int threads = 0;
    // Reference settings; NaN/-1 = not given. The full run uses a finer reference
    // than --quick: at 1e-5 / 20 / 64 the reference itself is off by about 0.5%
    // (measured against 1e-6 / 5 / 256), as much as the finest sweep row.
    double refEpsilon = std::nan("");
    double refMinArea = std::nan("");
    int refRays = -1;
    bool fork = true;
    int timeoutSeconds = 0;
    std::vector<hirad::Clustering> clustering = {hirad::Clustering::kOff, hirad::Clustering::kOn};
};

[[noreturn]] void usageError(const std::string& msg) {
    std::fprintf(stderr, "bench_solve: %s\n\n%s", msg.c_str(), kUsage);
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
        } else if (a == "--timeout") {
            o.timeoutSeconds = intArg(argc, argv, i, 0);
        } else if (a == "--no-fork") {
            o.fork = false;
        } else if (a == "--max-split") {
            o.maxSplitQuads = intArg(argc, argv, i, 1);
            o.maxSplitGiven = true;
        } else if (a == "--samples") {
            o.samples = intArg(argc, argv, i, 1);
        } else if (a == "--threads") {
            o.threads = intArg(argc, argv, i, 0);
        } else if (a == "--ref-bf-epsilon") {
            o.refEpsilon = numberArg(argc, argv, i);
        } else if (a == "--ref-min-area") {
            o.refMinArea = numberArg(argc, argv, i);
        } else if (a == "--clustering") {
            if (i + 1 >= argc) usageError("--clustering needs a value");
            const std::string c = argv[++i];
            if (c == "on") {
                o.clustering = {hirad::Clustering::kOn};
            } else if (c == "off") {
                o.clustering = {hirad::Clustering::kOff};
            } else if (c == "both") {
                o.clustering = {hirad::Clustering::kOff, hirad::Clustering::kOn};
            } else {
                usageError("--clustering: expected on, off or both");
            }
        } else if (a == "--ref-rays") {
            o.refRays = intArg(argc, argv, i, 0);
        } else if (!a.empty() && a[0] == '-') {
            usageError("unknown option " + a);
        } else if (!haveScene) {
            o.scenePath = a;
            haveScene = true;
        } else {
            usageError("more than one scene given");
        }
    }
    if (o.quick && !o.maxSplitGiven) o.maxSplitQuads = 16;
    if (std::isnan(o.refEpsilon)) o.refEpsilon = o.quick ? 1e-5 : 3e-6;
    if (std::isnan(o.refMinArea)) o.refMinArea = o.quick ? 20 : 10;
    if (o.refRays < 0) o.refRays = o.quick ? 64 : 128;
    return o;
}

std::string fmtSettings(const SolverSettings& s) {
    char buf[160];
    std::snprintf(buf, sizeof(buf), "bf_epsilon %g, min_area %g, rays %d, tolerance %g, threads %d",
                  s.bfEpsilon, s.minArea, s.visibilityRays, s.tolerance, s.threads);
    return buf;
}

int run(const Options& opt) {
    Scene base;
    const hirad::ObjInfo info = hirad::loadObj(opt.scenePath, base);
    for (const std::string& w : info.warnings) std::printf("warning: %s\n", w.c_str());

    std::printf("bench_solve: %s (%d meshes, %d faces)\n", opt.scenePath.c_str(), info.meshes,
                info.faces);
    std::printf(
        "machine: %u hardware threads (std::thread::hardware_concurrency), "
        "%ld online cores (sysconf)\n",
        std::thread::hardware_concurrency(), sysconf(_SC_NPROCESSORS_ONLN));

    Bench bench;
    bench.fork = opt.fork;
    bench.timeoutSeconds = static_cast<unsigned>(opt.timeoutSeconds);
    bench.samples = makeSamples(base, opt.samples);
    double sampleArea = 0;
    for (const Sample& s : bench.samples) sampleArea += s.weight;
    std::printf("error: relative L2 over %zu sample points (area %.6g) against the reference\n",
                bench.samples.size(), sampleArea);
    std::printf("rays/s = rays / linkSeconds; peak MB = %s\n\n",
                opt.fork ? "peak resident set of the solve's own process"
                         : "running peak of this process (*)");

    const std::vector<bool> noSplit(base.numFaces(), false);
    const Variant plain = splitScene(base, noSplit, 1);

    SolverSettings defaults;
    defaults.threads = opt.threads;

    // Reference: the converged fine solution.
    SolverSettings refSettings = defaults;
    refSettings.bfEpsilon = opt.refEpsilon;
    refSettings.minArea = opt.refMinArea;
    refSettings.visibilityRays = opt.refRays;
    std::printf("reference (%s)\n", fmtSettings(refSettings).c_str());
    printHeader("case");
    const RunResult ref = bench.run(plain, refSettings);
    printRow("reference", ref, bench.samples, {});
    // Without a reference the tables still show cost; the error column reads "-".
    if (ref.ok) {
        bench.reference = ref.values;
    } else {
        std::printf("(no reference: error columns left empty)\n");
    }

    // Pre-split room shell.
    const std::vector<bool> shell = shellQuads(base);
    const int nShell = static_cast<int>(std::count(shell.begin(), shell.end(), true));
    std::printf("\npre-split: %d room-shell quads split k x k (default settings: %s)\n", nShell,
                fmtSettings(defaults).c_str());
    printHeader("quads/face");
    for (int k : {1, 2, 4, 8, 16}) {
        if (k * k > opt.maxSplitQuads) break;
        const Variant v = k == 1 ? plain : splitScene(base, shell, k);
        for (const hirad::Clustering c : opt.clustering) {
            SolverSettings s = defaults;
            s.clustering = c;
            const std::string label =
                std::to_string(k * k) + (c == hirad::Clustering::kOn ? " clustered" : " all-pairs");
            printRow(label, bench.run(v, s), bench.samples, bench.reference);
        }
    }

    // bf_epsilon sweep.
    std::printf("\nbf_epsilon sweep on the plain box (otherwise default settings)\n");
    printHeader("bf_epsilon");
    for (double eps : {3e-3, 1e-3, 3e-4, 1e-4}) {
        SolverSettings s = defaults;
        s.bfEpsilon = eps;
        char label[32];
        std::snprintf(label, sizeof(label), "%g", eps);
        printRow(label, bench.run(plain, s), bench.samples, bench.reference);
    }

    // Threads: results must not depend on them, so the error column should match.
    std::printf("\nthreads, plain box, default settings\n");
    printHeader("threads");
    for (int t : {1, 2}) {
        SolverSettings s = defaults;
        s.threads = t;
        printRow(std::to_string(t), bench.run(plain, s), bench.samples, bench.reference);
    }
    return 0;
}

}  // namespace

int main(int argc, char** argv) {
    const Options opt = parseArgs(argc, argv);
    try {
        return run(opt);
    } catch (const std::exception& e) {
        std::fflush(stdout);
        std::fprintf(stderr, "bench_solve: error: %s\n", e.what());
        return 1;
    }
}
