#!/usr/bin/env bash
# Tile streaming benchmark (issue 3, Targets): the demo cave's tileset.json and glb files served by
# tessera-serve and by Debian's nginx (sendfile, keep-alive, access log off, one worker per core,
# run as the current user from a config generated in a temp dir) from the same folder, both driven
# in the same run by wrk (64 connections, keep-alive, a Lua script cycling over every real file).
# The two servers run one after the other with the same wrk settings, in alternating rounds.
# Prints per round requests/s, p50/p99 latency, transfer rate and the server's CPU time per request
# (user + system of all its threads: what a shared, loaded machine changes least), then the mean
# ratio tessera-serve / nginx.
#   tests/bench/tile_bench.sh                 ROUNDS (3) rounds of DURATION (10 s) per server
#   PIN=1 THREADS=1 tests/bench/tile_bench.sh each server on CPU 0 (one nginx worker, one
#                                             tessera-serve I/O thread), wrk on CPU 1: the client on
#                                             a core of its own, as on a separate machine; where the
#                                             latency target is read on a 2-core machine (unpinned,
#                                             wrk's threads and the servers' wait for each other's
#                                             time slices and the p99 measures that)
# Installs nginx and wrk with apt-get when they are missing (not part of CI; the Debian nginx
# package may start its own service on port 80). Environment: BUILD_DIR (build), BENCH_DIR
# (build/bench-work), CONNECTIONS (64), THREADS (wrk threads, 2), SERVE_ARGS (extra tessera-serve options).
set -euo pipefail
cd "$(dirname "$0")/../.."
BUILD_DIR=${BUILD_DIR:-build}
BENCH_DIR=${BENCH_DIR:-$BUILD_DIR/bench-work}
ROUNDS=${ROUNDS:-3} DURATION=${DURATION:-10} CONNECTIONS=${CONNECTIONS:-64} THREADS=${THREADS:-2} PIN=${PIN:-0}
NGINX=$(command -v nginx || echo /usr/sbin/nginx)
if ! command -v wrk >/dev/null || [ ! -x "$NGINX" ]; then
  sudo=""; [ "$(id -u)" = 0 ] || sudo=sudo
  echo "installing wrk and nginx with apt-get" >&2
  $sudo apt-get install -y --no-install-recommends wrk nginx >&2 ||
    { $sudo apt-get update >&2 && $sudo apt-get install -y --no-install-recommends wrk nginx >&2; } ||
    { echo "needs wrk and nginx: apt-get install wrk nginx" >&2; exit 1; }
  NGINX=$(command -v nginx || echo /usr/sbin/nginx)
fi
. tests/bench/bench_cave.sh
bench_cave
BENCH_DIR=$(realpath "$BENCH_DIR")
tmp=$(mktemp -d)
serve_pid="" nginx_pid=""
cleanup() {
  [ -z "$serve_pid" ] || kill "$serve_pid" 2>/dev/null || true
  [ -z "$nginx_pid" ] || kill "$nginx_pid" 2>/dev/null || true
  wait 2>/dev/null || true
  rm -rf "$tmp"
}
trap cleanup EXIT

