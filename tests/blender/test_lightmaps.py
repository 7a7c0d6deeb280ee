"""hirad.bake_lightmaps: UV map, image sizes, texel values, margins, files, re-bakes, undo and
bad input.

Expected values are computed here from the Blender data directly (the original mesh's loop
triangles, its world matrix, the UV map as stored), not from the export's arrays the baker
uses, and checked against `solver.radiosity_at` or analytic values.
"""

import os

import bpy
import numpy as np
import pytest
import scenes
from hirad.blender import lightmaps
from hirad.blender.session import SESSION
from hirad.core import lightmap as core_lightmap
from hirad.core import scene_data

FAST = dict(quality="CUSTOM", bf_epsilon=1e-2, visibility_rays=4)


def set_settings(**values):
    for name, value in values.items():
        setattr(bpy.context.scene.hirad, name, value)


def solve_and_bake(out_dir, **settings):
    set_settings(**FAST, lightmap_output_dir=str(out_dir), **settings)
    assert bpy.ops.hirad.solve() == {"FINISHED"}
    assert bpy.ops.hirad.bake_lightmaps() == {"FINISHED"}


def hirad_image(name):
    image = lightmaps.find_lightmap_image(name)
    assert image is not None, f"no HiRad lightmap for {name}"
    return image


def face_ids(obj, result):
    """(P,) solver face id of each polygon (the export adds polygons in order)."""
    chunk = scene_data.chunk_of(result.exported, obj.name)
    return int(result.exported.chunk_faces[chunk]) + np.arange(len(obj.data.polygons))


def own_triangles(obj, uv_name, result):
    """uv (T, 3, 2), world (T, 3, 3), face_id (T,) read from the original mesh and its world
    matrix (the objects here have no modifiers)."""
    mesh = obj.data
    mesh.calc_loop_triangles()
    loops = np.array([t.loops[:] for t in mesh.loop_triangles])
    polygons = np.array([t.polygon_index for t in mesh.loop_triangles])
    matrix = np.array(obj.matrix_world)
    co = np.array([v.co[:] for v in mesh.vertices]) @ matrix[:3, :3].T + matrix[:3, 3]
    loop_vertex = np.array([loop.vertex_index for loop in mesh.loops])
    uv = scenes.uv_values(mesh, uv_name).astype(np.float64)
    return uv[loops], co[loop_vertex[loops]], face_ids(obj, result)[polygons]


def expected_lightmap(obj, uv_name, size, margin, result):
    """(image (H, W, 3), covered (H, W) bool) by core.lightmap on the test's own arrays."""
    uv, world, face_id = own_triangles(obj, uv_name, result)
    image, _, samples = core_lightmap.bake_lightmap(result.solver, uv, world, face_id, size,
                                                    size, margin,
                                                    bpy.context.scene.hirad.lightmap_gather)
    return image, samples.mask


def chebyshev_rings(mask, rings):
    """(H, W) int: rings of 8-neighbour growth needed to reach each texel from `mask`
    (0 on it), capped at rings + 1."""
    distance = np.where(mask, 0, rings + 1)
    grown = mask.copy()
    for ring in range(1, rings + 1):
        padded = np.pad(grown, 1)
        h, w = grown.shape
        neighbours = np.zeros_like(grown)
        for dy in (0, 1, 2):
            for dx in (0, 1, 2):
                neighbours |= padded[dy:dy + h, dx:dx + w]
        distance[neighbours & ~grown] = ring
        grown = neighbours
    return distance


def polygon_uv_area(mesh, name):
    """Sum of the UV areas of a mesh's polygons (shoelace) in a UV map."""
    uv = scenes.uv_values(mesh, name).astype(np.float64)
    total = 0.0
    for polygon in mesh.polygons:
        p = uv[list(polygon.loop_indices)]
        total += 0.5 * abs(np.dot(p[:, 0], np.roll(p[:, 1], -1))
                           - np.dot(p[:, 1], np.roll(p[:, 0], -1)))
    return total


