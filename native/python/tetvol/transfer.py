# SPDX-License-Identifier: GPL-3.0-or-later
"""Piecewise-linear transfer functions: scalar -> colour (RGB) and extinction."""
from __future__ import annotations

import heapq
import json
import math
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Callable, Iterable, Sequence

import numpy as np

from . import _core
from ._checks import finite, integer, real, regular_file
from .errors import InvalidArgumentError



def _load_json(source, what: str) -> object:
    """A parsed JSON document from a path, a JSON string (a str starting with ``{`` or ``[``; a path
    like that can be given as a Path) or an object as it is. ``what`` names the document in errors."""
    if isinstance(source, os.PathLike) or (isinstance(source, str) and not source.lstrip().startswith(("{", "["))):
        path = regular_file(Path(os.fspath(source)))
        try:
            raw = path.read_bytes()
        except OSError as error:
            raise InvalidArgumentError(f"{path}: cannot be read ({error.strerror or error})") from None
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as error:
            raise InvalidArgumentError(f"{path}: not a UTF-8 text file ({what}): {error.reason} "
                                       f"at byte {error.start}") from None
        return _parse_json(text, str(path))
    if isinstance(source, str):
        return _parse_json(source, what)
    return source


def _parse_json(text: str, where: str) -> object:
    try:
        return json.loads(text)
    except json.JSONDecodeError as error:
        raise InvalidArgumentError(f"{where}: not valid JSON ({error})") from None
    except RecursionError:
        raise InvalidArgumentError(f"{where}: JSON nested too deeply") from None


def _sequence(value, name: str) -> list:
    """The items of an iterable; a string or a mapping is refused (it would iterate as characters or keys)."""
    if not isinstance(value, (str, bytes, Mapping)):
        try:
            return list(value)
        except TypeError:  # not iterable (a number, a 0-d array)
            pass
    raise InvalidArgumentError(f"{name}: expected a list, got {type(value).__name__} {value!r}")


def positive_intervals(values: np.ndarray, weights: np.ndarray) -> list:
    """Open intervals ``(lo, hi)`` where a piecewise-linear function through (values, weights), held
    beyond its ends, is positive (weights >= 0); touching intervals merge where it is positive at the
    point they share."""
    v, w = values, weights
    intervals = []
    if w[0] > 0:
        intervals.append([-math.inf, v[0]])
    for i in range(len(v) - 1):
        if max(w[i], w[i + 1]) > 0 and v[i + 1] > v[i]:
            intervals.append([v[i], v[i + 1]])
    if w[-1] > 0:
        intervals.append([v[-1], math.inf])
    merged = []
    for lo, hi in intervals:
        if merged and lo <= merged[-1][1] and float(np.interp(lo, v, w)) > 0:
            merged[-1][1] = max(merged[-1][1], hi)
        else:
            merged.append([lo, hi])
    return [(lo, hi) for lo, hi in merged]


def control_rows(points, what: str, names: tuple) -> list:
    """Control points as lists of finite floats, ``len(names)`` each; errors name the point
    (``what`` point i) and the number."""
    rows = []
    shape = ", ".join(names)
    for index, point in enumerate(_sequence(points, f"{what} points")):
        label = f"{what} point {index}"
        try:
            items = _sequence(point, label)
        except InvalidArgumentError:
            raise InvalidArgumentError(f"{label}: expected ({shape}), got {point!r}") from None
        if len(items) != len(names):
            raise InvalidArgumentError(f"{label}: expected {len(names)} numbers ({shape}), got {len(items)}")
        rows.append([finite(x, f"{label} {name}") for x, name in zip(items, names)])
    return rows


#: ParaView's names for the colormaps the cmap package holds under other names.
PARAVIEW_COLORMAPS = {"cool to warm": "paraview:coolwarm"}


