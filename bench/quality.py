#!/usr/bin/env python3
"""Image quality against the step: PSNR of renders at steps 1, 0.5 and 0.25 voxel against a
step-0.125 reference, with and without each remedy for the sample lattice: the per-pixel
jitter (renderer.jitter) and pre-integrated classification (renderer.preintegration).

Two references: the plain render (no jitter, no pre-integration) at step 0.125, as asked,
and the jittered one at step 1/32, nearer the continuous integral. Without jitter every
lattice is fixed to the eye, so the plain renders' samples are a subset of the step-0.125
reference's, which flatters them against it; the jittered reference's are not. Cases:
Colin27 T1 (mr-skin), a thin shell of the T1 (a function 0.04 of its range wide, volume
shading: what pre-integration is for), the AAL labels (default palette), T1 + AAL fused in
mf, and, with ../shared/data, the porcine CT (ct-bone). Images: 512x512 RGB (EXR, linear), PSNR over every pixel, peak 1.

  /usr/bin/python3 bench/quality.py [--build build] [--size 512] [--keep DIR]
"""
import argparse
import json
import os
import sys
import tempfile

from mni_common import ROOT, T, psnr, read, run

PIG = os.path.join(ROOT, "..", "shared", "data", "mridir_porcine_ct_mr")
STEPS = [1.0, 0.5, 0.25]
VARIANTS = [("plain", False, False), ("jitter", True, False), ("pre-integration", False, True),
            ("both", True, True)]


def scene(base, size, step, jitter, pre):
    s = dict(base)
    s["image"] = {"width": size, "height": size}
    s["renderer"] = {"step": step, "jitter": jitter, "preintegration": pre}
    return s


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--build", default=os.path.join(ROOT, "build"))
    p.add_argument("--size", type=int, default=512)
    p.add_argument("--keep", help="write the images here (PNG) as well")
    args = p.parse_args()
    tmp = tempfile.mkdtemp(prefix="sparse_quality_")
    convert, render = f"{args.build}/tools/sparse_convert", f"{args.build}/tools/sparse_render"
    cases = []
    if os.path.exists(f"{T}/ch2.nii.gz"):
        mni = f"{tmp}/mni.vdb"
        run([convert, "-q", "-o", mni, "-i", f"{T}/ch2.nii.gz", "--name", "T1", "--kind", "MR",
             "-i", f"{T}/aal.nii.gz", "--name", "AAL", "--kind", "label"])
        cases += [("Colin27 T1, mr-skin", mni, {"modality": "T1", "transfer_function": {"preset": "mr-skin"}}),
                  ("Colin27 T1, thin shell", mni, {"modality": "T1", "shading": {"model": "volume"},
                      "transfer_function": {"value_space": "relative", "points": [
                          {"value": 0.40, "colour": [1, 0.8, 0.6], "alpha": 0.0},
                          {"value": 0.42, "colour": [1, 0.8, 0.6], "alpha": 0.6},
                          {"value": 0.44, "colour": [1, 0.8, 0.6], "alpha": 0.0}]}}),
                  ("AAL labels", mni, {"modality": "AAL"}),
                  ("T1 + AAL, mf", mni, {"fusion": {"mode": "mf", "inputs": [
                      {"modality": "T1", "transfer_function": {"preset": "mr-skin"}},
                      {"modality": "AAL", "transfer_function": {"palette": 0.5}}]}})]
    else:
        print(f"skipped the MNI cases: {T} is absent (Debian's mricron-data)")
    if os.path.exists(f"{PIG}/ct.nii.gz"):
        pig = f"{tmp}/pig.vdb"
        run([convert, "-q", "-o", pig, "-i", f"{PIG}/ct.nii.gz", "--name", "CT", "--kind", "CT"])
        cases.append(("porcine CT, ct-bone", pig, {"modality": "CT", "transfer_function": {"preset": "ct-bone"}}))
    else:
        print(f"skipped the porcine case: {PIG} is absent")

    def image(study, base, step, jitter, pre, name):
        path = f"{tmp}/{name}.json"
        with open(path, "w") as f:
            json.dump(scene(base, args.size, step, jitter, pre), f)
        out = f"{tmp}/{name}.exr"
        run([render, "-q", "--force", study, "-s", path, "-o", out])
        if args.keep:
            os.makedirs(args.keep, exist_ok=True)
            run([render, "-q", "--force", study, "-s", path, "-o", os.path.join(args.keep, name + ".png")])
        return read(out)

    print(f"{args.size}x{args.size}; PSNR (dB) against the plain render at step 0.125 / the jittered one at step 1/32")
    print()
    print("| case | step | " + " | ".join(v[0] for v in VARIANTS) + " |")
    print("|---|---|" + "---|" * len(VARIANTS))
    for c, (title, study, base) in enumerate(cases):
        ref = image(study, base, 0.125, False, False, f"case{c}_ref")
        fine = image(study, base, 1.0 / 32.0, True, False, f"case{c}_fine")
        for step in STEPS:
            cells = []
            for name, jitter, pre in VARIANTS:
                got = image(study, base, step, jitter, pre, f"case{c}_step{step}_{name.replace(' ', '_')}")
                cells.append(f"{psnr(got, ref):.2f} / {psnr(got, fine):.2f}")
            print(f"| {title} | {step:g} | " + " | ".join(cells) + " |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
