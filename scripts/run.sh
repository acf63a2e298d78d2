#!/usr/bin/env bash
# Installs what is missing, builds deformd and the browser editor, and starts the server on the
# built-in demo meshes (the Stanford bunny and the paper's square pillar).
#   scripts/run.sh [serve options...]     e.g. scripts/run.sh --port 9000 --mesh my.obj
# The server prints the editor's URL; stop it with Ctrl+C.
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
"$here/scripts/setup.sh"
cmake -S "$here" -B "$here/build" -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build "$here/build" -j "$(nproc)" --target deformd deformd_testdata
if [[ -f $here/web_client/package.json ]]; then
  (cd "$here/web_client" && npm run --silent build)
fi
exec "$here/build/app/deformd" serve "$@"
