"""Solver results -> lightmap images: one float image per object, on a lightmap UV map.

Per object (a writable MESH chunk of the solve's export):

1. **UV map.** The object's `obj.hirad.lightmap_uv_map`, else the scene's
   `scene.hirad.lightmap_uv_map`, else `hirad_lightmap`, made with Blender's Lightmap Pack
   (`bpy.ops.uv.lightmap_pack`, run on that object alone through `context.temp_override`)
   when absent. The user's active and active-render UV maps stay as they were; no existing UV
   map is ever written. A UV map the user picks is used as it is.
2. **Texels.** The evaluated mesh's loop triangles (the mesh the export read), their lightmap
   UVs, and the world position of each corner taken from the solve's own export
   (`ExportedScene.corner_loop` maps loops to exported corners, `face_polygon` polygons to
   solver face ids), so every texel is read on exactly the geometry the solver lit.
   `core.lightmap.bake_lightmap` rasterises, samples `radiosity_at` in bulk and dilates the
   margins.
3. **Image.** `hirad_<object>` (float, linear radiance W sr^-1 m^-2, emission included),
   marked as HiRad's with the custom property `IMAGE_MARK`; only marked images are ever
   reused, resized or replaced. Saved as OpenEXR (float32, ZIP) to
   `<output dir>/<object>.exr` through `Image.save_render` with a temporary scene's output
   settings (`Image.save()` alters float values on Blender 3.4), after which the image reads
   that file (source FILE), so the .blend keeps the lightmap without packing it. Optionally an
   8-bit sRGB PNG with an exposure (`core.lightmap.to_display_8bit`), `<object>.png`.
"""

import contextlib
import dataclasses
import inspect
import io
import os
import re
import tempfile
import time
from typing import Callable, List, Optional, Sequence

import bpy
import numpy as np

from ..core import lightmap as core_lightmap
from ..core import scene_data
from .export import mesh_loop_triangles

LIGHTMAP_UV = "hirad_lightmap"
IMAGE_PREFIX = "hirad_"
IMAGE_MARK = "hirad_lightmap_of"  # custom property of HiRad's images: the object's name
MAX_UV_MAPS = 8  # Blender's limit per mesh
# Lightmap Pack makes every face (or pair of triangles) an island. Islands PACK_MARGIN_PX
# texels from their box's side (so 2 x that apart) keep bilinear filtering at one island off the
# texels the dilation gives another; a wider gap per face would waste most of a dense mesh's
# map (4 px per side left 5.5% of a 1024^2 map to the islands of a 22k-face room).
PACK_MARGIN_PX = 1.5
# Lightmap Pack's assumed share of the map its islands cover, used only to pick the margin of
# a new UV map before it exists (the final resolution uses the real coverage).
PACK_FILL_GUESS = 0.75
UNSAVED_DIR = os.path.join(tempfile.gettempdir(), "hirad_unsaved")
_FILE_UNSAFE = re.compile(r'[\\/:*?"<>|\x00-\x1f]')


class LightmapError(ValueError):
    """One object cannot be baked; the message says which and why (a warning for the user)."""


@dataclasses.dataclass(frozen=True)
class LightmapOptions:
    """The scene's lightmap settings (`scene.hirad.lightmap_*`), read once by the operator.

    resolution: texels per side when neither the object nor the texel density sets one.
    texel_density: texels per scene unit of length for objects whose resolution is 0
        (0 = use `resolution`). margin: dilation rings in texels. gather: 'ADAPTIVE',
    'EVERY_TEXEL' or 'OFF' (core.lightmap.GATHER_MODES). uv_map: the scene-wide UV
        map name ('' = `hirad_lightmap`). output_dir: folder of the files ('//' = next to
        the .blend). save_exr / save_png: which files to write; exposure: PNG exposure in stops.
    """

    resolution: int = 256
    texel_density: float = 0.0
    margin: int = 4
    gather: str = "ADAPTIVE"
    uv_map: str = ""
    output_dir: str = "//hirad/"
    save_exr: bool = True
    save_png: bool = False
    exposure: float = 0.0

    def __post_init__(self) -> None:
        if not 1 <= self.resolution <= core_lightmap.MAX_SIZE:
            raise ValueError(f"lightmap resolution must be in [1, {core_lightmap.MAX_SIZE}], "
                             f"got {self.resolution}")
        if not (np.isfinite(self.texel_density) and self.texel_density >= 0.0):
            raise ValueError(f"texel density must be >= 0, got {self.texel_density}")
        if self.margin < 0:
            raise ValueError(f"lightmap margin must be >= 0, got {self.margin}")
        if self.gather not in core_lightmap.GATHER_MODES:
            raise ValueError(f"lightmap final gather must be one of "
                             f"{sorted(core_lightmap.GATHER_MODES)}, got {self.gather!r}")
        if not np.isfinite(self.exposure):
            raise ValueError(f"PNG exposure must be finite, got {self.exposure}")


