"""The lightmap preview: each object's lightmap image in the viewport, kept current from
prepared samples.

`hirad.preview` with `scene.hirad.preview_target` 'LIGHTMAPS' shows, on every object of the
solution that can get a lightmap, its `hirad_<object>` image (the image `hirad.bake_lightmaps`
writes, `lightmaps.lightmap_image`) through a material of its own: UV Map (the object's
lightmap UV map, `hirad_lightmap` made by Lightmap Pack when missing) -> Image Texture ->
Emission (strength 1) -> Material Output. Material Preview and Rendered shading (EEVEE and
Cycles) then show the radiance as the solver has it, at texel resolution: a painted window's
panes on a wall and the patch of light they throw on the floor.

The preview's images are made at `scene.hirad.preview_texel_density` texels per scene unit
(0: about PREVIEW_TEXELS texels over the objects' surfaces), separately from the final bake's
resolution; they are images in memory (GENERATED), never written to files. Each object's
texels are a `core.lightmap.PreparedLightmap` (the adaptive final gather's texels as prepared
samples of the solver), so after a light update a refresh is a sparse product over the
gathered texels, then the same interpolation, margins and pixels as `hirad.bake_lightmaps`:
the preview's pixels are a bake's at the same resolution. An image whose pixels did not
change is not uploaded again; a changed one gets one `foreach_set` and one `update()`.

`LightmapPreview` holds that state for one solver and one export; `current_preview` keeps the
one of the session's solution (made again after a new solve or when the objects' lightmap
geometry changed). Nothing here holds a bpy reference across calls: objects, images and
materials are found by name (undo and file loads invalidate references).
"""

from __future__ import annotations

import dataclasses
import time
from typing import Dict, List, Optional

import bpy
import numpy as np

from ..core import lightmap as core_lightmap
from ..core import scene_data
from ..core import sequence as core_sequence
from . import lightmaps, preview

MATERIAL_PREFIX = "HiRad Lightmap "
MATERIAL_MARK = preview.LIGHTMAP_MARK  # custom property of the preview's materials
# At texel density 0 the preview spreads about this many texels over the objects' surfaces
# (the Cornell box: about 64 x 64 on each wall).
PREVIEW_TEXELS = 25_000
MIN_SIZE, MAX_SIZE = 8, 2048  # a preview image's side, texels
# A new light's shape at each texel (solver.sample_points' new_light_shapes) costs a quadtree
# per link for a mask: on the Cornell box at 40 texels a metre 0.4 s a paint change instead of
# 4 ms, for the direct light of unshadowed receivers alone (the ceiling next to a new patch
# 24% -> 1%; shadows need rays). The preview settles instead.
NEW_LIGHT_SHAPES = False


class PreviewError(RuntimeError):
    """The lightmap preview cannot be made; the message tells the user what to do."""


def preview_density(exported, chunks, density: float) -> float:
    """Texels per scene unit of the preview: `density` if > 0, else the density that puts
    about PREVIEW_TEXELS texels on the surfaces of the exported `chunks`."""
    if density > 0.0:
        return float(density)
    areas = scene_data.face_areas(exported.vertices, exported.face_sizes, exported.face_indices)
    area = sum(float(areas[exported.chunk_face_range(c)].sum()) for c in chunks)
    return float(np.sqrt(PREVIEW_TEXELS / area)) if area > 0.0 else 1.0


def preview_size(area: float, density: float, fill: float) -> int:
    """Side (texels) of an object's square preview image: its surface `area` at `density`
    texels per unit, its UV islands covering `fill` of the map (not rounded to a power of
    two: a preview wants its texel count, not a mip chain)."""
    return core_lightmap.lightmap_size(area, density, power_of_two=False,
                                       fill=float(np.clip(fill, 1e-3, 1.0)),
                                       min_size=MIN_SIZE, max_size=MAX_SIZE)


