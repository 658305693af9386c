# SPDX-License-Identifier: GPL-3.0-or-later
"""Light of a volume's own from a second field: fire's flame or temperature glowing where the smoke
that absorbs may be thin."""
from __future__ import annotations

from typing import Iterable, Sequence

import numpy as np

from . import _core
from ._checks import finite
from .errors import InvalidArgumentError
from .transfer import _sequence, control_rows, positive_intervals


class Emission:
    """Radiance per unit length from the point field ``field`` of the volume's mesh: control points
    ``(value, r, g, b)``, piecewise linear in the field and held at the ends (two points may share a
    value to make a step), times ``scale``. It adds to the transfer function's colour times
    extinction; the extinction stays the transfer function's, on the volume's own field (a
    transfer function of zero extinction gives light alone). Pass it to :meth:`tetvol.Scene.add` or
    :func:`tetvol.render`. Both fields are linear in each tet, so the exact mode integrates the
    light in closed form per piece (Gauss–Legendre, exact to float); ``preint`` does the same on the
    pieces that emit from the field. ``values`` (one per point of the mesh it is rendered with) gives
    the field's values instead of a point field of the mesh, ``field`` then only naming it: light that
    changes while the mesh stays, as :func:`tetvol.single_scattering`'s light cache.
    """

    def __init__(self, field: str, points: Iterable[Sequence[float]], scale: float = 1.0, *, values=None):
        if not isinstance(field, str) or not field:
            raise InvalidArgumentError(f"emission field: expected the name of a point field, got {field!r}")
        factor = finite(scale, "emission scale")
        if factor < 0:
            raise InvalidArgumentError(f"emission scale must be >= 0, got {scale!r}")
        rows = control_rows(points, "emission", ("value", "r", "g", "b"))
        for index, row in enumerate(rows):
            if min(row[1:]) < 0:
                raise InvalidArgumentError(f"emission point {index}: radiance must be >= 0, got {row[1:]}")
        if not rows:
            raise InvalidArgumentError("an emission needs at least one control point")
        for index, row in enumerate(rows):
            if max(row[1:]) * factor > 3e38:
                raise InvalidArgumentError(f"emission point {index}: radiance {max(row[1:]):g} times scale {factor:g} "
                                           f"is beyond 3e38, what the renderer's float32 holds")
        rows.sort(key=lambda r: r[0])  # stable: equal values keep their order (a step)
        if values is not None:
            values = np.array(values, dtype=np.float64)   # a copy: the caller's array may change
            if values.ndim != 1:
                raise InvalidArgumentError(f"emission '{field}': values must be one per point of the mesh (a 1-D "
                                           f"array), got shape {values.shape}")
            if not np.isfinite(values).all():
                bad = int(np.flatnonzero(~np.isfinite(values))[0])
                raise InvalidArgumentError(f"emission '{field}': value {values[bad]} at point {bad} is not finite")
            values.setflags(write=False)
        self.values = values
        self._prepared = (None, None)   # (mesh's native object, its prepared values): the last mesh used
        self.field = field
        self.scale = factor
        self._points = np.array(rows, dtype=np.float64)
        _core.check_transfer_function(self.native_points())

    @classmethod
    def blackbody(cls, field: str, low: float, high: float, intensity: float = 1.0, temperature: float = 1000.0,
                  tint=(1.0, 1.0, 1.0), points: int = 65) -> "Emission":
        """The light of Cycles' Principled Volume's blackbody term over the field's values [low, high]:
        at a value g the temperature is T = ``temperature`` * max(g, 0) kelvin and the radiance
        ``tint`` * s (1 - I + I T^4) * blackbody(T), s = 5.670373e-14 / pi (Stefan–Boltzmann, in
        Cycles' units) and I = ``intensity`` (Blackbody Intensity, 0 to 1; 1 is physically accurate),
        blackbody() as :func:`tetvol.blackbody`. Sampled at ``points`` evenly spaced values and
        linear between them (held beyond): with 65 points the T^4 ramp is within 4e-4 of its
        largest value."""
        from .blackbody import blackbody
        lo, hi = finite(low, "blackbody low"), finite(high, "blackbody high")
        if not hi > lo:
            raise InvalidArgumentError(f"blackbody: the field's range must have high > low, got [{lo}, {hi}]")
        weight = finite(intensity, "blackbody intensity")
        if not 0.0 <= weight <= 1.0:
            raise InvalidArgumentError(f"blackbody intensity must be in [0, 1], got {intensity!r}")
        kelvin = finite(temperature, "blackbody temperature")
        if kelvin < 0:
            raise InvalidArgumentError(f"blackbody temperature must be >= 0, got {temperature!r}")
        colour = np.array([finite(c, "blackbody tint") for c in _sequence(tint, "blackbody tint")])
        if colour.shape != (3,) or colour.min() < 0:
            raise InvalidArgumentError(f"blackbody tint: expected (r, g, b) >= 0, got {tint!r}")
        if not isinstance(points, int) or points < 2:
            raise InvalidArgumentError(f"blackbody points: expected an integer >= 2, got {points!r}")
        values = np.linspace(lo, hi, points)
        t = kelvin * np.maximum(values, 0.0)
        radiance = (5.670373e-14 / np.pi) * (1.0 - weight + weight * t ** 4)
        rgb = colour * radiance[:, None] * blackbody(t)
        return cls(field, np.column_stack([values, rgb]))

    @property
    def points(self) -> np.ndarray:
        """(K, 4) array of (value, r, g, b), sorted by value, before ``scale``."""
        return self._points.copy()

    def prepared_for(self, mesh):
        """The values (when given) prepared for ``mesh``, as the core renders them, once per mesh; None
        without values (the mesh's point field ``field`` is the emission's)."""
        if self.values is None:
            return None
        native, prepared = self._prepared
        if native is not mesh._native:
            if len(self.values) != mesh.num_points:
                raise InvalidArgumentError(f"emission '{self.field}': {len(self.values):,} values for a mesh of "
                                           f"{mesh.num_points:,} points")
            prepared = mesh._native.prepare_values(self.values)
            self._prepared = (mesh._native, prepared)
        return prepared

    def native_points(self) -> np.ndarray:
        """(K, 5) rows (value, r, g, b, 0) with ``scale`` applied: the core's table of zero extinction."""
        out = np.zeros((len(self._points), 5))
        out[:, :4] = self._points
        out[:, 1:4] *= self.scale
        return out

    def evaluate(self, values) -> np.ndarray:
        """(..., 3) radiance per unit length at the given field values."""
        v = np.asarray(values, dtype=np.float64)
        return np.stack([np.interp(v, self._points[:, 0], self._points[:, c]) * self.scale for c in (1, 2, 3)],
                        axis=-1)

    def support(self) -> list:
        """Open intervals ``(lo, hi)`` of the field where the radiance is positive (infinite at a held
        end that glows): the cells a conversion must keep for this light."""
        return positive_intervals(self._points[:, 0], self._points[:, 1:4].max(axis=1) * self.scale)

    def __eq__(self, other) -> bool:
        if not isinstance(other, Emission):
            return False
        same_values = (self.values is None) == (other.values is None) and (
            self.values is None or np.array_equal(self.values, other.values))
        return (self.field == other.field and self.scale == other.scale and np.array_equal(self._points, other._points)
                and same_values)

    def __repr__(self) -> str:
        return f"Emission({self.field!r}, {self._points.tolist()}, scale={self.scale!r})"
