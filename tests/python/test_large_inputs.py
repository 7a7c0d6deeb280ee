"""Large and awkward input: many faces, repeated solves,
sliver and tiny faces, intersecting, coincident and nearly touching geometry, instanced
furniture, zero-area faces. Every result is checked against a number known another way:
the closed-box identity B = E / (1 - rho) (reference README, "Closed box ("furnace")"),
energy balance in a closed room (emitted = absorbed), symmetry, the same surface meshed
another way, or the unclustered solver.

Bounds are from measurements (printed by the tests, `pytest -s`); each says what it was
measured at. The large furnace runs at HIRAD_LARGE_FACES faces, default 200,000: 47 s on
this two-core machine when quiet (the whole file 80 s), about twice that when it is shared;
its solve took 22-26 s on 2026-12-18 (compact links and elements, quiet).
HIRAD_LARGE_FACES=1000000 runs the issue's million faces: 279 s quiet (541 s shared),
2.4 GB peak; on 2026-12-18 solved in 139 s, 2.24 GB peak (elements 633 MB, links 437 MB).

"""
import ctypes
import os
import resource
import time

import numpy as np
import pytest

import _hirad
import builders
from test_dynamic import face_areas, face_error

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


def absorbed_over_emitted(solver, areas, rho, emission):
    """Power absorbed / power emitted from the face means, grey rho and emission (F,):
    per face H = (B - E) / rho and the absorbed part is (1 - rho) H A (test_energy.py).
    In a closed room where nothing sees the back of a face, 1."""
    b = solver.face_radiosity()[:, 0]
    absorbed = np.sum(areas * (1 - rho) * (b - emission) / rho)
    return absorbed / np.sum(areas * emission)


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
    # (2.3M links); 200k [0.951, 1.049], 1.0003, in 47 s (4.0M links; on 2026-12-18 walls
    # [0.9528, 1.0475], cubes [0.9643, 1.0384], 0.99967, in 22-26 s); 1M [0.941, 1.041],
    # 1.0003, in 279 s (18M links; on 2026-12-18 walls [0.9399, 1.0404], cubes [0.9652,
    # 1.0388], 0.99847, in 139 s). A gridded unit cube alone, no cubes in it: 100k
    # [0.988, 1.008], 1M [0.991, 1.006]. With the leaves' own visibility of partly
    # blocked cluster links (2026-12-21): 200k walls [0.9541, 1.0639], cubes [0.9733,
    # 1.0462], 1.0040, in 28 s (their 8 rays a leaf at COARSE are noisy).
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


# --- sliver and tiny faces -------------------------------------------------------------

# The back wall's cuts along x: in the middle, 100 strips 1e-4 wide (aspect 1e4) and 90
# strips 1e-3 wide (aspect 1e3) each side of x = 0.5; 0.1-wide strips to the walls: 388.
CUTS = np.unique(np.concatenate([np.linspace(0, 0.4, 5), np.linspace(0.4, 0.41, 101),
                                 np.linspace(0.41, 0.5, 91), np.linspace(0.5, 0.59, 91),
                                 np.linspace(0.59, 0.6, 101), np.linspace(0.6, 1, 5)]))
BANDS = [(x, x + 0.1) for x in (0, 0.1, 0.2, 0.3)] + [(0.4, 0.41), (0.41, 0.5), (0.5, 0.59),
                                                      (0.59, 0.6)] + [
    (x, x + 0.1) for x in (0.6, 0.7, 0.8, 0.9)]
TINY = 0.01 * np.sqrt(6e-6)  # tiny squares' side: area 1e-10 of the room's 6
TINY_AT = [(x, 1e-3, z) for x in (0.15, 0.35, 0.5, 0.65, 0.85) for z in (0.15, 0.5, 0.85)]


def strips(cuts):
    """The back wall z = 0 of the unit room, lit toward +z, cut at x = cuts into
    full-height strips."""
    v = np.array([[x, y, 0.0] for x in cuts for y in (0.0, 1.0)])
    k = np.arange(len(cuts) - 1)
    faces = np.stack([2 * k, 2 * k + 2, 2 * k + 3, 2 * k + 1], axis=1)
    return v, np.full(len(k), 4), faces.ravel()


def tiny_squares():
    """Squares of side TINY centred at TINY_AT, 1 mm above the floor, lit upward."""
    return builders.merge_meshes([
        builders.quad_grid(np.subtract(p, (TINY / 2, 0, TINY / 2)), (0, 0, TINY), (TINY, 0, 0))
        for p in TINY_AT])


