#!/usr/bin/env bash
# What the cluster (docs/SCALING.md) costs and how fast it fails over, on this machine: three
# instances and PostgreSQL started by scripts/cluster.sh, nginx in front.
#   bench/bench_cluster.sh [DEFORMD] [MESH] [SECONDS] [FAILOVERS]
# DEFORMD: the binary (default build/app/deformd); MESH: the mesh to serve (default: the bunny
# subdivided to 29,394 vertices with noise, build/bench/make_scan_mesh, as in the responsiveness
# runs of docs/BENCHMARKS.md); SECONDS: each load run (default 20);
# SECONDS 0 skips the load runs. FAILOVERS: how many times the mesh's owner is killed (default 2,
# at most instances - 1).
# Prints, for `deformd load` through the proxy and straight to the mesh's owner (interleaved,
# twice; BENCH_SERVE_FLAGS in the environment: more flags for the instances): command-to-frame latency p50 / p99 with one client dragging at 60 Hz and 15 watching,
# and with 16 dragging; then, per failover, the time from the owner's SIGKILL to the first
# command answered through the proxy (the weights cache is in the store), and the new owner.
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
deformd=${1:-$here/build/app/deformd}
mesh=${2:-}
seconds=${3:-20}
failovers=${4:-2}
work=$(mktemp -d /tmp/deformd-bench-cluster-XXXXXX)
chmod o+x "$work" # the postgres user enters the cluster directory in it
cleanup() {
  "$here/scripts/cluster.sh" stop --dir "$work/cluster" >/dev/null 2>&1 || true
  rm -rf "$work"
}
trap cleanup EXIT

if [[ -z $mesh ]]; then
  mesh=$work/scan29k.off
  "$here/build/bench/make_scan_mesh" "$here/build/testdata/bunny.off" "$mesh" 20000 >/dev/null
fi
json_field() { python3 -c "import json,sys; d=json.load(sys.stdin); print($1)"; }

mkdir -p "$work/cluster"
"$here/scripts/cluster.sh" start --dir "$work/cluster" --instances 3 --port 0 --binary "$deformd" \
  -- --max-connections-per-address 0 ${BENCH_SERVE_FLAGS:-} >/dev/null 2>"$work/start.log" ||
  { cat "$work/start.log" >&2; exit 1; }
info=$work/cluster/cluster.json
proxy=$(json_field 'd["proxy_port"]' <"$info")
port_of() { json_field "[i['port'] for i in d['instances'] if i['name']=='$1'][0]" <"$info"; }
pid_of() { json_field "[i['pid'] for i in d['instances'] if i['name']=='$1'][0]" <"$info"; }

# The owner: the instance that answers for the mesh through the proxy once it is ready.
owner_of() {
  local header
  for _ in $(seq 1 1200); do
    header=$(curl -s -D - -o "$work/details.json" "http://127.0.0.1:$proxy/api/meshes/bench" || true)
    if grep -q '"state":"ready"' "$work/details.json" 2>/dev/null; then
      printf '%s\n' "$header" | tr -d '\r' | sed -n 's/^[Xx]-[Dd]eformd-[Ii]nstance: //p'
      return 0
    fi
    sleep 0.1
  done
  echo "the mesh did not become ready" >&2
  exit 1
}

vertices=$(grep -m1 -E '^[0-9]+ [0-9]+' "$mesh" | cut -d' ' -f1 || true)
echo "mesh: $(basename "$mesh") (${vertices:-?} vertices), 3 instances, load runs of $seconds s"
t0=$(date +%s.%N)
curl -s -o /dev/null -X PUT -H 'Content-Type: application/octet-stream' --data-binary "@$mesh" \
  "http://127.0.0.1:$proxy/api/meshes/bench?format=off"
owner=$(owner_of)
printf 'upload and precompute through the proxy: %.1f s; owner %s\n' \
  "$(echo "$(date +%s.%N) - $t0" | bc)" "$owner"

load() { # URL CLIENTS WATCHERS -> "p50 p99 errors"
  "$deformd" load --url "$1" --mesh bench --clients "$2" --watchers "$3" --rate 60 \
    --duration "$seconds" --json 2>/dev/null | tail -n 1 |
    json_field '"%.2f %.2f %d %s" % (d["latency_ms"]["p50"], d["latency_ms"]["p99"], d["errors"], d["consistent"])'
}
rounds=2
[[ $seconds == 0 ]] && rounds=0
((rounds)) && printf '\n%-34s %-8s %10s %10s %7s %s\n' "run" "path" "p50 ms" "p99 ms" "errors" "consistent"
direct=ws://127.0.0.1:$(port_of "$owner")/ws
for ((round = 1; round <= rounds; ++round)); do
  for shape in "1 15" "16 0"; do
    read -r clients watchers <<<"$shape"
    label="$clients dragging, $watchers watching (#$round)"
    for path in proxy direct; do
      url=ws://127.0.0.1:$proxy/ws
      [[ $path == direct ]] && url=$direct
      read -r p50 p99 errors consistent <<<"$(load "$url" "$clients" "$watchers")"
      printf '%-34s %-8s %10s %10s %7s %s\n' "$label" "$path" "$p50" "$p99" "$errors" "$consistent"
    done
  done
done

echo
for k in $(seq 1 "$failovers"); do
  revision=$(curl -s "http://127.0.0.1:$proxy/api/meshes/bench" | json_field 'd["revision"]')
  kill -9 "$(pid_of "$owner")"
  t0=$(date +%s.%N)
  for _ in $(seq 1 2000); do
    code=$(curl -s -o "$work/reply.json" -w '%{http_code}' -X POST -H 'Content-Type: application/json' \
      -d '{"op":"move","points":[{"id":1,"to":[0.01,0.02,0.03]}]}' \
      "http://127.0.0.1:$proxy/api/meshes/bench/commands" || true)
    [[ $code == 200 ]] && break
    sleep 0.02
  done
  elapsed=$(echo "$(date +%s.%N) - $t0" | bc)
  [[ $code == 200 ]] || { echo "failover $k: no answer" >&2; exit 1; }
  after=$(json_field 'd["revision"]' <"$work/reply.json")
  new_owner=$(owner_of)
  printf 'failover %d: SIGKILL of %s to the first command answered through the proxy: %.2f s (new owner %s, revision %s -> %s)\n' \
    "$k" "$owner" "$elapsed" "$new_owner" "$revision" "$after"
  owner=$new_owner
done
