#!/usr/bin/env bash
# The main job on the embedded default: generate the demo cave, build its tiles, start
# tessera-serve with its SQLite store in the background and print the viewer URL.
# Environment: DEMO_DIR (default demo), DEMO_TRIANGLES (default 1000000), PORT (default 8080).
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD_DIR=${BUILD_DIR:-build}
DEMO_DIR=${DEMO_DIR:-demo}
DEMO_TRIANGLES=${DEMO_TRIANGLES:-1000000}
PORT=${PORT:-8080}
BUILD="$BUILD_DIR/builder/tessera-build"
SERVE="$BUILD_DIR/server/tessera-serve"

mkdir -p "$DEMO_DIR"
if [ ! -f "$DEMO_DIR/source/cave.obj" ] || [ "$(cat "$DEMO_DIR/source/.triangles" 2>/dev/null)" != "$DEMO_TRIANGLES" ]; then
  "$BUILD" sample --triangles "$DEMO_TRIANGLES" -o "$DEMO_DIR/source"
  echo "$DEMO_TRIANGLES" > "$DEMO_DIR/source/.triangles"
  rm -rf "$DEMO_DIR/tilesets/cave"
fi
if [ ! -f "$DEMO_DIR/tilesets/cave/tileset.json" ] || [ "$BUILD" -nt "$DEMO_DIR/tilesets/cave/tileset.json" ]; then
  "$BUILD" "$DEMO_DIR/source/cave.obj" -o "$DEMO_DIR/tilesets/cave"
fi

if [ -f "$DEMO_DIR/serve.pid" ] && kill -0 "$(cat "$DEMO_DIR/serve.pid")" 2>/dev/null; then
  kill "$(cat "$DEMO_DIR/serve.pid")"; sleep 0.5
fi
# A surveyor token for this demo, so annotations can be drawn (the server keeps only its hash);
# a tokens file from before the roles were renamed (editor) is replaced.
if [ ! -f "$DEMO_DIR/tokens.json" ] || grep -q '"role": "editor"' "$DEMO_DIR/tokens.json"; then
  token=$(head -c 16 /dev/urandom | od -An -tx1 | tr -d ' \n')
  echo "[{\"token\": \"$token\", \"user\": \"demo\", \"role\": \"surveyor\"}]" > "$DEMO_DIR/tokens.json"
  chmod 600 "$DEMO_DIR/tokens.json"
fi
# Zones of the demo cave from the generator's ground truth (cave.json): its walls, floor and dome,
# and a box around each niche it carved. Zones are in the tileset's frame: cave.json's frame minus
# the offset the root transform adds back.
node -e '
const fs = require("fs");
const [cavePath, tilesetPath, out] = process.argv.slice(1);
const cave = JSON.parse(fs.readFileSync(cavePath, "utf8"));
const t = JSON.parse(fs.readFileSync(tilesetPath, "utf8")).root.transform || [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1];
const o = [t[12], t[13], t[14]];
const at = (p) => p.map((v, k) => v - o[k]);
const [lo, hi] = cave.extent;
const box = (name, min, max) => ({ name, box: { min: at(min), max: at(max) } });
const wallTop = 8, slab = 1;
const zones = [
  box("north wall", [lo[0], hi[1] - slab, 0.3], [hi[0], hi[1], wallTop]),
  box("south wall", [lo[0], lo[1], 0.3], [hi[0], lo[1] + slab, wallTop]),
  box("east wall", [hi[0] - slab, lo[1], 0.3], [hi[0], hi[1], wallTop]),
  box("west wall", [lo[0], lo[1], 0.3], [lo[0] + slab, hi[1], wallTop]),
  box("floor", [lo[0], lo[1], lo[2]], [hi[0], hi[1], 0.3]),
  box("dome", [lo[0], lo[1], wallTop], [hi[0], hi[1], hi[2]]),
];
const side = (n) => Math.abs(n[0]) > Math.abs(n[1]) ? (n[0] > 0 ? "west" : "east") : (n[1] > 0 ? "south" : "north");
cave.niches.forEach((n, i) => {
  // The niche from its back wall to 0.3 m in front of its mouth, plus 0.1 m all round.
  const tangent = [-n.normal[1], n.normal[0]];
  const min = [Infinity, Infinity, n.center[2] - n.height / 2 - 0.1], max = [-Infinity, -Infinity, n.center[2] + n.height / 2 + 0.1];
  for (const along of [-n.depth - 0.1, 0.3]) for (const across of [-n.width / 2 - 0.1, n.width / 2 + 0.1])
    for (const k of [0, 1]) {
      const v = n.center[k] + n.normal[k] * along + tangent[k] * across;
      min[k] = Math.min(min[k], v); max[k] = Math.max(max[k], v);
    }
  zones.push(box(`niche ${i + 1} (${side(n.normal)} wall)`, min, max));
});
fs.writeFileSync(out + ".tmp", JSON.stringify({ cave: zones }, null, 1) + "\n");
fs.renameSync(out + ".tmp", out);
' "$DEMO_DIR/source/cave.json" "$DEMO_DIR/tilesets/cave/tileset.json" "$DEMO_DIR/zones.json"
nohup "$SERVE" --tilesets "$DEMO_DIR/tilesets" --db "$DEMO_DIR/tessera.sqlite" --port "$PORT" --web web/dist \
  --tokens "$DEMO_DIR/tokens.json" --zones "$DEMO_DIR/zones.json" --quiet > "$DEMO_DIR/serve.log" 2>&1 &
echo $! > "$DEMO_DIR/serve.pid"
for _ in $(seq 1 50); do
  grep -q "listening on" "$DEMO_DIR/serve.log" 2>/dev/null && break
  kill -0 "$(cat "$DEMO_DIR/serve.pid")" 2>/dev/null || { cat "$DEMO_DIR/serve.log"; exit 1; }
  sleep 0.1
done
url=$(grep -o "http://[^ ]*" "$DEMO_DIR/serve.log" | head -1)
echo
echo "Tessera is running (pid $(cat "$DEMO_DIR/serve.pid"), log $DEMO_DIR/serve.log; stop with: make stop)"
echo "Viewer: ${url}?tileset=/tilesets/cave/tileset.json"
echo "Surveyor token (sign in to draw annotations): $(grep -o '"token": "[0-9a-f]*"' "$DEMO_DIR/tokens.json" | cut -d'"' -f4)"
