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
    eye, forward, up = camera_frame(camera.matrix_world)
    half_w, half_h = (x1 - x0) / 2, (y1 - y0) / 2
    larger = 2 * max(half_w, half_h)
    shift = ((x0 + x1) / 2 / larger, (y0 + y1) / 2 / larger)
    arguments = {"eye": eye.tolist(), "target": (eye + forward).tolist(), "up": up.tolist(), "shift": shift}
    if camera.type == "PERSP":
        arguments.update(projection="perspective", fov_y=math.degrees(2 * math.atan(half_h)),
                         near=max(0.0, float(camera.clip_start)), far=float(camera.clip_end))
    else:
        # An orthographic camera's rays start on its plane; Blender clips them from clip_start on too.
        arguments.update(projection="orthographic", height=2 * half_h,
                         near=float(camera.clip_start), far=float(camera.clip_end))
    return arguments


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
