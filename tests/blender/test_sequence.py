"""hirad.bake_sequence: animated lights read per frame, frames against a naive solve
of the same frame, chunks against one run, files per frame, playback through the created
material, vertex-colour caches, cancel.

The scene: a 2 x 3 x 2.5 room (walls cut once, 24 faces) lit by an area light whose energy is
keyframed, and a stencil on the floor whose location and strength are keyframed. Medium
quality (bf_epsilon 3e-3, as the dynamic-light tests) and 32 x 32 lightmaps keep it quick.
"""

import filecmp
import os

import bpy
import numpy as np
import pytest
from hirad.blender import lightmaps, ops_sequence, paint_read
from hirad.core import scene_data
from hirad.core.lightmap import srgb_decode
from hirad.core import lightmap as core_lightmap
from hirad.core import sequence as core_sequence

import scenes
import ui_driver
from hirad.blender.session import SESSION

RESOLUTION = 32
FRAMES = (1, 4)


def animated_room():
    materials = {"floor": scenes.diffuse_material("Floor", (0.6, 0.55, 0.5)),
                 "x-": scenes.diffuse_material("Red", (0.7, 0.15, 0.1))}
    room = scenes.box_room("Room", (2.0, 3.0, 2.5), materials, subdivide=1)
    lamp = scenes.area_light("Lamp", size=0.6, energy=40.0, location=(1.0, 1.5, 2.4))
    lamp.data.keyframe_insert("energy", frame=1)
    lamp.data.energy = 160.0
    lamp.data.keyframe_insert("energy", frame=4)
    patch = scenes.quad_object("Patch", [(0.2, 0.2, 0.0005), (0.7, 0.2, 0.0005),
                                         (0.7, 0.8, 0.0005), (0.2, 0.8, 0.0005)])
    patch.hirad.is_stencil = True
    patch.hirad.stencil_color = (1.0, 0.9, 0.7)
    patch.hirad.stencil_strength = 6.0
    patch.keyframe_insert("location", frame=1)
    patch.keyframe_insert("hirad.stencil_strength", frame=1)
    patch.location = (0.9, 1.6, 0.0)
    patch.hirad.stencil_strength = 3.0
    patch.keyframe_insert("location", frame=4)
    patch.keyframe_insert("hirad.stencil_strength", frame=4)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = FRAMES
    scene.frame_set(1)
    props = scene.hirad
    props.quality = "MEDIUM"  # bf_epsilon 3e-3: the dynamic-light tests' setting
    props.lightmap_resolution = RESOLUTION
    return room, lamp, patch


def exr_rgb(path):
    """(H, W, 3) float32 pixels of an EXR file."""
    image = bpy.data.images.load(path, check_existing=False)
    try:
        pixels = np.empty(len(image.pixels), np.float32)
        image.pixels.foreach_get(pixels)
        return pixels.reshape(image.size[1], image.size[0], 4)[..., :3].copy()
    finally:
        bpy.data.images.remove(image)


def rel_l2(a, b):
    return float(np.sqrt(np.sum((a - b) ** 2) / np.sum(b ** 2)))


def bake(directory, **kwargs):
    kwargs.setdefault("frame_start", FRAMES[0])
    kwargs.setdefault("frame_end", FRAMES[1])
    assert bpy.ops.hirad.bake_sequence(directory=str(directory), **kwargs) == {"FINISHED"}
    return ops_sequence.LAST_SEQUENCE


def files_of(directory, name="Room", extension="exr"):
    folder = os.path.join(str(directory), name)
    return sorted(os.listdir(folder)) if os.path.isdir(folder) else []


def test_stencil_and_light_properties_are_animatable():
    _room, lamp, patch = animated_room()
    values = {}
    for frame in (1, 4):
        bpy.context.scene.frame_set(frame)
        values[frame] = (patch.hirad.stencil_strength, lamp.data.energy, tuple(patch.location))
    assert values[1][:2] == pytest.approx((6.0, 40.0))
    assert values[4][:2] == pytest.approx((3.0, 160.0))
    assert values[4][2] == pytest.approx((0.9, 1.6, 0.0))
    for name in ("emit_strength", "stencil_color", "stencil_strength"):
        assert patch.hirad.bl_rna.properties[name].is_animatable