def _colormap_colours(colormap, samples: int) -> np.ndarray:
    """(samples, 3) sRGB colours evenly along a colormap (a name or a cmap.Colormap)."""
    try:
        import cmap
    except ImportError:
        raise InvalidArgumentError("colormaps by name need the cmap package: pip install cmap") from None
    import warnings
    if isinstance(colormap, str):
        name = colormap.strip()
        key = name.lower().removesuffix(" (matplotlib)")
        name = PARAVIEW_COLORMAPS.get(key, key if key != name.lower() else name)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")   # a bare name several collections share: cmap takes one
                colormap = cmap.Colormap(name)
        except (ValueError, KeyError, TypeError):
            import difflib
            names = sorted({k.split(":")[-1] for k in cmap.Catalog().unique_keys()})
            close = difflib.get_close_matches(key.replace(" ", "_"), names, n=5)
            hint = f"; similar: {', '.join(close)}" if close else "; e.g. viridis, coolwarm, 'Cool to Warm', inferno"
            raise InvalidArgumentError(f"colormap {colormap!r}: not a colormap the cmap package knows{hint}") from None
    elif not isinstance(colormap, cmap.Colormap):
        raise InvalidArgumentError(f"from_colormap: expected a colormap name or a cmap.Colormap, got "
                                   f"{type(colormap).__name__}")
    return np.asarray(colormap.lut(samples), dtype=np.float64)[:, :3]


def _colormap_range(range, values, percentiles) -> tuple:
    if (range is None) == (values is None):
        raise InvalidArgumentError("from_colormap: give range=(low, high) or values= (not both)")
    if range is not None:
        if percentiles is not None:
            raise InvalidArgumentError("from_colormap: percentiles apply to values=, not to a range")
        pair = _sequence(range, "from_colormap range")
        if len(pair) != 2:
            raise InvalidArgumentError(f"from_colormap: range must be (low, high), got {range!r}")
        low, high = (finite(v, "from_colormap range") for v in pair)
        if not high > low:
            raise InvalidArgumentError(f"from_colormap: range must have low < high, got ({low}, {high})")
        return low, high
    data = np.asarray(values, dtype=np.float64).ravel()
    data = data[np.isfinite(data)]
    if data.size == 0:
        raise InvalidArgumentError("from_colormap: values has no finite number to take a range from")
    if percentiles is None:
        low, high = float(data.min()), float(data.max())
    else:
        pair = _sequence(percentiles, "from_colormap percentiles")
        if len(pair) != 2 or not 0 <= finite(pair[0], "percentile") < finite(pair[1], "percentile") <= 100:
            raise InvalidArgumentError(f"from_colormap: percentiles must be (p_low, p_high) with "
                                       f"0 <= p_low < p_high <= 100, got {percentiles!r}")
        low, high = (float(v) for v in np.percentile(data, [float(pair[0]), float(pair[1])]))
    if not high > low:   # a constant field: one colour, over a range around it
        pad = max(abs(low), 1.0) * 0.5
        low, high = low - pad, high + pad
    return low, high


def _opacity_weights(opacity, u: np.ndarray) -> np.ndarray:
    """Opacity in [0, 1] at fractions u of the range."""
    if isinstance(opacity, str):
        if opacity == "linear":
            return u.copy()
        if opacity == "flat":
            return np.ones_like(u)
        raise InvalidArgumentError(f"from_colormap: opacity must be 'linear', 'flat' or (fraction, opacity) "
                                   f"points, got {opacity!r}")
    rows = control_rows(opacity, "from_colormap opacity", ("fraction", "opacity"))
    if len(rows) < 1:
        raise InvalidArgumentError("from_colormap: opacity needs at least one (fraction, opacity) point")
    rows.sort(key=lambda r: r[0])
    x, y = np.array(rows).T
    if (y < 0).any() or (y > 1).any():
        raise InvalidArgumentError(f"from_colormap: opacities must be in [0, 1], got {y.tolist()}")
    return np.interp(u, x, y)


