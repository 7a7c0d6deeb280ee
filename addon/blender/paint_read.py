"""Painted lights, Blender side: bpy -> arrays (`read_paint`) -> the core's desired lights
(`paint_lights`), for the faces of the solution's exported scene.

Three sources, all read in bulk with `foreach_get`:

- Vertex paint: the color attribute `hirad_emit` (CORNER or POINT domain, FLOAT_COLOR or
  BYTE_COLOR) of each exported mesh object, times `obj.hirad.emit_strength`
  -> `core.paint.vertex_paint_lights`. An attribute's `color` reads linear values for both
  types (Blender 3.4+: BYTE_COLOR stores sRGB bytes and `color` decodes them, `color_srgb`
  is the raw encoding; checked on 3.4.1, tests/blender/test_lights_paint.py).
- Texture paint: the image `obj.hirad.emit_mask` over the UV map `obj.hirad.emit_uv_map`
  (empty = the active UV map), times emit_strength -> `core.paint.texture_paint_lights`. Byte
  images in the sRGB color space are decoded to linear; float images are linear already.
- Stencils: visible mesh objects with `obj.hirad.is_stencil`, their evaluated polygons in world
  space, emission `stencil_color x stencil_strength` -> `core.stencil.stencil_lights` against
  every exported face, within 1 mm (`STENCIL_TOLERANCE_M`, converted to scene units with
  `scene.unit_settings.scale_length`: 1 scene unit = scale_length metres).

Faces are laid out as the exported scene has them (`core.scene_data.ExportedScene`): one
`FaceGeometry` row per exported face, one "loop" per exported corner, in the solver's corner
order (a mirrored object's faces are reversed there), with solver face id = exported face
index. Blender's per-loop arrays are gathered through `corner_loop`; Blender's loop triangles
go with them, so a fade is interpolated as Blender displays it.

Reading and conversion are split: `PaintInputs.signature()` hashes what was read, so the live
mode converts and syncs only when the paint changed. Nothing here keeps a bpy reference.
Errors the user must fix (a mask without pixels, a UV map that does not exist, NaN paint)
raise `PaintError` naming the object.
"""

from __future__ import annotations

import dataclasses
import hashlib
import os
from typing import List, Optional

import bpy
import numpy as np

from ..core import paint, scene_data, stencil
from ..core.lightmap import srgb_decode
from ..core.lights import FaceGeometry
from . import sun
from .export import mesh_counts, mesh_loop_triangles, read_mesh

EMIT_ATTRIBUTE = "hirad_emit"
STENCIL_TOLERANCE_M = 1e-3  # metres: a stencil within 1 mm of a surface lights it
MESH_KINDS = ("MESH", "INSTANCE")


class PaintError(ValueError):
    """Paint HiRad cannot read; the message names the object and says what to fix."""


@dataclasses.dataclass
class MaskInput:
    """One object's painted mask, read: chunk of the exported scene, object name, image
    (H, W, 3) float32 linear (row 0 = v 0), uvs (C_k, 2) float32 per exported corner of the
    chunk, strength (emit_strength), and the image / UV map names for messages."""

    chunk: int
    name: str
    image: np.ndarray
    uvs: np.ndarray
    strength: float
    image_name: str
    uv_map: str
    _digest: Optional[bytes] = dataclasses.field(default=None, init=False, repr=False)

    def digest(self) -> bytes:
        """blake2b of what sets this mask's lights (chunk, strength, image, uvs), hashed
        once: PaintInputs.signature and the conversion cache both use it."""
        if self._digest is None:
            d = hashlib.blake2b(digest_size=16)
            d.update(f"mask:{self.chunk}:{float(self.strength)!r}".encode())  # numpy-independent repr
            d.update(np.asarray(self.image.shape, np.int64).tobytes())
            d.update(np.ascontiguousarray(self.image).tobytes())
            d.update(np.ascontiguousarray(self.uvs).tobytes())
            self._digest = d.digest()
        return self._digest


