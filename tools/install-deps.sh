#!/usr/bin/env bash
# Installs the Debian 12 packages HiRad needs to build, test and run.
# Safe to run again: when everything is installed it only checks.
set -euo pipefail

packages=(
  build-essential cmake pkg-config
  libembree-dev libeigen3-dev libtbb-dev libtinyobjloader-dev
  pybind11-dev libgtest-dev
  python3 python3-dev python3-numpy python3-pytest
  clang-format
)
# Extra groups, e.g. `install-deps.sh blender` for the add-on's tests.
for extra in "$@"; do
  case "$extra" in
    # xvfb: a virtual X display for the one test of the interactive (modal) solve.
    blender) packages+=(blender xvfb xauth) ;;
    *) echo "install-deps.sh: unknown group '$extra'" >&2; exit 2 ;;
  esac
done

missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
[ ${#missing[@]} -eq 0 ] && exit 0

echo "install-deps.sh: installing ${missing[*]}"
SUDO=""
if [ "$(id -u)" -ne 0 ]; then
  command -v sudo >/dev/null || { echo "install-deps.sh: run as root or install sudo" >&2; exit 1; }
  SUDO="sudo"
fi
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
