"""Texture-paint masks and stencils through hirad.update_lights, and bad paint input.

The room is scenes.box_room (2 x 3 x 4 m, one quad per side) lit by its ceiling; the x- wall
(x = 0, y in [0, 3], z in [0, 4]) gets the light. `radiosity_at` evaluates emission exactly at
each point (README: the face's own plus each light's coverage there) and the reflected part
is continuous, so across a light's edge the radiance jumps by the light's emission.
"""

import bpy
import numpy as np
import pytest
import scenes
from hirad.blender import ops_lights
from hirad.blender.session import SESSION
from hirad.core import scene_data
from hirad.core.lightmap import srgb_encode

FAST = dict(quality="CUSTOM", bf_epsilon=3e-3, visibility_rays=8)
MASK_COLOR = np.array([1.0, 0.5, 0.25])
STENCIL_COLOR = (1.0, 0.8, 0.6)
# Points this far on either side of an edge (m): the reflected part changes by about its
# gradient x 2 DELTA across them, which the bounds below allow for.
DELTA = 2e-3


def set_settings(**values):
    for name, value in values.items():
        setattr(bpy.context.scene.hirad, name, value)


def room():
    materials = {"floor": scenes.diffuse_material("Floor", (0.6, 0.6, 0.6)),
                 "ceiling": scenes.emission_material("Lamp", (1.0, 1.0, 1.0), 1.0),
                 "x-": scenes.diffuse_material("Wall", (0.7, 0.7, 0.7))}
    return scenes.box_room(materials=materials)


def solve(method="AR", paint_on_solve=True):
    set_settings(**FAST, update_method=method, paint_on_solve=paint_on_solve)
    assert bpy.ops.hirad.solve() == {"FINISHED"}
    return SESSION.result


def wall_face(result, obj):
    """Solver face id of the x- wall."""
    polygon = int(scenes.polygons_where(obj, 0, 0.0)[0])
    chunk = scene_data.chunk_of(result.exported, obj.name)
    return int(result.exported.chunk_faces[chunk]) + polygon


def radiance(result, face, points):
    points = np.asarray(points, float)
    return result.solver.radiosity_at(np.full(len(points), face), points)


