#!/usr/bin/env bash
# Makes the stored Cycles references of tests/data/validation/ (tools/make_validation.py) in
# headless Blender with addon/ installed as the add-on `hirad`, as tools/blender-tests.sh does.
# ARGS go to the script: `tools/make-validation.sh [NAMES...] [--samples N] [--points N]`.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
compgen -G "addon/_hirad*.so" >/dev/null || {
  echo "make-validation.sh: addon/_hirad*.so is missing: run tools/build.sh first" >&2; exit 1; }
scripts=$(mktemp -d "${TMPDIR:-/tmp}/hirad-scripts.XXXXXX")
trap 'rm -rf "$scripts"' EXIT
mkdir -p "$scripts/addons"
ln -s "$root/addon" "$scripts/addons/hirad"
export BLENDER_USER_SCRIPTS="$scripts"
export PYTHONDONTWRITEBYTECODE=1
blender -b --factory-startup --python-exit-code 1 -P tools/make_validation.py -- "$@"
