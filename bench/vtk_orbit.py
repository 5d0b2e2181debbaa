"""What the VTK peers share: an off-screen window with the volume, the orbit of
`sparse_bench raycast` (start anterior, elevation 15 deg, up superior, 30 deg field of view,
about the volume centre; vtkNIFTIImageReader keeps the voxel axes, and the MNI files are
RAS, so anterior is +y), a headlight, and ms per frame after a first, untimed frame (which
builds VTK's caches, like sparse's setup). Debian's VTK needs an X server even off screen:
run under xvfb-run.
"""
import math
import time

import vtk


def orbit_frames(volume, bounds, frames, size=512, png=None):
    """Render @a frames frames of the orbit; return their times in ms (and write the last
    frame to @a png if given)."""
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
    if png:
        w2i = vtk.vtkWindowToImageFilter()
        w2i.SetInput(window)
        w2i.Update()
        writer = vtk.vtkPNGWriter()
        writer.SetFileName(png)
        writer.SetInputConnection(w2i.GetOutputPort())
        writer.Write()
    return times, window
