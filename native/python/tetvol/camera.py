# SPDX-License-Identifier: GPL-3.0-or-later
"""Pinhole cameras: perspective (vertical field of view) and orthographic."""
from __future__ import annotations

import math

import numpy as np

from ._checks import finite, finite_vector, real
from .errors import InvalidArgumentError
from .transfer import _load_json

_JSON_KEYS = ("projection", "eye", "target", "up", "fov_y", "height", "near", "far", "shift")


class Camera:
    """A camera looking from ``eye`` towards ``target`` with ``up`` roughly up.

    One ray goes through each pixel centre; row 0 of an image is its top.
    ``near`` and ``far`` clip along each ray. ``shift`` moves the image window
    sideways (lens shift) by a fraction of the image's larger side, as Blender's
    shift_x/shift_y do.
    """

    def __init__(self, projection: str, eye, target, up, *, fov_y: float | None = None, height: float | None = None,
                 near: float = 0.0, far: float = math.inf, shift=(0.0, 0.0)):
        if not isinstance(projection, str) or projection not in ("perspective", "orthographic"):
            raise InvalidArgumentError(f"camera projection must be 'perspective' or 'orthographic', got {projection!r}")
        self.projection = projection
        self.eye = finite_vector(eye, "camera eye", 3)
        self.target = finite_vector(target, "camera target", 3)
        self.up = finite_vector(up, "camera up", 3)
        with np.errstate(over="ignore"):  # each is finite; the difference may not be, which is checked
            forward = self.target - self.eye
        if not np.all(np.isfinite(forward)):
            raise InvalidArgumentError("camera: eye and target are too far apart to give a direction")
        if not np.any(forward):
            raise InvalidArgumentError("camera: eye and target are the same point")
        forward = forward / np.max(np.abs(forward))  # first, so that its norm cannot overflow or underflow
        forward = forward / np.linalg.norm(forward)
        if not np.any(self.up):
            raise InvalidArgumentError("camera up: must not be the zero vector")
        # Scaled first so that the cross product and its norm cannot overflow.
        right = np.cross(forward, self.up / np.max(np.abs(self.up)))
        if not np.linalg.norm(right) > 1e-12:
            raise InvalidArgumentError("camera: up is parallel to the viewing direction")
        right /= np.linalg.norm(right)
        self.forward = forward
        self.right = right
        self.true_up = np.cross(right, forward)
        # The other projection's parameter is refused rather than ignored: it says the caller meant that one.
        if projection == "perspective":
            if height is not None:
                raise InvalidArgumentError("camera height: only an orthographic camera has one (perspective: fov_y)")
            if fov_y is None:
                raise InvalidArgumentError("camera fov_y: a perspective camera needs one (degrees)")
            fov = real(fov_y, "camera fov_y")
            if not 0.0 < fov < 180.0:
                raise InvalidArgumentError(f"camera fov_y must be in (0, 180) degrees, got {fov_y!r}")
            self.fov_y = fov
            self.height = None
        else:
            if fov_y is not None:
                raise InvalidArgumentError("camera fov_y: only a perspective camera has one (orthographic: height)")
            if height is None:
                raise InvalidArgumentError("camera height: an orthographic camera needs one")
            size = real(height, "camera height")
            if not (math.isfinite(size) and size > 0):
                raise InvalidArgumentError(f"camera height must be a positive number, got {height!r}")
            self.height = size
            self.fov_y = None
        near, far = finite(near, "camera near"), real(far, "camera far")
        if not (near >= 0 or projection == "orthographic") or not (far > near):
            raise InvalidArgumentError(f"camera clip range must satisfy 0 <= near < far, got near={near}, far={far}")
        self.near, self.far = near, far
        sx, sy = finite_vector(shift, "camera shift", 2)
        self.shift = (float(sx), float(sy))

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
        data = _load_json(source, "camera JSON")
        if not isinstance(data, dict):
            raise InvalidArgumentError(f"camera JSON: expected an object, got {type(data).__name__}")
        missing = [k for k in ("projection", "eye", "target", "up") if k not in data]
        if missing:
            raise InvalidArgumentError(f"camera JSON: missing {', '.join(missing)}")
        unknown = [k for k in data if k not in _JSON_KEYS]
        if unknown:  # a misspelt key would otherwise be dropped without a word
            raise InvalidArgumentError(f"camera JSON: unknown key {unknown[0]!r} (known: {', '.join(_JSON_KEYS)})")
        if data["projection"] not in ("perspective", "orthographic"):
            raise InvalidArgumentError(f"camera JSON: unknown projection {data['projection']!r}")
        return cls(**data)

    def __repr__(self) -> str:
        return f"Camera.from_json({self.to_json()!r})"