@dataclasses.dataclass
class StencilInput:
    """One stencil object: its name, world polygons (list of (M, 3) float64, scene units) and
    emission (3,) radiance W sr^-1 m^-2 (stencil_color x stencil_strength)."""

    name: str
    polygons: list
    emission: np.ndarray


@dataclasses.dataclass
class PaintInputs:
    """Everything painted, as arrays (F exported faces, C exported corners).

    corner_colors: (C, 3) float32 linear paint per exported corner, or None when no exported
        object has a `hirad_emit` attribute; face_strength (F,) float64 emit_strength per
        face; paint_objects: names of the objects whose attribute was read.
    triangle_sources: (chunk, object name, read the original mesh) of each chunk with
        non-black paint, whose loop triangles `paint_lights` reads (only then: the live mode
        hashes far more often than it converts); depsgraph: the one the paint was read from
        (transient, like the whole PaintInputs).
    suns: core.sun.SunLight list at the frame read (blender/sun.py); sun_options: its
        raster settings (sun.sun_options); sun_openings: (F,) bool, the opening faces.
    masks, stencils: MaskInput, StencilInput lists; tolerance: the stencil distance in scene
        units. content_hash: the exported scene's (the solve's) hash. warnings: for the user.
    """

    content_hash: str
    corner_colors: Optional[np.ndarray]
    face_strength: np.ndarray
    paint_objects: List[str]
    triangle_sources: list
    depsgraph: object
    masks: List[MaskInput]
    stencils: List[StencilInput]
    tolerance: float
    warnings: List[str] = dataclasses.field(default_factory=list)
    suns: list = dataclasses.field(default_factory=list)
    sun_options: tuple = ()
    sun_openings: Optional[np.ndarray] = None

    def signature(self) -> str:
        """Hash of everything that sets the desired lights (the live mode compares it)."""
        digest = hashlib.blake2b(digest_size=16)
        digest.update(self.content_hash.encode())
        digest.update(np.float64(self.tolerance).tobytes())
        if self.corner_colors is not None:
            digest.update(b"vertex")
            digest.update(np.ascontiguousarray(self.corner_colors).tobytes())
            digest.update(np.ascontiguousarray(self.face_strength).tobytes())
        for mask in self.masks:
            digest.update(mask.digest())
        for item in self.stencils:
            digest.update(f"stencil:{item.name}:{len(item.polygons)}".encode())
            digest.update(np.ascontiguousarray(item.emission).tobytes())
            for polygon in item.polygons:
                digest.update(np.asarray(polygon.shape, np.int64).tobytes())
                digest.update(np.ascontiguousarray(polygon).tobytes())
        if self.suns:
            digest.update(sun.signature_bytes(self.suns, self.sun_options))
            digest.update(np.ascontiguousarray(self.sun_openings).tobytes())
        return digest.hexdigest()


# ---------------------------------------------------------------------------------------------
# Geometry of the exported faces (cached per exported scene: it only changes with a new solve)

_GEOMETRY_CACHE: dict = {}


def scene_geometry(exported: scene_data.ExportedScene) -> FaceGeometry:
    """FaceGeometry of every exported face (rows = exported faces, loops = exported corners,
    face ids = solver face ids), built once per exported scene."""
    cached = _GEOMETRY_CACHE.get("scene")
    if cached is not None and cached[0] is exported:
        return cached[1]
    offsets = exported.corner_offsets
    geometry = FaceGeometry(exported.vertices[exported.face_indices], offsets[:-1],
                            exported.face_sizes.astype(np.int64),
                            np.arange(exported.num_faces, dtype=np.int64))
    _GEOMETRY_CACHE.clear()
    _GEOMETRY_CACHE["scene"] = (exported, geometry)
    return geometry


def content_hash(exported: scene_data.ExportedScene) -> str:
    """exported.content_hash(), computed once per exported scene (the live mode reads often)."""
    cached = _GEOMETRY_CACHE.get("hash")
    if cached is not None and cached[0] is exported:
        return cached[1]
    value = exported.content_hash()
    _GEOMETRY_CACHE["hash"] = (exported, value)
    return value


