#!/usr/bin/env bash
# Configures and builds the sanitized build in build-fuzz/: clang++, AddressSanitizer and
# UndefinedBehaviorSanitizer (all of it but vptr, see CMakeLists.txt) on everything, and the
# libFuzzer targets of fuzz/ (DEFORMD_FUZZ).
#   scripts/sanitized_build.sh [CMAKE_TARGET...]     (default: all)
# scripts/test.sh and scripts/fuzz.sh use it; run scripts/setup.sh --sanitize first.
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
build=$here/build-fuzz
# -O2 with line tables only: stack traces name file and line, and the build stays quick.
cmake -S "$here" -B "$build" -DCMAKE_CXX_COMPILER=clang++ -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DCMAKE_CXX_FLAGS_RELWITHDEBINFO="-O2 -gline-tables-only -DNDEBUG" \
  -DDEFORMD_FUZZ=ON -DDEFORMD_BUILD_BENCHMARKS=OFF >/dev/null
targets=()
for target in "$@"; do targets+=(--target "$target"); done
cmake --build "$build" -j "$(nproc)" "${targets[@]}"