def test_image_size_explicit_and_from_texel_density(tmp_path):
    room = scenes.lamp_room()
    panel = scenes.tilted_panel()
    panel.hirad.lightmap_resolution = 48  # explicit: not a power of two, used as is
    solve_and_bake(tmp_path, lightmap_texel_density=8.0, lightmap_margin=2)
    assert tuple(hirad_image("Panel").size) == (48, 48)
    # Auto: the room's 52 m^2 at 8 texels/m over the share of the map its islands cover.
    area = sum(p.area for p in room.data.polygons)
    assert area == pytest.approx(2 * (2 * 3 + 3 * 4 + 2 * 4), rel=1e-6)
    fill = polygon_uv_area(room.data, lightmaps.LIGHTMAP_UV)
    side = core_lightmap.lightmap_size(area, 8.0, fill=fill)
    assert tuple(hirad_image("Room").size) == (side, side)
    assert side * np.sqrt(fill / area) >= 8.0  # the islands get at least the density asked
    assert side / 2 * np.sqrt(fill / area) < 8.0  # and a power of two less would not
    # Density 0: the scene's resolution.
    set_settings(lightmap_texel_density=0.0, lightmap_resolution=40)
    assert bpy.ops.hirad.bake_lightmaps() == {"FINISHED"}
    assert tuple(hirad_image("Room").size) == (40, 40)
    assert tuple(hirad_image("Panel").size) == (48, 48)


def test_uv_map_is_packed_and_user_maps_untouched(tmp_path):
    room = scenes.lamp_room()
    mesh = room.data
    for name in ("UVMap", "Detail"):
        layer = mesh.uv_layers.new(name=name)
        layer.data.foreach_set("uv", np.random.default_rng(len(name)).random(
            2 * len(layer.data)).astype(np.float32))
    mesh.uv_layers["Detail"].active_render = True
    mesh.uv_layers.active = mesh.uv_layers["UVMap"]
    before = {name: scenes.uv_values(mesh, name).copy() for name in ("UVMap", "Detail")}
    panel = scenes.tilted_panel()  # no UV map at all
    solve_and_bake(tmp_path, lightmap_resolution=128)
    assert mesh.uv_layers.keys() == ["UVMap", "Detail", lightmaps.LIGHTMAP_UV]
    assert mesh.uv_layers.active.name == "UVMap"
    assert [layer.active_render for layer in mesh.uv_layers] == [False, True, False]
    for name, uv in before.items():
        np.testing.assert_array_equal(scenes.uv_values(mesh, name), uv)
    assert panel.data.uv_layers.keys() == [lightmaps.LIGHTMAP_UV]
    for obj in (room, panel):
        uv, world, face_id = own_triangles(obj, lightmaps.LIGHTMAP_UV, SESSION.result)
        assert uv.min() >= 0.0 and uv.max() <= 1.0
        for size in (128, 1024):  # no shared texel centre at the baked size or finer
            assert core_lightmap.texel_samples(uv, world, face_id, size, size).overlapping == 0
    # A second bake reuses the map (no copy, same UVs).
    packed = scenes.uv_values(mesh, lightmaps.LIGHTMAP_UV).copy()
    assert bpy.ops.hirad.bake_lightmaps() == {"FINISHED"}
    assert mesh.uv_layers.keys() == ["UVMap", "Detail", lightmaps.LIGHTMAP_UV]
    np.testing.assert_array_equal(scenes.uv_values(mesh, lightmaps.LIGHTMAP_UV), packed)


def centre_inside(polygon_uv, size):
    """A texel (row, col) whose centre lies well inside a polygon's UV fan, with the fan
    triangle (0, k, k + 1) and barycentric weights (3,) of the centre, or None."""
    col0, row0 = np.floor(polygon_uv.mean(axis=0) * size).astype(int)
    for row, col in ((row0 + dr, col0 + dc) for dr in (0, -1, 1) for dc in (0, -1, 1)):
        centre = (np.array([col, row]) + 0.5) / size
        for k in range(1, len(polygon_uv) - 1):
            a, b, c = polygon_uv[0], polygon_uv[k], polygon_uv[k + 1]
            m = np.column_stack([b - a, c - a])
            if abs(np.linalg.det(m)) < 1e-12:
                continue
            s, t = np.linalg.solve(m, centre - a)
            weights = np.array([1 - s - t, s, t])
            if weights.min() > 1e-3:
                return row, col, k, weights
    return None


