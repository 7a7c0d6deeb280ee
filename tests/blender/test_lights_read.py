"""Reading paint from Blender (blender/paint_read.py): attribute types and domains, mirrored
and modified objects, the emitter hook, the paint attribute operator and the panel."""

import bpy
import numpy as np
import pytest
import scenes
import ui_driver
from hirad.blender import ops_lights, paint_read
from hirad.blender.export import export_scene
from hirad.blender.session import SESSION

FAST = dict(quality="CUSTOM", bf_epsilon=3e-3, visibility_rays=8)
RAMP = np.array([1.0, 2.0, 3.0])  # paint = RAMP x y / 3 (linear in y over the room)


def lit_room(name="Room"):
    materials = {"floor": scenes.diffuse_material("Floor", (0.6, 0.6, 0.6)),
                 "ceiling": scenes.emission_material("Lamp", (1.0, 1.0, 1.0), 1.0),
                 "x-": scenes.diffuse_material("Wall", (0.7, 0.7, 0.7))}
    return scenes.box_room(name, materials=materials, subdivide=1)


def lights_of_scene():
    exported = export_scene(bpy.context)
    inputs = paint_read.read_paint(bpy.context, exported)
    return paint_read.paint_lights(inputs, exported), exported


def light_table(lights):
    """[(face, emission, mask)] sorted by face, for comparing two readings."""
    return sorted(((l.face, l.emission, l.mask) for l in lights), key=lambda t: t[0])


def test_byte_color_reads_linear():
    """A BYTE_COLOR attribute stores sRGB bytes (color_srgb), and `color` reads them back
    linear (Blender 3.4+), so byte paint gives the float paint's light up to 8-bit steps
    (about 0.75% near linear 0.5)."""
    room = lit_room()
    wall = scenes.polygons_where(room, 0, 0.0)
    attribute = scenes.add_paint(room, "CORNER", "BYTE_COLOR")
    scenes.paint_polygon(room, wall[0], (0.5, 0.5, 0.5))
    raw = np.empty(len(attribute.data) * 4, np.float32)
    attribute.data.foreach_get("color_srgb", raw)
    loop = room.data.polygons[int(wall[0])].loop_start
    assert raw[4 * loop] == pytest.approx(188 / 255, abs=1e-6)  # sRGB encoding of 0.5
    (light,), _ = lights_of_scene()
    np.testing.assert_allclose(light.emission, 0.5, rtol=1e-2)


def test_point_domain_equals_corner_domain():
    """Per-vertex paint gives the lights of the same values on every corner of the vertex."""
    room = lit_room()
    p = scenes.loop_positions(room)
    attribute = scenes.add_paint(room, "CORNER", "FLOAT_COLOR")
    values = np.ones((len(p), 4), np.float32)
    values[:, :3] = RAMP * p[:, 1:2] / 3.0
    attribute.data.foreach_set("color", values.ravel())
    corner = light_table(lights_of_scene()[0])
    room.data.color_attributes.remove(attribute)
    attribute = scenes.add_paint(room, "POINT", "FLOAT_COLOR")
    co = np.array([v.co[:] for v in room.data.vertices])
    values = np.ones((len(co), 4), np.float32)
    values[:, :3] = RAMP * co[:, 1:2] / 3.0
    attribute.data.foreach_set("color", values.ravel())
    point = light_table(lights_of_scene()[0])
    assert len(point) == len(corner) > 0
    for (fa, ea, ma), (fb, eb, mb) in zip(corner, point):
        assert fa == fb
        np.testing.assert_allclose(ea, eb, rtol=1e-6)
        np.testing.assert_allclose(ma, mb, atol=1e-6)


# Bound: the two solves are mirror images (same elements, same links); what could differ is
# the rounding of mirrored coordinates and the reversed corner order. Measured: 2e-16.
def test_mirrored_object_paints_the_mirrored_place():
    """A mirrored room (scale x -1, moved back onto [0, 2]) is the mirror image of the plain
    one: its painted gradient must light the mirror-image points (the export reverses the
    mirrored faces' corners; the paint follows them through corner_loop)."""
    results = []
    for mirrored in (False, True):
        bpy.ops.wm.read_homefile(use_empty=True)
        from conftest import enable_addon

        enable_addon()
        SESSION.clear()
        room = lit_room()
        if mirrored:
            room.scale.x, room.location.x = -1.0, 2.0
            bpy.context.view_layer.update()
        # The x- wall quad y in [0, 1.5], z in [0, 2] (centre (0, 0.75, 1)).
        quad = int(scenes.polygons_where(room, 0, 0.0)[[
            np.allclose(room.data.polygons[int(p)].center[1:], (0.75, 1.0))
            for p in scenes.polygons_where(room, 0, 0.0)]][0])
        scenes.add_paint(room)
        y = scenes.loop_positions(room)[list(room.data.polygons[quad].loop_indices), 1]
        scenes.paint_polygon(room, quad, RAMP[None, :] * (y[:, None] / 1.5))
        set_settings(**FAST, update_method="FE")
        assert bpy.ops.hirad.solve() == {"FINISHED"}
        result = SESSION.result
        face = int(result.exported.chunk_faces[0]) + quad
        x = 2.0 if mirrored else 0.0
        yz = np.array([[0.2, 0.3], [0.75, 1.0], [1.3, 1.7], [0.4, 1.9]])
        points = np.column_stack([np.full(len(yz), x), yz])
        # The element solution (gather=False): the final gather's shadow-ray jitter is
        # seeded by the points' bits, which mirroring changes.
        results.append(result.solver.radiosity_at(np.full(len(yz), face), points,
                                                  gather=False))
    plain, mirror = results
    print("mirrored against plain:", np.abs(mirror / plain - 1).max())
    # The gradient is there: RAMP x y / 1.5 of emission, from 0.13 RAMP at y = 0.2 to 0.87
    # RAMP at y = 1.3 (plus the reflected light, which varies far less).
    assert np.ptp(plain[:, 2]) > 0.6 * RAMP[2] * (1.3 - 0.2) / 1.5
    np.testing.assert_allclose(mirror, plain, rtol=1e-6)


