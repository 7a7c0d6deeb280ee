"""HiRad operators. Each reports failures with `self.report({'ERROR'}, ...)` and returns
{'CANCELLED'}; none lets a traceback reach the user.

- `hirad.solve`: full solve of the base lighting. From the UI it runs modal, the solver on a
  worker thread, with the window manager's progress bar; Esc cancels and leaves the previous
  solution (and the scene) as they were. In `blender -b` (timers never fire there) and from
  scripts with EXEC_DEFAULT it runs synchronously in execute().
- `hirad.bake_vertex_colors`: the current solution into `hirad_radiosity`.
- `hirad.preview`: toggles the viewport preview: the lightmap images (lightmap_preview.py)
  or `hirad_radiosity` (preview.py), as `scene.hirad.preview_target` says.

Hook points for the other operators: `hirad.update_lights(method='AR'|'FE'|'NAIVE')` and
`hirad.bake_lightmaps` are registered by their own modules (appended to `CLASSES` of
blender/__init__.py); they get the solution with `session.SESSION.require_current(context)`
and report update times through `session.SESSION.record_update(method, seconds)`. The panel
shows their buttons once they are registered.
"""

import functools
import traceback

import bpy

from ..core.scene_data import SceneError
from . import bake, lightmap_preview, preview, properties, session

UNDO = {"REGISTER", "UNDO"}


def guarded(method):
    """Turns an unexpected exception in an operator method into an ERROR report and
    {'CANCELLED'} (the traceback goes to the console for bug reports, not to the user).

    The wrapper keeps the method's argument count: Blender checks it when registering
    (execute(self, context), invoke(self, context, event)).
    """

    def failed(self, error):
        traceback.print_exc()
        self.report({"ERROR"}, f"HiRad: internal error ({type(error).__name__}: {error}); "
                               f"details in the system console")
        return {"CANCELLED"}

    if method.__code__.co_argcount == 3:
        def wrapper(self, context, event):
            try:
                return method(self, context, event)
            except Exception as error:  # the last line of defence
                return failed(self, error)
    else:
        def wrapper(self, context):
            try:
                return method(self, context)
            except Exception as error:  # the last line of defence
                return failed(self, error)

    return functools.wraps(method)(wrapper)


def _report_warnings(operator, warnings, limit=5):
    for message in warnings[:limit]:
        operator.report({"WARNING"}, message)
    if len(warnings) > limit:
        operator.report({"WARNING"}, f"... and {len(warnings) - limit} more warnings")


def _stats_line(result) -> str:
    stats = result.stats
    return (f"HiRad: {result.exported.num_faces} faces, {stats['elements']} elements, "
            f"{stats['links']} links, solved in {result.seconds:.2f} s")


class HIRAD_OT_solve(bpy.types.Operator):
    """Full HiRad solve of the base lighting (geometry, materials and area lights)"""

    bl_idname = "hirad.solve"
    bl_label = "HiRad Solve"
    bl_options = UNDO

    _timer = None

    def _prepare(self, context):
        """The job, or None after reporting why not."""
        if session.SESSION.job is not None and session.SESSION.job.running:
            self.report({"ERROR"}, "a HiRad solve is already running")
            return None
        try:
            settings = properties.solver_settings(context.scene.hirad)
            job = session.prepare_solve(context, settings)
        except (SceneError, ValueError) as error:
            self.report({"ERROR"}, f"HiRad: {error}")
            return None
        _report_warnings(self, job.warnings)
        return job

    def _finish(self, job):
        """Commits a finished job; the operator's return set."""
        if job.cancelled:
            self.report({"WARNING"}, "HiRad solve cancelled; the previous solution is kept")
            return {"CANCELLED"}
        if job.error is not None:
            self.report({"ERROR"}, f"HiRad solve failed: {job.error}")
            return {"CANCELLED"}
        result = job.result()
        session.SESSION.commit(result)
        self.report({"INFO"}, _stats_line(result))
        self._report_painted_lights()
        return {"FINISHED"}

    def _report_painted_lights(self):
        """What the commit's after-solve hook did with the painted lights (ops_lights puts
        them on the new solver; a hook cannot report, so the operator does)."""
        from . import ops_lights  # registered after this module: imported when used

        after = ops_lights.LAST_SOLVE_SYNC
        if after["error"]:
            self.report({"WARNING"}, f"HiRad: {after['error']}")
        outcome = after["outcome"]
        if outcome is None:
            return
        if outcome.changed_anything:
            self.report({"INFO"}, outcome.summary())
        for message in outcome.warnings:
            self.report({"WARNING"}, f"HiRad: {message}")

    @guarded
    def execute(self, context):
        job = self._prepare(context)
        if job is None:
            return {"CANCELLED"}
        job.run()
        return self._finish(job)

    @guarded
    def invoke(self, context, event):
        if bpy.app.background or context.window is None:
            return self.execute(context)
        job = self._prepare(context)
        if job is None:
            return {"CANCELLED"}
        session.SESSION.job = job
        window_manager = context.window_manager
        window_manager.progress_begin(0, 1000)
        self._timer = window_manager.event_timer_add(0.1, window=context.window)
        window_manager.modal_handler_add(self)
        job.start()
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        job = session.SESSION.job
        if event.type == "ESC" and event.value == "PRESS":
            job.cancel_requested = True
            return {"RUNNING_MODAL"}
        if event.type == "TIMER":
            context.window_manager.progress_update(int(1000 * job.fraction))
            if not job.running:
                self._end_modal(context)
                return guarded(HIRAD_OT_solve._finish)(self, job)
        return {"PASS_THROUGH"}

    def cancel(self, context):
        """Blender ends the operator (window closed, file loaded): stop the worker."""
        job = session.SESSION.job
        if job is not None:
            job.cancel_requested = True
            job.join()
        self._end_modal(context)

    def _end_modal(self, context):
        window_manager = context.window_manager
        if self._timer is not None:
            window_manager.event_timer_remove(self._timer)
            self._timer = None
        window_manager.progress_end()
        session.SESSION.job = None


