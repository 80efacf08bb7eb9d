#!/usr/bin/env bash
# Annotation store benchmark (issue 3, Targets): 1 M annotations on the demo cave, then bbox query
# latency (p50/p99) and durable creates/s with 16 concurrent clients, through tessera-serve over
# loopback HTTP. See tessera_annotation_bench (annotation_bench.cpp) for what is measured.
#   tests/bench/annotation_bench.sh [--annotations N] [--queries Q] [--clients C] [--seconds S]
# Environment: BUILD_DIR (build), BENCH_DIR (build/bench-work). The 1 M store is generated once
# (a few minutes) and kept in BENCH_DIR; each run works on a copy.
set -euo pipefail
cd "$(dirname "$0")/../.."
BUILD_DIR=${BUILD_DIR:-build}
BENCH_DIR=${BENCH_DIR:-$BUILD_DIR/bench-work}
. tests/bench/bench_cave.sh
bench_cave
echo "machine: $(nproc) cores, load $(cut -d' ' -f1-3 /proc/loadavg)"
"$BUILD_DIR/tests/bench/tessera_annotation_bench" \
  --tilesets "$BENCH_DIR/tilesets" --tileset cave --work "$BENCH_DIR/annotations" "$@"
