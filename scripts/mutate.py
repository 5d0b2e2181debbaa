#!/usr/bin/env python3
"""Mutation check of the test suite: each mutant below is one small semantic change to the
sources. Each is applied alone to a scratch git worktree of HEAD, built and tested with the
whole suite (CTest, stopping at the first failure); a mutant is killed when a test fails,
and survives when the suite passes. The table at the end (and, with --readme, the README's
testing section) names the first tests that failed under each.

Runs by hand, not in CI: a mutant costs a rebuild of what includes the changed file and up
to a whole suite (a header of the shared pipeline rebuilds every renderer). With --full the
suite runs to its end under each mutant and the table names every test that failed.

  scripts/mutate.py                 every mutant
  scripts/mutate.py --only a,b      those mutants (their rows replace the old ones)
  scripts/mutate.py --list          the mutants, without running anything
  scripts/mutate.py --table         the table of the last results, without running anything
  scripts/mutate.py --full          run the whole suite under each mutant (every killer named)
  scripts/mutate.py --tests REGEX   only the CTest tests matching REGEX (a kill is a kill; a
                                    survivor there may still die by the rest of the suite)
  scripts/mutate.py --readme        also write the table into docs/testing.md (between markers)

The worktree and its build stay in $SPARSE_MUTATE_DIR (default /tmp/sparse-mutate) from
run to run, so only what a mutant touches rebuilds (ccache keeps the rest). Results are kept
in results.json there, one row per mutant, each with the commit it ran on.
"""
import argparse
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

