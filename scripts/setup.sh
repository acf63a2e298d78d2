#!/usr/bin/env bash
# Installs what deformd needs on Debian 12 (idempotent: quick when everything is present).
#   scripts/setup.sh             build dependencies, the web client's npm packages, test data
#   scripts/setup.sh --browser   also Chromium for the browser tests
#   scripts/setup.sh --sanitize  also clang, its sanitizer and libFuzzer runtimes and
#                                llvm-symbolizer (the sanitized build and the fuzz targets)
#   scripts/setup.sh --services  also the servers the tests start on loopback ports (nginx,
#                                PostgreSQL); their packages' own services are not started
# The options combine.
# Package lists live here only; the Dockerfile calls this script too.
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)

packages=(
  build-essential cmake pkg-config git ca-certificates curl
  libboost-dev libboost-system-dev libssl-dev openssl zlib1g-dev libtinygltf-dev libmeshoptimizer-dev python3
  libopenmesh-dev nlohmann-json3-dev libflann-dev liblz4-dev
  libcgal-dev libgmp-dev libmpfr-dev libeigen3-dev libtbb-dev
  libgtest-dev libgmock-dev libbenchmark-dev libpq-dev
)
# Node.js (>= 20 for the web client's build tools): Debian's packages only where none is installed
# (an existing Node.js from another source brings its own npm, which Debian's npm conflicts with).
command -v node >/dev/null || packages+=(nodejs)
command -v npm >/dev/null || packages+=(npm)
for option in "$@"; do
  case $option in
    --browser) packages+=(chromium chromium-driver) ;;
    --sanitize) packages+=(clang libclang-rt-14-dev llvm) ;;
    --services) packages+=(nginx postgresql) ;;
    *)
      echo "usage: scripts/setup.sh [--browser] [--sanitize] [--services]" >&2
      exit 2
      ;;
  esac
done

missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  echo "setup: installing ${missing[*]}"
  sudo_cmd=()
  [[ $(id -u) -ne 0 ]] && sudo_cmd=(sudo)
  export DEBIAN_FRONTEND=noninteractive
  "${sudo_cmd[@]}" apt-get update -qq
  # Packages with a service (nginx) must not start it: the tests start their own, on loopback
  # ports they pick. policy-rc.d answering 101 tells Debian's scripts not to start anything.
  policy=/usr/sbin/policy-rc.d
  own_policy=0
  if [[ ! -e $policy ]]; then
    printf '#!/bin/sh\nexit 101\n' | "${sudo_cmd[@]}" tee "$policy" >/dev/null
    "${sudo_cmd[@]}" chmod +x "$policy"
    own_policy=1
  fi
  status=0
  "${sudo_cmd[@]}" apt-get install -y -qq --no-install-recommends "${missing[@]}" || status=$?
  ((own_policy)) && "${sudo_cmd[@]}" rm -f "$policy"
  ((status == 0)) || exit "$status"
fi

# npm packages: the web client, the test data (Stanford bunny from the `bunny` package) and the
# benchmarks' comparison server (ws).
install_npm() {
  local dir=$1
  [[ -f $dir/package.json ]] || return 0
  if [[ ! -d $dir/node_modules || $dir/package-lock.json -nt $dir/node_modules/.package-lock.json ]]; then
    echo "setup: npm install in ${dir#"$here"/}"
    (cd "$dir" && npm ci --no-audit --no-fund --loglevel=error)
  fi
}
install_npm "$here/tools/testdata"
install_npm "$here/web_client"
install_npm "$here/bench"
