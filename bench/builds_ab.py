#!/usr/bin/python3
"""A/B of two builds of sparse on the same fused renders: the MNI study (Colin27 T1, AAL,
SPM SPECT template) converted once by the OLD build, then every case rendered by both builds
alternately (the order flips each round), 512x512, 2 threads, 6 frames of a camera orbit at a
fixed distance, explicit control-point transfer functions (so presets placed differently by
either build do not differ). Prints per case the median ms of each build, the median of the
per-round ratios new/old, and the ratio of samples per frame (a changed framing shows there).

  bench/builds_ab.py --old OLD_BUILD [--new build] [--rounds 4] [--modes mf,sf,cf]

OLD_BUILD: e.g. a worktree of an earlier commit built with scripts/build.sh
(git worktree add /tmp/old REV && (cd /tmp/old && bash scripts/build.sh)); ccache makes that
cheap.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
T = "/usr/share/mricron/templates"
SPECT = os.path.join(ROOT, "..", "shared", "data", "mni_pet_spect_fmri", "spm12_OldNorm_SPECT.nii.gz")
T1 = {"points": [{"value": 30, "alpha": 0}, {"value": 60, "alpha": 0.5, "colour": [0.9, 0.7, 0.6]},
                 {"value": 255, "alpha": 0.9}]}
SP = {"points": [{"value": 500, "alpha": 0}, {"value": 1000, "alpha": 0.05, "colour": [1, 0.3, 0]},
                 {"value": 1929, "alpha": 0.3, "colour": [1, 1, 0.5]}]}
INPUTS = {"T1": {"modality": "T1", "transfer_function": T1},
          "AAL": {"modality": "AAL", "transfer_function": {"palette": 0.5}},
          "SPECT": {"modality": "SPECT", "transfer_function": SP}}
CAMERA = {"distance": 420, "elevation": 15}


def run(cmd):
    return subprocess.run(cmd, check=True, capture_output=True, text=True).stdout


def cases(modes):
    out = [("mono T1", {"modality": "T1", "transfer_function": T1, "camera": CAMERA})]
    for mode in modes:
        for names in (["T1", "SPECT"], ["T1", "AAL", "SPECT"]):
            n = len(names)
            w = [round(1.0 / n, 6)] * (n - 1)
            w.append(round(1.0 - sum(w), 6))
            fusion = {"mode": mode, "inputs": [INPUTS[k] for k in names], "weights": {"constant": w}}
            if mode == "pf":
                fusion["transfer_function"] = {"points": [{"value": 0.15, "alpha": 0}, {"value": 0.3, "alpha": 0.5}]}
            out.append((f"{mode} {'+'.join(names)}", {"fusion": fusion, "camera": CAMERA}))
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--old", required=True)
    ap.add_argument("--new", default=os.path.join(ROOT, "build"))
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--modes", default="pf,pgf,mf,sf,cf")
    args = ap.parse_args()
    if not os.path.exists(SPECT):
        sys.exit(f"skipped: {SPECT} not found (../shared/data is needed)")
    chosen = cases(args.modes.split(","))
    builds = {"old": args.old, "new": args.new}
    with tempfile.TemporaryDirectory() as tmp:
        study = f"{tmp}/mni.vdb"
        run([f"{args.old}/tools/sparse_convert", "-q", "-o", study, "-i", f"{T}/ch2.nii.gz", "--name", "T1", "--kind", "MR",
             "-i", f"{T}/aal.nii.gz", "--name", "AAL", "--kind", "label", "-i", SPECT, "--name", "SPECT", "--kind", "SPECT"])
        res = {(name, b): [] for name, _ in chosen for b in builds}
        for r in range(args.rounds):
            for i, (name, scene) in enumerate(chosen):
                path = f"{tmp}/c{i}.json"
                with open(path, "w") as f:
                    json.dump(scene, f)
                for b in (("old", "new") if r % 2 == 0 else ("new", "old")):
                    out = run([f"{builds[b]}/tools/sparse_bench", "raycast", study, "-s", path, "--frames", "6",
                               "--threads", "2", "--json"])
                    res[(name, b)].append(json.loads(out))
            print(f"round {r + 1} done", file=sys.stderr)
    print("| case | old median ms | new median ms | new/old (median of per-round ratios) | samples new/old |")
    print("|---|---|---|---|---|")
    for name, _ in chosen:
        o, n = res[(name, "old")], res[(name, "new")]
        ratio = statistics.median(n[i]["median_ms"] / o[i]["median_ms"] for i in range(args.rounds))
        print(f"| {name} | {statistics.median(x['median_ms'] for x in o):.1f} | "
              f"{statistics.median(x['median_ms'] for x in n):.1f} | {ratio:.3f}x | "
              f"{n[0]['samples_per_frame'] / o[0]['samples_per_frame']:.3f} |")


if __name__ == "__main__":
    main()
