# SPDX-License-Identifier: GPL-3.0-or-later
"""Plateaus (issue 11, defects 3-5), against closed forms.

Where the field is constant over faces, the walk's interpolated scalar is exactly that constant, and
stays within the face's values elsewhere (docs/method.md, The walk). From that:
  * an isovalue equal to a plateau's value: the isosurface is the boundary of {f >= c}, so a ray
    crossing between a plateau at c and lower values meets it once, a plateau at c bounded by higher
    values or by the mesh boundary shows nothing;
  * a plateau at a transfer function's jump takes the value after the jump (the transfer function's
    own convention, intervals [v_i, v_i+1)), and a piece of a segment ending or starting at the jump
    takes the limit from its own side;
  * so an opacity-0 isosurface at a jump value changes nothing.
Fields: constant, ramps into plateaus along an axis (kinks at node planes), label volumes (slabs
of constant labels with one-cell ramps between) and linear fields, on random grids, splits, cameras
and values."""
import numpy as np
import pytest

import tetvol
from closed_forms import box_chord, box_grid, composite_pieces, plane_camera, random_view, step_tf, threshold_pieces

EXACT_TOL = 1e-5
FLAT = tetvol.Shading(ambient=1.0, diffuse=0.0, specular=0.0)
BELOW, ABOVE = ((0.9, 0.2, 0.1), 0.4), ((0.1, 0.5, 1.0), 1.3)
SIZE = 11


def f32(x):
    return float(np.float32(x))


def random_grid(rng):
    n = int(rng.integers(4, 8))
    h = float(np.exp(rng.uniform(np.log(0.1), np.log(4.0))))
    offset = rng.uniform(-2, 2, 3) * h * n
    return n, h, offset, int(rng.choice([5, 6]))


def near_values(c):
    """c and the float32 values next to it: all equal to, or next to, the plateau's value."""
    c32 = np.float32(c)
    return [float(c32), float(np.nextafter(c32, np.float32(-np.inf))), float(np.nextafter(c32, np.float32(np.inf)))]


def rays(camera):
    o, d = camera.rays(SIZE, SIZE)
    return o.reshape(-1, 3), d.reshape(-1, 3)


def render(mesh, camera, **kwargs):
    args = dict(mode="exact", early_termination=None, shading=FLAT)
    args.update(kwargs)
    result = tetvol.render(mesh, camera, SIZE, SIZE, **args)
    assert result.stats["step_cap_hits"] == 0 and result.stats["nan_pixels"] == 0
    return result.rgba.reshape(-1, 4)


@pytest.mark.parametrize("seed", range(6))
def test01_constant_field_has_no_isosurface_at_its_value(seed):
    """A constant field c (random c, grid, split, camera): no surface at c, nor at the float32 values
    next to it (the issue: 634 of 33^2 pixels showed one at c, 305 at c - 1e-7); a transfer function
    jumping at c gives the value after the jump everywhere."""
    rng = np.random.default_rng(seed)
    n, h, offset, split = random_grid(rng)
    c = f32(rng.uniform(-5, 5))
    mesh, lo, hi = box_grid(n, h, offset, lambda x, y, z: np.full_like(x, c), split=split)
    camera = random_view(rng, lo, hi)
    for value in near_values(c):
        rgba = render(mesh, camera, isosurfaces=[tetvol.Isosurface(value, (1, 1, 1), 0.5)])
        assert np.all(rgba == 0), (value, (rgba[:, 3] > 0).sum())
    below, above = ((0.9, 0.2, 0.1), 0.4 / h), ((0.1, 0.5, 1.0), 1.3 / h)
    tf = step_tf(c, below, above, c, c)
    o, d = rays(camera)
    _, _, length = box_chord(o, d, lo, hi)
    alpha = -np.expm1(-above[1] * length)
    expected = np.concatenate([np.outer(alpha, above[0]), alpha[:, None]], axis=1)
    for isos in ([], [tetvol.Isosurface(c, (1, 1, 1), 0.0)], [tetvol.Isosurface(c, (1, 1, 1), 0.7)]):
        for mode in ("exact", "preint"):
            rgba = render(mesh, camera, tf=tf, isosurfaces=isos, mode=mode)
            tol = EXACT_TOL if mode == "exact" else 2e-4
            assert np.abs(rgba - expected).max() < tol, (mode, isos)
    assert (length > 0).sum() > 30


