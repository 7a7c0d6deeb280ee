#!/usr/bin/env bash
# Runs the add-on's tests inside headless Blender: installs addon/ as the add-on `hirad` into
# a temporary scripts folder (a symlink, so the tests use this tree), then
#   blender -b --factory-startup --python-exit-code 1 -P tests/blender/run_tests.py -- ARGS
# ARGS go to pytest, e.g. `tools/blender-tests.sh -k export -x`.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
compgen -G "addon/_hirad*.so" >/dev/null || {
  echo "blender-tests.sh: addon/_hirad*.so is missing: run tools/build.sh first" >&2; exit 1; }
command -v blender >/dev/null || { echo "blender-tests.sh: blender not found" >&2; exit 1; }
scripts=$(mktemp -d "${TMPDIR:-/tmp}/hirad-scripts.XXXXXX")
trap 'rm -rf "$scripts"' EXIT
mkdir -p "$scripts/addons"
ln -s "$root/addon" "$scripts/addons/hirad"
export BLENDER_USER_SCRIPTS="$scripts"
export PYTHONDONTWRITEBYTECODE=1
blender -b --factory-startup --python-exit-code 1 -P tests/blender/run_tests.py -- "$@"
