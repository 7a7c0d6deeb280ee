"""`hirad.bake_sequence`: lightmap (or vertex-colour) sequences over an animation.

    bpy.ops.hirad.bake_sequence(frame_start=1, frame_end=240, frame_step=1, method='AR',
                                target='LIGHTMAPS', directory='//hirad/')

What is read at each frame (`scene.frame_set`, then the evaluated depsgraph), i.e. what may be
animated: the painted lights of paint_read (vertex paint `hirad_emit` x `emit_strength`,
masks `emit_mask` x `emit_strength` - an image sequence mask shows the file of the frame, see
paint_read.mask_pixels -, stencils: their evaluated transform, shape and
`stencil_color` x `stencil_strength`), the sun when the add-on reads one there, and area
lights: in a sequence an area light is a solver light over its whole patch (the export puts
the patch in with zero emission, `export_scene(area_lights_as_lights=True)`), so a keyframed or
driven colour, energy or size-free change is an emission change (set_light_emission), also
from or to energy 0. Keyframes and drivers of every one of these properties work: they are
plain RNA properties evaluated by frame_set.

What needs a new solve: geometry, materials, and an area light's place, size or shape (its
patch is geometry). The export's content hash is compared at every frame; when it changed the
sequence builds a new solver at that frame (one full solve, NAIVE) and goes on incrementally
from there, and says so in a warning ("frame N: geometry, materials or an area light changed:
solved again"). Nothing is silently wrong, only slower.

The loop is core.sequence.SequenceRunner: the first frame is one full solve with that frame's
lights (NAIVE), each later frame an incremental update from the previous one by AR or FE
(one LightSync.sync: removals, emission changes, additions in one edit_lights call); 'NAIVE'
re-solves every frame (the reference). A chunk (`sequence_start` before `frame_start`)
replays the updates from the sequence's first frame without writing, so it writes the files a
single run writes (core/sequence.py).

Files (HiRad's own, under the output folder only): LIGHTMAPS writes OpenEXR (ZIP), half
float by default (`half_float`: relative precision 4.9e-4; 13 ms per 256^2 map against 32 ms
for float32, files 8 times smaller), `<directory>/<object>/####.exr` (scene frame numbers),
through one scratch float image per lightmap size and `Image.save_render` (Image.save alters
floats on 3.4). What is fixed over a sequence is computed once per object and solver: the
texel rasterisation, the dilation's gathers (core.sequence.DilationPlan) and which faces
reflect nothing (a face of reflectance 0 without a light is its emission everywhere: one probe
for all its texels); each frame only samples the solver, gathers the margins and saves. With
frame_step > 1 the frames in between are hard links to the last baked frame (up to
frame_end), so playback holds each bake. At the end each object gets a material
"HiRad Sequence <object>" (UV Map -> Image Texture of an image whose source is SEQUENCE, Image
User frame_start/offset/duration set so scene frame F shows file F, auto refresh on ->
Emission), put on its slots the way hirad.preview does (preview.apply_preview records the
user's slots; hirad.preview toggled off restores them and removes these materials).
VERTEX_COLORS writes `<directory>/<object>/####.npy` ((L, 3) float32 corner radiance, as
hirad_radiosity holds it); an attribute has no keyframes, so a frame_change_post handler
(`load_vertex_color_frame`, registered here, persistent) writes the cached frame into
`hirad_radiosity` when the frame changes (playback and F12 animation renders; use Render >
Lock Interface when rendering). Frames outside the baked range hold the nearest baked frame.

UI: modal, one frame per timer tick, the window manager's progress bar and the status bar
("frame i / n"); Esc cancels between two frames: the files written so far stay, the scene
goes back to its frame and no material is changed. In `blender -b` (timers never fire) and
with EXEC_DEFAULT it runs synchronously. The session's solution is not touched (the sequence
owns its solvers); the undo step covers the materials and the attribute.
"""

from __future__ import annotations

import dataclasses
import os
import shutil
import time
import types
from typing import Dict, List, Optional

import bpy
import numpy as np
from bpy.app.handlers import persistent
from bpy.props import BoolProperty, EnumProperty, IntProperty, StringProperty

from ..core import lightmap as core_lightmap
from ..core import scene_data
from ..core import sequence as core_sequence
from ..core.lights import KIND_POLYGON, DesiredLight
from ..core.scene_data import SceneError
from . import bake, export, lightmaps, ops_lightmaps, paint_read, preview, properties, session
from .operators import UNDO, _report_warnings, guarded

