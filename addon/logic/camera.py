# SPDX-License-Identifier: GPL-3.0-or-later
"""Blender camera parameters to a tetvol camera, following Blender's own view-plane rules.

Blender fits the sensor to one image side (``sensor_fit``: AUTO picks the larger side and the sensor
width; HORIZONTAL the width; VERTICAL the height and the sensor height), and its lens shift is in
units of that fitted side (``BKE_camera_params_compute_viewplane``). tetvol's camera takes a
vertical field of view and a shift in units of the larger side, so the window is computed here the
Blender way and then expressed in tetvol's terms; the two describe the same rays.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np


class CameraError(ValueError):
    """The camera cannot be rendered (panoramic, degenerate matrix, bad sizes)."""


@dataclasses.dataclass(frozen=True)
class BlenderCamera:
    """The numbers of a Blender camera object that define its rays (plain values, no bpy)."""

    matrix_world: tuple          # 4x4, rows
    type: str = "PERSP"          # PERSP, ORTHO or PANO
    name: str = "camera"         # the object's, for messages
    lens: float = 50.0           # mm
    sensor_width: float = 36.0   # mm
    sensor_height: float = 24.0  # mm
    sensor_fit: str = "AUTO"     # AUTO, HORIZONTAL or VERTICAL
    ortho_scale: float = 6.0
    shift_x: float = 0.0
    shift_y: float = 0.0
    clip_start: float = 0.1
    clip_end: float = 1000.0


def render_size(resolution_x: int, resolution_y: int, percentage: int) -> tuple:
    """Pixel size of a render, as Blender computes it from the resolution and its percentage."""
    width = int(resolution_x * percentage / 100)
    height = int(resolution_y * percentage / 100)
    if width < 1 or height < 1:
        raise CameraError(f"render size {width}x{height} is empty (resolution {resolution_x}x{resolution_y} "
                          f"at {percentage}%)")
    return width, height


def view_window(camera: BlenderCamera, width: int, height: int) -> tuple:
    """(x0, x1, y0, y1) of the image window on the plane at unit distance (perspective) or in
    camera-space units (orthographic), square pixels assumed."""
    fit = camera.sensor_fit
    if fit == "AUTO":
        fit = "HORIZONTAL" if width >= height else "VERTICAL"
        sensor = camera.sensor_width
    elif fit == "HORIZONTAL":
        sensor = camera.sensor_width
    elif fit == "VERTICAL":
        sensor = camera.sensor_height
    else:
        raise CameraError(f"unknown sensor fit {camera.sensor_fit!r}")
    if camera.type == "PERSP":
        if not (camera.lens > 0 and sensor > 0):
            raise CameraError(f"camera lens ({camera.lens} mm) and sensor ({sensor} mm) must be positive")
        extent = sensor / camera.lens
    elif camera.type == "ORTHO":
        if not camera.ortho_scale > 0:
            raise CameraError(f"orthographic scale must be positive, got {camera.ortho_scale}")
        extent = camera.ortho_scale
    elif camera.type == "PANO":
        raise CameraError("panoramic cameras are not supported: TetVol renders perspective and orthographic "
                          "cameras")
    else:
        raise CameraError(f"camera type {camera.type!r} is not supported (use perspective or orthographic)")
    fitted = width if fit == "HORIZONTAL" else height
    pixel = extent / fitted
    x0 = (-0.5 * width + camera.shift_x * fitted) * pixel
    x1 = (0.5 * width + camera.shift_x * fitted) * pixel
    y0 = (-0.5 * height + camera.shift_y * fitted) * pixel
    y1 = (0.5 * height + camera.shift_y * fitted) * pixel
    return x0, x1, y0, y1


def camera_frame(matrix_world) -> tuple:
    """(eye, forward, up) of a camera matrix: it looks down its -Z axis with +Y up; scale is removed."""
    m = np.asarray(matrix_world, dtype=np.float64)
    if m.shape != (4, 4) or not np.all(np.isfinite(m)):
        raise CameraError("camera matrix_world must be a finite 4x4 matrix")
    eye = m[:3, 3].copy()
    forward = -m[:3, 2]
    up = m[:3, 1]
    for name, v in (("Z", forward), ("Y", up)):
        if not np.linalg.norm(v) > 0:
            raise CameraError(f"camera matrix has a zero {name} axis (scaled to zero?)")
    forward = forward / np.linalg.norm(forward)
    up = up - forward * float(up @ forward)  # a sheared matrix: keep up orthogonal to the view
    if not np.linalg.norm(up) > 1e-12:
        raise CameraError("camera matrix is degenerate: its Y and Z axes are parallel")
    return eye, forward, up / np.linalg.norm(up)


def border_region(width: int, height: int, use_border: bool, min_x: float, max_x: float, min_y: float,
                  max_y: float) -> tuple | None:
    """The render border in pixels, (x0, y0, x1, y1) from the bottom-left corner, as Blender computes
    it (a float32 product truncated to int), so that its render result has exactly that size; None
    without a border."""
    if not use_border:
        return None
    f32 = lambda fraction, size: int(np.float32(fraction) * np.float32(size))
    x0, x1 = f32(min_x, width), f32(max_x, width)
    y0, y1 = f32(min_y, height), f32(max_y, height)
    x0, x1, y0, y1 = max(0, x0), min(width, x1), max(0, y0), min(height, y1)
    if x1 <= x0 or y1 <= y0:
        raise CameraError(f"the render region is empty ({x1 - x0}x{y1 - y0} pixels)")
    return x0, y0, x1, y1


def tetvol_camera_arguments(camera: BlenderCamera, width: int, height: int, region: tuple | None = None) -> dict:
    """Keyword arguments of ``tetvol.Camera`` that give the rays Blender renders through ``camera``.

    With ``region`` (see :func:`border_region`) they describe only that part of the image, for an
    image of its size: its pixels' rays are those of the same pixels of the whole image."""
    if width < 1 or height < 1:
        raise CameraError(f"image size must be positive, got {width}x{height}")
    x0, x1, y0, y1 = view_window(camera, width, height)
    if region is not None:
        px0, py0, px1, py1 = region
        sx, sy = (x1 - x0) / width, (y1 - y0) / height
        x0, x1, y0, y1 = x0 + px0 * sx, x0 + px1 * sx, y0 + py0 * sy, y0 + py1 * sy
    # An orthographic camera's rays start on its plane; Blender clips them from clip_start on too.
    return _window_arguments(camera_frame(camera.matrix_world), camera.type == "PERSP", (x0, x1, y0, y1),
                             float(camera.clip_start), float(camera.clip_end))