def chunk_geometry(exported: scene_data.ExportedScene, chunk: int) -> FaceGeometry:
    """FaceGeometry of one chunk's faces (loops = the chunk's corners, from 0), cached."""
    whole = scene_geometry(exported)  # also resets the cache for a new exported scene
    f0, f1 = int(exported.chunk_faces[chunk]), int(exported.chunk_faces[chunk + 1])
    if f0 == 0 and f1 == exported.num_faces:
        return whole  # the only chunk: the same rows and loops
    key = ("chunk", chunk)
    if key not in _GEOMETRY_CACHE:
        offsets = exported.corner_offsets
        c0, c1 = int(offsets[f0]), int(offsets[f1])
        _GEOMETRY_CACHE[key] = FaceGeometry(
            exported.vertices[exported.face_indices[c0:c1]], offsets[f0:f1] - c0,
            exported.face_sizes[f0:f1].astype(np.int64), np.arange(f0, f1, dtype=np.int64))
    return _GEOMETRY_CACHE[key]


# ---------------------------------------------------------------------------------------------
# Reading


def stencil_tolerance(scene) -> float:
    """1 mm in scene units (scene units are scale_length metres each)."""
    scale = float(scene.unit_settings.scale_length)
    return STENCIL_TOLERANCE_M / (scale if scale > 0.0 else 1.0)


def _loop_colors(mesh, attribute) -> np.ndarray:
    """(L, 3) float32 linear color per loop of a color attribute (CORNER or POINT)."""
    values = np.empty(len(attribute.data) * 4, np.float32)
    attribute.data.foreach_get("color", values)
    values = values.reshape(-1, 4)[:, :3]
    if attribute.domain == "CORNER":
        return values
    loop_vertex = np.empty(len(mesh.loops), np.int32)
    mesh.loops.foreach_get("vertex_index", loop_vertex)
    return values[loop_vertex]


def _resolve_uv_map(name, mesh, props):
    """The UV map name the mask uses; PaintError if it does not exist."""
    wanted = props.emit_uv_map
    if wanted:
        if wanted not in mesh.uv_layers:
            available = ", ".join(mesh.uv_layers.keys()) or "none"
            raise PaintError(f"object '{name}': the mask's UV map '{wanted}' does not exist "
                             f"(UV maps: {available}); pick one in HiRad > Object")
        return wanted
    active = mesh.uv_layers.active
    if active is None:
        raise PaintError(f"object '{name}' has an emission mask but no UV map: add one (UV > "
                         f"Unwrap) or clear the mask")
    return active.name


def _image_linear_rgb(name, image) -> np.ndarray:
    """(H, W, 3) float32 linear pixels of a mask image; PaintError if it has none."""
    width, height = int(image.size[0]), int(image.size[1])
    channels = int(image.channels)
    if width * height == 0 or channels == 0:
        raise PaintError(f"object '{name}': the emission mask '{image.name}' has no pixels "
                         f"({width} x {height}; a missing file?): paint it or pick another")
    pixels = np.empty(width * height * channels, np.float32)
    image.pixels.foreach_get(pixels)
    pixels = pixels.reshape(height, width, channels)
    rgb = np.repeat(pixels[..., :1], 3, axis=2) if channels < 3 else pixels[..., :3]
    if not image.is_float and image.colorspace_settings.name == "sRGB":
        # Byte images hold display-encoded values (as materials.py reads them).
        rgb = srgb_decode(rgb).astype(np.float32)
    return np.ascontiguousarray(rgb)


def mask_image_user(image):
    """(frame_start, frame_offset, frame_duration, cyclic) of the Image User that shows an
    image sequence: the first Image Texture node of a material that uses it; else file N at
    scene frame N (start 1, offset 0, no end, not cyclic)."""
    for material in bpy.data.materials:
        tree = material.node_tree
        for node in tree.nodes if tree is not None else ():
            if node.type == "TEX_IMAGE" and node.image == image:
                user = node.image_user
                return (int(user.frame_start), int(user.frame_offset),
                        int(user.frame_duration), bool(user.use_cyclic))
    return 1, 0, MAX_SEQUENCE_FRAMES, False