def test_a_driven_strength_reaches_the_frames_lights():
    # A driver (a simple expression: no Python needed) on the stencil's strength and one on
    # the lamp's energy: what FrameReader reads at frames 2 and 4 scales with the frame.
    _room, lamp, patch = animated_room()
    patch.animation_data_clear()
    lamp.data.animation_data_clear()
    for owner, path in ((patch, "hirad.stencil_strength"), (lamp.data, "energy")):
        driver = owner.driver_add(path).driver
        driver.type = "SCRIPTED"
        driver.expression = "frame * 10"
    reader = ops_sequence.FrameReader(bpy.context)
    emitted = {}
    for frame in (2, 4):
        inputs = reader(frame)
        reader.exported = inputs.payload
        emitted[frame] = {light.source or light.kind: light.emission for light in inputs.lights}
    assert set(emitted[2]) == {"stencil", "area light"}
    for source in ("stencil", "area light"):
        np.testing.assert_allclose(emitted[4][source], 2.0 * emitted[2][source], rtol=1e-12)
    # The stencil's emission is its colour x the driven strength (20 at frame 2).
    np.testing.assert_allclose(emitted[2]["stencil"], np.array([1.0, 0.9, 0.7]) * 20.0,
                               rtol=1e-6)


def face_radiosities(frames, method, directory, sequence_start=None):
    """{frame: (F, 3) face radiosity} of a SequenceBake run (the operator's own loop), the
    run's records, and the face areas (scene units^2)."""
    run = ops_sequence.SequenceBake(bpy.context, core_sequence.FrameRange(*frames), method,
                                    "LIGHTMAPS", str(directory), sequence_start)
    values = {}
    for _done, _total, record in run.frames():
        values[record.frame] = run.runner.solver.face_radiosity().copy()
    exported = run.reader.exported
    run.finish()
    areas = scene_data.face_areas(exported.vertices, exported.face_sizes, exported.face_indices)
    return values, run.runner.records, areas


def face_error(a, b, areas):
    """Area-weighted relative L2 between (F, 3) face radiosities (tests/python/test_dynamic)."""
    return float(np.sqrt(np.sum(areas[:, None] * (a - b) ** 2)
                         / np.sum(areas[:, None] * b ** 2)))


# Bounds: the dynamic-light tests' (tests/python/test_dynamic.py, test_update_lights.py: AR
# within 2%, FE within 5% of naive, area-weighted face error). Each frame is one update from
# the previous frame's state.
@pytest.mark.parametrize("method, bound", [("AR", 0.02), ("FE", 0.05)])
def test_every_frame_matches_a_naive_solve_of_that_frame(tmp_path, method, bound):
    animated_room()
    got, records, areas = face_radiosities(FRAMES, method, tmp_path / method)
    assert [r.frame for r in records] == [1, 2, 3, 4]
    assert [r.method for r in records] == ["naive", method.lower(), method.lower(),
                                          method.lower()]
    # Later frames move the stencil (removals and additions) and change the lamp's emission.
    assert records[1].changed >= 1 and records[1].removed >= 1 and records[1].added >= 1
    assert files_of(tmp_path / method) == ["0001.exr", "0002.exr", "0003.exr", "0004.exr"]
    for frame in range(1, 5):
        naive_dir = tmp_path / f"naive{frame}"
        want, naive_records, _ = face_radiosities((frame, frame), "NAIVE", naive_dir)
        assert naive_records[0].resolved
        err = face_error(got[frame], want[frame], areas)
        texels = rel_l2(*(exr_rgb(core_sequence.frame_path(str(d), "Room", frame, "exr"))
                          for d in (tmp_path / method, naive_dir)))
        print(f"{method} frame {frame}: face error vs naive {err:.4f}, lightmap texels "
              f"{texels:.4f}")
        assert err < (1e-9 if frame == 1 else bound)
        if frame == 1:
            assert texels == 0.0  # the same solve, the same file
    for a, b in zip(range(1, 4), range(2, 5)):  # the lamp brightens, the patch moves
        assert face_error(got[a], got[b], areas) > 0.05