def ramp_plateau_field(rng, n, h, offset):
    """A field of x_axis alone: ramps (up or down) into and out of a plateau at a node value c that
    spans at least two node planes. Returns the node values per plane, the axis and c."""
    axis = int(rng.integers(0, 3))
    X = offset[axis] + h * np.arange(n)
    first = int(rng.integers(0, n - 2))
    last = int(rng.integers(first + 1, n))
    c = f32(rng.uniform(-3, 3))
    slope_in, slope_out = rng.uniform(0.3, 1.5, 2) / h * rng.choice([-1.0, 1.0], 2)
    F = np.full(n, c)
    F[:first] = c - slope_in * (X[first] - X[:first])
    F[last + 1:] = c + slope_out * (X[last + 1:] - X[last])
    return axis, X, F.astype(np.float32).astype(np.float64), c


def profile_mesh(n, h, offset, axis, F, split):
    return box_grid(n, h, offset, lambda *p: np.interp(p[axis], offset[axis] + h * np.arange(n), F), split=split)


@pytest.mark.parametrize("seed", range(8))
def test02_ramps_into_a_plateau(seed):
    """Ramps from below and from above into a plateau at c, whose value c is an isovalue and a jump
    of the transfer function: the volume takes the lower side off the plateau and the upper on it, a
    surface at c appears where the ray passes between {f < c} and the plateau, an opacity-0 one
    changes nothing, and isovalues next to c see the ramps alone."""
    rng = np.random.default_rng(100 + seed)
    n, h, offset, split = random_grid(rng)
    axis, X, F, c = ramp_plateau_field(rng, n, h, offset)
    mesh, lo, hi = profile_mesh(n, h, offset, axis, F, split)
    camera = random_view(rng, lo, hi)
    o, d = rays(camera)
    t0, t1, length = box_chord(o, d, lo, hi)
    below, above = (BELOW[0], BELOW[1] / h), (ABOVE[0], ABOVE[1] / h)
    tf = step_tf(c, below, above, F.min(), F.max())
    surface = ((1.0, 0.9, 0.3), 0.6)
    plain = render(mesh, camera, tf=tf)
    invisible = render(mesh, camera, tf=tf, isosurfaces=[tetvol.Isosurface(c, (1, 1, 1), 0.0)])
    shown = render(mesh, camera, tf=tf, isosurfaces=[tetvol.Isosurface(c, *surface)])
    surface_only = render(mesh, camera, isosurfaces=[tetvol.Isosurface(c, *surface)])
    crossings = 0
    for i in np.nonzero(length > 0)[0]:
        f_of_t = lambda t: np.interp(o[i, axis] + t * d[i, axis], X, F)
        breaks = [(x - o[i, axis]) / d[i, axis] for x in X] if d[i, axis] != 0 else []
        pieces = threshold_pieces(t0[i], t1[i], f_of_t, breaks, c)
        volume, _ = composite_pieces(pieces, below, above)
        with_surface, hits = composite_pieces(pieces, below, above, surface)
        alone, _ = composite_pieces(pieces, ((0, 0, 0), 0.0), ((0, 0, 0), 0.0), surface)
        assert np.abs(plain[i] - volume).max() < EXACT_TOL, (i, plain[i], volume, pieces)
        assert np.array_equal(invisible[i], plain[i])
        assert np.abs(shown[i] - with_surface).max() < EXACT_TOL, (i, shown[i], with_surface, pieces)
        assert np.abs(surface_only[i] - alone).max() < 1e-6, (i, surface_only[i], hits, pieces)
        crossings += hits
    assert not np.any(plain[length == 0])
    # Isovalues just off c: the plateau is above (or below) them, only ramps can cross them.
    for value in near_values(c)[1:]:
        rgba = render(mesh, camera, isosurfaces=[tetvol.Isosurface(value, (1, 1, 1), 0.5)])
        ramps = (F < value).any() and (F > value).any()
        assert ramps or np.all(rgba == 0)
        assert np.all((np.abs(rgba[:, 3] - 0.5) < 1e-6) | (np.abs(rgba[:, 3] - 0.75) < 1e-6) | (rgba[:, 3] == 0))