def awkward_room(cuts, furnace=False):
    """lit_room(8) with its back wall cut at `cuts` and the tiny squares above the floor
    (reflectance 0.5 like the floor); or, with `furnace`, every face emitting E with
    reflectance RHO. Returns the scene, the back wall's and the squares' first faces, and
    the (F, 3) centres of the room's faces (ids 0 to F - 1)."""
    mesh, rho, e = lit_room(8)
    keep = face_centres(mesh)[:, 2] > 1e-9
    mesh = (mesh[0], mesh[1][keep], mesh[2].reshape(-1, 4)[keep].ravel())
    rho, e = (RHO, E) if furnace else (rho[keep], e[keep])
    scene = _hirad.Scene()
    builders.add_arrays(scene, mesh, rho, e)
    wall = scene.num_faces
    builders.add_arrays(scene, strips(cuts), RHO if furnace else 0.5, E if furnace else None)
    tiny = scene.num_faces
    builders.add_arrays(scene, tiny_squares(), RHO if furnace else 0.5, E if furnace else None)
    return scene, wall, tiny, face_centres(mesh)


def band_means(solver, wall, cuts):
    """Area-weighted mean B (red) of the back wall over each band of BANDS."""
    b = solver.face_radiosity()[wall:wall + len(cuts) - 1, 0]
    left, width = cuts[:-1], np.diff(cuts)
    return np.array([np.sum((b * width)[(left >= lo - 1e-12) & (left < hi - 1e-12)]) / (hi - lo)
                     for lo, hi in BANDS])


@pytest.fixture(scope="module")
def one_quad_wall():
    """The awkward room with its back wall one quad, solved finely (bf_epsilon 3e-4, min_area
    2e-6, unclustered): the reference for the strips, and its band means by radiosity_at."""
    scene, wall, tiny, centres = awkward_room([0.0, 1.0])
    solver = builders.solve(scene, bf_epsilon=3e-4, min_area=2e-6, clustering=False)
    means = []
    for lo, hi in BANDS:
        points, w = builders.rect_samples((lo, 0, 0), (hi - lo, 0, 0), (0, 1, 0), 32)
        means.append(w @ solver.radiosity_at(wall, points)[:, 0] / w.sum())
    return np.array(means)


@pytest.mark.parametrize("clustering", [False, True])
def test_sliver_strips_match_one_quad(one_quad_wall, clustering):
    # 708 faces. Measured, band means of the strips / the one-quad wall's: unclustered
    # [0.985, 1.025], the slivers' bands within 0.6% of their 0.1-wide neighbours' (so this
    # is the settings' error, not the slivers'); clustered [1.001, 1.049], the 1e-4 strips
    # highest, 2% above their neighbours.
    scene, wall, tiny, centres = awkward_room(CUTS)
    solver = builders.solve(scene, clustering=clustering, **SETTINGS)
    b = solver.face_radiosity()
    ratio = band_means(solver, wall, CUTS) / one_quad_wall
    st = solver.stats()
    print(f"\nslivers, clustering={clustering}: {st['seconds']:.2f} s, {st['clusters']} clusters, "
          f"band means / one quad: {np.round(ratio, 4).tolist()}")
    assert np.all(np.isfinite(b)) and np.all(b >= 0)
    np.testing.assert_allclose(ratio, 1.0, atol=0.065 if clustering else 0.035)


@pytest.mark.parametrize("clustering", [False, True])
def test_tiny_faces_match_the_floor_below(clustering):
    # A square of 1e-10 of the room's area, 1 mm above the floor, sees what the floor
    # sees (not the floor itself): with the floor's reflectance it has the floor's
    # radiosity there (1 mm is within the cover gap, but it is far too small to be cut out of
    # the floor, covered.h). Measured B / floor's: unclustered [1.009, 1.017], clustered
    # [1.004, 1.015].
    scene, wall, tiny, centres = awkward_room(CUTS)
    solver = builders.solve(scene, clustering=clustering, **SETTINGS)
    b = solver.face_radiosity()[tiny:, 0]
    floor = np.flatnonzero(np.abs(centres[:, 1]) < 1e-9)
    points = np.array(TINY_AT) * (1, 0, 1)
    below = floor[np.argmin(np.linalg.norm(centres[floor][None] - points[:, None], axis=2),
                            axis=1)]
    # The floor's element solution there (face_radiosity is the tiny faces' own).
    ref = solver.radiosity_at(below, points, gather=False)[:, 0]
    print(f"\ntiny faces, clustering={clustering}: B / floor below {np.round(b / ref, 4).tolist()}")
    assert np.all(np.isfinite(b)) and np.all(b > 0)
    np.testing.assert_allclose(b / ref, 1.0, atol=0.03)