TARGET_ITEMS = [
    ("LIGHTMAPS", "Lightmaps", "OpenEXR image sequences <directory>/<object>/####.exr, played "
     "back by an image-sequence material"),
    ("VERTEX_COLORS", "Vertex Colors", "Per-frame caches <directory>/<object>/####.npy, "
     "loaded into hirad_radiosity on frame change"),
]
SEQUENCE_MARK = preview.SEQUENCE_MARK  # custom property of HiRad's sequence images/materials
SCENE_VC_KEY = "hirad_sequence_vertex_colors"  # scene custom property: the VC cache
MATERIAL_PREFIX = "HiRad Sequence "
SCRATCH_PREFIX = "hirad_sequence_scratch_"
MAX_WARNINGS = 8
_RUNNING = [False]  # a sequence is being baked: the vertex-colour handler stays out
RUNNING: dict = {"bake": None}  # the modal operator's SequenceBake while it runs (UI only)
# Callables (record, solver, exported) run after every frame (benchmarks and tools read the
# solver there; they must not change it).
FRAME_HOOKS: list = []

# The last sequence of any path (operator, CLI, bench): records, summary, files, warnings.
LAST_SEQUENCE: dict = {"records": [], "summary": None, "files": [], "warnings": [],
                       "cancelled": False, "seconds": 0.0}


class SequenceError(RuntimeError):
    """A sequence that cannot run; the message tells the user what to do."""


# ---------------------------------------------------------------------------------------------
# Reading a frame


def area_lights(exported, depsgraph) -> List[DesiredLight]:
    """The area lights of `exported` (export_scene(area_lights_as_lights=True)) at the
    depsgraph's frame: one polygon light over each AREA_LIGHT patch, radiance as Cycles
    renders the light now (0 = no light)."""
    lights = []
    offsets = exported.corner_offsets
    for chunk, source in enumerate(exported.sources):
        if source.kind != "AREA_LIGHT":
            continue
        obj = bpy.data.objects.get(source.name)
        if obj is None:
            continue
        patch = export.area_light_patch(obj.evaluated_get(depsgraph), source.matrix)
        if not patch:
            continue
        face = int(exported.chunk_faces[chunk])
        corners = exported.face_indices[offsets[face]:offsets[face + 1]]
        radiance = patch[1]
        if radiance.max() > 0.0:
            lights.append(DesiredLight(face, KIND_POLYGON, radiance,
                                       polygon=exported.vertices[corners].copy(),
                                       source="area light"))
    return lights


class FrameReader:
    """frame -> core.sequence.FrameInputs for one scene: frame_set, export (its hash says
    whether the solver still fits), painted lights, stencils, sun and area lights."""

    def __init__(self, context):
        self.context = context
        self._exported = None  # the export the current solver was built from, and its hash
        self._exported_hash = None
        self._painted = (None, [])  # (signature, lights) of the last vertex paint and masks

    @property
    def exported(self):
        return self._exported

    @exported.setter
    def exported(self, value):
        self._exported = value
        self._exported_hash = None if value is None else value.content_hash()

    def _paint_lights(self, inputs, exported) -> list:
        """paint_read.paint_lights, in the same order, with the vertex paint and masks
        converted again only when they changed (a still mask takes ~20 ms a frame to
        convert); stencils and suns are converted every frame."""
        painted = dataclasses.replace(inputs, stencils=[], suns=[])
        key = painted.signature()
        if key != self._painted[0]:
            self._painted = (key, paint_read.paint_lights(painted, exported))
        moving = dataclasses.replace(inputs, corner_colors=None, masks=[], paint_objects=[],
                                     triangle_sources=[])
        return list(self._painted[1]) + paint_read.paint_lights(moving, exported)

    def __call__(self, frame: int) -> core_sequence.FrameInputs:
        context = self.context
        context.scene.frame_set(frame)
        depsgraph = context.evaluated_depsgraph_get()
        fresh = export.export_scene(context, depsgraph, area_lights_as_lights=True)
        geometry = fresh.content_hash()
        warnings = []
        if self.exported is not None and geometry == self._exported_hash:
            exported = self.exported  # same arrays: paint_read's geometry cache stays warm
        else:
            exported = fresh
            scene_data.check_scene(exported, extra_emitters=True)
            if self.exported is not None:
                warnings.append(f"frame {frame}: geometry, materials or an area light's place "
                                f"changed: solved again (a full solve at this frame)")
        inputs = paint_read.read_paint(context, exported, depsgraph)
        lights = self._paint_lights(inputs, exported) + area_lights(exported, depsgraph)
        warnings += [f"frame {frame}: {message}" for message in inputs.warnings]
        return core_sequence.FrameInputs(lights, geometry, exported, warnings,
                                         base_emits=bool(exported.emission.any()))


