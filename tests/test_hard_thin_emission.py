# SPDX-License-Identifier: GPL-3.0-or-later
"""Thin, bright media (issue 11, defect 6), against closed forms.

A segment of optical depth a + b emits C_f (1 - psi) + C_b (psi - zeta); for a thin one both
weights are of the order of its depth, far below one float ulp of 1, so they are evaluated as
polynomials without forming 1 - psi or psi - zeta (kernels/psi.h). Extinction from 1e-10 to 1e-2
per cell with colours up to 1e10 (emission of order 0.01 to 1), constant and linear transfer
functions, both modes, random grids and cameras: the colour within 2e-6 relative (beyond what the
float32 chord itself is off by), where the issue found 0 for an extinction of 1e-8 with colour 1e6
and an error of 1.9e-3 for 1e-6 with 1e4."""
import numpy as np
import pytest

import tetvol
from closed_forms import box_chord, box_grid, line_emission, linear_tf, random_view

REL_TOL = 2e-6
SIZE = 9


def random_case(rng):
    n = int(rng.integers(3, 8))
    h = float(np.exp(rng.uniform(np.log(0.05), np.log(5.0))))
    offset = rng.uniform(-2, 2, 3) * h * n
    split = int(rng.choice([5, 6]))
    tau = float(10 ** rng.uniform(-10, -2)) / h  # optical depth per cell 1e-10 to 1e-2
    brightness = float(10 ** rng.uniform(-2, 0))  # emission over a cell, about
    return n, h, offset, split, tau, brightness / (tau * h)


def check(rgba, expected, chord_slack, what):
    """Within REL_TOL relatively, besides what the float32 chord itself may be off by (a few 1e-7 of
    the box size: the emission of that much medium, chord_slack per channel, matters on short
    chords only)."""
    bound = REL_TOL * np.abs(expected) + chord_slack
    err = np.abs(rgba - expected)
    assert np.all(err <= bound), (what, rgba, expected, (err / np.maximum(np.abs(expected), 1e-30)).max())


@pytest.mark.parametrize("mode", ["exact", "preint"])
@pytest.mark.parametrize("seed", range(8))
def test01_constant_thin_bright_medium(mode, seed):
    """Constant extinction tau and colour C: C (1 - exp(-tau L)) per channel, to 2e-6 relative."""
    rng = np.random.default_rng(seed)
    n, h, offset, split, tau, color = random_case(rng)
    mesh, lo, hi = box_grid(n, h, offset, lambda x, y, z: np.full_like(x, 0.5), split=split)
    rgb = np.array([1.0, 0.37, 0.011]) * color
    tf = linear_tf(0.0, 1.0, tau, tau, rgb, rgb)
    camera = random_view(rng, lo, hi)
    result = tetvol.render(mesh, camera, SIZE, SIZE, tf=tf, mode=mode, early_termination=None)
    o, d = camera.rays(SIZE, SIZE)
    _, _, length = box_chord(o, d, lo, hi)
    inside = length > 1e-3 * h
    emitted = -np.expm1(-tau * length)
    expected = emitted[..., None] * rgb
    slack = 4e-7 * (hi - lo).max() * tau * rgb
    check(result.rgba[inside][:, :3], expected[inside], slack, (mode, tau, color))
    long = length > 0.3 * (hi - lo).max()
    assert long.sum() > 10
    check(result.rgba[long][:, :3], expected[long], 0.0, (mode, tau, color))
    assert np.abs(result.rgba[..., 3] - emitted).max() < 1e-6  # 1 - a float32 transmittance near 1
    assert inside.sum() > 20


