#!/usr/bin/env bash
# The raycaster's lane kernels (renderers/raycast/lanes) are compiled for AVX2 and AVX-512
# beside baseline code. Each object must define exactly one external symbol, its kernel:
# a weak (inline) OpenVDB, TBB or standard-library function in it could be the copy the
# linker keeps for the whole library, and then baseline code would run AVX instructions.
set -euo pipefail
status=0
for obj in "$@"; do
  # (DW.ref.__gxx_personality_v0, which sanitizer builds add, is the exception-handling
  # personality's address: data, the same in every object.)
  defined=$(nm -C --defined-only --extern-only "$obj" | awk '{ $1 = ""; print substr($0, 2) }' |
            grep -v '^V DW\.ref\.__gxx_personality_v0$' || true)
  count=$(printf '%s\n' "$defined" | grep -c . || true)
  if [ "$count" -ne 1 ] || ! printf '%s\n' "$defined" | grep -q '^T sparse::raycast::lanes::march'; then
    echo "lane_symbols: $obj defines $count external symbols, expected one kernel (T sparse::raycast::lanes::march...):" >&2
    printf '%s\n' "$defined" >&2
    status=1
  fi
done
exit $status