def test_area_light_as_solver_light_equals_hirad_solve(tmp_path):
    # In a sequence an area light is a light over its zero-emission patch; a naive solve of
    # that is hirad.solve's solution with the patch emitting the same radiance. The two refine
    # differently (naive cuts the lit face along the light's outline), so they agree to the
    # discretisation, not bit for bit.
    _room, _lamp, patch = animated_room()
    patch.hirad.stencil_strength = 0.0
    patch.keyframe_insert("hirad.stencil_strength", frame=1)
    patch.keyframe_insert("hirad.stencil_strength", frame=4)
    got, records, areas = face_radiosities((2, 2), "NAIVE", tmp_path)
    assert records[0].lights == 1  # the lamp, a polygon light over its patch
    bpy.context.scene.frame_set(2)
    bpy.context.scene.hirad.paint_on_solve = False
    assert bpy.ops.hirad.solve() == {"FINISHED"}
    want = SESSION.result.solver.face_radiosity()
    assert SESSION.result.solver.lights() == []
    lamp_face = [k for k, s in enumerate(SESSION.result.exported.sources)
                 if s.kind == "AREA_LIGHT"]
    assert len(lamp_face) == 1
    err = face_error(got[2], want, areas)
    print("area light as a light vs as emission: face error", err)
    # Bound: the solver's own spread between two valid meshes of one scene, measured 0.2%;
    # 1% is far below the lamp's own change over the sequence (energy x4).
    assert err < 0.01


def test_chunks_write_the_same_files_as_one_run(tmp_path):
    animated_room()
    bake(tmp_path / "one", method="AR")
    bake(tmp_path / "chunks", method="AR", frame_start=1, frame_end=2)
    run = bake(tmp_path / "chunks", method="AR", frame_start=3, frame_end=4,
               use_sequence_start=True, sequence_start=1)
    assert [(r.frame, r.written) for r in run["records"]] == \
        [(1, False), (2, False), (3, True), (4, True)]
    names = files_of(tmp_path / "one")
    assert names == files_of(tmp_path / "chunks") and len(names) == 4
    for name in names:
        a, b = (os.path.join(str(tmp_path / d), "Room", name) for d in ("one", "chunks"))
        assert filecmp.cmp(a, b, shallow=False), name  # byte for byte
    # Without the replay, frame 4 of a chunk starting at 3 differs from the single run's.
    bake(tmp_path / "alone", method="AR", frame_start=3, frame_end=4)
    a, b = (exr_rgb(os.path.join(str(tmp_path / d), "Room", "0004.exr"))
            for d in ("one", "alone"))
    assert not np.array_equal(a, b)


def test_playback_material_shows_file_n_at_frame_n(tmp_path):
    room, _lamp, _patch = animated_room()
    user_material = room.data.materials[0]
    bake(tmp_path, method="FE")
    material = room.material_slots[0].material
    assert material.name == "HiRad Sequence Room"
    assert all(slot.material == material for slot in room.material_slots)
    node = next(n for n in material.node_tree.nodes if n.type == "TEX_IMAGE")
    image = node.image
    assert image.source == "SEQUENCE"
    user = node.image_user
    assert (user.frame_start, user.frame_offset, user.frame_duration) == (1, 0, 4)
    assert user.use_auto_refresh
    uv = next(n for n in material.node_tree.nodes if n.type == "UVMAP")
    assert uv.uv_map == "hirad_lightmap"
    assert bpy.context.scene.hirad.preview_active
    for frame in (1, 3, 4):
        bpy.context.scene.frame_set(frame)
        # The depsgraph's copy of the material is what renders and draws: its Image User
        # follows the frame (auto refresh).
        evaluated = material.evaluated_get(bpy.context.evaluated_depsgraph_get())
        shown_user = evaluated.node_tree.nodes[node.name].image_user
        assert shown_user.frame_current == frame
        shown = bpy.path.abspath(image.filepath_from_user(image_user=shown_user))
        assert os.path.samefile(shown, core_sequence.frame_path(str(tmp_path), "Room", frame,
                                                                "exr"))
    # Through a render: the sequence at frame 3 renders as the still file 0003.exr does.
    at_3 = _render(3)
    still = bpy.data.images.load(os.path.join(str(tmp_path), "Room", "0003.exr"))
    node.image = still
    still_3 = _render(3)
    node.image = image
    at_1 = _render(1)
    np.testing.assert_array_equal(at_3, still_3)
    assert rel_l2(at_1, at_3) > 0.05
    # hirad.preview off gives the user's materials back and removes the sequence material.
    assert bpy.ops.hirad.preview() == {"FINISHED"}
    assert [slot.material for slot in room.material_slots] == [user_material,
                                                              room.data.materials[1]]
    assert "HiRad Sequence Room" not in bpy.data.materials