@pytest.mark.parametrize("clustering", [False, True])
def test_slivers_and_tiny_faces_in_furnace(clustering):
    # Measured B / (E / (1 - rho)): unclustered within 1.3e-4 everywhere; clustered room
    # [1.0029, 1.0067], strips [1.0038, 1.0179], tiny squares [1.0028, 1.0042] (on the
    # regular 1,536-face box of test_clustering.py: [1.0018, 1.0053]).
    scene, wall, tiny, centres = awkward_room(CUTS, furnace=True)
    solver = builders.solve(scene, clustering=clustering, **SETTINGS)
    b = solver.face_radiosity() / (E / (1 - RHO))
    print(f"\nfurnace with slivers, clustering={clustering}: room [{b[:wall].min():.5f}, "
          f"{b[:wall].max():.5f}], strips [{b[wall:tiny].min():.5f}, {b[wall:tiny].max():.5f}], "
          f"tiny [{b[tiny:].min():.5f}, {b[tiny:].max():.5f}]")
    np.testing.assert_allclose(b, 1.0, atol=0.025 if clustering else 1e-3)


# --- intersecting, coincident and nearly touching geometry -----------------------------


def inside_box(points, lo, hi, rotation=np.eye(3), offset=(0, 0, 0), margin=1e-9):
    """Which points lie strictly inside placed(box [lo, hi], rotation, offset)."""
    local = (np.asarray(points) - offset) @ np.asarray(rotation)
    return np.all((local > np.add(lo, margin)) & (local < np.subtract(hi, margin)), axis=-1)


# Box A stands through the floor, B through A, C (turned 0.5 rad) through B's top.
BOXES = [((0.15, -0.1, 0.15), (0.45, 0.4, 0.45), np.eye(3), (0, 0, 0)),
         ((0.35, 0.1, 0.3), (0.7, 0.55, 0.65), np.eye(3), (0, 0, 0)),
         ((-0.15, -0.05, -0.1), (0.15, 0.05, 0.1), builders.rotation_y(0.5), (0.6, 0.52, 0.45))]


def intersecting_room(n=8, n_box=4):
    """lit_room(n) with the boxes BOXES (n_box x n_box quads a side, reflectance 0.6).
    Returns the scene, per-face reflectance and emission (F,), and which faces are hidden:
    all four corners inside another box or below the floor."""
    room, rho, e = lit_room(n)
    scene = _hirad.Scene()
    builders.add_arrays(scene, room, rho, e)
    hidden = [np.zeros(len(rho), bool)]
    for k, (lo, hi, rot, off) in enumerate(BOXES):
        mesh = builders.placed(builders.box_mesh(lo, hi, n_box), rot, off)
        builders.add_arrays(scene, mesh, 0.6)
        corners = mesh[0][mesh[2].reshape(-1, 4)]
        inside = corners[..., 1] < 0
        for j, other in enumerate(BOXES):
            if j != k:
                inside |= inside_box(corners, *other)
        hidden.append(np.all(inside, axis=1))
        rho = np.concatenate([rho, np.full(len(mesh[1]), 0.6)])
        e = np.concatenate([e, np.zeros(len(mesh[1]))])
    return scene, rho, e, np.concatenate(hidden)


@pytest.fixture(scope="module")
def furnished():
    """furnished(room, clustering) -> (scene, per-face rho, emission, hidden, solver) for
    room "boxes" (intersecting_room()) or "chairs" (chairs_room(); rho, emission None and
    the chairs' first faces instead), solved at SETTINGS once for the module."""
    cache = {}

    def get(room, clustering):
        if (room, clustering) not in cache:
            if room == "boxes":
                scene, rho, e, hidden = intersecting_room()
                extra = (rho, e)
            else:
                scene, first, hidden = chairs_room()
                extra = (None, first)
            solver = builders.solve(scene, clustering=clustering, **SETTINGS)
            cache[room, clustering] = (scene, *extra, hidden, solver)
        return cache[room, clustering]

    return get


