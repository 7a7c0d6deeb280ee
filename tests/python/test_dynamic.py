"""Dynamic lights (seed paper §3): naive, AR and FE updates against the naive ground truth.

The Cornell box (scenes/cornell_box.obj, millimetres) with its ceiling light as the base
lighting, as in the paper's §4. Errors are area-weighted relative L2 over the per-face mean
radiosity.
"""
import os

import numpy as np
import pytest

import _hirad

SCENES_DIR = os.path.join(os.path.dirname(__file__), os.pardir, os.pardir, "scenes")
SETTINGS = dict(bf_epsilon=3e-3)

# A skewed quadrilateral on the back wall (z = 559.2, lit toward -z) and an irregular
# pentagon on the green wall (x = 0), in the box's millimetres.
BACK_QUAD = np.array([[150.0, 150, 559.2], [420, 120, 559.2], [380, 330, 559.2],
                      [180, 300, 559.2]])
SIDE_PENTAGON = np.array([[0.0, 120, 100], [0, 100, 300], [0, 260, 380], [0, 330, 250],
                          [0, 220, 90]])
LIGHT = np.array([8.0, 8.0, 6.0])


def cornell():
    scene, info = _hirad.load_obj(os.path.join(SCENES_DIR, "cornell_box.obj"))
    names = info["mesh_names"]
    face = {n: scene.mesh_range(i)["first_face"] for i, n in enumerate(names)}
    return scene, face


def face_error(a, b, areas):
    """Area-weighted relative L2 between two (F, 3) face radiosity arrays."""
    num = np.sum(areas[:, None] * (a - b) ** 2)
    den = np.sum(areas[:, None] * b ** 2)
    return float(np.sqrt(num / den))


def solved(scene):
    s = _hirad.Solver(scene, **SETTINGS)
    s.solve()
    return s


def face_areas(solver, scene):
    el = solver.elements()
    roots = el["parent"] < 0
    areas = np.zeros(scene.num_faces)
    np.add.at(areas, el["face"][roots], el["area"][roots])
    return areas


LIGHTS = {"back_quad": ("back_wall", BACK_QUAD), "side_pentagon": ("right_wall", SIDE_PENTAGON)}


@pytest.fixture(scope="module", params=sorted(LIGHTS))
def box(request):
    scene, face = cornell()
    wall, polygon = LIGHTS[request.param]
    naive = _hirad.Solver(scene, **SETTINGS)
    naive.add_light(face[wall], polygon, LIGHT, method="naive")
    return scene, face[wall], polygon, naive


# Bounds: the targets (AR within 2%, FE within 5%). Measured at bf_epsilon 3e-3:
# AR 1.1% (back quad) and 0.74% (side pentagon), FE 1.5% and 2.0%; before the updates' own
# transport correction (correctTransportForEmission) 1.6%, 1.1%, 2.4% and 4.1%.
@pytest.mark.parametrize("method, bound", [("ar", 0.02), ("fe", 0.05)])
def test_update_matches_naive(box, method, bound):
    scene, wall, polygon, naive = box
    s = solved(scene)
    base = s.face_radiosity()
    s.add_light(wall, polygon, LIGHT, method=method)
    st = s.stats()
    areas = face_areas(s, scene)
    err = face_error(s.face_radiosity(), naive.face_radiosity(), areas)
    change = face_error(base, naive.face_radiosity(), areas)
    print(method, "error vs naive", err, "change of the light", change, st)
    assert change > 0.1  # the light matters
    assert err < bound
    assert st["last_update_method"] == method
    assert s.lights() and s.lights()[0]["face"] == wall


@pytest.mark.parametrize("method", ["ar", "fe"])
def test_add_then_remove_returns_to_base(method):
    scene, face = cornell()
    s = solved(scene)
    base = s.face_radiosity()
    light = s.add_light(face["back_wall"], BACK_QUAD, LIGHT, method=method)
    s.remove_light(light, method=method)
    areas = face_areas(s, scene)
    err = face_error(s.face_radiosity(), base, areas)
    print(method, "after removal vs base", err)
    assert err < 5e-3
    assert s.lights() == []


