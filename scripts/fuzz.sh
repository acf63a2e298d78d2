#!/usr/bin/env bash
# Runs the libFuzzer targets of fuzz/ for as long as asked, in the sanitized build (build-fuzz/,
# built first when needed), one after another.
#   scripts/fuzz.sh [TARGET ...] [--seconds N]
# TARGET: frames, mesh_obj, mesh_off, mesh_ply, mesh_stl, http, ws_command (default: all);
# N: seconds for each target (default 60). New inputs are kept in build-fuzz/fuzz/corpus/TARGET/
# for the next run. A crash, leak, timeout or out-of-memory is saved in fuzz/regressions/TARGET/
# (from then on a regression input that scripts/test.sh runs); the script goes on with the next
# target and exits non-zero at the end.
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
all=(frames mesh_obj mesh_off mesh_ply mesh_stl http ws_command)
usage() {
  echo "usage: scripts/fuzz.sh [TARGET ...] [--seconds N]   TARGET: ${all[*]}" >&2
  exit 2
}
seconds=60
targets=()
while (($#)); do
  case $1 in
    --seconds)
      (($# >= 2)) || usage
      seconds=$2
      shift 2
      ;;
    --seconds=*)
      seconds=${1#--seconds=}
      shift
      ;;
    -h | --help) usage ;;
    *)
      [[ " ${all[*]} " == *" $1 "* ]] || usage
      targets+=("$1")
      shift
      ;;
  esac
done
[[ $seconds =~ ^[0-9]+$ && $seconds -gt 0 ]] || usage
((${#targets[@]})) || targets=("${all[@]}")

"$here/scripts/setup.sh" --sanitize
"$here/scripts/sanitized_build.sh" "${targets[@]/#/fuzz_}"

failed=()
for target in "${targets[@]}"; do
  echo "fuzz: $target for $seconds s"
  if ! "$here/fuzz/run_fuzzer.sh" explore "$here/build-fuzz/fuzz/fuzz_$target" "$target" \
    "$seconds" "$here/build-fuzz/fuzz/corpus/$target"; then
    failed+=("$target")
  fi
done
if ((${#failed[@]})); then
  echo "fuzz: found failures in ${failed[*]}: see fuzz/regressions/" >&2
  exit 1
fi
echo "fuzz: nothing found"
