"""App handlers: forget the solution when a file loads; notice scene edits for the panel.

A depsgraph update only marks the session dirty. A timer (UI only: timers never fire in
`blender -b`) re-exports once edits have paused and compares the hash, so the panel can say
"Scene changed: run HiRad Solve" without exporting on every update. Operators never rely on
this: they check the hash themselves (`Session.require_current`).
"""

import time

import bpy
from bpy.app.handlers import persistent

from . import lightmap_preview
from .session import SESSION

CHECK_INTERVAL = 0.5  # s between timer runs
SIDEBAR_MARK = "hirad_sidebar"  # scene custom property: open the file on the HiRad tab
QUIET_TIME = 1.0  # s without updates before the export check

_last_update = [0.0]
_dirty = [False]


@persistent
def _on_load_post(*_args):
    SESSION.clear()
    lightmap_preview.clear()
    scene = bpy.context.scene
    if not bpy.app.background and scene is not None and scene.get(SIDEBAR_MARK):
        # The panels' tabs exist once the sidebar has drawn: pick HiRad's a moment later.
        bpy.app.timers.register(_show_hirad_tab, first_interval=0.2)


def _show_hirad_tab():
    """A file marked SIDEBAR_MARK (the samples) opens on the sidebar's HiRad tab where
    Blender lets a script choose a region's tab (Region.active_panel_category, 4.1+)."""
    window_manager = bpy.context.window_manager
    for window in getattr(window_manager, "windows", ()):
        for area in window.screen.areas:
            if area.type != "VIEW_3D":
                continue
            for region in area.regions:
                if region.type == "UI" and hasattr(region, "active_panel_category"):
                    try:
                        region.active_panel_category = "HiRad"
                    except (TypeError, AttributeError):
                        pass
                    region.tag_redraw()
    return None


@persistent
def _on_depsgraph_update(scene, depsgraph):
    if SESSION.result is None:
        return
    for update in depsgraph.updates:
        if update.is_updated_geometry or update.is_updated_shading or \
                update.is_updated_transform:
            _dirty[0] = True
            _last_update[0] = time.monotonic()
            return


def _check_staleness():
    """Timer: after a quiet second, compares the scene's hash with the solution's."""
    if _dirty[0] and time.monotonic() - _last_update[0] > QUIET_TIME:
        _dirty[0] = False
        context = bpy.context
        result = SESSION.result
        if result is not None and context.scene is not None \
                and context.scene.name == result.scene_name:
            from .export import export_scene

            try:
                SESSION.maybe_stale = export_scene(context).content_hash() != result.content_hash
            except Exception:  # a scene that does not export is a changed scene
                SESSION.maybe_stale = True
            _redraw_sidebars(context)
    return CHECK_INTERVAL


def _redraw_sidebars(context):
    for window in getattr(context.window_manager, "windows", ()):
        for area in window.screen.areas:
            if area.type == "VIEW_3D":
                area.tag_redraw()


def register():
    bpy.app.handlers.load_post.append(_on_load_post)
    bpy.app.handlers.depsgraph_update_post.append(_on_depsgraph_update)
    if not bpy.app.background:
        bpy.app.timers.register(_check_staleness, first_interval=CHECK_INTERVAL,
                                persistent=True)


def unregister():
    if bpy.app.timers.is_registered(_check_staleness):
        bpy.app.timers.unregister(_check_staleness)
    for handlers, function in ((bpy.app.handlers.depsgraph_update_post, _on_depsgraph_update),
                               (bpy.app.handlers.load_post, _on_load_post)):
        if function in handlers:
            handlers.remove(function)