class HIRAD_OT_bake_vertex_colors(bpy.types.Operator):
    """Write the HiRad solution (linear radiance, emission included) into the FLOAT_COLOR
    corner attribute hirad_radiosity of each object's mesh"""

    bl_idname = "hirad.bake_vertex_colors"
    bl_label = "HiRad Bake Vertex Colors"
    bl_options = UNDO

    @guarded
    def execute(self, context):
        try:
            result = session.SESSION.require_current(context)
        except (session.SessionError, SceneError) as error:
            self.report({"ERROR"}, f"HiRad: {error}")
            return {"CANCELLED"}
        written, warnings = bake.bake_vertex_colors(result, bpy.data.objects)
        _report_warnings(self, warnings)
        if written == 0:
            self.report({"ERROR"}, "HiRad: no object could be baked")
            return {"CANCELLED"}
        self.report({"INFO"}, f"HiRad: baked {bake.ATTRIBUTE} on {written} objects")
        return {"FINISHED"}


class HIRAD_OT_preview(bpy.types.Operator):
    """Show the HiRad light in the viewport (the lightmap images or the baked hirad_radiosity,
    as the Preview setting says), or restore the materials"""

    bl_idname = "hirad.preview"
    bl_label = "HiRad Preview"
    bl_options = UNDO

    @guarded
    def execute(self, context):
        props = context.scene.hirad
        if props.preview_active:
            count = preview.disable(context)
            if not bpy.app.background:
                if props.preview_color_type:
                    preview.set_viewport_colors(context, props.preview_color_type)
                if props.preview_shading_type:
                    preview.set_viewport_shading(context, props.preview_shading_type,
                                                 only_from="MATERIAL")
            props.preview_active = False
            props.preview_color_type = props.preview_shading_type = ""
            self.report({"INFO"}, f"HiRad preview off: materials of {count} objects restored")
            return {"FINISHED"}
        if props.preview_target == "LIGHTMAPS":
            return self._lightmaps(context)
        count = preview.enable(context)
        if count == 0:
            self.report({"ERROR"}, f"HiRad: no object has baked colors ({bake.ATTRIBUTE}): "
                                   f"run HiRad Bake Vertex Colors first")
            return {"CANCELLED"}
        if not bpy.app.background:
            props.preview_color_type = preview.set_viewport_colors(context, "VERTEX")
        props.preview_active = True
        self.report({"INFO"}, f"HiRad preview on for {count} objects")
        return {"FINISHED"}

    def _lightmaps(self, context):
        props = context.scene.hirad
        result = None
        try:
            if session.SESSION.result is not None:
                result = session.SESSION.require_current(context)
            shown = lightmap_preview.enable(context, result)
        except (session.SessionError, SceneError, lightmap_preview.PreviewError,
                ValueError) as error:
            self.report({"ERROR"}, f"HiRad: {error}")
            return {"CANCELLED"}
        _report_warnings(self, shown.warnings)
        if not bpy.app.background:
            props.preview_shading_type = preview.set_viewport_shading(context, "MATERIAL",
                                                                      only_from="SOLID")
        props.preview_active = True
        line = f"HiRad lightmap preview on for {shown.lightmaps} objects"
        if shown.vertex_colors:
            line += f" (+{shown.vertex_colors} showing vertex colors)"
        if shown.texels:
            line += f", {shown.texels:,} texels"
        self.report({"INFO"}, line)
        return {"FINISHED"}


class VIEW3D_MT_hirad(bpy.types.Menu):
    """HiRad in the Object menu (so F3 finds the operators on Blender 4.x as well)."""

    bl_label = "HiRad"
    bl_idname = "VIEW3D_MT_hirad"

    def draw(self, context):
        layout = self.layout
        for idname in ("hirad.solve", "hirad.update_lights", "hirad.bake_vertex_colors",
                       "hirad.bake_lightmaps", "hirad.bake_sequence", "hirad.preview"):
            if is_registered(idname):
                layout.operator(idname)


def is_registered(idname: str) -> bool:
    """Whether operator `idname` ('hirad.solve') exists (the hook for later operators)."""
    module, name = idname.split(".")
    return hasattr(bpy.types, f"{module.upper()}_OT_{name}")


def _menu_entry(self, context):
    self.layout.menu(VIEW3D_MT_hirad.bl_idname)


CLASSES = (HIRAD_OT_solve, HIRAD_OT_bake_vertex_colors, HIRAD_OT_preview, VIEW3D_MT_hirad)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.VIEW3D_MT_object.append(_menu_entry)


def unregister():
    bpy.types.VIEW3D_MT_object.remove(_menu_entry)
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
