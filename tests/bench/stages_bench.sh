#!/usr/bin/env bash
# Build-stage benchmark (issue "Beyond one machine"): one generated cave built out of core (buckets)
# in one process on 1 and on all cores (--jobs: parallel subtrees), and under `mpirun -np 2` with
# one thread per rank; prints wall and CPU seconds, peak RSS, the speed-ups, the load average, and
# whether the MPI tileset equals the single-process one (tileset.json and every tile, byte for byte).
#   tests/bench/stages_bench.sh [TRIANGLES]      default 10000000
# Environment: BUILD_DIR (build), BENCH_DIR (build/bench-work), LIMIT (--memory-limit, default 1G,
# so that the cave is bucketed), EXTRA (extra tessera-build options).
set -uo pipefail
cd "$(dirname "$0")/../.."
BUILD_DIR=${BUILD_DIR:-build}
BENCH_DIR=${BENCH_DIR:-$BUILD_DIR/bench-work}
BUILD="$(realpath "$BUILD_DIR/builder/tessera-build")"
n=${1:-10000000}
LIMIT=${LIMIT:-1G}
src="$BENCH_DIR/cave-$n"
mkdir -p "$BENCH_DIR"
[ -f "$src/cave.obj" ] || "$BUILD" sample --triangles "$n" -o "$src" >/dev/null || { echo "generator failed"; exit 1; }
echo "machine: $(nproc) cores, $(free -g | awk '/Mem:/{print $2}') GB; cave $n triangles; --memory-limit $LIMIT"
printf "%-22s %9s %9s %11s %8s %8s  %s\n" run wall_s cpu_s peak_rss_mb tiles buckets load
figure() {  # name dir wall
  python3 - "$@" <<'PY'
import json, sys, os
name, out, wall = sys.argv[1], sys.argv[2], float(sys.argv[3])
r = json.load(open(os.path.join(out, "build-report.json")))
b = next((s["buckets"]["count"] for s in r["stages"] if "buckets" in s), 0)
print(f"{name:<22} {wall:9.1f} {r['cpu_s']:9.1f} {r['peak_rss_mb']:11.0f} {r['tile_count']:8d} {b:8d}  {open('/proc/loadavg').read().split()[0]}")
PY
}
declare -A wall
run() {  # name out command...
  local name=$1 out=$2; shift 2
  rm -rf "$out"
  local t0=$(date +%s.%N)
  "$@" >/dev/null 2>"$BENCH_DIR/stages-$name.log" || { echo "$name failed: $(tail -3 "$BENCH_DIR/stages-$name.log")"; return 1; }
  wall[$name]=$(echo "$(date +%s.%N) - $t0" | bc)
  figure "$name" "$out" "${wall[$name]}"
}
common=(--memory-limit "$LIMIT" --temp-dir "$BENCH_DIR/temp" -q ${EXTRA:-})
run single-j1 "$BENCH_DIR/stages-j1" "$BUILD" "$src/cave.obj" -o "$BENCH_DIR/stages-j1" -j 1 "${common[@]}"
run single-j2 "$BENCH_DIR/stages-j2" "$BUILD" "$src/cave.obj" -o "$BENCH_DIR/stages-j2" -j 2 "${common[@]}"
if command -v mpirun >/dev/null; then
  run mpirun-np2-j1 "$BENCH_DIR/stages-mpi" mpirun --allow-run-as-root --oversubscribe -np 2 --mca btl self,tcp \
    --mca btl_tcp_if_include lo --mca oob_tcp_if_include lo "$BUILD" --mpi "$src/cave.obj" -o "$BENCH_DIR/stages-mpi" -j 1 "${common[@]}"
fi
ratio() { [ -n "${wall[$1]:-}" ] && [ -n "${wall[$2]:-}" ] && printf "%s: %.2fx\n" "$3" "$(echo "${wall[$1]} / ${wall[$2]}" | bc -l)"; }
ratio single-j1 single-j2 "speed-up 1 -> 2 cores, one process (parallel subtrees)"
ratio single-j1 mpirun-np2-j1 "speed-up mpirun -np 2 (1 thread each) over one process on 1 core"
ratio single-j2 mpirun-np2-j1 "mpirun -np 2 over one process on 2 cores"
if [ -d "$BENCH_DIR/stages-mpi" ]; then
  if diff -rq -x build-report.json "$BENCH_DIR/stages-j2" "$BENCH_DIR/stages-mpi" >/dev/null; then echo "MPI tileset equals the single-process one: yes"
  else echo "MPI tileset equals the single-process one: NO ($(diff -rq -x build-report.json "$BENCH_DIR/stages-j2" "$BENCH_DIR/stages-mpi" | wc -l) files differ)"; fi
fi