# ---------------------------------------------------------------------------------------------
# Writing a frame


class LightmapWriter:
    """Per-object lightmap sequences: rasterised once per solver, sampled and saved per frame.

    objects: [(chunk, object name, uv map, size)], decided at the start. The scratch images
    (one per size) and the output scene are removed by close().
    """

    def __init__(self, context, options: lightmaps.LightmapOptions, out_dir: str,
                 frames: core_sequence.FrameRange, half_float: bool = True):
        self.half_float = half_float
        self.seconds = {"sample": 0.0, "margins": 0.0, "save": 0.0}  # totals of write()
        self.context = context
        self.options = options
        self.out_dir = out_dir
        self.frames = frames
        self.objects = []
        self.warnings: List[str] = []
        self._samples: Dict[str, object] = {}
        self._samples_of = None
        self._prepared_maps: Dict[str, tuple] = {}  # name -> ((solver, samples) ids, map)
        self._scratch: Dict[int, object] = {}
        self._scene = bpy.data.scenes.new("hirad_sequence_output")
        self._setup_output_scene()

    def _setup_output_scene(self):
        view = self._scene.view_settings
        view.view_transform = "Standard"
        try:
            view.look = "None"
        except TypeError:
            pass
        view.exposure, view.gamma = 0.0, 1.0
        lightmaps._set_format(self._scene, "OPEN_EXR")
        if self.half_float:
            self._scene.render.image_settings.color_depth = "16"

    def prepare(self, exported):
        """Picks the objects and makes their UV maps (Lightmap Pack where missing)."""
        result = types.SimpleNamespace(exported=exported)
        chunks, warnings = lightmaps.lightmap_candidates(result, bpy.data.objects)
        self.warnings += warnings
        offsets = exported.corner_offsets
        for chunk in chunks:
            obj = bpy.data.objects[exported.sources[chunk].name]
            uv_name = lightmaps.uv_map_name(obj, self.options)
            try:
                hint = lightmaps._resolution_hint(obj, self.options, exported, chunk, offsets)
                lightmaps.ensure_uv_map(self.context, obj, uv_name,
                                        lightmaps.PACK_MARGIN_PX / hint)
            except lightmaps.LightmapError as error:
                self.warnings.append(str(error))
                continue
            self.objects.append([chunk, obj.name, uv_name, 0])
        if not self.objects:
            raise SequenceError("no object can get a lightmap: "
                                + (self.warnings[0] if self.warnings else "no mesh objects"))

    def _texels(self, exported):
        """{object name: TexelSamples} for `exported` (recomputed after a new solve)."""
        if self._samples_of is exported:
            return self._samples
        depsgraph = self.context.evaluated_depsgraph_get()
        offsets = exported.corner_offsets
        self._samples = {}
        for item in self.objects:
            chunk, name, uv_name, _ = item
            obj = bpy.data.objects[name]
            evaluated = obj.evaluated_get(depsgraph)
            mesh = evaluated.to_mesh()
            try:
                uv, world, face_id = lightmaps.object_triangles(exported, chunk, mesh, uv_name,
                                                                offsets)
            finally:
                evaluated.to_mesh_clear()
            size = lightmaps.lightmap_resolution(obj, self.options,
                                                 core_lightmap.surface_area(world),
                                                 lightmaps.uv_coverage(uv))
            item[3] = size
            samples = core_lightmap.texel_samples(uv, world, face_id, size, size)
            self._samples[name] = (samples, core_sequence.DilationPlan(samples.mask,
                                                                       self.options.margin))
        self._samples_of = exported
        return self._samples

    def _prepared(self, solver, name, samples) -> core_lightmap.PreparedLightmap:
        """The object's texels as a PreparedLightmap of this solver (made on first use, and
        again for a new solver or new texels): each frame's values are then a refresh of its
        gathered texels by a sparse product, not a new gather."""
        key = (id(solver), id(samples))
        prepared = self._prepared_maps.get(name)
        if prepared is None or prepared[0] != key:
            block = core_lightmap.GATHER_MODES[self.options.gather]["block"]
            # The sun's masks are new lights at every frame: their light reaches the
            # texels through the radiosities (a sparse product), not by new rays.
            prepared = (key, core_lightmap.PreparedLightmap(solver, samples, block,
                                                            exact_new_lights=False))
            self._prepared_maps[name] = prepared
        return prepared[1]

    def follow(self, frame: int, solver, exported) -> None:
        """Brings the objects' prepared lightmaps to this frame's solution (every frame of
        the plan, written or not: a chunk then refreshes them through the same solutions
        as a single run, and writes the same numbers)."""
        if self.options.gather == "OFF":
            return
        for _chunk, name, _uv_name, _size in self.objects:
            samples, _plan = self._texels(exported)[name]
            self._prepared(solver, name, samples).refresh()

    def _scratch_image(self, size: int):
        image = self._scratch.get(size)
        if image is None:
            image = bpy.data.images.new(f"{SCRATCH_PREFIX}{size}", size, size, alpha=False,
                                        float_buffer=True)
            self._scratch[size] = image
        return image

    def write(self, frame: int, solver, exported) -> List[str]:
        files = []
        texels = self._texels(exported)
        for chunk, name, uv_name, size in self.objects:
            samples, plan = texels[name]
            size = samples.width
            t0 = time.perf_counter()
            rgb = np.zeros((size * size, 3), np.float32)
            if self.options.gather == "OFF":
                rgb[samples.texel] = core_lightmap.bake(solver, samples, gather=False)[
                    samples.row, samples.col]
            else:
                rgb[samples.texel] = self._prepared(solver, name, samples).values()
            t1 = time.perf_counter()
            rgb = plan.apply(rgb.reshape(size, size, 3))
            t2 = time.perf_counter()
            image = self._scratch_image(size)
            image.pixels.foreach_set(core_lightmap.to_rgba_float(rgb).ravel())
            stem = lightmaps.file_stem(name)
            path = core_sequence.frame_path(self.out_dir, stem, frame, "exr")
            os.makedirs(os.path.dirname(path), exist_ok=True)
            _remove_file(path)  # never write through a hard link of an earlier run
            lightmaps._save_render(image, path, self._scene)
            files.append(path)
            files += _hold_frames(path, frame, self.frames, "exr")
            t3 = time.perf_counter()
            self.seconds["sample"] += t1 - t0
            self.seconds["margins"] += t2 - t1
            self.seconds["save"] += t3 - t2
        return files

    def close(self):
        self._prepared_maps.clear()
        for image in self._scratch.values():
            bpy.data.images.remove(image)
        self._scratch.clear()
        if self._scene is not None:
            bpy.data.scenes.remove(self._scene)
            self._scene = None


