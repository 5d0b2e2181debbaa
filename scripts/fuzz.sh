#!/usr/bin/env bash
# Build the libFuzzer targets (clang, ASan + UBSan) into build-fuzz/, make their seed
# corpora from real files, and run each target for SECONDS (default 30). Any crash, leak,
# sanitizer report or timeout fails the run; its input is kept in build-fuzz/artifacts/.
#   bash scripts/fuzz.sh          # CI: 30 s per target
#   bash scripts/fuzz.sh 3600     # a long run: an hour per target (the corpus grows in place)
#   bash scripts/fuzz.sh 600 fuzz_nifti fuzz_study   # chosen targets
set -euo pipefail
cd "$(dirname "$0")/.."
EACH=${1:-30}
shift || true
BUILD=${SPARSE_FUZZ_BUILD_DIR:-build-fuzz}
RELEASE=${SPARSE_BUILD_DIR:-build}
DATA=../shared/data
ALL=(fuzz_scene fuzz_transfer_function fuzz_registration fuzz_raw fuzz_study fuzz_nifti fuzz_metaimage fuzz_nrrd fuzz_mesh
  fuzz_lookup_image fuzz_dicom)
TARGETS=("$@")
[ ${#TARGETS[@]} -eq 0 ] && TARGETS=("${ALL[@]}")

if [ ! -f "$BUILD/build.ninja" ]; then
  CC=clang CXX=clang++ cmake -S . -B "$BUILD" -G Ninja -DCMAKE_BUILD_TYPE=Release -DCMAKE_CXX_FLAGS_RELEASE="-O1 -g" \
    -DSPARSE_FUZZ=ON -DSPARSE_SANITIZERS=address,undefined >/dev/null
fi
cmake --build "$BUILD" -j "$(nproc)"

# --- seed corpora, from real files ---------------------------------------------------
CORPUS=$BUILD/corpus
mkdir -p "$BUILD/artifacts"
for t in "${ALL[@]}"; do mkdir -p "$CORPUS/$t"; done  # the seeds are made for every target
scans=()
for f in "$DATA"/*/*.nii.gz /usr/share/mricron/templates/*.nii.gz; do [ -f "$f" ] && scans+=("$f"); done
[ -d "$DATA" ] || echo "fuzz: $DATA is absent: seeds come from the mricron templates and the project's files only" >&2
cp examples/scenes/*.json "$CORPUS/fuzz_scene/" 2>/dev/null || true
/usr/bin/python3 - "$CORPUS" examples/scenes/*.json <<'PY'
import json, sys, os
out = os.path.join(sys.argv[1], "fuzz_transfer_function")
for path in sys.argv[2:]:
    scene = json.load(open(path))
    blocks = [scene.get("transfer_function")] + [i.get("transfer_function") for i in scene.get("fusion", {}).get("inputs", [])]
    for k, b in enumerate(x for x in blocks if x is not None):
        open(os.path.join(out, "%s_%d.json" % (os.path.basename(path), k)), "w").write(json.dumps(b))
PY
for f in "$DATA"/*/*.txt; do [ -f "$f" ] && cp "$f" "$CORPUS/fuzz_registration/"; done
printf '1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n' > "$CORPUS/fuzz_registration/identity.txt"
i=0
for f in "${scans[@]}"; do
  i=$((i + 1))
  # NIfTI: each real file's header and first voxels, plain and compressed.
  gzip -dc "$f" 2>/dev/null | head -c 4096 > "$CORPUS/fuzz_nifti/scan$i.nii" || true
  gzip -c "$CORPUS/fuzz_nifti/scan$i.nii" > "$CORPUS/fuzz_nifti/scan$i.nii.gz"
  # MetaImage, NRRD and raw: headers around 1024 voxels of the real scan's data.
  voxels=$(mktemp)
  gzip -dc "$f" 2>/dev/null | head -c 5120 | tail -c 1024 > "$voxels" || true
  { printf 'ObjectType = Image\nNDims = 3\nDimSize = 16 16 4\nElementSpacing = 1 1 2\nElementType = MET_UCHAR\nElementDataFile = LOCAL\n'; cat "$voxels"; } > "$CORPUS/fuzz_metaimage/scan$i.mha"
  { printf 'NRRD0004\ntype: uchar\ndimension: 3\nsizes: 16 16 4\nencoding: raw\n\n'; cat "$voxels"; } > "$CORPUS/fuzz_nrrd/scan$i.nrrd"
  { printf '\x10\x00\x10\x00\x04\x00\x00\x00\x00\x00\x00\x00\x00\x00\x05\x00'; cat "$voxels"; } > "$CORPUS/fuzz_raw/scan$i.raw"
  rm -f "$voxels"
  [ $i -ge 12 ] && break
done
# Whole small files for what sparse itself decodes: 4-D NIfTI-1 and NIfTI-2 (its own reader),
# NRRD in every encoding (ascii, hex, gzip, bzip2; the real scan's voxels again).
/usr/bin/python3 - "$CORPUS" <<'PY'
import bz2, gzip, os, struct, sys
corpus = sys.argv[1]
voxels = bytes((i * 37) % 251 for i in range(16 * 16 * 4))
for v in (1, 2):
    dims, size = (4, 4, 4, 3, 2), 352 if v == 1 else 544
    h = bytearray(size)
    struct.pack_into('<i', h, 0, size - 4)
    if v == 1:
        struct.pack_into('<8h', h, 40, len(dims), *dims, *[1] * (7 - len(dims)))
        struct.pack_into('<2h', h, 70, 2, 8); struct.pack_into('<8f', h, 76, 1, 1, 1, 2, 2.5, 1, 1, 1)
        struct.pack_into('<f', h, 108, size); h[123] = 10; struct.pack_into('<h', h, 254, 1)
        struct.pack_into('<12f', h, 280, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 2, 0); h[344:348] = b'n+1\0'
    else:
        h[4:12] = b'n+2\0\r\n\x1a\n'; struct.pack_into('<2h', h, 12, 2, 8)
        struct.pack_into('<8q', h, 16, len(dims), *dims, *[1] * (7 - len(dims)))
        struct.pack_into('<8d', h, 104, 1, 1, 1, 2, 2.5, 1, 1, 1); struct.pack_into('<q', h, 168, size)
        struct.pack_into('<2i', h, 344, 1, 0); struct.pack_into('<6d', h, 352, 0, 0, 0, 0, 0, 0); struct.pack_into('<i', h, 500, 10)
    data = bytes(h) + voxels[:4 * 4 * 4 * 3 * 2]
    open(os.path.join(corpus, 'fuzz_nifti', 'frames%d.nii' % v), 'wb').write(data)
    open(os.path.join(corpus, 'fuzz_nifti', 'frames%d.nii.gz' % v), 'wb').write(gzip.compress(data))
head = 'NRRD0004\ntype: uchar\ndimension: 3\nsizes: 16 16 4\nencoding: %s\n\n'
bodies = {'ascii': ' '.join(map(str, voxels)).encode(), 'hex': voxels.hex().encode(), 'gzip': gzip.compress(voxels),
          'bzip2': bz2.compress(voxels)}
for name, body in bodies.items():
    open(os.path.join(corpus, 'fuzz_nrrd', name + '.nrrd'), 'wb').write((head % name).encode() + body)
PY
# Meshes (the first byte picks the name: 0 .ply, 1 .stl, 2 .obj) and lookup images (0 PNG, 1 EXR).
/usr/bin/python3 - "$CORPUS" <<'PY'
import os, struct, sys, zlib
corpus = sys.argv[1]
def put(target, name, data): open(os.path.join(corpus, target, name), 'wb').write(data)
box = [(x, y, z) for z in (0, 10) for y in (0, 10) for x in (0, 10)]
tris = [(0, 2, 1), (1, 2, 3), (4, 5, 6), (5, 7, 6), (0, 1, 4), (1, 5, 4), (2, 6, 3), (3, 6, 7), (0, 4, 2), (2, 4, 6), (1, 3, 5), (3, 7, 5)]
ply = 'ply\nformat ascii 1.0\nelement vertex 8\nproperty float x\nproperty float y\nproperty float z\n' \
      'element face 12\nproperty list uchar int vertex_indices\nend_header\n'
ply += ''.join('%d %d %d\n' % p for p in box) + ''.join('3 %d %d %d\n' % t for t in tris)
put('fuzz_mesh', 'box.ply', b'\0' + ply.encode())
binply = b'ply\nformat binary_little_endian 1.0\nelement vertex 8\nproperty float x\nproperty float y\nproperty float z\n' \
         b'element face 12\nproperty list uchar int vertex_indices\nend_header\n'
binply += b''.join(struct.pack('<3f', *p) for p in box) + b''.join(struct.pack('<B3i', 3, *t) for t in tris)
put('fuzz_mesh', 'box_binary.ply', b'\0' + binply)
stl = b'\0' * 80 + struct.pack('<I', len(tris))
stl += b''.join(struct.pack('<12fH', 0, 0, 0, *box[t[0]], *box[t[1]], *box[t[2]], 0) for t in tris)
put('fuzz_mesh', 'box.stl', b'\1' + stl)
put('fuzz_mesh', 'box_ascii.stl', b'\1' + ('solid box\n' + ''.join('facet normal 0 0 0\nouter loop\n' + ''.join(
    'vertex %d %d %d\n' % box[i] for i in t) + 'endloop\nendfacet\n' for t in tris) + 'endsolid box\n').encode())
put('fuzz_mesh', 'box.obj', b'\2' + (''.join('v %d %d %d\n' % p for p in box) + ''.join('f %d %d %d\n' % tuple(i + 1 for i in t) for t in tris)).encode())
def png(w, h, pixel):
    rows = b''.join(b'\0' + b''.join(pixel(x, y) for x in range(w)) for y in range(h))
    chunk = lambda t, d: struct.pack('>I', len(d)) + t + d + struct.pack('>I', zlib.crc32(t + d))
    return b'\x89PNG\r\n\x1a\n' + chunk(b'IHDR', struct.pack('>2I5B', w, h, 8, 6, 0, 0, 0)) + chunk(b'IDAT', zlib.compress(rows)) + chunk(b'IEND', b'')
put('fuzz_lookup_image', 'ramp.png', b'\0' + png(16, 8, lambda x, y: bytes((16 * x, 32 * y, 128, 255 if x > 3 else 0))))
put('fuzz_lookup_image', 'claims.png', b'\0' + png(4, 4, lambda x, y: b'\0\0\0\0')[:16] + struct.pack('>2I', 20000, 20000) + png(4, 4, lambda x, y: b'\0\0\0\0')[24:])
PY
# DICOM folders: small CT series in each transfer syntax, damaged ones, GDCM's example.
/usr/bin/python3 fuzz/dicom_seeds.py "$CORPUS/fuzz_dicom"
# Studies: real scans converted by the release build, described as text.
if [ -x "$RELEASE/tools/sparse_convert" ]; then
  tmp=$(mktemp -d)
  "$RELEASE/tools/sparse_convert" -q -o "$tmp/phantom.vdb" --phantom && "$BUILD/fuzz/fuzz_describe_study" "$tmp/phantom.vdb" > "$CORPUS/fuzz_study/phantom.txt" || true
  # An EXR lookup image: a small render of the phantom.
  "$RELEASE/tools/sparse_render" -q "$tmp/phantom.vdb" --size 16x8 -o "$tmp/lut.exr" --model-store off 2>/dev/null \
    && { printf '\x01'; cat "$tmp/lut.exr"; } > "$CORPUS/fuzz_lookup_image/lut.exr" || true
  for f in "${scans[@]:0:3}"; do
    n=$(basename "$f" .nii.gz)
    "$RELEASE/tools/sparse_convert" -q -o "$tmp/$n.vdb" -i "$f" --tolerance 1 >/dev/null 2>&1 \
      && "$BUILD/fuzz/fuzz_describe_study" "$tmp/$n.vdb" > "$CORPUS/fuzz_study/$n.txt" \
      && head -c 2048 "$tmp/$n.vdb" > "$CORPUS/fuzz_study/$n.head.vdb" || true
  done
  rm -rf "$tmp"
fi

# --- runs ------------------------------------------------------------------------------
status=0
printf '%-24s %12s %10s %s\n' target executions exec/s result
for t in "${TARGETS[@]}"; do
  log="$BUILD/artifacts/$t.log"
  set +e
  "$BUILD/fuzz/$t" -max_total_time="$EACH" -max_len=8192 -rss_limit_mb=2048 -timeout=20 -print_final_stats=1 \
    -artifact_prefix="$BUILD/artifacts/$t-" "$CORPUS/$t" >"$log" 2>&1
  rc=$?
  set -e
  runs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' || echo 0)
  speed=$(grep -o 'stat::average_exec_per_sec: *[0-9]*' "$log" | grep -o '[0-9]*$' || echo 0)
  if [ $rc -eq 0 ]; then result="0 crashes"; else result="FAILED (rc $rc): see $log"; status=1; fi
  printf '%-24s %12s %10s %s\n' "$t" "${runs:-0}" "${speed:-0}" "$result"
done
exit $status