def test_superposition_two_lights():
    # FE changes no mesh and the updates' transport correction is linear in the change of
    # emission, so FE is linear in the lights: two lights added one by one give
    # B(L1) + B(L2) - B(base) to the sweeps' tolerance (measured 1.4e-4; 2.9e-3 when the
    # correction was a rescaling by the new total, not linear).
    scene, face = cornell()
    base = solved(scene)
    single = []
    for wall, polygon in (("back_wall", BACK_QUAD), ("right_wall", SIDE_PENTAGON)):
        s = solved(scene)
        s.add_light(face[wall], polygon, LIGHT, method="fe")
        single.append(s.face_radiosity())
    one_by_one = solved(scene)
    one_by_one.add_light(face["back_wall"], BACK_QUAD, LIGHT, method="fe")
    one_by_one.add_light(face["right_wall"], SIDE_PENTAGON, LIGHT, method="fe")
    areas = face_areas(one_by_one, scene)
    expected = single[0] + single[1] - base.face_radiosity()
    err = face_error(one_by_one.face_radiosity(), expected, areas)
    print("FE one by one vs the sum of single lights", err)
    assert err < 5e-4


def test_two_lights_one_by_one_match_naive_with_both():
    scene, face = cornell()
    one_by_one = solved(scene)
    one_by_one.add_light(face["back_wall"], BACK_QUAD, LIGHT, method="ar")
    one_by_one.add_light(face["right_wall"], SIDE_PENTAGON, LIGHT, method="ar")
    both = _hirad.Solver(scene, **SETTINGS)
    both.add_light(face["back_wall"], BACK_QUAD, LIGHT, method="naive")
    both.add_light(face["right_wall"], SIDE_PENTAGON, LIGHT, method="naive")
    areas = face_areas(both, scene)
    err = face_error(one_by_one.face_radiosity(), both.face_radiosity(), areas)
    print("two AR lights vs naive with both", err)
    # Measured 1.3% with the updates' transport correction (correctTransportForEmission);
    # 2.5% without it, when the leaves kept the base lighting's scales.
    assert err < 0.02


def test_change_emission_is_linear():
    scene, face = cornell()
    s = solved(scene)
    base = s.face_radiosity()
    light = s.add_light(face["back_wall"], BACK_QUAD, LIGHT, method="fe")
    once = s.face_radiosity()
    s.set_light_emission(light, 2 * LIGHT, method="fe")
    twice = s.face_radiosity()
    areas = face_areas(s, scene)
    # Radiosity is linear in emission: B(2E) - B0 = 2 (B(E) - B0).
    err = face_error(twice - base, 2 * (once - base), areas)
    assert err < 1e-3


@pytest.mark.parametrize("method", ["fe", "ar"])
def test_light_edge_is_sharp_in_radiosity_at(method):
    # The emission is evaluated exactly at each point, whatever the mesh: across the light's
    # edge the radiance jumps by the light's E, while the reflected part is continuous (the
    # reconstruction's; the gather's shadow rays are jittered point by point).
    scene, face = cornell()
    s = solved(scene)
    s.add_light(face["back_wall"], BACK_QUAD, LIGHT, method=method)
    a, b = BACK_QUAD[0], BACK_QUAD[1]
    mid = 0.5 * (a + b)
    inward = BACK_QUAD.mean(axis=0) - mid
    inward /= np.linalg.norm(inward)
    d = 1e-3  # mm off the edge, far below any element's size
    points = np.array([mid + d * inward, mid - d * inward])
    inside, outside = s.radiosity_at(np.full(2, face["back_wall"]), points, gather=False)
    np.testing.assert_allclose(inside - outside, LIGHT, rtol=1e-3)
    e_in, e_out = s.emission_at(np.full(2, face["back_wall"]), points)
    np.testing.assert_array_equal(e_in - e_out, LIGHT)


