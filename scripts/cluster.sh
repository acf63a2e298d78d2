#!/usr/bin/env bash
# A deformd cluster on this machine, on 127.0.0.1 only (docs/SCALING.md): PostgreSQL as the
# shared store, N instances of `deformd serve --store-url`, and nginx in front of them routing
# each request by a consistent hash of its mesh id (docker/nginx-cluster.conf).
#   scripts/cluster.sh start --dir D [--instances N] [--port P] [--binary PATH] [-- FLAGS...]
#   scripts/cluster.sh stop --dir D
#   scripts/cluster.sh status --dir D
# start: N instances (default 3) of PATH (default build/app/deformd), each also given FLAGS;
# nginx on 127.0.0.1:P (default 8080; 0 picks a free port). Everything lives in D: the
# PostgreSQL cluster (D/pg, its log D/pg.log), the logs D/instance-K.log, nginx's config
# D/nginx.conf and its files (D/nginx/), pid files (D/run/NAME.pid: pid and start time, so that
# a reused pid is never signalled), and D/cluster.json, which says where everything is:
#   {"proxy_port":P,"nginx_pid":...,"postgres_port":...,"postgres_pid":...,"store_url":"...",
#    "instances":[{"name":"i1","port":...,"pid":...},...]}
# The last line on stdout is "editor: http://127.0.0.1:P/". A start that fails stops what it
# had started. A stopped cluster's D starts again with its data.
# stop: nginx, then the instances (SIGTERM, SIGKILL after 15 s), then PostgreSQL (fast
# shutdown); idempotent; removes cluster.json and the pid files, keeps the data and the logs.
# status: which of the processes run (exit 0 when all do).
# PostgreSQL and nginx are Debian's packages (scripts/setup.sh --services). As root, PostgreSQL
# runs as the postgres user (initdb refuses root), which therefore must be able to enter D.
set -euo pipefail
here=$(cd "$(dirname "$0")/.." && pwd)
nginx_binary=/usr/sbin/nginx
template=$here/docker/nginx-cluster.conf
start_timeout=60     # seconds for an instance's "listening on" line, and nginx's port
stop_timeout=15      # seconds an instance has for SIGTERM before SIGKILL (it stops within ~8 s)
upstream_params="max_fails=1 fail_timeout=5s"

usage() {
  cat <<'EOF'
usage: scripts/cluster.sh start --dir D [--instances N] [--port P] [--binary PATH] [-- FLAGS...]
       scripts/cluster.sh stop --dir D
       scripts/cluster.sh status --dir D
  start    PostgreSQL (D/pg), N deformd instances (default 3; `serve --host 127.0.0.1
           --port 0 --store-url ... --instance-name iK FLAGS...`) and nginx on 127.0.0.1:P
           (default 8080, 0: a free port), all on 127.0.0.1; writes D/cluster.json and prints
           "editor: http://127.0.0.1:P/" last. PATH: the deformd binary (default
           build/app/deformd). Behind the proxy every client has nginx's address: for many
           clients pass -- --max-connections-per-address 0.
  stop     stops everything start started; the data in D stays.
  status   which processes run.
EOF
}

die() {
  echo "cluster: $*" >&2
  exit 1
}
say() { echo "cluster: $*" >&2; }

# Sets started to the start time of process $1 (clock ticks since boot, field 22 of
# /proc/PID/stat), or to nothing when there is no such process or it is a zombie. A pid with
# its start time names one process: a pid reused since is not taken for it. (No subshell: a
# signal to this script must not make a live process look gone.)
start_time() {
  local stat fields
  started=""
  { read -r stat <"/proc/$1/stat"; } 2>/dev/null || return 0
  read -ra fields <<<"${stat##*) }"
  [[ ${fields[0]} == Z ]] || started=${fields[19]}
}

# Whether process $1, started at $2, still runs.
alive() {
  [[ -n $1 && -n $2 ]] || return 1
  start_time "$1"
  [[ $started == "$2" ]]
}

