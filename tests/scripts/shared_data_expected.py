#!/usr/bin/python3
"""Print the expected numbers used by tests/libsparse/TestSharedData.cc.

Independent of sparse: reads the files with nibabel (Debian python3-nibabel), converts
the sform/qform affine (RAS) to LPS, and sums the voxels after scl_slope/scl_inter.
Not run by CI; rerun by hand if a file or the test list changes.
"""
import sys
import numpy as np
import nibabel as nib

FILES = {
    "ch2": "/usr/share/mricron/templates/ch2.nii.gz",
    "harvard_oxford": "/usr/share/mricron/templates/HarvardOxford-cort-maxprob-thr0-1mm.nii.gz",
    "jhu2": "/usr/share/mricron/templates/JHU-WhiteMatter-labels-2mm.nii.gz",
    "spect": "mni_pet_spect_fmri/spm12_OldNorm_SPECT.nii.gz",
    "neuromorpho": "mni_pet_spect_fmri/spm12_labels_Neuromorphometrics.nii.gz",
    "pet": "mni_pet_spect_fmri/spm12_OldNorm_PET.nii.gz",
    "chris_pd": "chris_mr_mra/chris_PD.nii.gz",
    "ct_pitch": "ct_head_pitch/CT_pitch.nii.gz",
    "porcine_ct_ds2": "mridir_porcine_ct_mr/ct_ds2.nii.gz",
    "porcine_mr": "mridir_porcine_ct_mr/mr_T2.nii.gz",
}
root = sys.argv[1] if len(sys.argv) > 1 else "../shared/data"
F = np.diag([-1.0, -1.0, 1.0, 1.0])
for key, rel in FILES.items():
    path = rel if rel.startswith("/") else f"{root}/{rel}"
    img = nib.load(path)
    data = np.asarray(img.dataobj, dtype=np.float64)
    a = F @ img.affine
    print(f"{key}: dims {img.shape[:3]} zooms {tuple(float(z) for z in img.header.get_zooms()[:3])}")
    print("  lps affine rows:", ", ".join("{%s}" % ", ".join(f"{v:.6f}" for v in row) for row in a[:3]))
    print(f"  sum {data.sum():.6f} min {data.min():.6f} max {data.max():.6f} nonzero {np.count_nonzero(data)}")
