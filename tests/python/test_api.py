"""The Python surface beyond numbers: stats, inspection arrays, repr, progress and
cancellation, the GIL, degenerate scenes, OBJ loading."""

import os
import threading
import time

import numpy as np
import pytest

import _hirad
import builders
from conftest import small_room

STATS_KEYS = {"input_faces", "skipped_faces", "covered_faces", "covered_area", "root_patches",
              "elements", "leaves", "links",
              "rays", "iterations", "sweeps", "seconds", "link_seconds", "gather_seconds",
              "ray_cpu_seconds", "last_update_seconds", "last_update_method",
              "elements_added", "links_added", "clusters",
              "min_area", "last_change", "threads", "element_bytes", "link_bytes",
              "bytes_per_element", "bytes_per_link", "peak_memory_bytes",
              "visibility_cache_bytes"}
SCENES_DIR = os.path.join(os.path.dirname(__file__), os.pardir, os.pardir, "scenes")


def test_stats_elements_links(room):
    s = builders.solve(room, min_area=1e-3)
    st = s.stats()
    assert set(st) == STATS_KEYS  # snake_case of every SolverStats field (solver.h)
    assert st["input_faces"] == room.num_faces and st["skipped_faces"] == 0
    assert st["min_area"] == 1e-3 and st["iterations"] >= 1 and st["rays"] > 0
    el, lk = s.elements(), s.links()
    n = st["elements"]
    assert {k: v.shape for k, v in el.items()} == {
        "face": (n,), "parent": (n,), "level": (n,), "area": (n,), "centroid": (n, 3),
        "normal": (n, 3), "radiosity": (n, 3), "emission": (n, 3), "leaf": (n,),
        "transport_scale": (n, 3)}
    assert el["leaf"].dtype == bool and el["leaf"].sum() == st["leaves"]
    assert el["centroid"].dtype == np.float64 and el["face"].dtype == np.int64
    roots = el["parent"] < 0
    assert roots.sum() == st["root_patches"] and np.all(el["level"][roots] == 0)
    # Children are a quarter of their parent (quadtree) and sit one level below it.
    kids = ~roots
    np.testing.assert_allclose(el["area"][kids] * 4, el["area"][el["parent"][kids]], rtol=1e-6)
    np.testing.assert_array_equal(el["level"][kids], el["level"][el["parent"][kids]] + 1)
    np.testing.assert_allclose(np.linalg.norm(el["normal"], axis=1), 1.0, rtol=1e-9)
    assert len(lk["receiver"]) == st["links"]
    assert np.all((lk["visibility"] >= 0) & (lk["visibility"] <= 1))
    assert np.all(lk["form_factor"] > 0)
    # The block hides parts of the room from each other.
    assert np.any(lk["visibility"] < 1)


