"""addon/core/lightsync.py: diffing painted lights against the solver's, on the real solver."""

import numpy as np
import pytest

import _hirad
from core.lights import DesiredLight, FaceGeometry
from core.lightsync import LightSync, light_key
from core.paint import texture_paint_lights, vertex_paint_lights
from core.stencil import stencil_lights
from test_core_lights import cornell, face_error, rel_max, room, solved

E = np.array([6.0, 5.0, 4.0])
WINDOW = np.array([[150.0, 150, 559.2], [420, 120, 559.2], [380, 330, 559.2],
                   [180, 300, 559.2]])  # Cornell back wall, mm
SETTINGS = dict(bf_epsilon=3e-3)  # test_dynamic's


def cornell_paint(scene_faces, face, strength=1.0, erase_floor=False):
    """Desired lights on the Cornell box: a red-to-blue vertex fade on the floor, a texture
    blob on the right (green) wall, a window stencil on the back wall."""
    floor = scene_faces.corner_range(face["floor"])
    colors = np.zeros((len(scene_faces.positions), 3))
    if not erase_floor:
        colors[floor] = [[1.0, 0, 0], [1, 0, 0], [0, 0, 1], [0.3, 0, 0.6]]
    lights = vertex_paint_lights(scene_faces, colors, strength)
    wall = face["right_wall"]
    uvs = np.zeros((len(scene_faces.positions), 2))
    uvs[scene_faces.corner_range(wall)] = [[0, 0], [1, 0], [1, 1], [0, 1]]
    c = (np.arange(32) + 0.5) / 32
    u, v = np.meshgrid(c, c)
    image = np.zeros((32, 32, 3))
    image[..., 1] = 3.0 * np.clip(1 - np.hypot(u - 0.5, v - 0.6) / 0.3, 0, 1)
    only_wall = _only(scene_faces, wall)
    lights += texture_paint_lights(only_wall, image, uvs, strength)
    lights += stencil_lights(scene_faces, [WINDOW - [0, 0, 0.5]], E * strength, tolerance=1.0)
    return lights


def _only(faces, f):
    """FaceGeometry of face index f alone (same loop arrays)."""
    return FaceGeometry(faces.positions, faces.loop_start[[f]], faces.loop_total[[f]],
                        faces.face_ids[[f]])


def consistent(sync, solver):
    ids = set(sync.light_ids.values())
    return ids <= {l["id"] for l in solver.lights()} and len(ids) == len(sync)


def test_sync_diff_cycle_and_fe_matches_naive():
    scene, faces, face = cornell()
    s = solved(scene, **SETTINGS)
    sync = LightSync()
    desired = cornell_paint(faces, face)
    n = len(desired)
    assert n == 1 + 2 + 1  # green-only texture: 1; red-blue floor: R and B; window: 1
    r = sync.sync(s, desired, "FE")
    print("first sync", r)
    assert r.counts == (n, 0, 0, 0) and not r.errors and consistent(sync, s)
    # Same paint again: nothing to do.
    r = sync.sync(s, cornell_paint(faces, face), "fe")
    assert r.counts == (0, 0, 0, n)
    # FE against a fresh naive solve with the same lights: test_dynamic's FE bound.
    naive = _hirad.Solver(scene, **SETTINGS)
    for light in desired:
        light.add_to(naive, "naive")
    err = face_error(s.face_radiosity(), naive.face_radiosity(), faces.area)
    print("FE sync vs naive", err)
    assert err < 0.05
    # Strength x2: only set_light_emission, and the emissions doubled.
    before = {l["id"]: l["emission"] for l in s.lights()}
    r = sync.sync(s, cornell_paint(faces, face, strength=2.0), "fe")
    assert r.counts == (0, 0, n, 0)
    for l in s.lights():
        np.testing.assert_allclose(l["emission"], 2 * before[l["id"]], rtol=1e-12)
    # Erase the floor paint: its two lights go, nothing else moves.
    r = sync.sync(s, cornell_paint(faces, face, strength=2.0, erase_floor=True), "fe")
    assert r.counts == (0, 2, 0, n - 2)
    assert all(l["face"] != face["floor"] for l in s.lights()) and consistent(sync, s)
    # Erase everything.
    r = sync.clear(s, "fe")
    assert r.counts == (0, n - 2, 0, 0) and s.lights() == [] and len(sync) == 0


def test_naive_sync_is_one_full_solve_of_the_final_lights():
    """Naive applies the changes by FE and re-solves once: the result is the naive solution
    of the final lights, the same as adding each of them by naive to a fresh solver."""
    scene, faces, face = cornell()
    desired = [l for l in cornell_paint(faces, face) if l.source != "vertex"]  # 2, to be quick
    assert len(desired) == 2
    ref = _hirad.Solver(scene, **SETTINGS)
    for light in desired:
        light.add_to(ref, "naive")
    s = _hirad.Solver(scene, **SETTINGS)  # never solved: the first call is naive
    r = LightSync().sync(s, desired, "naive")
    assert r.counts == (len(desired), 0, 0, 0)
    assert rel_max(s.face_radiosity(), ref.face_radiosity()) < 1e-12
    s2 = solved(scene, **SETTINGS)  # solved: every call FE, then solve()
    LightSync().sync(s2, desired, "naive")
    assert rel_max(s2.face_radiosity(), ref.face_radiosity()) < 1e-12


