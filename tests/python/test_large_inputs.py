"""Large and awkward input (issue 6, "Large-input robustness"): many faces, repeated solves.
Results are checked against the closed-box identity B = E / (1 - rho) (reference README,
"Closed box ("furnace")"), memory against what malloc reports.

Bounds are from measurements (printed by the tests, `pytest -s`); each says what it was
measured at. The large furnace runs at HIRAD_LARGE_FACES faces, default 200,000: 47 s on
this two-core machine when quiet, about twice that when it is shared.
HIRAD_LARGE_FACES=1000000 runs the issue's million faces: 279 s quiet (541 s shared),
2.4 GB peak.
"""
import ctypes
import os
import resource
import time

import numpy as np
import pytest

import _hirad
import builders
from test_dynamic import face_areas

LARGE_FACES = int(os.environ.get("HIRAD_LARGE_FACES", "200000"))
E, RHO = np.array([1.0, 2.0, 0.5]), 0.5  # furnace emission and reflectance
COARSE = dict(bf_epsilon=1e-2, visibility_rays=4)
SETTINGS = dict(bf_epsilon=3e-3)

_libc = ctypes.CDLL("libc.so.6")


class _Mallinfo2(ctypes.Structure):
    _fields_ = [(name, ctypes.c_size_t) for name in (
        "arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks",
        "fordblks", "keepcost")]


_libc.mallinfo2.restype = _Mallinfo2


def heap_bytes():
    """Bytes malloc has handed out and not had back (all arenas, mmapped blocks included):
    unlike the resident set, blind to fragmentation and to pages malloc keeps cached."""
    m = _libc.mallinfo2()
    return m.uordblks + m.hblkhd


def rss_bytes():
    """The process's current resident set (/proc/self/statm), after malloc has returned
    what it can to the system."""
    _libc.malloc_trim(0)
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def reset_peak_rss():
    """Resets the peak resident set (VmHWM, which getrusage's ru_maxrss and so the stats'
    peak_memory_bytes report) to the current one (Linux >= 4.0, proc(5) clear_refs)."""
    with open("/proc/self/clear_refs", "w") as f:
        f.write("5")
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024


def lit_room(n, rho=0.5, light=5.0, rho_light=0.3):
    """The unit room [0, 1]^3 lit inside, one mesh of n x n quads per side (box_mesh order);
    the ceiling quads with centres in |x - 0.5|, |z - 0.5| < 0.15 emit `light` (so the
    light is symmetric under the room's quarter turns about its vertical axis).
    Returns the mesh and per-face reflectance and emission (F,)."""
    mesh = builders.box_mesh((0, 0, 0), (1, 1, 1), n, inward=True)
    c = face_centres(mesh)
    lit = (c[:, 1] > 1 - 1e-9) & (np.abs(c[:, 0] - 0.5) < 0.15) & (np.abs(c[:, 2] - 0.5) < 0.15)
    return mesh, np.where(lit, rho_light, rho), np.where(lit, light, 0.0)


def face_centres(mesh):
    """(F, 3) corner means of an all-quad mesh."""
    v, _, i = mesh
    return v[i.reshape(-1, 4)].mean(axis=1)


# --- many faces ------------------------------------------------------------------------


def furnace_room(faces):
    """A closed room 5 x 2.5 x 5 of gridded walls with nine instances of a floating cube
    (0.5 m, 4 x 4 quads a side, each turned about the vertical), about `faces` faces in
    all; every face emits E with reflectance RHO. Returns the scene and the walls' face
    count."""
    cube = builders.box_mesh((-0.25, -0.25, -0.25), (0.25, 0.25, 0.25), 4)
    n = max(1, int(round(np.sqrt((faces - 9 * len(cube[1])) / 6))))
    scene = _hirad.Scene()
    builders.add_arrays(scene, builders.box_mesh((0, 0, 0), (5, 2.5, 5), n, inward=True), RHO,
                        E)
    walls = scene.num_faces
    for k, (x, z) in enumerate([(x, z) for x in (1.0, 2.5, 4.0) for z in (1.0, 2.5, 4.0)]):
        builders.add_arrays(scene, builders.placed(cube, builders.rotation_y(0.3 * k),
                                                   (x, 1.0, z)), RHO, E)
    return scene, walls


