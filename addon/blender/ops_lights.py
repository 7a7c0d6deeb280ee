"""Painted lights on the solver: `hirad.update_lights`, the live mode and the after-solve sync.

How painted lights meet a solve. `hirad.solve` solves the base lighting: geometry, materials
and area lights. Vertex paint (`hirad_emit`), masks and stencils are the dynamic lights of the
seed paper (§3) on top of it. Right after a solve is committed (session.COMMIT_HOOKS), they are
put on the new solver by `scene.hirad.update_method`, or by NAIVE when nothing else in the
scene emits (a base solve without light refines nothing, so AR or FE would only have the root
links to work with); `scene.hirad.paint_on_solve` off skips this and leaves the base lighting.
From then on `hirad.update_lights(method=...)` reads the paint again and applies only the
difference (core.lightsync.LightSync: removals, emission changes, additions; NAIVE applies
them by FE and re-solves once). So "solve" then "update_lights" always ends with the painted
lights of the moment in the solution, and a second update without changes does nothing.

Undo. The operators push an undo step (they write `hirad_radiosity`), so undo restores the
baked attribute; the solver is not part of Blender's data and keeps its lights. The next
update (or live tick) diffs the paint as it is then against those lights, so it catches up.

Live mode (`hirad.live_mode`): a `bpy.app.timers` function every LIVE_INTERVAL seconds hashes
the paint (`PaintInputs.signature`), and when it changed applies an update by
`scene.hirad.live_method` (FE by default) and refreshes what shows the light: the lightmap
preview's images (lightmap_preview.py) when it is on, else `hirad_radiosity`. Each such tick's
times, paint to pixels, are `LIVE.latency` (shown in the panel). It stops on file load, when the solution is stale or gone, and on
unregister. `blender -b` never runs timers: `hirad.live_step` runs one tick synchronously, the
same function.
"""

from __future__ import annotations

import dataclasses
import time
import traceback
from typing import List, Optional

import bpy
from bpy.props import EnumProperty

from ..core.lightsync import LightSync, SyncResult
from ..core.scene_data import SceneError
from ..core.settings import UpdateMethod
from . import bake, lightmap_preview, lightmaps, paint_read, properties, session
from .operators import UNDO, _report_warnings, guarded
from .paint_read import EMIT_ATTRIBUTE, PaintError

LIVE_INTERVAL = 0.3  # s between live-mode ticks
LIVE_SETTLE_BUDGET = 0.2  # s a quiet tick spends gathering the preview again (UI)
MAX_ERROR_WARNINGS = 5


class PaintSync(LightSync):
    """The session's LightSync, which also remembers the signature of the paint it applied
    last (the live mode skips a tick when the paint still has it)."""

    def __init__(self):
        super().__init__()
        self.applied_signature: Optional[str] = None


@dataclasses.dataclass
class UpdateOutcome:
    """What one update did: the method, LightSync's result, how many lights are wanted, how
    many objects got `hirad_radiosity` rewritten, and messages for the user."""

    method: UpdateMethod
    sync: SyncResult
    desired: int
    refreshed: int
    warnings: List[str]
    lights_seconds: float = 0.0  # the paint turned into lights (paint_read.paint_lights)

    @property
    def changed_anything(self) -> bool:
        return bool(self.sync.added or self.sync.removed or self.sync.changed)

    def summary(self) -> str:
        s = self.sync
        return (f"HiRad {self.method.name}: {s.added} added, {s.removed} removed, {s.changed} "
                f"changed, {s.unchanged} unchanged in {s.seconds:.3f} s "
                f"({self.desired} painted lights)")


# The last after-solve sync (the solve operator cannot report it): outcome or error message.
LAST_SOLVE_SYNC: dict = {"outcome": None, "error": None}
# The last UpdateOutcome of any path (operator, live tick, after-solve sync), for the panel.
LAST_UPDATE: dict = {"outcome": None}


