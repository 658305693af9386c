# SPDX-License-Identifier: GPL-3.0-or-later
"""Rays lying in face planes (issue 11, defects 1 and 2), against closed forms.

A ray in a boundary face plane of a box is inside or outside as the walk's symbolic perturbation
puts it: on the side of increasing x_i for the plane x_i = c (docs/method.md, The walk), so it sees
the whole chord of the bottom faces' planes and nothing of the top faces'. A ray in an interior face
plane sees the line integral of the field along it, whichever side it is on. Every instance is a
row of pixels in one plane (an orthographic camera whose one row lies in it): boundary and interior
axis planes, the 6-split's diagonal planes x_i - x_j = c and the 5-split's planes +-x +-y +-z = c,
with random in-plane directions, offsets, grid sizes and scales, constant and linear fields."""
import numpy as np
import pytest

import tetvol
from closed_forms import box_chord, box_grid, line_emission, linear_depth, linear_tf, plane_camera

EXACT_TOL = 1e-5
PREINT_TOL = 2e-4
WIDTH = 23


def random_box(rng, split):
    n = int(rng.integers(3, 8))
    h = float(np.exp(rng.uniform(np.log(0.05), np.log(5.0))))
    offset = rng.uniform(-3, 3, 3) * h * n
    return n, h, offset


def in_plane_direction(rng, normal):
    """A random unit direction orthogonal to `normal`, oblique to the axes within the plane."""
    d = np.cross(normal, rng.normal(size=3))
    return d / np.linalg.norm(d)


def render_row(mesh, camera, tf, mode, **kwargs):
    result = tetvol.render(mesh, camera, WIDTH, 1, tf=tf, mode=mode, early_termination=None, **kwargs)
    assert result.stats["step_cap_hits"] == 0 and result.stats["degenerate_steps"] == 0
    o, d = camera.rays(WIDTH, 1)
    return result.rgba[0], o[0], d[0]


