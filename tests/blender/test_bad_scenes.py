"""Bad scenes: each operator reports an error and returns {'CANCELLED'}, no traceback.

Two views of the same thing: `run_execute` calls the operator's execute() on a stand-in
`self` and returns its result and reports; `bpy.ops` turns an ERROR report into a
RuntimeError carrying the message (and a Python exception inside the operator would show up
there as a traceback, which the tests rule out).
"""

import bpy
import pytest
import scenes
from hirad.blender import operators
from hirad.blender.session import SESSION


def run_execute(operator_class, context=None):
    """(return set, [(report type, message)]) of operator_class.execute on a stand-in self."""
    reports = []
    namespace = {name: value for name, value in vars(operator_class).items()
                 if callable(value) and not name.startswith("__")}
    stand_in = type("StandIn", (), namespace)()
    stand_in.report = lambda kind, message: reports.append((set(kind), message))
    return stand_in.execute(context or bpy.context), reports


def assert_cancelled_with(operator_class, operator, pattern):
    result, reports = run_execute(operator_class)
    assert result == {"CANCELLED"}
    errors = [message for kind, message in reports if kind == {"ERROR"}]
    assert len(errors) == 1 and pattern in errors[0], reports
    with pytest.raises(RuntimeError) as error:
        operator()
    assert pattern in str(error.value) and "Traceback" not in str(error.value)


def test_empty_scene():
    assert_cancelled_with(operators.HIRAD_OT_solve, bpy.ops.hirad.solve, "nothing to light")
    assert SESSION.result is None


def test_only_excluded_objects():
    scenes.furnace_room().hirad.exclude = True
    assert_cancelled_with(operators.HIRAD_OT_solve, bpy.ops.hirad.solve, "nothing to light")


def test_no_emitters():
    scenes.box_room(materials={"floor": scenes.diffuse_material("Grey", (0.5, 0.5, 0.5))})
    assert_cancelled_with(operators.HIRAD_OT_solve, bpy.ops.hirad.solve, "no emitters")
    assert SESSION.result is None


def test_degenerate_faces_only():
    plane = scenes.grid_plane("Flat", cuts=2,
                              material=scenes.emission_material("L", (1, 1, 1), 1.0))
    for v in plane.data.vertices:
        v.co = (0.5, 0.5, 0.0)
    assert_cancelled_with(operators.HIRAD_OT_solve, bpy.ops.hirad.solve,
                          "all 4 faces are degenerate")


def test_some_degenerate_faces_are_a_warning():
    room = scenes.furnace_room()
    plane = scenes.grid_plane("Sliver", cuts=1)
    for v in plane.data.vertices:
        v.co = (1.0, 1.0, 1.0)
    result, reports = run_execute(operators.HIRAD_OT_solve)
    assert result == {"FINISHED"}
    assert any("1 degenerate" in m and "'Sliver' polygon 0" in m for _, m in reports)
    assert SESSION.result.stats["skipped_faces"] == 1
    assert room.name in [s.name for s in SESSION.result.exported.sources]


def test_nan_coordinates():
    plane = scenes.grid_plane("Broken", cuts=1,
                              material=scenes.emission_material("L", (1, 1, 1), 1.0))
    co = [c for v in plane.data.vertices for c in v.co]
    co[3 * 3 + 2] = float("nan")  # (an inf would be clamped to FLT_MAX by the property)
    plane.data.vertices.foreach_set("co", co)
    assert_cancelled_with(operators.HIRAD_OT_solve, bpy.ops.hirad.solve,
                          "'Broken': vertex 3 has a non-finite coordinate")


def test_bake_before_solve():
    scenes.furnace_room()
    assert_cancelled_with(operators.HIRAD_OT_bake_vertex_colors,
                          bpy.ops.hirad.bake_vertex_colors, "run HiRad Solve first")


def test_preview_without_baked_colors():
    scenes.furnace_room()
    bpy.context.scene.hirad.preview_target = "VERTEX_COLORS"
    assert_cancelled_with(operators.HIRAD_OT_preview, bpy.ops.hirad.preview,
                          "no object has baked colors")
    assert not bpy.context.scene.hirad.preview_active


def test_lightmap_preview_without_a_solution():
    scenes.furnace_room()
    assert bpy.context.scene.hirad.preview_target == "LIGHTMAPS"
    assert_cancelled_with(operators.HIRAD_OT_preview, bpy.ops.hirad.preview,
                          "run HiRad Solve")
    assert not bpy.context.scene.hirad.preview_active
