"""hirad.solve and hirad.bake_vertex_colors: the attribute holds the solver's values."""

import bpy
import numpy as np
import pytest
import scenes
from hirad.blender import bake
from hirad.blender.session import SESSION, prepare_solve
from hirad.core import scene_data
from hirad.core.settings import SolverSettings

FAST = dict(quality="CUSTOM", bf_epsilon=1e-2, visibility_rays=4)


def set_settings(**values):
    for name, value in values.items():
        setattr(bpy.context.scene.hirad, name, value)


def solve_and_bake():
    assert bpy.ops.hirad.solve() == {"FINISHED"}
    assert bpy.ops.hirad.bake_vertex_colors() == {"FINISHED"}


def expected_corner_values(obj, result):
    """(L, 3) radiosity_at at each loop's corner nudged into its face, computed from the
    Blender mesh directly (world positions), independent of the export's arrays."""
    mesh = obj.data
    matrix = np.array(obj.matrix_world)
    co = np.array([matrix[:3, :3] @ v.co[:] + matrix[:3, 3] for v in mesh.vertices])
    chunk = scene_data.chunk_of(result.exported, obj.name)
    first_face = int(result.exported.chunk_faces[chunk])
    face_ids, points, loops = [], [], []
    for polygon in mesh.polygons:
        corners = co[list(polygon.vertices)]
        centroid = corners.mean(axis=0)
        for k, loop in enumerate(polygon.loop_indices):
            face_ids.append(first_face + polygon.index)
            points.append(corners[k] + scene_data.CORNER_NUDGE * (centroid - corners[k]))
            loops.append(loop)
    values = np.zeros((len(mesh.loops), 3))
    values[loops] = result.solver.radiosity_at(np.array(face_ids), np.array(points))
    return values


def test_baked_values_equal_radiosity_at():
    materials = {"floor": scenes.diffuse_material("Floor", (0.6, 0.5, 0.4)),
                 "ceiling": scenes.emission_material("Lamp", (1.0, 1.0, 1.0), 5.0),
                 "x-": scenes.diffuse_material("Red", (0.7, 0.1, 0.1))}
    room = scenes.box_room(materials=materials, subdivide=1)
    set_settings(**FAST)
    solve_and_bake()
    mesh = room.data
    attribute = mesh.color_attributes[bake.ATTRIBUTE]
    assert (attribute.data_type, attribute.domain) == ("FLOAT_COLOR", "CORNER")
    assert mesh.color_attributes.active_color.name == bake.ATTRIBUTE
    values = scenes.color_attribute_values(mesh, bake.ATTRIBUTE)
    expected = expected_corner_values(room, SESSION.result)
    np.testing.assert_allclose(values[:, :3], expected, rtol=1e-6, atol=1e-7)  # float32
    np.testing.assert_array_equal(values[:, 3], 1.0)
    # Hard edges keep their own values: ceiling corners carry the lamp's emission (5), the
    # walls at the same vertices do not.
    index = scenes.mesh_polygon_arrays(mesh)[1]
    loop_face = np.repeat(np.arange(len(mesh.polygons)), [p.loop_total for p in mesh.polygons])
    ceiling = index[loop_face] == 1
    assert values[ceiling, 0].min() >= 5.0
    assert values[~ceiling, 0].max() < 5.0


def test_mirrored_object_bakes_its_own_corners():
    """A mirrored room (scale -1): winding flipped for the solver, corners still land on
    their own loops."""
    room = scenes.box_room(materials={"ceiling": scenes.emission_material("L", (1, 1, 1), 2.0),
                                      "floor": scenes.diffuse_material("F", (0.6, 0.6, 0.6))})
    room.scale = (-1.0, 1.0, 1.0)
    bpy.context.view_layer.update()
    set_settings(**FAST)
    solve_and_bake()
    values = scenes.color_attribute_values(room.data, bake.ATTRIBUTE)[:, :3]
    np.testing.assert_allclose(values, expected_corner_values(room, SESSION.result), rtol=1e-6,
                               atol=1e-7)
    assert values.max() >= 2.0 and values.min() > 0.0  # the lamp's 2, and lit walls


# rtol: the solver's form factors sum to 1 within a few 1e-4, an error 1 / (1 - rho) amplifies
# (tests/python/test_closed_box.py allows 1% at rho = 0.5).
@pytest.mark.parametrize("rho, emission, rtol", [(0.5, 1.0, 2e-3), (0.8, 0.25, 1e-2)])
def test_furnace_room_conserves_energy(rho, emission, rtol):
    """Closed box, every face emitting E with reflectance rho: B = E / (1 - rho) at every
    baked corner (reference README, "Closed box ("furnace")")."""
    room = scenes.furnace_room(rho, emission, subdivide=1)
    set_settings(**FAST)
    solve_and_bake()
    values = scenes.color_attribute_values(room.data, bake.ATTRIBUTE)[:, :3]
    np.testing.assert_allclose(values, emission / (1 - rho), rtol=rtol)