MAX_SEQUENCE_FRAMES = 1048574  # Blender's largest frame_duration
_SEQUENCE_CACHE: dict = {}  # (path, mtime, colorspace) -> pixels, the last few frames read
_SEQUENCE_CACHE_SIZE = 4


def mask_pixels(name, image, frame) -> np.ndarray:
    """(H, W, 3) float32 linear pixels of `name`'s mask image at scene frame `frame`.

    A still image: its pixels. An image sequence (source 'SEQUENCE'): the file of the frame
    its Image User shows at `frame` (mask_image_user, Blender's image-user rule), loaded for
    the read and removed again, so a painted mask can be animated frame by frame. A movie
    (source 'MOVIE'): the same frame of the movie, read through a private scene's sequencer
    (movie_frame_pixels).
    """
    if image.source not in ("SEQUENCE", "MOVIE"):
        return _image_linear_rgb(name, image)
    from ..core import sequence as core_sequence

    start, offset, duration, cyclic = mask_image_user(image)
    number = core_sequence.image_user_frame(frame, start, offset, max(duration, 1), cyclic)
    if image.source == "MOVIE":
        return movie_frame_pixels(name, image, number)
    try:
        path = core_sequence.sequence_frame_path(
            bpy.path.abspath(image.filepath, library=image.library), number)
    except core_sequence.SequenceError as error:
        raise PaintError(f"object '{name}': emission mask '{image.name}': {error}") from None
    try:
        key = (path, os.path.getmtime(path), image.colorspace_settings.name)
    except OSError:
        raise PaintError(f"object '{name}': emission mask '{image.name}' has no file for "
                         f"frame {frame} (image frame {number}): '{path}' is missing") from None
    if key not in _SEQUENCE_CACHE:
        frame_image = bpy.data.images.load(path, check_existing=False)
        try:
            frame_image.colorspace_settings.name = image.colorspace_settings.name
            pixels = _image_linear_rgb(name, frame_image)
        finally:
            bpy.data.images.remove(frame_image)
        while len(_SEQUENCE_CACHE) >= _SEQUENCE_CACHE_SIZE:
            _SEQUENCE_CACHE.pop(next(iter(_SEQUENCE_CACHE)))
        _SEQUENCE_CACHE[key] = pixels
    return _SEQUENCE_CACHE[key]


def set_linear_colorspace(image) -> None:
    """Marks `image` as scene-linear Rec.709: the colour space is "Linear" up to Blender 3.6
    and "Linear Rec.709" since 4.0 (its OpenColorIO configuration renamed it). The names are
    an enum filled at run time, so each is tried (an unknown name is a TypeError)."""
    for candidate in ("Linear Rec.709", "Linear"):
        try:
            image.colorspace_settings.name = candidate
            return
        except TypeError:
            continue
    raise PaintError(f"image '{image.name}': Blender has no linear Rec.709 colour space")


