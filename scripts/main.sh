#!/usr/bin/env bash
# The main job on a fresh Debian 12 machine: install what is missing, build, convert the
# Colin27 T1 MRI and the AAL and JHU-WhiteMatter-2mm label atlases (Debian mricron-data)
# into one study with the AAL hippocampi as a surface, print its summary, render the T1 and
# the AAL labels to PNG, T1 + AAL fused in every fusion mode, and the hippocampi inside the T1.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
bash scripts/build.sh
BUILD_DIR=${SPARSE_BUILD_DIR:-build}
T=/usr/share/mricron/templates
mkdir -p out
"$BUILD_DIR/tools/sparse_convert" --force -o out/mni_study.vdb \
  -i "$T/ch2.nii.gz" --name T1 --kind MR \
  -i "$T/aal.nii.gz" --name AAL --kind label --surface-from-label 37,38 --surface-name Hippocampus \
  -i "$T/JHU-WhiteMatter-labels-2mm.nii.gz" --name JHU --kind label
echo
"$BUILD_DIR/tools/sparse_info" out/mni_study.vdb
echo
"$BUILD_DIR/tools/sparse_render" --force -v out/mni_study.vdb -m T1 -o out/colin27_t1.png
"$BUILD_DIR/tools/sparse_render" --force -v out/mni_study.vdb -m AAL --azimuth 120 --elevation 30 -o out/aal_labels.png
# The fusion modes on T1 + AAL (examples/scenes/t1_aal_fusion.json), one image per mode.
for mode in pf pgf mf sf cf image; do
  "$BUILD_DIR/tools/sparse_render" --force -q out/mni_study.vdb -s examples/scenes/t1_aal_fusion.json \
    --fusion "$mode" -o "out/fusion_$mode.png"
done
echo "wrote out/fusion_{pf,pgf,mf,sf,cf,image}.png"
"$BUILD_DIR/tools/sparse_render" --force -v out/mni_study.vdb -s examples/scenes/colin27_hippocampus_surface.json \
  -o out/hippocampus_surface.png
