"""A second Blender with its UI, for what needs a window (timers, modal operators).

`run(tmp_path, driver, blend="", **names)` starts Blender (opening `blend` if given) on a virtual X display (xvfb-run;
`tools/install-deps.sh blender` installs it) with a script made of the given names, PRELUDE
and `driver`: the test's own `advance()`, called on a timer by `run_steps(advance,
interval)`, which fills the dict `report` and, at the end, calls `finish()` (write it, quit)
and returns "done". Returns the report, asserting it holds no "error" (the traceback of an
exception in the driver). Tests using it carry `needs_xvfb`.

`RecordingLayout` stands in for a panel's layout in `blender -b`, where panels never draw.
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


def run_steps(step, interval):
    # Calls step() on a timer every `interval` seconds until it returns "done"; an
    # exception ends the run with its traceback in report["error"].
    def tick():
        try:
            if step() == "done":
                return None
        except Exception:
            import traceback
            report["error"] = traceback.format_exc()
            finish()
            return None
        return interval
    bpy.app.timers.register(tick, first_interval=0.5)
"""


def run(tmp_path, driver: str, blend: str = "", **names) -> dict:
    """blend: a .blend for Blender to open (with its UI) before the script runs."""
    out = tmp_path / "report.json"
    script = tmp_path / "driver.py"
    values = dict(HERE=HERE, OUT=str(out), **names)
    script.write_text("".join(f"{k} = {v!r}\n" for k, v in values.items()) + PRELUDE + driver)
    proc = subprocess.run(["xvfb-run", "-a", "-s", "-screen 0 1024x768x24",
                           bpy.app.binary_path, "--factory-startup"] + ([blend] if blend else [])
                          + ["-P", str(script)],
                          env=dict(os.environ), capture_output=True, text=True, timeout=300)
    assert out.exists(), proc.stdout[-2000:] + proc.stderr[-2000:]
    report = json.loads(out.read_text())
    assert "error" not in report, report["error"]
    return report


class RecordingLayout:
    """A stand-in for UILayout: checks every drawn property and operator exists."""

    def __init__(self, drawn):
        self.drawn = drawn

    def __getattr__(self, name):
        if name in ("row", "column", "box", "split", "grid_flow", "column_flow"):
            return lambda *args, **kwargs: RecordingLayout(self.drawn)
        return lambda *args, **kwargs: None

    def __setattr__(self, name, value):
        object.__setattr__(self, name, value)

    def prop(self, data, name, **kwargs):
        assert name in data.bl_rna.properties, name
        self.drawn.append(name)

    def prop_search(self, data, name, search_data, search_name, **kwargs):
        assert name in data.bl_rna.properties and hasattr(search_data, search_name), name
        self.drawn.append(name)

    def operator(self, idname, **kwargs):
        module, name = idname.split(".")
        assert hasattr(bpy.types, f"{module.upper()}_OT_{name}"), idname
        self.drawn.append(idname)
        return type("Properties", (), {})()
