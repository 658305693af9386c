# SPDX-License-Identifier: GPL-3.0-or-later
"""VTK's unstructured-grid volume renderers as a peer for tetvol's benchmark.

``render_vtk(points, tets, values, camera_json, width, height, tf_points,
method)`` renders tetvol's scene with one of VTK's tetrahedral volume
renderers and returns premultiplied linear RGBA in tetvol's row order, the
time of the first ``Render()`` and of ``repeats`` steady frames, and notes on
every convention that could not be made to match. The module needs only
``vtk`` and ``numpy`` (it does not import tetvol).

Methods: ``raycast_default`` (vtkUnstructuredGridVolumeRayCastMapper with its
own choice of integrator), ``raycast_partial``
(vtkUnstructuredGridPartialPreIntegration), ``raycast_linear``
(vtkUnstructuredGridLinearRayIntegrator), ``zsweep``
(vtkUnstructuredGridVolumeZSweepMapper) and ``projected_tetra``
(vtkProjectedTetrahedraMapper, OpenGL).

What VTK computes (read in VTK's source, tag v9.7.0.rc4; none of the files
below changed between that tag and master in 2026-08, the wheel is 9.7.2;
a bare number in parentheses is a line of the file last named)
========================================================================

Optical model of the ray integrators (Rendering/Volume/)
--------------------------------------------------------
* vtkUnstructuredGridLinearRayIntegrator.cxx: ``Initialize`` (315-360) caches
  per scalar component a piecewise-linear table at the union of the nodes of
  the colour function, of the opacity function and of the two ends of the
  data range (``GetTransferFunction`` 79-214). At each node the colour is
  ``vtkColorTransferFunction::GetColor(x)`` and the attenuation is
  ``opacity->GetValue(x) / unit_distance`` (212) with unit_distance =
  ``vtkVolumeProperty::GetScalarOpacityUnitDistance`` (351). Note that the
  loop collecting the *opacity* nodes stops at the node equal to
  ``range[0]`` (185), i.e. after the first node, so only the colour
  function's nodes are reliably split points; this module therefore gives
  both functions the same nodes. ``Integrate`` (364-511) splits every cell
  segment where the (linearly interpolated) scalar crosses a node (385-410)
  and calls ``IntegrateRay`` (532-545) per piece::

      colour += (1 - alpha) * (C_f (1 - Psi) + C_b (Psi - zeta))
      alpha  += (1 - alpha) * (1 - zeta),   zeta = exp(-L (tau_f + tau_b) / 2)

  with Psi the mean transmittance over the piece (``Psi`` 638-677, a float
  erf / Dawson fit). For C and tau linear along the piece this is exactly
  int_0^L C tau exp(-int_0^s tau) ds (integrate by parts: -int C dT =
  C_f - C_b zeta + (C_b - C_f) Psi), i.e. tetvol's model: the colour
  function is the emission chromaticity, VTK multiplies it by the
  attenuation itself, the result is premultiplied. Hence here: colour
  function = tetvol colour, opacity function = tau * u and
  ScalarOpacityUnitDistance = u (any u > 0 gives the same attenuation
  tau; u = 1/max(tau) when max(tau) > 1 keeps the opacity values <= 1, which
  the projected tetrahedra need, see below).
* vtkUnstructuredGridPartialPreIntegration.cxx / .h: the same table
  (46-184, attenuation = opacity / unit_distance at 182, same opacity-node
  loop at 156), the same splitting (366-471) and the same formula
  (``IntegrateRay``, .h 127-141), but Psi is read from a 512 x 512 table
  (.h 81) indexed by gamma = tau L / (1 + tau L) with ``vtkMath::Floor`` and
  no interpolation (.h 93-100; built in ``BuildPsiTable`` 513-535).
* vtkUnstructuredGridPreIntegration.cxx / .h is what the ray cast mapper and
  the ZSweep mapper use when no integrator is set, for point scalars with
  IndependentComponents on (vtkUnstructuredGridVolumeRayCastMapper.cxx
  224-238, vtkUnstructuredGridVolumeZSweepMapper.cxx 2575-2589): a table of
  128 x 128 x 256 RGBA entries (38-39) over (front scalar, back scalar,
  length), filled by the partial pre-integration at the smallest length and
  then incrementally (IncrementalPreIntegration = 1, 41, 261-289). The scalar
  axes span the data range (195-207), the length axis [0, MaxLength] with
  MaxLength the largest cell bounding-box diagonal (351-364); the lookup is
  nearest-entry (``GetTableEntry``, .h 164-173: ``int(x*scale+shift+0.5)``),
  so a segment shorter than MaxLength/510 reads the all-zero d = 0 row.
* IndependentComponents stays on (the default): with it off the mapper would
  pick partial pre-integration by itself and read the scalars as material
  properties. Shading is off (the integrators ignore it anyway), the
  interpolation type is linear (the unstructured mappers ignore it), both
  transfer functions clamp (the default), the colour function works in RGB
  with midpoint 0.5 / sharpness 0 (linear pieces).

Rays, pixels and image (ray cast mapper, Bunyk ray cast function)
----------------------------------------------------------------
* vtkUnstructuredGridVolumeRayCastMapper.cxx: ``AutoAdjustSampleDistances``
  (on by default, 257-268) rescales ImageSampleDistance from the last render
  time; it is turned off and ImageSampleDistance set explicitly. The image
  has int(window / ImageSampleDistance) pixels per side (275-276).
* vtkUnstructuredGridBunykRayCastFunction.cxx: vertices go to screen
  coordinates ``(ndc + 1) / 2 * n`` (746-749, projection
  ``GetProjectionTransformMatrix(aspect, 0, 1)`` 719-720) and ray (X, Y) is
  intersected at screen point (X, Y) (97-98): the *lower-left corner* of the
  pixel, not its centre. The segment lengths come from unprojecting
  ``ndc = 2X/(n-1) - 1`` (113-114), a slightly different ray (harmless
  in orthographic views, < 1e-3 relative in perspective). Boundary triangles
  with a vertex in front of the near plane are dropped (1048-1049).
* Rays are walked in batches of MaxNumberOfIntersections = 32
  (vtkUnstructuredGridVolumeRayCastIterator.cxx 13) and the mapper stops a
  ray after the batch in which alpha reaches 0.99
  (vtkUnstructuredGridVolumeRayCastMapper.cxx 538-557): an early termination
  that cannot be switched off.
* The result is stored as unsigned char with truncation,
  ``int(c * 255.0)`` clamped (322, 559-588; ZSweep: ``ColorComponentRealToByte``
  4238-4250).
* vtkOpenGLRayCastImageDisplayHelper.cxx (Rendering/VolumeOpenGL2) draws
  that RGBA8 image as a texture with *linear* filtering (125-131) on a quad
  covering the viewport whose texture coordinates run from the centre of
  texel 0 to the centre of texel n-1 (139-150), blended with
  ``GL_ONE, GL_ONE_MINUS_SRC_ALPHA`` (201-205), i.e. as premultiplied colour.
  So window pixel i shows the texture at texel position (i + 1/2)(n-1)/W:
  with one ray per pixel (n = W) the frame is a linear blend of two
  neighbouring rays (weights up to 1/2); the blend is only avoided when
  n - 1 is a multiple of 2W, i.e. with at least 2 x 2 rays per pixel.
* This module compensates the geometry exactly with ``vtkCamera``'s
  UserTransform, which ``ComputeProjectionTransform`` concatenates last, in
  clip space (vtkCamera.cxx 1060-1068): an affine map of NDC
  ``g = s d + t`` per axis with s = (n-1)/n and t = s - 1 for the Bunyk caster
  (texel j, drawn at d = 2j/(n-1) - 1, is cast at g = 2j/n - 1), and t = 0
  for ZSweep (whose texel j stands for the pixel area [j, j+1), see below;
  measured on a linear field, t = 0 gives a 2-3x smaller mean error than
  t = s - 1). Projected tetrahedra need no map (OpenGL samples pixel
  centres); a camera ``shift`` is applied to all methods through the same
  transform.
  ``pixel_mode="native"`` (default): ImageSampleDistance = 1.0, one ray per
  pixel, the display blend remains (it mixes two neighbouring rays around
  the correct pixel centre; noticeable only at silhouettes and sharp
  features). ``pixel_mode="exact"``: a square window S = max(W, H) (+1 for
  parity is handled by a half-pixel shift) with n = 2S + 1 rays per side
  (ImageSampleDistance slightly below S/(2S+1)): every output pixel is
  exactly one texel (texel 2i+1) whose ray goes through tetvol's pixel
  centre; about 4x the rays, so use it for accuracy, not for timing.
  Validated against closed-form answers: in exact mode the partial and
  linear integrators are within 1/255 of the exact image on every pixel,
  silhouettes included, so the pixel-centre and row conventions match.
* The Bunyk walk is not watertight: rays through a mesh edge come out wrong.
  Seen: a perspective view whose central image column lies in a plane
  containing a grid line (odd image width, target on a grid node): every
  pixel of that column lost 30-75 % of its alpha, in both pixel modes.
* Crash: with ``raycast_partial`` a ray lying in the plane of a mesh face
  (seen with an orthographic view along a grid axis whose pixel row fell on
  a grid plane) ends the process with SIGSEGV. The Bunyk barycentrics divide
  by the projected area of the exit face (249-262), which is 0 for an
  edge-on face; the NaN scalar reaches ``Psi`` (.h 93-100), whose
  ``Floor(NaN * 512)`` indexes far outside the table. The other integrators
  survive it (the pre-integration clamps its indices, the linear one yields
  a garbage pixel). Run each render in a child process if views can be
  degenerate.
* ZSweep: vertex screen positions are truncated to integers
  (``ProjectAndSortVertices`` 3028-3033) before scan conversion, so the mesh
  is snapped to the pixel grid (up to one pixel, half a pixel on average);
  no early termination, float accumulation, then truncation to 8 bits as
  above; displayed by the same helper. It is single-threaded.

Projected tetrahedra (vtkProjectedTetrahedraMapper.cxx,
Rendering/VolumeOpenGL2/vtkOpenGLProjectedTetrahedraMapper.cxx)
------------------------------------------------------------------
* Vertex colours and opacities are mapped once and stored as unsigned char
  with ``* 255.9999`` (vtkProjectedTetrahedraMapper.cxx 240-243): colours
  and the opacity value tau*u must lie in [0, 1] and are quantised to 8 bits
  (so tau is quantised to max(tau)/255).
* Each tetrahedron is split into 3-4 triangles around its thick vertex,
  whose colour and attenuation are the averages of the front and back
  values (880-915, 955-987) and whose thickness is ``depth /
  unit_distance`` (915, 987); the fragment shader computes
  ``1 - exp(-attenuation * thickness)`` (vtkglProjectedTetrahedraFS.glsl 18)
  with the attenuation read back as ``c[3] / 255`` (753). Colour is blended
  as ``GL_SRC_ALPHA, GL_ONE_MINUS_SRC_ALPHA`` and alpha as
  ``GL_ONE, GL_ONE_MINUS_SRC_ALPHA`` (670-671), back to front (cell-centre
  depth sort): premultiplied, exact only for constant colour and
  attenuation per tet (linear fields: averaged colour, mean attenuation).
  Rasterisation samples true pixel centres (OpenGL), so no correction is
  applied. It composites in a float framebuffer (210-221) that is blitted
  into the window's 8-bit one (rounded to nearest, where the ray casters
  truncate).
* In the first frame of a mapper the first batch of cells (the 1000
  back-most, ``SetMaxCellsReturned(1000)``) is not drawn: the vertex
  attributes are bound only ``if (this->Tris.IBO->IndexCount && ...)``
  (1031), and the index buffer is first filled after that test (1057). A
  mesh of <= 1000 tets renders nothing in its first frame. The image is
  therefore read after a later frame (one extra untimed frame if
  ``repeats == 0``).

Threads
-------
* The ray cast mapper runs ``NumberOfThreads`` threads of a
  vtkMultiThreader (vtkUnstructuredGridVolumeRayCastMapper.cxx 53, 408-412;
  default: ``sysconf(_SC_NPROCESSORS_ONLN)``, vtkMultiThreader.cxx 66-80) that
  take image rows in turn (``j % threadCount``, 501); the per-frame set-up of
  the Bunyk function (point transform, plane equations, rasterising the
  boundary faces, 369) is serial. vtkSMPTools is not used by these mappers
  (the wheel's default SMP backend is Sequential, STDThread is available).
  This module sets NumberOfThreads to the usable cores (``threads``). ZSweep
  is serial; projected tetrahedra sort on one core and rasterise in the
  OpenGL driver (Mesa llvmpipe uses its own threads).

Read-back, camera
-----------------
* The window's render framebuffer is always RGBA8
  (Rendering/OpenGL2/vtkOpenGLRenderWindow.cxx 2854-2860), so a float
  read-back (``GetRGBAPixelData`` into a vtkFloatArray, used here) returns
  exactly v/255: nothing beyond 8 bits survives for any method. The values
  are premultiplied (checked: a constant field gives colour = C * alpha).
  Row 0 of the OpenGL read-back is the bottom row; it is flipped.
* vtkCamera: ViewAngle is vertical unless UseHorizontalViewAngle (default 0,
  vtkCamera.cxx 73, used at 1108-1120); ParallelScale is half the view height
  (1089); the clipping range is set from the mesh's bounding sphere.
  Multisampling, FXAA and depth peeling are off, the background is black with
  alpha 0 and alpha bit planes on.
"""
from __future__ import annotations

