# SPDX-License-Identifier: GPL-3.0-or-later
"""Ground truth for the analytic benchmark fields: the emission-absorption integral over the field
itself, not over any mesh's interpolant.

Along each camera ray (the float64 reference's own rays) the chord through the field's box is cut
into ``steps`` equal pieces; on each, the field is evaluated at the midpoint and the piece is
integrated exactly for that constant extinction and colour (a second-order rule). The benchmark
runs it at two step counts and reports their difference, so the truth is shown converged, and then
measures every method against it: tetvol's error against this is its discretisation error (the
piecewise-linear field on the tets) plus its integration error, which the float64 mesh reference
measures alone.
"""
from __future__ import annotations

import numpy as np

from tetvol.reference import camera_rays


def _tf_channels(tf_points: np.ndarray, values: np.ndarray) -> tuple:
    v = tf_points[:, 0]
    rgb = np.stack([np.interp(values, v, tf_points[:, c]) for c in (1, 2, 3)], axis=-1)
    return rgb, np.interp(values, v, tf_points[:, 4])


def render_analytic(field, box_lo, box_hi, camera_json: dict, size: int, tf_points, stride: int = 1,
                    steps: int = 4096, chunk: int = 256) -> np.ndarray:
    """(rows, columns, 4) premultiplied RGBA of ``field(x, y, z)`` inside the box, at the pixels the
    strided float64 reference samples (``reference.sample_pixels``)."""
    tf = np.asarray(tf_points, dtype=np.float64)
    origins, directions, frame = camera_rays(camera_json, size, size, stride)
    lo, hi = np.asarray(box_lo, dtype=np.float64), np.asarray(box_hi, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        inverse = 1.0 / directions
        t0 = (lo - origins) * inverse
        t1 = (hi - origins) * inverse
    t_near = np.nanmax(np.minimum(t0, t1), axis=1).clip(min=0.0)
    t_far = np.nanmin(np.maximum(t0, t1), axis=1)
    out = np.zeros((len(origins), 4))
    midpoints = (np.arange(steps) + 0.5) / steps
    for start in range(0, len(origins), chunk):
        s = slice(start, start + chunk)
        length = np.maximum(t_far[s] - t_near[s], 0.0)
        t = t_near[s, None] + midpoints[None, :] * length[:, None]
        p = origins[s, None, :] + t[..., None] * directions[s, None, :]
        rgb, tau = _tf_channels(tf, field(p[..., 0], p[..., 1], p[..., 2]))
        depth = tau * (length / steps)[:, None]
        before = np.concatenate([np.zeros((depth.shape[0], 1)), np.cumsum(depth, axis=1)[:, :-1]], axis=1)
        weight = np.exp(-before) * -np.expm1(-depth)      # transmittance to the piece times its opacity
        out[s, :3] = np.einsum("rs,rsc->rc", weight, rgb)
        out[s, 3] = -np.expm1(-depth.sum(axis=1))
    return out.reshape(frame["rows"], frame["columns"], 4)