# (name, file, text to find (exactly once), replacement, what the mutant breaks)
MUTANTS = [
    # The three survivors of issue 19's first mutation run, and the world gradient's sign.
    ("gradient-forward-jacobian", "libsparse/src/Gradient.cc",
     "mToWorld = openvdb::Mat3s(jacobian.inverse().transpose());", "mToWorld = openvdb::Mat3s(jacobian);",
     "index gradients mapped to world by the Jacobian, not its inverse transpose"),
    ("gradient-negated-component", "libsparse/src/Gradient.cc",
     "0.5f * (v[Y] - v[-Y])", "0.5f * (v[-Y] - v[Y])",
     "one index component of every gradient negated"),
    ("save-in-place", "libsparse/src/OutputFile.cc",
     "#ifdef O_TMPFILE\n    mFd = ::open(mDir.c_str(), O_TMPFILE",
     "mFd = ::open(mPath.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0666);\n"
     "    if (mFd >= 0) return;\n#ifdef O_TMPFILE\n    mFd = ::open(mDir.c_str(), O_TMPFILE",
     "outputs written in place, not through a temporary and a rename"),
    ("label-cell-origin", "renderers/raycast/Bricks.h",
     "return label(b.voxels[((x + (fx >= 0.5f)) * kSide + y + (fy >= 0.5f)) * kSide + z + (fz >= 0.5f)]);",
     "return label(b.voxels[(x * kSide + y) * kSide + z]);",
     "a label sample takes its cell's origin corner, not the nearest voxel"),
    ("slice-label-cell-origin", "renderers/slice/Planes.cc",
     "const float* n = p + (fx >= 0.5f ? dx : 0) + (fy >= 0.5f ? dy : 0) + (fz >= 0.5f ? dz : 0) + size_t(f.channels);",
     "const float* n = p + size_t(f.channels);",
     "slice: a label sample takes its cell's origin corner, not the nearest voxel"),
    # Re-fusion from the ray record: the scalar path and the packed SSE paths.
    ("replay-rules-read-no-values", "renderers/raycast/RayRecord.cc",
     "if (rec.extra && (!constantBeta || joint)) {", "if (rec.extra && joint) {",
     "rules re-fused from the record see no recorded values"),
    ("replay-scalar-red-from-blue", "renderers/raycast/RayRecord.cc",
     "s.shaded[i] = openvdb::Vec3s(RayRecord::fromUnorm(ch[i][0], RayRecord::kColourMax),",
     "s.shaded[i] = openvdb::Vec3s(RayRecord::fromUnorm(ch[i][2], RayRecord::kColourMax),",
     "sf and cf scalar replay decode red from the blue channel"),
    ("replay-packed-ignores-weights", "renderers/raycast/ReplaySimd.cc",
     "table[e] = PackedMaterial(m, beta[i]);", "table[e] = PackedMaterial(m, 1.0f / float(fusedFrame.inputs.size()));",
     "packed pgf and mf re-fusion weigh every input equally"),
    ("replay-packed-shaded-first-weight", "renderers/raycast/ReplaySimd.cc",
     "sum = _mm_add_ps(sum, _mm_mul_ps(_mm_set1_ps(beta[i]), v));",
     "sum = _mm_add_ps(sum, _mm_mul_ps(_mm_set1_ps(beta[live[0]]), v));",
     "packed sf re-fusion gives every input the first input's weight"),
    # One per fusion stage of the shared pipeline.
    ("pf-ignores-weights", "libsparse/include/sparse/pipeline/Fuse.h",
     "for (size_t i = 0; i < n; ++i) p += beta[i] * u[i];", "for (size_t i = 0; i < n; ++i) p += u[i] / float(n);",
     "pf: the fused property is the plain mean"),
    ("pgf-gradient-rule-inverted", "libsparse/src/Fusion.cc",
     "if (!(gm[i] >= c.gradientAbove && gm[i] <= c.gradientBelow)) return false;",
     "if (gm[i] >= c.gradientAbove && gm[i] <= c.gradientBelow) return false;",
     "pgf: rules on gradient magnitudes select the opposite samples"),
    ("mf-opacity-max", "libsparse/include/sparse/pipeline/Fuse.h",
     "out.alpha += w * m.alpha;", "out.alpha = std::max(out.alpha, w * m.alpha);",
     "mf: the fused opacity is the largest weighted one, not the sum"),
    ("sf-opacity-weighted-colour", "libsparse/include/sparse/pipeline/Fuse.h",
     "c += s.beta[i] * s.shaded[i];", "c += s.beta[i] * s.alphas[i] * s.shaded[i];",
     "sf: shaded colours weighted by opacity too (cf's rule)"),
    ("cf-left-premultiplied", "libsparse/include/sparse/pipeline/Fuse.h",
     "c = premult / a;", "c = premult;",
     "cf: the mixed colour is not divided by the mixed opacity"),
    # The shared pipeline's opacity correction and shading (equation (3)).
    ("opacity-uncorrected", "libsparse/include/sparse/pipeline/Shading.h",
     "return 1.0f - std::pow(1.0f - alpha, stepOverReference);", "return std::min(1.0f, alpha * stepOverReference);",
     "opacity corrected for the step linearly, not by 1 - (1 - a)^s"),
    ("phong-reflection-halved", "libsparse/include/sparse/pipeline/Shading.h",
     "reflected[k] = twoNdl * n[k] - toLight[k];", "reflected[k] = ndl * n[k] - toLight[k];",
     "the specular term reflects the light about a wrong vector"),
    # One per renderer's compositing.
    ("raycast-opacity-clamped", "renderers/raycast/Frame.h",
     "return acc.add(c, a, float(t), frame.settings.earlyTermination",
     "return acc.add(c, std::min(a, 0.05f), float(t), frame.settings.earlyTermination",
     "raycast: a sample's step opacity saturates at 0.05"),
    ("splat-no-perspective-stretch", "renderers/splat/Sheets.cc",
     "mStretchOpacity.at(mStretch[p])", "nullptr",
     "splat: perspective rays keep the step opacity of the central ray"),
    ("shearwarp-warp-half-pixel", "renderers/shearwarp/Slices.cc",
     "const double py = y + 0.5;", "const double py = y;",
     "shear-warp: the warp reads the intermediate image half a pixel off"),
    ("slice-over-operator", "libsparse/include/sparse/pipeline/Composite.h",
     "rgb = a * c + (1.0f - a) * rgb;", "rgb = a * c + rgb;",
     "slice: back to front, the colour behind is not dimmed"),
    ("slice-shadow-half", "renderers/slice/Planes.cc",
     "T *= 1.0f - pipeline::fuseOpacity<M>(sc.s, n, f.stage);",
     "T *= 1.0f - 0.5f * pipeline::fuseOpacity<M>(sc.s, n, f.stage);",
     "slice: the light buffer loses half the opacity it should"),
    # Geometry, readers, cameras, joint functions.
    ("registration-ras-y-kept", "libsparse/src/Registration.cc",
     "f(1, 1) = -1.0;", "f(1, 1) = 1.0;",
     "RAS registrations flip x only"),
    ("raw-endianness-ignored", "libsparse/src/RawReader.cc",
     "const bool swap = (layout.endian == Endian::Little) != hostIsLittleEndian();", "const bool swap = false;",
     "raw big-endian scans read as little-endian"),
    ("camera-full-angle", "libsparse/src/Camera.cc",
     "std::tan(0.5 * fovDeg * kDegToRad)", "std::tan(fovDeg * kDegToRad)",
     "the field of view taken as the half angle"),
    ("joint-lookup-texel-corners", "libsparse/src/JointFunction.cc",
     "fx * float(width) - 0.5f", "fx * float(width)",
     "joint lookup images interpolated between texel corners, not centres"),
    # Issue 34's planted bugs that survived the suite of 08eb339.
    ("joint-lookup-nearest-row", "libsparse/src/JointFunction.cc",
     "return top + (bottom - top) * ty;", "return ty < 0.5f ? top : bottom;",
     "joint lookup images take the nearest row instead of interpolating between rows"),
    ("store-evicted-bytes-still-count", "libsparse/src/ModelStore.cc",
     "kept -= e.bytes;", "(void)0;",
     "an evicted store entry's bytes still count toward the budget"),
    ("fingerprint-ignores-background", "libsparse/src/ModelStore.cc",
     "add(&background, sizeof(background));", "(void)background;",
     "the grid fingerprint ignores the background value"),
    ("raycast-cells-key-without-threshold", "renderers/raycast/Volume.cc",
     ".add(std::uint32_t(0x54485245)).add(threshold);", ".add(std::uint32_t(0x54485245));",
     "stored visible-cell masks keyed without the visibility threshold (a new function reuses stale cells)"),
    ("bids-tr-from-tr", "libsparse/src/ScanFrames.cc",
     "for (int i = 0; i < count; ++i) frames[size_t(i)].time = i * tr;",
     "for (int i = 0; i < count; ++i) frames[size_t(i)].time = (i + 1) * tr;",
     "BIDS RepetitionTime frame times start at TR instead of 0"),
    ("nrrd-time-axis-from-step", "libsparse/src/ScanFrames.cc",
     "            f.time = start + f.index * step;",
     "            f.time = start + (f.index + 1) * step;",
     "a NRRD time axis's frame times start one step after its axis min"),
    ("ct-air-tolerance-50", "libsparse/src/DenseToGrid.cc",
     "const double tol = std::min(200.0, 0.05 * (hi - lo));", "const double tol = std::min(200.0, 0.5 * (hi - lo));",
     "the CT air tolerance at 50 % of the range instead of 5 % (lung just above it made inactive)"),
    ("clip-brick-corners-short", "libsparse/src/pipeline/Channels.cc",
     "o.asVec3d() + openvdb::Vec3d(8.0 * ((c >> 2) & 1), 8.0 * ((c >> 1) & 1), 8.0 * (c & 1))",
     "o.asVec3d() + openvdb::Vec3d(7.0 * ((c >> 2) & 1), 7.0 * ((c >> 1) & 1), 7.0 * (c & 1))",
     "bricks culled against cutaways by corners one voxel short: the band beside an axis-aligned clip plane is lost"),
    ("fit-ignores-a-corner", "libsparse/src/Framing.cc",
     "for (int i = 0; i < 8; ++i) {", "for (int i = 0; i < 7; ++i) {",
     "the camera fit ignores one corner of the box"),
    ("output-lock-not-taken", "libsparse/src/OutputFile.cc",
     "if (::flock(fd, LOCK_EX | LOCK_NB) != 0) {", "if (false && ::flock(fd, LOCK_EX | LOCK_NB) != 0) {",
     "writers never take the output's lock: two may write one output at once"),
    ("no-clobber-renames", "libsparse/src/OutputFile.cc",
     "if (::linkat(AT_FDCWD, proc.c_str(), AT_FDCWD, path().c_str(), AT_SYMLINK_FOLLOW) != 0) {",
     "if (::linkat(AT_FDCWD, proc.c_str(), AT_FDCWD, (path() + \".m\").c_str(), AT_SYMLINK_FOLLOW) != 0\n"
     "                || ::rename((path() + \".m\").c_str(), path().c_str()) != 0) {",
     "without --force, an output that appeared meanwhile is renamed over, not kept"),
    ("aov-share-by-weight", "libsparse/include/sparse/pipeline/Composite.h",
     "const float alpha = a * (M == FusionMode::Property ? s.beta[i] : sum > 0.0f ? ba / sum : s.beta[i]);",
     "const float alpha = a * s.beta[i];",
     "AOV layers split pgf, mf and sf samples by weight, not by weighted opacity"),
    ("crop-far-faces-flipped", "libsparse/include/sparse/pipeline/Clip.h",
     "addPlane(hi, -n);", "addPlane(hi, n);",
     "a crop box keeps what lies past its far faces, not inside them"),
]