def set_settings(**values):
    for name, value in values.items():
        setattr(bpy.context.scene.hirad, name, value)


def test_modified_object_reads_its_evaluated_paint():
    """An Array modifier (count 3) repeats a painted quad: the evaluated mesh carries the
    paint to every copy, each a light of the painted emission x strength."""
    lit_room()
    panel = scenes.quad_object("Panel", [(0.5, 0.5, 1.0), (0.5, 0.7, 1.0), (0.5, 0.7, 1.2),
                                         (0.5, 0.5, 1.2)])
    modifier = panel.modifiers.new("Array", "ARRAY")
    modifier.count = 3
    modifier.relative_offset_displace = (0.0, 1.5, 0.0)
    scenes.add_paint(panel)
    scenes.paint_polygon(panel, 0, (0.2, 0.4, 0.6))
    panel.hirad.emit_strength = 2.0
    bpy.context.view_layer.update()
    lights, exported = lights_of_scene()
    chunk = next(k for k, s in enumerate(exported.sources) if s.name == "Panel")
    assert not exported.sources[chunk].writable
    faces = exported.chunk_face_range(chunk)
    assert sorted(l.face for l in lights) == list(faces) and len(faces) == 3
    for light in lights:
        np.testing.assert_allclose(light.emission, [0.4, 0.8, 1.2], rtol=1e-6)


def test_emitter_hook_sees_paint_masks_and_stencils():
    room = lit_room()
    context = bpy.context
    assert not paint_read.has_painted_lights(context)
    scenes.add_paint(room)
    assert not paint_read.has_painted_lights(context)  # black
    scenes.paint_polygon(room, 0, (0.0, 0.1, 0.0))
    assert paint_read.has_painted_lights(context)
    room.hirad.emit_strength = 0.0
    assert not paint_read.has_painted_lights(context)
    room.hirad.emit_mask = scenes.image_from_rgb("Mask", np.full((2, 2, 3), 0.5))
    assert not paint_read.has_painted_lights(context)  # strength 0 scales the mask too
    room.hirad.emit_strength = 1.0
    room.data.color_attributes.remove(room.data.color_attributes["hirad_emit"])
    assert paint_read.has_painted_lights(context)
    room.hirad.emit_mask = None
    stencil = scenes.quad_object("Window", [(0, 1, 1), (0, 2, 1), (0, 2, 2), (0, 1, 2)])
    stencil.hirad.is_stencil = True
    assert paint_read.has_painted_lights(context)
    stencil.hirad.stencil_strength = 0.0
    assert not paint_read.has_painted_lights(context)


def test_add_emit_attribute_operator():
    room = lit_room()
    bpy.context.view_layer.objects.active = room
    other = scenes.add_paint(room, name="mine")
    room.data.color_attributes.active_color = other
    bpy.ops.ed.undo_push(message="scene")
    assert bpy.ops.hirad.add_emit_attribute("EXEC_DEFAULT", True) == {"FINISHED"}
    attribute = room.data.color_attributes["hirad_emit"]
    assert (attribute.domain, attribute.data_type) == ("CORNER", "FLOAT_COLOR")
    assert room.data.color_attributes.active_color.name == "hirad_emit"
    values = scenes.color_attribute_values(room.data, "hirad_emit")
    np.testing.assert_array_equal(values, np.tile([0.0, 0.0, 0.0, 1.0], (len(values), 1)))
    bpy.ops.ed.undo()
    assert "hirad_emit" not in bpy.data.objects["Room"].data.color_attributes


def test_paint_panel_draws():
    room = lit_room()
    bpy.context.view_layer.objects.active = room
    stand_in = type("StandIn", (), {})()
    for solved in (False, True):
        if solved:
            scenes.add_paint(room)
            set_settings(**FAST)
            assert bpy.ops.hirad.solve() == {"FINISHED"}
        drawn = []
        stand_in.layout = ui_driver.RecordingLayout(drawn)
        bpy.types.VIEW3D_PT_hirad_paint.draw(stand_in, bpy.context)
        expected = ["paint_on_solve", "hirad.live_mode", "live_method"]
        if not solved:
            expected.insert(0, "hirad.add_emit_attribute")
        assert drawn == expected
    assert ops_lights.live_running() is False