def test_texels_equal_radiosity_at_the_texel_world_points(tmp_path):
    """Texels recomputed by inverting the UV -> world map: a texel centre inside a polygon's
    UV image maps to the same barycentric point of its world corners (the quads here are
    parallelograms in both, so the map is affine on each). Read off the smooth
    reconstruction (Final Gather off), continuous in the point, so the recomputed points
    give the same values; the final gather's rays are jittered by the points' bits."""
    room = scenes.lamp_room()
    panel = scenes.tilted_panel()
    for obj in (room, panel):
        obj.hirad.lightmap_resolution = 128
    solve_and_bake(tmp_path, lightmap_margin=3, lightmap_gather="OFF")
    result = SESSION.result
    for obj in (room, panel):
        mesh = obj.data
        uv = scenes.uv_values(mesh, lightmaps.LIGHTMAP_UV).astype(np.float64)
        matrix = np.array(obj.matrix_world)
        ids = face_ids(obj, result)
        rows, cols, faces, points = [], [], [], []
        for polygon in mesh.polygons:
            loops = list(polygon.loop_indices)
            found = centre_inside(uv[loops], 128)
            if found is None:
                continue
            row, col, k, weights = found
            corners = np.array([mesh.vertices[v].co[:] for v in polygon.vertices])
            corners = corners @ matrix[:3, :3].T + matrix[:3, 3]
            rows.append(row)
            cols.append(col)
            faces.append(ids[polygon.index])
            points.append(weights @ corners[[0, k, k + 1]])
        assert len(rows) >= 0.9 * len(mesh.polygons)
        expected = result.solver.radiosity_at(np.array(faces), np.array(points), gather=False)
        pixels = scenes.image_rgba(hirad_image(obj.name))
        assert (expected > 0).all()
        np.testing.assert_allclose(pixels[rows, cols, :3], expected, rtol=1e-5, atol=1e-7)
        # The whole image equals core.lightmap on the arrays read here (float32 values).
        image, _ = expected_lightmap(obj, lightmaps.LIGHTMAP_UV, 128, 3, result)
        np.testing.assert_allclose(pixels[..., :3], image, rtol=1e-6, atol=1e-7)
        np.testing.assert_array_equal(pixels[..., 3], 1.0)


def test_margins_are_dilated_and_far_texels_stay_black(tmp_path):
    room = scenes.lamp_room()
    margin = 3
    solve_and_bake(tmp_path, lightmap_resolution=64, lightmap_margin=margin)
    uv, world, face_id = own_triangles(room, lightmaps.LIGHTMAP_UV, SESSION.result)
    covered = core_lightmap.texel_samples(uv, world, face_id, 64, 64).mask
    rings = chebyshev_rings(covered, margin)
    rgb = scenes.image_rgba(hirad_image("Room"))[..., :3]
    lit = (rgb > 0).all(axis=2)
    margin_texels = (rings >= 1) & (rings <= margin)
    assert margin_texels.sum() > 0 and (rings > margin).sum() > 0  # both kinds exist
    assert lit[covered].all() and lit[margin_texels].all()
    assert not rgb[rings > margin].any()


