#!/usr/bin/env bash
# Install what is missing, build, and run the whole test suite (CTest).
# Tests that need ../shared/data say "skipped: ..." when it is absent.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
bash scripts/build.sh
BUILD_DIR=${SPARSE_BUILD_DIR:-build}
cd "$BUILD_DIR"
ctest -j "$(nproc)" --output-on-failure --timeout 900 "$@"
