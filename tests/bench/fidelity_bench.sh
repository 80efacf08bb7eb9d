#!/usr/bin/env bash
# Fidelity benchmark (issue "Builder fidelity"): generates a cave as a ContextCapture production
# whose tiles' textures differ in brightness, builds it (colour balance on), and measures the
# tileset against its source with `tessera-build verify`: leaks in mixed-level cuts, declared vs
# measured Hausdorff distance per level, baked colour vs the source, budget overrun; it also
# prints the build report's per-level figures and the seam ΔE before/after the colour balance.
#   tests/bench/fidelity_bench.sh [TRIANGLES]        default: 10000000
# Environment: BUILD_DIR (build), BENCH_DIR (build/bench-work), CC_TILES (4), JITTER (0.08),
# TEXTURE_SIZE (2048), EXTRA (extra tessera-build options), VERIFY (extra verify options).
set -uo pipefail
cd "$(dirname "$0")/../.."
BUILD_DIR=${BUILD_DIR:-build}
BENCH_DIR=${BENCH_DIR:-$BUILD_DIR/bench-work}
BUILD="$BUILD_DIR/builder/tessera-build"
n=${1:-10000000}
tiles=${CC_TILES:-4}
src="$BENCH_DIR/fidelity-$n-cc$tiles"
out="$BENCH_DIR/fidelity-tiles-$n"
mkdir -p "$BENCH_DIR"
echo "machine: $(nproc) cores, $(free -g | awk '/Mem:/{print $2}') GB, load $(cut -d' ' -f1-3 /proc/loadavg)"
if [ ! -f "$src/metadata.xml" ]; then
  "$BUILD" sample --triangles "$n" --texture-size "${TEXTURE_SIZE:-2048}" --context-capture "$tiles" \
    --brightness-jitter "${JITTER:-0.08}" -o "$src" >/dev/null || { echo "generator failed"; exit 1; }
fi
rm -rf "$out"
start=$(date +%s.%N)
# --srs LOCAL: the tileset stays in the source's frame, which verify compares against.
/usr/bin/time -f "%M" -o "$BENCH_DIR/fidelity-time" "$BUILD" "$src" -o "$out" --srs LOCAL -q ${EXTRA:-} \
  > "$BENCH_DIR/fidelity-build.log" 2>&1 || { echo "build failed:"; tail -3 "$BENCH_DIR/fidelity-build.log"; exit 1; }
end=$(date +%s.%N)
echo "build: $(awk "BEGIN{printf \"%.1f\", $end - $start}") s wall, peak $(( $(tail -1 "$BENCH_DIR/fidelity-time" | tr -dc 0-9) / 1024 )) MB, load $(cut -d' ' -f1-3 /proc/loadavg)"
python3 - "$out/build-report.json" <<'EOF'
import json, sys
r = json.load(open(sys.argv[1]))
print(f"input {r['input']['triangles']:,} triangles, {r['tile_count']} tiles, {len(r['levels'])} levels, cpu {r['cpu_s']:.0f} s, output {r['bytes_output'] / 2**20:.1f} MB")
c = r.get('colour_balance')
if c:
    print(f"colour balance: {c['pairs']} seam pairs, mean ΔE {c['seam_delta_e_before']:.2f} -> {c['seam_delta_e_after']:.2f}")
    for s in c['sets']:
        print(f"  input {s['input']}: gain {' '.join(f'{g:.4f}' for g in s['gain'])}, offset {' '.join(f'{o:+.5f}' for o in s['offset'])}")
print("build report per level: depth tiles triangles declared_mm(max) measured_mm(max) declared/measured texel_mm atlas_used bake_misses")
for l in r['levels']:
    f = lambda k, s=1: (f"{l[k] * s:.2f}" if l.get(k) is not None else "-")
    print(f"  {l['depth']:>2} {l['tiles']:>5} {l['triangles']:>10,} {f('geometric_error_max', 1e3):>8} {f('measured_error_max', 1e3):>8}"
          f"  {f('declared_over_measured_min')}-{f('declared_over_measured_max')}  {f('texel_size_min', 1e3)}-{f('texel_size_max', 1e3)}"
          f"  {f('atlas_used')}  {l.get('bake_misses', 0)} ({100 * l.get('bake_miss_fraction', 0):.2f} %)")
EOF
start=$(date +%s.%N)
/usr/bin/time -f "%M" -o "$BENCH_DIR/verify-time" "$BUILD" verify "$out/tileset.json" --source "$src" ${VERIFY:-} \
  || { echo "verify failed"; exit 1; }
end=$(date +%s.%N)
echo "verify: $(awk "BEGIN{printf \"%.1f\", $end - $start}") s wall, peak $(( $(tail -1 "$BENCH_DIR/verify-time" | tr -dc 0-9) / 1024 )) MB, load $(cut -d' ' -f1-3 /proc/loadavg)"
