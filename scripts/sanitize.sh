#!/usr/bin/env bash
# The test suite under sanitizers, at -O1 (a quarter of -O3's compile time):
#   asan: every test under AddressSanitizer + UndefinedBehaviorSanitizer (LeakSanitizer on),
#         in build-asan/;
#   tsan: the threaded-equals-serial tests under ThreadSanitizer, in build-tsan/. Not a CI
#         stage: Debian's TBB is not instrumented, so TSan cannot see the joins of its
#         parallel_for and reports every result read after one as a race (OpenVDB's
#         copyFromDense first), and it runs 20-100x slower (Models' threaded test passes
#         900 s). scripts/tsan.supp holds what is suppressed.
#   bash scripts/sanitize.sh [asan|tsan|all]     (default asan)
set -euo pipefail
cd "$(dirname "$0")/.."
export CCACHE_BASEDIR="$PWD"
WHICH=${1:-asan}
# Build type "Sanitize" has no flags of its own: they come from CXXFLAGS. NDEBUG as in
# release: OpenVDB's own debug asserts (Ray::setTimes wants t0 > 0) are not sparse's contract.
export CFLAGS="-O1 -g1 -DNDEBUG" CXXFLAGS="-O1 -g1 -DNDEBUG"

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
    ctest -j "$(nproc)" --output-on-failure --timeout 1800 -R "ThreadedEqualsSerial|Registry")
fi
