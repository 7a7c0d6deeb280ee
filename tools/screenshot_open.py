"""Run by tools/screenshots.sh in a Blender window (xvfb-run): enables HiRad, opens the .blend
in $BLEND as a user would, waits for the viewport's shaders, saves a screenshot of the whole
window to $SHOT and quits."""

import os

import addon_utils
import bpy

addon_utils.enable("hirad", default_set=True)
bpy.ops.wm.open_mainfile(filepath=os.environ["BLEND"])


def shoot():
    bpy.ops.screen.screenshot(filepath=os.environ["SHOT"])
    bpy.ops.wm.quit_blender()


bpy.app.timers.register(shoot, first_interval=float(os.environ.get("WAIT", "12")))
