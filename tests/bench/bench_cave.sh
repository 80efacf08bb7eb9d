# Sourced by the serving benchmarks: makes sure $BENCH_DIR/tilesets/cave holds the demo cave
# (generated and built with the project's tools, DEMO_TRIANGLES triangles, default 1,000,000).
bench_cave() {
  local build="$BUILD_DIR/builder/tessera-build" n=${DEMO_TRIANGLES:-1000000}
  [ -x "$build" ] || { echo "build first: $build is missing" >&2; return 1; }
  if [ ! -f "$BENCH_DIR/tilesets/cave/tileset.json" ]; then
    mkdir -p "$BENCH_DIR/tilesets"
    [ -f "$BENCH_DIR/cave-source/cave.obj" ] || "$build" sample --triangles "$n" -o "$BENCH_DIR/cave-source" >/dev/null || return 1
    "$build" "$BENCH_DIR/cave-source/cave.obj" -o "$BENCH_DIR/tilesets/cave" -q || return 1
  fi
}