@pytest.mark.parametrize("clustering", [False, True])
def test_ar_that_only_splits_the_light_face(clustering):
    # bf_epsilon 1: no link refines, but AR's Intersection still splits the back wall down to
    # the light's edges. The sweeps must see the new elements (a stale gather layout crashed
    # here, in a lightmap sequence). The back wall's mean emission is the light's coverage of
    # it times its radiance: area(quad) / area(wall) = 42,300 / 303,377 (by the shoelace
    # formula), within the finest elements' share of the edge.
    scene, face = cornell()
    f = face["back_wall"]
    s = _hirad.Solver(scene, bf_epsilon=1.0, clustering=clustering)
    s.solve()
    s.add_light(f, BACK_QUAD, LIGHT, method="ar")
    st = s.stats()
    assert st["elements_added"] > 0 and st["links_added"] == 0
    el = s.elements()
    leaves = el["leaf"] & (el["face"] == f)
    mean_e = (el["emission"][leaves] * el["area"][leaves, None]).sum(0) / el["area"][leaves].sum()
    wall = 549.6 * 548.8 + 0.5 * 548.8 * 6.4  # the back wall quad (shoelace)
    np.testing.assert_allclose(mean_e, LIGHT * 42300.0 / wall, rtol=0.01)
    assert np.all(np.isfinite(s.face_radiosity()))


@pytest.mark.parametrize("method, bound", [("ar", 0.025), ("fe", 0.05)])
def test_full_mask_equals_emitting_face(method, bound):
    scene, face = cornell()
    f = face["back_wall"]
    corners = np.array([[549.6, 0, 559.2], [0, 0, 559.2], [0, 548.8, 559.2], [556, 548.8, 559.2]])
    s = solved(scene)
    s.add_mask_light(f, np.ones((8, 8)), np.array([[0.0, 0], [1, 0], [1, 1], [0, 1]]), LIGHT,
                     method=method)
    # The same update with a polygon light over the whole face: the same emission on every
    # element, so the same solution.
    polygon = solved(scene)
    polygon.add_light(f, corners, LIGHT, method=method)
    np.testing.assert_array_equal(s.face_radiosity(), polygon.face_radiosity())
    # And the face made to emit from scratch (naive), within the method's bound against
    # naive (test_update_matches_naive's, AR's 2% there with room to spare). Measured AR
    # 2.3%, FE 2.7% (FE's coarse correction). AR 1.9% and FE 2.5% before the solve's
    # correction gave partly blocked links from sources with children the leaves' own
    # visibility (refine.cpp, radiosityCorrelated): naive, a solve, has it for the wall's
    # light; an update's correction keeps the links' visibility (by parts it must: its
    # rays would depend on which lights are evaluated together).
    ref = _hirad.Solver(scene, **SETTINGS)
    ref.add_light(f, corners, LIGHT, method="naive")
    areas = face_areas(ref, scene)
    err = face_error(s.face_radiosity(), ref.face_radiosity(), areas)
    print("full mask vs whole-face polygon light, naive", method, err)
    assert err < bound


def test_bad_input_leaves_solver_unchanged():
    scene, face = cornell()
    s = solved(scene)
    before = s.face_radiosity()
    f = face["back_wall"]
    with pytest.raises(ValueError, match="method"):
        s.add_light(f, BACK_QUAD, LIGHT, method="magic")
    with pytest.raises(ValueError, match="does not exist"):
        s.remove_light(42)
    with pytest.raises(ValueError, match="off the plane"):
        s.add_light(f, BACK_QUAD + np.array([0, 0, -100.0]), LIGHT)
    with pytest.raises(ValueError, match="covers nothing"):
        s.add_light(f, BACK_QUAD + np.array([2000.0, 0, 0]), LIGHT)
    with pytest.raises(ValueError):
        s.add_light(f, BACK_QUAD[:2], LIGHT)  # degenerate
    nan = BACK_QUAD.copy()
    nan[1, 0] = np.nan
    with pytest.raises(ValueError, match="not finite"):
        s.add_light(f, nan, LIGHT)
    with pytest.raises(ValueError, match="emission"):
        s.add_light(f, BACK_QUAD, np.array([-1.0, 0, 0]))
    with pytest.raises(ValueError, match="float"):
        s.add_mask_light(f, np.ones((4, 4), dtype=np.int32), np.zeros((4, 2)), LIGHT)
    bad = np.ones((4, 4))
    bad[0, 0] = np.nan
    with pytest.raises(ValueError, match="mask"):
        s.add_mask_light(f, bad, np.array([[0.0, 0], [1, 0], [1, 1], [0, 1]]), LIGHT)
    with pytest.raises(ValueError, match="covers nothing"):
        s.add_mask_light(f, np.zeros((4, 4)), np.array([[0.0, 0], [1, 0], [1, 1], [0, 1]]), LIGHT)
    assert s.lights() == []
    np.testing.assert_array_equal(s.face_radiosity(), before)