def test_stats_memory(room):
    # A link is its source id, its form factor, three 16-bit numbers and two flags
    # (hierarchy.h's Link: 16 bytes), plus its copy for the sweeps, source and F * V
    # (state.h's GatherLink: 8 bytes); an element holds its corners, normal and
    # centroid (6 x 3 doubles), three RGB triples in double (radiosity, irradiance) and
    # three in float (reflectance, emission, transport scale) at least. The process's peak
    # resident set holds them both.
    s = builders.solve(room, min_area=1e-3)
    st = s.stats()
    # After a solve the lists hold no slack: exactly a Link per link, and a GatherLink
    # per link with room for an update's new links (solver.cpp's kUpdateRoom: 1/32 more,
    # at least 1,024).
    links = st["links"]
    assert st["link_bytes"] == 16 * links + 8 * (links + max(1024, links // 32))
    assert st["bytes_per_element"] >= 8 * (6 * 3 + 3 * 3) + 4 * 3 * 3
    assert st["link_bytes"] == pytest.approx(st["bytes_per_link"] * st["links"])
    assert st["element_bytes"] == pytest.approx(st["bytes_per_element"] * st["elements"])
    assert st["peak_memory_bytes"] >= st["element_bytes"] + st["link_bytes"]
    # FE adds no element: the element storage grows only by the update's additive transport
    # correction, three floats per element (state.h's transportAdd), and by the visibilities
    # its rays found for partly blocked links (kept for the next update, counted apart). Face
    # 0 is the floor.
    s.add_light(0, np.array([[0.7, 0.0, 0.7], [0.7, 0.0, 0.9], [0.9, 0.0, 0.9]]),
                [1.0, 1.0, 1.0], method="fe")
    after = s.stats()
    assert after["element_bytes"] == (st["element_bytes"] + 12 * st["elements"]
                                      + after["visibility_cache_bytes"])
    # A solve leaves the element array room for max(1024, n / 32) more elements: an AR
    # update that adds fewer does not copy it to grow (that doubled it, +280 bytes per
    # element with its list header). What grows is per-element bookkeeping (the
    # corrections above, the sweeps' list offsets): under 64 bytes per element, besides the
    # kept visibilities (counted apart).
    ar = builders.solve(room, min_area=1e-3)
    before = ar.stats()
    ar.add_light(0, np.array([[0.7, 0.0, 0.7], [0.7, 0.0, 0.9], [0.9, 0.0, 0.9]]),
                 [1.0, 1.0, 1.0], method="ar")
    after = ar.stats()
    assert 0 < after["elements_added"] < 1024
    grown = (after["element_bytes"] - after["visibility_cache_bytes"]
             - before["element_bytes"] + before["visibility_cache_bytes"])
    assert grown < 64 * before["elements"]
    assert "solved=True" in repr(s) and "Scene(meshes=" in repr(room)


def test_progress_and_cancel(room):
    s = _hirad.Solver(room, min_area=1e-3)
    seen = []
    s.solve(progress=lambda f: seen.append(f))  # None return: keep going
    assert seen, "progress was never called"
    assert all(0 <= f <= 1 for f in seen) and seen == sorted(seen)
    before = s.face_radiosity()

    s2 = _hirad.Solver(room, min_area=1e-3)
    with pytest.raises(_hirad.Cancelled):
        s2.solve(progress=lambda f: False)
    assert not s2.solved  # no previous solution: still unsolved
    with pytest.raises(RuntimeError, match=r"solve\(\) first"):
        s2.face_radiosity()

    # Cancelling a re-solve keeps the previous solution.
    with pytest.raises(_hirad.Cancelled):
        s.solve(progress=lambda f: f < 0.0)
    assert s.solved
    np.testing.assert_array_equal(s.face_radiosity(), before)

    # Long passes poll between chunks: a scene of 6 x 6 x 6 quads (216 root patches) calls
    # back during its root linking, before the first sweep can report a fraction above 0,
    # and cancelling on the first call stops the solve there.
    box = _hirad.Scene()
    builders.unit_cube_inward(box, 0.5, 1.0, n=6)
    fine = _hirad.Solver(box)
    fractions = []
    fine.solve(progress=lambda f: fractions.append(f))
    assert fractions[:8] == [0.0] * 8
    calls = []
    with pytest.raises(_hirad.Cancelled):
        _hirad.Solver(box).solve(progress=lambda f: calls.append(f) or False)
    assert calls == [0.0]

    # An exception in the callback cancels and comes back as itself.
    def boom(f):
        raise ZeroDivisionError("from the callback")

    with pytest.raises(ZeroDivisionError, match="from the callback"):
        s.solve(progress=boom)
    np.testing.assert_array_equal(s.face_radiosity(), before)
    with pytest.raises(TypeError, match="progress must be callable"):
        s.solve(progress=3)
    s.solve()  # still usable
    np.testing.assert_allclose(s.face_radiosity(), before, rtol=1e-12)


def test_gil_released_during_solve():
    # A solve of a few tenths of a second in a thread; the main thread keeps running
    # Python meanwhile. With the GIL held it would stall for whole refinement passes.
    scene = small_room()
    s = _hirad.Solver(scene, min_area=2e-4, bf_epsilon=1e-4, threads=1)
    started = threading.Event()
    t = threading.Thread(target=s.solve, kwargs=dict(progress=lambda f: started.set()))
    t0 = time.perf_counter()
    t.start()
    started.wait(30)
    ticks, longest, last = 0, 0.0, time.perf_counter()
    while t.is_alive():
        now = time.perf_counter()
        longest, last = max(longest, now - last), now
        ticks += 1
    t.join()
    duration = time.perf_counter() - t0
    print(f"solve {duration:.2f} s, main-thread ticks {ticks}, longest stall {longest:.3f} s")
    if duration < 0.2:
        pytest.skip("solve too fast to tell")
    assert ticks > 1000
    assert longest < 0.5 * duration
    assert s.solved


def test_busy_solver_refuses_concurrent_calls():
    scene = small_room()
    s = _hirad.Solver(scene, min_area=2e-4, bf_epsilon=1e-4, threads=1)
    inside = threading.Event()
    release = threading.Event()

    def progress(f):
        inside.set()
        release.wait(10)  # hold the solve here (with the GIL released by wait)
        return True

    t = threading.Thread(target=s.solve, kwargs=dict(progress=progress))
    t.start()
    try:
        assert inside.wait(30)
        assert s.busy and repr(s) == "Solver(<solving>)"
        with pytest.raises(RuntimeError, match="busy"):
            s.face_radiosity()
        with pytest.raises(RuntimeError, match="busy"):
            s.solve()
    finally:
        release.set()
        t.join()
    assert s.solved and not s.busy


def test_empty_scene():
    s = _hirad.Solver(_hirad.Scene())
    try:
        s.solve()
    except ValueError:
        return  # refusing an empty scene is acceptable too
    assert s.face_radiosity().shape == (0, 3)
    assert s.stats()["elements"] == 0


def test_zero_area_face_is_skipped():
    scene = _hirad.Scene()
    builders.add_rect(scene, (0, 0, 0), (0, 0, 1), (1, 0, 0), 0.5)  # floor, lit up
    # A degenerate (collinear) triangle above it, emitting.
    first = scene.add_mesh([[0, 1, 0], [0.5, 1, 0.5], [1, 1, 1]], [3], [0, 1, 2], [[0.5] * 3],
                           [[2.0, 1.0, 0.5]])
    builders.add_rect(scene, (0, 1, 0), (1, 0, 0), (0, 0, 1), 0.0, 1.0)  # light, lit down
    s = builders.solve(scene)
    assert s.stats()["skipped_faces"] == 1
    b = s.face_radiosity()
    np.testing.assert_array_equal(b[first], [2.0, 1.0, 0.5])  # skipped: its emission
    # The floor is lit by the light alone: rho * F = 0.5 * 0.199825 (README, C-11).
    np.testing.assert_allclose(b[0], 0.5 * 0.199825, rtol=0.01)


def test_non_planar_quad_in_furnace():
    # The unit cube with one corner pulled in by 0.02: three faces become non-planar quads
    # (the Cornell box's left wall is one, README). Still a closed furnace: B = E / (1 - rho).
    v = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float)
    v[7] -= 0.02  # corner (1, 1, 1)

    def i(x, y, z):
        return 4 * x + 2 * y + z

    quads = [  # counter-clockwise seen from inside
        [i(0, 0, 0), i(0, 0, 1), i(1, 0, 1), i(1, 0, 0)],  # floor
        [i(0, 1, 0), i(1, 1, 0), i(1, 1, 1), i(0, 1, 1)],  # ceiling
        [i(0, 0, 0), i(0, 1, 0), i(0, 1, 1), i(0, 0, 1)],  # x = 0
        [i(1, 0, 0), i(1, 0, 1), i(1, 1, 1), i(1, 1, 0)],  # x = 1
        [i(0, 0, 0), i(1, 0, 0), i(1, 1, 0), i(0, 1, 0)],  # z = 0
        [i(0, 0, 1), i(0, 1, 1), i(1, 1, 1), i(1, 0, 1)],  # z = 1
    ]
    scene = _hirad.Scene()
    scene.add_mesh(v, [4] * 6, np.ravel(quads), np.full((6, 3), 0.5), np.ones((6, 3)))
    s = builders.solve(scene)
    b = s.face_radiosity()
    print("non-planar furnace: face B / 2 in", b.min() / 2, b.max() / 2)
    assert np.all(np.isfinite(b))
    np.testing.assert_allclose(b, 2.0, rtol=0.02)
    vb = s.vertex_radiosity(0)
    assert vb.shape == (8, 3) and np.all(np.isfinite(vb))


def test_load_obj_cornell_box():
    scene, info = _hirad.load_obj(os.path.join(SCENES_DIR, "cornell_box.obj"))
    assert set(info) == {"meshes", "faces", "mesh_names", "warnings"}
    assert info["faces"] == scene.num_faces > 0 and info["meshes"] == scene.num_meshes
    assert len(info["mesh_names"]) == info["meshes"]
    assert "floor" in info["mesh_names"]
    s = builders.solve(scene, bf_epsilon=1e-2)
    b = s.face_radiosity()
    assert b.shape == (scene.num_faces, 3) and np.all(np.isfinite(b)) and np.all(b >= 0)
    assert b.max() > 1  # the light (README: radiance about (17, 12, 4))


def test_write_ply(tmp_path, room):
    s = builders.solve(room, bf_epsilon=1e-2)
    path = tmp_path / "room.ply"
    _hirad.write_ply(path, room, s, exposure=0.5)
    head = path.read_bytes()[:400]
    assert head.startswith(b"ply\nformat binary_little_endian 1.0")
    with pytest.raises(ValueError, match="do not match"):
        _hirad.write_ply(path, _hirad.Scene(), s)
