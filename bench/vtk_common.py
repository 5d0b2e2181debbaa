"""What the VTK peers share: sparse's mr-skin preset as a VTK volume property, and an
off-screen window with the volume, the orbit of
`sparse_bench raycast` (start anterior, elevation 15 deg, up superior, 30 deg field of view,
about the volume centre; vtkNIFTIImageReader keeps the voxel axes, and the MNI files are
RAS, so anterior is +y), a headlight, and ms per frame after a first, untimed frame (which
builds VTK's caches, like sparse's setup). Debian's VTK needs an X server even off screen:
run under xvfb-run.
"""
import math
import time

import vtk


def mr_skin_property(lo, hi):
    """sparse's mr-skin preset on [lo, hi]: transparent below 12% of the range, alpha 0.5 at
    25%, 0.9 at 100%, per mm (VTK's unit distance 1, like sparse's opacity_unit_mm = 1);
    shaded with the preset's terms (ambient 0.25, diffuse 0.75, specular 0.25, power 24)."""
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
    return prop


def orbit_frames(volume, bounds, frames, size=512, png=None):
    """Render @a frames frames of the orbit; return their times in ms (and write the first,
    anterior frame to @a png if given)."""
    renderer = vtk.vtkRenderer()
    renderer.AddVolume(volume)
    renderer.SetBackground(0, 0, 0)
    window = vtk.vtkRenderWindow()
    window.SetOffScreenRendering(1)
    window.AddRenderer(renderer)
    window.SetSize(size, size)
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

    window.Render()
    times = []
    for i in range(frames):
        if i:
            camera.Azimuth(360.0 / frames)
        renderer.ResetCameraClippingRange()
        t0 = time.perf_counter()
        window.Render()
        times.append(1000.0 * (time.perf_counter() - t0))
        if png and i == 0:
            w2i = vtk.vtkWindowToImageFilter()
            w2i.SetInput(window)
            w2i.Update()
            writer = vtk.vtkPNGWriter()
            writer.SetFileName(png)
            writer.SetInputConnection(w2i.GetOutputPort())
            writer.Write()
    return times, window
