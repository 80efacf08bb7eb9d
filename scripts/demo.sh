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
nohup "$SERVE" --tilesets "$DEMO_DIR/tilesets" --db "$DEMO_DIR/tessera.sqlite" --port "$PORT" --web web/dist \
  --tokens "$DEMO_DIR/tokens.json" --quiet > "$DEMO_DIR/serve.log" 2>&1 &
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
