#!/usr/bin/env bash
# Builds the add-on zip out/hirad-addon.zip: one folder hirad/ holding addon/'s code, the
# manifest and the built _hirad module (no __pycache__). Install it with Preferences >
# Add-ons > Install (Blender 3.x) or "Install from Disk" / "Install legacy add-on" (4.2+).
# Runs tools/build.sh first; `--no-build` zips the module already in addon/. HIRAD_ZIP=PATH
# writes the zip elsewhere.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ "${1:-}" != "--no-build" ]; then
  bash tools/build.sh
fi
compgen -G "addon/_hirad*.so" >/dev/null || {
  echo "package-addon.sh: addon/_hirad*.so is missing: run tools/build.sh" >&2; exit 1; }
export HIRAD_ZIP="${HIRAD_ZIP:-out/hirad-addon.zip}"
mkdir -p "$(dirname "$HIRAD_ZIP")"
/usr/bin/python3 - <<'PY'
import os
import zipfile

out = os.environ["HIRAD_ZIP"]
count = 0
with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as archive:
    for folder, dirs, files in os.walk("addon"):
        dirs[:] = sorted(d for d in dirs if d != "__pycache__" and not d.startswith("."))
        for name in sorted(files):
            if name.endswith((".pyc", ".pyo")) or name.startswith("."):
                continue
            path = os.path.join(folder, name)
            archive.write(path, os.path.join("hirad", os.path.relpath(path, "addon")))
            count += 1
print(f"package-addon.sh: wrote {out} ({count} files, {os.path.getsize(out):,} bytes)")
PY