@dataclasses.dataclass
class ObjectLightmap:
    """One baked object: its image, the UV map used, size, sampled texels and files."""

    object_name: str
    image_name: str
    uv_map: str
    width: int
    height: int
    texels: int  # texels the object's triangles cover (before the margins)
    overlapping: int  # texel centres covered twice (overlapping UV islands)
    files: List[str]
    seconds: float


@dataclasses.dataclass
class LightmapBake:
    """What `bake_lightmaps` did: objects baked, warnings, output folder and time (s)."""

    baked: List[ObjectLightmap]
    warnings: List[str]
    output_dir: str
    unsaved_blend: bool
    seconds: float

    @property
    def files(self) -> List[str]:
        return [path for item in self.baked for path in item.files]

    @property
    def texels(self) -> int:
        return sum(item.texels for item in self.baked)


def lightmap_options(props) -> LightmapOptions:
    """`scene.hirad` -> LightmapOptions (ValueError for values out of range)."""
    return LightmapOptions(
        resolution=int(props.lightmap_resolution),
        texel_density=float(props.lightmap_texel_density),
        margin=int(props.lightmap_margin),
        gather=str(props.lightmap_gather),
        uv_map=str(props.lightmap_uv_map),
        output_dir=str(props.lightmap_output_dir),
        save_exr=bool(props.lightmap_save_exr),
        save_png=bool(props.lightmap_save_png),
        exposure=float(props.lightmap_exposure),
    )


# ---------------------------------------------------------------------------------------------
# UV map


def uv_map_name(obj, options: LightmapOptions) -> str:
    """The lightmap UV map of `obj`: its own choice, else the scene's, else LIGHTMAP_UV."""
    return obj.hirad.lightmap_uv_map or options.uv_map or LIGHTMAP_UV


def ensure_uv_map(context, obj, name: str, margin_uv: float) -> bool:
    """Makes sure `obj`'s mesh has UV map `name`; True if it was made here (Lightmap Pack).

    A missing map is made only under the name LIGHTMAP_UV; a missing map of any other name is
    the user's mistake (LightmapError). margin_uv: Lightmap Pack's margin per island side, in
    UV units. The mesh's active and active-render UV maps are restored.
    """
    mesh = obj.data
    if mesh.uv_layers.get(name) is not None:
        return False
    if name != LIGHTMAP_UV:
        have = ", ".join(mesh.uv_layers.keys()) or "none"
        raise LightmapError(f"object '{obj.name}': its lightmap UV map '{name}' does not exist "
                            f"(mesh '{mesh.name}' has: {have})")
    if mesh.library is not None:
        raise LightmapError(f"object '{obj.name}': mesh '{mesh.name}' is linked from a library, "
                            f"so HiRad cannot add {LIGHTMAP_UV}: pick an existing UV map")
    if len(mesh.uv_layers) >= MAX_UV_MAPS:
        raise LightmapError(f"object '{obj.name}' has {MAX_UV_MAPS} UV maps, Blender's limit: "
                            f"pick one of them as its lightmap UV map")
    active = mesh.uv_layers.active.name if mesh.uv_layers.active is not None else None
    render = next((layer.name for layer in mesh.uv_layers if layer.active_render), None)
    layer = mesh.uv_layers.new(name=LIGHTMAP_UV, do_init=False)
    if layer is None:
        raise LightmapError(f"object '{obj.name}': Blender refused a new UV map")
    try:
        mesh.uv_layers.active = layer
        _lightmap_pack(context, obj, margin_uv)
    except Exception as error:  # the packer is Blender's Python: report, keep the mesh as it was
        mesh.uv_layers.remove(mesh.uv_layers[LIGHTMAP_UV])
        raise LightmapError(f"object '{obj.name}': Lightmap Pack failed ({error})") from error
    finally:
        if active is not None and active in mesh.uv_layers:
            mesh.uv_layers.active = mesh.uv_layers[active]
        if render is not None and render in mesh.uv_layers:
            mesh.uv_layers[render].active_render = True
    uv = _layer_uvs(mesh.uv_layers[LIGHTMAP_UV])
    if len(uv) and not (np.isfinite(uv).all() and uv.min() >= 0.0 and uv.max() <= 1.0):
        mesh.uv_layers.remove(mesh.uv_layers[LIGHTMAP_UV])
        raise LightmapError(f"object '{obj.name}': Lightmap Pack gave UVs outside [0, 1]")
    mesh.update()
    return True