class VertexColorWriter:
    """Per-object corner-radiance caches `<dir>/<object>/####.npy` ((L, 3) float32)."""

    def __init__(self, out_dir: str, frames: core_sequence.FrameRange):
        self.out_dir = out_dir
        self.frames = frames
        self.objects: List[str] = []
        self.warnings: List[str] = []
        self.seconds = {"sample": 0.0, "margins": 0.0, "save": 0.0}  # totals of write()
        self._chunks: List[int] = []

    def prepare(self, exported):
        result = types.SimpleNamespace(exported=exported)
        self._chunks, warnings = bake.writable_chunks(result, bpy.data.objects)
        self.warnings += warnings
        self.objects = [exported.sources[c].name for c in self._chunks]
        if not self.objects:
            raise SequenceError("no object can get vertex colors: "
                                + (self.warnings[0] if self.warnings else "no mesh objects"))

    def write(self, frame: int, solver, exported) -> List[str]:
        result = types.SimpleNamespace(exported=exported, solver=solver)
        t0 = time.perf_counter()
        values = bake.corner_radiance(result, self._chunks)
        self.seconds["sample"] += time.perf_counter() - t0
        t0 = time.perf_counter()
        files = []
        for chunk in self._chunks:
            name = exported.sources[chunk].name
            path = core_sequence.frame_path(self.out_dir, lightmaps.file_stem(name), frame,
                                            "npy")
            os.makedirs(os.path.dirname(path), exist_ok=True)
            _remove_file(path)
            np.save(path, values[chunk].astype(np.float32))
            files.append(path)
            files += _hold_frames(path, frame, self.frames, "npy")
        self.seconds["save"] += time.perf_counter() - t0
        return files

    def close(self):
        pass


def _remove_file(path: str):
    try:
        os.remove(path)
    except FileNotFoundError:
        pass


def _hold_frames(path: str, frame: int, frames: core_sequence.FrameRange, extension: str):
    """With a step > 1: the frames after `frame` up to the next baked one (and at most
    frames.end) become hard links to `path` (copies where links fail). Returns them."""
    held = []
    for other in range(frame + 1, min(frame + frames.step, frames.end + 1)):
        target = os.path.join(os.path.dirname(path), core_sequence.frame_name(other, extension))
        _remove_file(target)
        try:
            os.link(path, target)
        except OSError:
            shutil.copyfile(path, target)
        held.append(target)
    return held