def session_sync() -> PaintSync:
    """The session's PaintSync (made on first use; session.commit resets it per solve)."""
    if not isinstance(session.SESSION.light_sync, PaintSync):
        session.SESSION.light_sync = PaintSync()
    return session.SESSION.light_sync


def _require_idle():
    job = session.SESSION.job
    if job is not None and job.running:
        raise session.SessionError("a HiRad solve is running: wait for it or cancel it (Esc)")


def baked_before(result) -> bool:
    """Whether any object of the solution carries `hirad_radiosity` already."""
    chunks, _ = bake.writable_chunks(result, bpy.data.objects)
    for chunk in chunks:
        mesh = bpy.data.objects[result.exported.sources[chunk].name].data
        if bake.ATTRIBUTE in mesh.attributes:
            return True
    return False


def refresh_vertex_colors(result):
    """Rewrites `hirad_radiosity` (bake.bake_vertex_colors) keeping each mesh's active color
    attribute as it was (so a user painting `hirad_emit` keeps painting it). Returns (objects
    written, warnings)."""
    chunks, _ = bake.writable_chunks(result, bpy.data.objects)
    active = {}
    for chunk in chunks:
        mesh = bpy.data.objects[result.exported.sources[chunk].name].data
        current = mesh.color_attributes.active_color
        active[mesh.name] = current.name if current is not None else None
    written, warnings = bake.bake_vertex_colors(result, bpy.data.objects)
    for mesh_name, name in active.items():
        mesh = bpy.data.meshes.get(mesh_name)
        if mesh is not None and name is not None and name != bake.ATTRIBUTE \
                and name in mesh.color_attributes:
            mesh.color_attributes.active_color = mesh.color_attributes[name]
    return written, warnings


def apply_painted_lights(context, method: UpdateMethod, *, result=None, inputs=None,
                         refresh: str = "AUTO") -> UpdateOutcome:
    """Syncs the solver's painted lights with the paint now; the operators' common path.

    result: the solution (default: session.SESSION.require_current(context), which raises
        SessionError when geometry or materials changed). inputs: paint read already
        (paint_read.read_paint), or None to read it. refresh: 'AUTO' rewrites
        `hirad_radiosity` after a change if it was baked before, 'ALWAYS' after any change,
        'NEVER' not. Raises SessionError or PaintError (messages for the user).
    """
    _require_idle()
    if result is None:
        result = session.SESSION.require_current(context)
    if inputs is None:
        inputs = paint_read.read_paint(context, result.exported)
    start = time.perf_counter()
    lights = paint_read.paint_lights(inputs, result.exported)
    lights_seconds = time.perf_counter() - start
    sync = session_sync()
    outcome = sync.sync(result.solver, lights, method.value)
    sync.applied_signature = inputs.signature()
    warnings = list(inputs.warnings)
    for error in outcome.errors:
        warnings.append(f"{paint_read.describe_face(result.exported, error.face)}: the solver "
                        f"refused to {error.action} a {error.kind} light: {error.message}")
    update = UpdateOutcome(method, outcome, len(sync), 0, warnings, lights_seconds)
    if update.changed_anything:
        session.SESSION.record_update(method, outcome.seconds)
        result.stats = dict(result.solver.stats())
        if refresh == "ALWAYS" or (refresh == "AUTO" and baked_before(result)):
            written, bake_warnings = refresh_vertex_colors(result)
            update.refreshed = written
            warnings.extend(bake_warnings)
    LAST_UPDATE["outcome"] = update
    return update


def _after_solve(result):
    """session.COMMIT_HOOKS: puts the painted lights on a newly committed solver (see the
    module docstring). Errors go to LAST_SOLVE_SYNC and the console: the solve stands."""
    LAST_SOLVE_SYNC.update(outcome=None, error=None)
    context = bpy.context
    scene = context.scene
    if scene is None or scene.name != result.scene_name or not scene.hirad.paint_on_solve:
        return
    method = UpdateMethod.from_blender(scene.hirad.update_method)
    if not result.exported.emission.any():
        method = UpdateMethod.NAIVE
    try:
        outcome = apply_painted_lights(context, method, result=result, refresh="NEVER")
    except (PaintError, session.SessionError) as error:
        LAST_SOLVE_SYNC["error"] = f"painted lights not applied: {error}"
        print(f"HiRad: {LAST_SOLVE_SYNC['error']}")
        return
    LAST_SOLVE_SYNC["outcome"] = outcome
    if outcome.changed_anything:
        print(outcome.summary())
    for message in outcome.warnings:
        print(f"HiRad: {message}")


