"""HiRad's properties: `obj.hirad` (per object) and `scene.hirad` (settings), plus the readers
that turn `scene.hirad` into the core dataclasses (core/settings.py)."""

import bpy
from bpy.props import (
    BoolProperty,
    CollectionProperty,
    EnumProperty,
    FloatProperty,
    FloatVectorProperty,
    IntProperty,
    PointerProperty,
    StringProperty,
)

from ..core import settings as core_settings

QUALITY_ITEMS = [
    ("DRAFT", "Draft", "Coarse refinement, few shadow rays: fast previews"),
    ("MEDIUM", "Medium", "Balanced refinement and shadow rays"),
    ("HIGH", "High", "Fine refinement, many shadow rays: final bakes"),
    ("CUSTOM", "Custom", "Use the BF epsilon and shadow rays below"),
]

METHOD_ITEMS = [
    ("AR", "Adaptive Refine", "Refine the lit face's quadtree under the light (paper §3.1)"),
    ("FE", "Fractional Emissivity", "Existing elements emit their covered fraction (§3.2)"),
    ("NAIVE", "Naive", "Full re-solve with the lights as geometry (reference)"),
]


class HiRadPreviewSlot(bpy.types.PropertyGroup):
    """One material slot as it was before the preview: its link and object-level material."""

    link: StringProperty(name="Link", default="DATA")
    material: PointerProperty(name="Object Material", type=bpy.types.Material)


class HiRadObjectProperties(bpy.types.PropertyGroup):
    """Per-object HiRad settings (`obj.hirad`); names are stable."""

    emit_strength: FloatProperty(
        name="Emission Strength",
        description="Scales this object's painted emission (the hirad_emit paint and the mask): "
        "radiance in W sr^-1 m^-2 per unit of paint",
        default=1.0,
        min=0.0,
        soft_max=100.0,
    )
    emit_mask: PointerProperty(
        name="Emission Mask",
        description="Painted mask image; its color times the strength is the emission",
        type=bpy.types.Image,
    )
    emit_uv_map: StringProperty(
        name="Mask UV Map",
        description="UV map the mask uses; empty means the active UV map",
        default="",
    )
    is_stencil: BoolProperty(
        name="Stencil",
        description="A flat mesh whose polygons light the surface they lie on (within 1 mm); "
        "not exported as geometry",
        default=False,
    )
    stencil_color: FloatVectorProperty(
        name="Stencil Color",
        description="Emission color of the stencil's light",
        size=3,
        subtype="COLOR",
        default=(1.0, 1.0, 1.0),
        min=0.0,
        soft_max=1.0,
    )
    stencil_strength: FloatProperty(
        name="Stencil Strength",
        description="Radiance of the stencil's light (W sr^-1 m^-2) per unit of color",
        default=1.0,
        min=0.0,
        soft_max=100.0,
    )
    exclude: BoolProperty(
        name="Exclude",
        description="Leave this object out of the HiRad solution",
        default=False,
    )
    is_opening: BoolProperty(
        name="Opening",
        description="A window hole or skylight: the sun shines through it (it blocks no sun "
        "and receives none). It stays in the solution with its material: black lets bounce "
        "light escape, an Emission is sky light",
        default=False,
    )
    lightmap_resolution: IntProperty(
        name="Lightmap Resolution",
        description="Texels per side of this object's lightmap; 0 = from the scene's texel "
        "density",
        default=0,
        min=0,
        max=16384,
    )
    lightmap_uv_map: StringProperty(
        name="Lightmap UV Map",
        description="UV map this object's lightmap uses (never changed by HiRad); empty = the "
        "scene's choice, or hirad_lightmap, made with Lightmap Pack if absent",
        default="",
    )
    # The material slots as they were before the preview (restored exactly on toggle-off).
    preview_active: BoolProperty(name="Preview Active", default=False, options={"HIDDEN"})
    preview_added_slot: BoolProperty(name="Preview Added Slot", default=False,
                                     options={"HIDDEN"})
    preview_slots: CollectionProperty(type=HiRadPreviewSlot, options={"HIDDEN"})