def lightmap_material(object_name: str, image_name: str, uv_map: str):
    """The preview material of `object_name` (marked MATERIAL_MARK), made or rebuilt: UV Map
    `uv_map` -> Image Texture `image_name` (linear filtering, extended edges) -> Emission
    (strength 1) -> Material Output."""
    material = next((m for m in bpy.data.materials if m.get(MATERIAL_MARK) == object_name),
                    None)
    if material is None:
        material = bpy.data.materials.new(MATERIAL_PREFIX + object_name)
        material[MATERIAL_MARK] = object_name
    preview.image_emission_nodes(material, bpy.data.images[image_name], uv_map)
    return material


@dataclasses.dataclass
class PreviewObject:
    """One object's preview: its texels and how they are kept current.

    prepared: its PreparedLightmap (None with the final gather off: then each refresh reads
    the smooth reconstruction). pixels: the RGBA floats last uploaded (None before the
    first upload).
    """

    name: str
    chunk: int
    uv_map: str
    size: int
    samples: object
    dilation: core_sequence.DilationPlan
    prepared: Optional[core_lightmap.PreparedLightmap]
    pixels: Optional[np.ndarray] = None
    settled: bool = True  # its values are a fresh gather's (a bake's) for the lights now


@dataclasses.dataclass
class RefreshTimes:
    """Seconds of one refresh: `values` (the prepared samples' sparse product, the
    interpolated texels, the emission), `upload` (margins, pixels, foreach_set and update of
    the changed images); how many images were uploaded and how many texels changed."""

    values: float = 0.0
    upload: float = 0.0
    images: int = 0
    texels_changed: int = 0


class LightmapPreview:
    """The preview's state for one solver and export (see the module docstring).

    Made by `build`; `refresh()` brings every image to the solver's current solution.
    """

    def __init__(self, solver, exported, objects: List[PreviewObject], requested: float,
                 density: float, gather: str, warnings: List[str]):
        self.solver = solver
        self.exported = exported
        self.objects = objects
        self.requested_density = requested  # the setting it was made for (0: automatic)
        self.density = density  # texels per scene unit
        self.gather = gather
        self.warnings = warnings

    @property
    def texels(self) -> int:
        return sum(len(o.samples.texel) for o in self.objects)

    def matches(self, result, density: float, gather: str) -> bool:
        """Whether this preview serves `result` at these settings."""
        return (self.solver is result.solver and self.exported is result.exported
                and self.gather == gather and self.requested_density == density)

    @property
    def settled(self) -> bool:
        """Whether every image holds a fresh gather's values (a bake's) for the lights now."""
        return all(item.settled for item in self.objects)

    def lights_changed(self) -> None:
        """After a light update: the images are refreshed by the sparse product until settled."""
        for item in self.objects:
            if item.prepared is not None:
                item.settled = False

    def settle(self, budget: Optional[float] = None) -> RefreshTimes:
        """Gathers the texels of objects not settled again (a new PreparedLightmap each, whose
        plan and gathers are a bake's for the lights now) and uploads them, object by object,
        until `budget` seconds are spent (None: all). Returns the times."""
        times = RefreshTimes()
        start = time.perf_counter()
        for item in self.objects:
            if item.settled:
                continue
            if budget is not None and time.perf_counter() - start >= budget:
                break
            t0 = time.perf_counter()
            item.prepared = prepare(self.solver, item.samples, self.gather)
            item.settled = True
            times.values += time.perf_counter() - t0
            self._refresh_item(item, times)
        return times

    def refresh(self) -> RefreshTimes:
        """Brings every preview image to the solver's current solution; returns the times."""
        times = RefreshTimes()
        for item in self.objects:
            self._refresh_item(item, times)
        return times

    def _refresh_item(self, item: PreviewObject, times: RefreshTimes) -> None:
        """Refreshes one object's values and uploads its image if its pixels changed."""
        t0 = time.perf_counter()
        if item.prepared is not None:
            values = item.prepared.values()
        else:
            values = core_lightmap.bake(self.solver, item.samples, gather=False)[
                item.samples.row, item.samples.col]
        t1 = time.perf_counter()
        rgb = np.zeros((item.size * item.size, 3), np.float32)
        rgb[item.samples.texel] = values
        rgb = item.dilation.apply(rgb.reshape(item.size, item.size, 3))
        pixels = core_lightmap.to_rgba_float(rgb).ravel()
        image = lightmaps.find_lightmap_image(item.name)
        unchanged = (item.pixels is not None and image is not None
                     and tuple(image.size) == (item.size, item.size)
                     and np.array_equal(pixels, item.pixels))
        if not unchanged:
            if item.pixels is not None and item.pixels.shape == pixels.shape:
                times.texels_changed += int(np.count_nonzero(
                    (pixels != item.pixels).reshape(-1, 4).any(axis=1)))
            else:
                times.texels_changed += item.size * item.size
            image = lightmaps.lightmap_image(item.name, item.size, item.size,
                                             file_backed=False)
            image.pixels.foreach_set(pixels)
            image.update()
            item.pixels = pixels
            times.images += 1
        t2 = time.perf_counter()
        times.values += t1 - t0
        times.upload += t2 - t1


