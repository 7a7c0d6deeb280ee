"""The live lightmap preview as a user sees it: in a Blender window (a second Blender on a
virtual X display, ui_driver), cornell_box.blend solved, its lightmap preview on, the live
mode on, a texture-paint stroke on the back wall's emission mask: the back wall's preview
image changes within two live-mode timer ticks. A screenshot of the 3D view is kept
(HIRAD_TEST_ARTIFACTS, else the test's temporary folder).
"""

import os

import pytest

import ui_driver

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CORNELL = os.path.join(ROOT, "blend_samples", "cornell_box.blend")

DRIVER = r"""
import numpy as np
from bpy_extras import view3d_utils
from hirad.blender import lightmap_preview, lightmaps, ops_lights

report = {"ticks_after_stroke": None}
state = {"step": 0, "ticks": 0}
live_tick = ops_lights.live_tick


def counting_tick(context):
    state["ticks"] += 1
    return live_tick(context)


ops_lights.live_tick = counting_tick  # the timer calls it through the module


def back_wall_pixels():
    image = lightmaps.find_lightmap_image("back_wall")
    return np.array(image.pixels[:], np.float32)


def stroke_points(ctx):
    # Screen positions of a line across the back wall's free upper left (x -0.2 .. -0.06 m,
    # z 0.47 m; the window stencil is below, the blob to the right).
    region, rv3d = ctx["region"], ctx["area"].spaces.active.region_3d
    points = []
    for k, x in enumerate(np.linspace(-0.2, -0.06, 12)):
        world = (float(x), 0.559, 0.47)
        mouse = view3d_utils.location_3d_to_region_2d(region, rv3d, world)
        points.append({"name": "", "location": world, "mouse": (mouse.x, mouse.y),
                       "mouse_event": (mouse.x, mouse.y), "pen_flip": False, "pressure": 1.0,
                       "size": 30.0, "time": 0.02 * k, "is_start": k == 0, "x_tilt": 0.0,
                       "y_tilt": 0.0})
    return points


def advance():
    step = state["step"]
    ctx = view3d()
    space = ctx["area"].spaces.active
    if step == 0:
        scene = bpy.context.scene
        scene.hirad.quality = "DRAFT"
        scene.hirad.preview_texel_density = 60.0
        space.region_3d.view_perspective = "CAMERA"
        with bpy.context.temp_override(**ctx):
            if scene.hirad.preview_active:
                bpy.ops.hirad.preview()
            report["solve"] = sorted(bpy.ops.hirad.solve("EXEC_DEFAULT"))
            report["preview"] = sorted(bpy.ops.hirad.preview())
            report["live"] = sorted(bpy.ops.hirad.live_mode(action="START"))
        report["shading"] = space.shading.type
        state["step"] = 1
    elif step == 1:
        back = bpy.data.objects["back_wall"]
        bpy.context.view_layer.objects.active = back
        back.select_set(True)
        with bpy.context.temp_override(**ctx, active_object=back, object=back):
            bpy.ops.object.mode_set(mode="TEXTURE_PAINT")
        tool_settings = bpy.context.scene.tool_settings
        paint = tool_settings.image_paint
        paint.mode = "IMAGE"
        paint.canvas = back.hirad.emit_mask
        if paint.brush is None:
            # Blender 4.3+: brushes are assets, and Debian's package ships none: a brush of
            # this file, marked as an asset and activated as one.
            made = bpy.data.brushes.new("HiRad test", mode="TEXTURE_PAINT")
            made.asset_mark()
            with bpy.context.temp_override(**ctx, active_object=back, object=back):
                bpy.ops.brush.asset_activate(asset_library_type="LOCAL",
                                             relative_asset_identifier="Brush/HiRad test")
        brush = paint.brush
        report["brush"] = brush is not None
        brush.color = (1.0, 1.0, 1.0)
        brush.strength = 1.0
        brush.use_pressure_strength = False
        unified = getattr(tool_settings, "unified_paint_settings", None)
        if unified is not None:  # a unified color or strength overrides the brush's
            unified.color = (1.0, 1.0, 1.0)
            unified.strength = 1.0
        state["before"] = back_wall_pixels()
        mask = back.hirad.emit_mask
        mask_before = np.array(mask.pixels[:], np.float32)
        with bpy.context.temp_override(**ctx, active_object=back, object=back):
            report["stroke"] = sorted(bpy.ops.paint.image_paint(stroke=stroke_points(ctx)))
        report["mask_painted"] = int((np.array(mask.pixels[:], np.float32)
                                      != mask_before).sum())
        state["ticks"] = 0
        state["step"] = 2
    elif step == 2:
        changed = not np.array_equal(back_wall_pixels(), state["before"])
        if changed or state["ticks"] > 6:
            report["ticks_after_stroke"] = state["ticks"] if changed else None
            report["live_state"] = ops_lights.LIVE.state
            latency = ops_lights.LIVE.latency
            report["latency_ms"] = None if latency is None else 1e3 * latency.total
            report["gain"] = float((back_wall_pixels() - state["before"]).max())
            state["step"] = 3
    elif step == 3:
        with bpy.context.temp_override(**ctx, active_object=bpy.context.active_object):
            bpy.ops.object.mode_set(mode="OBJECT")
        space.overlay.show_overlays = False
        state["step"] = 4
    elif step == 4:
        with bpy.context.temp_override(**ctx):
            bpy.ops.screen.screenshot_area(filepath=SHOT)
        report["screenshot"] = os.path.exists(SHOT)
        finish()
        return "done"


run_steps(advance, 0.05)
"""


@ui_driver.needs_xvfb
def test_paint_stroke_shows_in_the_lightmap_preview(tmp_path):
    if not os.path.exists(CORNELL):
        pytest.skip(f"{CORNELL} is missing: run blend_samples/make_samples.py")
    artifacts = os.environ.get("HIRAD_TEST_ARTIFACTS", str(tmp_path))
    os.makedirs(artifacts, exist_ok=True)
    shot = os.path.join(artifacts, "live_preview.png")
    report = ui_driver.run(tmp_path, DRIVER, blend=CORNELL, SHOT=shot)
    assert report["solve"] == ["FINISHED"] and report["preview"] == ["FINISHED"]
    assert report["live"] == ["FINISHED"] and report["shading"] == "MATERIAL"
    assert report["stroke"] == ["FINISHED"] and report["mask_painted"] > 0
    assert report["ticks_after_stroke"] is not None and report["ticks_after_stroke"] <= 2
    assert report["live_state"] == "UPDATED" and report["latency_ms"] > 0
    assert report["gain"] > 1.0  # the painted texels emit the mask's strength (4)
    assert report["screenshot"]