def test_large_furnace():
    # Measured at COARSE settings (4 shadow rays: the cubes' partial shadows are noisy),
    # B / (E / (1 - rho)) per face, area mean: 100k faces [0.958, 1.044], 0.9993, in 22 s
    # (2.3M links); 200k [0.951, 1.049], 1.0003, in 47 s (4.0M links); 1M [0.941, 1.041],
    # 1.0003, in 279 s (18M links). A gridded unit cube alone, no cubes in it: 100k
    # [0.988, 1.008], 1M [0.991, 1.006].
    t = time.perf_counter()
    scene, walls = furnace_room(LARGE_FACES)
    built = time.perf_counter() - t
    rss_before, heap_before = rss_bytes(), heap_bytes()
    peak_before = reset_peak_rss()
    solver = builders.solve(scene, clustering=True, **COARSE)
    st = solver.stats()
    heap_solver, rss_solver = heap_bytes() - heap_before, rss_bytes() - rss_before
    b = solver.face_radiosity() / (E / (1 - RHO))
    areas = face_areas(solver, scene)
    mean = (areas @ b) / areas.sum()
    print(f"\nlarge furnace: {scene.num_faces} faces built in {built:.1f} s, solved in "
          f"{st['seconds']:.1f} s; B / expected walls [{b[:walls].min():.4f}, "
          f"{b[:walls].max():.4f}], cubes [{b[walls:].min():.4f}, {b[walls:].max():.4f}], "
          f"area mean {mean[0]:.5f}; {st['clusters']} clusters, {st['links']} links, "
          f"{st['elements']} elements; peak {st['peak_memory_bytes'] / 1e6:.0f} MB (RSS "
          f"before {rss_before / 1e6:.0f} MB, earlier peak {peak_before / 1e6:.0f} MB), "
          f"element {st['element_bytes'] / 1e6:.0f} MB + link {st['link_bytes'] / 1e6:.0f} "
          f"MB, solver heap {heap_solver / 1e6:.0f} MB, RSS {rss_solver / 1e6:.0f} MB")
    assert abs(scene.num_faces - LARGE_FACES) < 0.01 * LARGE_FACES
    assert st["clusters"] > 0.9 * st["root_patches"] and st["skipped_faces"] == 0
    assert np.all(np.isfinite(b))
    np.testing.assert_allclose(b, 1.0, atol=0.08)
    np.testing.assert_allclose(mean, 1.0, atol=0.01)
    # The stats' element and link bytes are memory the solver holds: no more than what
    # malloc handed out to it, and half of it (measured: 120 of 242 MB at 100k, 225 of 467
    # MB at 200k, 1,076 of 2,156 MB at 1M; the rest is the scene copy, the ray-tracing
    # hierarchy and the reconstruction).
    held = st["element_bytes"] + st["link_bytes"]
    assert held <= heap_solver < 2.5 * held
    assert st["bytes_per_link"] == pytest.approx(st["link_bytes"] / st["links"])
    # The solve's own peak over the resident set before it, measured: 2.4-2.5 kB a face at
    # 100k (248 MB) and 200k (472 MB), 2.2 kB at 1M (2.2 GB; 2.4 GB for the process).
    assert st["peak_memory_bytes"] - rss_before < 4000 * scene.num_faces


# --- leaks -----------------------------------------------------------------------------


def test_repeated_solves_do_not_leak():
    # A 5,400-face room solved by new solvers, again by one solver, and lit and unlit by AR
    # and FE edits (81 lights). What malloc holds must stay where the first round of each
    # put it; the resident set may creep by what malloc and the threads keep. Measured:
    # heap +5 kB over 4 new solvers, +87 kB over 3 re-solves (51, 34, 2), +3 kB over 4
    # light cycles, of the 12.4 MB a solver holds; resident set +1.8 MB and +3.0 MB.
    scene = _hirad.Scene()
    mesh, rho, e = lit_room(30)
    builders.add_arrays(scene, mesh, rho, e)
    back = np.flatnonzero(np.abs(face_centres(mesh)[:, 2]) < 1e-9)  # z = 0, lit toward +z
    centres = face_centres(mesh)[back]
    h = 1 / 30
    adds = [dict(face=int(f), polygon=builders.rect_corners(c - (h / 2, h / 2, 0), (h, 0, 0),
                                                             (0, h, 0)), emission=(8.0, 8.0, 6.0))
            for f, c in zip(back, centres) if 0.3 < c[0] < 0.6 and 0.3 < c[1] < 0.6]
    settings = dict(clustering=True, **COARSE)
    heap, rss = [], []

    def measure():
        heap.append(heap_bytes())
        rss.append(rss_bytes())

    t = time.perf_counter()
    for _ in range(5):
        solver = builders.solve(scene, **settings)
        del solver
        measure()
    solver = _hirad.Solver(scene, **settings)
    for _ in range(4):
        solver.solve()
        measure()
    base = solver.face_radiosity()
    for method in ("ar", "fe", "ar", "fe"):
        ids = solver.edit_lights(add=adds, method=method)
        assert len(solver.lights()) == len(adds)
        assert solver.face_radiosity().sum() > 1.5 * base.sum()  # the lights are on
        solver.edit_lights(remove=ids, method=method)
        assert solver.lights() == []
        measure()
    print(f"\nleaks: {time.perf_counter() - t:.1f} s, {len(adds)} lights; heap MB",
          np.round(np.array(heap) / 1e6, 3).tolist(), "RSS MB",
          np.round(np.array(rss) / 1e6, 1).tolist())
    heap, rss = np.array(heap), np.array(rss)
    held = heap[5] - heap[4]  # one solver's memory
    assert held > 5e6
    # New solvers, deleted: back to the first round's heap. One solver solved again: its
    # first solve's. Lights added and removed: the first cycle's.
    for phase in (heap[0:5], heap[5:9], heap[9:]):
        assert np.all(np.abs(phase - phase[0]) < 0.02 * held)
    assert np.all(rss[1:5] - rss[0] < 10e6) and np.all(rss[6:] - rss[5] < 10e6)