import json
import math
import os
import time
from typing import Any

import numpy as np

METHODS = ("raycast_default", "raycast_partial", "raycast_linear", "zsweep", "projected_tetra")
PIXEL_MODES = ("native", "exact")


def _load_camera(camera_json) -> dict:
    if isinstance(camera_json, dict):
        return dict(camera_json)
    if hasattr(camera_json, "to_json"):
        return dict(camera_json.to_json())
    text = str(camera_json)
    if not text.lstrip().startswith("{") and os.path.exists(text):
        with open(text, encoding="utf-8") as handle:
            return json.load(handle)
    return json.loads(text)


def _camera_frame(cam: dict):
    eye = np.asarray(cam["eye"], dtype=np.float64)
    target = np.asarray(cam["target"], dtype=np.float64)
    up = np.asarray(cam["up"], dtype=np.float64)
    forward = target - eye
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    true_up = np.cross(right, forward)
    return eye, target, up, forward, right, true_up


def _make_grid(points, tets, values):
    import vtk
    from vtk.util import numpy_support as ns

    pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
    cells = np.ascontiguousarray(tets, dtype=np.int64).reshape(-1, 4)
    vals = np.ascontiguousarray(values, dtype=np.float64).reshape(-1)
    if len(vals) != len(pts):
        raise ValueError(f"values has {len(vals)} entries for {len(pts)} points")
    if cells.size and (cells.min() < 0 or cells.max() >= len(pts)):
        raise ValueError("tets refer to points that do not exist")
    vtk_points = vtk.vtkPoints()
    vtk_points.SetData(ns.numpy_to_vtk(pts, deep=True))
    if vtk.vtkIdTypeArray().GetDataTypeSize() == 8:
        id_dtype = np.int64
    else:  # pragma: no cover - 32-bit vtkIdType builds
        id_dtype = np.int32
    connectivity = ns.numpy_to_vtkIdTypeArray(cells.ravel().astype(id_dtype), deep=True)
    offsets = ns.numpy_to_vtkIdTypeArray(np.arange(0, 4 * len(cells) + 1, 4, dtype=id_dtype), deep=True)
    cell_array = vtk.vtkCellArray()
    cell_array.SetData(offsets, connectivity)
    grid = vtk.vtkUnstructuredGrid()
    grid.SetPoints(vtk_points)
    grid.SetCells(vtk.VTK_TETRA, cell_array)
    scalars = ns.numpy_to_vtk(vals, deep=True)
    scalars.SetName("value")
    grid.GetPointData().SetScalars(scalars)
    return grid, pts


