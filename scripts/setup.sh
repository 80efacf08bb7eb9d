#!/usr/bin/env bash
# Sets up everything Tessera needs on Debian 12 and builds it. Idempotent: what is present is skipped.
#   scripts/setup.sh            install missing Debian and npm packages, build C++ and the web viewer
# Environment: BUILD_DIR (default build), JOBS (default: all cores).
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD_DIR=${BUILD_DIR:-build}
JOBS=${JOBS:-$(nproc)}

DEBIAN_PACKAGES=(
  build-essential cmake ninja-build pkg-config git
  libeigen3-dev libcgal-dev libgmp-dev libmpfr-dev libopenmesh-dev libdraco-dev
  libtinygltf-dev libstb-dev libembree-dev libopenimageio-dev openimageio-tools
  libboost-dev libboost-program-options-dev libproj-dev proj-data
  libsqlite3-dev nlohmann-json3-dev libgtest-dev libtbb-dev zlib1g-dev
  libpq-dev postgresql
  openmpi-bin libopenmpi-dev
  libopenscenegraph-dev
  chromium
  clang-14 libclang-rt-14-dev libfuzzer-14-dev  # the sanitizer and fuzz build (tests/fuzz/README.md)
)
command -v node >/dev/null 2>&1 || DEBIAN_PACKAGES+=(nodejs npm)

missing=()
for p in "${DEBIAN_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  echo "setup: installing Debian packages: ${missing[*]}"
  SUDO=""; [ "$(id -u)" -eq 0 ] || SUDO=sudo
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
fi

# npm packages from the lock files (no downloads beyond the registry; playwright-core uses
# Debian's Chromium, it never fetches a browser).
for dir in web tests; do
  if [ ! -d "$dir/node_modules" ] || [ "$dir/package-lock.json" -nt "$dir/node_modules/.package-lock.json" ]; then
    echo "setup: npm ci in $dir/"
    (cd "$dir" && npm ci --no-audit --no-fund --loglevel=error)
  fi
done

echo "setup: building C++ ($BUILD_DIR, $JOBS jobs)"
[ -f "$BUILD_DIR/build.ninja" ] || cmake -S . -B "$BUILD_DIR" -G Ninja -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build "$BUILD_DIR" -j "$JOBS"

echo "setup: building the web viewer (web/dist)"
(cd web && npm run build --silent >/dev/null)
echo "setup: done"