def _lightmap_pack(context, obj, margin_uv: float) -> None:
    """Blender's Lightmap Pack into `obj`'s active UV map, all faces, this object only.

    The operator (3.x and 4.x) packs every face of `context.selected_objects` in Object Mode,
    so it runs headless with a context override. If it does not finish, the same packer is
    called as the function it wraps (bl_operators.uvcalc_lightmap.lightmap_uvpack).
    margin_uv: gap per island side in UV units; the operator's PREF_MARGIN_DIV is that in
    percent (it uses PREF_MARGIN_DIV / 100), within its range [0.001, 1].

    The operator's options differ between versions (4.0 dropped PREF_APPLY_IMAGE and
    PREF_IMG_PX_SIZE with the texface images), so only the options this Blender's operator and
    function have are passed: an unknown keyword is a TypeError on both.
    """
    margin_div = float(np.clip(100.0 * margin_uv, 0.001, 1.0))
    wanted = dict(PREF_CONTEXT="ALL_FACES", PREF_PACK_IN_ONE=False, PREF_NEW_UVLAYER=False,
                  PREF_APPLY_IMAGE=False, PREF_BOX_DIV=12, PREF_MARGIN_DIV=margin_div)
    finished = False
    with contextlib.redirect_stdout(io.StringIO()):  # the packer prints its progress
        try:
            operator = bpy.ops.uv.lightmap_pack
            have = {prop.identifier for prop in operator.get_rna_type().properties}
            kwargs = {key: value for key, value in wanted.items() if key in have}
            with context.temp_override(active_object=obj, object=obj, selected_objects=[obj],
                                       selected_editable_objects=[obj]):
                finished = operator(**kwargs) == {"FINISHED"}
        except (RuntimeError, TypeError, AttributeError, KeyError):
            finished = False
        if not finished:
            from bl_operators import uvcalc_lightmap

            # The function takes its margin as the divisor the operator computes from its own.
            wanted.update(PREF_SEL_ONLY=False,
                          PREF_MARGIN_DIV=int(1.0 / (margin_div / 100.0)))
            del wanted["PREF_CONTEXT"]
            have = inspect.signature(uvcalc_lightmap.lightmap_uvpack).parameters
            uvcalc_lightmap.lightmap_uvpack(
                [obj.data], **{key: value for key, value in wanted.items() if key in have})


def _layer_uvs(layer) -> np.ndarray:
    """(L, 2) float32 UVs of a UV map, per loop."""
    uv = np.empty(len(layer.data) * 2, np.float32)
    layer.data.foreach_get("uv", uv)
    return uv.reshape(-1, 2)


# ---------------------------------------------------------------------------------------------
# Triangles


def chunk_loop_arrays(exported, chunk: int, offsets=None):
    """The solve's mapping of one chunk (an object's evaluated mesh). offsets: the export's
    corner_offsets (F + 1,), if already at hand.

    Returns loop_world (L, 3) float64, the world position (scene units) the solver used for
    each loop's corner, and polygon_face (P,) int64, the solver face id of each polygon.
    """
    f0, f1 = int(exported.chunk_faces[chunk]), int(exported.chunk_faces[chunk + 1])
    offsets = exported.corner_offsets if offsets is None else offsets
    c0, c1 = int(offsets[f0]), int(offsets[f1])
    loop_world = np.empty((c1 - c0, 3))
    loop_world[exported.corner_loop[c0:c1]] = exported.vertices[exported.face_indices[c0:c1]]
    polygon_face = np.empty(f1 - f0, np.int64)
    polygon_face[exported.face_polygon[f0:f1]] = np.arange(f0, f1, dtype=np.int64)
    return loop_world, polygon_face


