#!/usr/bin/env bash
# The README's screenshots, made in a Blender window on a virtual X display (xvfb-run):
#   docs/img/<sample>_open.png  each sample as it opens (its lightmap preview, through the camera)
#   docs/img/live_preview.png   a texture-paint stroke on the Cornell back wall, live
#                               (tests/blender/test_ui_live_preview.py's artefact)
# Needs tools/build.sh first and `tools/install-deps.sh blender`.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
command -v xvfb-run >/dev/null || { echo "screenshots.sh: xvfb-run not found" >&2; exit 1; }
scripts=$(mktemp -d "${TMPDIR:-/tmp}/hirad-scripts.XXXXXX")
trap 'rm -rf "$scripts"' EXIT
mkdir -p "$scripts/addons" docs/img
ln -s "$root/addon" "$scripts/addons/hirad"
for sample in cornell_box office window_room; do
  BLEND="$root/blend_samples/$sample.blend" SHOT="$root/docs/img/${sample}_open.png" \
    BLENDER_USER_SCRIPTS="$scripts" xvfb-run -a -s "-screen 0 1280x800x24" \
    blender --factory-startup -P tools/screenshot_open.py >/dev/null 2>&1
  echo "screenshots.sh: docs/img/${sample}_open.png"
done
HIRAD_TEST_ARTIFACTS="$root/docs/img" bash tools/blender-tests.sh -q -k paint_stroke_shows
echo "screenshots.sh: docs/img/live_preview.png"
blender -b --factory-startup -P tools/shrink_png.py -- docs/img/*_open.png docs/img/live_preview.png \
  >/dev/null 2>&1
echo "screenshots.sh: scaled to half size"