def boundary_cases(rng, count):
    """(split, n, h, offset, axis, side, direction) for rays in boundary planes x_axis = lo or hi,
    directions oblique in the plane (one zero component) or along an edge direction of the box."""
    for k in range(count):
        split = (5, 6)[k % 2]
        n, h, offset = random_box(rng, split)
        axis, side = k % 3, (k // 3) % 2
        normal = np.eye(3)[axis]
        d = in_plane_direction(rng, normal)
        if k % 7 == 3:  # along a box edge: two zero components
            d = np.eye(3)[(axis + 1) % 3] * rng.choice([-1.0, 1.0])
        d[axis] = 0.0
        yield split, n, h, offset, axis, side, d / np.linalg.norm(d)


@pytest.mark.parametrize("mode, tol", [("exact", EXACT_TOL), ("preint", PREINT_TOL)])
def test01_rays_in_boundary_face_planes_are_inside_below_and_outside_above(mode, tol):
    """Constant extinction: every pixel is 0 (a top face's plane) or the whole chord's opacity
    (a bottom face's plane), never in between, on 24 planes x 23 rays."""
    rng = np.random.default_rng(101)
    seen_inside = 0
    for split, n, h, offset, axis, side, d in boundary_cases(rng, 24):
        mesh, lo, hi = box_grid(n, h, offset, lambda x, y, z: np.full_like(x, 0.5), split=split)
        tau = 0.7 / h
        tf = linear_tf(0.0, 1.0, tau, tau, (0.9, 0.5, 0.2), (0.9, 0.5, 0.2))
        normal = np.eye(3)[axis]
        centre = 0.5 * (lo + hi)
        eye = centre - 3.0 * (hi - lo).max() * d
        eye[axis] = (lo, hi)[side][axis]
        camera = plane_camera(eye, d, normal, 1.6 * (hi - lo).max(), WIDTH)
        rgba, o, dirs = render_row(mesh, camera, tf, mode)
        _, _, length = box_chord(o, dirs, lo, hi)
        if side == 1:
            assert np.all(length == 0)
        alpha = -np.expm1(-tau * length)
        expected = np.concatenate([np.outer(alpha, (0.9, 0.5, 0.2)), alpha[:, None]], axis=1)
        err = np.abs(rgba - expected).max()
        assert err < tol, (split, n, h, axis, side, d, rgba[:, 3], alpha)
        seen_inside += int((length > 0).sum())
    assert seen_inside > 150


def interior_planes(rng, split, count):
    """(n, h, offset, normal, point on the plane) for interior face planes of the split: node planes
    x_i = c; for the 6-split also x_i - x_j = c; for the 5-split x +- y +- z = c through the faces
    of its central tets."""
    for k in range(count):
        n, h, offset = random_box(rng, split)
        node = rng.integers(1, n - 1, 3)
        point = offset + h * node
        kind = k % 2
        if kind == 0:
            normal = np.eye(3)[k % 3]
        elif split == 6:
            i, j = [(0, 1), (1, 2), (0, 2)][(k // 2) % 3]
            normal = np.zeros(3)
            normal[i], normal[j] = 1.0, -1.0
        else:
            signs = [(1, 1, 1), (1, -1, -1), (-1, 1, -1), (-1, -1, 1)][(k // 2) % 4]
            normal = np.array(signs, dtype=float)
            # A face plane of the 5-split: through corner (0,0,0) + node of an even cell's central tet
            # (x - y - z = 0 and its mirror images) or the face (1,1,0), (1,0,1), (0,1,1) of it.
            if (node.sum() % 2) == 1:
                node = node - np.array([1, 0, 0])
            point = offset + h * node
            if signs == (1, 1, 1):
                point = offset + h * (node + np.array([1.0, 1.0, 0.0]))
        yield n, h, offset, normal / np.linalg.norm(normal), point


@pytest.mark.parametrize("split", [5, 6])
@pytest.mark.parametrize("mode, tol", [("exact", EXACT_TOL), ("preint", PREINT_TOL)])
def test02_rays_in_interior_face_planes_see_the_chord(split, mode, tol):
    """Constant extinction, 16 planes x 23 rays per split: the opacity of the exact chord (an
    overshoot at an edge-on face used to add up to a tenth of a cell)."""
    rng = np.random.default_rng(202 + split)
    for n, h, offset, normal, point in interior_planes(rng, split, 16):
        mesh, lo, hi = box_grid(n, h, offset, lambda x, y, z: np.full_like(x, 0.5), split=split)
        tau = 0.9 / h
        tf = linear_tf(0.0, 1.0, tau, tau)
        d = in_plane_direction(rng, normal)
        eye = point - 3.0 * (hi - lo).max() * d
        camera = plane_camera(eye, d, normal, 1.4 * (hi - lo).max(), WIDTH)
        rgba, o, dirs = render_row(mesh, camera, tf, mode)
        _, _, length = box_chord(o, dirs, lo, hi)
        alpha = -np.expm1(-tau * length)
        assert np.abs(rgba[:, 3] - alpha).max() < tol, (n, h, normal, d, rgba[:, 3], alpha)
        assert np.abs(rgba[:, 0] - alpha).max() < tol
        assert (length > 0).sum() >= 3


@pytest.mark.parametrize("split", [5, 6])
def test03_linear_fields_along_rays_in_face_planes(split):
    """A linear field and a transfer function linear in it: the optical depth is the chord times the
    mean extinction of its ends (14 planes x 23 rays), and the colour (varying with the field)
    matches adaptive quadrature on a sample of the rays."""
    rng = np.random.default_rng(303 + split)
    quadrature_checks = 0
    for k, (n, h, offset, normal, point) in enumerate(interior_planes(rng, split, 14)):
        g = rng.normal(size=3) / (h * n)
        c0 = -float(g @ offset)
        field = lambda p: p @ g + c0
        mesh, lo, hi = box_grid(n, h, offset, lambda x, y, z: g[0] * x + g[1] * y + g[2] * z + c0, split=split)
        f_range = np.abs(g).sum() * h * (n - 1) * 1.01
        tf = linear_tf(-f_range, f_range, 0.05 / h, 1.6 / h, (0.1, 0.3, 0.9), (1.0, 0.6, 0.1))
        d = in_plane_direction(rng, normal)
        eye = point - 3.0 * (hi - lo).max() * d
        camera = plane_camera(eye, d, normal, 1.4 * (hi - lo).max(), WIDTH)
        rgba, o, dirs = render_row(mesh, camera, tf, "exact")
        t0, t1, length = box_chord(o, dirs, lo, hi)
        for i in np.nonzero(length > 0)[0]:
            depth = linear_depth(o[i], dirs[i], t0[i], t1[i], field, tf.points)
            assert abs(rgba[i, 3] + np.expm1(-depth)) < EXACT_TOL, (k, i, rgba[i], depth)
            if i % 5 == 0:
                expected = line_emission(o[i], dirs[i], t0[i], t1[i], field, tf.points)
                assert np.abs(rgba[i] - expected).max() < EXACT_TOL, (k, i, rgba[i], expected)
                quadrature_checks += 1
        assert not np.any(rgba[length == 0])
    assert quadrature_checks >= 20


@pytest.mark.parametrize("split", [5, 6])
def test04_eye_at_the_height_of_a_node_plane(split):
    """Horizontal rays from an eye whose height equals a grid plane: the whole row lies in that
    plane, interior or boundary; linear field in x and y."""
    rng = np.random.default_rng(404 + split)
    for k in range(8):
        n, h, offset = random_box(rng, split)
        g = np.array([rng.normal(), rng.normal(), 0.0]) / (h * n)
        c0 = -float(g @ offset)
        mesh, lo, hi = box_grid(n, h, offset, lambda x, y, z: g[0] * x + g[1] * y + c0, split=split)
        f_range = np.abs(g).sum() * h * (n - 1) * 1.01
        tf = linear_tf(-f_range, f_range, 0.1 / h, 1.2 / h)
        d = in_plane_direction(rng, np.array([0.0, 0.0, 1.0]))
        d[2] = 0.0
        eye = 0.5 * (lo + hi) - 3.0 * (hi - lo).max() * d
        eye[2] = offset[2] + h * (k % n)
        camera = plane_camera(eye, d / np.linalg.norm(d), [0, 0, 1], 1.4 * (hi - lo).max(), WIDTH)
        rgba, o, dirs = render_row(mesh, camera, tf, "exact")
        t0, t1, length = box_chord(o, dirs, lo, hi)
        field = lambda p: p @ g + c0
        for i in range(WIDTH):
            depth = linear_depth(o[i], dirs[i], t0[i], t1[i], field, tf.points) if length[i] > 0 else 0.0
            assert abs(rgba[i, 3] + np.expm1(-depth)) < EXACT_TOL, (k, i, eye, rgba[i], depth)
        if k % n == n - 1:
            assert np.all(rgba == 0)  # the top face's plane: outside


def test05_reproducers():
    """The issue's two rays: the boundary plane z = 4 (outside: 0, not 0.00068) and the interior
    plane y - z = 1 of the 6-split (0.12713, not 0.15674)."""
    mesh, lo, hi = box_grid(5, 1.0, (0, 0, 0), lambda x, y, z: np.full_like(x, 2.0), split=6)
    tf = linear_tf(0.0, 4.0, 0.3, 0.3)
    cases = [((-6.662058069535207, -3.4800775541957423, 4.0), (1.0, 1.0, 0.0)),
             ((-4.0, 1.5, 0.5), (0.7761389143955795, 0.4458746379650066, 0.4458746379650066))]
    for eye, d in cases:
        eye, d = np.array(eye), np.array(d)
        camera = tetvol.Camera.orthographic(eye, eye + d, [0, 0, 1], 1e-3)
        result = tetvol.render(mesh, camera, 1, 1, tf=tf, mode="exact", early_termination=None)
        o, dirs = camera.rays(1, 1)
        _, _, length = box_chord(o[0], dirs[0], lo, hi)
        assert result.rgba[0, 0, 3] == pytest.approx(-np.expm1(-0.3 * length[0]), abs=EXACT_TOL)
    # The first: a row of 79 rays in the plane z = 4, none partial; the same row in z = 0, all whole.
    for z, inside in ((4.0, False), (0.0, True)):
        eye = np.array([-6.662058069535207, -3.4800775541957423, z])
        camera = plane_camera(eye, np.array([1.0, 1.0, 0.0]) / np.sqrt(2), [0, 0, 1], 6.0, 79)
        result = tetvol.render(mesh, camera, 79, 1, tf=tf, mode="exact", early_termination=None)
        o, dirs = camera.rays(79, 1)
        _, _, length = box_chord(o[0], dirs[0], lo, hi)
        _, _, across = box_chord(o[0] * [1, 1, 0] + [0, 0, 2], dirs[0], lo, hi)  # the row crosses the square
        assert (across > 0).sum() > 40 and np.array_equal(length, across if inside else 0 * across)
        assert np.abs(result.rgba[0, :, 3] + np.expm1(-0.3 * length)).max() < EXACT_TOL


@pytest.mark.parametrize("mode, tol", [("exact", EXACT_TOL), ("preint", PREINT_TOL)])
def test06_perspective_rays_in_boundary_face_planes(mode, tol):
    """Perspective rays from an eye in a boundary face plane (issue 25, defect 3): the row of pixels
    through the eye in that plane sees the whole chord in a bottom face's plane and nothing in a
    top face's, never a part of either, as orthographic rays do (the issue's eye (-5, 2, 4) along
    the top face of [0, 4]^3 read 0.705 0.002 0.027 ... there), on 24 planes x 23 rays."""
    rng = np.random.default_rng(606)
    seen_inside = 0
    for k in range(24):
        split = (5, 6)[k % 2]
        n, h, offset = random_box(rng, split)
        mesh, lo, hi = box_grid(n, h, offset, lambda x, y, z: np.full_like(x, 0.5), split=split)
        tau = 0.7 / h
        tf = linear_tf(0.0, 1.0, tau, tau, (0.9, 0.5, 0.2), (0.9, 0.5, 0.2))
        axis, side = k % 3, (k // 3) % 2
        normal = np.eye(3)[axis]
        size = (hi - lo).max()
        d = in_plane_direction(rng, normal)
        d[axis] = 0.0
        target = lo + rng.uniform(0.2, 0.8, 3) * (hi - lo)
        target[axis] = (lo, hi)[side][axis]
        eye = target - rng.uniform(2.0, 4.0) * size * d / np.linalg.norm(d)
        eye[axis] = target[axis]
        camera = tetvol.Camera.perspective(eye, target, normal, 3.0)  # 23:3, about the box's width
        result = tetvol.render(mesh, camera, WIDTH, 3, tf=tf, mode=mode, early_termination=None)
        o, dirs = camera.rays(WIDTH, 3)
        assert (dirs[1, :, axis] == 0).all()
        t0, t1, length = box_chord(o[1], dirs[1], lo, hi)
        length = np.where(length > 0, t1 - np.maximum(t0, 0.0), 0.0)
        if side == 1:
            assert np.all(length == 0)
        alpha = -np.expm1(-tau * length)
        assert np.abs(result.rgba[1, :, 3] - alpha).max() < tol, (k, split, axis, side, result.rgba[1, :, 3], alpha)
        seen_inside += int((length > 0).sum())
    assert seen_inside > 100
    # The reproducer: eye (-5, 2, 4) looking along the top face z = 4 of [0, 4]^3.
    mesh, lo, hi = box_grid(5, 1.0, (0, 0, 0), lambda x, y, z: np.full_like(x, 2.0), split=6)
    camera = tetvol.Camera.perspective([-5.0, 2.0, 4.0], [2.0, 2.0, 4.0], [0, 0, 1], 40)
    row = tetvol.render(mesh, camera, 9, 9, tf=linear_tf(0.0, 4.0, 0.3, 0.3), mode=mode, early_termination=None)
    assert (camera.rays(9, 9)[1][4, :, 2] == 0).all() and np.all(row.rgba[4] == 0) and row.rgba[5, :, 3].min() > 0.3