MARK_BEGIN = "<!-- mutate.py table: begin -->"
MARK_END = "<!-- mutate.py table: end -->"


def run(cmd, cwd, env, log):
    """Run @a cmd, its output to @a log; (return code, seconds)."""
    start = time.time()
    with open(log, "w") as out:
        rc = subprocess.call(cmd, cwd=cwd, env=env, stdout=out, stderr=subprocess.STDOUT)
    return rc, time.time() - start


def prepare(work, shared):
    """A worktree of HEAD at @a work (made once, then reset to HEAD): (HEAD, the build's environment)."""
    head = subprocess.check_output(["git", "rev-parse", "HEAD"], cwd=ROOT, text=True).strip()
    if not (work / ".git").exists():
        work.parent.mkdir(parents=True, exist_ok=True)
        subprocess.check_call(["git", "worktree", "add", "--detach", str(work), head], cwd=ROOT)
    else:
        subprocess.check_call(["git", "checkout", "-q", "--detach", head], cwd=work)
        subprocess.check_call(["git", "reset", "-q", "--hard"], cwd=work)
    env = dict(os.environ, SPARSE_BUILD_DIR="build",
               SPARSE_CMAKE_ARGS=f"-DSPARSE_SHARED_DATA_DIR={shared}")
    return head, env