def test_furnace_room_lightmap_is_uniform(tmp_path):
    """Closed box, every face emitting E with reflectance rho: B = E / (1 - rho) at every
    texel (reference README, "furnace"); same tolerance as the vertex-color furnace test."""
    room = scenes.furnace_room(0.5, 1.0, subdivide=1)
    margin = 2
    solve_and_bake(tmp_path, lightmap_resolution=64, lightmap_margin=margin)
    uv, world, face_id = own_triangles(room, lightmaps.LIGHTMAP_UV, SESSION.result)
    covered = core_lightmap.texel_samples(uv, world, face_id, 64, 64).mask
    filled = chebyshev_rings(covered, margin) <= margin
    rgb = scenes.image_rgba(hirad_image("Room"))[..., :3]
    np.testing.assert_allclose(rgb[filled], 2.0, rtol=2e-3)
    assert not rgb[~filled].any()


def read_image_file(path):
    image = bpy.data.images.load(path, check_existing=False)
    try:
        return scenes.image_rgba(image), image.is_float
    finally:
        bpy.data.images.remove(image)


def test_exr_and_png_files_next_to_the_blend(tmp_path):
    room = scenes.lamp_room()
    room.hirad.lightmap_resolution = 32
    blend = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    set_settings(**FAST, lightmap_output_dir="//hirad/", lightmap_save_png=True,
                 lightmap_exposure=-1.5, lightmap_margin=2)
    assert bpy.ops.hirad.solve() == {"FINISHED"}
    assert bpy.ops.hirad.bake_lightmaps() == {"FINISHED"}
    exr, png = tmp_path / "hirad" / "Room.exr", tmp_path / "hirad" / "Room.png"
    assert exr.is_file() and png.is_file()
    image = hirad_image("Room")
    assert image.name == "hirad_Room" and image.is_float
    assert (image.source, image.filepath) == ("FILE", "//hirad/Room.exr")
    expected, _ = expected_lightmap(room, lightmaps.LIGHTMAP_UV, 32, 2, SESSION.result)
    values, is_float = read_image_file(str(exr))
    assert is_float
    np.testing.assert_allclose(values[..., :3], expected, rtol=1e-6, atol=1e-7)  # float32
    np.testing.assert_allclose(scenes.image_rgba(image)[..., :3], expected, rtol=1e-6,
                               atol=1e-7)
    values, is_float = read_image_file(str(png))
    assert not is_float
    np.testing.assert_array_equal(np.rint(values * 255).astype(np.uint8),
                                  core_lightmap.to_display_8bit(expected, -1.5))


def test_unsaved_blend_writes_to_the_temporary_folder():
    scenes.lamp_room().hirad.lightmap_resolution = 16
    set_settings(**FAST, lightmap_output_dir="//hirad_test_unsaved/")
    assert bpy.ops.hirad.solve() == {"FINISHED"}
    folder = os.path.join(lightmaps.UNSAVED_DIR, "hirad_test_unsaved")
    try:
        assert bpy.ops.hirad.bake_lightmaps() == {"FINISHED"}
        path = os.path.join(folder, "Room.exr")
        assert os.path.isfile(path)
        assert os.path.normpath(bpy.path.abspath(hirad_image("Room").filepath)) == path
    finally:
        for name in os.listdir(folder) if os.path.isdir(folder) else ():
            os.remove(os.path.join(folder, name))
        if os.path.isdir(folder):
            os.rmdir(folder)


def set_lamp(strength):
    bpy.data.materials["Lamp"].node_tree.nodes["Emission"].inputs["Strength"].default_value = \
        strength


