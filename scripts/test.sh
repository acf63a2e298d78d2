#!/usr/bin/env bash
# Installs what is missing, builds deformd and runs every test.
#   scripts/test.sh [BUILD_DIR]      (default: build)
# Environment: DEFORMD_SANITIZE=1 builds with ASan/UBSan instead (in build-sanitize).
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
"$here/scripts/setup.sh" --browser

build=${1:-$here/build}
cmake_args=(-DCMAKE_BUILD_TYPE=Release)
if [[ ${DEFORMD_SANITIZE:-0} == 1 ]]; then
  build=${1:-$here/build-sanitize}
  cmake_args=(-DCMAKE_BUILD_TYPE=RelWithDebInfo -DDEFORMD_SANITIZE=ON -DDEFORMD_BUILD_BENCHMARKS=OFF)
fi
cmake -S "$here" -B "$build" "${cmake_args[@]}"
cmake --build "$build" -j "$(nproc)"
ctest --test-dir "$build" --output-on-failure -j "$(nproc)"
