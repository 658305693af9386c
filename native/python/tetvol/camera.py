# SPDX-License-Identifier: GPL-3.0-or-later
"""Pinhole cameras: perspective (vertical field of view) and orthographic."""
from __future__ import annotations

import math

import numpy as np

from .errors import InvalidArgumentError
from .transfer import _load_json


def _vector(value, name: str) -> np.ndarray:
    try:
        v = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InvalidArgumentError(f"camera {name}: expected 3 numbers, got {value!r}") from None
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise InvalidArgumentError(f"camera {name}: expected 3 finite numbers, got {value!r}")
    return v


class Camera:
    """A camera looking from ``eye`` towards ``target`` with ``up`` roughly up.

    One ray goes through each pixel centre; row 0 of an image is its top.
    ``near`` and ``far`` clip along each ray. ``shift`` moves the image window
    sideways (lens shift) by a fraction of the image's larger side, as Blender's
    shift_x/shift_y do.
    """

    def __init__(self, projection: str, eye, target, up, *, fov_y: float | None = None, height: float | None = None,
                 near: float = 0.0, far: float = math.inf, shift=(0.0, 0.0)):
        if projection not in ("perspective", "orthographic"):
            raise InvalidArgumentError(f"camera projection must be 'perspective' or 'orthographic', got {projection!r}")
        self.projection = projection
        self.eye = _vector(eye, "eye")
        self.target = _vector(target, "target")
        self.up = _vector(up, "up")
        forward = self.target - self.eye
        if not np.linalg.norm(forward) > 0:
            raise InvalidArgumentError("camera: eye and target are the same point")
        forward = forward / np.linalg.norm(forward)
        right = np.cross(forward, self.up)
        if not np.linalg.norm(right) > 1e-12 * max(1.0, np.linalg.norm(self.up)):
            raise InvalidArgumentError("camera: up is parallel to the viewing direction")
        right /= np.linalg.norm(right)
        self.forward = forward
        self.right = right
        self.true_up = np.cross(right, forward)
        if projection == "perspective":
            if fov_y is None or not (0.0 < float(fov_y) < 180.0):
                raise InvalidArgumentError(f"camera fov_y must be in (0, 180) degrees, got {fov_y!r}")
            self.fov_y = float(fov_y)
            self.height = None
        else:
            if height is None or not (math.isfinite(float(height)) and float(height) > 0):
                raise InvalidArgumentError(f"camera height must be a positive number, got {height!r}")
            self.height = float(height)
            self.fov_y = None
        near, far = float(near), float(far)
        if not (near >= 0 or projection == "orthographic") or math.isnan(near) or not (far > near):
            raise InvalidArgumentError(f"camera clip range must satisfy 0 <= near < far, got near={near}, far={far}")
        self.near, self.far = near, far
        try:
            sx, sy = (float(s) for s in shift)
        except (TypeError, ValueError):
            raise InvalidArgumentError(f"camera shift: expected two numbers, got {shift!r}") from None
        if not (math.isfinite(sx) and math.isfinite(sy)):
            raise InvalidArgumentError(f"camera shift must be finite, got {shift!r}")
        self.shift = (sx, sy)

    @classmethod
    def perspective(cls, eye, target, up, fov_y_deg: float, **kwargs) -> "Camera":
        return cls("perspective", eye, target, up, fov_y=fov_y_deg, **kwargs)

    @classmethod
    def orthographic(cls, eye, target, up, height: float, **kwargs) -> "Camera":
        return cls("orthographic", eye, target, up, height=height, **kwargs)

    def window(self, width: int, height: int) -> tuple:
        """Image window (x0, x1, y0, y1) on the plane at unit distance (perspective) or in world units."""
        aspect = width / height
        half_h = math.tan(math.radians(self.fov_y) / 2) if self.projection == "perspective" else self.height / 2
        half_w = half_h * aspect
        size = 2 * max(half_w, half_h)
        cx, cy = self.shift[0] * size, self.shift[1] * size
        return (cx - half_w, cx + half_w, cy - half_h, cy + half_h)

    def native(self, width: int, height: int) -> dict:
        return {
            "projection": self.projection,
            "eye": self.eye.tolist(),
            "forward": self.forward.tolist(),
            "right": self.right.tolist(),
            "up": self.true_up.tolist(),
            "window": self.window(width, height),
            "near": self.near,
            "far": self.far if math.isfinite(self.far) else 1e300,
        }

    def rays(self, width: int, height: int) -> tuple:
        """Origins and unit directions (H, W, 3) of every pixel's ray, in float64 (for references and tests)."""
        x0, x1, y0, y1 = self.window(width, height)
        sx = x0 + (np.arange(width) + 0.5) * (x1 - x0) / width
        sy = y1 - (np.arange(height) + 0.5) * (y1 - y0) / height
        gx, gy = np.meshgrid(sx, sy)
        offset = gx[..., None] * self.right + gy[..., None] * self.true_up
        if self.projection == "perspective":
            d = self.forward + offset
            d /= np.linalg.norm(d, axis=-1, keepdims=True)
            o = np.broadcast_to(self.eye, d.shape).copy()
        else:
            o = self.eye + offset
            d = np.broadcast_to(self.forward, o.shape).copy()
        return o, d

    def to_json(self) -> dict:
        out = {"projection": self.projection, "eye": self.eye.tolist(), "target": self.target.tolist(),
               "up": self.up.tolist()}
        if self.projection == "perspective":
            out["fov_y"] = self.fov_y
        else:
            out["height"] = self.height
        if self.near != 0.0:
            out["near"] = self.near
        if math.isfinite(self.far):
            out["far"] = self.far
        if self.shift != (0.0, 0.0):
            out["shift"] = list(self.shift)
        return out

    @classmethod
    def from_json(cls, source) -> "Camera":
        """From a dict, JSON string or path (see `to_json` for the keys)."""
        data = _load_json(source)
        if not isinstance(data, dict):
            raise InvalidArgumentError("camera JSON: expected an object")
        missing = [k for k in ("projection", "eye", "target", "up") if k not in data]
        if missing:
            raise InvalidArgumentError(f"camera JSON: missing {', '.join(missing)}")
        extra = {k: data[k] for k in ("near", "far", "shift") if k in data}
        if data["projection"] == "perspective":
            if "fov_y" not in data:
                raise InvalidArgumentError("camera JSON: a perspective camera needs fov_y (degrees)")
            return cls.perspective(data["eye"], data["target"], data["up"], data["fov_y"], **extra)
        if data["projection"] == "orthographic":
            if "height" not in data:
                raise InvalidArgumentError("camera JSON: an orthographic camera needs height")
            return cls.orthographic(data["eye"], data["target"], data["up"], data["height"], **extra)
        raise InvalidArgumentError(f"camera JSON: unknown projection {data['projection']!r}")

    def __repr__(self) -> str:
        return f"Camera.from_json({self.to_json()!r})"