def _render(frame):
    """A 12 x 12 Cycles render (1 sample, seed fixed) of the floor from above, linear."""
    scene = bpy.context.scene
    if scene.camera is None:
        camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
        scene.collection.objects.link(camera)
        camera.location, camera.rotation_euler = (1.0, 1.5, 2.2), (0.0, 0.0, 0.0)
        camera.data.type = "ORTHO"
        camera.data.ortho_scale = 1.8
        scene.camera = camera
    scene.render.engine = "CYCLES"
    scene.cycles.samples = 1
    scene.cycles.seed = 0
    scene.cycles.use_denoising = False
    scene.cycles.device = "CPU"
    scene.render.resolution_x = scene.render.resolution_y = 12
    scene.render.resolution_percentage = 100
    scene.view_settings.view_transform = "Standard"
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.frame_set(frame)
    path = os.path.join(bpy.app.tempdir, f"render_{frame}.exr")
    scene.render.filepath = path
    bpy.ops.render.render(write_still=True)
    return exr_rgb(path)


def test_frame_step_holds_each_bake(tmp_path):
    animated_room()
    run = bake(tmp_path, method="FE", frame_start=1, frame_end=4, frame_step=2)
    assert [r.frame for r in run["records"]] == [1, 3]
    folder = os.path.join(str(tmp_path), "Room")
    assert files_of(tmp_path) == ["0001.exr", "0002.exr", "0003.exr", "0004.exr"]
    assert filecmp.cmp(os.path.join(folder, "0001.exr"), os.path.join(folder, "0002.exr"),
                       shallow=False)
    assert filecmp.cmp(os.path.join(folder, "0003.exr"), os.path.join(folder, "0004.exr"),
                       shallow=False)
    assert not filecmp.cmp(os.path.join(folder, "0001.exr"), os.path.join(folder, "0003.exr"),
                           shallow=False)


def test_vertex_colors_play_back_through_the_frame_handler(tmp_path):
    room, _lamp, _patch = animated_room()
    bake(tmp_path, method="FE", target="VERTEX_COLORS")
    assert files_of(tmp_path) == ["0001.npy", "0002.npy", "0003.npy", "0004.npy"]
    cached = {f: np.load(core_sequence.frame_path(str(tmp_path), "Room", f, "npy"))
              for f in range(1, 5)}
    assert rel_l2(cached[1], cached[4]) > 0.05
    for frame in (2, 4, 1):
        bpy.context.scene.frame_set(frame)
        values = scenes.color_attribute_values(room.data, "hirad_radiosity")[:, :3]
        np.testing.assert_array_equal(values, cached[frame])


def test_an_area_light_that_moves_is_solved_again(tmp_path):
    _room, lamp, _patch = animated_room()
    lamp.keyframe_insert("location", frame=2)
    lamp.location = (0.8, 1.2, 2.4)
    lamp.keyframe_insert("location", frame=3)
    run = bake(tmp_path, method="FE")
    assert [r.resolved for r in run["records"]] == [True, False, True, False]
    assert any("frame 3: geometry, materials or an area light" in w for w in run["warnings"])
    # The re-solved frame is a naive solve of that frame.
    naive = bake(tmp_path / "naive", method="NAIVE", frame_start=3, frame_end=3)
    assert naive["records"][0].resolved
    got = exr_rgb(core_sequence.frame_path(str(tmp_path), "Room", 3, "exr"))
    want = exr_rgb(core_sequence.frame_path(str(tmp_path / "naive"), "Room", 3, "exr"))
    assert rel_l2(got, want) < 1e-6