def _refresh_preview(result):
    """session.COMMIT_HOOKS, after _after_solve: a lightmap preview that shows is made again
    for the new solution, painted lights included. Not in `blender -b`, where nobody looks and
    a pipeline's solves would pay for it: a script there toggles hirad.preview."""
    context = bpy.context
    if bpy.app.background or context.scene is None or context.scene.name != result.scene_name \
            or not lightmap_preview.showing(context):
        lightmap_preview.clear()  # the old solution's samples: nothing shows them
        return
    try:
        state = lightmap_preview.current_preview(context, result,
                                                 lightmaps.lightmap_options(context.scene.hirad))
        state.refresh()
        lightmap_preview.show(state)
    except (lightmap_preview.PreviewError, ValueError) as error:
        print(f"HiRad: the lightmap preview was not refreshed: {error}")


def _has_painted_lights(context) -> bool:
    return paint_read.has_painted_lights(context)


def _method_of(operator, context) -> UpdateMethod:
    name = operator.method if operator.properties.is_property_set("method") \
        else context.scene.hirad.update_method
    return UpdateMethod.from_blender(name)


class HIRAD_OT_update_lights(bpy.types.Operator):
    """Apply the painted lights (hirad_emit paint, masks, stencils) to the HiRad solution:
    only what changed is added, removed or changed, by Adaptive Refine, Fractional Emissivity
    or a naive re-solve"""

    bl_idname = "hirad.update_lights"
    bl_label = "HiRad Update Lights"
    bl_options = UNDO

    method: EnumProperty(name="Method", items=properties.METHOD_ITEMS, default="AR",
                         description="How the changes reach the solution (default: the "
                         "scene's update method)")

    @guarded
    def execute(self, context):
        method = _method_of(self, context)
        try:
            outcome = apply_painted_lights(context, method)
        except (session.SessionError, SceneError, PaintError) as error:
            self.report({"ERROR"}, f"HiRad: {error}")
            return {"CANCELLED"}
        _report_warnings(self, outcome.warnings, MAX_ERROR_WARNINGS)
        self.report({"INFO"}, outcome.summary())
        return {"FINISHED"}


# ---------------------------------------------------------------------------------------------
# Live mode


@dataclasses.dataclass
class Latency:
    """Seconds of one live tick that changed the light, from reading the paint to the new
    preview pixels: read (the paint: images, attributes, stencils, suns), diff (the paint
    turned into lights and compared with the solver's), update (the solver's light update),
    refresh (the preview's prepared samples, interpolation and emission; or the vertex
    colors), upload (margins and pixels into the changed images)."""

    read: float = 0.0
    diff: float = 0.0
    update: float = 0.0
    refresh: float = 0.0
    upload: float = 0.0

    @property
    def total(self) -> float:
        return self.read + self.diff + self.update + self.refresh + self.upload

    def summary(self) -> str:
        ms = {name: 1e3 * getattr(self, name)
              for name in ("read", "diff", "update", "refresh", "upload")}
        return (f"{1e3 * self.total:.1f} ms (read {ms['read']:.1f}, diff {ms['diff']:.1f}, "
                f"update {ms['update']:.1f}, refresh {ms['refresh']:.1f}, upload "
                f"{ms['upload']:.1f})")


@dataclasses.dataclass
class LiveState:
    """The live mode: running or not, the last tick's state ('STOPPED', 'UNCHANGED',
    'UPDATED', 'ERROR', 'WAIT') and message, and the last update's Latency, for the panel."""

    running: bool = False
    state: str = "STOPPED"
    message: str = ""
    latency: Optional[Latency] = None


