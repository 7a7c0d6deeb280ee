"""hirad.update_lights: painted lights (vertex paint) on the solver by AR, FE and NAIVE.

Every test builds a closed room (scenes.box_room, 2 x 3 x 4 m, walls cut into 2 x 2 quads)
lit by an emitting ceiling, paints its x- wall (x = 0) programmatically and compares the
solver's per-face radiosity with a reference: the naive solution (the ground truth of the
seed paper §3), the base solution, or a face emitting through its material.
"""

import bpy
import numpy as np
import pytest
import scenes
from conftest import enable_addon
from hirad.blender import bake, ops_lights
from hirad.blender.session import SESSION
from hirad.core import scene_data

FAST = dict(quality="CUSTOM", bf_epsilon=3e-3, visibility_rays=8)
GRADIENT = np.array([4.0, 3.0, 2.0])  # radiance per unit of the gradient's ramp
FULL = np.array([2.0, 2.0, 2.0])


def set_settings(**values):
    for name, value in values.items():
        setattr(bpy.context.scene.hirad, name, value)


def lit_room(ceiling=1.0, subdivide=1):
    """The room: emitting ceiling (Emission shader, radiance `ceiling`), grey and tinted
    diffuse walls; the x- wall (x = 0) is the painted one."""
    materials = {"floor": scenes.diffuse_material("Floor", (0.6, 0.6, 0.6)),
                 "ceiling": scenes.emission_material("Lamp", (1.0, 1.0, 1.0), ceiling),
                 "x-": scenes.diffuse_material("Wall", (0.7, 0.7, 0.7)),
                 "x+": scenes.diffuse_material("Tint", (0.5, 0.6, 0.7))}
    return scenes.box_room(materials=materials, subdivide=subdivide)


def wall_polygons(room):
    """The x- wall's polygons, ordered by their centre (y, z)."""
    polys = scenes.polygons_where(room, 0, 0.0)
    centers = np.array([room.data.polygons[int(p)].center[:] for p in polys])
    return polys[np.lexsort((centers[:, 2], centers[:, 1]))]


def paint_gradient_and_full(room, scale=1.0):
    """A gradient on the wall's first quad (GRADIENT x y / 1.5 at each corner: 0 at y = 0,
    full at y = 1.5) and uniform FULL paint on its last quad; returns those polygons."""
    scenes.add_paint(room)
    polys = wall_polygons(room)
    ramp, full = int(polys[0]), int(polys[-1])
    y = scenes.loop_positions(room)[list(room.data.polygons[ramp].loop_indices), 1]
    scenes.paint_polygon(room, ramp, scale * GRADIENT[None, :] * (y[:, None] / 1.5))
    scenes.paint_polygon(room, full, scale * FULL)
    return ramp, full


def solve(method="AR", paint_on_solve=True):
    set_settings(**FAST, update_method=method, paint_on_solve=paint_on_solve)
    assert bpy.ops.hirad.solve() == {"FINISHED"}
    return SESSION.result


def face_areas(result):
    e = result.exported
    return scene_data.face_areas(e.vertices, e.face_sizes, e.face_indices)


def face_error(a, b, areas):
    """Area-weighted relative L2 between two (F, 3) per-face radiosity arrays (as in
    tests/python/test_dynamic.py)."""
    return float(np.sqrt(np.sum(areas[:, None] * (a - b) ** 2)
                         / np.sum(areas[:, None] * b ** 2)))


def update(method):
    assert bpy.ops.hirad.update_lights(method=method) == {"FINISHED"}
    return ops_lights.LAST_UPDATE["outcome"]


def naive_reference():
    """Per-face radiosity of the current paint by a naive solve (the ground truth)."""
    result = solve("NAIVE", paint_on_solve=True)
    return result.solver.face_radiosity().copy(), face_areas(result)


def test_solve_reports_the_painted_lights_it_applied(capfd):
    # hirad.solve puts the painted lights on the new solver (paint_on_solve) and says so:
    # the report names the method and the count, the same numbers as the solver's lights.
    room = lit_room()
    paint_gradient_and_full(room)
    capfd.readouterr()
    result = solve("FE", paint_on_solve=True)
    out = capfd.readouterr().out
    assert len(result.solver.lights()) == 2
    assert "Info: HiRad FE: 2 added, 0 removed, 0 changed" in out  # a report, not a print


# Bounds: the targets (AR within 2% of naive, FE within 5%, as in
# tests/python/test_dynamic.py). Measured here (bf_epsilon 3e-3, 8 rays): AR 0.52%, FE 0.55%.
@pytest.mark.parametrize("method, bound", [("AR", 0.02), ("FE", 0.05)])
def test_ar_and_fe_match_naive(method, bound):
    room = lit_room()
    paint_gradient_and_full(room)
    naive, areas = naive_reference()
    base = solve(method, paint_on_solve=False).solver.face_radiosity().copy()
    outcome = update(method)
    assert outcome.sync.counts[:3] == (2, 0, 0)  # one light per painted quad
    got = SESSION.result.solver.face_radiosity()
    error, change = face_error(got, naive, areas), face_error(base, naive, areas)
    print(f"{method}: error vs naive {error:.4f}, change of the paint {change:.4f}")
    assert change > 0.1  # the paint matters
    assert error < bound


