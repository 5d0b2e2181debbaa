#!/usr/bin/python3
"""Fusion benchmark: every fusion mode with 2 (T1 + SPECT) and 3 (T1 + AAL + SPECT)
modalities on the MNI study, beside the monomodal T1 render with the same T1 transfer
function, in the same run: 512x512, step 0.5 of the finest voxel, 2 threads, a camera orbit,
load excluded. Also MF of T1 + AAL beside VTK's vtkMultiVolume on the same pair
(vtk_multivolume.py: GPU mapper on Mesa llvmpipe under Xvfb, the only multi-volume path VTK
has; needs python3-vtk9 and xvfb, from scripts/setup.sh --bench).

  bench/fusion_modes.py [--rounds 3] [--frames 6] [--build build] [--joint-only]

It also times pgf of T1 + SPECT classified by a joint transfer function against pgf under the
binary selection rule it replaces, and prints the joint function's cost per sample over the
rules' (--joint-only: those two, without VTK).

Needs Colin27 and AAL (Debian mricron-data) and the SPM SPECT template from
../shared/data/mni_pet_spect_fmri. Prints ms per frame (min and median over the rounds'
medians) and each mode's ratio to the monomodal render of the same round.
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

T1_TF = {"preset": "mr-skin"}
INPUTS = {
    "T1": {"modality": "T1", "transfer_function": T1_TF},
    "AAL": {"modality": "AAL", "transfer_function": {"palette": 0.5}},
    "SPECT": {"modality": "SPECT", "transfer_function": {"preset": "hot-metal"}},
}
MODES = ["pf", "pgf", "mf", "sf", "cf"]


def run(cmd):
    return subprocess.run(cmd, check=True, capture_output=True, text=True).stdout


def bench(build, study, scene, frames, tmp, name):
    path = os.path.join(tmp, name + ".json")
    with open(path, "w") as f:
        json.dump(scene, f)
    out = run([f"{build}/tools/sparse_bench", "raycast", study, "-s", path, "--frames", str(frames),
               "--threads", "2", "--json"])
    return json.loads(out)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--frames", type=int, default=6)
    ap.add_argument("--build", default=os.path.join(ROOT, "build"))
    ap.add_argument("--joint-only", action="store_true", help="only the joint-function and rules rows")
    args = ap.parse_args()
    if not os.path.exists(SPECT):
        sys.exit(f"skipped: {SPECT} not found (../shared/data is needed)")
    with tempfile.TemporaryDirectory() as tmp:
        study = f"{tmp}/mni.vdb"
        run([f"{args.build}/tools/sparse_convert", "-q", "-o", study,
             "-i", f"{T}/ch2.nii.gz", "--name", "T1", "--kind", "MR",
             "-i", f"{T}/aal.nii.gz", "--name", "AAL", "--kind", "label",
             "-i", SPECT, "--name", "SPECT", "--kind", "SPECT"])
        cases = [("monomodal T1", {"modality": "T1", "transfer_function": T1_TF})]
        for mode in MODES:
            for names in (["T1", "SPECT"], ["T1", "AAL", "SPECT"]):
                n = len(names)
                weights = {"constant": [round(1.0 / n, 6)] * (n - 1) + [round(1.0 - (n - 1) * round(1.0 / n, 6), 6)]}
                fusion = {"mode": mode, "inputs": [INPUTS[k] for k in names], "weights": weights}
                if mode == "pf":
                    # The fused property on [0, 1] takes the monomodal T1's function (mr-skin on
                    # the T1 window, which is the T1's range).
                    fusion["transfer_function"] = T1_TF
                cases.append((f"{mode} {'+'.join(names)}", {"fusion": fusion}))
        cases.append(("mf T1+AAL", {"fusion": {"mode": "mf", "inputs": [INPUTS["T1"], INPUTS["AAL"]],
                                               "weights": {"constant": [0.5, 0.5]}}}))
        # pgf of T1 + SPECT: "SPECT where SPECT is hot, else T1" as a rule over the inputs' own
        # functions, and as one joint function over (T1, SPECT) with the same weights.
        selection = {"rules": [{"if": [{"modality": "SPECT", "above": 0.6}], "weights": [0, 1]}], "otherwise": [1, 0]}
        pair = [INPUTS["T1"], INPUTS["SPECT"]]
        cases.append(("pgf T1+SPECT, rules", {"fusion": {"mode": "pgf", "inputs": pair, "weights": selection}}))
        cases.append(("pgf T1+SPECT, joint function", {"fusion": {"mode": "pgf", "inputs": pair, "weights": selection, "joint": {
            "axes": [{"modality": "T1"}, {"modality": "SPECT"}],
            "regions": [{"box": {"min": [None, 0.6]}, "colour": [1.0, 0.5, 0.1], "alpha": 0.6, "ke": 0.3},
                        {"box": {"min": [0.3, None], "max": [0.5, 0.6]}, "colour": [0.9, 0.8, 0.7], "alpha": 0.05, "ke": 0.3}]}}}))
        if args.joint_only:
            cases = [c for c in cases if c[0] == "monomodal T1" or c[0].startswith("pgf T1+SPECT,")]
        results = {name: [] for name, _ in cases}
        vtk = []
        for r in range(args.rounds):
            for i, (name, scene) in enumerate(cases):
                results[name].append(bench(args.build, study, scene, args.frames, tmp, f"c{i}"))
            if not args.joint_only:
                out = run(["xvfb-run", "-a", "/usr/bin/python3", f"{HERE}/vtk_multivolume.py", f"{T}/ch2.nii.gz",
                           f"{T}/aal.nii.gz", str(max(3, args.frames // 2))])
                vtk.append(json.loads(out.strip().splitlines()[-1]))
            print(f"round {r + 1} done", file=sys.stderr)
    mono = results["monomodal T1"]
    print("| render (512x512, step 0.5 finest voxel, 2 threads) | min ms/frame | median ms/frame "
          "| / monomodal (median of rounds) | samples/frame | / monomodal |")
    print("|---|---|---|---|---|---|")
    for name, _ in cases:
        rs = results[name]
        ratio = statistics.median(rs[i]["median_ms"] / mono[i]["median_ms"] for i in range(len(rs)))
        samples = rs[0]["samples_per_frame"]
        print(f"| {name} | {min(x['min_ms'] for x in rs):.1f} | {statistics.median(x['median_ms'] for x in rs):.1f} "
              f"| {ratio:.2f}x | {samples / 1e6:.2f} M | {samples / mono[0]['samples_per_frame']:.2f}x |")
    rules, joint = results["pgf T1+SPECT, rules"], results["pgf T1+SPECT, joint function"]
    per = sorted((joint[i]["median_ms"] / joint[i]["samples_per_frame"]) / (rules[i]["median_ms"] / rules[i]["samples_per_frame"])
                 for i in range(len(rules)))
    print(f"\njoint function / rules, cost per sample (pgf T1+SPECT): min {per[0]:.2f}x, median {statistics.median(per):.2f}x")
    if args.joint_only:
        return
    mf = results["mf T1+AAL"]
    print(f"| VTK vtkMultiVolume T1+AAL ({vtk[0]['gl'].split('/')[0].replace('OpenGL renderer string:', '').strip()}) "
          f"| {min(v['min_ms'] for v in vtk):.1f} | {statistics.median(v['median_ms'] for v in vtk):.1f} | |")
    speedup = [vtk[i]["median_ms"] / mf[i]["median_ms"] for i in range(len(vtk))]
    print(f"\nVTK multi-volume / sparse mf (T1+AAL): min {min(speedup):.1f}x, median {statistics.median(speedup):.1f}x faster")


if __name__ == "__main__":
    main()
