#!/usr/bin/env bash
# Runs one libFuzzer target of this folder: for ctest (CMakeLists.txt) and scripts/fuzz.sh.
#   run_fuzzer.sh inputs FUZZER NAME
#       runs every file of corpus/NAME/ and regressions/NAME/ once
#   run_fuzzer.sh fuzz FUZZER NAME SECONDS WORK_DIR
#       fuzzes for SECONDS from corpus/NAME/; WORK_DIR is emptied first and gets the new
#       inputs, WORK_DIR/crashes/ what fails
#   run_fuzzer.sh explore FUZZER NAME SECONDS WORK_DIR
#       the same, but WORK_DIR is kept (the corpus grows run after run) and what fails is saved
#       in regressions/NAME/
# The dictionary is dict/NAME.dict, else dict/PREFIX.dict (PREFIX: NAME up to its first '_'),
# if there is one. Exits non-zero when the target finds a crash, a leak, a timeout (10 s for one
# input) or an out-of-memory (2 GiB).
set -euo pipefail
fuzz_dir=$(cd "$(dirname "$0")" && pwd)
mode=$1 fuzzer=$2 name=$3
shift 3
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}
seeds=$fuzz_dir/corpus/$name
regressions=$fuzz_dir/regressions/$name
options=(-timeout=10 -rss_limit_mb=2048)

case $mode in
  inputs)
    files=()
    for dir in "$seeds" "$regressions"; do
      [[ -d $dir ]] || continue
      while IFS= read -r -d '' file; do files+=("$file"); done \
        < <(find "$dir" -maxdepth 1 -type f -print0 | sort -z)
    done
    if ((${#files[@]} == 0)); then
      echo "run_fuzzer: no inputs for $name"
      exit 0
    fi
    exec "$fuzzer" "${options[@]}" "${files[@]}"
    ;;
  fuzz | explore)
    seconds=$1 work=$2
    if [[ $mode == fuzz ]]; then
      rm -rf "$work"
      artifacts=$work/crashes
    else
      artifacts=$regressions
    fi
    mkdir -p "$work" "$artifacts"
    for dict in "$fuzz_dir/dict/$name.dict" "$fuzz_dir/dict/${name%%_*}.dict"; do
      if [[ -f $dict ]]; then
        options+=(-dict="$dict")
        break
      fi
    done
    status=0
    "$fuzzer" "${options[@]}" -max_total_time="$seconds" -print_final_stats=1 \
      -artifact_prefix="$artifacts/" "$work" "$seeds" || status=$?
    rmdir --ignore-fail-on-non-empty "$artifacts"  # no empty folder left in regressions/
    exit "$status"
    ;;
  *)
    echo "usage: run_fuzzer.sh inputs|fuzz|explore FUZZER NAME [SECONDS WORK_DIR]" >&2
    exit 2
    ;;
esac