def test_second_update_without_changes_changes_nothing():
    room = lit_room()
    paint_gradient_and_full(room)
    solve("AR")  # the after-solve sync adds the two lights
    assert ops_lights.LAST_SOLVE_SYNC["outcome"].sync.counts[:3] == (2, 0, 0)
    before = SESSION.result.solver.face_radiosity().copy()
    lights = SESSION.result.solver.lights()
    for method in ("AR", "FE", "NAIVE"):
        outcome = update(method)
        assert outcome.sync.counts == (0, 0, 0, 2)
        np.testing.assert_array_equal(SESSION.result.solver.face_radiosity(), before)
    assert [l["id"] for l in SESSION.result.solver.lights()] == [l["id"] for l in lights]


# Bound: removing restores the base within the solver's convergence (tolerance 1e-4 relative
# to the largest radiosity, which is the painted 4.0 here against walls of about 0.1-0.3) and,
# for AR, mesh folding (README: 3.6e-4 against the base in bench_dynamic). Measured: worst
# face 9.0e-5 (AR), 1.0e-4 (FE); the bound is the 0.5%.
@pytest.mark.parametrize("method", ["AR", "FE"])
def test_erasing_the_paint_returns_to_the_base(method):
    room = lit_room()
    base_result = solve(method, paint_on_solve=False)
    base = base_result.solver.face_radiosity().copy()
    ramp, full = paint_gradient_and_full(room)
    assert update(method).sync.counts[:3] == (2, 0, 0)
    scenes.paint_polygon(room, ramp, (0.0, 0.0, 0.0))
    scenes.paint_polygon(room, full, (0.0, 0.0, 0.0))
    assert update(method).sync.counts[:3] == (0, 2, 0)
    assert SESSION.result.solver.lights() == []
    got = SESSION.result.solver.face_radiosity()
    error = face_error(got, base, face_areas(SESSION.result))
    worst = float(np.max(np.abs(got - base) / np.maximum(base, 1e-12)))
    print(f"{method}: back to base, L2 {error:.2e}, worst face {worst:.2e}")
    assert worst < 5e-3


def test_changing_emit_strength_only_changes_emission():
    """emit_strength scales every light of the object: set_light_emission, no add or remove.
    Radiosity is linear in emission, so the paint's contribution scales by the same factor
    (FE: the same leaves emit, only their emission changes)."""
    room = lit_room()
    base = solve("FE", paint_on_solve=False).solver.face_radiosity().copy()
    paint_gradient_and_full(room)
    update("FE")
    once = SESSION.result.solver.face_radiosity().copy()
    room.hirad.emit_strength = 2.5
    outcome = update("FE")
    assert outcome.sync.counts == (0, 0, 2, 0)
    # Never baked: the update writes no hirad_radiosity (only a bake creates it).
    assert outcome.refreshed == 0 and bake.ATTRIBUTE not in room.data.attributes
    twice = SESSION.result.solver.face_radiosity()
    scaled = base + 2.5 * (once - base)
    error = face_error(twice, scaled, face_areas(SESSION.result))
    print(f"strength x2.5 against the scaled contribution: {error:.2e}")
    # Convergence: sweeps stop at a change of 1e-4 x the brightest face (the paint, 5 here),
    # up to ~2e-3 relative on a 0.3 wall. Measured 3.3e-5.
    assert error < 1e-3


def test_geometry_change_cancels_with_the_stale_message():
    room = lit_room()
    paint_gradient_and_full(room)
    solve("AR")
    lights = SESSION.result.solver.lights()
    before = SESSION.result.solver.face_radiosity().copy()
    room.data.vertices[0].co.z += 0.1
    room.data.update()
    stale = r"geometry or materials changed since the solve \('Room' moved or edited\)"
    with pytest.raises(RuntimeError, match=stale + ": run HiRad Solve"):
        bpy.ops.hirad.update_lights(method="FE")
    assert len(SESSION.result.solver.lights()) == len(lights)
    np.testing.assert_array_equal(SESSION.result.solver.face_radiosity(), before)