# Waits up to $3 seconds for process $1 (started at $2) to end.
wait_gone() {
  local i
  for ((i = 0; i < $3 * 10; i++)); do
    alive "$1" "$2" || return 0
    sleep 0.1
  done
  ! alive "$1" "$2"
}

# Pid files D/run/NAME.pid: "PID START_TIME".
record_pid() {
  start_time "$2"
  echo "$2 $started" >"$run_dir/$1.pid"
}

# Stops the processes named by pid files $@ (paths): SIGTERM (and SIGCONT, so that a paused
# one handles it) to all, up to $stop_bound seconds for them to end, then SIGKILL to the
# process group of those left (each was started with setsid, so its group is its own).
stop_bound=$stop_timeout
stop_pidfiles() {
  local file pid start name deadline=$((SECONDS + stop_bound))
  for file in "$@"; do
    read -r pid start <"$file" || true
    if alive "$pid" "$start"; then
      kill -s TERM "$pid" 2>/dev/null || true
      kill -s CONT "$pid" 2>/dev/null || true
    fi
  done
  for file in "$@"; do
    read -r pid start <"$file" || true
    name=$(basename "$file" .pid)
    while alive "$pid" "$start" && ((SECONDS < deadline)); do sleep 0.1; done
    if alive "$pid" "$start"; then
      say "$name (pid $pid) still runs after ${stop_bound} s: SIGKILL"
      kill -s KILL -- "-$pid" 2>/dev/null || kill -s KILL "$pid" 2>/dev/null || true
      wait_gone "$pid" "$start" 5 || say "$name (pid $pid) survived SIGKILL"
    fi
    alive "$pid" "$start" || rm -f "$file"
  done
}

# PostgreSQL's binaries: those of the version that made D/pg, else the newest installed.
find_pg_bin() {
  local version candidates
  if [[ -f $pg_dir/PG_VERSION ]]; then
    version=$(<"$pg_dir/PG_VERSION")
    [[ -x /usr/lib/postgresql/$version/bin/pg_ctl ]] ||
      die "$pg_dir is PostgreSQL $version's, whose binaries (/usr/lib/postgresql/$version/bin/)" \
        "are missing: scripts/setup.sh --services installs PostgreSQL"
    pg_bin=/usr/lib/postgresql/$version/bin
    return 0
  fi
  candidates=(/usr/lib/postgresql/*/bin/initdb)
  [[ -x ${candidates[0]} ]] ||
    die "PostgreSQL's server binaries (/usr/lib/postgresql/*/bin/) are missing:" \
      "scripts/setup.sh --services installs them"
  pg_bin=$(printf '%s\n' "${candidates[@]%/initdb}" | sort -V | tail -n 1)
}

# Runs a PostgreSQL program as the postgres user when this runs as root (initdb, pg_ctl and
# postgres refuse root), from / (the caller's directory may be closed to postgres).
as_pg() {
  if ((root)); then
    (cd / && exec runuser -u postgres -- "$@")
  else
    "$@"
  fi
}

pg_running() {
  [[ -f $pg_dir/postmaster.pid ]] && as_pg "$pg_bin/pg_ctl" status -D "$pg_dir" >/dev/null 2>&1
}

pg_stop() {
  if pg_running; then
    say "stopping PostgreSQL (fast shutdown)"
    as_pg "$pg_bin/pg_ctl" stop -s -D "$pg_dir" -m fast -w -t 60 ||
      say "pg_ctl stop failed: see $pg_log"
  fi
}

free_port() {
  python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'
}

port_open() {
  (exec 3<>"/dev/tcp/127.0.0.1/$1") 2>/dev/null
}

# The pid files of what runs now (or ran) from D: nginx's and the instances'.
pidfiles() {
  local file
  for file in "$run_dir"/nginx.pid "$run_dir"/i*.pid; do
    [[ -f $file ]] && echo "$file"
  done
  return 0
}