(cd "$BENCH_DIR" && find tilesets/cave -name '*.glb' -o -name tileset.json) | sed 's|^|/|' | sort > "$tmp/paths"
files=$(wc -l < "$tmp/paths")
bytes=$(cd "$BENCH_DIR" && sed 's|^/||' "$tmp/paths" | xargs stat -c %s | awk '{s+=$1} END {print s}')
cat > "$tmp/cycle.lua" <<'LUA'
-- Each wrk thread cycles over the file list from its own starting point. The requests are
-- formatted once: wrk.format per request costs the client more than the server spends on it.
local requests, i = {}, 0
function init(args)
  for line in io.lines(args[1]) do requests[#requests + 1] = wrk.format("GET", line) end
  i = math.random(#requests)
end
function request()
  i = i % #requests + 1
  return requests[i]
end
function done(summary, latency, requests)
  local errors = summary.errors.connect + summary.errors.read + summary.errors.write + summary.errors.status + summary.errors.timeout
  io.write(string.format("RESULT %.0f %.3f %.3f %.1f %d %d\n", summary.requests / (summary.duration / 1e6),
    latency:percentile(50) / 1000, latency:percentile(99) / 1000, summary.bytes / (summary.duration / 1e6) / 2^20, errors,
    summary.requests))
end
LUA

free_port() { python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'; }
cores=$(nproc) workers=$(nproc) server_cpu="" client_cpu="" pin_args=""
if [ "$PIN" = 1 ]; then
  [ "$cores" -ge 2 ] || { echo "PIN=1 needs two CPUs" >&2; exit 1; }
  workers=1 server_cpu="taskset -c 0" client_cpu="taskset -c 1" pin_args="--threads 1"
fi
nginx_port=$(free_port)
mkdir -p "$tmp/nginx"
user_line=""; [ "$(id -u)" = 0 ] && user_line="user $(id -un) $(id -gn);"
cat > "$tmp/nginx/nginx.conf" <<CONF
$user_line
worker_processes $workers;
daemon off;
pid $tmp/nginx/nginx.pid;
error_log $tmp/nginx/error.log warn;
events { worker_connections 4096; }
http {
  include /etc/nginx/mime.types;
  types { model/gltf-binary glb; }
  access_log off;
  sendfile on;
  tcp_nopush on;
  tcp_nodelay on;
  keepalive_timeout 65;
  keepalive_requests 100000000;
  client_body_temp_path $tmp/nginx/body;
  proxy_temp_path $tmp/nginx/proxy;
  fastcgi_temp_path $tmp/nginx/fastcgi;
  uwsgi_temp_path $tmp/nginx/uwsgi;
  scgi_temp_path $tmp/nginx/scgi;
  server {
    listen 127.0.0.1:$nginx_port;
    root $BENCH_DIR;
  }
}
CONF
$server_cpu "$NGINX" -c "$tmp/nginx/nginx.conf" -e "$tmp/nginx/error.log" &
nginx_pid=$!
$server_cpu "$BUILD_DIR/server/tessera-serve" --tilesets "$BENCH_DIR/tilesets" --db "$tmp/bench.db" --port 0 --quiet $pin_args ${SERVE_ARGS:-} \
  > "$tmp/serve.out" 2> "$tmp/serve.err" &
serve_pid=$!
for _ in $(seq 100); do grep -q listening "$tmp/serve.out" 2>/dev/null && break; sleep 0.1; done
serve_port=$(sed -n 's|.*http://127.0.0.1:\([0-9]*\)/.*|\1|p' "$tmp/serve.out")
[ -n "$serve_port" ] || { cat "$tmp/serve.err"; exit 1; }
for _ in $(seq 50); do curl -sf -o /dev/null "http://127.0.0.1:$nginx_port/tilesets/cave/tileset.json" && break; sleep 0.1; done
# Both must send the same bytes for the same file.
first=$(sed -n 2p "$tmp/paths")
cmp <(curl -sf "http://127.0.0.1:$serve_port$first") <(curl -sf "http://127.0.0.1:$nginx_port$first") \
  || { echo "tessera-serve and nginx differ on $first" >&2; exit 1; }

echo "machine: $cores cores, load $(cut -d' ' -f1-3 /proc/loadavg); $files files ($((bytes / 1024)) KiB, $((bytes / files / 1024)) KiB average)"
echo "wrk: $THREADS threads, $CONNECTIONS connections, keep-alive, ${DURATION} s per server and round"
[ "$PIN" = 1 ] && echo "pinned (PIN=1): servers on CPU 0 (one nginx worker, tessera-serve --threads 1), wrk on CPU 1"
printf "%-6s %-14s %10s %10s %10s %10s %8s %12s\n" round server req_per_s p50_ms p99_ms MiB_per_s errors cpu_us_per_req
declare -A total
ticks() {  # clock ticks of user + system time of the given processes and all their threads
  local t=0 f
  for p in "$@"; do for f in /proc/"$p"/task/*/stat; do
    t=$(( t + $(sed 's/.*) //' "$f" | awk '{print $12 + $13}') ))
  done; done
  echo "$t"
}
run() {  # round name port pid...
  local round=$1 name=$2 port=$3; shift 3
  $client_cpu wrk -t"$THREADS" -c"$CONNECTIONS" -d1s -s "$tmp/cycle.lua" "http://127.0.0.1:$port" -- "$tmp/paths" >/dev/null  # warm-up
  local t0; t0=$(ticks "$@")
  read -r rps p50 p99 mibs errors requests < <($client_cpu wrk -t"$THREADS" -c"$CONNECTIONS" -d"${DURATION}s" -s "$tmp/cycle.lua" \
    "http://127.0.0.1:$port" -- "$tmp/paths" | sed -n 's/^RESULT //p')
  local cpu; cpu=$(awk -v t="$(( $(ticks "$@") - t0 ))" -v hz="$(getconf CLK_TCK)" -v n="$requests" 'BEGIN { printf "%.1f", t / hz * 1e6 / n }')
  printf "%-6s %-14s %10s %10s %10s %10s %8s %12s\n" "$round" "$name" "$rps" "$p50" "$p99" "$mibs" "$errors" "$cpu"
  total[$name]=$(( ${total[$name]:-0} + rps ))
  p99s[$name]="${p99s[$name]:-} $p99"
}
declare -A p99s
for r in $(seq "$ROUNDS"); do
  run "$r" tessera-serve "$serve_port" "$serve_pid"
  run "$r" nginx "$nginx_port" "$nginx_pid" $(pgrep -P "$nginx_pid")
done
worst_p99=$(echo ${p99s[tessera-serve]} | tr ' ' '\n' | sort -g | tail -1)
awk -v t="${total[tessera-serve]}" -v n="${total[nginx]}" -v p="$worst_p99" -v r="$ROUNDS" 'BEGIN {
  printf "tessera-serve %.0f req/s, nginx %.0f req/s (mean of %d rounds): ratio %.2f (target >= 0.90); tessera-serve p99 %.2f ms (worst round; target <= 5 ms)\n", t / r, n / r, r, t / n, p }'