def test_cancel_keeps_the_files_so_far_and_the_scene(tmp_path):
    room, _lamp, _patch = animated_room()
    bpy.context.scene.frame_set(2)
    materials = [slot.material for slot in room.material_slots]
    run = ops_sequence.SequenceBake(bpy.context, core_sequence.FrameRange(1, 4), "fe",
                                    "LIGHTMAPS", str(tmp_path))
    steps = run.frames()
    next(steps)
    next(steps)
    run.abort()  # what Esc does between two frames
    assert files_of(tmp_path) == ["0001.exr", "0002.exr"]
    assert bpy.context.scene.frame_current == 2
    assert [slot.material for slot in room.material_slots] == materials
    assert not room.hirad.preview_active
    assert not any(m.name.startswith("HiRad Sequence") for m in bpy.data.materials)
    assert not any(s.name.startswith("hirad_sequence") for s in bpy.data.scenes)
    assert not any(i.name.startswith("hirad_sequence_scratch") for i in bpy.data.images)
    # The operator's own cancel path reports and returns CANCELLED on bad input.
    with pytest.raises(RuntimeError, match="frame end 0 is before frame start 1"):
        bpy.ops.hirad.bake_sequence(frame_start=1, frame_end=0, directory=str(tmp_path))


def test_mask_image_sequence_reads_the_frame_file(tmp_path):
    # Three mask files mask_0001..0003.exr: a bright left half, middle, right half.
    frames = {}
    for frame in (1, 2, 3):
        rgb = np.zeros((8, 8, 3), np.float32)
        rgb[:, 2 * (frame - 1):2 * (frame - 1) + 3] = frame
        image = scenes.image_from_rgb(f"m{frame}", rgb)
        path = os.path.join(str(tmp_path), f"mask_{frame:04d}.exr")
        with lightmaps.output_scene() as settings:  # float32 EXR as is (not Image.save)
            lightmaps.save_exr(image, path, path, settings)
        bpy.data.images.remove(image)
        frames[frame] = rgb
    image = bpy.data.images.load(os.path.join(str(tmp_path), "mask_0001.exr"))
    image.source = "SEQUENCE"
    for frame in (1, 2, 3):
        pixels = paint_read.mask_pixels("Wall", image, frame)
        np.testing.assert_allclose(pixels, frames[frame], rtol=0, atol=1e-6)
    # Without an Image Texture node, file N is scene frame N: past the files is an error.
    with pytest.raises(paint_read.PaintError, match="no file for frame 7"):
        paint_read.mask_pixels("Wall", image, 7)
    # With one, its Image User decides (Blender's rule): duration 3 holds the last file, an
    # offset shifts the files.
    material = scenes.node_material("MaskShown")
    node = material.node_tree.nodes.new("ShaderNodeTexImage")
    node.image = image
    node.image_user.frame_start, node.image_user.frame_duration = 1, 3
    np.testing.assert_allclose(paint_read.mask_pixels("Wall", image, 7), frames[3], rtol=1e-3,
                               atol=1e-6)
    node.image_user.frame_start, node.image_user.frame_offset = 10, 1
    np.testing.assert_allclose(paint_read.mask_pixels("Wall", image, 10), frames[2], rtol=1e-3,
                               atol=1e-6)