def test_rebake_overwrites_only_hirad_images_and_files(tmp_path):
    room = scenes.lamp_room()
    room.hirad.lightmap_resolution = 32
    # The user's image under HiRad's name, another user image with its file in the output
    # folder, and an unrelated file there.
    squatter = scenes.image_from_rgb("hirad_Room", np.full((4, 4, 3), 0.25))
    wood = scenes.image_from_rgb("Wood", np.full((8, 8, 3), 0.5), float_buffer=False)
    wood.filepath_raw = str(tmp_path / "Wood.png")
    wood.file_format = "PNG"
    wood.save()
    (tmp_path / "notes.txt").write_text("mine")
    user_files = {name: (tmp_path / name).read_bytes() for name in ("Wood.png", "notes.txt")}
    squatter_pixels = scenes.image_rgba(squatter).copy()

    solve_and_bake(tmp_path, lightmap_margin=2)
    image = hirad_image("Room")
    assert image.name == "hirad_Room.001"  # the name was taken by the user's image
    first = scenes.image_rgba(image)[..., :3].copy()
    exr = tmp_path / "Room.exr"
    assert exr.is_file()

    set_lamp(10.0)  # twice the lamp: radiance is linear in emission
    solve_and_bake(tmp_path, lightmap_margin=2)
    assert lightmaps.find_lightmap_image("Room") == image  # the same data-block
    assert [i.name for i in bpy.data.images if lightmaps.IMAGE_MARK in i] == ["hirad_Room.001"]
    second = scenes.image_rgba(image)[..., :3]
    np.testing.assert_allclose(second, 2.0 * first, rtol=2e-2)
    np.testing.assert_allclose(read_image_file(str(exr))[0][..., :3], second, rtol=1e-6,
                               atol=1e-7)
    np.testing.assert_array_equal(scenes.image_rgba(squatter), squatter_pixels)
    assert lightmaps.IMAGE_MARK not in squatter and tuple(squatter.size) == (4, 4)
    assert {name: (tmp_path / name).read_bytes() for name in user_files} == user_files

    # A new size replaces HiRad's image and keeps its users (an Image Texture node).
    material = scenes.node_material("UsesLightmap")
    node = material.node_tree.nodes.new("ShaderNodeTexImage")
    node.image = image
    room.hirad.lightmap_resolution = 64
    assert bpy.ops.hirad.bake_lightmaps() == {"FINISHED"}
    image = hirad_image("Room")
    assert image.name == "hirad_Room.001" and tuple(image.size) == (64, 64)
    assert node.image == image
    assert [i.name for i in bpy.data.images if lightmaps.IMAGE_MARK in i] == ["hirad_Room.001"]
    assert tuple(read_image_file(str(exr))[0].shape) == (64, 64, 4)


def test_undo_after_bake_lightmaps(tmp_path):
    room = scenes.lamp_room()
    room.hirad.lightmap_resolution = 32
    room.data.uv_layers.new(name="UVMap")
    set_settings(**FAST, lightmap_output_dir=str(tmp_path), lightmap_margin=2)
    assert bpy.ops.hirad.solve() == {"FINISHED"}
    bpy.ops.ed.undo_push(message="solved")
    assert bpy.ops.hirad.bake_lightmaps("EXEC_DEFAULT", True) == {"FINISHED"}
    room = bpy.data.objects["Room"]
    assert lightmaps.LIGHTMAP_UV in room.data.uv_layers
    baked = scenes.image_rgba(hirad_image("Room")).copy()
    bpy.ops.ed.undo()
    room = bpy.data.objects["Room"]
    assert room.data.uv_layers.keys() == ["UVMap"]
    assert lightmaps.find_lightmap_image("Room") is None
    bpy.ops.ed.redo()
    room = bpy.data.objects["Room"]
    assert room.data.uv_layers.keys() == ["UVMap", lightmaps.LIGHTMAP_UV]
    np.testing.assert_array_equal(scenes.image_rgba(hirad_image("Room")), baked)


def test_faceless_object_is_a_clear_error(tmp_path):
    scenes.lamp_room()
    mesh = bpy.data.meshes.new("Dots")
    mesh.from_pydata([(0.5, 0.5, 0.5), (1.0, 1.0, 1.0)], [], [])
    dots = scenes.link(bpy.data.objects.new("Dots", mesh))
    set_settings(**FAST, lightmap_output_dir=str(tmp_path), lightmap_resolution=16)
    assert bpy.ops.hirad.solve() == {"FINISHED"}
    for obj in bpy.context.scene.objects:
        obj.select_set(obj == dots)
    with pytest.raises(RuntimeError, match="no lightmap baked: object 'Dots' has no faces"):
        bpy.ops.hirad.bake_lightmaps(selected_only=True)
    assert not [i for i in bpy.data.images if lightmaps.IMAGE_MARK in i]
    assert not os.listdir(tmp_path)
    assert bpy.ops.hirad.bake_lightmaps() == {"FINISHED"}  # every object: the room
    assert lightmaps.find_lightmap_image("Room") is not None
    assert lightmaps.find_lightmap_image("Dots") is None