def object_triangles(exported, chunk: int, mesh, uv_name: str, offsets=None):
    """The lightmap triangles of one object, read from its evaluated `mesh` (offsets: as in
    chunk_loop_arrays).

    Returns uv (T, 3, 2) float64 lightmap UVs, world (T, 3, 3) float64 corners in world space
    (the solve's own positions), face_id (T,) int64 solver face ids. Raises LightmapError if
    the mesh no longer matches the solve or lacks the UV map.
    """
    f0, f1 = int(exported.chunk_faces[chunk]), int(exported.chunk_faces[chunk + 1])
    offsets = exported.corner_offsets if offsets is None else offsets
    corners = int(offsets[f1] - offsets[f0])
    name = exported.sources[chunk].name
    if (len(mesh.polygons), len(mesh.loops)) != (f1 - f0, corners):
        raise LightmapError(f"object '{name}' changed since the solve: run HiRad Solve")
    layer = mesh.uv_layers.get(uv_name)
    if layer is None:
        raise LightmapError(f"object '{name}': UV map '{uv_name}' is missing after its "
                            f"modifiers")
    loop_world, polygon_face = chunk_loop_arrays(exported, chunk, offsets)
    loops, polygons = mesh_loop_triangles(mesh)
    uv = _layer_uvs(layer).astype(np.float64)
    return uv[loops], loop_world[loops], polygon_face[polygons]


def uv_coverage(uv: np.ndarray) -> float:
    """Total UV area of triangles uv (T, 3, 2) (the map is 1 x 1), overlaps counted twice."""
    e1, e2 = uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]
    return 0.5 * float(np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]).sum())


def lightmap_resolution(obj, options: LightmapOptions, area: float, fill: float) -> int:
    """Side (texels) of `obj`'s square lightmap.

    obj.hirad.lightmap_resolution if > 0; else, with a texel density, core.lightmap_size of
    the object's world `area` (scene units^2) at that density, `fill` being the share of the
    map its UV islands cover (so the islands get the density asked for); else the scene's
    resolution.
    """
    own = int(obj.hirad.lightmap_resolution)
    if own > 0:
        return own
    if options.texel_density > 0.0:
        return core_lightmap.lightmap_size(area, options.texel_density,
                                           fill=float(np.clip(fill, 1e-3, 1.0)))
    return options.resolution


# ---------------------------------------------------------------------------------------------
# Images and files


def find_lightmap_image(object_name: str):
    """HiRad's image for `object_name` (marked with IMAGE_MARK), or None."""
    for image in bpy.data.images:
        if image.get(IMAGE_MARK) == object_name:
            return image
    return None


def lightmap_image(object_name: str, width: int, height: int, file_backed: bool):
    """HiRad's float image of `object_name`, width x height: the existing one if it fits,
    else a new one (that takes over the old one's users, e.g. Image Texture nodes).

    file_backed: the image will read its EXR; an old image that reads a file is replaced when
    no file will be written (its pixels would go back to the old file on reload).
    """
    image = find_lightmap_image(object_name)
    if image is not None:
        fits = (tuple(image.size) == (width, height) and image.is_float
                and image.packed_file is None and image.source in {"FILE", "GENERATED"}
                and (file_backed or image.source == "GENERATED"))
        if fits:
            return image
    new = bpy.data.images.new(IMAGE_PREFIX + object_name, width, height, alpha=False,
                              float_buffer=True)
    new[IMAGE_MARK] = object_name
    if image is not None:
        name = image.name
        image.user_remap(new)
        bpy.data.images.remove(image)
        new.name = name
    return new


def file_stem(object_name: str) -> str:
    """A file name for an object: its name with path separators and reserved characters as _."""
    return _FILE_UNSAFE.sub("_", object_name).strip(" .") or "object"


def resolve_output_dir(output_dir: str):
    """(absolute folder, unsaved): '//' is the .blend's folder; with an unsaved .blend it is
    UNSAVED_DIR (in the system's temporary folder) and `unsaved` is True."""
    if output_dir.startswith("//") and not bpy.data.filepath:
        return os.path.normpath(os.path.join(UNSAVED_DIR, output_dir[2:])), True
    return os.path.normpath(bpy.path.abspath(output_dir or "//")), False