# ---------------------------------------------------------------------------------------------
# Playback


def sequence_material(name: str, image, uv_map: str, first: int, last: int):
    """The material 'HiRad Sequence <object>': UV Map `uv_map` -> Image Texture (the image
    sequence, Image User showing file F at frame F over [first, last], auto refresh) ->
    Emission (strength 1) -> Material Output. Made again on every call."""
    title = MATERIAL_PREFIX + name
    material = next((m for m in bpy.data.materials if m.get(SEQUENCE_MARK) == name), None)
    if material is None:
        material = bpy.data.materials.new(title)
        material[SEQUENCE_MARK] = name
    texture = preview.image_emission_nodes(material, image, uv_map)
    start, offset, duration = core_sequence.playback_image_user(first, last)
    user = texture.image_user
    user.frame_start, user.frame_offset, user.frame_duration = start, offset, duration
    user.use_auto_refresh = True
    user.use_cyclic = False
    return material


def sequence_image(name: str, first_file: str, stored_path: str):
    """HiRad's image-sequence image of object `name` (marked SEQUENCE_MARK), reading the
    files from `first_file` on (filepath `stored_path`, relative where possible)."""
    image = next((i for i in bpy.data.images if i.get(SEQUENCE_MARK) == name), None)
    if image is None:
        image = bpy.data.images.load(first_file, check_existing=False)
        image.name = "hirad_sequence_" + name
        image[SEQUENCE_MARK] = name
    image.filepath = stored_path
    image.source = "SEQUENCE"
    image.reload()
    return image



def setup_lightmap_playback(context, writer: LightmapWriter, out_dir: str, unsaved: bool,
                            first: int, last: int) -> int:
    """The image-sequence materials on every baked object; returns how many."""
    count = 0
    for _chunk, name, uv_name, _size in writer.objects:
        obj = bpy.data.objects.get(name)
        stem = lightmaps.file_stem(name)
        # Any file of the sequence names it (the Image User picks the frame): the sequence's
        # first, or for a chunk whose earlier frames another machine wrote, its own first.
        candidates = [core_sequence.frame_path(out_dir, stem, frame, "exr")
                      for frame in range(first, last + 1)]
        first_file = next((path for path in candidates if os.path.exists(path)), None)
        if obj is None or first_file is None:
            continue
        stored = first_file if unsaved else _relative(first_file)
        image = sequence_image(name, first_file, stored)
        preview.show_material(obj, sequence_material(name, image, uv_name, first, last))
        count += 1
    context.scene.hirad.preview_active = count > 0 or context.scene.hirad.preview_active
    return count


def _relative(path: str) -> str:
    if not bpy.data.filepath:
        return path
    try:
        return bpy.path.relpath(path)
    except ValueError:  # another drive on Windows
        return path


def setup_vertex_color_playback(context, writer: VertexColorWriter, out_dir: str, first: int,
                                last: int, step: int) -> int:
    """Registers the cache on the scene (SCENE_VC_KEY), loads the current frame into
    hirad_radiosity and turns the vertex-colour preview on. Returns the objects cached."""
    context.scene[SCENE_VC_KEY] = {
        "directory": out_dir, "first": int(first), "last": int(last), "step": int(step),
        "objects": {name: lightmaps.file_stem(name) for name in writer.objects}}
    load_vertex_color_frame(context.scene)
    if not context.scene.hirad.preview_active:
        if preview.enable(context):
            context.scene.hirad.preview_active = True
    return len(writer.objects)


def cached_frame(info, frame: int) -> int:
    """The cache file a vertex-colour sequence shows at scene frame `frame`: the frame
    clamped to the baked range (with a step > 1 the frames between are files of their own,
    hard links to the last baked frame)."""
    return min(max(int(frame), int(info["first"])), int(info["last"]))


@persistent
def load_vertex_color_frame(scene, _depsgraph=None):
    """frame_change_post: the cached hirad_radiosity of the scene's frame (SCENE_VC_KEY)."""
    info = scene.get(SCENE_VC_KEY) if scene is not None else None
    if not info or _RUNNING[0]:  # a bake's own frame_set calls
        return
    frame = cached_frame(info, scene.frame_current)
    directory = bpy.path.abspath(str(info["directory"]))
    for name, stem in dict(info["objects"]).items():
        obj = bpy.data.objects.get(name)
        if obj is None or obj.type != "MESH":
            continue
        path = core_sequence.frame_path(directory, stem, frame, "npy")
        try:
            values = np.load(path)
        except (OSError, ValueError):
            continue
        if values.shape == (len(obj.data.loops), 3):
            bake.write_color_attribute(obj.data, values)