@pytest.mark.parametrize("clustering", [False, True])
def test_lit_room_balances_energy(clustering):
    # The empty closed room: every watt the lamp emits is absorbed somewhere. Measured,
    # absorbed / emitted, 16 x 16 quads a side (1,536 faces): all-pairs 0.9962; clustered
    # 0.9971, and 0.9918 before source clusters that hold a lamp among dark patches split
    # for it (refine.cpp, clusterLinkError: the lamp delivered 96.5% of its power).
    room, rho, e = lit_room(16)
    scene = _hirad.Scene()
    builders.add_arrays(scene, room, rho, e)
    solver = builders.solve(scene, clustering=clustering, **SETTINGS)
    ratio = absorbed_over_emitted(solver, face_areas(solver, scene), rho, e)
    print(f"\nlit room, 1,536 faces, clustering={clustering}: absorbed / emitted {ratio:.4f}")
    assert ratio == pytest.approx(1.0, abs=0.005)


@pytest.mark.parametrize("n, clustering", [(8, False), (8, True), (16, True)])
def test_intersecting_boxes_balance_energy(furnished, n, clustering):
    # Nothing escapes the room and no lit face sees the back of another (only the hidden
    # ones do), so the absorbed power is the emitted power. Measured, absorbed / emitted:
    # walls 8 x 8 (672 faces) unclustered 0.9874, clustered 0.9917; 16 x 16 (1,824 faces)
    # unclustered 0.989 (16 s, not run), clustered 0.9839. Clustered before the leaves'
    # own visibility of partly blocked cluster links and the cluster links' form factors
    # in the closure (refine.cpp, normalizeTransport): 0.9819 and 0.9597, the ceiling's
    # light 8% under a brute-force gather at its leaves.
    if n == 8:
        scene, rho, e, hidden, solver = furnished("boxes", clustering)
    else:
        scene, rho, e, hidden = intersecting_room(n)
        solver = builders.solve(scene, clustering=clustering, **SETTINGS)
    b = solver.face_radiosity()
    ratio = absorbed_over_emitted(solver, face_areas(solver, scene), rho, e)
    print(f"\nintersecting boxes, {len(b)} faces, clustering={clustering}: absorbed / emitted "
          f"{ratio:.4f}")
    assert np.all(np.isfinite(b)) and np.all(b >= 0)
    assert ratio == pytest.approx(1.0, abs=0.025)


def test_clustered_matches_all_pairs_among_intersecting_boxes(furnished):
    # The faces' radiosity, clustered against all-pairs, area-weighted relative L2 over
    # the faces that neither emit nor are hidden: measured 2.9% (672 faces; 2.1% at
    # 1,824). 4.8% (6.0%) before a leaf's partly blocked cluster links took its own
    # visibility of their light (refine.cpp, normalizeTransport): a link's rays average
    # over the hidden parts of both its clusters too.
    scene, rho, e, hidden, clustered = furnished("boxes", True)
    plain = furnished("boxes", False)[-1]
    keep = ~hidden & (e == 0)
    err = face_error(clustered.face_radiosity()[keep], plain.face_radiosity()[keep],
                     face_areas(plain, scene)[keep])
    print(f"\nintersecting boxes, clustered against all-pairs: {err:.4f}")
    assert err < 0.04


@pytest.mark.parametrize("room, clustering", [
    ("boxes", False), ("chairs", False), ("boxes", True), ("chairs", True)])