LIVE = LiveState()


def _stop_live(message: str) -> str:
    LIVE.running = False
    LIVE.state, LIVE.message = "STOPPED", message
    if bpy.app.timers.is_registered(_live_timer):
        bpy.app.timers.unregister(_live_timer)
    return "STOPPED"


def live_method(context) -> UpdateMethod:
    return UpdateMethod.from_blender(context.scene.hirad.live_method)


def live_tick(context):
    """One live-mode tick: reads the paint, and if its signature changed since the last
    applied paint, updates the solver by `scene.hirad.live_method` and refreshes what shows
    the light: the lightmap preview's images when it is on, else `hirad_radiosity`.

    Returns (state, outcome or None): 'STOPPED' (no solution, another scene's, or stale: the
    live mode is turned off), 'WAIT' (a solve is running), 'UNCHANGED', 'UPDATED' or 'ERROR'
    (paint the user must fix; the live mode keeps running). LIVE.message says why;
    LIVE.latency has the times of the last update.
    """
    current = session.SESSION
    result = current.result
    if result is None:
        return _stop_live("no HiRad solution: run HiRad Solve"), None
    if result.scene_name != context.scene.name:
        return _stop_live(f"the solution belongs to scene '{result.scene_name}'"), None
    if current.maybe_stale:
        return _stop_live("geometry or materials changed since the solve: run HiRad "
                          "Solve"), None
    if current.job is not None and current.job.running:
        LIVE.state, LIVE.message = "WAIT", "a solve is running"
        return "WAIT", None
    lightmaps_on = lightmap_preview.showing(context)
    try:
        start = time.perf_counter()
        inputs = paint_read.read_paint(context, result.exported)
        unchanged = inputs.signature() == session_sync().applied_signature
        read = time.perf_counter() - start
        if unchanged:
            LIVE.state = "UNCHANGED"
            _settle_preview(context, result)
            return "UNCHANGED", None
        before = time.perf_counter()
        outcome = apply_painted_lights(context, live_method(context), inputs=inputs,
                                       refresh="NEVER" if lightmaps_on else "ALWAYS")
        applied = time.perf_counter() - before
    except session.SessionError as error:
        return _stop_live(str(error)), None
    except (PaintError, SceneError) as error:
        LIVE.state, LIVE.message = "ERROR", str(error)
        return "ERROR", None
    update = float(result.stats.get("last_update_seconds", 0.0)) \
        if outcome.changed_anything else 0.0
    latency = Latency(read=read, update=update)
    if lightmaps_on and outcome.changed_anything:
        try:
            kept = lightmap_preview.kept()
            state = lightmap_preview.current_preview(
                context, result, lightmaps.lightmap_options(context.scene.hirad))
            state.lights_changed()
            times = state.refresh()
            if state is not kept:  # made again here: its materials too
                lightmap_preview.show(state)
        except (lightmap_preview.PreviewError, ValueError) as error:
            LIVE.state, LIVE.message = "ERROR", f"lightmap preview: {error}"
            return "ERROR", outcome
        latency.refresh, latency.upload = times.values, times.upload
        latency.diff = max(applied - update, 0.0)
    else:
        # hirad_radiosity was rewritten inside apply_painted_lights, after the update.
        latency.diff = outcome.lights_seconds + max(outcome.sync.seconds - update, 0.0)
        latency.refresh = max(applied - outcome.lights_seconds - outcome.sync.seconds, 0.0)
    LIVE.latency = latency
    LIVE.state, LIVE.message = "UPDATED", outcome.summary()
    return "UPDATED", outcome


def _settle_preview(context, result) -> None:
    """A tick without paint changes gathers the lightmap preview's texels again where the
    last updates left them refreshed by the sparse product (lightmap_preview.prepare): within
    LIVE_SETTLE_BUDGET in the UI, all of them in `blender -b` (hirad.live_step). The preview
    then equals a bake of the lights now."""
    state = lightmap_preview.kept()
    if state is None or state.settled or not lightmap_preview.showing(context) \
            or state.solver is not result.solver:
        return
    state.settle(None if bpy.app.background else LIVE_SETTLE_BUDGET)
    lightmap_preview.show(state)
    LIVE.message = "preview settled" if state.settled else "settling the preview"


