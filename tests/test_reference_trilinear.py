# SPDX-License-Identifier: GPL-3.0-or-later
"""The float64 reference of a grid's trilinear interpolant (tetvol.reference.render_trilinear) against
closed forms: a multilinear field (which the interpolant reproduces exactly) under an extinction
linear in it, constant extinction over the box's chord, and a linear field, on which the tet split is
exact too, against the tet reference and tetvol."""
import numpy as np
import pytest

import tetvol
from tetvol import reference


def grid_matrix(spacing, origin):
    m = np.eye(4)
    m[:3, :3] = np.diag(spacing)
    m[:3, 3] = origin
    return m


def nodes(shape, m):
    idx = np.stack(np.meshgrid(*(np.arange(n, dtype=float) for n in shape), indexing="ij"), axis=-1)
    return idx @ m[:3, :3].T + m[:3, 3]


def random_camera(rng, centre, distance):
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    return {"projection": "perspective", "eye": (centre + distance * direction).tolist(), "target": centre.tolist(),
            "up": [0.0, 0.0, 1.0], "fov_y": 30.0}


def chord(o, d, lo, hi):
    with np.errstate(divide="ignore", invalid="ignore"):
        a, b = (lo - o) / d, (hi - o) / d
    t0 = np.maximum(np.nanmax(np.minimum(a, b), axis=1), 0.0)
    t1 = np.nanmin(np.maximum(a, b), axis=1)
    return t0, np.maximum(t1, t0)


@pytest.mark.parametrize("seed", range(6))
def test_multilinear_field_under_linear_extinction_has_the_closed_form(seed):
    """f = (x - x0)(y - y0)(z - z0) is its own trilinear interpolant; with extinction k f and a
    constant colour, alpha = 1 - exp(-k * integral of f along the ray), a cubic's integral."""
    rng = np.random.default_rng(seed)
    shape = tuple(int(n) for n in rng.integers(3, 9, 3))
    spacing = rng.uniform(0.2, 0.7, 3)
    m = grid_matrix(spacing, rng.uniform(-1, 1, 3))
    p = nodes(shape, m)
    lo, hi = p[0, 0, 0], p[-1, -1, -1]
    base = lo - rng.uniform(0.0, 0.5, 3)                 # keeps f > 0 over the box
    values = np.prod(p - base, axis=-1)
    k, colour = rng.uniform(0.1, 2.0), rng.uniform(0.2, 1.0, 3)
    fmax = values.max()
    tf = np.array([[0.0, *colour, 0.0], [fmax, *colour, k * fmax]])
    camera = random_camera(rng, 0.5 * (lo + hi), 2.2 * np.linalg.norm(hi - lo))
    rgba = reference.render_trilinear(values, m, camera, 24, 20, tf)
    o, d, _ = reference.camera_rays(camera, 24, 20)
    t0, t1 = chord(o, d, lo, hi)
    integral = np.zeros(len(o))
    for r in range(len(o)):
        poly = np.polynomial.Polynomial([1.0])
        for a in range(3):
            poly = poly * np.polynomial.Polynomial([o[r, a] - base[a], d[r, a]])
        anti = poly.integ()
        integral[r] = anti(t1[r]) - anti(t0[r])
    alpha = 1 - np.exp(-k * integral)
    got = rgba.reshape(-1, 4)
    assert (alpha > 0.02).mean() > 0.1   # the box fills part of the image
    assert np.abs(got[:, 3] - alpha).max() < 1e-9
    assert np.abs(got[:, :3] - colour * alpha[:, None]).max() < 1e-9


def test_constant_extinction_gives_the_chord():
    rng = np.random.default_rng(42)
    m = grid_matrix((0.3, 0.5, 0.4), (0.1, -0.2, 0.3))
    shape = (7, 5, 6)
    values = rng.uniform(0.0, 1.0, shape)
    tf = np.array([[0.0, 1, 1, 1, 1.3], [1.0, 1, 1, 1, 1.3]])
    p = nodes(shape, m)
    camera = random_camera(rng, 0.5 * (p[0, 0, 0] + p[-1, -1, -1]), 6.0)
    rgba = reference.render_trilinear(values, m, camera, 20, 16, tf)
    o, d, _ = reference.camera_rays(camera, 20, 16)
    t0, t1 = chord(o, d, p[0, 0, 0], p[-1, -1, -1])
    assert np.abs(rgba.reshape(-1, 4)[:, 3] - (1 - np.exp(-1.3 * (t1 - t0)))).max() < 1e-12


def test_linear_field_agrees_with_the_tet_reference_and_tetvol():
    """On a linear field the tet split is exact too: the trilinear reference, the tet reference and
    tetvol render the same image (tetvol within float)."""
    rng = np.random.default_rng(3)
    m = grid_matrix((0.25, 0.3, 0.2), (0.0, 0.0, 0.0))
    shape = (6, 7, 8)
    p = nodes(shape, m)
    values = p @ np.array([0.8, -0.5, 1.1]) + 0.3
    tf = np.array([[values.min(), 0.1, 0.2, 0.9, 0.0], [0.5, 0.9, 0.5, 0.1, 2.0], [values.max(), 1.0, 1.0, 0.8, 0.5]])
    camera = random_camera(rng, 0.5 * (p[0, 0, 0] + p[-1, -1, -1]), 5.0)
    tri = reference.render_trilinear(values, m, camera, 32, 24, tf)
    mesh = tetvol.from_grid(values, m)
    tet, _ = reference.render_reference(mesh.points, mesh.tets, mesh.point_data["value"], camera, 32, 24, tf=tf,
                                        jitter=0.0)
    fast = tetvol.render(mesh, tetvol.Camera.from_json(camera), 32, 24, tf=tetvol.TransferFunction(tf),
                         mode="exact").rgba
    assert tri[..., 3].max() > 0.3
    assert np.abs(tri - tet).max() < 1e-8
    assert np.abs(tri - fast).max() < 2e-5


def test_a_curved_field_differs_from_its_tet_split_by_the_discretisation_only():
    """On f = x y z over a coarse grid the tet split is an approximation: the trilinear reference and
    the tet reference differ (a discretisation error), and refining the grid shrinks it."""
    errors = []
    for n in (5, 9, 17):
        m = grid_matrix((1.0 / (n - 1),) * 3, (0.0, 0.0, 0.0))
        p = nodes((n, n, n), m)
        values = np.prod(p + 0.2, axis=-1)
        tf = np.array([[0.0, 1, 1, 1, 0.0], [values.max(), 1, 1, 1, 3.0]])
        camera = {"projection": "perspective", "eye": [2.6, -1.9, 1.7], "target": [0.5, 0.5, 0.5], "up": [0, 0, 1],
                  "fov_y": 30.0}
        tri = reference.render_trilinear(values, m, camera, 24, 24, tf)
        mesh = tetvol.from_grid(values, m)
        tet, _ = reference.render_reference(mesh.points, mesh.tets, mesh.point_data["value"], camera, 24, 24, tf=tf,
                                            jitter=0.0)
        errors.append(np.sqrt(np.mean((tri - tet) ** 2)))
    assert errors[0] > 1e-4
    assert errors[1] < errors[0] / 2.5 and errors[2] < errors[1] / 2.5   # second order in the spacing
