#!/usr/bin/env bash
# Every test: C++ (GoogleTest via ctest), Python (pytest on _hirad and addon/core), the
# same C++ tests under AddressSanitizer + UndefinedBehaviorSanitizer, the clang-format
# check, and the add-on's tests inside headless Blender.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/install-deps.sh blender
bash tools/build.sh

echo "== clang-format"
files=$(find native bench -name '*.cpp' -o -name '*.h' | sort)
clang-format --dry-run --Werror $files

echo "== sanitizers (ASan + UBSan)"
cmake -S . -B build-asan -DCMAKE_BUILD_TYPE=RelWithDebInfo -DHIRAD_SANITIZE=ON \
  -DHIRAD_PYTHON=OFF -DHIRAD_BENCH=OFF >/dev/null
cmake --build build-asan -j"$(nproc)" --target hirad_tests
ASAN_OPTIONS=detect_leaks=1 UBSAN_OPTIONS=print_stacktrace=1 \
  ctest --test-dir build-asan --output-on-failure

echo "== C++ tests"
ctest --test-dir build --output-on-failure

echo "== Python tests"
PYTHONPATH=addon /usr/bin/python3 -m pytest tests/python -q

echo "== Blender tests (add-on, headless)"
bash tools/blender-tests.sh
