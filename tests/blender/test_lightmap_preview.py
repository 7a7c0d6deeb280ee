"""The lightmap preview (`scene.hirad.preview_target = 'LIGHTMAPS'`): hirad.preview shows each
object's hirad_<object> image on its lightmap UV map, the live mode repaints it from prepared
samples, and a quiet tick settles it to what hirad.bake_lightmaps gives at the same
resolution.

On the Cornell sample (its blob mask on the back wall, `hirad.emit_mask`), at a coarse
preview density so that the bakes stay quick.
"""

import os

import bpy
import numpy as np
import pytest
from hirad.blender import lightmap_preview, lightmaps, ops_lights, preview
from hirad.blender.session import SESSION

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CORNELL = os.path.join(ROOT, "blend_samples", "cornell_box.blend")
DENSITY = 40.0  # texels per metre: about 22 x 22 on each wall


@pytest.fixture(autouse=True)
def live_off():
    yield
    ops_lights._stop_live("")
    lightmap_preview.clear()


def open_cornell():
    if not os.path.exists(CORNELL):
        pytest.skip(f"{CORNELL} is missing: run blend_samples/make_samples.py")
    bpy.ops.wm.open_mainfile(filepath=CORNELL)
    props = bpy.context.scene.hirad
    props.quality = "DRAFT"
    props.preview_texel_density = DENSITY
    props.lightmap_save_exr = False
    if props.preview_active:  # a sample saved with its preview on: start from the materials
        assert bpy.ops.hirad.preview() == {"FINISHED"}
    assert props.preview_target == "LIGHTMAPS"  # the default
    return props


def pixels(name):
    """(H, W, 3) of object `name`'s HiRad lightmap image."""
    image = lightmaps.find_lightmap_image(name)
    width, height = image.size
    return np.array(image.pixels[:], np.float64).reshape(height, width, 4)[:, :, :3]


def preview_images():
    return {item.name: pixels(item.name).copy() for item in lightmap_preview.kept().objects}


def bake_at_preview_size():
    """hirad.bake_lightmaps with every object at its preview image's size: {name: pixels}."""
    for item in lightmap_preview.kept().objects:
        bpy.data.objects[item.name].hirad.lightmap_resolution = item.size
    assert bpy.ops.hirad.bake_lightmaps() == {"FINISHED"}
    return {item.name: pixels(item.name).copy() for item in lightmap_preview.kept().objects}


def assert_same_as_bake(shown):
    baked = bake_at_preview_size()
    assert baked.keys() == shown.keys()
    for name, values in shown.items():
        # Float rounding only: the dilation's precomputed sums, float32 prepared weights.
        np.testing.assert_allclose(values, baked[name], rtol=1e-5, atol=1e-6, err_msg=name)


def texels_where(name, test):
    """Indices into the flattened (H * W) image of `name`'s texels whose world point passes
    test(points (K, 3)) -> (K,) bool."""
    item = next(i for i in lightmap_preview.kept().objects if i.name == name)
    return item.samples.texel[test(item.samples.point)]


def test_preview_shows_each_objects_lightmap_equal_to_a_bake():
    open_cornell()
    assert bpy.ops.hirad.solve() == {"FINISHED"}
    assert bpy.ops.hirad.preview() == {"FINISHED"}
    assert bpy.context.scene.hirad.preview_active
    state = lightmap_preview.kept()
    names = sorted(item.name for item in state.objects)
    assert names == sorted(s.name for s in SESSION.result.exported.sources if s.kind == "MESH")
    for item in state.objects:
        obj = bpy.data.objects[item.name]
        image = lightmaps.find_lightmap_image(item.name)
        assert tuple(image.size) == (item.size, item.size) and image.is_float
        for slot in obj.material_slots:
            material = slot.material
            assert material.get(preview.LIGHTMAP_MARK) == item.name
            nodes = material.node_tree.nodes
            assert next(n for n in nodes if n.type == "TEX_IMAGE").image == image
            assert next(n for n in nodes if n.type == "UVMAP").uv_map == item.uv_map
    # About DENSITY texels per metre across a wall (0.556 m; the islands fill ~ 3/4 of a map).
    wall = next(item for item in state.objects if item.name == "back_wall")
    assert 0.556 * DENSITY <= wall.size <= 0.556 * DENSITY / 0.6
    assert_same_as_bake(preview_images())


