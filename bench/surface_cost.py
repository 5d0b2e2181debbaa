#!/usr/bin/env python3
"""What adding one surface costs the raycaster: a volume rendered alone, and the same volume
with a surface fused in (mf), in the same run, round after round.

The two scenes composite the same opacity along every ray, so that they stop at the same
depths: alone, the volume has its transfer function at weight 1; with the surface, at weight
1/2 with the function's opacity doubled (mf mixes opacities linearly; its colours are
halved, which costs nothing). The difference is the surface: its cells in every sample's
test, the distance read at each lattice point near it, the root finding and the shading of
its crossings. The monomodal render of the volume (no fusion) is timed too.

Studies: Colin27 T1 with the AAL hippocampi (ids 37, 38) as a surface; and, with
../shared/data, the porcine T2 MR with the CT's bone (300 HU) as a surface.

  bench/surface_cost.py [--build build] [--rounds 5] [--frames 4] [--size 512]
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
PIG = os.path.join(ROOT, "..", "shared", "data", "mridir_porcine_ct_mr")


def run(cmd):
    return subprocess.run(cmd, check=True, capture_output=True, text=True).stdout


def points(alpha, scale):
    """The volume's function: (value, colour, alpha) with the opacities times scale."""
    return [{"value": v, "colour": c, "alpha": a * scale} for v, c, a in alpha]


def scenes(volume, surface, tf, relative, size):
    space = {"value_space": "relative"} if relative else {}
    alone = {"modality": volume, "transfer_function": dict(space, points=points(tf, 1.0)),
             "image": {"width": size, "height": size}}
    fused_alone = {"fusion": {"mode": "mf", "inputs": [{"modality": volume, "transfer_function": dict(space, points=points(tf, 1.0))}]},
                   "image": {"width": size, "height": size}}
    with_surface = {"fusion": {"mode": "mf", "inputs": [
        {"modality": volume, "transfer_function": dict(space, points=points(tf, 2.0))},
        {"modality": surface, "surface": {"colour": [1.0, 0.75, 0.3], "alpha": 1.0}}],
        "weights": {"constant": [0.5, 0.5]}}, "image": {"width": size, "height": size}}
    return {"monomodal": alone, "fused, volume alone": fused_alone, "fused, volume + surface": with_surface}


def bench(build, study, scene_file, frames):
    out = run([f"{build}/tools/sparse_bench", "render", study, "-s", scene_file, "--frames", str(frames), "--json"])
    return json.loads(out.strip().splitlines()[-1])


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--build", default=os.path.join(ROOT, "build"))
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--frames", type=int, default=4)
    p.add_argument("--size", type=int, default=512)
    args = p.parse_args()
    tmp = tempfile.mkdtemp(prefix="sparse_surface_cost_")
    convert = f"{args.build}/tools/sparse_convert"
    cases = []
    if os.path.exists(f"{T}/ch2.nii.gz"):
        study = f"{tmp}/mni.vdb"
        run([convert, "-q", "-o", study, "-i", f"{T}/ch2.nii.gz", "--name", "T1", "--kind", "MR",
             "-i", f"{T}/aal.nii.gz", "--name", "AAL", "--kind", "label", "--surface-from-label", "37,38",
             "--surface-name", "Hippocampus"])
        tf = [(0.3, [0.55, 0.6, 0.7], 0.0), (0.55, [0.6, 0.65, 0.75], 0.012), (1.0, [0.8, 0.8, 0.85], 0.03)]
        cases.append(("Colin27 T1 + AAL hippocampi", study, scenes("T1", "Hippocampus", tf, True, args.size)))
    else:
        print(f"skipped the MNI case: {T} is absent (Debian's mricron-data)")
    if os.path.exists(f"{PIG}/ct.nii.gz"):
        study = f"{tmp}/pig.vdb"
        run([convert, "-q", "-o", study, "-i", f"{PIG}/ct.nii.gz", "--name", "CT", "--kind", "CT", "--surface-at", "300",
             "--surface-name", "Bone", "-i", f"{PIG}/mr_T2.nii.gz", "--name", "T2", "--kind", "MR",
             "--registration", f"{PIG}/T_mrworld_to_ctworld.txt", "--registration-frame", "ras"])
        tf = [(150, [0.9, 0.55, 0.45], 0.0), (400, [0.95, 0.6, 0.5], 0.0015), (1200, [1.0, 0.8, 0.7], 0.004)]
        cases.append(("porcine T2 MR + CT bone", study, scenes("T2", "Bone", tf, False, args.size)))
    else:
        print(f"skipped the porcine case: {PIG} is absent")
    print(f"{args.size}x{args.size}, {args.frames} frames of an orbit per render, {args.rounds} rounds; "
          "ms per frame: min of minima / median of medians; ratio: per round, median over the volume alone's")
    print()
    print("| study | render | ms | samples per frame | ratio to fused, volume alone | ratio to monomodal |")
    print("|---|---|---|---|---|---|")
    for title, study, named in cases:
        files = {}
        for name, scene in named.items():
            files[name] = f"{tmp}/{abs(hash(title + name))}.json"
            with open(files[name], "w") as f:
                json.dump(scene, f)
        runs = {name: [] for name in named}
        for _ in range(args.rounds):
            for name in named:  # interleaved: noise hits every scene alike
                runs[name].append(bench(args.build, study, files[name], args.frames))
        for name in named:
            mins = [r["min_ms"] for r in runs[name]]
            meds = [r["median_ms"] for r in runs[name]]
            ratios = {base: [r["median_ms"] / b["median_ms"] for r, b in zip(runs[name], runs[base])]
                      for base in ("fused, volume alone", "monomodal")}
            cells = [f"{min(v):.2f}x / {statistics.median(v):.2f}x" for v in ratios.values()]
            print(f"| {title} | {name} | {min(mins):.0f} / {statistics.median(meds):.0f} | "
                  f"{runs[name][0]['samples_per_frame']} | {cells[0]} | {cells[1]} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
