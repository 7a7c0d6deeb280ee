"""A second Blender with its UI, for what needs a window (timers, modal operators).

`run(tmp_path, driver, **names)` starts Blender on a virtual X display (xvfb-run;
`tools/install-deps.sh blender` installs it) with a script made of the given names, PRELUDE
and `driver`: the test's own timer, which fills the dict `report` and calls `finish()` to
write it and quit. Returns the report, asserting it holds no "error" (the traceback of an
exception in the driver). Tests using it carry `needs_xvfb`.
"""

import json
import os
import shutil
import subprocess

import bpy
import pytest

HERE = os.path.dirname(os.path.abspath(__file__))

needs_xvfb = pytest.mark.skipif(shutil.which("xvfb-run") is None,
                                reason="xvfb-run is not installed")

PRELUDE = r"""
import json, os, sys
sys.path.insert(0, HERE)
import addon_utils, bpy
addon_utils.enable("hirad", default_set=True)


def view3d():
    window = bpy.context.window_manager.windows[0]
    area = next(a for a in window.screen.areas if a.type == "VIEW_3D")
    region = next(r for r in area.regions if r.type == "WINDOW")
    return dict(window=window, screen=window.screen, area=area, region=region)


def finish():
    with open(OUT, "w") as f:
        json.dump(report, f)
    bpy.ops.wm.quit_blender()
"""


def run(tmp_path, driver: str, **names) -> dict:
    out = tmp_path / "report.json"
    script = tmp_path / "driver.py"
    values = dict(HERE=HERE, OUT=str(out), **names)
    script.write_text("".join(f"{k} = {v!r}\n" for k, v in values.items()) + PRELUDE + driver)
    proc = subprocess.run(["xvfb-run", "-a", "-s", "-screen 0 1024x768x24",
                           bpy.app.binary_path, "--factory-startup", "-P", str(script)],
                          env=dict(os.environ), capture_output=True, text=True, timeout=300)
    assert out.exists(), proc.stdout[-2000:] + proc.stderr[-2000:]
    report = json.loads(out.read_text())
    assert "error" not in report, report["error"]
    return report
