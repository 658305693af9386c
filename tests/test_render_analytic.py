# SPDX-License-Identifier: GPL-3.0-or-later
"""Closed forms: a constant field in a box, and linear fields along the ray.

exact mode must match within 1e-5 per channel and preint within 2e-3 (the brief's
bounds); the measured errors are far smaller, so the bounds are checked as given. Each
runs with the thin-segment polynomials (the default) and without them (every segment
through the psi table or the closed forms)."""
import numpy as np
import pytest
from scipy import integrate

import tetvol
from meshes import grid_mesh

EXACT_TOL = 1e-5
PREINT_TOL = 2e-3


def box_lengths(origins, dirs, lo=0.0, hi=1.0):
    """Length of each ray inside the box [lo, hi]^3 (rays start at t = 0)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = (lo - origins) / dirs
        t1 = (hi - origins) / dirs
    near = np.nanmax(np.where(np.isfinite(t0), np.minimum(t0, t1), -np.inf), axis=-1)
    far = np.nanmin(np.where(np.isfinite(t0), np.maximum(t0, t1), np.inf), axis=-1)
    near = np.maximum(near, 0.0)
    # An axis the ray is parallel to: inside only if the origin is inside that slab.
    outside = np.any((dirs == 0) & ((origins < lo) | (origins > hi)), axis=-1)
    length = np.where(outside, 0.0, np.maximum(far - near, 0.0))
    return length, near, far


@pytest.mark.parametrize("mode, tol", [("exact", EXACT_TOL), ("preint", PREINT_TOL)])
@pytest.mark.parametrize("camera", [
    tetvol.Camera.orthographic([0.5, 0.5, -2.0], [0.5, 0.5, 0.5], [0, 1, 0], 1.5),
    tetvol.Camera.perspective([1.7, 1.3, -1.9], [0.5, 0.5, 0.5], [0, 1, 0], 38),
])
@pytest.mark.parametrize("tau", [0.05, 1.0, 6.0])
@pytest.mark.parametrize("thin", [True, False], ids=["thin-polynomial", "table-or-closed-form"])
def test01_constant_field_in_a_box(mode, tol, camera, tau, thin):
    mesh = grid_mesh(5, lambda x, y, z: np.full_like(x, 0.3))
    color = np.array([0.9, 0.4, 0.2])
    tf = tetvol.TransferFunction([(0.0, *color, tau), (1.0, *color, tau)])
    w, h = 32, 24
    result = tetvol.render(mesh, camera, w, h, tf=tf, mode=mode, early_termination=None, thin_polynomial=thin)
    o, d = camera.rays(w, h)
    length, _, _ = box_lengths(o, d)
    alpha = 1 - np.exp(-tau * length)
    expected = np.concatenate([color * alpha[..., None], alpha[..., None]], axis=-1)
    inside = length > 1e-3  # away from silhouette pixels, whose rays graze the box
    assert inside.sum() > 100
    assert np.abs(result.rgba - expected)[inside].max() < tol
    assert np.abs(result.rgba - expected).max() < 5 * tol or camera.projection == "orthographic"


def expected_line(o, d, t0, t1, field, tf_points):
    """Emission-absorption along one line, by adaptive quadrature with the transfer
    function's kinks as break points (independent of psi and of the reference module)."""
    v = tf_points[:, 0]

    def tf(s, c):
        return np.interp(s, v, tf_points[:, c])

    f0, f1 = field(o + t0 * d), field(o + t1 * d)
    # Break points where the (linear) scalar meets a control value.
    breaks = sorted({t0, t1} | {t0 + (c - f0) / (f1 - f0) * (t1 - t0) for c in v
                                if f1 != f0 and 0 < (c - f0) / (f1 - f0) < 1})
    tau_of_t = lambda t: tf(field(o + t * d), 4)
    # Between break points the extinction is linear in t: the optical depth is exact.
    tau_at = [tau_of_t(t) for t in breaks]
    cumulative = np.concatenate([[0.0], np.cumsum([0.5 * (tau_at[i] + tau_at[i + 1]) * (breaks[i + 1] - breaks[i])
                                                   for i in range(len(breaks) - 1)])])

    def depth(t):
        i = min(max(np.searchsorted(breaks, t) - 1, 0), len(breaks) - 2)
        return cumulative[i] + 0.5 * (tau_at[i] + tau_of_t(t)) * (t - breaks[i])

    out = np.zeros(4)
    for lo, hi in zip(breaks[:-1], breaks[1:]):
        for c in range(3):
            integrand = lambda t, c=c: tf(field(o + t * d), c + 1) * tau_of_t(t) * np.exp(-depth(t))
            out[c] += integrate.quad(integrand, lo, hi, epsabs=1e-13, epsrel=1e-11, limit=200)[0]
    out[3] = 1 - np.exp(-depth(t1))
    return out


TF_POINTS = np.array([
    [0.0, 0.1, 0.2, 0.9, 0.3],
    [0.35, 0.9, 0.2, 0.1, 2.5],
    [0.5, 0.9, 0.9, 0.1, 0.0],
    [0.8, 0.2, 0.9, 0.6, 4.0],
    [1.2, 1.0, 1.0, 1.0, 1.0],
])


@pytest.mark.parametrize("mode, tol", [("exact", EXACT_TOL), ("preint", PREINT_TOL)])
@pytest.mark.parametrize("gradient", [(0.1, 0.2, 0.9), (0.0, 0.0, -1.1), (0.6, -0.3, 0.4)])
@pytest.mark.parametrize("thin", [True, False], ids=["thin-polynomial", "table-or-closed-form"])
def test02_linear_field_along_the_ray(mode, tol, gradient, thin):
    g = np.array(gradient)
    offset = 0.5 - 0.5 * g.sum() if g.sum() > 0 else 0.9
    field = lambda p: offset + np.dot(p, g)
    mesh = grid_mesh(5, lambda x, y, z: offset + g[0] * x + g[1] * y + g[2] * z)
    tf = tetvol.TransferFunction(TF_POINTS)
    camera = tetvol.Camera.perspective([0.45, 0.55, -1.6], [0.5, 0.5, 0.5], [0, 1, 0], 30)
    w, h = 9, 7
    result = tetvol.render(mesh, camera, w, h, tf=tf, mode=mode, early_termination=None, thin_polynomial=thin)
    o, d = camera.rays(w, h)
    length, near, far = box_lengths(o, d)
    checked = 0
    for j in range(h):
        for i in range(w):
            if length[j, i] < 1e-3:
                continue
            expected = expected_line(o[j, i], d[j, i], near[j, i], far[j, i], field, TF_POINTS)
            assert np.abs(result.rgba[j, i] - expected).max() < tol, (j, i, result.rgba[j, i], expected)
            checked += 1
    assert checked > 30
