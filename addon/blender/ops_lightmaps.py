"""`hirad.bake_lightmaps`: the current solution into one lightmap image per object.

Runs synchronously (in `blender -b` too), with the window manager's progress bar advanced per
object. Errors (no current solution, Edit Mode, nothing bakeable, an output folder that cannot
be made) are reported with self.report({'ERROR'}, ...) and {'CANCELLED'}; per-object problems
(a missing picked UV map, no faces, instances, topology-changing modifiers) are warnings and
the other objects are baked. See lightmaps.py for what is written where.
"""

import bpy
from bpy.props import BoolProperty

from ..core.scene_data import SceneError
from . import lightmaps, session
from .operators import UNDO, _report_warnings, guarded


lightmap_options = lightmaps.lightmap_options  # `scene.hirad` -> LightmapOptions


def summary(bake: lightmaps.LightmapBake) -> str:
    """One line for the status bar: objects, texels, seconds and files."""
    count = len(bake.baked)
    line = (f"HiRad: baked {count} lightmap{'s' if count != 1 else ''} "
            f"({bake.texels:,} texels) in {bake.seconds:.2f} s")
    files = bake.files
    if files:
        line += f"; wrote {len(files)} file{'s' if len(files) != 1 else ''} to {bake.output_dir}"
        if bake.unsaved_blend:
            line += " (the .blend is unsaved, so '//' is that temporary folder)"
    else:
        line += "; no files written (EXR and PNG are off: the images live in the .blend only)"
    return line


class HIRAD_OT_bake_lightmaps(bpy.types.Operator):
    """Bake the HiRad solution (linear radiance, emission included) into one float lightmap
    image per object on its lightmap UV map (hirad_lightmap, made with Lightmap Pack if absent),
    margins dilated, saved as OpenEXR (and 8-bit PNG if chosen)"""

    bl_idname = "hirad.bake_lightmaps"
    bl_label = "HiRad Bake Lightmaps"
    bl_options = UNDO

    selected_only: BoolProperty(
        name="Selected Only",
        description="Bake only the selected objects (otherwise every object of the solution)",
        default=False,
    )

    @guarded
    def execute(self, context):
        if context.mode == "EDIT_MESH":
            self.report({"ERROR"}, "HiRad: leave Edit Mode to bake lightmaps")
            return {"CANCELLED"}
        try:
            options = lightmap_options(context.scene.hirad)
            result = session.SESSION.require_current(context)
        except (session.SessionError, SceneError, ValueError) as error:
            self.report({"ERROR"}, f"HiRad: {error}")
            return {"CANCELLED"}
        names = None
        if self.selected_only:
            names = [obj.name for obj in context.selected_objects if obj.type == "MESH"]
            if not names:
                self.report({"ERROR"}, "HiRad: no mesh object is selected")
                return {"CANCELLED"}
        window_manager = context.window_manager
        window_manager.progress_begin(0, 1)
        try:
            bake = lightmaps.bake_lightmaps(
                context, result, options, names,
                progress=lambda done, total: window_manager.progress_update(
                    done / max(total, 1)))
        except OSError as error:
            self.report({"ERROR"}, f"HiRad: cannot write the lightmaps: {error}")
            return {"CANCELLED"}
        finally:
            window_manager.progress_end()
        if not bake.baked:
            reason = bake.warnings[0] if bake.warnings else "the solution has no mesh objects"
            _report_warnings(self, bake.warnings[1:])
            self.report({"ERROR"}, f"HiRad: no lightmap baked: {reason}")
            return {"CANCELLED"}
        _report_warnings(self, bake.warnings)
        self.report({"INFO"}, summary(bake))
        return {"FINISHED"}


CLASSES = (HIRAD_OT_bake_lightmaps,)


register, unregister = bpy.utils.register_classes_factory(CLASSES)
