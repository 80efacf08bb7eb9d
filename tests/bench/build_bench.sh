#!/usr/bin/env bash
# Builder benchmark (issue "Builder at scale"): generates caves with the project's generator, builds
# each with tessera-build, and prints triangles/s, peak RSS and output size; on the smallest cave it
# also times meshoptimizer's meshopt_simplify alone (the speed ceiling) and prints Tessera's ratio.
# It also prints the LOD overhead (output ÷ leaf level), whether the build went out of core (buckets)
# and the temporary disk it used; with SPEEDUP=1 it builds the smallest cave again on one core
# (-j 1) and prints the 1 → all-cores speed-up.
#   tests/bench/build_bench.sh [TRIANGLES...]        default: 10000000 30000000 100000000
# Environment: BUILD_DIR (build), BENCH_DIR (build/bench-work), EXTRA (extra tessera-build options),
# SPEEDUP (1: also time -j 1 on the smallest cave), CC_TILES (N: caves written and built as a
# ContextCapture production of N tile files, as large sites come, instead of one OBJ), UNTEXTURED
# (1: each cave built without its texture coordinates and materials — the `vt`, `usemtl` and
# `mtllib` lines and the faces' `/vt` parts removed — for the untextured throughput target).
set -uo pipefail
cd "$(dirname "$0")/../.."
BUILD_DIR=${BUILD_DIR:-build}
BENCH_DIR=${BENCH_DIR:-$BUILD_DIR/bench-work}
BUILD="$BUILD_DIR/builder/tessera-build"
CEILING="$BUILD_DIR/tests/bench/tessera_meshopt_ceiling"
sizes=("$@"); [ ${#sizes[@]} -gt 0 ] || sizes=(10000000 30000000 100000000)
mkdir -p "$BENCH_DIR"
echo "machine: $(nproc) cores, $(free -g | awk '/Mem:/{print $2}') GB, load $(cut -d' ' -f1-3 /proc/loadavg)"
printf "%-12s %10s %12s %14s %12s %12s %9s %8s %8s %10s\n" triangles build_s tri_per_s peak_rss_mb output_mb leaves_mb overhead buckets temp_mb status
first=""
kind=ok; [ "${UNTEXTURED:-0}" = 1 ] && kind=untextured
for n in "${sizes[@]}"; do
  src="$BENCH_DIR/cave-$n"
  input="$src/cave.obj"
  if [ -n "${CC_TILES:-}" ]; then
    src="$BENCH_DIR/cave-$n-cc$CC_TILES"
    input="$src"
    [ -f "$src/metadata.xml" ] || "$BUILD" sample --triangles "$n" --texture-size 4096 --context-capture "$CC_TILES" -o "$src" >/dev/null || { echo "$n: generator failed"; continue; }
  fi
  [ -f "$src/cave.obj" ] || "$BUILD" sample --triangles "$n" --texture-size 4096 -o "$src" >/dev/null || { echo "$n: generator failed"; continue; }
  if [ "${UNTEXTURED:-0}" = 1 ]; then
    input="$BENCH_DIR/cave-$n-untextured.obj"
    [ -f "$input" ] || { grep -v '^vt \|^usemtl\|^mtllib' "$src/cave.obj" | sed -E '/^f /s#/[0-9]+##g' > "$input.tmp" && mv "$input.tmp" "$input"; } ||
      { echo "$n: untextured copy failed"; continue; }
  fi
  [ -n "$first" ] || { first=$n; first_obj="$src/cave.obj"; first_input="$input"; }
  rm -rf "$BENCH_DIR/tiles-$n"
  start=$(date +%s.%N)
  /usr/bin/time -f "%M" -o "$BENCH_DIR/time-$n" "$BUILD" "$input" -o "$BENCH_DIR/tiles-$n" -q ${EXTRA:-} \
    > "$BENCH_DIR/log-$n" 2>&1
  rc=$?
  end=$(date +%s.%N)
  secs=$(awk "BEGIN{print $end - $start}")
  rss_mb=$(( $(tail -1 "$BENCH_DIR/time-$n" | tr -dc 0-9) / 1024 ))
  if [ $rc -eq 0 ]; then
    out_mb=$(du -sm "$BENCH_DIR/tiles-$n" | cut -f1)
    read -r leaves_mb overhead buckets temp_mb < <(python3 -c "
import json
r = json.load(open('$BENCH_DIR/tiles-$n/build-report.json'))
b = [s['buckets']['count'] for s in r['stages'] if 'buckets' in s]
leaves = sum(t['bytes'] for t in r['tiles'] if t['geometric_error'] == 0)  # leaves may sit at several depths
print(round(leaves / 2**20, 1), round(r['bytes_output'] / leaves, 2), b[0] if b else 1, round(r.get('temp_disk_peak_mb', 0)))")
    printf "%-12s %10.1f %12.0f %14s %12s %12s %9s %8s %8s %10s\n" "$n" "$secs" "$(awk "BEGIN{print $n / $secs}")" "$rss_mb" "$out_mb" "$leaves_mb" "$overhead" "$buckets" "$temp_mb" "$kind"
    [ "$n" = "$first" ] && tessera_s=$secs
  else
    printf "%-12s %10.1f %12s %14s %12s %12s %9s %8s %8s %10s\n" "$n" "$secs" - "$rss_mb" - - - - - "failed($rc)"
    tail -2 "$BENCH_DIR/log-$n"
  fi
done
if [ -n "$first" ] && [ -x "$CEILING" ]; then
  ceiling=$("$CEILING" "$first_obj")
  echo "meshopt ceiling on $first triangles: $ceiling"
  if [ -n "${tessera_s:-}" ]; then
    simp=$(echo "$ceiling" | python3 -c "import json,sys;print(json.load(sys.stdin)['meshopt_simplify_s'])")
    echo "tessera-build time / meshopt_simplify time on $first triangles: $(awk "BEGIN{printf \"%.2f\", $tessera_s / $simp}")"
  fi
fi
if [ -n "$first" ] && [ "${SPEEDUP:-0}" = 1 ] && [ -n "${tessera_s:-}" ]; then
  rm -rf "$BENCH_DIR/tiles-$first-j1"
  start=$(date +%s.%N)
  "$BUILD" "$first_input" -o "$BENCH_DIR/tiles-$first-j1" -q -j 1 ${EXTRA:-} > "$BENCH_DIR/log-$first-j1" 2>&1
  end=$(date +%s.%N)
  one=$(awk "BEGIN{print $end - $start}")
  echo "speed-up on $first triangles: 1 core $(printf %.1f "$one") s, $(nproc) cores $(printf %.1f "$tessera_s") s: $(awk "BEGIN{printf \"%.2f\", $one / $tessera_s}")x"
  rm -rf "$BENCH_DIR/tiles-$first-j1"
fi