def test_missing_picked_uv_map_is_a_clear_error(tmp_path):
    room = scenes.lamp_room()
    room.data.uv_layers.new(name="UVMap")
    room.hirad.lightmap_uv_map = "Nope"
    set_settings(**FAST, lightmap_output_dir=str(tmp_path), lightmap_resolution=16)
    assert bpy.ops.hirad.solve() == {"FINISHED"}
    with pytest.raises(RuntimeError, match="object 'Room': its lightmap UV map 'Nope' does "
                                           "not exist.*has: UVMap"):
        bpy.ops.hirad.bake_lightmaps()
    assert room.data.uv_layers.keys() == ["UVMap"]
    assert lightmaps.find_lightmap_image("Room") is None


def test_unwritable_output_folder_is_a_clear_error(tmp_path):
    scenes.lamp_room()
    (tmp_path / "taken").write_text("a file where the folder should be")
    set_settings(**FAST, lightmap_output_dir=str(tmp_path / "taken"), lightmap_resolution=16)
    assert bpy.ops.hirad.solve() == {"FINISHED"}
    with pytest.raises(RuntimeError, match="HiRad: cannot write the lightmaps: .*taken"):
        bpy.ops.hirad.bake_lightmaps()
    assert lightmaps.find_lightmap_image("Room") is None


def test_bake_needs_a_current_solution_and_object_mode(tmp_path):
    room = scenes.lamp_room()
    set_settings(**FAST, lightmap_output_dir=str(tmp_path), lightmap_resolution=16)
    with pytest.raises(RuntimeError, match="run HiRad Solve first"):
        bpy.ops.hirad.bake_lightmaps()
    assert bpy.ops.hirad.solve() == {"FINISHED"}
    x = room.data.vertices[0].co.x
    room.data.vertices[0].co.x = x - 0.1
    with pytest.raises(RuntimeError, match="geometry or materials changed"):
        bpy.ops.hirad.bake_lightmaps()
    assert lightmaps.LIGHTMAP_UV not in room.data.uv_layers
    room.data.vertices[0].co.x = x
    bpy.context.view_layer.objects.active = room
    bpy.ops.object.mode_set(mode="EDIT")
    with pytest.raises(RuntimeError, match="leave Edit Mode"):
        bpy.ops.hirad.bake_lightmaps()
    bpy.ops.object.mode_set(mode="OBJECT")
    assert bpy.ops.hirad.bake_lightmaps() == {"FINISHED"}


def test_picked_uv_map_is_used_as_it_is(tmp_path):
    """A planar UV map of the user's on a floor grid: texel (r, c) is the world point
    ((c + 0.5) / W, (r + 0.5) / H) scaled to the grid."""
    scenes.lamp_room()
    floor = scenes.grid_plane("Floor", size=1.0, cuts=4,
                              material=scenes.diffuse_material("Tile", (0.4, 0.4, 0.4)))
    floor.location = (1.0, 1.5, 0.01)  # on the room's floor, facing up into the room
    bpy.context.view_layer.update()
    layer = floor.data.uv_layers.new(name="Mine")
    layer.data.foreach_set("uv", (scenes.loop_positions(floor)[:, :2] + 0.5).ravel())
    mine = scenes.uv_values(floor.data, "Mine").copy()
    floor.hirad.lightmap_uv_map = "Mine"
    floor.hirad.lightmap_resolution = 16
    solve_and_bake(tmp_path, lightmap_resolution=16, lightmap_margin=1)
    assert floor.data.uv_layers.keys() == ["Mine"]
    np.testing.assert_array_equal(scenes.uv_values(floor.data, "Mine"), mine)
    rows, cols = np.meshgrid(np.arange(16), np.arange(16), indexing="ij")
    u, v = (cols.ravel() + 0.5) / 16, (rows.ravel() + 0.5) / 16
    points = np.column_stack([u - 0.5 + 1.0, v - 0.5 + 1.5, np.full(u.size, 0.01)])
    cells = np.minimum((u * 4).astype(int), 3) + 4 * np.minimum((v * 4).astype(int), 3)
    polygon_of_cell = {}
    for polygon in floor.data.polygons:  # the grid's polygon order is not row-major
        centre = scenes.uv_values(floor.data, "Mine")[list(polygon.loop_indices)].mean(axis=0)
        polygon_of_cell[int(centre[0] * 4) + 4 * int(centre[1] * 4)] = polygon.index
    ids = face_ids(floor, SESSION.result)[[polygon_of_cell[c] for c in cells]]
    expected = SESSION.result.solver.radiosity_at(ids, points).reshape(16, 16, 3)
    rgb = scenes.image_rgba(hirad_image("Floor"))[..., :3]
    np.testing.assert_allclose(rgb, expected, rtol=1e-5, atol=1e-7)


