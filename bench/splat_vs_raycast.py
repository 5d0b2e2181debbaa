#!/usr/bin/python3
"""Splatting against raycasting, in the same run: every fusion mode of T1 + AAL + SPECT (the
MNI study, equal weights), 512x512, 2 threads. Per mode: ms per frame of a camera orbit for
both renderers (min and median of the rounds' medians, the renderers alternating), and the
PSNR of each against a reference raycast at step 0.25 of the finest voxel, at the scene's own
view (8-bit sRGB images over black, as sparse_render writes them; the PSNR over the pixels
either image covers is given too).

  bench/splat_vs_raycast.py [--rounds 3] [--frames 4] [--build build] [--study mni3.vdb]
                            [--splat '{"kernel": 0.4}'] [--splat-step 0.5] [--modes pf,mf]

Needs Colin27 and AAL (Debian mricron-data) and the SPM SPECT template from
../shared/data/mni_pet_spect_fmri, unless --study names a study with T1, AAL and SPECT.
"""
import argparse
import json
import os
import statistics
import sys
import tempfile

from mni_common import INPUTS, MODES, ROOT, mni_study, psnr, read, run


def scene_for(mode, renderer, step, options=None):
    fusion = {"mode": mode, "inputs": INPUTS, "weights": {"constant": [0.333333, 0.333333, 0.333334]}}
    if mode == "pf":
        fusion["transfer_function"] = {"preset": "mr-skin"}
    block = {"name": renderer, "step": step}
    block.update(options or {})
    return {"fusion": fusion, "renderer": block, "image": {"width": 512, "height": 512},
            "camera": {"azimuth": 30, "elevation": 15}}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--frames", type=int, default=4)
    ap.add_argument("--build", default=os.path.join(ROOT, "build"))
    ap.add_argument("--study")
    ap.add_argument("--splat", default="{}", help="splat renderer options (JSON object)")
    ap.add_argument("--splat-step", type=float, default=0.5)
    ap.add_argument("--modes", default=",".join(MODES))
    args = ap.parse_args()
    options = json.loads(args.splat)
    modes = args.modes.split(",")
    with tempfile.TemporaryDirectory() as tmp:
        study = mni_study(args.build, tmp, args.study)
        rows = []
        for mode in modes:
            paths = {}
            for name, renderer, step, opts in (("reference", "raycast", 0.25, None), ("raycast", "raycast", 0.5, None),
                                               ("splat", "splat", args.splat_step, options)):
                sp = f"{tmp}/{mode}_{name}.json"
                with open(sp, "w") as f:
                    json.dump(scene_for(mode, renderer, step, opts), f)
                paths[name] = sp
                run([f"{args.build}/tools/sparse_render", study, "-s", sp, "-o", f"{tmp}/{mode}_{name}.png", "--force", "-q"])
            ref = read(f"{tmp}/{mode}_reference.png")
            ray = read(f"{tmp}/{mode}_raycast.png")
            spl = read(f"{tmp}/{mode}_splat.png")
            covered = (ref.max(axis=2) > 0) | (spl.max(axis=2) > 0)
            times = {"raycast": [], "splat": []}
            for _ in range(args.rounds):
                for name in ("raycast", "splat"):
                    step = 0.5 if name == "raycast" else args.splat_step
                    out = run([f"{args.build}/tools/sparse_bench", "render", study, "-s", paths[name], "--frames",
                               str(args.frames), "--threads", "2", "--step", str(step), "--json"])
                    times[name].append(json.loads(out))
            ratio = [s["median_ms"] / r["median_ms"] for r, s in zip(times["raycast"], times["splat"])]
            rows.append((mode, times, ratio, psnr(ref, ray), psnr(ref, spl), psnr(ref, ray, covered), psnr(ref, spl, covered)))
            print(f"{mode} done", file=sys.stderr)
    print(f"splat options {json.dumps(options)}, splat step {args.splat_step}; raycast step 0.5; reference raycast step 0.25")
    print("| mode | raycast ms min / median | splat ms min / median | splat / raycast (min, median of rounds) "
          "| PSNR raycast | PSNR splat | over covered pixels: raycast / splat |")
    print("|---|---|---|---|---|---|---|")
    for mode, times, ratio, pr, ps, prc, psc in rows:
        r, s = times["raycast"], times["splat"]
        print(f"| {mode} | {min(x['min_ms'] for x in r):.0f} / {statistics.median(x['median_ms'] for x in r):.0f} "
              f"| {min(x['min_ms'] for x in s):.0f} / {statistics.median(x['median_ms'] for x in s):.0f} "
              f"| {min(ratio):.2f}x / {statistics.median(ratio):.2f}x | {pr:.1f} dB | {ps:.1f} dB | {prc:.1f} / {psc:.1f} dB |")


if __name__ == "__main__":
    main()