def test_hidden_faces_stay_dark(furnished, room, clustering):
    # A face inside another box, or lying on the floor facing it, sees only the backs of
    # faces: B = 0, but for light from elements that straddle the box's walls. Measured,
    # max hidden B / mean visible B of the furniture: boxes unclustered 0.0076, clustered
    # 0.0169; chairs unclustered 0.0131, clustered 0.0141 (a leg's top inside the seat,
    # its centre in the plane of the chair back's side). Before the leaves' own visibility
    # of partly blocked patch links from sources with children (refine.cpp,
    # radiosityCorrelated): 0.0093, 0.0141, 0.0069, 0.0108; boxes clustered 0.0122 before
    # that of the cluster links. Clustered, before:
    # - a receiving cluster's patches had to all face its way in one plane: chairs 2.52 (a
    #   leg's top inside the seat got the seat top's radiosity, the legs' bottoms the
    #   floor's);
    # - a cluster holding a patch that another surface stands on or cuts through
    #   (Element::contact) could receive as a whole: boxes 0.145 (one visibility for B's top
    #   in and out of C);
    # - a partly blocked cluster link to such a patch refined as any other (refine.cpp,
    #   kContactClusterBoost): boxes 0.0216 (the floor patch under B's bottom, half inside
    #   A, lit on average), chairs 0.0143.
    scene, _, _, hidden, solver = furnished(room, clustering)
    b = solver.face_radiosity()[:, 0]
    furniture = np.arange(len(b)) >= scene.mesh_range(1)["first_face"]
    worst = b[hidden].max() / b[furniture & ~hidden].mean()
    print(f"\nhidden faces, {room}, clustering={clustering}: {hidden.sum()} hidden, max B / mean "
          f"visible B {worst:.4f}")
    assert hidden.sum() > 20
    assert worst < 0.02


@pytest.mark.parametrize("clustering", [False, True])
def test_nearly_touching_faces_in_furnace(clustering):
    # The unit furnace room with a slab and, 5 mm below it, a block ("a table leg") split
    # 4 x 4 a side. Measured B / (E / (1 - rho)): unclustered [0.945, 1.011], clustered
    # [0.968, 1.029]. Before the transport correction capped a leaf's form factors at the
    # hemisphere (normalizeTransport's closure), the slab's underside over the block took both
    # the block's top through its own links and the floor under the block through its root's
    # (whose few rays missed the block): 1.79 of form factor, and the block's top got B 27%
    # above (clustered; 7% unclustered).
    scene = _hirad.Scene()
    builders.add_arrays(scene, builders.box_mesh((0, 0, 0), (1, 1, 1), 4, inward=True), RHO, E)
    builders.add_arrays(scene, builders.box_mesh((0.2, 0.5, 0.2), (0.8, 0.54, 0.8)), RHO, E)
    builders.add_arrays(scene, builders.box_mesh((0.45, 0.2, 0.45), (0.55, 0.495, 0.55), 4),
                        RHO, E)
    solver = builders.solve(scene, clustering=clustering, **COARSE)
    b = solver.face_radiosity() / (E / (1 - RHO))
    print(f"\nnearly touching, clustering={clustering}: B / expected [{b.min():.4f}, "
          f"{b.max():.4f}]")
    np.testing.assert_allclose(b, 1.0, atol=0.06)


def coincident_room(gap=0.0, rug=True):
    """lit_room(8) with: a floating block added twice, the same mesh; a rug (reflectance
    0.8) in the floor's plane over [0.3, 0.7]^2, 2 x 2 quads; and a panel of two sheets at
    x = 0.5 -+ gap / 2, lit away from each other (back to back when gap = 0), 4 x 4 quads
    each. All of it is symmetric about x = 0.5, as the room and its light are. Returns the
    scene and the first faces of: block, its copy, rug, the -x sheet, the +x sheet, end.
    Without `rug` the rug is left out (its first face is then the -x sheet's)."""
    room, rho, e = lit_room(8)
    scene = _hirad.Scene()
    builders.add_arrays(scene, room, rho, e)
    first = []
    block = builders.box_mesh((0.4, 0.3, 0.85), (0.6, 0.4, 0.95), 2)
    for mesh, r in [(block, 0.6), (block, 0.6),
                    (builders.quad_grid((0.3, 0, 0.3), (0, 0, 0.4), (0.4, 0, 0), 2, 2) if rug
                     else None, 0.8),
                    (builders.quad_grid((0.5 - gap / 2, 0.1, 0.2), (0, 0, 0.6), (0, 0.6, 0), 4,
                                        4), 0.5),
                    (builders.quad_grid((0.5 + gap / 2, 0.1, 0.2), (0, 0.6, 0), (0, 0, 0.6), 4,
                                        4), 0.5)]:
        first.append(scene.num_faces)
        if mesh is not None:
            builders.add_arrays(scene, mesh, r)
    return scene, first + [scene.num_faces]


def nearest_faces(centres, candidates, points):
    """For each point, the face among `candidates` (ids into centres) nearest to it."""
    d = np.linalg.norm(centres[candidates][None] - np.asarray(points)[:, None], axis=2)
    return candidates[np.argmin(d, axis=1)]