def write_png_movie(tmp_path, frames):
    """A lossless movie (QuickTime, PNG codec, through a scratch scene's sequencer) of the
    byte images frames[k] (H, W, 3) in [0, 1], k = 1..n; returns its path."""
    scene = bpy.data.scenes.new("movie_writer")
    names = []
    for k, rgb in frames.items():
        image = scenes.image_from_rgb(f"frame{k}", rgb, float_buffer=False)
        image.filepath_raw = os.path.join(str(tmp_path), f"frame_{k:04d}.png")
        image.file_format = "PNG"
        image.save()
        names.append(os.path.basename(image.filepath_raw))
        bpy.data.images.remove(image)
    editor = scene.sequence_editor_create()
    # SequenceEditor.sequences is `strips` since Blender 4.4 (`sequences` went in 5.0).
    strips = editor.strips if bpy.app.version >= (4, 4, 0) else editor.sequences
    strip = strips.new_image(
        "frames", os.path.join(str(tmp_path), names[0]), 1, 1)
    for n in names[1:]:
        strip.elements.append(n)
    height, width = next(iter(frames.values())).shape[:2]
    r = scene.render
    r.resolution_x, r.resolution_y, r.resolution_percentage = width, height, 100
    scene.frame_start, scene.frame_end = 1, len(frames)
    r.use_sequencer = True
    r.engine = "BLENDER_WORKBENCH"  # the strip is the whole image: no 3D render (no EEVEE)
    r.dither_intensity = 0.0  # the bytes as painted
    scene.view_settings.view_transform = "Standard"
    if hasattr(r.image_settings, "media_type"):  # 5.0: a video is its own media type
        r.image_settings.media_type = "VIDEO"
    r.image_settings.file_format = "FFMPEG"
    r.ffmpeg.format, r.ffmpeg.codec = "QUICKTIME", "PNG"
    r.filepath = os.path.join(str(tmp_path), "mask_")
    with bpy.context.temp_override(scene=scene):
        bpy.ops.render.render(animation=True)
    bpy.data.scenes.remove(scene)
    movies = [f for f in os.listdir(str(tmp_path)) if f.startswith("mask_")]
    assert len(movies) == 1
    return os.path.join(str(tmp_path), movies[0])


def test_mask_movie_reads_the_frame(tmp_path):
    # A movie of three frames, a bright band moving right (byte values 0.5: linear 0.214 once
    # decoded from sRGB, as a still byte mask reads): frame N of the scene shows movie frame N
    # without an Image Texture node, and the node's Image User shifts it (Blender's rule).
    frames = {}
    for k in (1, 2, 3):
        rgb = np.zeros((32, 64, 3), np.float32)  # ffmpeg wants more than a few pixels
        rgb[:, 16 * (k - 1):16 * k + 8] = 0.5
        frames[k] = rgb
    movie = bpy.data.images.load(write_png_movie(tmp_path, frames))
    assert movie.source == "MOVIE" and movie.frame_duration == 3
    linear = {k: srgb_decode(rgb) for k, rgb in frames.items()}
    for k in (1, 2, 3):
        pixels = paint_read.mask_pixels("Wall", movie, k)
        assert pixels.shape == (32, 64, 3)
        np.testing.assert_allclose(pixels, linear[k], rtol=0, atol=2e-3)
    material = scenes.node_material("MovieShown")
    node = material.node_tree.nodes.new("ShaderNodeTexImage")
    node.image = movie
    node.image_user.frame_start, node.image_user.frame_duration = 10, 3
    np.testing.assert_allclose(paint_read.mask_pixels("Wall", movie, 11), linear[2], rtol=0,
                               atol=2e-3)
    # The reader's scratch scene is gone again.
    assert not any(s.name.startswith("hirad_movie_reader") for s in bpy.data.scenes)