def _apply_quality(self, context):
    """Preset -> the displayed values, so the fields show what a solve will use."""
    if self.quality != "CUSTOM":
        preset = core_settings.PRESETS[core_settings.Quality(self.quality)]
        self.bf_epsilon = preset.bf_epsilon
        self.visibility_rays = preset.visibility_rays


class HiRadSceneProperties(bpy.types.PropertyGroup):
    """Scene-wide HiRad settings (`scene.hirad`)."""

    quality: EnumProperty(name="Quality", items=QUALITY_ITEMS, default="MEDIUM",
                          update=_apply_quality)
    bf_epsilon: FloatProperty(
        name="BF Epsilon",
        description="Refinement threshold relative to the emitted power; 0 refines uniformly",
        default=3e-3,
        min=0.0,
        soft_max=0.1,
        precision=5,
        step=0.01,
    )
    min_area: FloatProperty(
        name="Min Area",
        description="Smallest element, in scene units squared; 0 means automatic "
        "(2e-5 of the total surface area)",
        default=0.0,
        min=0.0,
        precision=6,
    )
    visibility_rays: IntProperty(
        name="Shadow Rays",
        description="Jittered shadow rays per link; 0 turns occlusion off",
        default=16,
        min=0,
        max=1024,
    )
    max_iterations: IntProperty(name="Max Iterations", default=100, min=1, max=10000,
                                description="Cap on refinement passes")
    tolerance: FloatProperty(name="Tolerance", default=1e-4, min=1e-12, max=1.0, precision=6,
                             description="Convergence: largest change of a sweep relative to "
                             "the largest radiosity")
    threads: IntProperty(name="Threads", default=0, min=0, max=1024,
                         description="Worker threads; 0 means all cores")
    seed: IntProperty(name="Seed", default=1, min=0, description="Seed of the visibility jitter")
    clustering: EnumProperty(
        name="Clustering",
        items=[("AUTO", "Auto", "Cluster scenes of more than 1000 patches"),
               ("ON", "On", "Group patches into clusters that exchange light as a whole: "
                "large scenes solve in near-linear time"),
               ("OFF", "Off", "Link every pair of patches first (quadratic in the faces)")],
        default="AUTO",
        description="Cluster hierarchy above the patches instead of linking every pair first")
    update_method: EnumProperty(name="Update Method", items=METHOD_ITEMS, default="AR",
                                description="How light changes reach the solution")
    paint_on_solve: BoolProperty(name="Painted Lights on Solve", default=True,
                                 description="Right after HiRad Solve, add the painted lights "
                                 "(paint, masks, stencils) by the update method (naive when "
                                 "nothing else emits); off leaves the base lighting only")
    lightmap_resolution: IntProperty(name="Lightmap Resolution", default=256, min=8,
                                     max=16384, description="Texels per side of objects "
                                     "whose own resolution is 0, when the texel density is 0")
    lightmap_texel_density: FloatProperty(name="Texel Density", default=0.0, min=0.0,
                                          soft_max=1024.0, description="Texels per scene "
                                          "unit of length for objects whose own resolution "
                                          "is 0 (a power-of-two square side); 0 = they use "
                                          "the Lightmap Resolution")
    lightmap_margin: IntProperty(name="Margin", default=4, min=0, max=64,
                                 description="Seam dilation in texels")
    lightmap_gather: EnumProperty(
        name="Final Gather", default="ADAPTIVE",
        items=[("ADAPTIVE", "Adaptive", "Gather the light at the texels where it varies "
                "(corners of blocks of 8, split down where interpolation would miss a "
                "shadow or a light's edge) and interpolate it between them"),
               ("EVERY_TEXEL", "Every Texel", "Gather the light at every texel: slowest"),
               ("OFF", "Off", "The elements' smooth reconstruction: fastest, further from "
                "the true light")],
        description="How the lightmaps read the light: the final gather recomputes it at "
        "each point from the point itself (its own form factors and shadow rays)")
    lightmap_uv_map: StringProperty(name="UV Map", default="",
                                    description="UV map for lightmaps; empty means "
                                    "hirad_lightmap (made with Lightmap Pack if absent)")
    lightmap_output_dir: StringProperty(name="Output", default="//hirad/",
                                        subtype="DIR_PATH",
                                        description="Folder for the lightmap images")
    lightmap_save_exr: BoolProperty(name="Save EXR", default=True,
                                    description="Save each lightmap as OpenEXR (float32) "
                                    "<object>.exr, which the image then reads")
    lightmap_save_png: BoolProperty(name="Save PNG", default=False,
                                    description="Also save an 8-bit PNG with the exposure")
    lightmap_exposure: FloatProperty(name="Exposure", default=0.0, soft_min=-10.0,
                                     soft_max=10.0, description="PNG exposure in stops")
    sun_texel_size: FloatProperty(name="Sun Texel Size", default=0.0, min=0.0, precision=4,
                                  description="Texel side of the sun masks, in scene units; "
                                  "0 = the square root of Min Area (the finest elements). At "
                                  "most 256 texels along a face's side")
    sun_supersample: IntProperty(name="Sun Supersampling", default=2, min=1, max=16,
                                 description="Rays along a sun-mask texel's side (its square "
                                 "per texel): smoother sun-patch edges")
    preview_target: EnumProperty(
        name="Preview", default="LIGHTMAPS",
        items=[("LIGHTMAPS", "Lightmaps", "Show each object's lightmap image (hirad_<object>, "
                "on its lightmap UV map), made at the preview's texel density and kept "
                "current by the live mode: the light at texel resolution"),
               ("VERTEX_COLORS", "Vertex Colors", "Show the baked hirad_radiosity color "
                "attribute: the light at the mesh's corners")],
        description="What HiRad Preview shows; objects that cannot get a lightmap show their "
        "baked vertex colors")
    preview_texel_density: FloatProperty(
        name="Preview Texel Density", default=0.0, min=0.0, soft_max=1024.0,
        description="Texels per scene unit of length of the lightmap preview (separate from "
        "the final bake's); 0 = automatic, about 25,000 texels over the scene")
    live_method: EnumProperty(name="Live Method", items=METHOD_ITEMS, default="FE",
                              description="How the live mode applies paint changes")
    preview_active: BoolProperty(name="Preview Active", default=False, options={"HIDDEN"})
    preview_color_type: StringProperty(name="Viewport Color Before Preview", default="",
                                       options={"HIDDEN"})
    preview_shading_type: StringProperty(name="Viewport Shading Before Preview", default="",
                                         options={"HIDDEN"})


def solver_settings(props) -> core_settings.SolverSettings:
    """`scene.hirad` -> the SolverSettings a solve uses (the preset's values unless CUSTOM)."""
    custom = core_settings.SolverSettings(
        bf_epsilon=float(props.bf_epsilon),
        min_area=core_settings.min_area_or_auto(float(props.min_area)),
        visibility_rays=int(props.visibility_rays),
        max_iterations=int(props.max_iterations),
        tolerance=float(props.tolerance),
        threads=int(props.threads),
        seed=int(props.seed),
        clustering={"AUTO": "auto", "ON": True, "OFF": False}[props.clustering],
    )
    return core_settings.resolve_settings(core_settings.Quality(props.quality), custom)


CLASSES = (HiRadPreviewSlot, HiRadObjectProperties, HiRadSceneProperties)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Object.hirad = PointerProperty(type=HiRadObjectProperties)
    bpy.types.Scene.hirad = PointerProperty(type=HiRadSceneProperties)


def unregister():
    del bpy.types.Scene.hirad
    del bpy.types.Object.hirad
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