@contextlib.contextmanager
def output_scene():
    """A temporary scene whose render settings `Image.save_render` uses: OpenEXR float32
    ZIP RGB, or PNG 8-bit RGB, under the Standard view (no view transform, look or exposure:
    byte images are written as they are). Removed afterwards."""
    scene = bpy.data.scenes.new("hirad_output_settings")
    try:
        view = scene.view_settings
        view.view_transform = "Standard"
        with contextlib.suppress(TypeError):
            view.look = "None"
        view.exposure, view.gamma = 0.0, 1.0
        yield scene
    finally:
        bpy.data.scenes.remove(scene)


def _set_format(scene, file_format: str) -> None:
    settings = scene.render.image_settings
    settings.file_format = file_format
    settings.color_mode = "RGB"
    if file_format == "OPEN_EXR":
        settings.color_depth = "32"
        settings.exr_codec = "ZIP"
    else:
        settings.color_depth = "8"
        settings.compression = 15


def save_exr(image, path: str, stored_path: str, scene) -> None:
    """Writes float `image` to `path` as OpenEXR float32 and makes it read that file
    (filepath `stored_path`, relative to the .blend where possible)."""
    _set_format(scene, "OPEN_EXR")
    _save_render(image, path, scene)
    image.filepath = stored_path
    image.file_format = "OPEN_EXR"
    if image.source == "FILE":
        image.reload()  # drops the edited buffer: the file holds the same values
    else:
        image.source = "FILE"


def save_png(rgb: np.ndarray, path: str, exposure: float, scene) -> None:
    """Writes (H, W, 3) linear radiance as 8-bit sRGB PNG, core.lightmap.to_display_8bit with
    `exposure` stops, through a temporary byte image (removed again)."""
    height, width = rgb.shape[:2]
    rgba = core_lightmap.to_display_8bit(rgb, exposure)
    image = bpy.data.images.new("hirad_png_tmp", width, height, alpha=False, float_buffer=False)
    try:
        image.pixels.foreach_set((rgba.astype(np.float32) / 255.0).ravel())
        _set_format(scene, "PNG")
        _save_render(image, path, scene)
    finally:
        bpy.data.images.remove(image)


def _save_render(image, path: str, scene) -> None:
    try:
        image.save_render(path, scene=scene)
    except RuntimeError as error:  # Blender's "Could not write image" and the like
        raise LightmapError(f"cannot write '{path}': {error}") from error


# ---------------------------------------------------------------------------------------------
# The driver


def lightmap_candidates(result, objects, names: Optional[Sequence[str]] = None):
    """(chunks to bake, warnings): the writable MESH chunks of the solve whose objects exist,
    or those of `names` only (objects asked for but not in the solve get a warning)."""
    exported = result.exported
    wanted = None if names is None else set(names)
    chunks, warnings, instanced = [], [], set()
    found = set()
    for k, source in enumerate(exported.sources):
        if wanted is not None and source.name not in wanted:
            continue
        if source.kind == "INSTANCE":
            instanced.add(source.name)
            continue
        if source.kind != "MESH":
            continue
        found.add(source.name)
        obj = objects.get(source.name)
        if obj is None or obj.type != "MESH":
            warnings.append(f"object '{source.name}' is gone or renamed since the solve: run "
                            f"HiRad Solve")
        elif not source.writable:
            warnings.append(f"object '{source.name}': its modifiers change the topology, so no "
                            f"lightmap UV map can be laid on it; not baked")
        else:
            chunks.append(k)
    for name in sorted(instanced - found):
        warnings.append(f"instances of object '{name}' are not baked (an instance has no mesh "
                        f"of its own): bake a real copy")
    for name in sorted((wanted or set()) - found - instanced):
        obj = objects.get(name)
        if obj is not None and obj.type == "MESH" and len(obj.data.polygons) == 0:
            warnings.append(f"object '{name}' has no faces: no lightmap")
        else:
            warnings.append(f"object '{name}' is not in the HiRad solution (not a visible "
                            f"mesh, excluded or a stencil): no lightmap")
    return chunks, warnings


