#!/usr/bin/python3
"""sparse's shear-warp against VolPack (Lacroute's shear-warp, Debian's libvolpack1-dev), in the
same run and on the same views: Colin27 T1 (181x217x181), 512x512, parallel projection, a
36-view orbit about the superior axis at elevation 0, the mr-skin ramp (VolPack: the same
points on the 8-bit density) with one light. ms per frame, min and median of each run's
frames; runs alternate, --rounds of them (the table gives the min of the mins and the median
of the medians, and the ratios to VolPack per round).

Rows: VolPack pre-classified (vpRenderClassifiedVolume) and on the fly (vpRenderRawVolume),
1 thread; sparse's shearwarp (one sample per slice, as VolPack: --step 2) monomodal on the fly (post-classification) and from the
session's pre-shaded (cf) and pre-classified (sf) models of T1 alone, 1 and 2 threads; and
the MNI study's three modalities (T1, AAL, SPECT) from the models. Then the PSNR of every
fusion mode against an orthographic reference raycast at step 0.25 of the finest voxel, at
azimuth 30, and across the 45-degree switch of the principal axis.

  bench/shearwarp_vs_volpack.py [--rounds 3] [--frames 36] [--build build] [--study mni3.vdb]

Needs Colin27 and AAL (Debian mricron-data), the SPM SPECT template from
../shared/data/mni_pet_spect_fmri unless --study names a study with T1, AAL and SPECT, and
build/bench/volpack/volpack_bench (built where libvolpack1-dev is installed:
scripts/setup.sh --bench).
"""
import argparse
import gzip
import json
import os
import statistics
import struct
import sys
import tempfile

from mni_common import INPUTS, MODES, ROOT, T, mni_study, psnr, read, run


def t1_raw(path):
    """Colin27's voxels as 8-bit, x fastest (the NIfTI's own order), and its dims."""
    data = gzip.open(f"{T}/ch2.nii.gz").read()
    dims = struct.unpack("<8h", data[40:56])
    datatype = struct.unpack("<h", data[70:72])[0]
    offset = int(struct.unpack("<f", data[108:112])[0])
    if datatype != 2:
        sys.exit(f"ch2.nii.gz: expected 8-bit voxels (datatype 2), got datatype {datatype}")
    n = dims[1] * dims[2] * dims[3]
    with open(path, "wb") as f:
        f.write(data[offset:offset + n])
    return dims[1:4]


def scene(renderer, step=1.0, fusion=None, pipeline="full", azimuth=0.0, elevation=0.0):
    s = {"renderer": {"name": renderer, "step": step}, "image": {"width": 512, "height": 512},
         "camera": {"projection": "orthographic", "azimuth": azimuth, "elevation": elevation}, "pipeline": pipeline}
    if fusion:
        s["fusion"] = fusion
    else:
        s.update({"modality": "T1", "transfer_function": {"preset": "mr-skin"}})
    return s