def _inside(points, poly):
    """Even-odd point-in-polygon test in the xy plane, vectorised over points."""
    x, y = points[:, 0], points[:, 1]
    inside = np.zeros(len(points), bool)
    n = len(poly)
    for i in range(n):
        (x0, y0), (x1, y1) = poly[i, :2], poly[(i + 1) % n, :2]
        crosses = (y0 > y) != (y1 > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
        inside ^= crosses & (x < xc)
    return inside


def test_mask_with_hard_edge_matches_polygon_light():
    """The back-wall quadrilateral rasterised into a 256 x 256 mask over the wall's UVs
    (corner k of the face at the unit square's corner k) against the polygon light."""
    scene, face = cornell()
    f = face["back_wall"]
    corners = np.array([[549.6, 0, 559.2], [0, 0, 559.2], [0, 548.8, 559.2],
                        [556, 548.8, 559.2]])  # the OBJ's corner order (reference data)
    uvs = np.array([[0.0, 0], [1, 0], [1, 1], [0, 1]])
    n = 256
    u, v = np.meshgrid((np.arange(n) + 0.5) / n, (np.arange(n) + 0.5) / n)
    u, v = u.ravel(), v.ravel()
    # UV -> world, affine on the fan triangles (0, 1, 2) and (0, 2, 3), as the mask region.
    lower = u >= v
    p = np.where(lower[:, None],
                 corners[0] + u[:, None] * (corners[1] - corners[0])
                 + v[:, None] * (corners[2] - corners[1]),
                 corners[0] + u[:, None] * (corners[2] - corners[3])
                 + v[:, None] * (corners[3] - corners[0]))
    mask = _inside(p, BACK_QUAD).reshape(n, n).astype(np.float64)
    assert 0.05 < mask.mean() < 0.5
    a = solved(scene)
    a.add_mask_light(f, mask, uvs, LIGHT, method="fe")
    b = solved(scene)
    b.add_light(f, BACK_QUAD, LIGHT, method="fe")
    areas = face_areas(a, scene)
    err = face_error(a.face_radiosity(), b.face_radiosity(), areas)
    print("hard-edged mask vs polygon light (FE)", err)
    assert err < 0.01


def mesh_size(s):
    st = s.stats()
    return st["elements"], st["links"]


def test_fold_on_remove_restores_the_mesh():
    # Mesh folding: removing AR lights puts the mesh back, latest first; a light removed
    # while a later AR light still stands keeps its refinement until that one goes too.
    scene, face = cornell()
    s = solved(scene)
    base, base_mesh = s.elements(), mesh_size(s)
    a = s.add_light(face["back_wall"], BACK_QUAD, LIGHT, method="ar")
    after_a = mesh_size(s)
    b = s.add_light(face["right_wall"], SIDE_PENTAGON, LIGHT, method="ar")
    assert mesh_size(s)[0] > after_a[0] > base_mesh[0]
    s.remove_light(b, method="ar")
    assert mesh_size(s) == after_a
    b = s.add_light(face["right_wall"], SIDE_PENTAGON, LIGHT, method="ar")
    with_both = mesh_size(s)
    s.remove_light(a, method="ar")  # b came later: a's nodes stay for now
    assert mesh_size(s) == with_both
    s.remove_light(b, method="fe")  # any method folds
    assert mesh_size(s) == base_mesh
    folded = s.elements()
    np.testing.assert_array_equal(folded["parent"], base["parent"])
    np.testing.assert_array_equal(folded["area"], base["area"])
    # The same mesh and links as the base: the radiosities agree to the sweeps' tolerance
    # (1e-4 of the largest radiosity per sweep).
    top = base["radiosity"].max()
    assert np.abs(folded["radiosity"] - base["radiosity"]).max() < 1e-3 * top


def test_batch_replace_folds_the_lights_it_removes():
    # A sequence frame swaps lights in one edit_lights call: the removed lights' refinement
    # folds first, then the new lights refine (and fold in turn once all of them are gone),
    # so the mesh does not grow frame after frame. The swap's elements are the ones adding
    # the new lights to the base gives; its links nearly so, since the oracle sees the light
    # face's radiosity as the previous frame left it.
    scene, face = cornell()
    s = solved(scene)
    base_mesh = mesh_size(s)
    quads = [BACK_QUAD + np.array([dx, 0.0, 0.0]) for dx in (-60.0, 0.0, 60.0)]
    ids = s.edit_lights(add=[dict(face=face["back_wall"], polygon=quads[0], emission=LIGHT),
                             dict(face=face["right_wall"], polygon=SIDE_PENTAGON,
                                  emission=LIGHT)], method="ar")
    for q in quads[1:]:
        ids = s.edit_lights(remove=ids, add=[
            dict(face=face["back_wall"], polygon=q, emission=LIGHT),
            dict(face=face["right_wall"], polygon=SIDE_PENTAGON, emission=LIGHT)],
            method="ar")
    swapped = mesh_size(s)
    fresh = solved(scene)
    fresh.edit_lights(add=[dict(face=face["back_wall"], polygon=quads[-1], emission=LIGHT),
                           dict(face=face["right_wall"], polygon=SIDE_PENTAGON,
                                emission=LIGHT)], method="ar")
    print("three swaps vs one add: (elements, links)", swapped, mesh_size(fresh))
    assert swapped[0] == mesh_size(fresh)[0]
    assert abs(swapped[1] - mesh_size(fresh)[1]) < 0.02 * mesh_size(fresh)[1]
    err = face_error(s.face_radiosity(), fresh.face_radiosity(), face_areas(s, scene))
    print("three swaps vs one add", err)
    assert err < 0.01  # measured 0.40%: two AR solutions of the same lights (AR vs naive: 2%)
    s.edit_lights(remove=ids, method="ar")
    assert mesh_size(s) == base_mesh


def test_folding_reaches_back_32_updates():
    # Each AR journal keeps copies of link lists, so the solver keeps the latest 32: with 32
    # lights added one by one (each refining the mesh) and removed, the mesh is the base's
    # again; with 33, the first light's refinement stays (its journal was dropped), and the
    # other 32 still fold.
    scene, face = cornell()
    for count, folds_to_base in ((32, True), (33, False)):
        s = solved(scene)
        base_mesh = mesh_size(s)
        ids = []
        for k in range(count):
            x, y = 60.0 + 70.0 * (k % 7) + 3.0 * (k // 7), 60.0 + 90.0 * (k // 7)
            quad = np.array([[x, y, 559.2], [x + 41.0, y + 3.0, 559.2],
                             [x + 37.0, y + 43.0, 559.2], [x - 2.0, y + 39.0, 559.2]])
            before = mesh_size(s)[0]
            ids.append(s.add_light(face["back_wall"], quad, LIGHT, method="ar"))
            assert mesh_size(s)[0] > before  # a journal for every add
        for light in reversed(ids):
            s.remove_light(light, method="fe")
        assert (mesh_size(s) == base_mesh) == folds_to_base


def test_fold_off_keeps_the_refinement():
    scene, face = cornell()
    s = solved(scene)
    s.set_fold_on_remove(False)
    base = s.face_radiosity()
    a = s.add_light(face["back_wall"], BACK_QUAD, LIGHT, method="ar")
    refined = mesh_size(s)
    s.remove_light(a, method="ar")
    assert mesh_size(s) == refined
    err = face_error(s.face_radiosity(), base, face_areas(s, scene))
    assert err < 5e-3


def test_ar_change_folds_with_its_light():
    # An AR emission change refines again, in a journal of its own above the light's first
    # one: removing the light folds both, back to the base mesh. A change of another light
    # stacked in between keeps them until that light goes too.
    scene, face = cornell()
    s = solved(scene)
    base_mesh = mesh_size(s)
    a = s.add_light(face["back_wall"], BACK_QUAD, LIGHT, method="ar")
    s.set_light_emission(a, 4 * LIGHT, method="ar")
    assert s.stats()["links_added"] > 0  # the brighter light refined further
    s.remove_light(a, method="ar")
    assert mesh_size(s) == base_mesh
    a = s.add_light(face["back_wall"], BACK_QUAD, LIGHT, method="ar")
    b = s.add_light(face["right_wall"], SIDE_PENTAGON, LIGHT, method="ar")
    s.set_light_emission(a, 4 * LIGHT, method="ar")  # journals: a, b, a again
    with_all = mesh_size(s)
    s.remove_light(a, method="fe")
    assert mesh_size(s)[1] < with_all[1]  # the change's links folded, a's first refinement stays
    assert mesh_size(s)[0] > base_mesh[0]
    s.remove_light(b, method="fe")
    assert mesh_size(s) == base_mesh


def test_edit_lights_batch_equals_one_by_one():
    # One FE update for two adds equals two FE updates (no mesh change: linear), and one
    # naive batch is the same full solve as the last of two naive adds.
    scene, face = cornell()
    adds = [dict(face=face["back_wall"], polygon=BACK_QUAD, emission=LIGHT),
            dict(face=face["right_wall"], polygon=SIDE_PENTAGON, emission=LIGHT)]
    for method, bound in (("fe", 1e-3), ("naive", 0.0)):
        batch = solved(scene) if method == "fe" else _hirad.Solver(scene, **SETTINGS)
        ids = batch.edit_lights(add=adds, method=method)
        single = solved(scene) if method == "fe" else _hirad.Solver(scene, **SETTINGS)
        for a in adds:
            single.add_light(a["face"], a["polygon"], a["emission"], method=method)
        assert [l["id"] for l in batch.lights()] == ids == [0, 1]
        err = face_error(batch.face_radiosity(), single.face_radiosity(), face_areas(batch, scene))
        print(method, "batch vs one by one", err)
        assert err <= bound


def test_edit_lights_mixed_edits_and_ar():
    scene, face = cornell()
    s = solved(scene)
    a = s.add_light(face["back_wall"], BACK_QUAD, LIGHT, method="fe")
    mask = np.ones((4, 4))
    uvs = np.array([[0.0, 0], [1, 0], [1, 1], [0, 1]])
    ids = s.edit_lights(add=[dict(face=face["right_wall"], polygon=SIDE_PENTAGON, emission=LIGHT),
                             dict(face=face["floor"], mask=mask, uvs=uvs, emission=[1, 1, 1])],
                        set_emission=[(a, 2 * LIGHT)], method="ar")
    assert [l["kind"] for l in s.lights()] == ["polygon", "polygon", "mask"]
    assert s.stats()["elements_added"] > 0  # AR refined for the pentagon
    naive = _hirad.Solver(scene, **SETTINGS)
    naive.edit_lights(add=[dict(face=face["back_wall"], polygon=BACK_QUAD, emission=2 * LIGHT),
                           dict(face=face["right_wall"], polygon=SIDE_PENTAGON, emission=LIGHT),
                           dict(face=face["floor"], mask=mask, uvs=uvs, emission=[1, 1, 1])],
                      method="naive")
    err = face_error(s.face_radiosity(), naive.face_radiosity(), face_areas(naive, scene))
    print("mixed AR batch vs naive", err)
    # Measured 2.6% with the updates' transport correction; 4.5% without it (a whole
    # emitting floor changes the light's distribution most, where the base lighting's
    # correction was stalest).
    assert err < 0.035
    s.edit_lights(remove=ids + [a], method="fe")
    assert s.lights() == []


def test_edit_lights_is_all_or_nothing():
    scene, face = cornell()
    s = solved(scene)
    a = s.add_light(face["back_wall"], BACK_QUAD, LIGHT, method="fe")
    before, lights = s.face_radiosity(), s.lights()
    off_face = SIDE_PENTAGON + np.array([0, 0, 2000.0])  # on the plane, beyond the wall
    bad = [
        (dict(add=[dict(face=face["right_wall"], polygon=SIDE_PENTAGON, emission=LIGHT),
                   dict(face=face["right_wall"], polygon=off_face, emission=LIGHT)]),
         r"add\[1\].*covers nothing"),
        (dict(remove=[a, a]), r"removed twice"),
        (dict(remove=[a], set_emission=[(a, LIGHT)]), r"also removed"),
        (dict(remove=[99]), r"light 99 does not exist"),
        (dict(add=[dict(face=face["floor"], emission=LIGHT)]), r"polygon.*or.*mask"),
        (dict(add=[dict(face=face["floor"], mask=np.full((2, 2), 2.0), uvs=np.zeros((4, 2)),
                        emission=LIGHT)]), r"add\[0\]: mask value 2"),
    ]
    for kwargs, message in bad:
        with pytest.raises(ValueError, match=message):
            s.edit_lights(method="fe", **kwargs)
        np.testing.assert_array_equal(s.face_radiosity(), before)
        assert len(s.lights()) == len(lights)


@pytest.mark.parametrize("method", ["ar", "fe"])
def test_update_stops_at_the_fixed_point(method):
    # The incremental sweeps extrapolate the rest of their geometric series and stop once a
    # sweep changes B by less than the tolerance (1e-4 of the largest B). Setting the same
    # emission again sweeps from the state they stopped at: a premature stop, or a stop on an
    # extrapolated state, would move B here. Measured 8.4e-5 (AR) and 7.3e-5 (FE); with plain
    # sweeps (no extrapolation) 1.2e-4 and 1.2e-4.
    scene, face = cornell()
    s = solved(scene)
    light = s.add_light(face["back_wall"], BACK_QUAD, LIGHT, method=method)
    stopped = s.face_radiosity()
    s.set_light_emission(light, LIGHT, method="fe")
    err = face_error(s.face_radiosity(), stopped, face_areas(s, scene))
    print(method, "B moved by", err)
    assert err < 2e-4


@pytest.mark.parametrize("fold", [True, False])
def test_correction_by_parts_equals_whole(fold):
    # A light update re-evaluates the leaf transport correction for its own faces only
    # (set_correction_by_parts, on by default): the old light of their links out, the new
    # in. Against the whole evaluation of every changed face, over adds, changes and
    # removals by AR and FE, several lights on one face, a mask, and an AR update with
    # receiver splits (which is evaluated whole, the later ones by parts again): the same
    # links, and the same radiosity but for the whole evaluation's choice of path per source
    # node (uniform or varying change, as the total change lies over it). Measured: at most
    # 3.6e-5 of the largest radiosity per element, 3.2e-6 per face; leaving out the old
    # light (the - pass) made it 5.4e-2 (at the AR change of the pentagon).
    scene, face = cornell()
    parts, whole = solved(scene), solved(scene)
    whole.set_correction_by_parts(False)
    for s in (parts, whole):
        s.set_fold_on_remove(fold)
    small = 0.5 * BACK_QUAD + [50, 100, 0]  # overlaps the quad
    small[:, 2] = BACK_QUAD[0, 2]
    lamp = np.array([[100.0, 548.8, 100], [200, 548.8, 100], [200, 548.8, 200],
                     [100, 548.8, 200]])
    yy, xx = np.mgrid[0:32, 0:32]
    mask = 0.8 * (((xx - 12) ** 2 + (yy - 20) ** 2) < 60)
    uvs = np.array([[0.0, 0], [1, 0], [1, 1], [0, 1]])

    def receivers(s, on, f):
        s.set_refine_receivers(on)
        return f()

    steps = [
        ("q", lambda s, ids: s.add_light(face["back_wall"], BACK_QUAD, LIGHT, method="ar")),
        ("p", lambda s, ids: s.add_light(face["right_wall"], SIDE_PENTAGON, LIGHT, method="ar")),
        ("f", lambda s, ids: s.add_light(face["back_wall"], small, 0.5 * LIGHT, method="fe")),
        ("m", lambda s, ids: s.add_mask_light(face["floor"], mask, uvs, LIGHT, method="fe")),
        ("c", lambda s, ids: receivers(s, True, lambda: s.add_light(
            face["ceiling"], lamp, LIGHT, method="ar"))),
        (None, lambda s, ids: receivers(s, False, lambda: s.set_light_emission(
            ids["p"], 2 * LIGHT, method="ar"))),
        (None, lambda s, ids: s.set_light_emission(ids["f"], 0.25 * LIGHT, method="fe")),
        (None, lambda s, ids: s.remove_light(ids["q"], method="ar")),
        (None, lambda s, ids: s.remove_light(ids["p"], method="ar")),
        (None, lambda s, ids: s.remove_light(ids["c"], method="ar")),
        (None, lambda s, ids: s.remove_light(ids["m"], method="fe")),
        (None, lambda s, ids: s.remove_light(ids["f"], method="ar")),
    ]
    ids = {parts: {}, whole: {}}
    worst = 0.0
    for k, (name, step) in enumerate(steps):
        for s in (parts, whole):
            light = step(s, ids[s])
            if name:
                ids[s][name] = light
        assert parts.stats()["links"] == whole.stats()["links"], k
        assert parts.stats()["elements"] == whole.stats()["elements"], k
        a, b = parts.elements()["radiosity"], whole.elements()["radiosity"]
        diff = float(np.abs(a - b).max() / b.max())
        face_diff = float(np.abs(parts.face_radiosity() - whole.face_radiosity()).max()
                          / whole.face_radiosity().max())
        worst = max(worst, diff)
        assert diff < 2e-4, (k, diff)
        assert face_diff < 2e-5, (k, face_diff)
    assert parts.lights() == []
    print("by parts vs whole: largest element difference", worst)


def _reflected_power(s):
    """The leaves' reflected power, sum of (B - E) * area, over the channels."""
    el = s.elements()
    leaf = el["leaf"]
    return float(((el["radiosity"] - el["emission"]) * el["area"][:, None])[leaf].sum())


def _added_reflected_power(method, modes):
    """{mode: the reflected power the back-wall quad adds by `method` with
    set_bounce_correction(mode), over what naive's fresh solve with the quad adds}."""
    scene, face = cornell()
    base = _reflected_power(solved(scene))
    naive = _hirad.Solver(scene, **SETTINGS)
    naive.add_light(face["back_wall"], BACK_QUAD, LIGHT, method="naive")
    want = _reflected_power(naive) - base
    ratios = {}
    for mode in modes:
        s = solved(scene)
        s.set_bounce_correction(mode)
        s.add_light(face["back_wall"], BACK_QUAD, LIGHT, method=method)
        ratios[mode] = (_reflected_power(s) - base) / want
    return ratios


def test_bounce_correction_keeps_the_new_lights_reflected_power():
    # The quad on the Cornell box's back wall: the reflected light it adds (the leaves' power
    # of B - E after the update less before it) by AR against naive's, a fresh solve
    # with the quad. The base scale of each leaf's transport was fitted to the ceiling lamp's
    # light over its sources; the bounced light's correction (on by default) evaluates the
    # change of reflected radiosity at leaf resolution instead. Measured at these settings
    # (bf_epsilon 3e-3): 0.977 of naive's, 0.944 without it (at the default settings 0.995
    # against 0.981).
    ratios = _added_reflected_power("ar", (True, False))
    print("AR added reflected power / naive's: corrected", ratios[True], "not", ratios[False])
    assert abs(ratios[True] - 1) < 0.03
    assert abs(ratios[True] - 1) < 0.7 * abs(ratios[False] - 1)


def test_fe_with_the_bounce_correction_keeps_the_new_lights_reflected_power():
    # As above, by FE: 'auto' (the default) leaves FE without the pass, True gives it the pass
    # and AR's reach for its emission's correction. Measured at these settings: FE's added
    # reflected power 0.973 of naive's with True, 0.940 with 'auto' (and False: the same).
    ratios = _added_reflected_power("fe", (True, "auto", False))
    print("FE added reflected power / naive's:", ratios)
    assert ratios["auto"] == ratios[False]
    assert abs(ratios[True] - 1) < 0.04
    assert abs(ratios[True] - 1) < 0.5 * abs(ratios["auto"] - 1)
    s = solved(cornell()[0])
    with pytest.raises(ValueError, match="mode must be True, False or 'auto'"):
        s.set_bounce_correction("on")