# ---------------------------------------------------------------------------------------------
# The run


class SequenceBake:
    """One bake_sequence run; `frames()` is a generator (one frame per step) for the modal
    operator, `run_all()` runs it synchronously. `finish()` sets up playback and restores
    the frame, `abort()` restores the frame only (cancel: files stay, materials untouched)."""

    def __init__(self, context, frames: core_sequence.FrameRange, method: str, target: str,
                 directory: str, sequence_start: Optional[int] = None,
                 settings=None, options=None, half_float: bool = True):
        self.context = context
        scene = context.scene
        self.frame_range = frames
        self.plan = core_sequence.frame_plan(frames, sequence_start)
        self.sequence_start = self.plan[0].frame
        self.target = target
        self.method = method.lower()
        self.settings = settings or properties.solver_settings(scene.hirad)
        self.options = options or ops_lightmaps.lightmap_options(scene.hirad)
        self.out_dir, self.unsaved = lightmaps.resolve_output_dir(
            directory or self.options.output_dir)
        self.original_frame = scene.frame_current
        self.reader = FrameReader(context)
        if target == "LIGHTMAPS":
            self.writer = LightmapWriter(context, self.options, self.out_dir, frames,
                                         half_float)
        else:
            self.writer = VertexColorWriter(self.out_dir, frames)
        self.runner = core_sequence.SequenceRunner(self.reader, self._make_solver, self._write,
                                                   self.method, self._follow)
        self.files: List[str] = []
        self.warnings: List[str] = []
        self.cancel_requested = False  # the modal operator stops before the next frame
        self.start_time = time.perf_counter()
        self._prepared = False
        self._closed = False

    def _make_solver(self, inputs):
        exported = inputs.payload
        if not self._prepared:
            self.writer.prepare(exported)
            self.warnings += self.writer.warnings
            self._prepared = True
        self.reader.exported = exported
        try:
            job = session.SolveJob(exported, self.settings, self.context.scene.name)
        except ValueError as error:  # the module names the face, vertex or setting
            raise SceneError(f"the solver rejected the scene: {error}") from error
        # Frame after frame the lights move a little: AR keeps the refinement it made for
        # the previous frames and refines only where the light went (folding it back on
        # every swap and refining again cost 2-3x per frame in bench_sequence, with larger
        # errors). The mesh grows along the lights' path, bounded by it.
        job.solver.set_fold_on_remove(False)
        return job.solver

    def _write(self, frame, solver):
        return self.writer.write(frame, solver, self.reader.exported)

    def _follow(self, frame, solver):
        follow = getattr(self.writer, "follow", None)
        if follow is not None:
            follow(frame, solver, self.reader.exported)

    def frames(self):
        """Yields (done, total, FrameRecord) after each planned frame."""
        total = len(self.plan)
        for done, planned in enumerate(self.plan, start=1):
            _RUNNING[0] = True
            try:
                record = self.runner.step(planned)
            finally:
                _RUNNING[0] = False
            self.runner.records.append(record)
            for hook in FRAME_HOOKS:
                hook(record, self.runner.solver, self.reader.exported)
            self.files += record.files
            self.warnings += record.warnings
            yield done, total, record

    def run_all(self, progress=None):
        for done, total, _record in self.frames():
            if progress is not None:
                progress(done, total)

    def _publish(self, cancelled: bool):
        records = self.runner.records
        LAST_SEQUENCE.update(records=list(records),
                             summary=core_sequence.SequenceSummary.of(records),
                             files=list(self.files), warnings=list(self.warnings),
                             cancelled=cancelled, out_dir=self.out_dir,
                             write_seconds=dict(self.writer.seconds),
                             seconds=time.perf_counter() - self.start_time)

    def close(self, cancelled: bool):
        if self._closed:
            return
        self._closed = True
        self.writer.close()
        self.context.scene.frame_set(self.original_frame)
        self._publish(cancelled)

    def finish(self) -> int:
        """Playback set up (at the original frame); returns the objects it covers."""
        self.close(cancelled=False)
        first, last = self.sequence_start, self.frame_range.end
        if self.target == "LIGHTMAPS":
            return setup_lightmap_playback(self.context, self.writer, self.out_dir,
                                           self.unsaved, first, last)
        return setup_vertex_color_playback(self.context, self.writer, self.out_dir, first,
                                           last, self.frame_range.step)

    def abort(self):
        self.close(cancelled=True)