@pytest.mark.parametrize("seed", range(8))
def test03_label_volumes(seed):
    """Slabs of integer labels (each at least two node planes wide, one-cell ramps between), an
    isovalue at each label: one surface per passage between {f < c} and {f >= c}, none at the
    smallest label, and no ray reaches the early-termination cap (the issue: 2,182 pixels did)."""
    rng = np.random.default_rng(200 + seed)
    n = int(rng.integers(7, 10))
    h = float(np.exp(rng.uniform(np.log(0.1), np.log(4.0))))
    offset = rng.uniform(-2, 2, 3) * h * n
    split = int(rng.choice([5, 6]))
    axis = int(rng.integers(0, 3))
    labels, F = rng.permutation([1.0, 2.0, 3.0]), np.zeros(n)
    cuts = np.sort(rng.choice(np.arange(2, n - 1), 2, replace=False))
    while np.diff(np.concatenate([[0], cuts, [n]])).min() < 2:
        cuts = np.sort(rng.choice(np.arange(2, n - 1), 2, replace=False))
    F[:cuts[0]], F[cuts[0]:cuts[1]], F[cuts[1]:] = labels
    X = offset[axis] + h * np.arange(n)
    mesh, lo, hi = profile_mesh(n, h, offset, axis, F, split)
    camera = random_view(rng, lo, hi)
    o, d = rays(camera)
    t0, t1, length = box_chord(o, d, lo, hi)
    for c in (1.0, 2.0, 3.0):
        surface = ((0.8, 0.8, 0.8), 0.05)
        rgba = render(mesh, camera, isosurfaces=[tetvol.Isosurface(c, *surface)], early_termination=0.999)
        if c == 1.0:
            assert np.all(rgba == 0)
        for i in np.nonzero(length > 0)[0]:
            f_of_t = lambda t: np.interp(o[i, axis] + t * d[i, axis], X, F)
            breaks = [(x - o[i, axis]) / d[i, axis] for x in X] if d[i, axis] != 0 else []
            pieces = threshold_pieces(t0[i], t1[i], f_of_t, breaks, c)
            expected, hits = composite_pieces(pieces, ((0, 0, 0), 0.0), ((0, 0, 0), 0.0), surface)
            assert hits <= 2
            assert np.abs(rgba[i] - expected).max() < 1e-6, (c, i, rgba[i], hits)
        # A transfer function jumping at the label: lower side off {f >= c}, upper side on it.
        below, above = (BELOW[0], BELOW[1] / h), (ABOVE[0], ABOVE[1] / h)
        tf = step_tf(c, below, above, 1.0, 3.0)
        rgba = render(mesh, camera, tf=tf, isosurfaces=[tetvol.Isosurface(c, (1, 1, 1), 0.0)])
        for i in np.nonzero(length > 0)[0]:
            f_of_t = lambda t: np.interp(o[i, axis] + t * d[i, axis], X, F)
            breaks = [(x - o[i, axis]) / d[i, axis] for x in X] if d[i, axis] != 0 else []
            expected, _ = composite_pieces(threshold_pieces(t0[i], t1[i], f_of_t, breaks, c), below, above)
            assert np.abs(rgba[i] - expected).max() < EXACT_TOL, (c, i, rgba[i], expected)


@pytest.mark.parametrize("seed", range(6))
def test04_linear_field_with_a_jump_and_an_invisible_isosurface(seed):
    """A linear field, a transfer function jumping at a random value c inside its range, and an
    opacity-0 isosurface at c: the optical depth is the lower extinction times the length below c
    plus the upper one times the length above (the issue: 1.889 instead of 0.842)."""
    rng = np.random.default_rng(300 + seed)
    n, h, offset, split = random_grid(rng)
    g = rng.normal(size=3) / (h * n)
    c0 = -float(g @ offset)
    mesh, lo, hi = box_grid(n, h, offset, lambda x, y, z: g[0] * x + g[1] * y + g[2] * z + c0, split=split)
    values = mesh.point_data["value"]
    c = f32(rng.uniform(np.quantile(values, 0.3), np.quantile(values, 0.7)))
    below, above = (BELOW[0], BELOW[1] / h), (ABOVE[0], ABOVE[1] / h)
    tf = step_tf(c, below, above, values.min(), values.max())
    camera = random_view(rng, lo, hi)
    o, d = rays(camera)
    t0, t1, length = box_chord(o, d, lo, hi)
    for isos in ([], [tetvol.Isosurface(c, (1, 1, 1), 0.0)]):
        rgba = render(mesh, camera, tf=tf, isosurfaces=isos)
        for i in np.nonzero(length > 0)[0]:
            f_of_t = lambda t: (o[i] + t * d[i]) @ g + c0
            expected, _ = composite_pieces(threshold_pieces(t0[i], t1[i], f_of_t, [], c), below, above)
            assert np.abs(rgba[i] - expected).max() < EXACT_TOL, (isos, i, rgba[i], expected)