def _make_property(tf_points, notes: list):
    import vtk

    tf = np.asarray(tf_points, dtype=np.float64).reshape(-1, 5)
    if len(tf) == 0:
        raise ValueError("tf_points needs at least one control point")
    tf = tf[np.argsort(tf[:, 0], kind="stable")]
    # Steps (two points at one value) cannot be stored; nudge the later one.
    xs = tf[:, 0].copy()
    span = max(float(xs[-1] - xs[0]), 1.0)
    nudged = False
    for i in range(1, len(xs)):
        if xs[i] <= xs[i - 1]:
            xs[i] = np.nextafter(xs[i - 1], np.inf) + 1e-9 * span
            nudged = True
    if nudged:
        notes.append("transfer function steps (repeated values) were turned into ramps 1e-9 of the range wide")
    tau_max = float(tf[:, 4].max())
    unit = 1.0 / tau_max if tau_max > 1.0 else 1.0
    color = vtk.vtkColorTransferFunction()
    color.SetColorSpaceToRGB()
    color.SetClamping(1)
    opacity = vtk.vtkPiecewiseFunction()
    opacity.SetClamping(1)
    for x, row in zip(xs, tf):
        color.AddRGBPoint(float(x), float(row[1]), float(row[2]), float(row[3]), 0.5, 0.0)
        opacity.AddPoint(float(x), float(row[4]) * unit, 0.5, 0.0)
    prop = vtk.vtkVolumeProperty()
    prop.SetColor(color)
    prop.SetScalarOpacity(opacity)
    prop.SetScalarOpacityUnitDistance(unit)
    prop.SetInterpolationTypeToLinear()
    prop.ShadeOff()
    prop.IndependentComponentsOn()
    return prop, tf, unit


