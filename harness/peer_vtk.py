#!/usr/bin/env python3
"""VTK's CPU ray caster as a peer of vplane's renderers (`vplane peer`).

A long-lived worker started by harness/cmd_peer.cpp under `xvfb-run -a`: one
JSON request per line on stdin, one JSON reply per line on stdout (nothing
else is written to stdout; VTK's own messages go to stderr). Requests:

  {"cmd": "load", "raw": PATH, "dims": [X, Y, Z], "spacing": [SX, SY, SZ],
   "threads": N, "sample_distance": D, "unit_distance": U,
   "shading": {"enabled": B, "ambient": A, "diffuse": D, "specular": S,
               "shininess": P},
   "tf": [CLASS, ...]}
      reads X*Y*Z little-endian float32 values (x fastest), sets up one
      window, renderer, mapper and volume for the whole run, and renders once
      (untimed) so that the pipeline exists.  CLASS is
      {"lo": L, "hi": H, "colour": [R, G, B], "opacity": [[V, O], ...]}:
      opacity per unit distance U (world units), already scaled by any edit.
  {"cmd": "render", "tf": [CLASS, ...] or null, "cold": B, "out": PATH or null}
      sets the transfer function (when given), marks the volume modified
      when `cold` (the mapper recomputes its normals and tables, as on the
      first render of a volume), times Render(), and writes the window as an
      RGB PNG to PATH when given (as VTK shows it: +x on the left).
      Reply {"ok": true, "seconds": T}.
  {"cmd": "quit"}

Any failure replies {"ok": false, "error": "..."} on one line.
"""

import json
import os
import sys
import time


REPLIES = None  # the original stdout; fd 1 itself goes to stderr, so that
                # nothing VTK prints can be taken for a reply


def reply(obj):
    REPLIES.write(json.dumps(obj) + "\n")
    REPLIES.flush()


