# SPDX-License-Identifier: GPL-3.0-or-later
"""Closed forms for renders of boxes: grids over a box, exact chord lengths of lines through it in
float64 (with tetvol's rule for a line lying in one of its face planes), the optical depth of
constant and linear fields along a line, and the emission integral by adaptive quadrature."""
from __future__ import annotations

import numpy as np
from scipy import integrate

import tetvol


def box_grid(n, h, offset, f, split=6, active=None):
    """An n^3-node grid of spacing h from `offset`, values f(x, y, z) at the nodes; with the box's
    corners lo, hi (float64, exactly the mesh's extreme node coordinates)."""
    n = (n, n, n) if np.isscalar(n) else tuple(n)
    offset = np.asarray(offset, dtype=np.float64)
    matrix = np.array([[h, 0, 0, offset[0]], [0, h, 0, offset[1]], [0, 0, h, offset[2]], [0, 0, 0, 1.0]])
    axes = [offset[a] + h * np.arange(n[a]) for a in range(3)]
    x, y, z = np.meshgrid(*axes, indexing="ij")
    mesh = tetvol.from_grid(f(x, y, z), matrix, split=split, active=active)
    return mesh, mesh.points.min(axis=0), mesh.points.max(axis=0)


def box_chord(o, d, lo, hi):
    """Entry and exit parameters and chord length of the lines o + t d (..., 3), t unbounded (an
    orthographic camera sees the whole line), through the box [lo, hi]. A line parallel to an axis
    slab is inside it when lo <= o < hi: a line lying in a face plane x_i = c is taken on its side
    of increasing x_i, tetvol's rule (docs/method.md, The walk)."""
    o, d = np.asarray(o, dtype=np.float64), np.asarray(d, dtype=np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        t0, t1 = (lo - o) / d, (hi - o) / d
    near = np.where(d != 0, np.minimum(t0, t1), -np.inf).max(axis=-1)
    far = np.where(d != 0, np.maximum(t0, t1), np.inf).min(axis=-1)
    outside = np.any((d == 0) & ((o < lo) | (o >= hi)), axis=-1)
    length = np.where(outside | ~(far > near), 0.0, far - near)
    return near, far, length


def plane_camera(eye, forward, normal, span, width):
    """An orthographic camera of one row of `width` pixels whose rays all lie in the plane through
    `eye` with unit `normal`: they run along `forward` (in the plane) and are spread over `span`
    across it. The row's centre line has y = 0 exactly, so every ray origin is eye + x right."""
    eye, forward, normal = (np.asarray(v, dtype=np.float64) for v in (eye, forward, normal))
    return tetvol.Camera.orthographic(eye, eye + forward, normal, span / width)


def linear_tf(f_lo, f_hi, tau_lo, tau_hi, color_lo=(1.0, 1.0, 1.0), color_hi=(1.0, 1.0, 1.0)):
    """A transfer function linear in the scalar over [f_lo, f_hi] (and constant beyond)."""
    return tetvol.TransferFunction([(f_lo, *color_lo, tau_lo), (f_hi, *color_hi, tau_hi)])


def linear_depth(o, d, t0, t1, field, tf_points):
    """Optical depth of a field linear along the line, under a transfer function linear over the
    field's range there: the chord times the mean of the extinction at its ends."""
    tau = lambda t: np.interp(field(o + t * d), tf_points[:, 0], tf_points[:, 4])
    return (t1 - t0) * 0.5 * (tau(t0) + tau(t1))


def line_emission(o, d, t0, t1, field, tf_points, breaks=()):
    """Premultiplied RGBA of the emission-absorption integral along o + t d, t0 <= t <= t1, for a
    field linear between the given break points (and the points where it meets a control value),
    by adaptive quadrature; independent of psi and of the reference renderer."""
    v = tf_points[:, 0]

    def tf(s, c):
        return np.interp(s, v, tf_points[:, c])

    points = {t0, t1} | {t for t in breaks if t0 < t < t1}
    f0, f1 = field(o + t0 * d), field(o + t1 * d)
    if f1 != f0:
        points |= {t0 + (c - f0) / (f1 - f0) * (t1 - t0) for c in v if 0 < (c - f0) / (f1 - f0) < 1}
    points = sorted(points)
    tau_of_t = lambda t: tf(field(o + t * d), 4)
    depth_at = [0.0]
    for a, b in zip(points[:-1], points[1:]):
        depth_at.append(depth_at[-1] + integrate.quad(tau_of_t, a, b, epsabs=1e-14, epsrel=1e-12)[0])

    def depth(t):
        i = min(max(np.searchsorted(points, t) - 1, 0), len(points) - 2)
        return depth_at[i] + integrate.quad(tau_of_t, points[i], t, epsabs=1e-14, epsrel=1e-12)[0]

    out = np.zeros(4)
    for a, b in zip(points[:-1], points[1:]):
        for c in range(3):
            integrand = lambda t, c=c: tf(field(o + t * d), c + 1) * tau_of_t(t) * np.exp(-depth(t))
            out[c] += integrate.quad(integrand, a, b, epsabs=1e-13, epsrel=1e-11, limit=200)[0]
    out[3] = -np.expm1(-depth_at[-1])
    return out


def random_view(rng, lo, hi, fov=30.0):
    """A perspective camera from a random direction outside the box, looking near its centre."""
    centre, size = 0.5 * (lo + hi), float((hi - lo).max())
    direction = rng.normal(size=3)
    eye = centre + 2.2 * size * direction / np.linalg.norm(direction)
    target = centre + rng.uniform(-0.15, 0.15, 3) * size
    up = np.cross(target - eye, rng.normal(size=3))
    return tetvol.Camera.perspective(eye, target, up, fov)


def threshold_pieces(t0, t1, f_of_t, breaks, c):
    """The line's stretch [t0, t1] cut where a field (linear between the given break points)
    meets c: pieces (length, above) with above = f >= c on the piece (a plateau at c is above)."""
    cuts = [t0] + sorted(t for t in breaks if t0 < t < t1) + [t1]
    points = {t0, t1}
    for a, b in zip(cuts[:-1], cuts[1:]):
        fa, fb = f_of_t(a), f_of_t(b)
        points |= {a, b}
        if (fa - c) * (fb - c) < 0:
            points.add(a + (c - fa) / (fb - fa) * (b - a))
    points = sorted(points)
    return [(b - a, f_of_t(0.5 * (a + b)) >= c) for a, b in zip(points[:-1], points[1:]) if b > a]


def composite_pieces(pieces, below, above, surface=None):
    """Premultiplied RGBA of pieces (length, above) of constant colour and extinction, `below` or
    `above` ((r, g, b), tau) by side; `surface` ((r, g, b), opacity) is composited unshaded
    wherever consecutive pieces change side (an isosurface at the threshold)."""
    rgb, transmittance, hits = np.zeros(3), 1.0, 0
    for k, (length, side) in enumerate(pieces):
        if surface is not None and k > 0 and side != pieces[k - 1][1]:
            color, opacity = surface
            rgb += transmittance * opacity * np.asarray(color)
            transmittance *= 1.0 - opacity
            hits += 1
        color, tau = above if side else below
        rgb += transmittance * np.asarray(color) * -np.expm1(-tau * length)
        transmittance *= np.exp(-tau * length)
    return np.concatenate([rgb, [1.0 - transmittance]]), hits


def step_tf(c, below, above, f_lo, f_hi):
    """A transfer function constant on each side of a jump at c (the value at c is the upper one)."""
    (cb, tb), (ca, ta) = below, above
    return tetvol.TransferFunction([(min(f_lo, c) - 1.0, *cb, tb), (c, *cb, tb), (c, *ca, ta),
                                    (max(f_hi, c) + 1.0, *ca, ta)])