def summary_line(bake_run: SequenceBake, cancelled=False) -> str:
    summary = core_sequence.SequenceSummary.of(bake_run.runner.records)
    updates = summary.incremental_update_seconds
    mean = 1e3 * sum(updates) / len(updates) if updates else 0.0
    state = "cancelled after" if cancelled else "baked"
    return (f"HiRad sequence {state} {summary.frames_written} frames "
            f"({bake_run.method.upper()}, {mean:.1f} ms per update, "
            f"{summary.write_seconds:.2f} s writing, {summary.resolves} full solves) "
            f"in {time.perf_counter() - bake_run.start_time:.2f} s; files in {bake_run.out_dir}")


class HIRAD_OT_bake_sequence(bpy.types.Operator):
    """Bake the HiRad lighting of every frame of a range: one full solve, then per frame an
    incremental update of what changed (AR or FE), written as lightmap image sequences
    (played back by an image-sequence material) or vertex-colour caches"""

    bl_idname = "hirad.bake_sequence"
    bl_label = "HiRad Bake Sequence"
    bl_options = UNDO

    frame_start: IntProperty(name="Start", default=1,
                             description="First frame (default: the scene's frame start)")
    frame_end: IntProperty(name="End", default=250,
                           description="Last frame (default: the scene's frame end)")
    frame_step: IntProperty(name="Step", default=1, min=1,
                            description="Bake every n-th frame; the frames between hold the "
                            "last bake")
    method: EnumProperty(name="Method", items=properties.METHOD_ITEMS, default="AR",
                         description="How each frame updates the previous one (default: the "
                         "scene's update method); Naive re-solves every frame")
    target: EnumProperty(name="Target", items=TARGET_ITEMS, default="LIGHTMAPS")
    directory: StringProperty(name="Directory", default="", subtype="DIR_PATH",
                              description="Output folder (default: the scene's HiRad output, "
                              "//hirad/)")
    use_sequence_start: BoolProperty(
        name="Chunk of a Sequence", default=False,
        description="This run is a chunk of a sequence that starts at Sequence Start: the "
        "frames before frame_start are replayed without writing, so the files equal a single "
        "run's")
    sequence_start: IntProperty(name="Sequence Start", default=1,
                                description="First frame of the whole sequence")
    half_float: BoolProperty(
        name="Half Float", default=True,
        description="Lightmaps as 16-bit float EXR (relative precision 4.9e-4; 8 times smaller "
        "and faster to write than 32-bit); off: 32-bit float")

    _timer = None
    _bake: Optional[SequenceBake] = None
    _steps = None

    def _prepare(self, context) -> Optional[SequenceBake]:
        if context.mode not in {"OBJECT", "PAINT_VERTEX", "PAINT_TEXTURE"}:
            self.report({"ERROR"}, "HiRad: switch to Object Mode to bake a sequence")
            return None
        job = session.SESSION.job
        if job is not None and job.running:
            self.report({"ERROR"}, "HiRad: a solve is running: wait for it or cancel it (Esc)")
            return None
        scene = context.scene
        props = self.properties
        start = self.frame_start if props.is_property_set("frame_start") else scene.frame_start
        end = self.frame_end if props.is_property_set("frame_end") else scene.frame_end
        step = self.frame_step if props.is_property_set("frame_step") else scene.frame_step
        method = self.method if props.is_property_set("method") else scene.hirad.update_method
        try:
            frames = core_sequence.FrameRange(int(start), int(end), int(step))
            return SequenceBake(context, frames, method, self.target, self.directory,
                                self.sequence_start if self.use_sequence_start else None,
                                half_float=self.half_float)
        except (core_sequence.SequenceError, ValueError, OSError) as error:
            self.report({"ERROR"}, f"HiRad: {error}")
            return None

    def _failed(self, bake_run, error) -> set:
        bake_run.abort()
        self.report({"ERROR"}, f"HiRad sequence stopped: {error} (files written so far are "
                               f"kept in {bake_run.out_dir})")
        return {"CANCELLED"}

    def _finish(self, context, bake_run) -> set:
        count = bake_run.finish()
        _report_warnings(self, bake_run.warnings, MAX_WARNINGS)
        self.report({"INFO"}, summary_line(bake_run) + f"; playback on {count} objects")
        return {"FINISHED"}

    @guarded
    def execute(self, context):
        bake_run = self._prepare(context)
        if bake_run is None:
            return {"CANCELLED"}
        window_manager = context.window_manager
        window_manager.progress_begin(0, len(bake_run.plan))
        try:
            bake_run.run_all(lambda done, total: window_manager.progress_update(done))
        except (SceneError, SequenceError, paint_read.PaintError, lightmaps.LightmapError,
                session.SessionError, OSError, core_sequence.SequenceError) as error:
            return self._failed(bake_run, error)
        except BaseException:
            bake_run.abort()
            raise
        finally:
            window_manager.progress_end()
        return self._finish(context, bake_run)

    @guarded
    def invoke(self, context, event):
        if bpy.app.background or context.window is None:
            return self.execute(context)
        bake_run = self._prepare(context)
        if bake_run is None:
            return {"CANCELLED"}
        self._bake = bake_run
        RUNNING["bake"] = bake_run
        self._steps = bake_run.frames()
        window_manager = context.window_manager
        window_manager.progress_begin(0, len(bake_run.plan))
        self._timer = window_manager.event_timer_add(0.001, window=context.window)
        window_manager.modal_handler_add(self)
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        bake_run = self._bake
        if event.type == "ESC" and event.value == "PRESS":
            bake_run.cancel_requested = True
        if bake_run.cancel_requested:
            self._end_modal(context)
            bake_run.abort()
            self.report({"WARNING"}, summary_line(bake_run, cancelled=True)
                        + " (files so far kept; materials unchanged)")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        try:
            done, total, record = next(self._steps)
        except StopIteration:
            self._end_modal(context)
            return guarded(HIRAD_OT_bake_sequence._finish)(self, context, bake_run)
        except Exception as error:  # reported, the files so far kept
            self._end_modal(context)
            if not isinstance(error, (SceneError, SequenceError, paint_read.PaintError,
                                      lightmaps.LightmapError, OSError,
                                      core_sequence.SequenceError)):
                import traceback

                traceback.print_exc()
            return self._failed(bake_run, error)
        context.window_manager.progress_update(done)
        if context.workspace is not None:
            context.workspace.status_text_set(
                f"HiRad sequence: frame {record.frame} ({done} / {total}), Esc cancels")
        return {"RUNNING_MODAL"}

    def cancel(self, context):
        """Blender ends the operator (window closed, file loaded)."""
        self._end_modal(context)
        if self._bake is not None:
            self._bake.abort()

    def _end_modal(self, context):
        RUNNING["bake"] = None
        window_manager = context.window_manager
        if self._timer is not None:
            window_manager.event_timer_remove(self._timer)
            self._timer = None
            window_manager.progress_end()
            if context.workspace is not None:
                context.workspace.status_text_set(None)