# Whether anything started from D still runs.
anything_runs() {
  local file pid start
  while read -r file; do
    read -r pid start <"$file" || true
    alive "$pid" "$start" && return 0
  done < <(pidfiles)
  [[ -d $pg_dir ]] && find_pg_bin && pg_running
}

set_dir() {
  [[ -n $1 ]] || die "--dir D is required"
  mkdir -p "$1"
  dir=$(cd "$1" && pwd)
  run_dir=$dir/run
  pg_dir=$dir/pg
  pg_log=$dir/pg.log
}

root=0
[[ $(id -u) -eq 0 ]] && root=1

# ---------------------------------------------------------------------------------------------
# start

# What start has started, for the clean-up when it fails.
started_pidfiles=()
pg_started=0
start_ok=0
clean_up_failed_start() {
  ((start_ok)) && return 0
  say "start failed: stopping what it started"
  stop_bound=5
  local nginx_files=() instance_files=() file
  for file in "${started_pidfiles[@]}"; do
    if [[ $file == */nginx.pid ]]; then nginx_files+=("$file"); else instance_files+=("$file"); fi
  done
  ((${#nginx_files[@]} == 0)) || stop_pidfiles "${nginx_files[@]}"
  ((${#instance_files[@]} == 0)) || stop_pidfiles "${instance_files[@]}"
  if ((pg_started)); then pg_stop; fi
  return 0
}

# Makes D/pg when it is not there yet: a cluster whose superuser is deformd, trusted on
# 127.0.0.1 (a development cluster: any local user may connect as deformd; see
# docker/compose-cluster.yaml for one with a password).
pg_init() {
  if ((root)); then
    id postgres >/dev/null 2>&1 ||
      die "as root, PostgreSQL runs as the postgres user, which is missing (Debian's" \
        "postgresql package makes it: scripts/setup.sh --services)"
    # postgres must reach D/pg, and D may be private: mktemp -d makes it 0700, owned by root.
    # o+x lets other users enter D (not list it); the directories above D need it as well
    # (/tmp has it).
    chmod o+x "$dir"
    runuser -u postgres -- test -x "$dir" ||
      die "the postgres user cannot enter $dir: give every directory above it o+x," \
        "or use a directory under /tmp"
  fi
  touch "$pg_log"
  if ((root)); then chown postgres: "$pg_log"; fi
  [[ -f $pg_dir/PG_VERSION ]] && return 0
  mkdir -p "$pg_dir"
  chmod 0700 "$pg_dir"
  if ((root)); then chown postgres: "$pg_dir"; fi
  say "initdb $pg_dir (PostgreSQL $(basename "$(dirname "$pg_bin")"))"
  as_pg "$pg_bin/initdb" -D "$pg_dir" -U deformd --auth=trust -E UTF8 --no-locale \
    --data-checksums >>"$pg_log" 2>&1 || die "initdb failed: see $pg_log"
  cat >>"$pg_dir/postgresql.conf" <<'EOF'

# scripts/cluster.sh: TCP on 127.0.0.1 only (the port is given at each start), no Unix socket,
# every commit on stable storage before it is acknowledged (the store's point).
listen_addresses = '127.0.0.1'
unix_socket_directories = ''
fsync = on
synchronous_commit = on
full_page_writes = on
EOF
}

# Starts PostgreSQL on a free port (another one when something took it meanwhile), then makes
# the database deformd when it is missing. Sets pg_port and pg_pid.
pg_start() {
  local attempt size
  for attempt in 1 2 3; do
    pg_port=$(free_port)
    while [[ $pg_port == "$proxy_port" ]]; do pg_port=$(free_port); done
    size=$(stat -c %s "$pg_log")
    pg_started=1
    # -s: pg_ctl says only what goes wrong (on stderr); the server's own log is -l's.
    if as_pg "$pg_bin/pg_ctl" start -s -D "$pg_dir" -l "$pg_log" -w -t "$start_timeout" \
      -o "-p $pg_port"; then
      break
    fi
    tail -c +"$((size + 1))" "$pg_log" | grep -q "could not bind" ||
      die "PostgreSQL did not start: see $pg_log
$(tail -n 15 "$pg_log")"
    say "PostgreSQL's port $pg_port was taken (attempt $attempt), trying another"
    ((attempt < 3)) || die "PostgreSQL found no free port: see $pg_log"
  done
  pg_pid=$(head -n 1 "$pg_dir/postmaster.pid")
  local psql=("$pg_bin/psql" -X -q -h 127.0.0.1 -p "$pg_port" -U deformd)
  local exists
  exists=$("${psql[@]}" -d postgres -tAc "SELECT 1 FROM pg_database WHERE datname = 'deformd'") ||
    die "PostgreSQL does not answer on 127.0.0.1:$pg_port: see $pg_log"
  if [[ $exists != 1 ]]; then
    "$pg_bin/createdb" -h 127.0.0.1 -p "$pg_port" -U deformd deformd || die "createdb failed"
  fi
  say "PostgreSQL on 127.0.0.1:$pg_port (pid $pg_pid), data in $pg_dir"
}

# Waits for instance $1's "listening on http://127.0.0.1:PORT/" line; sets instance_ports[$1].
wait_listening() {
  local k=$1 log=$dir/instance-$1.log pid start port deadline=$((SECONDS + start_timeout))
  read -r pid start <"$run_dir/i$k.pid"
  while :; do
    port=$(sed -n 's|.*listening on http://127\.0\.0\.1:\([0-9][0-9]*\)/.*|\1|p' "$log" | head -n 1)
    if [[ -n $port ]]; then
      instance_ports[k]=$port
      instance_pids[k]=$pid
      return 0
    fi
    alive "$pid" "$start" || die "instance i$k ended before listening: $log says
$(tail -n 15 "$log")"
    ((SECONDS < deadline)) || die "instance i$k not listening after ${start_timeout} s: see $log"
    sleep 0.1
  done
}

# docker/nginx-cluster.conf with its placeholders replaced (comment lines are left as they are).
render_nginx_conf() {
  local listen=$1 servers=$2 prefix=$3 line out=""
  while IFS= read -r line || [[ -n $line ]]; do
    if [[ ! $line =~ ^[[:space:]]*# ]]; then
      line=${line//@LISTEN@/"$listen"}
      line=${line//@UPSTREAM_SERVERS@/"$servers"}
      line=${line//@PREFIX@/"$prefix"}
      [[ ! $line =~ @[A-Z_]+@ ]] || die "$template: unknown placeholder in: $line"
    fi
    out+=$line$'\n'
  done <"$template"
  printf '%s' "$out"
}

cmd_start() {
  local instances=3 port=8080 binary=$here/build/app/deformd dir_arg="" extra=()
  while (($#)); do
    case $1 in
      --instances | --port | --dir | --binary)
        (($# >= 2)) || die "$1: missing value"
        case $1 in
          --instances) instances=$2 ;;
          --port) port=$2 ;;
          --dir) dir_arg=$2 ;;
          --binary) binary=$2 ;;
        esac
        shift 2
        ;;
      --)
        shift
        extra=("$@")
        break
        ;;
      -h | --help)
        usage
        exit 0
        ;;
      *)
        usage >&2
        exit 2
        ;;
    esac
  done
  if [[ ! $instances =~ ^[0-9]{1,3}$ ]] || ((10#$instances < 1 || 10#$instances > 64)); then
    die "--instances: expected 1-64, got \"$instances\""
  fi
  if [[ ! $port =~ ^[0-9]{1,5}$ ]] || ((10#$port > 65535)); then
    die "--port: expected 0-65535, got \"$port\""
  fi
  instances=$((10#$instances))
  port=$((10#$port))
  [[ -x $binary && ! -d $binary ]] ||
    die "no deformd binary at $binary: cmake --build build -j2 --target deformd (or --binary PATH)"
  [[ -x $nginx_binary ]] || die "$nginx_binary is missing: scripts/setup.sh --services installs nginx"
  [[ -f $template ]] || die "$template is missing"
  command -v python3 >/dev/null || die "python3 is missing (it picks free ports): scripts/setup.sh"
  set_dir "$dir_arg"
  find_pg_bin
  if anything_runs; then
    die "a cluster already runs from $dir (scripts/cluster.sh status --dir $dir; stop it first)"
  fi
  [[ ! -f $dir/cluster.json ]] || say "$dir/cluster.json is stale (nothing of it runs): replacing it"
  rm -f "$dir/cluster.json" "$run_dir"/*.pid
  ((port == 0)) || ! port_open "$port" || die "127.0.0.1:$port is in use"
  mkdir -p "$run_dir"
  trap clean_up_failed_start EXIT
  trap 'exit 130' INT
  trap 'exit 143' TERM

  proxy_port=$port
  pg_init
  pg_start
  local store_url=postgresql://deformd@127.0.0.1:$pg_port/deformd

  # The instances, all at once, each in a session of its own (setsid: no signal from this
  # terminal; a group to kill), then their ports from their logs.
  local k log
  instance_ports=()
  instance_pids=()
  for ((k = 1; k <= instances; k++)); do
    log=$dir/instance-$k.log
    if [[ -f $log ]]; then mv -f "$log" "$log.prev"; fi
    setsid "$binary" serve --host 127.0.0.1 --port 0 --store-url "$store_url" \
      --instance-name "i$k" "${extra[@]}" </dev/null >"$log" 2>&1 &
    record_pid "i$k" "$!"
    started_pidfiles+=("$run_dir/i$k.pid")
  done
  for ((k = 1; k <= instances; k++)); do
    wait_listening "$k"
    say "instance i$k on 127.0.0.1:${instance_ports[k]} (pid ${instance_pids[k]})," \
      "log $dir/instance-$k.log"
  done

  # nginx, its port picked now when asked to (after the instances took theirs).
  if ((proxy_port == 0)); then
    proxy_port=$(free_port)
    while [[ $proxy_port == "$pg_port" ]]; do proxy_port=$(free_port); done
  fi
  local servers="" indent=$'\n        '
  for ((k = 1; k <= instances; k++)); do
    ((k == 1)) || servers+=$indent
    servers+="server 127.0.0.1:${instance_ports[k]} $upstream_params;"
  done
  mkdir -p "$dir/nginx"
  render_nginx_conf "127.0.0.1:$proxy_port" "$servers" "$dir/nginx" >"$dir/nginx.conf"
  setsid "$nginx_binary" -c "$dir/nginx.conf" -p "$dir/nginx/" </dev/null >>"$dir/nginx.log" 2>&1 &
  local nginx_pid=$! nginx_start deadline=$((SECONDS + start_timeout))
  record_pid nginx "$nginx_pid"
  started_pidfiles+=("$run_dir/nginx.pid")
  read -r _ nginx_start <"$run_dir/nginx.pid"
  until port_open "$proxy_port"; do
    alive "$nginx_pid" "$nginx_start" || die "nginx ended: $dir/nginx.log and $dir/nginx/error.log say
$(tail -n 5 "$dir/nginx.log" "$dir/nginx/error.log" 2>/dev/null)"
    ((SECONDS < deadline)) || die "nginx not listening on 127.0.0.1:$proxy_port after ${start_timeout} s"
    sleep 0.1
  done
  say "nginx on 127.0.0.1:$proxy_port (pid $nginx_pid), config $dir/nginx.conf, logs $dir/nginx/"

  # cluster.json, whole or not at all.
  {
    printf '{"proxy_port":%s,"nginx_pid":%s,"postgres_port":%s,"postgres_pid":%s,' \
      "$proxy_port" "$nginx_pid" "$pg_port" "$pg_pid"
    printf '"store_url":"%s","instances":[' "$store_url"
    for ((k = 1; k <= instances; k++)); do
      ((k == 1)) || printf ','
      printf '{"name":"i%s","port":%s,"pid":%s}' "$k" "${instance_ports[k]}" "${instance_pids[k]}"
    done
    printf ']}\n'
  } >"$dir/cluster.json.tmp"
  mv -f "$dir/cluster.json.tmp" "$dir/cluster.json"
  start_ok=1

  # The editor's address: the first instance's, with the proxy's port (and its #token=... when
  # the instances have a token).
  local editor rest=""
  editor=$(sed -n 's/.*editor: //p' "$dir/instance-1.log" | head -n 1)
  if [[ $editor == "http://127.0.0.1:${instance_ports[1]}/"* ]]; then
    rest=${editor#"http://127.0.0.1:${instance_ports[1]}/"}
  fi
  echo "editor: http://127.0.0.1:$proxy_port/$rest"
}

# ---------------------------------------------------------------------------------------------
# stop and status

parse_dir_only() {
  local dir_arg=""
  while (($#)); do
    case $1 in
      --dir)
        (($# >= 2)) || die "--dir: missing value"
        dir_arg=$2
        shift 2
        ;;
      -h | --help)
        usage
        exit 0
        ;;
      *)
        usage >&2
        exit 2
        ;;
    esac
  done
  [[ -n $dir_arg ]] || die "--dir D is required"
  [[ -d $dir_arg ]] || die "no directory $dir_arg"
  set_dir "$dir_arg"
}

cmd_stop() {
  parse_dir_only "$@"
  local instance_files=() file
  while read -r file; do
    [[ $file == */nginx.pid ]] || instance_files+=("$file")
  done < <(pidfiles)
  # nginx first (SIGTERM: its fast shutdown; a graceful one would wait for every WebSocket),
  # so that no client is sent from one stopping instance to the next; then the instances,
  # which end their work with the store still there; then the store.
  if [[ -f $run_dir/nginx.pid ]]; then stop_bound=10 stop_pidfiles "$run_dir/nginx.pid"; fi
  ((${#instance_files[@]} == 0)) || stop_pidfiles "${instance_files[@]}"
  if [[ -f $pg_dir/PG_VERSION ]]; then
    find_pg_bin
    pg_stop
  fi
  rm -f "$dir/cluster.json"
  say "stopped (data and logs stay in $dir)"
}

cmd_status() {
  parse_dir_only "$@"
  local file pid start name port all=0 json=""
  [[ -f $dir/cluster.json ]] && json=$(<"$dir/cluster.json")
  while read -r file; do
    read -r pid start <"$file" || true
    name=$(basename "$file" .pid)
    port=""
    if [[ $name == nginx ]]; then
      [[ $json =~ \"proxy_port\":([0-9]+) ]] && port=${BASH_REMATCH[1]}
    else
      [[ $json =~ \"name\":\"$name\",\"port\":([0-9]+) ]] && port=${BASH_REMATCH[1]}
    fi
    if alive "$pid" "$start"; then
      echo "$name: running, pid $pid${port:+, 127.0.0.1:$port}"
    else
      echo "$name: not running (pid $pid)"
      all=1
    fi
  done < <(pidfiles)
  if [[ -f $pg_dir/PG_VERSION ]]; then
    find_pg_bin
    port=""
    [[ $json =~ \"postgres_port\":([0-9]+) ]] && port=${BASH_REMATCH[1]}
    if pg_running; then
      echo "postgres: running, pid $(head -n 1 "$pg_dir/postmaster.pid")${port:+, 127.0.0.1:$port}"
    else
      echo "postgres: not running (data in $pg_dir)"
      all=1
    fi
  else
    echo "postgres: no cluster in $pg_dir"
    all=1
  fi
  [[ -f $dir/cluster.json ]] || {
    echo "no $dir/cluster.json"
    all=1
  }
  return "$all"
}

(($#)) || {
  usage >&2
  exit 2
}
command=$1
shift
case $command in
  start) cmd_start "$@" ;;
  stop) cmd_stop "$@" ;;
  status) cmd_status "$@" ;;
  -h | --help | help) usage ;;
  *)
    usage >&2
    exit 2
    ;;
esac