def test_instances_and_topology_modifiers_are_skipped(tmp_path):
    room = scenes.lamp_room()
    panel = scenes.tilted_panel()
    panel.modifiers.new("Subdivision", "SUBSURF")
    block = scenes.tilted_panel("Block", location=(0.5, 0.8, 0.6))
    collection = bpy.data.collections.new("Blocks")
    bpy.context.scene.collection.children.link(collection)
    bpy.context.scene.collection.objects.unlink(block)
    collection.objects.link(block)
    instance = scenes.link(bpy.data.objects.new("BlockInstance", None))
    instance.instance_type, instance.instance_collection = "COLLECTION", collection
    instance.location = (0.5, 0.5, 0.5)
    for obj in (room, panel, block):
        obj.hirad.lightmap_resolution = 16
    set_settings(**FAST, lightmap_output_dir=str(tmp_path))
    assert bpy.ops.hirad.solve() == {"FINISHED"}
    bake = lightmaps.bake_lightmaps(bpy.context, SESSION.result,
                                    lightmaps.LightmapOptions(output_dir=str(tmp_path)))
    assert sorted(item.object_name for item in bake.baked) == ["Block", "Room"]
    assert any("'Panel': its modifiers change the topology" in w for w in bake.warnings)
    assert lightmaps.LIGHTMAP_UV not in panel.data.uv_layers
    assert sorted(os.listdir(tmp_path)) == ["Block.exr", "Room.exr"]
    assert bake.texels == sum(
        int(core_lightmap.texel_samples(*own_triangles(obj, lightmaps.LIGHTMAP_UV,
                                                       SESSION.result), 16, 16).mask.sum())
        for obj in (room, block))


def test_overlapping_picked_uv_map_is_baked_with_a_warning(tmp_path):
    """Every face of the room on the whole [0, 1] square: 24 faces share each texel centre,
    so 23 x (covered texels) centres are covered again (texel_samples' count)."""
    room = scenes.lamp_room()
    layer = room.data.uv_layers.new(name="Stacked")
    square = np.array([(0, 0), (1, 0), (1, 1), (0, 1)], np.float32)
    layer.data.foreach_set("uv", np.tile(square, (len(room.data.polygons), 1)).ravel())
    room.hirad.lightmap_uv_map = "Stacked"
    room.hirad.lightmap_resolution = 16
    set_settings(**FAST)
    assert bpy.ops.hirad.solve() == {"FINISHED"}
    bake = lightmaps.bake_lightmaps(bpy.context, SESSION.result, lightmaps.LightmapOptions(
        output_dir=str(tmp_path), save_exr=False))
    [item] = bake.baked
    assert item.texels == 16 * 16 and item.overlapping == 23 * 16 * 16
    assert any("'Stacked' has overlapping islands" in w for w in bake.warnings)
    assert hirad_image("Room").source == "GENERATED" and not os.listdir(tmp_path)