def _user_transform(sx, tx, sy, ty):
    import vtk

    matrix = vtk.vtkMatrix4x4()
    matrix.Identity()
    matrix.SetElement(0, 0, sx)
    matrix.SetElement(0, 3, tx)
    matrix.SetElement(1, 1, sy)
    matrix.SetElement(1, 3, ty)
    transform = vtk.vtkTransform()
    transform.SetMatrix(matrix)
    return transform


def _host_busy_seconds() -> float | None:
    """Busy CPU seconds of the whole machine since boot (Linux /proc/stat), or None."""
    try:
        with open("/proc/stat", encoding="ascii") as handle:
            fields = [int(v) for v in handle.readline().split()[1:]]
        return (sum(fields[:8]) - fields[3] - fields[4]) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None


def _usable_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        return os.cpu_count() or 1


def render_vtk(points, tets, values, camera_json, width, height, tf_points, method, repeats=5, *,
               pixel_mode: str = "native", threads: int | None = None,
               frame_limit_s: float = 60.0, before_frame=None) -> dict:
    """Render tetvol's scene with one of VTK's unstructured volume renderers.

    ``points`` (N, 3), ``tets`` (M, 4), ``values`` (N,), ``camera_json`` (a
    tetvol camera as dict, JSON text or path), ``tf_points`` (K, 5) rows of
    (value, r, g, b, extinction). ``method`` is one of ``METHODS``.
    ``pixel_mode``: ``"native"`` (one ray per pixel, VTK's display resampling
    stays) or ``"exact"`` (2 x 2 rays per pixel, each output pixel is the
    single ray through tetvol's pixel centre; ray casters and ZSweep only).
    ``threads``: threads of the ray cast mapper (default: the usable cores).
    ``frame_limit_s``: a frame running longer is aborted through VTK's abort
    check and the repeats are skipped. ``before_frame(index)``, if given, is
    called (untimed) before each timed frame, e.g. to wait for an idle host.

    Returns ``{"rgba": (H, W, 4) float32 premultiplied linear RGBA, row 0 at
    the top, "first_seconds": float, "seconds": [float] * repeats, "notes":
    [str], "vtk_version": str, ...}`` or ``{"error": str, ...}``.
    """
    import vtk
    from vtk.util import numpy_support as ns

    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if pixel_mode not in PIXEL_MODES:
        raise ValueError(f"pixel_mode must be one of {PIXEL_MODES}, got {pixel_mode!r}")
    width, height, repeats = int(width), int(height), int(repeats)
    if width < 2 or height < 2:
        raise ValueError("width and height must be at least 2")
    version = vtk.vtkVersion.GetVTKVersion()
    notes: list[str] = []
    result: dict[str, Any] = {"method": method, "vtk_version": version, "notes": notes}

    cam = _load_camera(camera_json)
    projection = cam.get("projection")
    if projection not in ("perspective", "orthographic"):
        raise ValueError(f"camera projection must be perspective or orthographic, got {projection!r}")
    eye, target, up, forward, right, true_up = _camera_frame(cam)
    if "near" in cam or "far" in cam:
        notes.append("camera near/far ignored: VTK clips with planes perpendicular to the view axis, "
                     "and the Bunyk caster drops boundary faces that cross the near plane instead of clipping")

    grid, pts = _make_grid(points, tets, values)
    prop, tf, unit = _make_property(tf_points, notes)

    # tetvol's image window (plane at unit distance, or world units).
    aspect = width / height
    half_h = math.tan(math.radians(float(cam["fov_y"])) / 2) if projection == "perspective" \
        else float(cam["height"]) / 2
    half_w = half_h * aspect
    shift = cam.get("shift", (0.0, 0.0))
    size = 2 * max(half_w, half_h)
    cx, cy = float(shift[0]) * size, float(shift[1]) * size
    pixel = 2 * half_h / height  # pixel pitch, same in x and y

    is_raycast = method.startswith("raycast")
    exact = pixel_mode == "exact" and method != "projected_tetra"
    if pixel_mode == "exact" and method == "projected_tetra":
        notes.append("pixel_mode 'exact' has no effect on projected_tetra (OpenGL samples pixel centres)")
    if exact:
        win_w = win_h = max(width, height)
        crop_x, crop_y = (win_w - width) // 2, (win_h - height) // 2
        # Window pixel crop+i must have output pixel i's centre: move the window centre.
        cx += ((win_w - width) / 2 - crop_x) * pixel
        cy -= ((win_h - height) / 2 - crop_y) * pixel  # rows count downwards
        n_rays = 2 * win_w + 1
        sample_distance = float(np.float32(win_w / (n_rays + 0.25)))
        if int(np.float32(win_w) / np.float32(sample_distance)) != n_rays:  # pragma: no cover
            raise RuntimeError("could not choose an ImageSampleDistance for exact pixel mode")
        n_x = n_y = n_rays
    else:
        win_w, win_h, crop_x, crop_y = width, height, 0, 0
        sample_distance = 1.0
        n_x, n_y = width, height
    win_half_h = half_h * win_h / height
    win_half_w = win_half_h * win_w / win_h

    # --- mapper -----------------------------------------------------------
    if is_raycast:
        mapper = vtk.vtkUnstructuredGridVolumeRayCastMapper()
        if method == "raycast_partial":
            mapper.SetRayIntegrator(vtk.vtkUnstructuredGridPartialPreIntegration())
        elif method == "raycast_linear":
            mapper.SetRayIntegrator(vtk.vtkUnstructuredGridLinearRayIntegrator())
        mapper.AutoAdjustSampleDistancesOff()
        mapper.SetImageSampleDistance(sample_distance)
        mapper.IntermixIntersectingGeometryOff()
        n_threads = int(threads) if threads else _usable_cores()
        mapper.SetNumberOfThreads(n_threads)
        result["threads"] = n_threads
    elif method == "zsweep":
        mapper = vtk.vtkUnstructuredGridVolumeZSweepMapper()
        mapper.AutoAdjustSampleDistancesOff()
        mapper.SetImageSampleDistance(sample_distance)
        mapper.IntermixIntersectingGeometryOff()
        result["threads"] = 1
    else:
        mapper = vtk.vtkProjectedTetrahedraMapper()
        result["threads"] = "OpenGL driver"
    mapper.SetInputData(grid)
    mapper.SetScalarModeToUsePointData()
    volume = vtk.vtkVolume()
    volume.SetMapper(mapper)
    volume.SetProperty(prop)

    # --- window -----------------------------------------------------------
    window = vtk.vtkRenderWindow()
    window.SetOffScreenRendering(1)
    window.SetMultiSamples(0)
    window.SetAlphaBitPlanes(1)
    window.SetSize(win_w, win_h)
    renderer = vtk.vtkRenderer()
    renderer.SetBackground(0.0, 0.0, 0.0)
    renderer.SetBackgroundAlpha(0.0)
    renderer.UseDepthPeelingOff()
    renderer.UseFXAAOff()
    renderer.GradientBackgroundOff()
    window.AddRenderer(renderer)
    renderer.AddVolume(volume)
    result["render_window"] = window.GetClassName()

    camera = renderer.GetActiveCamera()
    camera.SetPosition(*eye)
    camera.SetFocalPoint(*target)
    camera.SetViewUp(*up)
    camera.UseHorizontalViewAngleOff()
    if projection == "perspective":
        camera.ParallelProjectionOff()
        camera.SetViewAngle(math.degrees(2 * math.atan(win_half_h)))
    else:
        camera.ParallelProjectionOn()
        camera.SetParallelScale(win_half_h)
    # Clipping range from the bounding sphere of the mesh.
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre, radius = (lo + hi) / 2, max(float(np.linalg.norm(hi - lo)) / 2, 1e-12)
    depth = float(np.dot(centre - eye, forward))
    near, far = depth - 1.02 * radius, depth + 1.02 * radius
    if far <= 0:
        return {**result, "error": "the mesh is behind the camera"}
    floor = 1e-4 * far if projection == "perspective" else 0.0
    if near < floor:
        if float(np.min((pts - eye) @ forward)) < floor:
            notes.append("part of the mesh lies behind the eye (near plane): VTK does not clip tets there "
                         "(the Bunyk caster drops such boundary faces)")
        near = floor
    camera.SetClippingRange(near, far)

    # NDC correction (see the module docstring): true NDC d -> VTK NDC g = s*d + t.
    off_x, off_y = cx / win_half_w, cy / win_half_h  # tetvol window centre in VTK's NDC
    if method == "projected_tetra":
        s_x = s_y = 1.0
        t_x = t_y = 0.0
    else:
        s_x, s_y = (n_x - 1) / n_x, (n_y - 1) / n_y
        t_x, t_y = (s_x - 1, s_y - 1) if is_raycast else (0.0, 0.0)
    if (s_x, s_y, t_x, t_y, off_x, off_y) != (1.0, 1.0, 0.0, 0.0, 0.0, 0.0):
        camera.SetUserTransform(_user_transform(s_x, t_x - s_x * off_x, s_y, t_y - s_y * off_y))
    result.update(pixel_mode=pixel_mode if method != "projected_tetra" else "opengl",
                  window_size=(win_w, win_h), rays=(n_x, n_y), image_sample_distance=sample_distance,
                  ndc_map={"s": (s_x, s_y), "t": (t_x, t_y), "shift": (off_x, off_y)},
                  opacity_unit_distance=unit)

    # Create the OpenGL context outside the timings.
    volume.VisibilityOff()
    window.Render()
    volume.VisibilityOn()
    if method == "projected_tetra":
        try:
            supported = bool(mapper.IsSupported(window))
        except Exception as error:  # pragma: no cover - depends on the driver
            return {**result, "error": f"vtkProjectedTetrahedraMapper.IsSupported failed: {error}"}
        if not supported:
            return {**result, "error": "vtkProjectedTetrahedraMapper is not supported by this OpenGL context"}
        result["opengl"] = next((line.split(":", 1)[1].strip() for line in window.ReportCapabilities().splitlines()
                                 if "renderer string" in line.lower()), "unknown")

    # Abort a frame that runs past frame_limit_s (VTK polls AbortCheckEvent).
    clock = {"start": None}

    def on_abort_check(caller, _event):
        if clock["start"] is not None and time.perf_counter() - clock["start"] > frame_limit_s:
            caller.SetAbortRender(1)

    window.AddObserver("AbortCheckEvent", on_abort_check)

    cpu_seconds: list[float] = []
    host_busy: list[float | None] = []

    def timed_render() -> float:
        if before_frame is not None:
            before_frame(len(cpu_seconds))
        busy = _host_busy_seconds()
        cpu = time.process_time()
        clock["start"] = time.perf_counter()
        window.Render()
        window.WaitForCompletion()
        elapsed = time.perf_counter() - clock["start"]
        cpu_seconds.append(time.process_time() - cpu)
        after = _host_busy_seconds()
        host_busy.append(None if busy is None or after is None else after - busy)
        clock["start"] = None
        return elapsed

    first = timed_render()
    if first > frame_limit_s:
        return {**result, "first_seconds": first, "seconds": [],
                "error": f"first frame ran past {frame_limit_s:g} s and was aborted"}
    steady = []
    for _ in range(repeats):
        steady.append(timed_render())
        if steady[-1] > frame_limit_s:
            return {**result, "first_seconds": first, "seconds": steady,
                    "error": f"a steady frame ran past {frame_limit_s:g} s and was aborted"}
    if method == "projected_tetra" and repeats == 0:
        # The first frame of a projected tetrahedra mapper misses its first batch of cells.
        window.Render()
        window.WaitForCompletion()
    buffer = vtk.vtkFloatArray()
    window.GetRGBAPixelData(0, 0, win_w - 1, win_h - 1, 0, buffer)

    rgba = ns.vtk_to_numpy(buffer).reshape(win_h, win_w, 4)[::-1]
    rgba = np.ascontiguousarray(rgba[crop_y:crop_y + height, crop_x:crop_x + width], dtype=np.float32)
    if method == "projected_tetra" and not np.any(rgba[..., 3] > 0) and radius > 0:
        return {**result, "first_seconds": first, "seconds": steady,
                "error": "projected tetrahedra rendered nothing"}

    # --- notes on what could not be matched --------------------------------
    notes.append("8-bit read-back: the window framebuffer is RGBA8 whatever is read, values are multiples of 1/255")
    if method != "projected_tetra":
        notes.append("the mapper truncates to 8 bits (int(c*255)): values are biased low by 0.5/255 on average, "
                     "up to 1/255")
        if exact:
            notes.append(f"exact pixel mode: {n_x}x{n_y} rays in a {win_w}x{win_h} window, one texel per output "
                         "pixel (about 4x the rays of the native mode)")
        else:
            notes.append("native pixel mode: VTK draws its ray image with linear texture filtering that maps texel "
                         "centres 0..n-1 onto the window edges; with the NDC correction each pixel is a linear "
                         "blend (weight up to 1/2) of the two rays around its centre")
    if is_raycast:
        notes.append("the ray cast mapper stops a ray after the batch of 32 cells in which alpha reaches 0.99 "
                     "(cannot be switched off)")
        if projection == "perspective":
            notes.append("Bunyk caster: segment lengths are measured along the ray through ndc 2X/(n-1)-1, "
                         "slightly different from the intersected ray (< 1e-3 relative here)")
    if method == "raycast_default":
        notes.append("default integrator vtkUnstructuredGridPreIntegration: 128x128x256 nearest-entry table over "
                     "(front scalar, back scalar, length up to the largest cell diagonal), incremental build")
    if method == "raycast_partial":
        notes.append("partial pre-integration: Psi from a 512x512 table with floor lookup, no interpolation")
    if method == "raycast_linear":
        notes.append("linear integrator: Psi from a float erf/Dawson fit")
    if method == "zsweep":
        notes.append("ZSweep truncates projected vertices to integer pixel positions (mesh snapped to the "
                     "pixel grid, up to 1 pixel) and uses the default 128x128x256 pre-integration table")
    if method == "projected_tetra":
        notes.append("projected tetrahedra: vertex colour and opacity (tau*u) stored in 8 bits, per-tet average "
                     "colour and attenuation at the thick vertex, cell-centre visibility sort; the float "
                     "framebuffer is rounded (not truncated) into the 8-bit window")
        notes.append("projected tetrahedra: the first frame draws nothing of the first (back-most) batch of 1000 "
                     "cells (its vertex attributes are bound only once the index buffer holds indices); the image "
                     "returned is from a later frame")
        if float(tf[:, 1:4].max()) > 1.0:
            notes.append("colours above 1 overflow the 8-bit vertex colours of the projected tetrahedra")
    notes.append("timings are window.Render() + WaitForCompletion() (glFinish); the OpenGL context was created "
                 "by an untimed empty render before")

    # CPU time of all the process's threads over each timed frame (first, then steady).
    # host_busy_seconds: busy CPU time of the whole machine (all processes) over each frame, so
    # host_busy - cpu is the time other processes took from the cores (None off Linux).
    result.update(rgba=rgba, first_seconds=first, seconds=steady, cpu_seconds=cpu_seconds,
                  host_busy_seconds=host_busy)
    return result


__all__ = ["METHODS", "PIXEL_MODES", "render_vtk"]
