#!/usr/bin/python3
"""VTK's CPU fixed-point raycaster on the same workload as `sparse_bench raycast`.

Colin27 T1 (ch2.nii.gz), 512x512, sample distance 0.5 mm (= 0.5 voxel), one light, shading
on (ambient 0.25, diffuse 0.75, specular 0.25, power 24: the mr-skin preset's terms), the
mr-skin opacity ramp, a 12-frame orbit about the volume centre. Prints ms per frame.
Debian's VTK needs an X server even off screen: run under xvfb-run.
"""
import json
import math
import statistics
import sys
import time

import vtk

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

renderer = vtk.vtkRenderer()
renderer.AddVolume(volume)
renderer.SetBackground(0, 0, 0)
window = vtk.vtkRenderWindow()
window.SetOffScreenRendering(1)
window.AddRenderer(renderer)
window.SetSize(size, size)
# The same orbit as sparse_bench: start anterior, elevation 15 deg, up superior, 30 deg field
# of view, about the volume centre. vtkNIFTIImageReader keeps the voxel axes (ch2 is RAS, so
# anterior is +y here).
bounds = reader.GetOutput().GetBounds()
centre = [(bounds[0] + bounds[1]) / 2, (bounds[2] + bounds[3]) / 2, (bounds[4] + bounds[5]) / 2]
radius = 0.5 * ((bounds[1] - bounds[0]) ** 2 + (bounds[3] - bounds[2]) ** 2 + (bounds[5] - bounds[4]) ** 2) ** 0.5
distance = radius / math.sin(math.radians(15.0)) * 1.05
camera = renderer.GetActiveCamera()
camera.SetViewAngle(30)
camera.SetFocalPoint(*centre)
camera.SetPosition(centre[0], centre[1] + distance, centre[2])
camera.SetViewUp(0, 0, 1)
camera.Elevation(15)
camera.OrthogonalizeViewUp()
renderer.ResetCameraClippingRange()
light = vtk.vtkLight()
light.SetLightTypeToHeadlight()
renderer.AddLight(light)

window.Render()  # first frame: builds gradients and caches, like sparse's setup
times = []
for i in range(frames):
    if i:
        camera.Azimuth(360.0 / frames)
    renderer.ResetCameraClippingRange()
    t0 = time.perf_counter()
    window.Render()
    times.append(1000.0 * (time.perf_counter() - t0))
if len(sys.argv) > 4:
    w2i = vtk.vtkWindowToImageFilter()
    w2i.SetInput(window)
    w2i.Update()
    png = vtk.vtkPNGWriter()
    png.SetFileName(sys.argv[4])
    png.SetInputConnection(w2i.GetOutputPort())
    png.Write()
print(json.dumps({"renderer": "VTK vtkFixedPointVolumeRayCastMapper", "frames": frames,
                  "min_ms": round(min(times), 2), "median_ms": round(statistics.median(times), 2)}))