def movie_frame_pixels(name, image, number) -> np.ndarray:
    """(H, W, 3) float32 linear pixels of frame `number` (1 = the first) of a movie image.

    Blender gives Python the pixels of a movie's frame only through a render: a private scene
    (removed again) shows the movie as a sequencer strip in the image's colour space; the
    frame's render result goes through an OpenEXR file in a temporary folder (float, linear)
    and is read back. Cached like image-sequence frames."""
    path = bpy.path.abspath(image.filepath, library=image.library)
    try:
        key = (path, os.path.getmtime(path), image.colorspace_settings.name, number)
    except OSError:
        raise PaintError(f"object '{name}': emission mask '{image.name}': the movie file "
                         f"'{path}' is missing") from None
    if key in _SEQUENCE_CACHE:
        return _SEQUENCE_CACHE[key]
    import tempfile

    scene = bpy.data.scenes.new("hirad_movie_reader")
    frame_image = None
    try:
        editor = scene.sequence_editor_create()
        # SequenceEditor.sequences is `strips` since Blender 4.4 (`sequences` went in 5.0).
        strips = editor.strips if bpy.app.version >= (4, 4, 0) else editor.sequences
        strip = strips.new_movie("hirad_movie", path, 1, 1)
        strip.colorspace_settings.name = image.colorspace_settings.name
        if strip.frame_final_duration < 1 or not strip.elements:
            raise PaintError(f"object '{name}': emission mask '{image.name}': Blender reads no "
                             f"frames from the movie '{path}'")
        width, height = strip.elements[0].orig_width, strip.elements[0].orig_height
        render = scene.render
        render.resolution_x, render.resolution_y = max(width, 1), max(height, 1)
        render.resolution_percentage = 100
        render.use_sequencer, render.use_compositing = True, False
        render.engine = "BLENDER_WORKBENCH"  # the strip is the whole image: no 3D render
        render.image_settings.file_format = "OPEN_EXR"
        render.image_settings.color_depth = "32"
        scene.view_settings.view_transform = "Standard"
        scene.frame_current = min(max(int(number), 1), strip.frame_final_duration)
        with bpy.context.temp_override(scene=scene):
            bpy.ops.render.render()
        with tempfile.TemporaryDirectory(prefix="hirad-movie-") as folder:
            exr = os.path.join(folder, "frame.exr")
            bpy.data.images["Render Result"].save_render(exr, scene=scene)
            frame_image = bpy.data.images.load(exr, check_existing=False)
            set_linear_colorspace(frame_image)
            pixels = _image_linear_rgb(name, frame_image)
    finally:
        if frame_image is not None:
            bpy.data.images.remove(frame_image)
        bpy.data.scenes.remove(scene)
    while len(_SEQUENCE_CACHE) >= _SEQUENCE_CACHE_SIZE:
        _SEQUENCE_CACHE.pop(next(iter(_SEQUENCE_CACHE)))
    _SEQUENCE_CACHE[key] = pixels
    return pixels


def _check_paint(name, what, values):
    if np.isfinite(values).all() and (values.size == 0 or values.min() >= 0.0):
        return
    raise PaintError(f"object '{name}': its {what} holds negative or non-finite values "
                     f"(NaN or inf): HiRad needs emission >= 0")


def _read_object(obj, source, depsgraph, want_colors, want_mask):
    """Per-loop arrays of an exported object: colors (L, 3) or None, uvs (L, 2) or None,
    loop triangles, counts (V, P, L), mask image and UV map name.

    A MESH chunk whose evaluated topology equals the original mesh (`source.writable`) reads
    the original mesh (cheap, no evaluation: what paint modes write); others read the
    evaluated mesh, as the export did.
    """
    name = source.name
    use_original = source.kind == "MESH" and source.writable
    holder = obj if use_original else obj.evaluated_get(depsgraph)
    mesh = obj.data if use_original else holder.to_mesh()
    try:
        out = {"counts": mesh_counts(mesh), "colors": None, "uvs": None}
        attribute = mesh.color_attributes.get(EMIT_ATTRIBUTE) if want_colors else None
        if attribute is not None:
            if attribute.domain not in ("CORNER", "POINT"):
                raise PaintError(f"object '{name}': '{EMIT_ATTRIBUTE}' must be a Face Corner "
                                 f"or Vertex color attribute, not {attribute.domain}")
            colors = _loop_colors(mesh, attribute)
            _check_paint(name, f"'{EMIT_ATTRIBUTE}' paint", colors)
            out["colors"] = colors
        if want_mask:
            uv_map = _resolve_uv_map(name, mesh, obj.hirad)
            uvs = np.empty(len(mesh.loops) * 2, np.float32)
            mesh.uv_layers[uv_map].data.foreach_get("uv", uvs)
            out["uvs"] = uvs.reshape(-1, 2)
            out["uv_map"] = uv_map
    finally:
        if not use_original:
            holder.to_mesh_clear()
    return out


