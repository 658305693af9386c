# SPDX-License-Identifier: GPL-3.0-or-later
"""Piecewise-linear transfer functions: scalar -> colour (RGB) and extinction."""
from __future__ import annotations

import json
import math
import os
from typing import Iterable, Sequence

import numpy as np

from .errors import InvalidArgumentError


def _load_json(source) -> object:
    if isinstance(source, (str, os.PathLike)) and not str(source).lstrip().startswith("{"):
        try:
            with open(source, encoding="utf-8") as handle:
                return json.load(handle)
        except FileNotFoundError:
            raise InvalidArgumentError(f"{source}: no such file") from None
        except json.JSONDecodeError as error:
            raise InvalidArgumentError(f"{source}: not valid JSON ({error})") from None
    if isinstance(source, str):
        try:
            return json.loads(source)
        except json.JSONDecodeError as error:
            raise InvalidArgumentError(f"not valid JSON ({error})") from None
    return source


class TransferFunction:
    """Control points ``(value, r, g, b, extinction)``, kept sorted by value.

    Between control points colour and extinction (per world unit) vary
    linearly with the scalar; below the first and above the last value the end
    points hold. Two points may share a value to make a step. Colour is the
    chromaticity of the emission (the emitted radiance is colour times
    extinction, method §4), so a colour of 1 with extinction 0 emits nothing.
    """

    def __init__(self, points: Iterable[Sequence[float]]):
        rows = []
        for index, point in enumerate(points):
            try:
                row = [float(x) for x in point]
            except (TypeError, ValueError):
                raise InvalidArgumentError(
                    f"transfer function point {index}: expected (value, r, g, b, extinction), got {point!r}") from None
            if len(row) != 5:
                raise InvalidArgumentError(
                    f"transfer function point {index}: expected 5 numbers (value, r, g, b, extinction), got {len(row)}")
            if not all(math.isfinite(x) for x in row):
                raise InvalidArgumentError(f"transfer function point {index}: {row} is not finite")
            if min(row[1:]) < 0:
                raise InvalidArgumentError(
                    f"transfer function point {index}: colour and extinction must be >= 0, got {row[1:]}")
            rows.append(row)
        if not rows:
            raise InvalidArgumentError("a transfer function needs at least one control point")
        rows.sort(key=lambda r: r[0])  # stable: equal values keep their order (a step)
        self._points = np.array(rows, dtype=np.float64)

    @property
    def points(self) -> np.ndarray:
        """(K, 5) array of (value, r, g, b, extinction), sorted by value."""
        return self._points.copy()

    @property
    def values(self) -> np.ndarray:
        return self._points[:, 0].copy()

    def __len__(self) -> int:
        return len(self._points)

    def __eq__(self, other) -> bool:
        return isinstance(other, TransferFunction) and np.array_equal(self._points, other._points)

    def __repr__(self) -> str:
        return f"TransferFunction({self._points.tolist()})"

    def evaluate(self, scalars) -> np.ndarray:
        """(..., 4) colour and extinction at the given scalars."""
        s = np.asarray(scalars, dtype=np.float64)
        v = self._points[:, 0]
        out = np.empty(s.shape + (4,))
        for c in range(4):
            out[..., c] = np.interp(s, v, self._points[:, c + 1])
        return out

    def max_extinction(self) -> float:
        return float(self._points[:, 4].max())

    def support(self) -> list:
        """Open scalar intervals ``(lo, hi)`` on which the extinction is positive.

        Used to drop grid cells that cannot contribute: a cell whose value range
        meets none of them (and straddles no isovalue) is empty space.
        """
        v, tau = self._points[:, 0], self._points[:, 4]
        intervals = []
        if tau[0] > 0:
            intervals.append([-math.inf, v[0]])
        for i in range(len(v) - 1):
            if max(tau[i], tau[i + 1]) > 0 and v[i + 1] > v[i]:
                intervals.append([v[i], v[i + 1]])
        if tau[-1] > 0:
            intervals.append([v[-1], math.inf])
        merged = []
        for lo, hi in intervals:
            # Touching intervals merge when the extinction is positive where they meet.
            if merged and lo <= merged[-1][1] and float(np.interp(lo, v, tau)) > 0:
                merged[-1][1] = max(merged[-1][1], hi)
            else:
                merged.append([lo, hi])
        return [(lo, hi) for lo, hi in merged]

    def to_json(self) -> dict:
        return {"points": self._points.tolist()}

    @classmethod
    def from_json(cls, source) -> "TransferFunction":
        """From a dict, a JSON string or a path: ``{"points": [[value, r, g, b, extinction], ...]}``."""
        data = _load_json(source)
        if not isinstance(data, dict) or "points" not in data:
            raise InvalidArgumentError('transfer function JSON: expected {"points": [[value, r, g, b, extinction], ...]}')
        return cls(data["points"])

    def native_arrays(self) -> tuple:
        """float32 arrays the renderer takes: values (K,) and (r, g, b, extinction) (K, 4)."""
        values = np.ascontiguousarray(self._points[:, 0], dtype=np.float32)
        if np.any(np.diff(values) < 0):
            raise InvalidArgumentError("transfer function values do not stay sorted in float32")
        return values, np.ascontiguousarray(self._points[:, 1:], dtype=np.float32)