def bake_lightmaps(context, result, options: LightmapOptions,
                   names: Optional[Sequence[str]] = None,
                   progress: Optional[Callable[[int, int], None]] = None) -> LightmapBake:
    """Bakes the lightmaps of the solve's objects (or of `names`); see the module docstring.

    result: the current SolveResult (session.require_current). progress(done, total) is called
    before each object and at the end. Per-object problems become warnings; raises OSError if
    the output folder cannot be made.
    """
    start = time.perf_counter()
    objects = bpy.data.objects
    exported = result.exported
    chunks, warnings = lightmap_candidates(result, objects, names)
    offsets = exported.corner_offsets
    out_dir, unsaved = resolve_output_dir(options.output_dir)
    if chunks and (options.save_exr or options.save_png):
        os.makedirs(out_dir, exist_ok=True)

    # UV maps first (they change the original meshes), then one evaluation for all.
    ready = []
    for chunk in chunks:
        obj = objects[exported.sources[chunk].name]
        uv_name = uv_map_name(obj, options)
        try:
            hint = _resolution_hint(obj, options, exported, chunk, offsets)
            ensure_uv_map(context, obj, uv_name, PACK_MARGIN_PX / hint)
        except LightmapError as error:
            warnings.append(str(error))
            continue
        ready.append((chunk, obj, uv_name))
    depsgraph = context.evaluated_depsgraph_get()

    baked = []
    with output_scene() if (options.save_exr or options.save_png) else \
            contextlib.nullcontext() as scene:
        for done, (chunk, obj, uv_name) in enumerate(ready):
            if progress is not None:
                progress(done, len(ready))
            try:
                baked.append(_bake_object(result, chunk, offsets, obj,
                                          obj.evaluated_get(depsgraph), uv_name, options,
                                          out_dir, unsaved, scene, warnings))
            except LightmapError as error:
                warnings.append(str(error))
    if progress is not None:
        progress(len(ready), len(ready))
    return LightmapBake(baked, warnings, out_dir, unsaved, time.perf_counter() - start)


def _resolution_hint(obj, options, exported, chunk, offsets) -> int:
    """The resolution expected before the UV map exists (Lightmap Pack's margin is in UV
    units, so it is sized for this resolution)."""
    faces = exported.chunk_face_range(chunk)
    area = float(scene_data.face_areas(
        exported.vertices, exported.face_sizes[faces.start:faces.stop],
        exported.face_indices[offsets[faces.start]:offsets[faces.stop]]).sum())
    return lightmap_resolution(obj, options, area, PACK_FILL_GUESS)


def _bake_object(result, chunk, offsets, obj, evaluated, uv_name, options, out_dir, unsaved,
                 scene, warnings) -> ObjectLightmap:
    start = time.perf_counter()
    name = obj.name
    mesh = evaluated.to_mesh()
    try:
        uv, world, face_id = object_triangles(result.exported, chunk, mesh, uv_name, offsets)
    finally:
        evaluated.to_mesh_clear()
    if len(uv) == 0:
        raise LightmapError(f"object '{name}' has no faces: no lightmap")
    if uv.min() < 0.0 or uv.max() > 1.0:
        warnings.append(f"object '{name}': UV map '{uv_name}' leaves [0, 1]; the parts outside "
                        f"are not in its lightmap")
    size = lightmap_resolution(obj, options, core_lightmap.surface_area(world), uv_coverage(uv))
    try:
        rgb, _filled, samples = core_lightmap.bake_lightmap(result.solver, uv, world, face_id,
                                                            size, size, options.margin,
                                                            options.gather)
    except ValueError as error:  # NaN or far out-of-range UVs: the core names the triangle
        raise LightmapError(f"object '{name}': UV map '{uv_name}': {error}") from error
    if samples.overlapping:
        advice = (f"remove {LIGHTMAP_UV} to have it packed again" if uv_name == LIGHTMAP_UV
                  else "pick a UV map without overlaps")
        warnings.append(f"object '{name}': UV map '{uv_name}' has overlapping islands "
                        f"({samples.overlapping} texels are shared): {advice}")
    image = lightmap_image(name, size, size, options.save_exr)
    image.pixels.foreach_set(core_lightmap.to_rgba_float(rgb).ravel())
    files = []
    stem = file_stem(name)
    if options.save_exr:
        path = os.path.join(out_dir, stem + ".exr")
        stored = path if unsaved or not options.output_dir.startswith("//") \
            else bpy.path.relpath(path)
        save_exr(image, path, stored, scene)
        files.append(path)
    else:
        image.update()
    if options.save_png:
        path = os.path.join(out_dir, stem + ".png")
        save_png(rgb, path, options.exposure, scene)
        files.append(path)
    return ObjectLightmap(name, image.name, uv_name, size, size, len(samples.texel),
                          samples.overlapping, files, time.perf_counter() - start)
