#!/usr/bin/env bash
# Installs every Debian 12 package sparse needs to build, test and run its main job.
# Idempotent: does nothing (and needs no network) when all packages are already present.
set -euo pipefail

# --bench also installs the peers of the benchmarks in bench/: VTK 9 (python3-vtk9, which
# needs an X server: xvfb), vdb_render (libopenvdb-tools), VolPack (libvolpack1-dev), perf, and
# numpy and OpenImageIO for Python (the image comparisons).
BENCH=0
[ "${1:-}" = "--bench" ] && BENCH=1

PACKAGES=(
  build-essential cmake ninja-build pkg-config ccache git
  libopenvdb-dev libtbb-dev libblosc-dev libimath-dev libopenexr-dev zlib1g-dev libbz2-dev libboost-iostreams-dev
  libpng-dev libjpeg-dev libopenimageio-dev libglm-dev
  libinsighttoolkit5-dev
  libcli11-dev nlohmann-json3-dev libassimp-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  clang libclang-rt-14-dev
  mricron-data
)
if [ "$BENCH" = 1 ]; then
  PACKAGES+=(python3-vtk9 xvfb xauth libopenvdb-tools linux-perf libvolpack1-dev python3-numpy python3-openimageio)
fi

missing=()
for p in "${PACKAGES[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -eq 0 ]; then
  exit 0
fi

if [ "$(id -u)" -ne 0 ]; then
  echo "setup: missing packages: ${missing[*]}; run this script as root (or install them with apt-get)" >&2
  exit 1
fi

echo "setup: installing ${#missing[@]} Debian packages: ${missing[*]}" >&2
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq
apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
echo "setup: done" >&2