def build(work, env, log):
    return run(["bash", "scripts/build.sh"], work, env, log)


def test(work, jobs, log, full=False, regex=None):
    """The whole suite (or the tests matching @a regex), stopping at the first failure unless
    @a full: (passed, failures, seconds)."""
    rc, secs = run(["ctest", "-j", str(jobs), "--timeout", "600", "--output-on-failure"] + ([] if full else ["--stop-on-failure"])
                   + (["-R", regex] if regex else []), work / "build", None, log)
    failed = []
    text = Path(log).read_text(errors="replace")
    if "The following tests FAILED:" in text:
        tail = text.split("The following tests FAILED:", 1)[1]
        failed = re.findall(r"^\s*\d+ - (.+) \(([\w ]+)\)\s*$", tail, re.M)
    if rc < 0:
        raise KeyboardInterrupt  # CTest was stopped by a signal: no verdict
    names = [n.split("  #")[0].strip() for n, _ in failed]  # a parameterised test's "  # GetParam() = ..." dropped
    return rc == 0, [n if why == "Failed" else f"{n} ({why})" for n, (_, why) in zip(names, failed)], secs


def table(results):
    rows = ["| mutant | file | breaks | result | failing tests | commit |", "|---|---|---|---|---|---|"]
    for name, path, _, _, what in MUTANTS:
        r = results.get(name)
        if not r:
            rows.append(f"| `{name}` | `{path}` | {what} | not run | | |")
            continue
        killers = ", ".join(f"`{t.split('  #')[0]}`" for t in r["failed"][:3])
        if len(r["failed"]) > 3:
            killers += f" and {len(r['failed']) - 3} more"
        if r.get("full"):
            killers += " (whole suite run)"
        elif r.get("tests") and r["result"] != "killed":
            killers += f" (only tests matching `{r['tests']}` run)"
        rows.append(f"| `{name}` | `{path}` | {what} | **{r['result']}** | {killers} | {r['commit'][:7]} |")
    killed = sum(1 for n, *_ in MUTANTS if results.get(n, {}).get("result") == "killed")
    rows.append("")
    rows.append(f"{killed} of {len(MUTANTS)} mutants killed.")
    return "\n".join(rows)