class TransferFunction:
    """Control points ``(value, r, g, b, extinction)``, kept sorted by value.

    Between control points colour and extinction (per world unit) vary
    linearly with the scalar; below the first and above the last value the end
    points hold. Two points may share a value to make a step. Colour is the
    chromaticity of the emission (the emitted radiance is colour times
    extinction; docs/method.md, "The volume integral"), so a colour of 1 with extinction 0 emits nothing.
    """

    def __init__(self, points: Iterable[Sequence[float]]):
        rows = control_rows(points, "transfer function", ("value", "r", "g", "b", "extinction"))
        if not rows:
            raise InvalidArgumentError("a transfer function needs at least one control point")
        rows.sort(key=lambda r: r[0])  # stable: equal values keep their order (a step)
        self._points = np.array(rows, dtype=np.float64)
        # The ranges (colour and extinction >= 0, colours the renderer can hold) are the core's.
        _core.check_transfer_function(self._points)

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
        try:
            s = np.asarray(scalars, dtype=np.float64)
        except (TypeError, ValueError):
            raise InvalidArgumentError(f"evaluate: expected numbers, got {scalars!r}") from None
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
        return positive_intervals(self._points[:, 0], self._points[:, 4])

    @classmethod
    def fit(cls, function: Callable[[np.ndarray], np.ndarray], lo: float, hi: float, breaks: Iterable[float] = (),
            jumps: Iterable[float] = (), tolerance: float = 1.0 / 512, max_points: int = 256) -> "TransferFunction":
        """A piecewise-linear transfer function that follows ``function`` on [lo, hi].

        ``function`` maps an array of scalars (N,) to (N, 4) rows (r, g, b, extinction); the add-on
        passes Blender's colour ramp and opacity curve through it. ``breaks`` are scalars where it has
        kinks (a ramp's stops) and become control points; ``jumps`` are scalars where it is discontinuous
        (a constant ramp's stops) and become steps, two points at one value. Pieces are then split, the
        worst first, until each piece's linear interpolant is within ``tolerance`` of ``function`` in every
        colour channel, and within ``tolerance`` times the largest extinction in the extinction channel,
        at 16 evenly spaced points inside the piece, or until ``max_points`` control points are used;
        pieces narrower than 1e-5 of the range are not split (an undeclared jump stays a steep ramp
        there instead of taking the whole budget).
        Why by hand: no library fits a piecewise-linear function with given break points to a tolerance
        in this sense (scipy's splines minimise a norm rather than bound the error)."""
        if not callable(function):
            raise InvalidArgumentError(f"fit: function must be callable, got {function!r}")
        lo, hi = real(lo, "fit lo"), real(hi, "fit hi")
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise InvalidArgumentError(f"fit: need a finite range lo < hi, got [{lo}, {hi}]")
        if not (integer(max_points, "fit max_points") >= 2):
            raise InvalidArgumentError(f"fit: max_points must be an integer >= 2, got {max_points!r}")
        if not (real(tolerance, "fit tolerance") > 0 and math.isfinite(tolerance)):
            raise InvalidArgumentError(f"fit: tolerance must be a positive number, got {tolerance!r}")
        breaks = [real(x, f"fit breaks[{i}]") for i, x in enumerate(_sequence(breaks, "fit breaks"))]
        jumps = [real(x, f"fit jumps[{i}]") for i, x in enumerate(_sequence(jumps, "fit jumps"))]
        span = hi - lo

        def sample(x) -> np.ndarray:
            x = np.asarray(x, dtype=np.float64).reshape(-1)
            result = function(x)  # the caller's own exceptions pass through unchanged
            try:
                out = np.asarray(result, dtype=np.float64)
            except (TypeError, ValueError):
                raise InvalidArgumentError(f"fit: function must return numbers, got {result!r}") from None
            if out.shape != (len(x), 4):
                raise InvalidArgumentError(f"fit: function must return shape ({len(x)}, 4), got {out.shape}")
            if not np.all(np.isfinite(out)) or np.any(out < 0):
                raise InvalidArgumentError("fit: function returned a non-finite or negative colour or extinction")
            return out

        inside = lambda xs: sorted({float(x) for x in xs if lo < float(x) < hi})
        jump_set = set(inside(jumps))
        knots = sorted({lo, hi, *inside(breaks), *jump_set})
        # Values at the knots: a jump has a left limit (just below) and a right value. "Just below" is
        # 1e-6 of the range: callers may evaluate in float32 (Blender's ColorRamp does), where a
        # smaller step would land on the jump itself.
        right = sample(knots)
        left = right.copy()
        for i, x in enumerate(knots):
            if x in jump_set:
                left[i] = sample([x - 1e-6 * span])[0]
        needed = len(knots) + len(jump_set)
        if needed > max_points:
            raise InvalidArgumentError(f"fit: the breaks and jumps alone need {needed} points, max_points is {max_points}")
        scale = np.ones(4)
        probe = sample(np.linspace(lo, hi, 257))
        scale[3] = max(float(probe[:, 3].max()), float(right[:, 3].max()), 1e-30)
        t = (np.arange(16) + 0.5) / 16

        def piece(a, fa, b, fb):
            """(worst scaled error, where, a, fa, b, fb) of the piece from a to b."""
            xs = a + t * (b - a)
            err = (np.abs(sample(xs) - (fa + t[:, None] * (fb - fa))) / scale).max(axis=1)
            k = int(np.argmax(err))
            return float(err[k]), float(xs[k]), a, fa, b, fb

        heap, count = [], 0
        for i in range(len(knots) - 1):
            item = piece(knots[i], right[i], knots[i + 1], left[i + 1])
            heapq.heappush(heap, (-item[0], count, item))
            count += 1
        points = needed
        # A piece narrower than this is not split further: an undeclared discontinuity would
        # otherwise take the whole point budget and leave the rest of the range coarse.
        narrowest = 1e-5 * span
        settled = []
        while heap and -heap[0][0] > tolerance and points < max_points:
            entry = heapq.heappop(heap)
            _, _, (err, x, a, fa, b, fb) = entry
            if b - a < narrowest:
                settled.append(entry)
                continue
            fx = sample([x])[0]
            for item in (piece(a, fa, x, fx), piece(x, fx, b, fb)):
                heapq.heappush(heap, (-item[0], count, item))
                count += 1
            points += 1
        starts = sorted(((a, fa) for _, _, (_, _, a, fa, _, _) in heap + settled), key=lambda r: r[0])
        out = []
        for a, fa in starts:
            if a in jump_set:
                out.append([a, *left[knots.index(a)]])
            out.append([a, *fa])
        out.append([hi, *left[-1]])
        return cls(out)

    @classmethod
    def from_colormap(cls, colormap, range=None, *, values=None, percentiles=None, opacity="linear",
                      density: float = 1.0, samples: int = 32) -> "TransferFunction":
        """A transfer function from a colormap scientists know, by name through the ``cmap`` package:
        matplotlib's (``"viridis"``, ``"coolwarm"``), ParaView's (``"Cool to Warm"``), colorcet's
        (``"colorcet:fire"``) and the others it catalogues, or a ``cmap.Colormap``.

        The colormap spans ``range`` = (low, high) of the field, or the finite ``values`` given (their
        minimum and maximum, or with ``percentiles`` = (p_low, p_high) those percentiles: a few
        outliers then do not squeeze the colours). ``opacity``: ``"linear"`` (extinction 0 at low
        rising to ``density`` at high), ``"flat"`` (``density`` everywhere) or (fraction, opacity)
        points, fractions of the range and opacities in [0, 1], scaled by ``density``: extinction
        per world unit at opacity 1. ``samples`` control points are taken along the colormap, its
        colours converted from sRGB to the linear radiance tetvol renders (so an opaque region shows
        the colormap's own colour in an sRGB image); more points follow the colormap more closely and
        cost rays a little time where they cross them.
        """
        low, high = _colormap_range(range, values, percentiles)
        density = finite(density, "from_colormap density")
        if density < 0:
            raise InvalidArgumentError(f"from_colormap: density must be >= 0, got {density}")
        samples = integer(samples, "from_colormap samples")
        if not 2 <= samples <= 1024:
            raise InvalidArgumentError(f"from_colormap: samples must be in [2, 1024], got {samples}")
        rgb = _colormap_colours(colormap, samples)
        u = np.linspace(0.0, 1.0, samples)
        weights = _opacity_weights(opacity, u)
        from .image import srgb_to_linear
        at = low + u * (high - low)
        at[-1] = high   # the range's ends exactly
        rows = np.column_stack([at, srgb_to_linear(rgb), density * weights])
        return cls(rows)

    def to_json(self) -> dict:
        return {"points": self._points.tolist()}

    @classmethod
    def from_json(cls, source) -> "TransferFunction":
        """From a dict, a JSON string or a path: ``{"points": [[value, r, g, b, extinction], ...]}``."""
        data = _load_json(source, "transfer function")
        if not isinstance(data, dict) or "points" not in data:
            raise InvalidArgumentError('transfer function JSON: expected {"points": [[value, r, g, b, extinction], ...]}')
        unknown = [k for k in data if k != "points"]
        if unknown:  # a misspelt key would otherwise be dropped without a word
            raise InvalidArgumentError(f"transfer function JSON: unknown key {unknown[0]!r} (the only key is 'points')")
        return cls(data["points"])

