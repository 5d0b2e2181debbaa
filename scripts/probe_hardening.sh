#!/usr/bin/env bash
# The figures of the hardening work, from the tests' own generated corpus: every refused
# input (exit code, stderr lines, peak memory by GNU time), the kill trials and the
# concurrent-writer trials, TRIALS of each (default 17: 51 kill trials, 34 writer rounds).
#   bash scripts/probe_hardening.sh [TRIALS]
set -euo pipefail
cd "$(dirname "$0")/.."
BUILD=${SPARSE_BUILD_DIR:-build}
LOG=$(mktemp)
SPARSE_PROBE_LOG=$LOG SPARSE_PROBE_TRIALS=${1:-17} "$BUILD/tests/tools/sparse_tool_tests" \
  --gtest_filter='Hardening.*:BadInput*.*:SparseConvert.*:SparseInfo.*:SparseRender.*' --gtest_brief=1
/usr/bin/python3 - "$LOG" <<'PY'
import sys, re, collections
runs, kills, writers = [], [], []
for line in open(sys.argv[1]):
    if line.startswith("rc="):
        head, args, err = (line.rstrip("\n").split(" | ", 2) + ["", ""])[:3]
        f = dict(kv.split("=") for kv in head.split())
        runs.append((int(f["rc"]), int(f["lines"]), f["peak_kb"], args, err))
    elif line.startswith("kill "):
        kills.append(dict(kv.split("=") for kv in line.split()[1:]))
    elif line.startswith("concurrent "):
        writers.append(dict(kv.split("=") for kv in line.split()[1:]))
bad = [r for r in runs if r[0] != 0]
one = [r for r in bad if r[1] == 1]
print("bad-input runs: %d refused (non-zero exit), %d of them with exactly one line on stderr" % (len(bad), len(one)))
for r in bad:
    if r[1] != 1: print("  NOT ONE LINE:", r[3], "->", r[4])
peaks = [(int(r[2]), r[3], r[4]) for r in bad if r[2].isdigit()]
if peaks:
    top = max(peaks)
    print("peak memory of a refused run: max %.0f MiB (%s)" % (top[0] / 1024, top[1][:90]))
groups = collections.OrderedDict([
    ("truncated/noisy .vdb", lambda a: "cut.vdb" in a or "noisy.vdb" in a),
    ("8192^3 active tile", lambda a: "tile.vdb" in a),
    ("NIfTI/MetaImage/NRRD cut or corrupt", lambda a: any(x in a for x in (".nii", ".mh", ".nrrd"))),
    ("raw dims overflow", lambda a: "769546" in a or "65536" in a),
    ("32768x32768 image", lambda a: "32768x32768" in a),
    ("--step 1e-9", lambda a: "1e-9" in a),
    ("meshes and surfaces", lambda a: any(x in a for x in (".stl", ".obj", ".ply", "--surface-"))),
    ("lookup images", lambda a: "bomb" in a or "lut." in a),
    ("DICOM folders", lambda a: "dicom" in a.lower()),
    ("model store", lambda a: "model-store" in a)])
for name, match in groups.items():
    p = [x[0] for x in peaks if match(x[1])]
    if p: print("  %-38s %3d runs, peak %.0f MiB" % (name, len(p), max(p) / 1024))
by = collections.Counter(k["signal"] for k in kills)
names = {"2": "SIGINT", "15": "SIGTERM", "9": "SIGKILL"}
print("kill trials: " + ", ".join("%s %d" % (names.get(s, s), n) for s, n in sorted(by.items())) +
      "; truncated outputs %d, temporaries left %d" % (sum(int(k["truncated"]) for k in kills), sum(int(k["leftovers"]) for k in kills)))
print("concurrent-writer rounds (4 writers each): %d; lost updates %d; writers that succeeded per round: %s" % (
    len(writers), sum(int(w["lost"]) for w in writers), ",".join(w["succeeded"] for w in writers)))
PY
rm -f "$LOG"
