#!/usr/bin/python3
"""Slicing against raycasting, in the same run, on the MNI study (T1 + AAL + SPECT, equal
weights), 512x512, 2 threads. Each row: ms per frame of a camera orbit (min and median of the
rounds' medians, the renderers alternating), and the PSNR of the first frame's view against a
reference raycast at step 0.25 of the finest voxel (8-bit sRGB over black).

Rows:
  - cf from pre-shaded bricks (the paper's path) against the raycaster's intermediate cf;
  - every mode, full pipeline: slice back to front (its default) and front to back;
  - brick budgets (none, 64 MB, 4 MB: the paper's texture memory), cf from the models,
    mf, and the T1 alone: ms per frame and bricks uploaded and evicted per frame;
  - half-angle shadows against the same render without them.

  bench/slice_vs_raycast.py [--rounds 3] [--frames 4] [--build build] [--study mni3.vdb]
                            [--parts cf,modes,budget,shadows] [--modes pf,mf]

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

# From the upper left, into the scene, fixed in the world: the pre-shaded models (cf) and the
# bricks made from them are kept through the orbit, as in the paper.
LIGHT = [{"direction": [0.9, -0.8, 0.5], "frame": "world"}]


def scene_for(mode, renderer, step, options=None, pipeline="full"):
    scene = {"renderer": dict({"name": renderer, "step": step}, **(options or {})), "image": {"width": 512, "height": 512},
             "camera": {"azimuth": 30, "elevation": 15}, "pipeline": pipeline, "lights": LIGHT, "ambient": [0.4, 0.4, 0.4]}
    if mode == "t1":
        scene["modality"] = "T1"
        scene["transfer_function"] = {"preset": "mr-skin"}
        return scene
    fusion = {"mode": mode, "inputs": INPUTS, "weights": {"constant": [0.333333, 0.333333, 0.333334]}}
    if mode == "pf":
        fusion["transfer_function"] = {"preset": "mr-skin"}
    scene["fusion"] = fusion
    return scene


class Bench:
    def __init__(self, args, study, tmp):
        self.args, self.study, self.tmp, self.n = args, study, tmp, 0

    def write(self, scene):
        self.n += 1
        path = f"{self.tmp}/scene{self.n}.json"
        with open(path, "w") as f:
            json.dump(scene, f)
        return path

    def image(self, scene):
        path = self.write(scene)
        out = path.replace(".json", ".png")
        run([f"{self.args.build}/tools/sparse_render", self.study, "-s", path, "-o", out, "--force", "-q"])
        return read(out)

    def times(self, scenes):
        """Per scene, the rounds' sparse_bench results, the scenes alternating."""
        paths = [self.write(s) for s in scenes]
        out = [[] for _ in scenes]
        for _ in range(self.args.rounds):
            for i, p in enumerate(paths):
                step = str(scenes[i]["renderer"]["step"])
                out[i].append(json.loads(run([f"{self.args.build}/tools/sparse_bench", "render", self.study, "-s", p, "--frames",
                                              str(self.args.frames), "--threads", "2", "--step", step, "--json"])))
        return out


def ms(results):
    return f"{min(r['min_ms'] for r in results):.0f} / {statistics.median(r['median_ms'] for r in results):.0f}"


def ratio(results, base):
    r = [a["median_ms"] / b["median_ms"] for a, b in zip(results, base)]
    return f"{min(r):.2f}x / {statistics.median(r):.2f}x"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--frames", type=int, default=4)
    ap.add_argument("--build", default=os.path.join(ROOT, "build"))
    ap.add_argument("--study")
    ap.add_argument("--parts", default="cf,modes,budget,shadows")
    ap.add_argument("--modes", default=",".join(MODES))
    args = ap.parse_args()
    parts = args.parts.split(",")
    with tempfile.TemporaryDirectory() as tmp:
        b = Bench(args, mni_study(args.build, tmp, args.study), tmp)
        print(f"512x512, 2 threads, {args.frames} frames per orbit, {args.rounds} rounds; ms per frame: min / median; "
              "ratios: min / median of the rounds; PSNR against the raycaster at step 0.25")
        if "cf" in parts:
            ref = b.image(scene_for("cf", "raycast", 0.25))
            scenes = [scene_for("cf", "raycast", 0.5, pipeline="intermediate"), scene_for("cf", "slice", 0.5, pipeline="intermediate"),
                      scene_for("cf", "slice", 0.5, {"order": "front-to-back"}, pipeline="intermediate")]
            t = b.times(scenes)
            print("\n| cf from the models | ms per frame | slice / raycast | PSNR |\n|---|---|---|---|")
            for name, r, s in zip(("raycast, intermediate cf", "slice, pre-shaded bricks, back to front",
                                   "slice, pre-shaded bricks, front to back"), t, scenes):
                print(f"| {name} | {ms(r)} | {ratio(r, t[0]) if r is not t[0] else ''} | {psnr(ref, b.image(s)):.1f} dB |")
            sys.stdout.flush()
        if "modes" in parts:
            print("\n| mode (full pipeline) | raycast ms | slice back to front ms | ratio | slice front to back ms | ratio "
                  "| PSNR raycast / back to front / front to back |\n|---|---|---|---|---|---|---|")
            for mode in args.modes.split(","):
                ref = b.image(scene_for(mode, "raycast", 0.25))
                scenes = [scene_for(mode, "raycast", 0.5), scene_for(mode, "slice", 0.5),
                          scene_for(mode, "slice", 0.5, {"order": "front-to-back"})]
                t = b.times(scenes)
                q = [psnr(ref, b.image(s)) for s in scenes]
                print(f"| {mode} | {ms(t[0])} | {ms(t[1])} | {ratio(t[1], t[0])} | {ms(t[2])} | {ratio(t[2], t[0])} "
                      f"| {q[0]:.1f} / {q[1]:.1f} / {q[2]:.1f} dB |")
                sys.stdout.flush()
        if "budget" in parts:
            print("\n| scene | budget | ms per frame | against no budget | bricks | uploaded / evicted per frame |\n|---|---|---|---|---|---|")
            for name, mode, pipeline in (("cf, pre-shaded bricks", "cf", "intermediate"), ("mf, full pipeline", "mf", "full"),
                                         ("T1 alone (mr-skin)", "t1", "full")):
                scenes = [scene_for(mode, "slice", 0.5, {"brickBudgetMB": mb}, pipeline) for mb in (0, 64, 4)]
                t = b.times(scenes)
                for mb, r in zip(("none (half the memory budget)", "64 MB", "4 MB"), t):
                    last = r[-1]
                    print(f"| {name} | {mb} | {ms(r)} | {ratio(r, t[0])} | {last['bricks']} "
                          f"| {last['uploaded_per_frame']:.0f} / {last['evicted_per_frame']:.0f} |")
                sys.stdout.flush()
        if "shadows" in parts:
            print("\n| scene | without shadows ms | with shadows ms | ratio |\n|---|---|---|---|")
            for mode in ("t1", "mf", "cf"):
                t = b.times([scene_for(mode, "slice", 0.5), scene_for(mode, "slice", 0.5, {"shadows": True})])
                print(f"| {mode} | {ms(t[0])} | {ms(t[1])} | {ratio(t[1], t[0])} |")
                sys.stdout.flush()


if __name__ == "__main__":
    main()