def test05_reproducers():
    """The issue's scenes on the 5^3 box [0, 4]^3 (6-split)."""
    mesh, lo, hi = box_grid(5, 1.0, (0, 0, 0), lambda x, y, z: np.full_like(x, 2.0))
    camera = tetvol.Camera.perspective([6.5, -3, 5.5], [2, 2, 2], [0, 0, 1], 40)
    for value in (2.0, 1.9999999):
        result = tetvol.render(mesh, camera, 33, 33, isosurfaces=[tetvol.Isosurface(value, (1, 1, 1), 0.5)],
                               early_termination=None)
        assert np.all(result.rgba == 0)
    tf = step_tf(2.0, ((1, 0, 0), 0.3), ((0, 1, 0), 0.6), 2.0, 2.0)
    result = tetvol.render(mesh, camera, 33, 33, tf=tf, mode="exact", early_termination=None)
    inside = result.rgba[..., 3] > 0
    assert inside.sum() > 600 and np.all(result.rgba[..., 0] == 0)  # the upper side, always
    # x + 0.5 y, extinction 0.3 below 2 and 3.0 from 2, an opacity-0 isosurface at 2.
    mesh = box_grid(5, 1.0, (0, 0, 0), lambda x, y, z: x + 0.5 * y)[0]
    tf = step_tf(2.0, ((1, 1, 1), 0.3), ((1, 1, 1), 3.0), 0.0, 6.0)
    camera = tetvol.Camera.perspective([6.5, -3, 5.5], [0.2, 1.0, 2.0], [0, 0, 1], 1e-3)
    o, d = camera.rays(1, 1)
    t0, t1, _ = box_chord(o[0, 0], d[0, 0], lo, hi)
    pieces = threshold_pieces(t0, t1, lambda t: (o[0, 0] + t * d[0, 0]) @ [1, 0.5, 0], [], 2.0)
    depth = sum(length * (3.0 if above else 0.3) for length, above in pieces)
    for isos in ([], [tetvol.Isosurface(2.0, (1, 1, 1), 0.0)]):
        result = tetvol.render(mesh, camera, 1, 1, tf=tf, isosurfaces=isos, mode="exact", early_termination=None)
        assert -np.log1p(-float(result.rgba[0, 0, 3])) == pytest.approx(depth, rel=1e-5)