def test_undo_after_update_restores_the_baked_attribute():
    room = lit_room()
    solve("AR", paint_on_solve=False)
    assert bpy.ops.hirad.bake_vertex_colors() == {"FINISHED"}
    baked_base = scenes.color_attribute_values(room.data, bake.ATTRIBUTE).copy()
    paint_gradient_and_full(room)
    bpy.ops.ed.undo_push(message="paint")
    assert bpy.ops.hirad.update_lights("EXEC_DEFAULT", True, method="AR") == {"FINISHED"}
    room = bpy.data.objects["Room"]
    lit = scenes.color_attribute_values(room.data, bake.ATTRIBUTE)
    # The refresh wrote the new solution: the paint's FULL (2.0) is on the full quad.
    expected = bake.corner_radiance(SESSION.result, [0])[0]
    np.testing.assert_allclose(lit[:, :3], expected, rtol=1e-6, atol=1e-7)
    assert lit[:, 0].max() >= FULL[0] and not np.allclose(lit, baked_base)
    bpy.ops.ed.undo()
    room = bpy.data.objects["Room"]
    np.testing.assert_array_equal(scenes.color_attribute_values(room.data, bake.ATTRIBUTE),
                                  baked_base)


class CountingSolver:
    """Wraps a solver, counting solve() calls and the method of each light call."""

    def __init__(self, solver):
        self._solver = solver
        self.solves = 0
        self.methods = []

    def solve(self, *args, **kwargs):
        self.solves += 1
        return self._solver.solve(*args, **kwargs)

    def __getattr__(self, name):
        attribute = getattr(self._solver, name)
        if name in ("add_light", "add_mask_light", "remove_light", "set_light_emission",
                    "edit_lights"):
            def call(*args, method="ar", **kwargs):
                self.methods.append(method)
                return attribute(*args, method=method, **kwargs)
            return call
        return attribute


def test_naive_solves_once_for_many_lights():
    """NAIVE with 8 new lights re-solves once (LightSync applies them all in one FE
    edit_lights call, then one full solve), and that one solve gives the same solution as a
    naive solve from scratch."""
    room = lit_room()
    solve("AR", paint_on_solve=False)
    scenes.add_paint(room)
    polys = scenes.polygons_where(room, 1, 0.0).tolist() + wall_polygons(room).tolist()
    for k, polygon in enumerate(polys):
        scenes.paint_polygon(room, polygon, (0.5 + 0.25 * k, 1.0, 0.5))
    counting = CountingSolver(SESSION.result.solver)
    SESSION.result.solver = counting
    outcome = update("NAIVE")
    assert outcome.sync.added == len(polys) == 8
    assert counting.solves == 1 and counting.methods == ["fe"]
    once = counting.face_radiosity().copy()
    SESSION.result.solver = counting._solver
    scratch, _ = naive_reference()
    np.testing.assert_allclose(once, scratch, rtol=1e-6, atol=1e-9)


# Bound: the two scenes differ only in how the emission enters the solver: a 1 x 1 mask light
# (naive: the face refined to the finest elements, each emitting) against the face's own
# emission (refined by the oracle); both converge to the tolerance 1e-4. Measured 3.8e-6.
def test_paint_only_scene_equals_a_material_emitter():
    """A room lit only by uniform paint (colour c, emit_strength S) on one wall quad: the
    emitter hook lets hirad.solve accept it, the after-solve sync adds the paint by NAIVE,
    and the result equals the same quad emitting S x c through its material."""
    color, strength = np.array([0.8, 0.6, 0.4]), 5.0
    materials = {"floor": scenes.diffuse_material("Floor", (0.6, 0.6, 0.6)),
                 "x-": scenes.diffuse_material("Wall", (0.7, 0.7, 0.7))}
    room = scenes.box_room(materials=materials, subdivide=1)
    quad = int(wall_polygons(room)[1])
    scenes.add_paint(room)
    with pytest.raises(RuntimeError, match="no emitters"):  # black paint lights nothing
        solve("AR")
    scenes.paint_polygon(room, quad, color)
    room.hirad.emit_strength = strength
    painted = solve("AR")  # nothing else emits: the sync uses NAIVE
    assert ops_lights.LAST_SOLVE_SYNC["outcome"].method.name == "NAIVE"
    assert len(painted.solver.lights()) == 1
    got = painted.solver.face_radiosity().copy()

    bpy.ops.wm.read_factory_settings(use_empty=True)
    enable_addon()
    SESSION.clear()
    materials = {"floor": scenes.diffuse_material("Floor", (0.6, 0.6, 0.6)),
                 "x-": scenes.diffuse_material("Wall", (0.7, 0.7, 0.7))}
    room = scenes.box_room(materials=materials, subdivide=1)
    lamp = scenes.principled_material("Lamp", (0.7, 0.7, 0.7), tuple(color), strength)
    room.data.materials.append(lamp)
    room.data.polygons[quad].material_index = len(room.data.materials) - 1
    reference = solve("AR").solver.face_radiosity()
    areas = face_areas(SESSION.result)
    error = face_error(got, reference, areas)
    print(f"uniform paint against a material emitter: {error:.2e}, lit quad "
          f"{got[quad]} vs {reference[quad]}")
    np.testing.assert_allclose(got[quad], reference[quad], rtol=1e-4)
    assert error < 1e-4  # the solver's convergence tolerance
