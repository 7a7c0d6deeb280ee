"""The interactive solve: hirad.solve from the UI runs modal on a worker thread with the
progress bar, and cancelling keeps the previous solution.

Timers and modal operators need a window, so this test starts a second Blender with its UI
on a virtual X display (xvfb-run; `tools/install-deps.sh blender` installs it) and drives it
from a timer. Skipped when xvfb-run is missing.
"""

import pytest

import ui_driver

DRIVER = r"""
import scenes
from hirad.blender.session import SESSION

report = {"progress": [], "events": []}
state = {"step": 0}



def invoke():
    with bpy.context.temp_override(**view3d()):
        return sorted(bpy.ops.hirad.solve("INVOKE_DEFAULT"))



def advance():
    step = state["step"]
    if step == 0:
        for obj in list(bpy.data.objects):  # the startup file's cube, light and camera
            bpy.data.objects.remove(obj)
        scenes.furnace_room(0.5, 1.0, subdivide=3)
        props = bpy.context.scene.hirad
        props.quality, props.bf_epsilon, props.visibility_rays = "CUSTOM", 1e-4, 16
        props.threads = 1
        report["first_invoke"] = invoke()
        report["job_while_running"] = SESSION.job is not None
        state["step"] = 1
    elif step == 1 and SESSION.job is not None:
        report["progress"].append(SESSION.job.fraction)
    elif step == 1:
        first = SESSION.result
        report["first_radiosity"] = float(first.solver.face_radiosity().mean())
        state["first"] = first
        material = bpy.data.materials["Furnace"]
        material.node_tree.nodes["Principled BSDF"].inputs[
            "Emission Strength"].default_value = 3.0
        report["second_invoke"] = invoke()
        SESSION.job.cancel_requested = True  # what Esc does in modal()
        state["step"] = 2
    elif step == 2 and SESSION.job is None:
        report["kept_previous"] = SESSION.result is state["first"]
        report["after_cancel_radiosity"] = float(
            SESSION.result.solver.face_radiosity().mean())
        finish()
        return "done"


run_steps(advance, 0.05)
"""


@ui_driver.needs_xvfb
def test_modal_solve_progress_and_cancel(tmp_path):
    report = ui_driver.run(tmp_path, DRIVER)
    assert report["first_invoke"] == ["RUNNING_MODAL"] and report["job_while_running"]
    progress = report["progress"]
    assert progress == sorted(progress) and all(0.0 <= p <= 1.0 for p in progress)
    assert report["first_radiosity"] == pytest.approx(2.0, rel=2e-3)  # E / (1 - rho)
    assert report["second_invoke"] == ["RUNNING_MODAL"]
    assert report["kept_previous"]
    assert report["after_cancel_radiosity"] == report["first_radiosity"]