@pytest.mark.parametrize("seed", range(6))
def test06_rays_in_node_planes_meet_plateau_edges_exactly(seed):
    """Rays lying in a node plane cross the plateau's boundary plane on edges of the plateau's value
    (both vertices at c): the scalar there is exactly c, so the isosurface at c is met once per
    passage, at the edge (depth exact), and the jump's sides split the chord at the same place."""
    rng = np.random.default_rng(600 + seed)
    n, h, offset, split = random_grid(rng)
    axis, X, F, c = ramp_plateau_field(rng, n, h, offset)
    mesh, lo, hi = profile_mesh(n, h, offset, axis, F, split)
    plane = (axis + 1 + seed % 2) % 3  # a node plane x_plane = const, containing the field's axis
    normal = np.eye(3)[plane]
    below, above = (BELOW[0], BELOW[1] / h), (ABOVE[0], ABOVE[1] / h)
    tf = step_tf(c, below, above, F.min(), F.max())
    surface = ((1.0, 0.9, 0.3), 0.6)
    for k in range(3):
        d = np.cross(normal, rng.normal(size=3))
        d[plane] = 0.0
        d /= np.linalg.norm(d)
        eye = 0.5 * (lo + hi) - 3.0 * (hi - lo).max() * d
        eye[plane] = offset[plane] + h * int(rng.integers(0, n - 1))  # not the top plane: inside
        camera = plane_camera(eye, d, normal, 1.4 * (hi - lo).max(), 23)
        o, dirs = camera.rays(23, 1)
        o, dirs = o[0], dirs[0]
        t0, t1, length = box_chord(o, dirs, lo, hi)
        shown = tetvol.render(mesh, camera, 23, 1, tf=tf, isosurfaces=[tetvol.Isosurface(c, *surface)],
                              mode="exact", early_termination=None, shading=FLAT)
        alone = tetvol.render(mesh, camera, 23, 1, isosurfaces=[tetvol.Isosurface(c, *surface)],
                              early_termination=None, shading=FLAT)
        for i in np.nonzero(length > 0)[0]:
            f_of_t = lambda t: np.interp(o[i, axis] + t * dirs[i, axis], X, F)
            breaks = [(x - o[i, axis]) / dirs[i, axis] for x in X] if dirs[i, axis] != 0 else []
            pieces = threshold_pieces(t0[i], t1[i], f_of_t, breaks, c)
            expected, hits = composite_pieces(pieces, below, above, surface)
            assert np.abs(shown.rgba[0, i] - expected).max() < EXACT_TOL, (k, i, shown.rgba[0, i], expected)
            first = None
            for j in range(1, len(pieces)):
                if pieces[j][1] != pieces[j - 1][1]:
                    first = t0[i] + sum(p[0] for p in pieces[:j])
                    break
            if first is None:
                assert alone.depth[0, i] == np.inf and alone.rgba[0, i, 3] == 0
            else:
                assert alone.depth[0, i] == pytest.approx(first, abs=1e-5 * h), (k, i, alone.depth[0, i], first)
                assert alone.rgba[0, i, 3] == pytest.approx(1 - 0.4 ** hits, abs=1e-6)


@pytest.mark.parametrize("split", [5, 6])
def test07_rays_in_a_boundary_plane_meet_plateau_edges_beside_other_values(split):
    """Rays in the plane of the box's face x = lo (inside by the perturbation rule) cross the edge
    where a plateau at c begins within that face, while the tets they pass through (on the face's
    inner side) have lower values at their other vertices: the scalar at the edge is exactly c
    (its two vertices' value), so the surface is met once and exactly there. A weighted sum
    clamped to the face's range missed or misplaced 63 % of these hits."""
    rng = np.random.default_rng(700 + split)
    checked = 0
    for k in range(12):
        n, h, offset, _ = random_grid(rng)
        Y = offset[1] + h * np.arange(n)
        K = int(rng.integers(1, n - 1))
        c = f32(rng.uniform(-3, 3))
        F = np.where(np.arange(n) >= K, c, c - rng.uniform(0.3, 1.5) / h * (Y[K] - Y))
        drop = rng.uniform(0.2, 1.0)
        field = lambda x, y, z: (np.interp(y, Y, F) - drop * (x - offset[0]) / h).astype(np.float32).astype(float)
        mesh, lo, hi = box_grid(n, h, offset, field, split=split)
        d = np.array([0.0, rng.uniform(0.2, 1.0), rng.normal()])
        d /= np.linalg.norm(d)
        eye = 0.5 * (lo + hi) - 3.0 * (hi - lo).max() * d
        eye[0] = lo[0]
        camera = plane_camera(eye, d, [1, 0, 0], 1.4 * (hi - lo).max(), 23)
        result = tetvol.render(mesh, camera, 23, 1, isosurfaces=[tetvol.Isosurface(c, (1, 1, 1), 0.5)],
                               early_termination=None)
        o, dirs = camera.rays(23, 1)
        t0, t1, length = box_chord(o[0], dirs[0], lo, hi)
        t_edge = (Y[K] - o[0, :, 1]) / dirs[0, :, 1]
        crosses = (length > 0) & (t_edge > t0 + 1e-6 * h) & (t_edge < t1 - 1e-6 * h)
        assert np.abs(result.depth[0, crosses] - t_edge[crosses]).max(initial=0) < 1e-5 * h
        assert np.all(np.abs(result.rgba[0, crosses, 3] - 0.5) < 1e-6)
        assert np.all(result.rgba[0, ~crosses, 3] == 0)
        checked += int(crosses.sum())
    assert checked > 100