def half_mask(width=16, height=16):
    """(H, W, 3): MASK_COLOR on the left half (u < 0.5), black on the right."""
    rgb = np.zeros((height, width, 3), np.float32)
    rgb[:, : width // 2] = MASK_COLOR
    return rgb


def with_mask(obj, image, strength, uv_map="Mask"):
    # The x- wall onto [0, 1]^2; every other face onto the image's right border (black).
    scenes.planar_uv_map(obj, "Mask", axes=(1, 2), extent=(3.0, 4.0),
                         polygons=scenes.polygons_where(obj, 0, 0.0))
    obj.hirad.emit_mask = image
    obj.hirad.emit_uv_map = uv_map
    obj.hirad.emit_strength = strength


# Bound: the jump is E exactly (emission is exact per point); the reflected part differs by its
# gradient over 2 DELTA = 4 mm. Measured: 1.8e-4 (AR and FE).
@pytest.mark.parametrize("method", ["AR", "FE"])
def test_mask_lights_where_it_is_painted(method):
    """A mask painted into the left half of a wall's image (u < 0.5, i.e. y < 1.5 m) lights
    that half only: the radiance jumps by strength x colour across u = 0.5."""
    obj = room()
    base = solve(method, paint_on_solve=False)
    face = wall_face(base, obj)
    z = np.linspace(0.5, 3.5, 7)
    left = np.stack([np.zeros(7), np.full(7, 1.5 - DELTA), z], axis=1)
    right = np.stack([np.zeros(7), np.full(7, 1.5 + DELTA), z], axis=1)
    far_right = np.stack([np.zeros(7), np.full(7, 2.5), z], axis=1)
    before_right = radiance(base, face, far_right)
    strength = 3.0
    with_mask(obj, scenes.image_from_rgb("Mask", half_mask()), strength)
    assert bpy.ops.hirad.update_lights(method=method) == {"FINISHED"}
    assert ops_lights.LAST_UPDATE["outcome"].sync.added == 1
    result = SESSION.result
    jump = radiance(result, face, left) - radiance(result, face, right)
    emission = strength * MASK_COLOR
    print(f"{method}: mask jump / emission - 1: {np.abs(jump / emission - 1).max():.2e}")
    np.testing.assert_allclose(jump, np.broadcast_to(emission, jump.shape), rtol=2e-3)
    # The unpainted half only gains reflected light, far less than the emission.
    gain = radiance(result, face, far_right) - before_right
    assert np.all(gain >= 0) and np.all(gain < 0.1 * emission)


def test_byte_mask_is_decoded_from_srgb():
    """A byte (sRGB) image holding the encoded colour gives the light of the float image of
    the linear colour, up to 8-bit rounding (half a step: under 1% at these values)."""
    obj = room()
    solve("AR", paint_on_solve=False)
    encoded = srgb_encode(half_mask())
    with_mask(obj, scenes.image_from_rgb("Mask8", encoded, float_buffer=False), 2.0)
    assert obj.hirad.emit_mask.colorspace_settings.name == "sRGB"
    assert bpy.ops.hirad.update_lights(method="FE") == {"FINISHED"}
    (light,) = SESSION.result.solver.lights()
    np.testing.assert_allclose(light["emission"], 2.0 * MASK_COLOR, rtol=1e-2)


# Bound as for the mask: the jump is the stencil's emission up to the reflected gradient over
# 2 DELTA. Measured: 4e-8.
def test_stencil_lights_the_wall_it_lies_on():
    """A stencil quad 0.5 mm in front of the wall lights it with colour x strength; the
    stencil itself is not geometry."""
    obj = room()
    stencil = scenes.quad_object("Window", [(5e-4, 1.0, 1.0), (5e-4, 2.0, 1.0),
                                            (5e-4, 2.0, 2.5), (5e-4, 1.0, 2.5)])
    stencil.hirad.is_stencil = True
    stencil.hirad.stencil_color = STENCIL_COLOR
    stencil.hirad.stencil_strength = 5.0
    result = solve("AR")
    assert result.stats["input_faces"] == 6
    (light,) = result.solver.lights()
    face = wall_face(result, obj)
    emission = 5.0 * np.array(STENCIL_COLOR)
    assert light["face"] == face and light["kind"] == "polygon"
    np.testing.assert_allclose(light["emission"], emission)
    z = np.array([1.25, 1.75, 2.25])
    inside = np.stack([np.zeros(3), np.full(3, 1.0 + DELTA), z], axis=1)
    outside = np.stack([np.zeros(3), np.full(3, 1.0 - DELTA), z], axis=1)
    jump = radiance(result, face, inside) - radiance(result, face, outside)
    print(f"stencil jump / emission - 1: {np.abs(jump / emission - 1).max():.2e}")
    np.testing.assert_allclose(jump, np.broadcast_to(emission, jump.shape), rtol=2e-3)

    # Moving the stencil moves its light: one removed, one added.
    stencil.location.z = 0.5
    bpy.context.view_layer.update()
    assert bpy.ops.hirad.update_lights(method="AR") == {"FINISHED"}
    assert ops_lights.LAST_UPDATE["outcome"].sync.counts[:3] == (1, 1, 0)
    # Hiding it turns it off.
    stencil.hide_set(True)
    assert bpy.ops.hirad.update_lights(method="AR") == {"FINISHED"}
    assert SESSION.result.solver.lights() == []


@pytest.mark.parametrize("scale_length, offset, lights", [
    (1.0, 5e-4, 1),    # metres: 0.5 mm
    (1.0, 2e-3, 0),    # 2 mm: too far
    (0.01, 0.05, 1),   # centimetres: 0.05 units = 0.5 mm
    (0.01, 0.2, 0),    # 2 mm
    (1.0, 0.05, 0),    # the same 0.05 units in metres are 5 cm
])
def test_stencil_tolerance_is_one_millimetre(scale_length, offset, lights):
    bpy.context.scene.unit_settings.scale_length = scale_length
    room()
    stencil = scenes.quad_object("Window", [(offset, 1.0, 1.0), (offset, 2.0, 1.0),
                                            (offset, 2.0, 2.5), (offset, 1.0, 2.5)])
    stencil.hirad.is_stencil = True
    result = solve("FE")
    assert len(result.solver.lights()) == lights


def test_bad_mask_input_is_reported_not_raised():
    """A mask image with no pixels, a UV map that does not exist, a mask without any UV map
    and NaN paint: each an ERROR report naming what to fix, and the solver keeps its
    lights. bpy.ops turns an ERROR report into RuntimeError (with the message)."""
    obj = room()
    solve("AR", paint_on_solve=False)
    empty = bpy.data.images.new("Empty", 4, 4)
    empty.source, empty.filepath = "FILE", "//does-not-exist.png"
    assert tuple(empty.size) == (0, 0)
    obj.hirad.emit_mask = empty
    with pytest.raises(RuntimeError, match="mask 'Empty' has no pixels"):
        bpy.ops.hirad.update_lights(method="AR")
    obj.hirad.emit_mask = None
    image = scenes.image_from_rgb("Mask", half_mask())
    obj.hirad.emit_mask = image
    with pytest.raises(RuntimeError, match="has an emission mask but no UV map"):
        bpy.ops.hirad.update_lights(method="AR")
    with_mask(obj, image, 1.0, uv_map="Nope")
    with pytest.raises(RuntimeError, match="UV map 'Nope' does not exist.*UV maps: Mask"):
        bpy.ops.hirad.update_lights(method="AR")
    obj.hirad.emit_mask = None
    attribute = scenes.add_paint(obj)
    values = np.zeros((len(attribute.data), 4), np.float32)
    values[0, 0] = np.nan
    attribute.data.foreach_set("color", values.ravel())
    with pytest.raises(RuntimeError, match="'Room'.*negative or non-finite"):
        bpy.ops.hirad.update_lights(method="AR")
    assert SESSION.result.solver.lights() == []


def test_bad_mask_at_solve_keeps_the_solve():
    """The after-solve sync cannot stop a solve: the solution stands and the error is kept
    for the panel."""
    obj = room()
    empty = bpy.data.images.new("Empty", 4, 4)
    empty.source, empty.filepath = "FILE", "//does-not-exist.png"
    obj.hirad.emit_mask = empty
    result = solve("AR")
    assert SESSION.result is result and result.solver.lights() == []
    assert "has no pixels" in ops_lights.LAST_SOLVE_SYNC["error"]


def test_refused_light_is_a_warning_naming_object_and_polygon():
    """An L-shaped (concave) panel whose mask is painted only in the notch, outside the face:
    the core keeps a concave face's whole UV crop, the solver finds the light covers nothing
    and refuses it, and the update finishes with a warning naming the object and polygon
    (the stencil's light still goes on)."""
    room()
    yz = [(0.5, 0.5), (2.5, 0.5), (2.5, 1.5), (1.5, 1.5), (1.5, 2.5), (0.5, 2.5)]
    panel = scenes.polygon_object("Panel", [(1.0, y, z) for y, z in yz])
    scenes.planar_uv_map(panel, "UVMap", axes=(1, 2), extent=(2.0, 2.0))
    panel.data.uv_layers["UVMap"].data.foreach_set(
        "uv", np.array([((y - 0.5) / 2, (z - 0.5) / 2) for y, z in yz], np.float32).ravel())
    notch = np.zeros((4, 4, 3), np.float32)
    notch[2:, 2:] = 1.0  # u, v in [0.5, 1]: the notch the L leaves out
    panel.hirad.emit_mask = scenes.image_from_rgb("Notch", notch)
    stencil = scenes.quad_object("Window", [(0, 1, 1), (0, 2, 1), (0, 2, 2), (0, 1, 2)])
    stencil.hirad.is_stencil = True
    solve("AR", paint_on_solve=False)
    assert bpy.ops.hirad.update_lights(method="AR") == {"FINISHED"}
    outcome = ops_lights.LAST_UPDATE["outcome"]
    assert outcome.sync.added == 1 and len(outcome.sync.errors) == 1
    (warning,) = outcome.warnings
    print(warning)
    assert warning.startswith("object 'Panel' polygon 0: the solver refused to add a mask "
                              "light")
    assert [l["kind"] for l in SESSION.result.solver.lights()] == ["polygon"]