def write_readme(text):
    readme = ROOT / "docs" / "testing.md"
    body = readme.read_text()
    if MARK_BEGIN not in body or MARK_END not in body:
        sys.exit(f"mutate.py: docs/testing.md has no {MARK_BEGIN} ... {MARK_END} markers to write the table between")
    head, rest = body.split(MARK_BEGIN, 1)
    _, tail = rest.split(MARK_END, 1)
    tmp = readme.with_name(".README.md.tmp")
    tmp.write_text(head + MARK_BEGIN + "\n" + text + "\n" + MARK_END + tail)
    os.replace(tmp, readme)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", help="comma-separated mutant names")
    ap.add_argument("--list", action="store_true", help="list the mutants and exit")
    ap.add_argument("--table", action="store_true", help="print the last results' table and exit")
    ap.add_argument("--readme", action="store_true", help="also write the table into docs/testing.md")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 2, help="CTest jobs")
    ap.add_argument("--full", action="store_true", help="run the whole suite under each mutant, naming every test it fails")
    ap.add_argument("--skip-baseline", action="store_true", help="do not check that the unmutated suite passes")
    ap.add_argument("--tests", help="run only the CTest tests matching this regular expression")
    args = ap.parse_args()
    # SIGTERM (and SIGINT, which a background job ignores) stop the run and restore the file.
    def stop(*_):
        raise KeyboardInterrupt
    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)

    names = [m[0] for m in MUTANTS]
    if len(set(names)) != len(names):
        sys.exit("mutate.py: two mutants share a name")
    if args.list:
        for name, path, _, _, what in MUTANTS:
            print(f"{name:36} {path:48} {what}")
        return 0
    work = Path(os.environ.get("SPARSE_MUTATE_DIR", "/tmp/sparse-mutate")).resolve()
    results_path = work.parent / (work.name + "-results.json")
    results = json.loads(results_path.read_text()) if results_path.exists() else {}
    if args.table:
        print(table(results))
        if args.readme:
            write_readme(table(results))
        return 0
    chosen = [m for m in MUTANTS if not args.only or m[0] in args.only.split(",")]
    unknown = set(args.only.split(",")) - set(names) if args.only else set()
    if unknown:
        sys.exit(f"mutate.py: unknown mutants {sorted(unknown)}; --list names them")

    shared = (ROOT.parent / "shared" / "data").resolve()
    head, env = prepare(work, shared)
    logs = work / "mutate-logs"
    logs.mkdir(exist_ok=True)
    # Every mutant must apply to HEAD exactly once: a stale one is an error, not a pass.
    for name, path, find, _, _ in chosen:
        count = (work / path).read_text().count(find)
        if count != 1:
            sys.exit(f"mutate.py: mutant {name}: expected its text once in {path}, found it {count} times")
    rc, secs = build(work, env, logs / "baseline-build.log")
    if rc != 0:
        sys.exit(f"mutate.py: the unmutated tree does not build; see {logs / 'baseline-build.log'}")
    print(f"baseline build: {secs:.0f} s", flush=True)
    if not args.skip_baseline:
        ok, failed, secs = test(work, args.jobs, logs / "baseline-test.log", regex=args.tests)
        if not ok:
            sys.exit(f"mutate.py: the unmutated suite fails ({', '.join(failed)}); see {logs / 'baseline-test.log'}")
        print(f"baseline suite passes: {secs:.0f} s", flush=True)

    for name, path, find, replace, what in chosen:
        target = work / path
        original = target.read_text()
        target.write_text(original.replace(find, replace, 1))
        try:
            rc, build_s = build(work, env, logs / f"{name}-build.log")
            if rc != 0:
                row = {"result": "does not build", "failed": [], "build_s": build_s, "test_s": 0.0}
            else:
                ok, failed, test_s = test(work, args.jobs, logs / f"{name}-test.log", args.full, args.tests)
                # A failing suite that names no failed test (CTest itself failed) is no kill.
                result = "survived" if ok else "killed" if failed else "unclear (see its test log)"
                row = {"result": result, "failed": failed, "build_s": build_s, "test_s": test_s, "full": args.full,
                       "tests": args.tests}
        except KeyboardInterrupt:  # the file is restored below
            sys.exit(f"mutate.py: interrupted at mutant {name}; its row is not recorded")
        finally:
            target.write_text(original)
        row["commit"] = head
        results[name] = row
        tmp = results_path.with_name(results_path.name + ".tmp")
        tmp.write_text(json.dumps(results, indent=1))
        os.replace(tmp, results_path)
        print(f"{name:36} {row['result']:9} build {row['build_s']:4.0f} s, tests {row['test_s']:4.0f} s  "
              f"{', '.join(row['failed'][:3])}", flush=True)
    # Leave the worktree built as HEAD, for the next run.
    build(work, env, logs / "restore-build.log")
    text = table(results)
    print()
    print(text)
    if args.readme:
        write_readme(text)
    survivors = [n for n, *_ in MUTANTS if results.get(n, {}).get("result") != "killed"]
    return 1 if survivors else 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt:
        sys.exit("mutate.py: interrupted")
