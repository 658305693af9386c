# SPDX-License-Identifier: GPL-3.0-or-later
"""A colour ramp and an opacity curve over a data range, to tetvol's piecewise-linear transfer function.

The artist edits a colour ramp (position 0..1 -> RGB) and an opacity curve (0..1 -> 0..1); the data
range [low, high] maps scalars onto positions, and the extinction is the curve times
``density`` (per Blender unit). :func:`fit_transfer_function` samples both through the
callables it is given (Blender's ``ColorRamp.evaluate`` and ``CurveMapping.evaluate`` in the
add-on) and fits control points with ``tetvol.TransferFunction.fit`` until every colour channel is
within :data:`TOLERANCE` of the ramp and the extinction within :data:`TOLERANCE` times its maximum.
Ramp stops and curve points become control points; a CONSTANT ramp's stops become steps.
"""
from __future__ import annotations

import dataclasses
import math
from typing import Callable, Sequence

import numpy as np

#: Largest allowed difference between the fitted TF and the ramp/curve it follows, per colour
#: channel (colours are 0..1) and relative to the largest extinction: a 1/512 step is below what an
#: 8-bit display shows. The fit checks it at 16 points per piece; measured densely (tests in
#: tests/test_addon_logic.py and, on Blender's own ramps and curves, tests/blender/test_blender_ui.py)
#: the error stays within 1.05 times this, away from a CONSTANT ramp's jumps.
TOLERANCE = 1.0 / 512
#: Control-point budget of one transfer function.
MAX_POINTS = 256


class TransferFunctionError(ValueError):
    """The data range or the ramp cannot make a transfer function."""


@dataclasses.dataclass(frozen=True)
class RampDescription:
    """What the fit needs to know about a ramp and a curve besides their values."""

    stops: Sequence[float]            # ramp element positions, 0..1
    constant: bool                    # CONSTANT interpolation: the colour jumps at the stops
    curve_points: Sequence[float]     # x of the opacity curve's points, 0..1


def fit_transfer_function(color_at: Callable[[float], Sequence[float]], opacity_at: Callable[[float], float],
                          ramp: RampDescription, low: float, high: float, density: float,
                          tolerance: float = TOLERANCE):
    """A ``tetvol.TransferFunction`` following ``color_at(u)`` (RGB) and ``opacity_at(u)``, where
    u = (value - low) / (high - low) is clamped to [0, 1]."""
    import tetvol

    low, high, scale = float(low), float(high), float(density)
    if not (math.isfinite(low) and math.isfinite(high)):
        raise TransferFunctionError(f"data range [{low}, {high}] is not finite")
    if not high > low:
        raise TransferFunctionError(f"data range is empty: high ({high}) must be above low ({low})")
    if not (math.isfinite(scale) and scale >= 0):
        raise TransferFunctionError(f"extinction scale must be a number >= 0, got {scale}")
    span = high - low

    def function(values: np.ndarray) -> np.ndarray:
        out = np.empty((len(values), 4))
        for i, value in enumerate(values):
            u = min(1.0, max(0.0, (float(value) - low) / span))
            rgb = color_at(u)
            out[i, :3] = [max(0.0, float(c)) for c in rgb[:3]]
            out[i, 3] = max(0.0, float(opacity_at(u))) * scale
        return out

    to_value = lambda positions: [low + float(u) * span for u in positions if 0.0 < float(u) < 1.0]
    stops = to_value(ramp.stops)
    curve_points = to_value(ramp.curve_points)
    jumps = stops if ramp.constant else []
    breaks = sorted(set(curve_points + ([] if ramp.constant else stops)))
    tf = tetvol.TransferFunction.fit(function, low, high, breaks=breaks, jumps=jumps, tolerance=tolerance,
                                     max_points=MAX_POINTS)
    if ramp.constant and any(float(u) >= 1.0 for u in ramp.stops):
        # A CONSTANT ramp's stop at 1 switches colour exactly at ``high``, and values above keep it:
        # a step at the end of the range.
        end = function(np.array([high]))[0]
        if np.abs(end - tf.points[-1, 1:]).max() > 0:
            tf = tetvol.TransferFunction([*tf.points.tolist(), [high, *end]])
    return tf


def to_range(unit_tf, low: float, high: float):
    """A transfer function fitted over the ramp's positions [0, 1] moved onto the data range [low, high]
    (the map is linear, so the fit's tolerance holds unchanged; the ends land exactly on low and high)."""
    import tetvol

    low, high = float(low), float(high)
    if not (math.isfinite(low) and math.isfinite(high)):
        raise TransferFunctionError(f"data range [{low}, {high}] is not finite")
    if not high > low:
        raise TransferFunctionError(f"data range is empty: high ({high}) must be above low ({low})")
    points = np.array(unit_tf.points, dtype=np.float64)
    u = points[:, 0]
    points[:, 0] = (1.0 - u) * low + u * high
    return tetvol.TransferFunction(points)


def ramp_digest(ramp_state, curve_state, *numbers) -> tuple:
    """A hashable key of everything the transfer function depends on (the add-on rebuilds on change:
    ramp edits do not reach ``depsgraph.updates``)."""
    return (tuple(ramp_state), tuple(curve_state), tuple(float(x) for x in numbers))