def _redraw_sidebars():
    window_manager = bpy.context.window_manager
    for window in getattr(window_manager, "windows", ()):
        for area in window.screen.areas:
            if area.type == "VIEW_3D":
                area.tag_redraw()


def _live_timer():
    """bpy.app.timers callback (UI only)."""
    if not LIVE.running:
        return None
    try:
        live_tick(bpy.context)
    except Exception as error:  # never leave a failing timer running
        traceback.print_exc()
        _stop_live(f"internal error ({type(error).__name__}: {error})")
    _redraw_sidebars()
    return LIVE_INTERVAL if LIVE.running else None


def live_running() -> bool:
    """Whether the live mode is on. In the UI that also needs its timer: the timer is not
    persistent, so Blender drops it when a file loads, which ends the live mode."""
    if LIVE.running and not bpy.app.background \
            and not bpy.app.timers.is_registered(_live_timer):
        LIVE.running = False
        LIVE.state, LIVE.message = "STOPPED", ""
    return LIVE.running


def start_live(context):
    """Turns the live mode on (needs a current solution; SessionError otherwise)."""
    _require_idle()
    session.SESSION.require_current(context)
    LIVE.running = True
    LIVE.state, LIVE.message = "UNCHANGED", "waiting for paint changes"
    if not bpy.app.background and not bpy.app.timers.is_registered(_live_timer):
        # Not persistent: Blender drops the timer when another file loads.
        bpy.app.timers.register(_live_timer, first_interval=LIVE_INTERVAL)


class HIRAD_OT_live_mode(bpy.types.Operator):
    """Live mode: while you paint, apply the painted lights by the live method (Fractional
    Emissivity by default) every 0.3 s and refresh the preview's lightmaps (or
    hirad_radiosity)"""

    bl_idname = "hirad.live_mode"
    bl_label = "HiRad Live Mode"
    bl_options = UNDO

    action: EnumProperty(name="Action", default="TOGGLE",
                         items=[("TOGGLE", "Toggle", "Start if stopped, stop if running"),
                                ("START", "Start", "Start the live mode"),
                                ("STOP", "Stop", "Stop the live mode")])

    @guarded
    def execute(self, context):
        start = self.action == "START" or (self.action == "TOGGLE" and not live_running())
        if not start:
            _stop_live("stopped")
            self.report({"INFO"}, "HiRad live mode off")
            return {"FINISHED"}
        try:
            start_live(context)
        except (session.SessionError, SceneError) as error:
            self.report({"ERROR"}, f"HiRad: {error}")
            return {"CANCELLED"}
        self.report({"INFO"}, "HiRad live mode on" + (
            " (timers do not run in background mode: use hirad.live_step)"
            if bpy.app.background else ""))
        return {"FINISHED"}


class HIRAD_OT_live_step(bpy.types.Operator):
    """One live-mode tick, now: apply changed paint by Fractional Emissivity and refresh
    hirad_radiosity (what the live mode's timer does; for scripts and background mode)"""

    bl_idname = "hirad.live_step"
    bl_label = "HiRad Live Step"
    bl_options = UNDO

    @guarded
    def execute(self, context):
        state, outcome = live_tick(context)
        if state == "STOPPED":
            self.report({"ERROR"}, f"HiRad live mode stopped: {LIVE.message}")
            return {"CANCELLED"}
        if state == "ERROR":
            self.report({"ERROR"}, f"HiRad: {LIVE.message}")
            return {"CANCELLED"}
        if outcome is not None:
            _report_warnings(self, outcome.warnings, MAX_ERROR_WARNINGS)
            self.report({"INFO"}, outcome.summary())
        else:
            self.report({"INFO"}, f"HiRad live: {state.lower()}")
        return {"FINISHED"}