def draw_sequence_panel(layout, context):
    """The sidebar's Sequence section: the scene's frame range and update method, a button
    per target (the operator runs modal: progress bar, Esc cancels), the last run."""
    scene = context.scene
    column = layout.column(align=True)
    row = column.row(align=True)
    row.prop(scene, "frame_start", text="Start")
    row.prop(scene, "frame_end", text="End")
    row.prop(scene, "frame_step", text="Step")
    column.prop(scene.hirad, "update_method", text="Method")
    column.prop(scene.hirad, "lightmap_output_dir", text="Output")
    for target, label, icon in (("LIGHTMAPS", "Bake Lightmap Sequence", "RENDER_ANIMATION"),
                                ("VERTEX_COLORS", "Bake Vertex Color Sequence",
                                 "GROUP_VCOL")):
        op = column.operator("hirad.bake_sequence", text=label, icon=icon)
        op.frame_start, op.frame_end, op.frame_step = (scene.frame_start, scene.frame_end,
                                                       scene.frame_step)
        op.method, op.target = scene.hirad.update_method, target
    summary = LAST_SEQUENCE.get("summary")
    if summary is not None:
        updates = summary.incremental_update_seconds
        mean = 1e3 * sum(updates) / len(updates) if updates else 0.0
        state = "cancelled: " if LAST_SEQUENCE.get("cancelled") else ""
        layout.label(text=f"Last: {state}{summary.frames_written} frames, {mean:.1f} ms per "
                          f"update, {LAST_SEQUENCE.get('seconds', 0.0):.1f} s", icon="INFO")


CLASSES = (HIRAD_OT_bake_sequence,)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    if load_vertex_color_frame not in bpy.app.handlers.frame_change_post:
        bpy.app.handlers.frame_change_post.append(load_vertex_color_frame)


def unregister():
    if load_vertex_color_frame in bpy.app.handlers.frame_change_post:
        bpy.app.handlers.frame_change_post.remove(load_vertex_color_frame)
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