def prepare(solver, samples, gather: str) -> Optional[core_lightmap.PreparedLightmap]:
    """An object's texels as a PreparedLightmap of `solver` (None with the final gather off).

    A light added later reaches them by the sparse product through the radiosities
    (exact_new_lights=False): a paint stroke is a new light, and gathering every link to the
    painted face again would take seconds. Until `LightmapPreview.settle` gathers them again,
    such a light's direct light on other surfaces is its mean over the elements it lies on.
    """
    block = core_lightmap.GATHER_MODES[gather].get("block")
    if block is None:
        return None
    return core_lightmap.PreparedLightmap(solver, samples, block, exact_new_lights=False,
                                          new_light_shapes=NEW_LIGHT_SHAPES)


def build(context, result, density: float, options: lightmaps.LightmapOptions) -> LightmapPreview:
    """The lightmap preview of `result` (the current SolveResult): every writable mesh object
    of the solve with its lightmap UV map (made where missing), its texels at the preview's
    density (`density`, 0 = automatic), prepared for refreshes. Per-object problems become
    warnings; PreviewError when no object can get a lightmap."""
    exported = result.exported
    objects = bpy.data.objects
    chunks, warnings = lightmaps.lightmap_candidates(result, objects)
    texel_density = preview_density(exported, chunks, density)
    offsets = exported.corner_offsets
    areas = scene_data.face_areas(exported.vertices, exported.face_sizes, exported.face_indices)
    ready = []
    for chunk in chunks:
        obj = objects[exported.sources[chunk].name]
        uv_name = lightmaps.uv_map_name(obj, options)
        hint = preview_size(float(areas[exported.chunk_face_range(chunk)].sum()),
                            texel_density, lightmaps.PACK_FILL_GUESS)
        try:
            lightmaps.ensure_uv_map(context, obj, uv_name, lightmaps.PACK_MARGIN_PX / hint)
        except lightmaps.LightmapError as error:
            warnings.append(str(error))
            continue
        ready.append((chunk, obj.name, uv_name))
    depsgraph = context.evaluated_depsgraph_get()
    items = []
    for chunk, name, uv_name in ready:
        obj = objects[name]
        evaluated = obj.evaluated_get(depsgraph)
        mesh = evaluated.to_mesh()
        try:
            uv, world, face_id = lightmaps.object_triangles(exported, chunk, mesh, uv_name,
                                                            offsets)
        except lightmaps.LightmapError as error:
            warnings.append(str(error))
            continue
        finally:
            evaluated.to_mesh_clear()
        if len(uv) == 0:
            continue
        size = preview_size(core_lightmap.surface_area(world), texel_density,
                            lightmaps.uv_coverage(uv))
        try:
            samples = core_lightmap.texel_samples(uv, world, face_id, size, size)
        except ValueError as error:
            warnings.append(f"object '{name}': UV map '{uv_name}': {error}")
            continue
        items.append(PreviewObject(name, chunk, uv_name, size, samples,
                                   core_sequence.DilationPlan(samples.mask, options.margin),
                                   prepare(result.solver, samples, options.gather)))
    if not items:
        raise PreviewError("no object of the solution can get a lightmap"
                           + (f": {warnings[0]}" if warnings else ""))
    return LightmapPreview(result.solver, exported, items, float(density), texel_density,
                           options.gather, warnings)