def _window_arguments(frame, perspective: bool, window: tuple, near: float, far: float) -> dict:
    """tetvol.Camera keywords for a camera frame (eye, forward, up) and its image window (x0, x1, y0,
    y1) on the plane at unit distance (perspective) or in view units (orthographic)."""
    eye, forward, up = frame
    x0, x1, y0, y1 = window
    half_w, half_h = (x1 - x0) / 2, (y1 - y0) / 2
    larger = 2 * max(half_w, half_h)
    shift = ((x0 + x1) / 2 / larger, (y0 + y1) / 2 / larger)
    arguments = {"eye": eye.tolist(), "target": (eye + forward).tolist(), "up": up.tolist(), "shift": shift}
    if perspective:
        arguments.update(projection="perspective", fov_y=math.degrees(2 * math.atan(half_h)),
                         near=max(0.0, near), far=far)
    else:
        arguments.update(projection="orthographic", height=2 * half_h, near=near, far=far)
    return arguments


def viewport_camera_arguments(view_matrix, window_matrix, width: int, height: int) -> dict:
    """tetvol.Camera keywords for a 3D viewport's region: its view matrix (world to view) and window
    matrix (view to clip space, OpenGL's convention), as ``RegionView3D`` gives them in every view
    (perspective, orthographic, and the camera view with its zoom, offset and lens shift, which the
    window matrix holds); the clipping distances come from the window matrix too."""
    if width < 1 or height < 1:
        raise CameraError(f"viewport size must be positive, got {width}x{height}")
    view = np.asarray(view_matrix, dtype=np.float64)
    p = np.asarray(window_matrix, dtype=np.float64)
    if view.shape != (4, 4) or p.shape != (4, 4) or not (np.all(np.isfinite(view)) and np.all(np.isfinite(p))):
        raise CameraError("the viewport's view and window matrices must be finite 4x4 matrices")
    try:
        frame = camera_frame(np.linalg.inv(view))
    except np.linalg.LinAlgError:
        raise CameraError("the viewport's view matrix is singular") from None
    a, c, b, d, e, f = p[0, 0], p[0, 2], p[1, 1], p[1, 2], p[2, 2], p[2, 3]
    perspective = p[3, 2] != 0.0
    if not (a != 0.0 and b != 0.0 and e != 0.0):
        raise CameraError("the viewport's window matrix is degenerate")
    if perspective:
        # clip x = (a x + c z) / -z: on the plane z = -1 the region spans (-1 + c) / a .. (1 + c) / a
        window = ((-1 + c) / a, (1 + c) / a, (-1 + d) / b, (1 + d) / b)
        near, far = f / (e - 1.0), f / (e + 1.0)
    else:
        # clip x = a x + p03
        window = ((-1 - p[0, 3]) / a, (1 - p[0, 3]) / a, (-1 - p[1, 3]) / b, (1 - p[1, 3]) / b)
        near, far = (f + 1.0) / e, (f - 1.0) / e
    if not far > near:
        raise CameraError(f"the viewport's clipping range is empty (near {near}, far {far})")
    return _window_arguments(frame, perspective, window, near, far)


def project(camera: BlenderCamera, width: int, height: int, point) -> tuple:
    """Pixel coordinates (x right, y down from the top-left corner) where ``point`` appears; for tests."""
    x0, x1, y0, y1 = view_window(camera, width, height)
    eye, forward, up = camera_frame(camera.matrix_world)
    right = np.cross(forward, up)
    d = np.asarray(point, dtype=np.float64) - eye
    depth = float(d @ forward)
    u, v = float(d @ right), float(d @ up)
    if camera.type == "PERSP":
        u, v = u / depth, v / depth
    return (u - x0) / (x1 - x0) * width, (y1 - v) / (y1 - y0) * height
