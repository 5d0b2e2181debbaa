#!/usr/bin/env bash
# Configure (once) and build sparse into build/ (or $SPARSE_BUILD_DIR) with ccache.
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD_DIR=${SPARSE_BUILD_DIR:-build}
# ccache hits whatever folder the clone is in.
export CCACHE_BASEDIR="${CCACHE_BASEDIR:-$PWD}"
if [ ! -f "$BUILD_DIR/build.ninja" ]; then
  cmake -S . -B "$BUILD_DIR" -G Ninja -DCMAKE_BUILD_TYPE=${SPARSE_BUILD_TYPE:-Release} ${SPARSE_CMAKE_ARGS:-} >/dev/null
fi
cmake --build "$BUILD_DIR" -j "$(nproc)"
