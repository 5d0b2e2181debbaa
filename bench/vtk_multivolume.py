#!/usr/bin/python3
"""VTK's multi-volume path on T1 + AAL: vtkMultiVolume with vtkGPUVolumeRayCastMapper (the
only mapper VTK has that renders several volumes in one ray pass), here on Mesa's llvmpipe
(software OpenGL) under Xvfb. 512x512, sample distance 0.5 mm, shading on, the same orbit
as `sparse_bench raycast`. Prints ms per frame as JSON.

  xvfb-run -a bench/vtk_multivolume.py T1.nii.gz LABELS.nii.gz [frames] [out.png]
"""
import json
import statistics
import sys

import vtk

from vtk_common import mr_skin_property, orbit_frames

t1_path, label_path = sys.argv[1], sys.argv[2]
frames = int(sys.argv[3]) if len(sys.argv) > 3 else 6
size = 512


def reader_of(path):
    r = vtk.vtkNIFTIImageReader()
    r.SetFileName(path)
    r.Update()
    return r


t1, labels = reader_of(t1_path), reader_of(label_path)
lo, hi = t1.GetOutput().GetScalarRange()

# T1: sparse's mr-skin preset; labels: every id 0.5 opaque with a colour by id.
p1 = mr_skin_property(lo, hi)

lotf = vtk.vtkPiecewiseFunction()
lotf.AddPoint(0.0, 0.0)
lotf.AddPoint(0.5, 0.5)
lotf.AddPoint(200.0, 0.5)
lctf = vtk.vtkColorTransferFunction()
for i in range(1, 117):
    lctf.AddRGBPoint(i, (i * 37 % 100) / 100.0, (i * 61 % 100) / 100.0, (i * 83 % 100) / 100.0)
p2 = vtk.vtkVolumeProperty()
p2.SetScalarOpacity(lotf)
p2.SetColor(lctf)
p2.SetInterpolationTypeToNearest()
p2.ShadeOn()
p2.SetScalarOpacityUnitDistance(1.0)

mapper = vtk.vtkGPUVolumeRayCastMapper()
mapper.SetInputConnection(0, t1.GetOutputPort())
mapper.SetInputConnection(1, labels.GetOutputPort())
mapper.SetSampleDistance(0.5)
mapper.SetAutoAdjustSampleDistances(0)
mapper.SetUseJittering(0)

v1, v2 = vtk.vtkVolume(), vtk.vtkVolume()
v1.SetProperty(p1)
v2.SetProperty(p2)
multi = vtk.vtkMultiVolume()
multi.SetMapper(mapper)
multi.SetVolume(v1, 0)
multi.SetVolume(v2, 1)

times, window = orbit_frames(multi, t1.GetOutput().GetBounds(), frames, size,
                             sys.argv[4] if len(sys.argv) > 4 else None)
gl = window.ReportCapabilities().splitlines()
print(json.dumps({"renderer": "VTK vtkMultiVolume + vtkGPUVolumeRayCastMapper", "frames": frames,
                  "min_ms": round(min(times), 2), "median_ms": round(statistics.median(times), 2),
                  "gl": " / ".join(l.strip() for l in gl if "OpenGL renderer" in l or "OpenGL version" in l)}))
