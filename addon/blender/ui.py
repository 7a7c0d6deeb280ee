"""The "HiRad" tab of the 3D View sidebar (N panel): settings, buttons, stats, object."""

import bpy

from ..core.settings import UpdateMethod
from . import lightmap_preview, operators, ops_lights, ops_sequence, session


class HiRadPanel:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "HiRad"


class VIEW3D_PT_hirad(HiRadPanel, bpy.types.Panel):
    bl_label = "HiRad"
    bl_idname = "VIEW3D_PT_hirad"

    def draw(self, context):
        layout = self.layout
        props = context.scene.hirad
        layout.prop(props, "quality")
        column = layout.column(align=True)
        column.operator("hirad.solve", icon="LIGHT")
        if operators.is_registered("hirad.update_lights"):
            row = column.row(align=True)
            row.prop(props, "update_method", text="")
            op = row.operator("hirad.update_lights", text="Update Lights")
            op.method = props.update_method
        column.operator("hirad.bake_vertex_colors", icon="GROUP_VCOL")
        if operators.is_registered("hirad.bake_lightmaps"):
            column.operator("hirad.bake_lightmaps", icon="TEXTURE")
        row = column.row(align=True)
        row.operator("hirad.preview", icon="HIDE_OFF", depress=props.preview_active,
                     text="Preview On" if props.preview_active else "Preview")
        row.prop(props, "preview_target", text="")
        if props.preview_target == "LIGHTMAPS":
            column.prop(props, "preview_texel_density", text="Preview Density")
        _draw_status(layout, context)


def _draw_status(layout, context):
    current = session.SESSION
    if current.job is not None and current.job.running:
        layout.label(text=f"Solving... {100 * current.job.fraction:.0f}% (Esc cancels)",
                     icon="TIME")
    elif current.result is None:
        layout.label(text="No solution yet", icon="INFO")
    elif current.result.scene_name != context.scene.name:
        layout.label(text="Solution of another scene", icon="ERROR")
    elif current.maybe_stale:
        layout.label(text="Scene changed: run HiRad Solve", icon="ERROR")
    else:
        layout.label(text="Solution current", icon="CHECKMARK")


class VIEW3D_PT_hirad_settings(HiRadPanel, bpy.types.Panel):
    bl_label = "Settings"
    bl_parent_id = "VIEW3D_PT_hirad"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        props = context.scene.hirad
        custom = layout.column()
        custom.enabled = props.quality == "CUSTOM"
        custom.prop(props, "bf_epsilon")
        custom.prop(props, "visibility_rays")
        layout.prop(props, "min_area")
        layout.prop(props, "max_iterations")
        layout.prop(props, "tolerance")
        layout.prop(props, "threads")
        layout.prop(props, "seed")
        layout.prop(props, "clustering")
        layout.prop(props, "update_method")
        layout.prop(props, "sun_texel_size")  # Sun lamps through openings (blender/sun.py)
        layout.prop(props, "sun_supersample")


class VIEW3D_PT_hirad_lightmaps(HiRadPanel, bpy.types.Panel):
    bl_label = "Lightmaps"
    bl_parent_id = "VIEW3D_PT_hirad"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        props = context.scene.hirad
        for name in ("lightmap_resolution", "lightmap_texel_density", "lightmap_margin",
                     "lightmap_gather", "lightmap_uv_map", "lightmap_output_dir",
                     "lightmap_save_exr", "lightmap_save_png"):
            layout.prop(props, name)
        row = layout.row()
        row.enabled = props.lightmap_save_png
        row.prop(props, "lightmap_exposure")
        obj = context.active_object
        if obj is not None and obj.type == "MESH":
            box = layout.box()
            box.label(text=obj.name, icon="OBJECT_DATA")
            box.prop(obj.hirad, "lightmap_resolution", text="Resolution")
            box.prop_search(obj.hirad, "lightmap_uv_map", obj.data, "uv_layers", text="UV Map")
        if operators.is_registered("hirad.bake_lightmaps"):
            layout.operator("hirad.bake_lightmaps", icon="TEXTURE")


class VIEW3D_PT_hirad_stats(HiRadPanel, bpy.types.Panel):
    bl_label = "Stats"
    bl_parent_id = "VIEW3D_PT_hirad"

    def draw(self, context):
        layout = self.layout
        result = session.SESSION.result
        if result is None:
            layout.label(text="Solve to see statistics")
            return
        stats = result.stats
        grid = layout.grid_flow(columns=2, even_columns=True)
        rows = [("Faces", f"{result.exported.num_faces:,}"),
                ("Elements", f"{stats['elements']:,}"),
                ("Links", f"{stats['links']:,}"),
                ("Solve", f"{result.seconds:.2f} s")]
        for method in UpdateMethod:
            seconds = session.SESSION.update_seconds.get(method)
            rows.append((f"Last {method.name}", "-" if seconds is None else f"{seconds:.3f} s"))
        kept = lightmap_preview.kept()
        if kept is not None and kept.solver is result.solver:
            rows.append(("Preview", f"{kept.texels:,} texels"
                         + ("" if kept.settled else " (settling)")))
        latency = ops_lights.LIVE.latency
        if latency is not None:
            rows.append(("Paint to pixels", f"{1e3 * latency.total:.1f} ms"))
        for label, value in rows:
            grid.label(text=label)
            grid.label(text=value)
        if latency is not None:
            layout.label(text=latency.summary())


class VIEW3D_PT_hirad_paint(HiRadPanel, bpy.types.Panel):
    """Painted lights: the hirad_emit attribute, the live mode, the last update times."""

    bl_label = "Paint Lights"
    bl_parent_id = "VIEW3D_PT_hirad"

    def draw(self, context):
        ops_lights.draw_paint_panel(self.layout, context)


class VIEW3D_PT_hirad_sequence(HiRadPanel, bpy.types.Panel):
    """Sequences: hirad.bake_sequence over the scene's frame range (ops_sequence)."""

    bl_label = "Sequence"
    bl_parent_id = "VIEW3D_PT_hirad"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        ops_sequence.draw_sequence_panel(self.layout, context)


class VIEW3D_PT_hirad_object(HiRadPanel, bpy.types.Panel):
    bl_label = "Object"
    bl_parent_id = "VIEW3D_PT_hirad"

    @classmethod
    def poll(cls, context):
        return context.active_object is not None

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        obj = context.active_object
        props = obj.hirad
        layout.label(text=obj.name, icon="OBJECT_DATA")
        layout.prop(props, "exclude")
        if obj.type != "MESH":
            return
        layout.prop(props, "is_stencil")
        if props.is_stencil:
            layout.prop(props, "stencil_color")
            layout.prop(props, "stencil_strength")
            return
        layout.prop(props, "emit_strength")
        layout.prop(props, "emit_mask")
        layout.prop_search(props, "emit_uv_map", obj.data, "uv_layers")
        layout.prop(props, "is_opening")


CLASSES = (VIEW3D_PT_hirad, VIEW3D_PT_hirad_settings, VIEW3D_PT_hirad_lightmaps,
           VIEW3D_PT_hirad_stats, VIEW3D_PT_hirad_paint, VIEW3D_PT_hirad_sequence,
           VIEW3D_PT_hirad_object)


register, unregister = bpy.utils.register_classes_factory(CLASSES)
