"""The zip of tools/package-addon.sh: one folder hirad/ with code, manifest and module, and
it installs and enables in a fresh Blender (a subprocess with its own scripts folder, so
this run's symlinked add-on is never touched)."""

import os
import subprocess
import zipfile

import bpy

ROOT = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))

INSTALL = """
import addon_utils, bpy, sys
bpy.ops.preferences.addon_install(filepath=sys.argv[-1])
module = addon_utils.enable("hirad", default_set=True)
assert module is not None and hasattr(bpy.types, "HIRAD_OT_solve")
from hirad.core import scene_data
print("INSTALLED", module.__file__, scene_data.native_module().__file__)
"""


def test_zip_contents_and_install(tmp_path):
    archive = tmp_path / "hirad-addon.zip"
    env = dict(os.environ, HIRAD_ZIP=str(archive))
    subprocess.run(["bash", os.path.join(ROOT, "tools", "package-addon.sh"), "--no-build"],
                   check=True, env=env, capture_output=True, timeout=120)
    names = zipfile.ZipFile(archive).namelist()
    expected = sorted(os.path.relpath(os.path.join(folder, name), os.path.join(ROOT, "addon"))
                      for folder, _, files in os.walk(os.path.join(ROOT, "addon"))
                      for name in files if name.endswith((".py", ".toml", ".so"))
                      and "__pycache__" not in folder)
    assert set(expected) <= {n[len("hirad/"):] for n in names}
    assert all(n.startswith("hirad/") and "__pycache__" not in n for n in names)
    assert any(n.startswith("hirad/_hirad") and n.endswith(".so") for n in names)

    script = tmp_path / "install.py"
    script.write_text(INSTALL)
    env = dict(os.environ, BLENDER_USER_SCRIPTS=str(tmp_path / "scripts"))
    run = subprocess.run([bpy.app.binary_path, "-b", "--factory-startup", "--python-exit-code",
                          "1", "-P", str(script), "--", str(archive)], env=env,
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr
    line = next(l for l in run.stdout.splitlines() if l.startswith("INSTALLED"))
    assert line.count(str(tmp_path / "scripts" / "addons" / "hirad")) == 2, line
