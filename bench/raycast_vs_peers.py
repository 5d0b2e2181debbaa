#!/usr/bin/python3
"""Raycasting benchmark: sparse against VTK's CPU fixed-point raycaster and vdb_render, in
the same run, on Colin27 T1 at 512x512, step 0.5 voxel, one directional light,
surface-and-volume shading, 2 threads. Load time excluded for all three.

  bench/raycast_vs_peers.py [--rounds 3] [--frames 12] [--build build] [--isa avx2,scalar]

Needs python3-vtk9, xvfb and libopenvdb-tools (scripts/setup.sh --bench installs them).
Prints ms per frame (min and median over all frames of all rounds) and the ratios of the
per-round medians (min and median over the rounds): machines here are noisy, so each round
runs all three back to back.

sparse and VTK render from the same camera: the orbit about the volume's box centre at VTK's
distance (vtk_common.orbit_frames), `sparse_bench render --fit study --distance D`. Each
writes its first (anterior) frame, and the script prints the fraction of the image each covers (pixels
brighter than 2/255); the two must agree within 2 % (relative), or it fails. --isa runs
sparse once per SPARSE_ISA value in each round (default: the process's own choice only), so
that the lane kernels and the scalar loop are compared in one run.
"""
import argparse
import json
import math
import os
import re
import statistics
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
CH2 = "/usr/share/mricron/templates/ch2.nii.gz"


def run(cmd, **kw):
    return subprocess.run(cmd, check=True, capture_output=True, text=True, **kw).stdout


# VTK's orbit distance (vtk_common.orbit_frames) for ch2's bounds (181 x 217 x 181 voxels
# of 1 mm, voxel centres from first to last).
VTK_DISTANCE = 0.5 * math.sqrt(180 ** 2 + 216 ** 2 + 180 ** 2) / math.sin(math.radians(15.0)) * 1.05


def covered(path):
    """The fraction of the image's pixels brighter than 2/255 in some channel."""
    import numpy
    import OpenImageIO as oiio
    pixels = oiio.ImageInput.open(path)
    rgb = pixels.read_image(format="uint8")[:, :, :3]
    pixels.close()
    return float(numpy.count_nonzero(rgb.max(axis=2) > 2)) / (rgb.shape[0] * rgb.shape[1])


def sparse_round(build, study, frames, png, isa=None):
    env = dict(os.environ, SPARSE_ISA=isa) if isa else None
    out = run([f"{build}/tools/sparse_bench", "raycast", study, "-m", "T1", "--size", "512x512",
               "--step", "0.5", "--frames", str(frames), "--threads", "2", "--json",
               "--fit", "study", "--distance", f"{VTK_DISTANCE:.3f}", "--image", png], env=env)
    return json.loads(out)


def vtk_round(frames, png):
    out = run(["xvfb-run", "-a", "/usr/bin/python3", f"{HERE}/vtk_raycast.py", CH2, str(frames), "2", png])
    return json.loads(out.strip().splitlines()[-1])


def vdb_render_round(study, frames, tmp):
    # The same orbit as sparse_bench (elevation 15 deg, 30 deg field of view), one frame per
    # run; vdb_render reports its ray-tracing time apart from loading.
    times = []
    centre = (0.0, 17.5, 19.0)  # world box centre of the study (LPS mm)
    radius = 0.5 * math.sqrt(180 ** 2 + 217 ** 2 + 181 ** 2)
    dist = radius / math.sin(math.radians(15)) * 1.05
    for i in range(frames):
        az = math.radians(360.0 * i / frames)
        el = math.radians(15.0)
        eye = (centre[0] + dist * math.sin(az) * math.cos(el), centre[1] - dist * math.cos(az) * math.cos(el),
               centre[2] + dist * math.sin(el))
        err = subprocess.run(["vdb_render", study, f"{tmp}/v.exr", "-name", "T1", "-res", "512x512",
                              "-step", "0.5", "-cpus", "2", "-fov", "30", "-up", "0,0,1",
                              "-translate", ",".join(f"{v:.3f}" for v in eye),
                              "-lookat", ",".join(str(v) for v in centre),
                              "-absorb", "0.002,0.002,0.002", "-scatter", "0.01,0.01,0.01", "-v"],
                             check=True, capture_output=True, text=True)
        m = re.findall(r"ray-tracing.*?\n.*?completed in ([0-9.]+) sec", err.stdout + err.stderr)
        times.append(1000.0 * float(m[-1]))
    return {"renderer": "vdb_render", "frames": frames, "min_ms": min(times),
            "median_ms": statistics.median(times), "all": times}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--frames", type=int, default=12)
    ap.add_argument("--build", default=os.path.join(ROOT, "build"))
    ap.add_argument("--isa", default="", help="comma-separated SPARSE_ISA values for sparse (default: its own choice)")
    args = ap.parse_args()
    isas = [i for i in args.isa.split(",") if i] or [None]
    names = [f"sparse raycast ({i})" if i else "sparse raycast" for i in isas]
    with tempfile.TemporaryDirectory() as tmp:
        study = f"{tmp}/mni.vdb"
        run([f"{args.build}/tools/sparse_convert", "-q", "-o", study, "-i", CH2, "--name", "T1", "--kind", "MR"])
        rounds = []
        for r in range(args.rounds):
            sparse = [sparse_round(args.build, study, args.frames, f"{tmp}/sparse.png", i) for i in isas]
            v = vtk_round(args.frames, f"{tmp}/vtk.png")
            if r == 0:
                cover = (covered(f"{tmp}/sparse.png"), covered(f"{tmp}/vtk.png"))
            d = vdb_render_round(study, max(3, args.frames // 4), tmp)
            rounds.append(sparse + [v, d])
            print(f"round {r + 1}: " + ", ".join(f"{n} {s['median_ms']:.1f} ms" for n, s in zip(names, sparse)) +
                  f", VTK {v['median_ms']:.1f} ms, vdb_render {d['median_ms']:.1f} ms (medians)", file=sys.stderr)
    def col(i, key):
        return [rd[i][key] for rd in rounds]
    n = len(isas)
    print("| renderer (512x512, Colin27 T1, step 0.5 voxel, 2 threads, one camera) | min ms/frame | median ms/frame |")
    print("|---|---|---|")
    for i, name in enumerate(names + ["VTK vtkFixedPointVolumeRayCastMapper", "vdb_render"]):
        print(f"| {name} | {min(col(i, 'min_ms')):.1f} | {statistics.median(col(i, 'median_ms')):.1f} |")
    print(f"\ncovered pixels of the anterior frame: sparse {100 * cover[0]:.1f} %, VTK {100 * cover[1]:.1f} %")
    if abs(cover[0] / cover[1] - 1.0) > 0.02:
        sys.exit(f"raycast_vs_peers: sparse covers {100 * cover[0]:.1f} % of the image and VTK {100 * cover[1]:.1f} %: "
                 "not the same framing (expected within 2 %)")
    for i, name in enumerate(names):
        vs_vtk = [rd[i]["median_ms"] / rd[n]["median_ms"] for rd in rounds]
        vs_vdb = [rd[i]["median_ms"] / rd[n + 1]["median_ms"] for rd in rounds]
        print(f"{name} / VTK: min {min(vs_vtk):.2f}x, median {statistics.median(vs_vtk):.2f}x; "
              f"/ vdb_render: min {min(vs_vdb):.2f}x, median {statistics.median(vs_vdb):.2f}x")


if __name__ == "__main__":
    main()
