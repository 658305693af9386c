# SPDX-License-Identifier: GPL-3.0-or-later
"""Isosurfaces and their shading."""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from .errors import InvalidArgumentError


def _finite(value, name: str) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InvalidArgumentError(f"{name}: expected a number, got {value!r}") from None
    if not math.isfinite(x):
        raise InvalidArgumentError(f"{name}: expected a finite number, got {x}")
    return x


def _color(value, name: str) -> tuple:
    try:
        rgb = tuple(float(c) for c in value)
    except (TypeError, ValueError):
        raise InvalidArgumentError(f"{name}: expected (r, g, b), got {value!r}") from None
    if len(rgb) != 3 or not all(math.isfinite(c) and c >= 0 for c in rgb):
        raise InvalidArgumentError(f"{name}: expected three finite numbers >= 0, got {value!r}")
    return rgb


@dataclasses.dataclass(frozen=True)
class Isosurface:
    """The surface where the field equals ``value``, drawn with ``color`` and ``opacity`` (0 to 1)."""

    value: float
    color: tuple = (1.0, 1.0, 1.0)
    opacity: float = 1.0

    def __post_init__(self):
        object.__setattr__(self, "value", _finite(self.value, "isosurface value"))
        object.__setattr__(self, "color", _color(self.color, "isosurface color"))
        opacity = _finite(self.opacity, "isosurface opacity")
        if not 0.0 <= opacity <= 1.0:
            raise InvalidArgumentError(f"isosurface opacity must be in [0, 1], got {opacity}")
        object.__setattr__(self, "opacity", opacity)


@dataclasses.dataclass(frozen=True)
class DirectionalLight:
    """A light infinitely far away; ``direction`` is where its light travels (a sun's -Z axis in Blender)."""

    direction: tuple
    color: tuple = (1.0, 1.0, 1.0)
    intensity: float = 1.0

    def __post_init__(self):
        try:
            d = np.asarray(self.direction, dtype=np.float64)
        except (TypeError, ValueError):
            raise InvalidArgumentError(f"light direction: expected 3 numbers, got {self.direction!r}") from None
        if d.shape != (3,) or not np.all(np.isfinite(d)) or not np.linalg.norm(d) > 0:
            raise InvalidArgumentError(f"light direction: expected a non-zero finite 3-vector, got {self.direction!r}")
        object.__setattr__(self, "direction", tuple(float(x) for x in d / np.linalg.norm(d)))
        object.__setattr__(self, "color", _color(self.color, "light color"))
        intensity = _finite(self.intensity, "light intensity")
        if intensity < 0:
            raise InvalidArgumentError(f"light intensity must be >= 0, got {intensity}")
        object.__setattr__(self, "intensity", intensity)


@dataclasses.dataclass(frozen=True)
class Shading:
    """Two-sided Blinn–Phong: colour * (ambient + diffuse * N.L) + specular * (N.H)^shininess.

    With no lights the light is a headlight at the eye.
    """

    ambient: float = 0.2
    diffuse: float = 0.7
    specular: float = 0.3
    shininess: float = 32.0
    lights: tuple = ()

    def __post_init__(self):
        for name in ("ambient", "diffuse", "specular", "shininess"):
            value = _finite(getattr(self, name), f"shading {name}")
            if value < 0:
                raise InvalidArgumentError(f"shading {name} must be >= 0, got {value}")
            object.__setattr__(self, name, value)
        lights = tuple(self.lights)
        for light in lights:
            if not isinstance(light, DirectionalLight):
                raise InvalidArgumentError(f"shading lights must be DirectionalLight objects, got {light!r}")
        if len(lights) > 8:
            raise InvalidArgumentError(f"at most 8 directional lights, got {len(lights)}")
        object.__setattr__(self, "lights", lights)

    def native(self) -> tuple:
        params = {"ambient": self.ambient, "diffuse": self.diffuse, "specular": self.specular,
                  "shininess": self.shininess}
        lights = np.zeros((len(self.lights), 6), dtype=np.float32)
        for i, light in enumerate(self.lights):
            lights[i, :3] = -np.asarray(light.direction)
            lights[i, 3:] = np.asarray(light.color) * light.intensity
        return params, lights