@pytest.mark.parametrize("seed", range(6))
def test02_linear_thin_bright_medium(seed):
    """A linear field and a transfer function linear in it (extinction and colour varying along the
    rays): adaptive quadrature of the emission integral, in both modes."""
    rng = np.random.default_rng(100 + seed)
    n, h, offset, split, tau, color = random_case(rng)
    g = rng.normal(size=3) / (h * n)
    c0 = -float(g @ offset)
    mesh, lo, hi = box_grid(n, h, offset, lambda x, y, z: g[0] * x + g[1] * y + g[2] * z + c0, split=split)
    f_range = np.abs(g).sum() * h * (n - 1) * 1.01
    tf = linear_tf(-f_range, f_range, 0.2 * tau, tau, (0.2 * color, color, 0.5 * color), (color, 0.1 * color, color))
    camera = random_view(rng, lo, hi)
    o, d = camera.rays(SIZE, SIZE)
    t0, t1, length = box_chord(o, d, lo, hi)
    field = lambda p: p @ g + c0
    pixels = list(zip(*np.nonzero(length > 1e-3 * h)))[::4]  # a dozen rays: quadrature is slow
    expected = [line_emission(o[j, i], d[j, i], t0[j, i], t1[j, i], field, tf.points) for j, i in pixels]
    slack = 4e-7 * (hi - lo).max() * tau * color
    for mode in ("exact", "preint"):
        result = tetvol.render(mesh, camera, SIZE, SIZE, tf=tf, mode=mode, early_termination=None)
        for (j, i), e in zip(pixels, expected):
            check(result.rgba[j, i, :3], e[:3], slack, (mode, j, i, tau, color))
    assert len(pixels) >= 8


@pytest.mark.parametrize("mode", ["exact", "preint"])
def test03_reproducers(mode):
    """The issue's box [0, 4]^3: extinction 1e-8 with colour 1e6 (R was 0) and 1e-6 with 1e4."""
    mesh, lo, hi = box_grid(5, 1.0, (0, 0, 0), lambda x, y, z: np.full_like(x, 2.0))
    camera = tetvol.Camera.orthographic([-2.0, 1.3, 1.7], [2.0, 1.3, 1.7], [0, 0, 1], 1e-3)
    for tau, color in ((1e-8, 1e6), (1e-6, 1e4)):
        tf = linear_tf(0.0, 4.0, tau, tau, (color,) * 3, (color,) * 3)
        result = tetvol.render(mesh, camera, 1, 1, tf=tf, mode=mode, early_termination=None)
        expected = color * -np.expm1(-tau * 4.0)
        assert result.rgba[0, 0, 0] == pytest.approx(expected, rel=REL_TOL)


@pytest.mark.parametrize("mode", ["exact", "preint"])
@pytest.mark.parametrize("kind", ["linear split", "trilinear cells", "two media"])
def test05_alpha_of_a_thin_medium_is_relative(mode, kind):
    """Optical depths from 1e-12 to 1e-4 over the chord (tau 3e-8 over a few units, issue 25): alpha
    within 1e-5 relative of 1 - exp(-tau L), not 0 or twice its value (a float32 transmittance near
    1 holds nothing below 6e-8 of it). Linear tets, a grid's trilinear cells and two overlapping
    copies of a medium (the scene tracer), in the packet and the scalar loops."""
    rng = np.random.default_rng({"linear split": 1, "trilinear cells": 2, "two media": 3}[kind])
    for _ in range(6):
        n, h, offset, split, _, _ = random_case(rng)
        depth = 10 ** rng.uniform(-12, -4)
        tau = depth / (h * (n - 1))
        x = [offset[a] + h * np.arange(n) for a in range(3)]
        values = np.full((n, n, n), 0.5)
        m = np.array([[h, 0, 0, offset[0]], [0, h, 0, offset[1]], [0, 0, h, offset[2]], [0, 0, 0, 1.0]])
        mesh = tetvol.from_grid(values, m, split=6 if kind == "trilinear cells" else split,
                                tolerance=0 if kind == "trilinear cells" else None)
        lo, hi = np.array([a[0] for a in x]), np.array([a[-1] for a in x])
        camera = random_view(rng, lo, hi)
        scene = tetvol.Scene()
        copies = 2 if kind == "two media" else 1
        for k in range(copies):
            shift = np.eye(4)
            shift[0, 3] = 1e-6 * h * k  # not the same place: walked together, not merged
            scene.add(mesh, tf=linear_tf(0.0, 1.0, tau, tau, (0.6, 0.5, 0.4), (0.6, 0.5, 0.4)), transform=shift)
        o, d = camera.rays(SIZE, SIZE)
        _, _, length = box_chord(o, d, lo, hi)
        long = length > 0.3 * (hi - lo).max()
        assert long.sum() > 10
        expected = -np.expm1(-copies * tau * length)
        for simd in (True, False):
            alpha = tetvol.render(scene, camera, SIZE, SIZE, mode=mode, early_termination=None, simd=simd).rgba[..., 3]
            rel = np.abs(alpha[long] - expected[long]) / expected[long]
            assert rel.max() < 1e-5, (kind, mode, simd, depth, rel.max())