def read_paint(context, exported: scene_data.ExportedScene, depsgraph=None) -> PaintInputs:
    """Reads the paint, masks and stencils of `context`'s view layer for the faces of
    `exported` (the solution's export). Raises PaintError for paint the user must fix."""
    depsgraph = depsgraph or context.evaluated_depsgraph_get()
    offsets = exported.corner_offsets
    num_corners = int(offsets[-1])
    face_strength = np.zeros(exported.num_faces)
    corner_colors = None
    paint_objects, triangle_sources, masks, warnings = [], [], [], []
    read_cache = {}
    for chunk, source in enumerate(exported.sources):
        if source.kind not in MESH_KINDS:
            continue
        obj = bpy.data.objects.get(source.name)
        if obj is None or obj.type != "MESH":
            continue
        props = obj.hirad
        # The original mesh says whether there is paint (modifiers carry the attribute on).
        want_colors = EMIT_ATTRIBUTE in obj.data.color_attributes
        mask_image = props.emit_mask
        if not want_colors and mask_image is None:
            continue
        image = mask_pixels(source.name, mask_image, context.scene.frame_current) \
            if mask_image is not None else None
        key = (source.name, source.kind == "MESH" and source.writable)
        arrays = read_cache.get(key)
        if arrays is None:
            arrays = _read_object(obj, source, depsgraph, want_colors, mask_image is not None)
            read_cache[key] = arrays
        f0, f1 = int(exported.chunk_faces[chunk]), int(exported.chunk_faces[chunk + 1])
        c0, c1 = int(offsets[f0]), int(offsets[f1])
        _, num_polygons, num_loops = arrays["counts"]
        if num_polygons != f1 - f0 or num_loops != c1 - c0:
            raise PaintError(f"object '{source.name}' has changed since the solve "
                             f"({num_polygons} polygons, {f1 - f0} solved): run HiRad Solve")
        corner_loop = exported.corner_loop[c0:c1]
        if arrays["colors"] is not None:
            if corner_colors is None:
                corner_colors = np.zeros((num_corners, 3), np.float32)
            corner_colors[c0:c1] = arrays["colors"][corner_loop]
            face_strength[f0:f1] = float(props.emit_strength)
            paint_objects.append(source.name)
            if arrays["colors"].max(initial=0.0) > paint.BLACK:
                triangle_sources.append((chunk, source.name, key[1]))
        if image is not None:
            _check_paint(source.name, f"emission mask '{mask_image.name}'", image)
            uvs = arrays["uvs"][corner_loop]
            if not np.isfinite(uvs).all():
                raise PaintError(f"object '{source.name}': UV map '{arrays['uv_map']}' holds "
                                 f"non-finite coordinates")
            masks.append(MaskInput(chunk, source.name, image, uvs, float(props.emit_strength),
                                   mask_image.name, arrays["uv_map"]))
    stencils = read_stencils(context, depsgraph)
    suns = sun.read_suns(context, depsgraph)
    return PaintInputs(content_hash(exported), corner_colors, face_strength, paint_objects,
                       triangle_sources, depsgraph, masks, stencils,
                       stencil_tolerance(context.scene), warnings, suns=suns,
                       sun_options=sun.sun_options(context.scene),
                       sun_openings=sun.opening_faces(exported) if suns else None)


def painted_triangles(inputs: PaintInputs, exported: scene_data.ExportedScene):
    """Blender's loop triangles of the painted faces, as ((T, 3) exported corner indices,
    (T,) exported face indices): what vertex_paint_lights interpolates the paint over."""
    offsets = exported.corner_offsets
    peak = np.maximum.reduceat(inputs.corner_colors.max(axis=1), offsets[:-1]) \
        if exported.num_faces else np.zeros(0)
    corners, faces = [np.zeros((0, 3), np.int64)], [np.zeros(0, np.int64)]
    for chunk, name, use_original in inputs.triangle_sources:
        obj = bpy.data.objects[name]
        holder = obj if use_original else obj.evaluated_get(inputs.depsgraph)
        mesh = obj.data if use_original else holder.to_mesh()
        try:
            tris = mesh_loop_triangles(mesh)
        finally:
            if not use_original:
                holder.to_mesh_clear()
        tri_corners, tri_faces = _exported_triangles(exported, chunk, tris)
        keep = peak[tri_faces] > paint.BLACK
        corners.append(tri_corners[keep])
        faces.append(tri_faces[keep])
    return np.concatenate(corners), np.concatenate(faces)