def test_live_step_repaints_the_preview_then_settles_to_a_bake():
    props = open_cornell()
    assert bpy.ops.hirad.solve() == {"FINISHED"}
    assert bpy.ops.hirad.preview() == {"FINISHED"}
    assert bpy.ops.hirad.live_mode(action="START") == {"FINISHED"}
    before = preview_images()

    # Paint a bright square where the mask is dark, clear of the window stencil: u in
    # [0.06, 0.3], v in [0.8, 0.95] (the mask's UV map is affine: x = -0.278 + 0.556 u,
    # z = 0.5488 v).
    back = bpy.data.objects["back_wall"]
    mask = back.hirad.emit_mask
    width, height = mask.size
    rgba = np.array(mask.pixels[:], np.float32).reshape(height, width, 4)
    u0, u1, v0, v1 = 0.06, 0.3, 0.8, 0.95
    assert rgba[int(v0 * height):int(v1 * height), int(u0 * width):int(u1 * width), :3].max() == 0
    rgba[int(v0 * height):int(v1 * height), int(u0 * width):int(u1 * width), :3] = 1.0
    mask.pixels.foreach_set(rgba.ravel())
    mask.update()

    assert bpy.ops.hirad.live_step() == {"FINISHED"}
    assert ops_lights.LIVE.state == "UPDATED"
    latency = ops_lights.LIVE.latency
    assert latency.update > 0 and latency.refresh > 0 and latency.total > latency.refresh
    after = preview_images()
    # The back wall emits the paint where it is: each texel inside the square gains
    # emit_strength x 1 (its emission is exact per texel) plus a little reflected light (the
    # new light bounced back by the box), the wall outside it that reflected light alone.
    x0, x1 = -0.278 + 0.556 * u0, -0.278 + 0.556 * u1
    z0, z1 = 0.5488 * v0, 0.5488 * v1
    inside = texels_where("back_wall", lambda p: (p[:, 0] > x0 + 0.002) & (p[:, 0] < x1 - 0.002)
                          & (p[:, 2] > z0 + 0.002) & (p[:, 2] < z1 - 0.002))
    assert len(inside) > 10
    gain = (after["back_wall"] - before["back_wall"]).reshape(-1, 3)
    strength = back.hirad.emit_strength
    assert strength <= gain[inside].min() and gain[inside].max() < 1.1 * strength
    outside = texels_where("back_wall", lambda p: (p[:, 0] > 0.0) & (p[:, 2] < 0.15))
    assert 0 < gain[outside].mean() < 0.05 * strength
    # Its light lands on the floor in front of it more than across the box.
    near = texels_where("floor", lambda p: (p[:, 1] > 0.4) & (p[:, 0] > x0) & (p[:, 0] < x1))
    far = texels_where("floor", lambda p: (p[:, 1] < 0.15) & (p[:, 0] > 0.1))
    floor_gain = (after["floor"] - before["floor"]).reshape(-1, 3).sum(axis=1)
    floor_before = before["floor"].reshape(-1, 3).sum(axis=1)
    assert floor_gain[near].mean() > 0.03 * floor_before[near].mean()
    assert floor_gain[near].mean() > 3 * floor_gain[far].mean() > 0

    # A quiet tick gathers the texels again: then the preview is a bake of the lights now.
    assert not lightmap_preview.kept().settled
    assert bpy.ops.hirad.live_step() == {"FINISHED"}
    assert ops_lights.LIVE.state == "UNCHANGED" and lightmap_preview.kept().settled
    settled = preview_images()
    assert_same_as_bake(settled)
    # What the live tick showed was that light, to the sparse product's approximation (the new
    # light's direct light taken over the back wall's elements: at DRAFT 6% on the floor,
    # 24% on the ceiling next to it, until a quiet tick settles it).
    for name in ("floor", "back_wall", "ceiling"):
        error = np.linalg.norm(after[name] - settled[name]) / np.linalg.norm(settled[name])
        assert error < 0.3, name
    assert props.live_method == "FE"


def test_preview_without_a_current_solution():
    open_cornell()
    # The sample was saved with its preview's images packed: without a solution (the file
    # just opened) those are shown.
    packed = {name: pixels(name).copy() for name in ("back_wall", "floor")}
    assert bpy.ops.hirad.preview() == {"FINISHED"}
    for name, values in packed.items():
        slot = bpy.data.objects[name].material_slots[0]
        assert slot.material.get(preview.LIGHTMAP_MARK) == name
        np.testing.assert_array_equal(pixels(name), values)
    assert bpy.ops.hirad.preview() == {"FINISHED"}  # off
    # A solution that no longer matches the scene is refused, as every operator does.
    assert bpy.ops.hirad.solve() == {"FINISHED"}
    bpy.data.objects["tall_block"].location.x += 0.01  # geometry changed since the solve
    with pytest.raises(RuntimeError, match="changed since the solve.*run HiRad Solve"):
        bpy.ops.hirad.preview()  # the operator reports the error and cancels
    assert not bpy.context.scene.hirad.preview_active
    # Without any images and no solution: nothing to show.
    for image in [i for i in bpy.data.images if i.get(lightmaps.IMAGE_MARK) is not None]:
        bpy.data.images.remove(image)
    SESSION.clear()
    with pytest.raises(RuntimeError, match="no HiRad solution and no lightmap images"):
        bpy.ops.hirad.preview()
    assert not bpy.context.scene.hirad.preview_active