MODAL_DRIVER = r"""
from hirad.blender import ops_sequence
import test_sequence

report = {"progress": []}
state = {"step": 0}



def invoke(directory, end):
    with bpy.context.temp_override(**view3d()):
        return sorted(bpy.ops.hirad.bake_sequence("INVOKE_DEFAULT", frame_start=1,
                                                  frame_end=end, method="FE",
                                                  directory=directory))



def advance():
    step, running = state["step"], ops_sequence.RUNNING["bake"]
    if step == 0:
        for obj in list(bpy.data.objects):  # the startup file's cube, light and camera
            bpy.data.objects.remove(obj)
        room, _lamp, _patch = test_sequence.animated_room()
        bpy.context.scene.frame_set(2)
        report["materials"] = [s.material.name for s in room.material_slots]
        report["first"] = invoke(os.path.join(TMP, "whole"), 4)
        state["step"] = 1
    elif step == 1 and running is not None:
        report["progress"].append(len(running.runner.records))
    elif step == 1:
        room = bpy.data.objects["Room"]
        report["after_whole"] = [s.material.name for s in room.material_slots]
        report["whole_files"] = sorted(os.listdir(os.path.join(TMP, "whole", "Room")))
        report["frame_after_whole"] = bpy.context.scene.frame_current
        bpy.ops.hirad.preview()  # restores the user's materials
        report["second"] = invoke(os.path.join(TMP, "cut"), 40)
        state["step"] = 2
    elif step == 2 and running is not None and len(running.runner.records) >= 2:
        running.cancel_requested = True  # what Esc does in modal()
        state["step"] = 3
    elif step == 3 and running is None:
        room = bpy.data.objects["Room"]
        report["after_cancel"] = [s.material.name for s in room.material_slots]
        report["cut_files"] = sorted(os.listdir(os.path.join(TMP, "cut", "Room")))
        report["cancelled"] = ops_sequence.LAST_SEQUENCE["cancelled"]
        report["frame_after_cancel"] = bpy.context.scene.frame_current
        finish()
        return "done"


run_steps(advance, 0.02)
"""


@ui_driver.needs_xvfb
def test_modal_bake_progress_and_cancel(tmp_path):
    # From the UI the operator runs modal, a frame per timer tick; cancelling (Esc) between
    # two frames keeps the files so far and leaves the materials and the frame as they were.
    report = ui_driver.run(tmp_path, MODAL_DRIVER, TMP=str(tmp_path))
    assert report["first"] == ["RUNNING_MODAL"] and report["second"] == ["RUNNING_MODAL"]
    progress = report["progress"]
    assert progress == sorted(progress) and progress[-1] <= 4
    assert report["whole_files"] == ["0001.exr", "0002.exr", "0003.exr", "0004.exr"]
    assert report["after_whole"] == ["HiRad Sequence Room"] * 2
    assert report["frame_after_whole"] == 2
    assert report["cancelled"]
    cut = report["cut_files"]
    assert 2 <= len(cut) < 40 and cut == [f"{f:04d}.exr" for f in range(1, len(cut) + 1)]
    assert report["after_cancel"] == report["materials"] == ["Floor", "Red"]
    assert report["frame_after_cancel"] == 2


def test_the_sun_patch_follows_the_sun_frame_by_frame(tmp_path):
    # test_sun's room (a window hole marked as an opening, a Sun lamp) with the lamp's rotation
    # keyframed from S1 to S2: at every frame the floor is lit where the window's image along
    # that frame's sun direction lies (test_sun's analytic direct part rho S cos(theta) / pi),
    # each frame's files differ, and every frame matches a naive solve of it (FE's bound).
    import test_sun

    lamp = test_sun.window_room(test_sun.S1)
    lamp.keyframe_insert("rotation_euler", frame=1)
    test_sun.aim(lamp, test_sun.S2)
    lamp.keyframe_insert("rotation_euler", frame=3)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, 3
    scene.hirad.lightmap_resolution = RESOLUTION
    run = ops_sequence.SequenceBake(bpy.context, core_sequence.FrameRange(1, 3), "fe",
                                    "LIGHTMAPS", str(tmp_path))
    got, directions = {}, {}
    for _done, _total, record in run.frames():
        solver = run.runner.solver
        exported = run.reader.exported
        floor = int(exported.chunk_faces[scene_data.chunk_of(exported, "Floor")])
        s = np.array(lamp.matrix_world.col[2][:3])
        directions[record.frame] = s
        centre = test_sun.image_centroid(s)
        lit, shade = solver.radiosity_at(np.full(2, floor), np.array(
            [[centre[0], centre[1], 0.0], [3.7, 0.3, 0.0]]))
        excess = (lit - shade) / test_sun.direct(s)
        print(f"frame {record.frame}: sun {np.round(s, 3)}, lit - shade over the analytic "
              f"direct part {np.round(excess, 4)}")
        np.testing.assert_allclose(excess, 1.0, atol=0.02)  # measured 0.2-0.6%
        got[record.frame] = solver.face_radiosity().copy()
    areas = scene_data.face_areas(exported.vertices, exported.face_sizes, exported.face_indices)
    run.finish()
    assert np.degrees(np.arccos(directions[1] @ directions[3])) > 10.0  # the sun moved
    names = files_of(tmp_path, "Floor")
    assert names == ["0001.exr", "0002.exr", "0003.exr"]
    floor_maps = [exr_rgb(os.path.join(str(tmp_path), "Floor", n)) for n in names]
    for a, b in zip(floor_maps, floor_maps[1:]):
        assert rel_l2(a, b) > 0.05  # the patch moved across the floor
    for frame in (2, 3):
        want, _, _ = face_radiosities((frame, frame), "NAIVE", tmp_path / f"naive{frame}")
        err = face_error(got[frame], want[frame], areas)
        print(f"sun frame {frame}: FE face error vs naive {err:.4f}")
        assert err < 0.05