# The session's preview (one solution at a time).
_CURRENT: Dict[str, Optional[LightmapPreview]] = {"preview": None}


def clear() -> None:
    _CURRENT["preview"] = None


def kept() -> Optional[LightmapPreview]:
    """The session's lightmap preview, if one was made."""
    return _CURRENT["preview"]


def current_preview(context, result, options: lightmaps.LightmapOptions,
                    rebuild: bool = False) -> LightmapPreview:
    """The preview of `result` at the scene's preview settings: the one kept if it still
    serves them, else made (build) and kept."""
    density = float(context.scene.hirad.preview_texel_density)
    kept = _CURRENT["preview"]
    if rebuild or kept is None or not kept.matches(result, density, options.gather):
        kept = build(context, result, density, options)
        _CURRENT["preview"] = kept
    return kept


def show(preview_state: LightmapPreview) -> int:
    """Puts each previewed object's lightmap material on all its slots (preview.py records
    the user's slots first); returns how many objects. The images must exist (refresh)."""
    count = 0
    for item in preview_state.objects:
        obj = bpy.data.objects.get(item.name)
        image = lightmaps.find_lightmap_image(item.name)
        if obj is None or image is None:
            continue
        preview.show_material(obj, lightmap_material(item.name, image.name, item.uv_map))
        count += 1
    return count


def show_existing(context, options: lightmaps.LightmapOptions) -> int:
    """Without a solution: shows the `hirad_<object>` images that exist already (a bake's, or
    a preview saved with the file) on their objects' lightmap UV maps; returns how many."""
    count = 0
    for obj in context.view_layer.objects:
        if obj.type != "MESH" or obj.hirad.is_stencil or obj.hirad.exclude:
            continue
        image = lightmaps.find_lightmap_image(obj.name)
        uv_name = lightmaps.uv_map_name(obj, options)
        if image is None or obj.data.uv_layers.get(uv_name) is None:
            continue
        material = lightmap_material(obj.name, image.name, uv_name)
        if not obj.hirad.preview_active:
            preview.apply_preview(obj, material)
        count += 1
    return count


def show_vertex_colors_elsewhere(context) -> int:
    """The vertex-colour preview on the view layer's objects with baked colors that show no
    lightmap (they cannot get one: instances, topology-changing modifiers); how many."""
    material = None
    count = 0
    for obj in context.view_layer.objects:
        if preview.has_baked_colors(obj) and not obj.hirad.preview_active:
            material = material or preview.preview_material()
            preview.apply_preview(obj, material)
            count += 1
    return count


@dataclasses.dataclass
class Shown:
    """What `enable` did: objects showing a lightmap, objects showing vertex colors, the
    warnings, the texels previewed and the refresh's times (0 and None when existing images
    were shown without a solution)."""

    lightmaps: int
    vertex_colors: int
    warnings: List[str]
    texels: int = 0
    times: Optional[RefreshTimes] = None


def enable(context, result) -> Shown:
    """The lightmap preview on: with `result` (the current solution, or None), each object's
    preview image is made or refreshed from it and shown; without one, the `hirad_<object>`
    images already in the file are shown. Raises PreviewError when nothing can be shown."""
    options = lightmaps.lightmap_options(context.scene.hirad)
    if result is None:
        count = show_existing(context, options)
        if count == 0:
            raise PreviewError("no HiRad solution and no lightmap images: run HiRad Solve "
                               "(the lightmap preview is made from the solution)")
        return Shown(count, show_vertex_colors_elsewhere(context), [])
    state = current_preview(context, result, options)
    times = state.refresh()
    count = show(state)
    return Shown(count, show_vertex_colors_elsewhere(context), list(state.warnings),
                 state.texels, times)


def showing(context) -> bool:
    """Whether the scene's preview is on and shows lightmaps (the live mode refreshes them)."""
    props = context.scene.hirad
    return bool(props.preview_active) and props.preview_target == "LIGHTMAPS"