def _exported_triangles(exported, chunk, tris):
    """Blender loop triangles ((T, 3) loops, (T,) polygons) of a chunk's mesh -> ((T, 3)
    exported corner indices, (T,) exported face indices)."""
    loops, polygons = tris
    offsets = exported.corner_offsets
    f0, f1 = int(exported.chunk_faces[chunk]), int(exported.chunk_faces[chunk + 1])
    c0, c1 = int(offsets[f0]), int(offsets[f1])
    corner_of_loop = np.empty(c1 - c0, np.int64)
    corner_of_loop[exported.corner_loop[c0:c1]] = np.arange(c0, c1)
    face_of_polygon = np.empty(f1 - f0, np.int64)
    face_of_polygon[exported.face_polygon[f0:f1]] = np.arange(f0, f1)
    return corner_of_loop[loops], face_of_polygon[polygons]


def stencil_objects(view_layer):
    """The visible stencil mesh objects of a view layer (original objects)."""
    return [obj for obj in view_layer.objects
            if obj.type == "MESH" and obj.hirad.is_stencil and not obj.hirad.exclude
            and obj.visible_get(view_layer=view_layer)]


def read_stencils(context, depsgraph=None) -> List[StencilInput]:
    """The visible stencils' evaluated world polygons and emissions."""
    depsgraph = depsgraph or context.evaluated_depsgraph_get()
    out = []
    for obj in stencil_objects(context.view_layer):
        props = obj.hirad
        emission = np.array(props.stencil_color[:3], np.float64) * float(props.stencil_strength)
        evaluated = obj.evaluated_get(depsgraph)
        matrix = np.array(evaluated.matrix_world, np.float64)
        arrays = read_mesh(evaluated)
        world = scene_data.transform_points(arrays["vertices"], matrix)
        sizes = arrays["face_sizes"]
        points = world[arrays["face_indices"]]
        polygons = np.split(points, np.cumsum(sizes)[:-1]) if len(sizes) else []
        out.append(StencilInput(obj.name, polygons, emission))
    return out


# ---------------------------------------------------------------------------------------------
# Conversion


def paint_lights(inputs: PaintInputs, exported: scene_data.ExportedScene) -> list:
    """The desired lights (core.lights.DesiredLight) of what `read_paint` read, on `exported`'s
    faces: vertex paint, then masks (object by object), then stencils, then the suns through
    the openings (blender/sun.py, core/sun.py)."""
    lights = []
    if inputs.corner_colors is not None:
        geometry = scene_geometry(exported)
        tri_corners, tri_faces = painted_triangles(inputs, exported)
        try:
            lights += paint.vertex_paint_lights(
                geometry, inputs.corner_colors, inputs.face_strength,
                loop_triangles=tri_corners, loop_triangle_faces=tri_faces)
        except ValueError as error:
            names = ", ".join(inputs.paint_objects)
            raise PaintError(f"vertex paint of {names}: {error}") from error
    for mask in inputs.masks:
        if not mask.strength > 0.0:
            continue
        try:
            lights += _mask_lights(exported, mask)
        except ValueError as error:
            raise PaintError(f"object '{mask.name}': emission mask '{mask.image_name}' over UV "
                             f"map '{mask.uv_map}': {error}") from error
    polygons, emissions, owners = [], [], []
    for item in inputs.stencils:
        for polygon in item.polygons:
            polygons.append(polygon)
            emissions.append(item.emission)
            owners.append(item.name)
    if polygons:
        try:
            lights += _stencil_lights(exported, polygons, np.array(emissions), inputs.tolerance)
        except ValueError as error:
            raise PaintError(f"stencils ({', '.join(sorted(set(owners)))}): {error}") from error
    if inputs.suns:
        lights += sun.lights_for(inputs.suns, inputs.sun_options, exported,
                                 scene_geometry(exported))
    return lights


# The stencils' lights of the last few stencil layouts, by content: a live-mode tick that
# changed only paint does not clip the stencils again (4 ms on the Cornell sample's window).
_STENCIL_LIGHT_CACHE: dict = {}