def test_undo_gives_back_the_materials_and_keeps_the_files(tmp_path):
    # bpy.ops.x.y('EXEC_DEFAULT', True) pushes the undo step a user's click would
    # (tests/blender/test_undo_preview.py): undo takes the playback material off again, the
    # user's materials are back and HiRad's files stay (undo is about the .blend's data).
    room, _lamp, _patch = animated_room()
    bpy.ops.ed.undo_push(message="scene")
    before = [slot.material.name for slot in room.material_slots]
    assert bpy.ops.hirad.bake_sequence("EXEC_DEFAULT", True, frame_start=1, frame_end=2,
                                       method="FE", directory=str(tmp_path)) == {"FINISHED"}
    room = bpy.data.objects["Room"]
    assert [slot.material.name for slot in room.material_slots] == ["HiRad Sequence Room"] * 2
    bpy.ops.ed.undo()
    room = bpy.data.objects["Room"]
    assert [slot.material.name for slot in room.material_slots] == before
    assert not room.hirad.preview_active
    assert "hirad_lightmap" not in room.data.uv_layers  # the UV map was the bake's too
    assert files_of(tmp_path) == ["0001.exr", "0002.exr"]
    bpy.ops.ed.redo()
    room = bpy.data.objects["Room"]
    assert [slot.material.name for slot in room.material_slots] == ["HiRad Sequence Room"] * 2


def test_files_hold_the_solvers_radiance(tmp_path):
    # float32 files hold the writer's texel values exactly (no colour transform on the way:
    # save_render under the Standard view): its prepared lightmap, which on the run's first
    # frame is a lightmap bake of that solution (to float rounding); half-float files hold
    # them to half's precision (2^-11 relative).
    animated_room()
    run = ops_sequence.SequenceBake(bpy.context, core_sequence.FrameRange(2, 2), "fe",
                                    "LIGHTMAPS", str(tmp_path / "f32"), half_float=False)
    for _ in run.frames():
        solver, exported = run.runner.solver, run.reader.exported
        samples = run.writer._texels(exported)["Room"][0]
        want = run.writer._prepared(solver, "Room", samples).values().astype(np.float32)
        baked = core_lightmap.bake(solver, samples)[samples.row, samples.col]
    run.finish()
    np.testing.assert_allclose(want, baked, rtol=1e-5, atol=1e-7 * baked.max())
    full = exr_rgb(core_sequence.frame_path(str(tmp_path / "f32"), "Room", 2, "exr"))
    np.testing.assert_array_equal(full.reshape(-1, 3)[samples.texel], want)
    bake(tmp_path / "f16", method="FE", frame_start=2, frame_end=2)
    half = exr_rgb(core_sequence.frame_path(str(tmp_path / "f16"), "Room", 2, "exr"))
    rel = np.abs(half - full) / np.maximum(np.abs(full), 1e-30)
    assert 0.0 < rel.max() <= 2.0 ** -11
