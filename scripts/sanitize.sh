#!/usr/bin/env bash
# The test suite under sanitizers, at -O1 (a quarter of -O3's compile time):
#   asan: every test under AddressSanitizer + UndefinedBehaviorSanitizer (LeakSanitizer on),
#         in build-asan/;
#   tsan: the tests that run threads (renderers, sessions, models, concurrent tools) under
#         ThreadSanitizer, in build-tsan/.
#   bash scripts/sanitize.sh [asan|tsan|all]     (default all)
set -euo pipefail
cd "$(dirname "$0")/.."
export CCACHE_BASEDIR="$PWD"
WHICH=${1:-all}
# Build type "Sanitize" has no flags of its own: -O1 -g1 come from CXXFLAGS (assertions on).
export CFLAGS="-O1 -g1" CXXFLAGS="-O1 -g1"

if [ "$WHICH" = asan ] || [ "$WHICH" = all ]; then
  echo "sanitize: ASan + UBSan, the whole suite" >&2
  SPARSE_BUILD_DIR=build-asan SPARSE_BUILD_TYPE=Sanitize SPARSE_CMAKE_ARGS="-DSPARSE_SANITIZE=ON" bash scripts/build.sh
  (cd build-asan && UBSAN_OPTIONS=print_stacktrace=1 ctest -j "$(nproc)" --output-on-failure --timeout 1800)
fi

if [ "$WHICH" = tsan ] || [ "$WHICH" = all ]; then
  echo "sanitize: TSan, the threaded tests" >&2
  SPARSE_BUILD_DIR=build-tsan SPARSE_BUILD_TYPE=Sanitize SPARSE_CMAKE_ARGS="-DSPARSE_SANITIZERS=thread" bash scripts/build.sh
  # TBB itself is not instrumented: its own internals are suppressed, sparse's code is not.
  (cd build-tsan && TSAN_OPTIONS="suppressions=$PWD/../scripts/tsan.supp halt_on_error=1 second_deadlock_stack=1" \
    ctest -j "$(nproc)" --output-on-failure --timeout 1800 -L "render|tools" -E "install")
fi
