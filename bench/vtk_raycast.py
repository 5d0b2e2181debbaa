#!/usr/bin/python3
"""VTK's CPU fixed-point raycaster on the same workload as `sparse_bench raycast`.

Colin27 T1 (ch2.nii.gz), 512x512, sample distance 0.5 mm (= 0.5 voxel), one light, shading
on (ambient 0.25, diffuse 0.75, specular 0.25, power 24: the mr-skin preset's terms), the
mr-skin opacity ramp, a 12-frame orbit about the volume centre. Prints ms per frame.
Run under xvfb-run (see vtk_orbit.py).
"""
import json
import statistics
import sys

import vtk

from vtk_orbit import orbit_frames

path = sys.argv[1] if len(sys.argv) > 1 else "/usr/share/mricron/templates/ch2.nii.gz"
frames = int(sys.argv[2]) if len(sys.argv) > 2 else 12
size = 512

reader = vtk.vtkNIFTIImageReader()
reader.SetFileName(path)
reader.Update()
lo, hi = reader.GetOutput().GetScalarRange()

# mr-skin preset of sparse: transparent below 12% of the range, alpha 0.5 at 25%, 0.9 at 100%.
# VTK's scalar opacity is per unit distance (1 mm here), like sparse's opacity_unit_mm = 1.
otf = vtk.vtkPiecewiseFunction()
otf.AddPoint(lo + 0.12 * (hi - lo), 0.0)
otf.AddPoint(lo + 0.25 * (hi - lo), 0.5)
otf.AddPoint(hi, 0.9)
ctf = vtk.vtkColorTransferFunction()
ctf.AddRGBPoint(lo + 0.12 * (hi - lo), 0.85, 0.65, 0.55)
ctf.AddRGBPoint(lo + 0.25 * (hi - lo), 0.9, 0.7, 0.6)
ctf.AddRGBPoint(hi, 0.95, 0.85, 0.8)

prop = vtk.vtkVolumeProperty()
prop.SetScalarOpacity(otf)
prop.SetColor(ctf)
prop.SetInterpolationTypeToLinear()
prop.ShadeOn()
prop.SetAmbient(0.25)
prop.SetDiffuse(0.75)
prop.SetSpecular(0.25)
prop.SetSpecularPower(24)
prop.SetScalarOpacityUnitDistance(1.0)

mapper = vtk.vtkFixedPointVolumeRayCastMapper()
mapper.SetInputConnection(reader.GetOutputPort())
mapper.SetSampleDistance(0.5)
mapper.SetInteractiveSampleDistance(0.5)
mapper.SetAutoAdjustSampleDistances(0)
mapper.SetNumberOfThreads(int(sys.argv[3]) if len(sys.argv) > 3 else 2)

volume = vtk.vtkVolume()
volume.SetMapper(mapper)
volume.SetProperty(prop)

times, _ = orbit_frames(volume, reader.GetOutput().GetBounds(), frames, size,
                        sys.argv[4] if len(sys.argv) > 4 else None)
print(json.dumps({"renderer": "VTK vtkFixedPointVolumeRayCastMapper", "frames": frames,
                  "min_ms": round(min(times), 2), "median_ms": round(statistics.median(times), 2)}))