def fusion(mode, inputs):
    f = {"mode": mode, "inputs": inputs, "weights": {"constant": [round(1.0 / len(inputs), 6)] * len(inputs)}}
    if mode == "pf":
        f["transfer_function"] = {"preset": "mr-skin"}
    return f


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--frames", type=int, default=36)
    ap.add_argument("--build", default=os.path.join(ROOT, "build"))
    ap.add_argument("--study")
    args = ap.parse_args()
    volpack = f"{args.build}/bench/volpack/volpack_bench"
    if not os.path.exists(volpack):
        sys.exit(f"skipped: {volpack} not built (install libvolpack1-dev: scripts/setup.sh --bench)")
    with tempfile.TemporaryDirectory() as tmp:
        study = mni_study(args.build, tmp, args.study)
        raw = f"{tmp}/t1.raw"
        dims = t1_raw(raw)

        def write(name, s):
            path = f"{tmp}/{name}.json"
            with open(path, "w") as f:
                json.dump(s, f)
            return path

        sparse_rows = [
            ("shearwarp, T1, on the fly", write("mono", scene("shearwarp"))),
            ("shearwarp, T1, pre-shaded (cf model)", write("mono_cf", scene("shearwarp", fusion=fusion("cf", INPUTS[:1]),
                                                                               pipeline="intermediate"))),
            ("shearwarp, T1, pre-classified (sf models)", write("mono_sf", scene("shearwarp", fusion=fusion("sf", INPUTS[:1]),
                                                                                  pipeline="intermediate"))),
            ("shearwarp, T1+AAL+SPECT, pre-shaded (cf)", write("mni_cf", scene("shearwarp", fusion=fusion("cf", INPUTS),
                                                                                pipeline="intermediate"))),
            ("shearwarp, T1+AAL+SPECT, pre-classified (sf)", write("mni_sf", scene("shearwarp", fusion=fusion("sf", INPUTS),
                                                                                    pipeline="intermediate"))),
        ]
        times = {}
        for r in range(args.rounds):
            for mode in ("classified", "raw"):
                out = run([volpack, raw, *map(str, dims), mode, "512", str(args.frames), "0", f"{tmp}/volpack_{mode}.ppm"])
                times.setdefault(f"VolPack {mode}", []).append(json.loads(out))
            for name, path in sparse_rows:
                for threads in (1, 2):
                    # Step 2 voxels: one sample per slice (they lie at most sqrt(3) voxels
                    # apart along a ray), as VolPack takes; the default step 0.5 takes two
                    # or three.
                    out = run([f"{args.build}/tools/sparse_bench", "render", study, "-s", path, "--frames", str(args.frames),
                               "--threads", str(threads), "--step", "2", "--elevation", "0", "--json"])
                    times.setdefault(f"{name}, {threads} thread{'s' if threads > 1 else ''}", []).append(json.loads(out))
            print(f"round {r + 1} done", file=sys.stderr)

        # Quality: every mode against the orthographic reference raycast, and either side of
        # the principal axis's switch at azimuth 45.
        quality = []
        for mode in MODES:
            f = fusion(mode, INPUTS)
            images = {}
            for name, renderer, step, pipeline, az in (("reference", "raycast", 0.25, "full", 30.0),
                                                        ("full", "shearwarp", 1.0, "full", 30.0),
                                                        ("models", "shearwarp", 1.0, "intermediate", 30.0),
                                                        ("control", "shearwarp", 1.0, "full", 43.5),
                                                        ("below", "shearwarp", 1.0, "full", 44.5),
                                                        ("above", "shearwarp", 1.0, "full", 45.5)):
                sp = write(f"q_{mode}_{name}", scene(renderer, step, f, pipeline, az, 15.0))
                png = f"{tmp}/q_{mode}_{name}.png"
                run([f"{args.build}/tools/sparse_render", study, "-s", sp, "-o", png, "--force", "-q"])
                images[name] = read(png)
            quality.append((mode, psnr(images["reference"], images["full"]), psnr(images["reference"], images["models"]),
                            psnr(images["below"], images["above"]), psnr(images["control"], images["below"])))

    base = {m: times[f"VolPack {m}"] for m in ("classified", "raw")}
    print(f"Colin27 T1 {dims[0]}x{dims[1]}x{dims[2]}, 512x512, parallel projection, {args.frames}-view orbit, "
          f"{args.rounds} rounds; ms per frame (min / median); ratio: the row's median over VolPack's in the same round "
          "(min, median over rounds)\n")
    print("| renderer | ms min / median | setup ms | M samples per frame | / VolPack classified | / VolPack raw |")
    print("|---|---|---|---|---|---|")
    for name, runs in times.items():
        ratio = {m: [r["median_ms"] / b["median_ms"] for r, b in zip(runs, base[m])] for m in base}
        samples = f"{runs[-1]['samples_per_frame'] / 1e6:.2f}" if "samples_per_frame" in runs[-1] else "-"
        print(f"| {name} | {min(r['min_ms'] for r in runs):.1f} / {statistics.median(r['median_ms'] for r in runs):.1f} "
              f"| {statistics.median(r['setup_ms'] for r in runs):.0f} | {samples} "
              f"| {min(ratio['classified']):.2f}x / {statistics.median(ratio['classified']):.2f}x "
              f"| {min(ratio['raw']):.2f}x / {statistics.median(ratio['raw']):.2f}x |")
    print("\nshearwarp's memory after the orbit (1 thread): the traversal structures (voxel masks, leaf lists and "
          "table) and the voxel records (one copy of the n inputs' channels for all three axes); the classic algorithm "
          "keeps three run-length-encoded copies per modality\n")
    print("| scene | modalities | traversal KiB | records MiB | traversal / (3 copies of the records) |")
    print("|---|---|---|---|---|")
    for name, _ in sparse_rows:
        last = times[f"{name}, 1 thread"][-1]
        if "traversal_bytes" not in last:
            continue
        n = 3 if "SPECT" in name else 1
        print(f"| {name} | {n} | {last['traversal_bytes'] / 1024:.0f} | {last['records_bytes'] / 2**20:.1f} "
              f"| {last['traversal_bytes'] / (3 * last['records_bytes']):.4f} |")
    print("\nT1+AAL+SPECT, equal weights, azimuth 30, elevation 15: PSNR (8-bit sRGB) against a raycast at step 0.25, "
          "and between views at azimuth 44.5 and 45.5 (either side of the principal axis's switch) against 43.5 and "
          "44.5 (the same turn, one axis)\n")
    print("| mode | shearwarp, full pipeline | shearwarp, from the models | 44.5 vs 45.5 (switch) | 43.5 vs 44.5 (no switch) |")
    print("|---|---|---|---|---|")
    for mode, full, models, switch, control in quality:
        print(f"| {mode} | {full:.1f} dB | {models:.1f} dB | {switch:.1f} dB | {control:.1f} dB |")


if __name__ == "__main__":
    main()