@pytest.mark.parametrize("clustering", [False, True])
def test_coincident_faces(clustering):
    # Measured: the copies differ by 2.5% unclustered (relative L2; each copy's links draw
    # their own shadow rays, and the block is in the panel's partial shadow: alone in the
    # room the copies agree to 4 digits), 0.3% clustered; the rug's B / rho over the floor's
    # within 1.2% / 3.2%; the sheets' mirror images 0.16% / 0.29%, back to back against 2 mm
    # apart 0.64% / 0.72% (unclustered / clustered). The rug covers the floor under it
    # (covered.h): the floor's irradiance there is taken from the same room without it.
    scene, (block, copy, rug, minus, plus, end) = coincident_room()
    solver = builders.solve(scene, clustering=clustering, **SETTINGS)
    b = solver.face_radiosity()
    assert np.all(np.isfinite(b)) and np.all(b >= 0)
    # The same polygons twice: the same radiosity.
    dup = face_error(b[copy:rug], b[block:copy], np.ones(copy - block))
    # The rug in the floor's plane receives what the floor under it receives: B / rho the
    # same (the floor there emits nothing).
    room = face_centres(lit_room(8)[0])
    floor = np.flatnonzero(np.abs(room[:, 1]) < 1e-9)
    ids, points, w = builders.sample_mesh_rect(scene, scene.mesh_of_face(rug), (0.3, 0, 0.3),
                                               (0, 0, 0.4), (0.4, 0, 0), 2, 8)
    bare = coincident_room(rug=False)[0]
    under = builders.solve(bare, clustering=clustering, **SETTINGS).radiosity_at(
        nearest_faces(room, floor, points), points)[:, 0] / 0.5
    rug_ratio = (b[rug:minus, 0] / 0.8) / np.bincount(ids - rug, w * under) * np.bincount(
        ids - rug, w)
    # Back-to-back sheets in the symmetric room: mirror images, the same radiosity.
    mirror = face_error(b[plus:end].reshape(4, 4, 3).transpose(1, 0, 2).reshape(-1, 3),
                        b[minus:plus], np.ones(16))
    # And the same as two sheets 2 mm apart.
    scene_gap, _ = coincident_room(gap=2e-3)
    apart = builders.solve(scene_gap, clustering=clustering, **SETTINGS).face_radiosity()
    gap = face_error(b[minus:end], apart[minus:end], np.ones(32))
    print(f"\ncoincident, clustering={clustering}: copies {dup:.4f}, rug B / rho over the "
          f"floor's {np.round(rug_ratio, 4)}, sheets' mirror {mirror:.4f}, back to back vs 2 mm "
          f"apart {gap:.4f}")
    assert dup < 0.06
    np.testing.assert_allclose(rug_ratio, 1.0, atol=0.06)
    assert mirror < 0.01 and gap < 0.015


# --- instanced furniture -----------------------------------------------------------------


def chair():
    """A chair of six boxes, one quad a side, seat centred on the vertical axis, back
    toward -z: the back passes through the seat and the legs into it, the legs stand on
    y = 0."""
    parts = [builders.box_mesh((-0.1, 0.2, -0.1), (0.1, 0.24, 0.1)),
             builders.box_mesh((-0.1, 0.22, -0.1), (0.1, 0.5, -0.08))]
    parts += [builders.box_mesh((x - 0.01, 0.0, z - 0.01), (x + 0.01, 0.21, z + 0.01))
              for x in (-0.08, 0.08) for z in (-0.08, 0.08)]
    return builders.merge_meshes(parts)


def chairs_room():
    """lit_room(8) with four instances of one chair around the room's vertical axis, each
    a quarter turn from the last (the room, its light and the chairs turn into themselves).
    Returns the scene, the chairs' first faces and which faces are hidden: the legs' tops
    (inside the seat) and bottoms (on the floor, facing it), the back's bottom (inside the
    seat)."""
    room, rho, e = lit_room(8)
    scene = _hirad.Scene()
    builders.add_arrays(scene, room, rho, e)
    base = builders.placed(chair(), builders.rotation_y(0.3), (0.27, 0, 0.05))
    first = []
    for k in range(4):
        turn = builders.rotation_y(k * np.pi / 2)
        mesh = builders.add_arrays(scene, builders.placed(base, turn, (0.5, 0, 0.5)), 0.6)
        first.append(scene.mesh_range(mesh)["first_face"])
    # box_mesh sides: -x, +x, -y, +y, -z, +z; boxes: seat, back, four legs.
    side = np.arange(36) % 6
    box = np.arange(36) // 6
    one = ((box >= 2) & ((side == 2) | (side == 3))) | ((box == 1) & (side == 2))
    return scene, first, np.concatenate([np.zeros(len(rho), bool)] + [one] * 4)