class Peer:
    def __init__(self):
        import vtk  # noqa: F401  (imported here so that a missing VTK is an error reply)
        from vtk.util import numpy_support  # noqa: F401
        self.vtk = vtk
        self.window = None

    def functions(self, classes):
        """Opacity and colour functions of vplane's classes: each class's ramp
        held at its end values over [lo, hi), a jump of 1e-3 in value between
        classes, zero outside every class; colour constant over each class."""
        vtk = self.vtk
        jump = 1e-3
        opacity = vtk.vtkPiecewiseFunction()
        colour = vtk.vtkColorTransferFunction()
        opacity.ClampingOn()
        colour.ClampingOn()
        pts = []  # (value, opacity)
        cols = []  # (value, r, g, b)
        classes = sorted(classes, key=lambda c: c["lo"])
        prev_hi = None
        for c in classes:
            lo, hi = float(c["lo"]), float(c["hi"])
            ramp = [(float(v), float(o)) for v, o in c["opacity"]]
            first, last = ramp[0][1], ramp[-1][1]
            if prev_hi is None or lo > prev_hi:
                if prev_hi is not None:
                    pts.append((prev_hi, 0.0))
                pts.append((lo - jump, 0.0))
            pts.append((lo, first))
            for v, o in ramp:
                if lo < v < hi - jump:
                    pts.append((v, o))
            pts.append((hi - jump, last))
            r, g, b = (float(x) for x in c["colour"])
            cols.append((lo, r, g, b))
            cols.append((hi - jump, r, g, b))
            prev_hi = hi
        if prev_hi is not None:
            pts.append((prev_hi, 0.0))
        for v, o in pts:
            opacity.AddPoint(v, min(1.0, max(0.0, o)))
        for v, r, g, b in cols:
            colour.AddRGBPoint(v, r, g, b)
        return opacity, colour

    def set_tf(self, classes):
        opacity, colour = self.functions(classes)
        self.prop.SetScalarOpacity(opacity)
        self.prop.SetColor(colour)
        self.prop.SetScalarOpacityUnitDistance(self.unit_distance)

    def load(self, req):
        vtk = self.vtk
        import numpy as np
        from vtk.util import numpy_support
        if self.window is not None:
            raise RuntimeError("load: already loaded (one window per run)")
        nx, ny, nz = (int(v) for v in req["dims"])
        sx, sy, sz = (float(v) for v in req["spacing"])
        values = np.fromfile(req["raw"], dtype="<f4")
        if values.size != nx * ny * nz:
            raise RuntimeError("load: %s holds %d values, not %d" % (req["raw"], values.size, nx * ny * nz))
        vtk.vtkMultiThreader.SetGlobalMaximumNumberOfThreads(int(req["threads"]))
        image = vtk.vtkImageData()
        image.SetDimensions(nx, ny, nz)
        image.SetSpacing(sx, sy, sz)
        # vplane's voxel i has its centre at (i + 0.5) * spacing, and so have
        # VTK's across the rays. Along the rays (z) VTK's samples fall half a
        # step from where vplane's do unless the volume starts at z = 0:
        # measured on the sloth, rmse 0.035 against 0.050 (shaded) and 0.049
        # against 0.070 (unshaded) with the z origin at half a spacing; every
        # other offset tried was worse.
        origin = req.get("origin", [0.5 * sx, 0.5 * sy, 0.0])
        image.SetOrigin(*(float(v) for v in origin))
        self.array = numpy_support.numpy_to_vtk(values, deep=1, array_type=vtk.VTK_FLOAT)
        self.array.SetName("values")
        image.GetPointData().SetScalars(self.array)
        self.image = image

        mapper = vtk.vtkFixedPointVolumeRayCastMapper()
        mapper.SetInputData(image)
        d = float(req["sample_distance"])
        mapper.AutoAdjustSampleDistancesOff()
        mapper.LockSampleDistanceToInputSpacingOff()
        mapper.SetSampleDistance(d)
        mapper.SetInteractiveSampleDistance(d)
        mapper.SetImageSampleDistance(1.0)
        mapper.SetMinimumImageSampleDistance(1.0)
        mapper.SetMaximumImageSampleDistance(1.0)
        mapper.IntermixIntersectingGeometryOff()
        mapper.SetNumberOfThreads(int(req["threads"]))
        self.mapper = mapper

        self.unit_distance = float(req["unit_distance"])
        prop = vtk.vtkVolumeProperty()
        prop.SetInterpolationTypeToLinear()
        sh = req["shading"]
        if sh["enabled"]:
            prop.ShadeOn()
        else:
            prop.ShadeOff()
        prop.SetAmbient(float(sh["ambient"]))
        prop.SetDiffuse(float(sh["diffuse"]))
        prop.SetSpecular(float(sh["specular"]))
        prop.SetSpecularPower(float(sh["shininess"]))
        self.prop = prop
        self.set_tf(req["tf"])

        volume = vtk.vtkVolume()
        volume.SetMapper(mapper)
        volume.SetProperty(prop)

        ren = vtk.vtkRenderer()
        ren.SetBackground(0.0, 0.0, 0.0)
        ren.AddVolume(volume)
        # The default headlight has no ambient colour, so the property's
        # ambient term would do nothing: a headlight with white ambient,
        # diffuse and specular, as vplane's Blinn-Phong headlight.
        ren.AutomaticLightCreationOff()
        ren.RemoveAllLights()
        light = vtk.vtkLight()
        light.SetLightTypeToHeadlight()
        light.SetAmbientColor(1.0, 1.0, 1.0)
        light.SetDiffuseColor(1.0, 1.0, 1.0)
        light.SetSpecularColor(1.0, 1.0, 1.0)
        light.SetIntensity(1.0)
        ren.AddLight(light)
        ren.TwoSidedLightingOn()

        # vplane's ortho-z: parallel rays along +z, +y up, one pixel per
        # voxel column (x and y spacing equal; the caller checks).
        cam = ren.GetActiveCamera()
        cam.ParallelProjectionOn()
        cx, cy, cz = 0.5 * nx * sx, 0.5 * ny * sy, 0.5 * nz * sz
        cam.SetFocalPoint(cx, cy, cz)
        cam.SetPosition(cx, cy, cz - (nz * sz + 10.0 * max(sx, sy, sz)))
        cam.SetViewUp(0.0, 1.0, 0.0)
        cam.SetParallelScale(0.5 * ny * sy)
        cam.SetClippingRange(1e-3 * sz, 2.0 * nz * sz + 20.0 * max(sx, sy, sz))

        window = vtk.vtkRenderWindow()
        window.SetSize(nx, ny)
        window.SetMultiSamples(0)
        window.OffScreenRenderingOn()
        window.AddRenderer(ren)
        self.ren, self.window, self.volume = ren, window, volume

        self.grab = vtk.vtkWindowToImageFilter()
        self.grab.SetInput(window)
        self.grab.SetInputBufferTypeToRGB()
        self.grab.ReadFrontBufferOff()
        self.writer = vtk.vtkPNGWriter()
        self.writer.SetInputConnection(self.grab.GetOutputPort())

        t0 = time.perf_counter()
        window.Render()
        first = time.perf_counter() - t0
        w, h = window.GetSize()
        if (w, h) != (nx, ny):
            raise RuntimeError("load: the window is %dx%d, not %dx%d" % (w, h, nx, ny))
        return {"ok": True, "vtk": vtk.vtkVersion.GetVTKVersion(), "first_seconds": first,
                "threads": mapper.GetNumberOfThreads()}

    def render(self, req):
        if self.window is None:
            raise RuntimeError("render: nothing loaded")
        t0 = time.perf_counter()
        if req.get("tf") is not None:
            self.set_tf(req["tf"])
        if req.get("cold"):
            self.array.Modified()
            self.image.Modified()
        self.window.Render()
        seconds = time.perf_counter() - t0
        out = req.get("out")
        if out:
            self.grab.Modified()
            self.writer.SetFileName(out)
            self.writer.Write()
        return {"ok": True, "seconds": seconds}


def main():
    global REPLIES
    REPLIES = os.fdopen(os.dup(1), "w")
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    peer = None
    for line in sys.stdin:
        line = line.strip()
        if not line:
            continue
        try:
            req = json.loads(line)
            cmd = req.get("cmd")
            if cmd == "quit":
                reply({"ok": True})
                return 0
            if peer is None:
                peer = Peer()
            if cmd == "load":
                reply(peer.load(req))
            elif cmd == "render":
                reply(peer.render(req))
            else:
                reply({"ok": False, "error": "unknown request %r" % cmd})
        except Exception as e:  # one line back, whatever went wrong
            reply({"ok": False, "error": "%s: %s" % (type(e).__name__, e)})
    return 0


if __name__ == "__main__":
    sys.exit(main())
