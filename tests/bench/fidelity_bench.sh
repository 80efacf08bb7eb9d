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
# The issue's figures in one place, from verify-report.json.
python3 - "$out/verify-report.json" <<'PY'
import json, sys
v = json.load(open(sys.argv[1]))
k = v['leaks']
print(f"summary: leaks {k['leaks']} of {k['rays']:,} rays ({1e4 * k['leak_fraction']:.3f} per 10^4) over {k['mixed_cuts']} mixed-level cuts; "
      f"leaves within {v['leaf_max_distance'] * 1e3:.3f} mm (step {v['position_step'] * 1e3:.2f} mm); frame {v.get('frame', '?')}; "
      f"ΔE against the {'colour-balanced' if v.get('colour_balanced_source') else 'raw'} source")
for l in v['levels']:
    f = lambda key, fmt: (format(l[key], fmt) if l.get(key) is not None else "-")
    print(f"  depth {l['depth']}: declared/measured {f('declared_over_measured_min', '.2f')}-{f('declared_over_measured_max', '.2f')}, "
          f"mean ΔE {f('delta_e_mean', '.2f')} (worst tile {f('delta_e_max', '.2f')}), budget overrun {100 * l.get('budget_overrun', 0):.1f} %"
          f" ({l['tiles_over_budget']} tiles over 1.1x)")
PY