def test_errors_are_collected_and_the_mapping_stays_consistent():
    b = room()
    s = solved(b.scene)
    back = b.meshes["back"]
    good = DesiredLight(back[0], "polygon", [1.0, 1, 1],
                        polygon=[[0.1, 0.1, 0], [0.4, 0.1, 0], [0.3, 0.4, 0]])
    # On the plane of back[0] but beside it: the solver says it covers nothing.
    off = DesiredLight(back[0], "polygon", [1.0, 1, 1],
                       polygon=[[0.6, 0.6, 0], [0.9, 0.6, 0], [0.8, 0.9, 0]])
    bad_uvs = DesiredLight(back[1], "mask", [1.0, 1, 1], mask=np.ones((2, 2)),
                           uvs=np.zeros((3, 2)) + [[0, 0], [1, 0], [1, 1]])  # quad: 4 needed
    sync = LightSync()
    r = sync.sync(s, [off, good, bad_uvs], "fe")
    assert r.counts == (1, 0, 0, 0)
    assert [(e.face, e.kind, e.action) for e in r.errors] == \
        [(back[0], "polygon", "add"), (back[1], "mask", "add")]
    assert "covers nothing" in r.errors[0].message and "uvs" in r.errors[1].message
    assert consistent(sync, s) and len(s.lights()) == 1
    # The failed ones are retried (and fail again); the good one stays.
    r = sync.sync(s, [off, good, bad_uvs], "fe")
    assert r.counts == (0, 0, 0, 1) and len(r.errors) == 2
    # A solver that was never solved refuses AR / FE up front, changing nothing.
    fresh = _hirad.Solver(b.scene)
    with pytest.raises(RuntimeError, match="solved"):
        LightSync().sync(fresh, [good], "ar")
    assert fresh.lights() == []
    with pytest.raises(ValueError, match="method"):
        sync.sync(s, [good], "fast")


def test_lights_changed_behind_its_back_and_new_solver():
    b = room()
    s = solved(b.scene)
    back = b.meshes["back"]
    tri = np.array([[0.1, 0.1, 0], [0.4, 0.1, 0], [0.3, 0.4, 0]])
    a = DesiredLight(back[0], "polygon", [1.0, 1, 1], polygon=tri)
    sync = LightSync()
    sync.sync(s, [a], "fe")
    foreign = s.add_light(back[2], tri + [0.5, 0, 0], [2.0, 2, 2], method="fe")
    s.remove_light(sync.light_ids[sync.key(a)], method="fe")
    r = sync.sync(s, [a], "fe")
    assert r.counts == (1, 0, 0, 0)  # re-added
    assert foreign in [l["id"] for l in s.lights()] and len(s.lights()) == 2  # untouched
    s.set_light_emission(sync.light_ids[sync.key(a)], [3.0, 3, 3], method="fe")
    assert sync.sync(s, [a], "fe").counts == (0, 0, 1, 0)  # back to the desired emission
    # Another solver: the mapping starts afresh, the old ids mean nothing there.
    s2 = solved(b.scene)
    assert sync.sync(s2, [a], "fe").counts == (1, 0, 0, 0)
    assert len(s2.lights()) == 1


def test_keys_ignore_float_noise_and_duplicates_merge():
    b = room()
    s = solved(b.scene)
    back = b.meshes["back"]
    tri = np.array([[0.1, 0.1, 0], [0.4, 0.1, 0], [0.3, 0.4, 0]])
    a = DesiredLight(back[0], "polygon", [1.0, 1, 1], polygon=tri)
    noisy = DesiredLight(back[0], "polygon", [1.0, 1, 1], polygon=tri + 1e-10)
    moved = DesiredLight(back[0], "polygon", [1.0, 1, 1], polygon=tri + [1e-3, 0, 0])
    assert light_key(a) == light_key(noisy) != light_key(moved)
    sync = LightSync()
    r = sync.sync(s, [a, noisy], "fe")  # one key twice: one light of the summed emission
    assert r.counts == (1, 0, 0, 0)
    np.testing.assert_allclose(s.lights()[0]["emission"], [2.0, 2, 2])
    r = sync.sync(s, [moved], "fe")
    assert r.counts == (1, 1, 0, 0)
    # Vertex paint computed twice from equal arrays gives equal keys (no churn).
    faces = b.faces("back")
    colors = np.zeros((len(faces.positions), 3))
    colors[faces.corner_range(1)] = [[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]]
    k1 = [light_key(l) for l in vertex_paint_lights(faces, colors)]
    k2 = [light_key(l) for l in vertex_paint_lights(faces, colors.copy() + 1e-12)]
    assert k1 == k2 and len(k1) == 3


def test_sync_is_one_solver_update_however_many_lights():
    """All the changes of a sync reach the solver in one edit_lights call: the FE sweeps run
    once (an update's sweep count), not once per light, and the result equals adding the
    lights one by one by FE (FE changes no mesh, so the order does not matter)."""
    scene, faces, face = cornell()
    desired = cornell_paint(faces, face)
    assert len(desired) >= 4
    one = solved(scene, **SETTINGS)
    sweeps = one.stats()["sweeps"]
    desired[0].add_to(one, "fe")
    per_update = one.stats()["sweeps"] - sweeps
    for light in desired[1:]:
        light.add_to(one, "fe")
    s = solved(scene, **SETTINGS)
    sweeps = s.stats()["sweeps"]
    r = LightSync().sync(s, desired, "fe")
    assert r.counts == (len(desired), 0, 0, 0)
    assert s.stats()["sweeps"] - sweeps <= 2 * per_update
    assert rel_max(s.face_radiosity(), one.face_radiosity()) < 1e-3