def _stencil_lights(exported, polygons, emissions, tolerance) -> list:
    digest = hashlib.blake2b(digest_size=16)
    digest.update(np.float64(tolerance).tobytes())
    digest.update(np.ascontiguousarray(emissions, np.float64).tobytes())
    for polygon in polygons:
        digest.update(np.asarray(np.shape(polygon), np.int64).tobytes())
        digest.update(np.ascontiguousarray(polygon, np.float64).tobytes())
    key = (content_hash(exported), digest.hexdigest())
    if key not in _STENCIL_LIGHT_CACHE:
        lights = stencil.stencil_lights(scene_geometry(exported), polygons, emissions,
                                        tolerance=tolerance)
        while len(_STENCIL_LIGHT_CACHE) >= _MASK_LIGHT_CACHE_SIZE:
            _STENCIL_LIGHT_CACHE.pop(next(iter(_STENCIL_LIGHT_CACHE)))
        _STENCIL_LIGHT_CACHE[key] = lights
    return _copies(_STENCIL_LIGHT_CACHE[key])


def _copies(lights) -> list:
    """Copies of cached lights: callers (LightSync) may hold on to them and must not share
    the arrays."""
    return [dataclasses.replace(light, emission=light.emission.copy(),
                                mask=None if light.mask is None else light.mask.copy(),
                                uvs=None if light.uvs is None else light.uvs.copy(),
                                polygon=None if light.polygon is None else light.polygon.copy())
            for light in lights]


# The lights of the last few masks converted, by content: a mask that did not change between
# two updates (a live-mode tick, a sequence frame) is not converted again (14 ms for the Cornell
# sample's 256^2 blob, most of an FE update's wall time).
_MASK_LIGHT_CACHE: dict = {}
_MASK_LIGHT_CACHE_SIZE = 8


def _mask_lights(exported: scene_data.ExportedScene, mask: MaskInput) -> list:
    key = (content_hash(exported), mask.digest())
    if key not in _MASK_LIGHT_CACHE:
        lights = paint.texture_paint_lights(chunk_geometry(exported, mask.chunk), mask.image,
                                            mask.uvs, mask.strength)
        while len(_MASK_LIGHT_CACHE) >= _MASK_LIGHT_CACHE_SIZE:
            _MASK_LIGHT_CACHE.pop(next(iter(_MASK_LIGHT_CACHE)))
        _MASK_LIGHT_CACHE[key] = lights
    return _copies(_MASK_LIGHT_CACHE[key])


def describe_face(exported: scene_data.ExportedScene, face: int) -> str:
    """"object 'Wall' polygon 3" for a solver face id (messages)."""
    if not 0 <= face < exported.num_faces:
        return f"face {face}"
    source = exported.sources[int(exported.face_chunk[face])]
    return f"object '{source.name}' polygon {int(exported.face_polygon[face])}"


# ---------------------------------------------------------------------------------------------
# The emitter hook: is anything painted? (so a scene lit only by paint is not refused)


def has_painted_lights(context) -> bool:
    """True when a visible, exported mesh has non-black `hirad_emit` paint or mask pixels with
    emit_strength > 0, or a visible stencil has a non-zero emission, or a visible Sun lamp
    shines (blender/sun.py)."""
    context.evaluated_depsgraph_get()  # syncs view_layer.objects with the collections
    view_layer = context.view_layer
    if sun.has_sun(context):
        return True
    for obj in view_layer.objects:
        if obj.type != "MESH" or not obj.visible_get(view_layer=view_layer):
            continue
        props = obj.hirad
        if props.exclude:
            continue
        if props.is_stencil:
            if max(props.stencil_color[:3]) * props.stencil_strength > 0.0:
                return True
            continue
        if not props.emit_strength > 0.0:
            continue
        attribute = obj.data.color_attributes.get(EMIT_ATTRIBUTE)
        if attribute is not None and len(attribute.data):
            if _loop_colors(obj.data, attribute).max() > paint.BLACK:
                return True
        image = props.emit_mask
        if image is not None and image.size[0] * image.size[1] > 0:
            try:
                if _image_linear_rgb(obj.name, image).max() > paint.BLACK:
                    return True
            except PaintError:
                continue
    return False
