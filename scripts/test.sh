#!/usr/bin/env bash
# Installs what is missing, builds deformd and runs every test, in two builds:
#   1. Release with g++ in build/: ctest runs every test (GoogleTest programs, the server's
#      integration tests, the web client's and browser tests);
#   2. sanitized with clang++ in build-fuzz/ (AddressSanitizer and UndefinedBehaviorSanitizer,
#      scripts/sanitized_build.sh): ctest runs the same tests (but the web client's own and the
#      browser tests, see tests/e2e/CMakeLists.txt) and the fuzz targets of fuzz/: each one over
#      its seeds and regression inputs, then fuzzing for a few seconds.
# Both parts run even when the first fails; any failure fails the command.
#   scripts/test.sh [--quick]      --quick: the Release build and its tests only
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
quick=0
for arg in "$@"; do
  case $arg in
    --quick) quick=1 ;;
    *)
      echo "usage: scripts/test.sh [--quick]" >&2
      exit 2
      ;;
  esac
done
setup_options=(--browser --services)
((quick)) || setup_options+=(--sanitize)
"$here/scripts/setup.sh" "${setup_options[@]}"
jobs=$(nproc)

echo "test: Release build (g++) in build/"
cmake -S "$here" -B "$here/build" -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build "$here/build" -j "$jobs"
failed=()
ctest --test-dir "$here/build" --output-on-failure -j "$jobs" || failed+=(Release)
if ((!quick)); then
  echo "test: sanitized build (clang++, ASan + UBSan, fuzz targets) in build-fuzz/"
  "$here/scripts/sanitized_build.sh"
  export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
  ctest --test-dir "$here/build-fuzz" --output-on-failure -j "$jobs" || failed+=(sanitized)
fi
if ((${#failed[@]})); then
  echo "test: failures in the tests of: ${failed[*]}" >&2
  exit 1
fi