def test_other_attributes_are_untouched():
    room = scenes.furnace_room()
    mesh = room.data
    mine = mesh.color_attributes.new("paint", "BYTE_COLOR", "POINT")
    mine.data.foreach_set("color", np.tile([0.2, 0.4, 0.6, 1.0], len(mine.data)))
    weights = mesh.attributes.new("weights", "FLOAT", "POINT")
    weights.data.foreach_set("value", np.arange(len(weights.data), dtype=np.float32))
    mesh.uv_layers.new(name="UVMap")
    before = {name: [tuple(d.color) if hasattr(d, "color") else d.value
                     for d in mesh.attributes[name].data] for name in ("paint", "weights")}
    set_settings(**FAST)
    solve_and_bake()
    solve_and_bake()  # a second bake reuses hirad_radiosity, makes no copy
    names = [a.name for a in mesh.attributes]
    assert names.count(bake.ATTRIBUTE) == 1 and mesh.uv_layers.keys() == ["UVMap"]
    after = {name: [tuple(d.color) if hasattr(d, "color") else d.value
                    for d in mesh.attributes[name].data] for name in ("paint", "weights")}
    assert after == before


def test_wrong_typed_hirad_attribute_is_replaced():
    room = scenes.furnace_room(0.5, 1.0)
    room.data.attributes.new(bake.ATTRIBUTE, "FLOAT", "POINT")
    set_settings(**FAST)
    solve_and_bake()
    attribute = room.data.attributes[bake.ATTRIBUTE]
    assert (attribute.data_type, attribute.domain) == ("FLOAT_COLOR", "CORNER")
    np.testing.assert_allclose(scenes.color_attribute_values(room.data, bake.ATTRIBUTE)[:, 0],
                               2.0, rtol=1e-3)


def test_bake_refuses_a_changed_scene():
    room = scenes.furnace_room()
    set_settings(**FAST)
    assert bpy.ops.hirad.solve() == {"FINISHED"}
    room.data.vertices[0].co.x -= 0.1
    with pytest.raises(RuntimeError, match="geometry or materials changed.*run HiRad Solve"):
        bpy.ops.hirad.bake_vertex_colors()
    assert bake.ATTRIBUTE not in room.data.attributes


def test_bake_without_a_solve_is_an_error():
    scenes.furnace_room()
    with pytest.raises(RuntimeError, match="run HiRad Solve first"):
        bpy.ops.hirad.bake_vertex_colors()


def test_cancelled_solve_keeps_the_previous_solution():
    """A solve cancelled through its progress callback leaves the session (and the scene)
    as they were."""
    room = scenes.furnace_room(0.5, 1.0)
    set_settings(**FAST)
    assert bpy.ops.hirad.solve() == {"FINISHED"}
    previous = SESSION.result
    room.data.materials[0].node_tree.nodes["Principled BSDF"].inputs[
        "Emission Strength"].default_value = 3.0
    job = prepare_solve(bpy.context, SolverSettings(bf_epsilon=1e-2, visibility_rays=4))
    job.cancel_requested = True
    job.run()
    assert job.cancelled and job.error is None
    assert SESSION.result is previous
    np.testing.assert_allclose(previous.solver.face_radiosity(), 2.0, rtol=1e-3)


def test_invoke_runs_synchronously_headless():
    """INVOKE_DEFAULT (what a button does) falls back to execute() in `blender -b`."""
    scenes.furnace_room(0.5, 1.0)
    set_settings(**FAST)
    assert bpy.ops.hirad.solve("INVOKE_DEFAULT") == {"FINISHED"}
    np.testing.assert_allclose(SESSION.result.solver.face_radiosity(), 2.0, rtol=2e-3)


def test_threaded_job_equals_synchronous_solve():
    """The UI's worker-thread solve reports progress up to 1 and gives the same result."""
    scenes.box_room(materials={"ceiling": scenes.emission_material("L", (1, 1, 1), 3.0),
                               "floor": scenes.diffuse_material("F", (0.5, 0.5, 0.5))})
    settings = SolverSettings(bf_epsilon=1e-2, visibility_rays=4, threads=1)
    threaded = prepare_solve(bpy.context, settings)
    threaded.start()
    threaded.join()
    synchronous = prepare_solve(bpy.context, settings)
    synchronous.run()
    assert threaded.error is None and not threaded.cancelled and threaded.fraction == 1.0
    np.testing.assert_array_equal(threaded.solver.face_radiosity(),
                                  synchronous.solver.face_radiosity())


def test_solve_stats_and_settings_reach_the_solver():
    scenes.furnace_room()
    set_settings(quality="CUSTOM", bf_epsilon=2e-2, visibility_rays=3, threads=1, seed=7,
                 clustering="ON")
    assert bpy.ops.hirad.solve() == {"FINISHED"}
    settings = SESSION.result.solver.settings()
    assert settings["bf_epsilon"] == pytest.approx(2e-2, rel=1e-6)  # a float32 property
    assert (settings["visibility_rays"], settings["threads"], settings["seed"]) == (3, 1, 7)
    assert settings["clustering"] is True
    assert SESSION.result.stats["input_faces"] == 6
    assert SESSION.result.stats["clusters"] > 0  # six faces, clustered on request
    set_settings(clustering="AUTO")
    assert bpy.ops.hirad.solve() == {"FINISHED"}
    assert SESSION.result.solver.settings()["clustering"] == "auto"
    assert SESSION.result.stats["clusters"] == 0  # auto: only above 1,000 patches
    set_settings(quality="DRAFT")  # the preset's values win over the fields
    assert bpy.ops.hirad.solve() == {"FINISHED"}
    settings = SESSION.result.solver.settings()
    assert (settings["bf_epsilon"], settings["visibility_rays"]) == (1e-2, 4)  # PRESETS