class HIRAD_OT_add_emit_attribute(bpy.types.Operator):
    """Create the hirad_emit paint attribute (Face Corner, float color, black) on the active
    mesh and make it the active color attribute, ready for Vertex Paint"""

    bl_idname = "hirad.add_emit_attribute"
    bl_label = "HiRad Add Paint Attribute"
    bl_options = UNDO

    @classmethod
    def poll(cls, context):
        obj = context.active_object
        return obj is not None and obj.type == "MESH"

    @guarded
    def execute(self, context):
        mesh = context.active_object.data
        attribute = mesh.color_attributes.get(EMIT_ATTRIBUTE)
        if attribute is None:
            if EMIT_ATTRIBUTE in mesh.attributes:
                self.report({"ERROR"}, f"HiRad: mesh '{mesh.name}' has a non-color attribute "
                                       f"'{EMIT_ATTRIBUTE}': rename or remove it first")
                return {"CANCELLED"}
            attribute = mesh.color_attributes.new(EMIT_ATTRIBUTE, "FLOAT_COLOR", "CORNER")
            black = [0.0, 0.0, 0.0, 1.0] * len(attribute.data)
            attribute.data.foreach_set("color", black)
            self.report({"INFO"}, f"HiRad: created {EMIT_ATTRIBUTE} on '{mesh.name}'")
        mesh.color_attributes.active_color = attribute
        mesh.update()
        return {"FINISHED"}


# ---------------------------------------------------------------------------------------------
# The paint sub-panel's body (ui.py draws it)


def draw_paint_panel(layout, context):
    """The "Paint Lights" sub-panel: the paint attribute, live mode and last updates."""
    obj = context.active_object
    if obj is not None and obj.type == "MESH" and not obj.hirad.is_stencil:
        attribute = obj.data.color_attributes.get(EMIT_ATTRIBUTE)
        if attribute is None:
            layout.operator(HIRAD_OT_add_emit_attribute.bl_idname, icon="BRUSH_DATA",
                            text=f"Add {EMIT_ATTRIBUTE}")
        else:
            layout.label(text=f"{EMIT_ATTRIBUTE}: {attribute.domain.lower()}, "
                              f"{attribute.data_type.lower()}", icon="BRUSH_DATA")
    layout.prop(context.scene.hirad, "paint_on_solve")
    row = layout.row()
    running = live_running()
    row.operator(HIRAD_OT_live_mode.bl_idname, depress=running, icon="PLAY",
                 text="Live Mode On" if running else "Live Mode")
    layout.prop(context.scene.hirad, "live_method")
    if LIVE.message:
        layout.label(text=LIVE.message)
    if LIVE.latency is not None:
        layout.label(text=f"Paint to pixels: {LIVE.latency.summary()}", icon="TIME")
    sync = session.SESSION.light_sync
    layout.label(text=f"Painted lights on the solver: {len(sync) if sync is not None else 0}")
    if LAST_SOLVE_SYNC["error"]:
        layout.label(text=LAST_SOLVE_SYNC["error"], icon="ERROR")
    times = session.SESSION.update_seconds
    grid = layout.grid_flow(columns=2, even_columns=True)
    for method in UpdateMethod:
        seconds = times.get(method)
        grid.label(text=f"Last {method.name}")
        grid.label(text="-" if seconds is None else f"{seconds:.3f} s")


# ---------------------------------------------------------------------------------------------


CLASSES = (HIRAD_OT_update_lights, HIRAD_OT_live_mode, HIRAD_OT_live_step,
           HIRAD_OT_add_emit_attribute)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    session.EMITTER_HOOKS.append(_has_painted_lights)
    session.COMMIT_HOOKS.append(_after_solve)
    session.COMMIT_HOOKS.append(_refresh_preview)


def unregister():
    _stop_live("")
    for hooks, hook in ((session.COMMIT_HOOKS, _refresh_preview),
                        (session.COMMIT_HOOKS, _after_solve),
                        (session.EMITTER_HOOKS, _has_painted_lights)):
        if hook in hooks:
            hooks.remove(hook)
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
