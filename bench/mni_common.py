"""What the benchmarks on the MNI study share: its inputs and fusion modes, building the study
(Colin27 T1 and AAL from Debian's mricron-data, the SPM SPECT template from ../shared/data),
running the tools, and comparing 8-bit images."""
import math
import os
import subprocess
import sys

import OpenImageIO as oiio

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
T = "/usr/share/mricron/templates"
SPECT = os.path.join(ROOT, "..", "shared", "data", "mni_pet_spect_fmri", "spm12_OldNorm_SPECT.nii.gz")
INPUTS = [
    {"modality": "T1", "transfer_function": {"preset": "mr-skin"}},
    {"modality": "AAL", "transfer_function": {"palette": 0.5}},
    {"modality": "SPECT", "transfer_function": {"preset": "hot-metal"}},
]
MODES = ["pf", "pgf", "mf", "sf", "cf"]


def run(cmd):
    return subprocess.run(cmd, check=True, capture_output=True, text=True).stdout


def read(path):
    image = oiio.ImageInput.open(path)
    pixels = image.read_image("float")
    image.close()
    return pixels[..., :3]


def psnr(a, b, mask=None):
    d = (a - b) ** 2
    mse = d.mean() if mask is None else d[mask].mean()
    return math.inf if mse == 0 else 10.0 * math.log10(1.0 / mse)


def mni_study(build, tmp, given=None):
    """The MNI study T1 + AAL + SPECT: @a given, or converted into @a tmp (exits, saying so,
    without ../shared/data)."""
    if given:
        return given
    if not os.path.exists(SPECT):
        sys.exit(f"skipped: {SPECT} not found (../shared/data is needed)")
    study = f"{tmp}/mni3.vdb"
    run([f"{build}/tools/sparse_convert", "-q", "-o", study,
         "-i", f"{T}/ch2.nii.gz", "--name", "T1", "--kind", "MR",
         "-i", f"{T}/aal.nii.gz", "--name", "AAL", "--kind", "label",
         "-i", SPECT, "--name", "SPECT", "--kind", "SPECT"])
    return study
