#!/usr/bin/python3
"""VTK's CPU fixed-point raycaster on the same workload as `sparse_bench raycast`.

Colin27 T1 (ch2.nii.gz), 512x512, sample distance 0.5 mm (= 0.5 voxel), one light, shading
on (ambient 0.25, diffuse 0.75, specular 0.25, power 24: the mr-skin preset's terms), the
mr-skin opacity ramp, a 12-frame orbit about the volume centre. Prints ms per frame.
Run under xvfb-run (see vtk_common.py).
"""
import json
import statistics
import sys

import vtk

from vtk_common import mr_skin_property, orbit_frames

path = sys.argv[1] if len(sys.argv) > 1 else "/usr/share/mricron/templates/ch2.nii.gz"
frames = int(sys.argv[2]) if len(sys.argv) > 2 else 12
size = 512

reader = vtk.vtkNIFTIImageReader()
reader.SetFileName(path)
reader.Update()
lo, hi = reader.GetOutput().GetScalarRange()

prop = mr_skin_property(lo, hi)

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