@pytest.mark.parametrize("clustering", [False, True])
def test_instanced_chairs_are_symmetric(furnished, clustering):
    # 528 faces. Relative L2 over the visible faces of each instance against instance 0,
    # measured: unclustered 0.5-0.9% (visibility jitter), clustered 0.7-1.3% (its hierarchy
    # is not symmetric; 1.2-2.5% before kContactClusterBoost); clustered against unclustered
    # over the chairs: 2.3%.
    scene, _, first, hidden, solver = furnished("chairs", clustering)
    n = first[1] - first[0]
    b = solver.face_radiosity()
    assert np.all(np.isfinite(b)) and np.all(b >= 0)
    areas = face_areas(solver, scene)
    visible = ~hidden[first[0]:first[0] + n]
    chairs = [b[f:f + n][visible] for f in first]
    err = [face_error(c, chairs[0], areas[first[0]:first[0] + n][visible]) for c in chairs[1:]]
    print(f"\ninstanced chairs, clustering={clustering}: instances vs the first "
          f"{np.round(err, 4).tolist()}")
    assert max(err) < (0.05 if clustering else 0.015)
    if clustering:
        plain = furnished("chairs", False)[-1].face_radiosity()
        on = slice(first[0], None)
        vs = face_error(b[on][~hidden[on]], plain[on][~hidden[on]], areas[on][~hidden[on]])
        print(f"clustered vs unclustered over the chairs' visible faces {vs:.4f}")
        assert vs < 0.04


# --- zero-area faces ---------------------------------------------------------------------


def test_zero_area_faces_in_a_large_mesh():
    # lit_room(16) (1,536 faces, clustered by default) with a zero-area face after every
    # eighth: four collinear corners, a repeated corner, one corner four times. They are
    # skipped, keep their emission, and change nothing else.
    room, rho, e = lit_room(16)
    v, _, i = room
    quads = i.reshape(-1, 4)
    nv = len(v)
    line = np.array([[0.2, 0.5, 0.0], [0.3, 0.5, 0.0], [0.4, 0.5, 0.0], [0.5, 0.5, 0.0]])
    faces, is_zero = [], []
    for f, q in enumerate(quads):
        faces.append(q)
        is_zero.append(False)
        if f % 8 == 7:
            faces.append([nv + np.arange(4), q[[0, 1, 1]], np.full(4, q[2])][(f // 8) % 3])
            is_zero.append(True)
    sizes, is_zero = [len(f) for f in faces], np.array(is_zero)
    n_all = len(sizes)
    rho_all, e_all = np.full(n_all, 0.5), np.zeros((n_all, 3))
    rho_all[~is_zero], e_all[~is_zero] = rho, e[:, None]
    e_all[is_zero] = (3.0, 2.0, 1.0)
    mixed = _hirad.Scene()
    mixed.add_mesh(np.concatenate([v, line]), sizes, np.concatenate(faces),
                   builders.face_rows(rho_all, n_all), e_all)
    plain = _hirad.Scene()
    builders.add_arrays(plain, room, rho, e)
    a = builders.solve(mixed, **SETTINGS)
    ref = builders.solve(plain, **SETTINGS)
    st = a.stats()
    b = a.face_radiosity()
    print(f"\nzero-area faces: {is_zero.sum()} of {n_all} skipped ({st['skipped_faces']}), "
          f"{st['clusters']} clusters; largest difference from the room without them "
          f"{np.abs(b[~is_zero] - ref.face_radiosity()).max():.3g}")
    assert st["skipped_faces"] == is_zero.sum() and st["clusters"] > 0
    np.testing.assert_array_equal(b[is_zero], e_all[is_zero])
    np.testing.assert_allclose(b[~is_zero], ref.face_radiosity(), rtol=1e-9)  # measured: equal
    zero_ids = np.flatnonzero(is_zero)
    np.testing.assert_array_equal(a.radiosity_at(zero_ids, np.full((len(zero_ids), 3), 0.5)),
                                  e_all[is_zero])
    assert np.all(np.isfinite(a.vertex_radiosity(0)))
