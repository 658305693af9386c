# SPDX-License-Identifier: GPL-3.0-or-later
"""The float64 reference of a grid's trilinear interpolant (tetvol.reference.render_trilinear) against
closed forms: a multilinear field (which the interpolant reproduces exactly) under an extinction
linear in it, constant extinction over the box's chord, and a linear field, on which the tet split is
exact too, against the tet reference and tetvol. Then its emission field (closed forms of a
multilinear emission alone and under constant extinction, steps cut exactly at values of a curved
field), its isosurfaces (the plane of a field linear along x, hits of sphere-like and random fields
against an independent root finder, the crossing rule on plateaus and touching planes, linear
fields against the tet reference) and its hit normals (the split's Green–Gauss gradients as the tet
reference's machinery gives them, the trilinear gradient by finite differences)."""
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


# --- emission, isosurfaces and normals -------------------------------------------------------------

def multilinear_grid(rng, inside=False):
    """A random grid and map, and g = prod_a (x_a - b_a) at its nodes (its own trilinear interpolant):
    b below the box (g > 0 there) or, with inside=True, inside it (g of both signs)."""
    shape = tuple(int(n) for n in rng.integers(3, 8, 3))
    m = grid_matrix(rng.uniform(0.2, 0.6, 3), rng.uniform(-1, 1, 3))
    p = nodes(shape, m)
    lo, hi = p[0, 0, 0], p[-1, -1, -1]
    base = lo + rng.uniform(0.2, 0.8, 3) * (hi - lo) if inside else lo - rng.uniform(0.0, 0.5, 3)
    return shape, m, p, lo, hi, base, np.prod(p - base, axis=-1)


def along_ray(o, d, base):
    """The multilinear prod_a (x_a - b_a) along the ray o + t d, as a polynomial in t."""
    poly = np.polynomial.Polynomial([1.0])
    for a in range(3):
        poly = poly * np.polynomial.Polynomial([o[a] - base[a], d[a]])
    return poly


@pytest.mark.parametrize("seed", range(4))
def test_emission_alone_is_the_path_integral_of_a_multilinear_field(seed):
    """No extinction and E(g) = e g on g's range: the radiance is e times the integral of the cubic
    g along the chord, the alpha zero."""
    rng = np.random.default_rng(100 + seed)
    shape, m, p, lo, hi, base, g = multilinear_grid(rng)
    e = rng.uniform(0.2, 1.5, 3)
    values = rng.uniform(0, 1, shape)                        # the absorbing field: no extinction anywhere
    tf = np.array([[0.0, 0.5, 0.5, 0.5, 0.0], [1.0, 0.5, 0.5, 0.5, 0.0]])
    points = np.array([[0.0, 0, 0, 0], [g.max(), *(e * g.max())]])
    camera = random_camera(rng, 0.5 * (lo + hi), 2.5 * np.linalg.norm(hi - lo))
    for transfer in (tf, None):
        rgba = reference.render_trilinear(values, m, camera, 20, 18, transfer, emission=(g, points)).reshape(-1, 4)
        o, d, _ = reference.camera_rays(camera, 20, 18)
        t0, t1 = chord(o, d, lo, hi)
        integral = np.array([along_ray(o[r], d[r], base).integ()(t1[r]) - along_ray(o[r], d[r], base).integ()(t0[r])
                             for r in range(len(o))])
        want = integral[:, None] * e
        assert (integral > 0.05 * integral.max()).mean() > 0.1
        assert np.abs(rgba[:, :3] - want).max() < 1e-9 * max(1.0, want.max())
        assert np.all(rgba[:, 3] == 0)


@pytest.mark.parametrize("seed", range(4))
def test_emission_under_constant_extinction_has_the_closed_form(seed):
    """Constant extinction k with colour C and E(g) = e g: C (1 - e^(-k L)) plus e times the
    integral of g(t) e^(-k (t - t0)), for a polynomial g the sum of its derivatives over powers of k."""
    rng = np.random.default_rng(200 + seed)
    shape, m, p, lo, hi, base, g = multilinear_grid(rng)
    k, colour, e = rng.uniform(0.3, 3.0), rng.uniform(0.1, 1.0, 3), rng.uniform(0.2, 1.5, 3)
    values = rng.uniform(0, 1, shape)
    tf = np.array([[0.0, *colour, k], [1.0, *colour, k]])
    points = np.array([[0.0, 0, 0, 0], [g.max(), *(e * g.max())]])
    camera = random_camera(rng, 0.5 * (lo + hi), 2.5 * np.linalg.norm(hi - lo))
    rgba = reference.render_trilinear(values, m, camera, 20, 18, tf, emission=(g, points)).reshape(-1, 4)
    o, d, _ = reference.camera_rays(camera, 20, 18)
    t0, t1 = chord(o, d, lo, hi)
    light = np.zeros(len(o))
    for r in range(len(o)):
        poly, fall = along_ray(o[r], d[r], base), np.exp(-k * (t1[r] - t0[r]))
        for n in range(4):
            light[r] += (poly(t0[r]) - poly(t1[r]) * fall) / k ** (n + 1)
            poly = poly.deriv()
    alpha = 1 - np.exp(-k * (t1 - t0))
    assert (alpha > 0.05).mean() > 0.1
    assert np.abs(rgba[:, 3] - alpha).max() < 1e-12
    want = colour * alpha[:, None] + e * light[:, None]
    assert np.abs(rgba[:, :3] - want).max() < 1e-9 * max(1.0, want.max())


def measure_above(poly, t0, t1, level):
    """The length of [t0, t1] where the polynomial is >= level, from its real roots."""
    roots = [r.real for r in (poly - level).roots() if abs(r.imag) < 1e-9 and t0 < r.real < t1]
    ends = np.concatenate([[t0], np.sort(roots), [t1]])
    mids = 0.5 * (ends[:-1] + ends[1:])
    return float(np.sum(np.diff(ends) * (poly(mids) >= level)))


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("which", ["emission", "extinction"])
def test_a_step_at_a_value_of_a_curved_field_is_cut_exactly(which, seed):
    """A step of the emission (or of the extinction) at a value of a multilinear field that takes
    both signs: the light (or the optical depth) is the step times the length of the ray where the
    field is above the value, from the roots of its cubic. A piece not cut at a crossing would put
    the step inside a Gauss–Legendre piece (errors near 1e-3)."""
    rng = np.random.default_rng(300 + seed)
    shape, m, p, lo, hi, base, field = multilinear_grid(rng, inside=True)
    level = rng.uniform(0.01, 0.1) * field.max()
    height = rng.uniform(0.3, 2.0)
    step = np.array([[field.min(), 0, 0, 0], [level, 0, 0, 0], [level, height, height, height],
                     [field.max(), height, height, height]])
    camera = random_camera(rng, 0.5 * (lo + hi), 2.5 * np.linalg.norm(hi - lo))
    if which == "emission":
        rgba = reference.render_trilinear(np.zeros(shape), m, camera, 20, 18, None, emission=(field, step))
    else:
        tf = np.column_stack([step[:, 0], np.ones((4, 3)), step[:, 1]])
        rgba = reference.render_trilinear(field, m, camera, 20, 18, tf)
    o, d, _ = reference.camera_rays(camera, 20, 18)
    t0, t1 = chord(o, d, lo, hi)
    above = np.array([measure_above(along_ray(o[r], d[r], base), t0[r], t1[r], level) if t1[r] > t0[r] else 0.0
                      for r in range(len(o))])
    got = rgba.reshape(-1, 4)
    assert ((above > 1e-3) & (above < t1 - t0 - 1e-3)).mean() > 0.05   # rays that cross the level
    if which == "emission":
        assert np.abs(got[:, :3] - height * above[:, None]).max() < 1e-9
    else:
        assert np.abs(got[:, 3] - (1 - np.exp(-height * above))).max() < 1e-9


HEADLIGHT = (0.15, 0.7, 0.25, 20.0, [])


def headlight(colour, cosine):
    """Two-sided Blinn–Phong under the headlight (HEADLIGHT) at |n . view| = cosine."""
    ambient, diffuse, specular, shininess, _ = HEADLIGHT
    return colour * (ambient + diffuse * cosine[:, None]) + specular * (cosine ** shininess)[:, None]


@pytest.mark.parametrize("on_node_plane", [False, True])
@pytest.mark.parametrize("seed", range(3))
def test_an_isosurface_of_a_field_linear_along_x_is_its_plane(seed, on_node_plane):
    """f = c + a(y, z) (x - x_c) with a > 0 random at the nodes is linear along x in every cell, so
    {f >= c} is the half-space x >= x_c whatever a: every ray crossing x_c inside the box hits it
    once at t = (x_c - o_x) / d_x, the trilinear normal is the x axis (the shade a closed form), and
    rays that do not cross it show nothing. x_c between node planes, or on one (where the nodes
    hold c exactly and the crossing is at the cells' shared face)."""
    rng = np.random.default_rng(400 + seed)
    shape = tuple(int(n) for n in rng.integers(4, 8, 3))
    m = grid_matrix(rng.uniform(0.2, 0.5, 3), rng.uniform(-1, 1, 3))
    p = nodes(shape, m)
    lo, hi = p[0, 0, 0], p[-1, -1, -1]
    plane = int(rng.integers(1, shape[0] - 1))
    x_c = p[plane, 0, 0, 0]
    if not on_node_plane:
        x_c += rng.uniform(0.2, 0.8) * (p[1, 0, 0, 0] - p[0, 0, 0, 0])
    c = rng.uniform(-1, 1)
    a = rng.uniform(0.2, 3.0, (1,) + shape[1:])
    values = c + a * (p[..., 0] - x_c)
    if on_node_plane:
        assert np.all(values[plane] == c)
    colour = rng.uniform(0.2, 1.0, 3)
    camera = random_camera(rng, 0.5 * (lo + hi), 1.6 * np.linalg.norm(hi - lo))
    while abs(np.subtract(camera["eye"], camera["target"])[0]) < 0.5 * 1.6 * np.linalg.norm(hi - lo):
        camera = random_camera(rng, 0.5 * (lo + hi), 1.6 * np.linalg.norm(hi - lo))   # the plane not edge-on
    rgba, depth = reference.render_trilinear(values, m, camera, 24, 20, None, isosurfaces=[(c, colour, 1.0)],
                                             shading=HEADLIGHT, normals="trilinear", return_depth=True)
    o, d, _ = reference.camera_rays(camera, 24, 20)
    t_plane = (x_c - o[:, 0]) / d[:, 0]
    x = o + t_plane[:, None] * d
    margin = 1e-6 * np.linalg.norm(hi - lo)
    inside = (t_plane > 0) & np.all((x[:, 1:] > lo[1:] + margin) & (x[:, 1:] < hi[1:] - margin), axis=1)
    outside = (t_plane < 0) | np.any((x[:, 1:] < lo[1:] - margin) | (x[:, 1:] > hi[1:] + margin), axis=1)
    depth, rgba = depth.reshape(-1), rgba.reshape(-1, 4)
    assert inside.sum() >= 15
    assert np.abs(depth[inside] - t_plane[inside]).max() < 1e-12 * np.linalg.norm(hi - lo + 1)
    assert np.all(np.isinf(depth[outside])) and np.all(rgba[outside] == 0)
    want = headlight(colour, np.abs(d[inside, 0]))
    assert np.abs(rgba[inside, :3] - want).max() < 1e-12
    assert np.all(rgba[inside, 3] == 1.0)


def trilinear_on_rays(values, m):
    """An independent evaluation of the grid's trilinear interpolant at world points (SciPy's)."""
    from scipy.interpolate import RegularGridInterpolator
    interpolant = RegularGridInterpolator([np.arange(n, dtype=float) for n in values.shape], values)
    inverse = np.linalg.inv(m)
    upper = np.array(values.shape, dtype=float) - 1
    return lambda x: interpolant(np.clip(np.atleast_2d(x) @ inverse[:3, :3].T + inverse[:3, 3], 0, upper))


def independent_hits(values, m, o, d, lo, hi, value, samples=4000):
    """Per ray, by dense sampling and Brent's method: the depths where the trilinear interpolant
    passes between < value and >= value, and whether the ray is clear of near touches (a sampled
    extremum, or the chord's end, within 1e-3 of the values' range of the value), where sampling
    could not count the crossings."""
    from scipy.optimize import brentq
    f = trilinear_on_rays(values, m)
    t0, t1 = chord(o, d, lo, hi)
    spread = np.ptp(values)
    hits, clear = [], np.ones(len(o), dtype=bool)
    for r in range(len(o)):
        if t1[r] <= t0[r]:
            hits.append([])
            continue
        t = np.linspace(t0[r], t1[r], samples)
        g = f(o[r] + t[:, None] * d[r]) - value
        extrema = np.nonzero(np.diff(np.sign(np.diff(g))) != 0)[0] + 1
        if np.any(np.abs(g[extrema]) < 1e-3 * spread) or min(abs(g[0]), abs(g[-1])) < 1e-3 * spread:
            clear[r] = False
        above = g >= 0
        change = np.nonzero(above[1:] != above[:-1])[0]
        hits.append([brentq(lambda s: f(o[r] + s * d[r])[0] - value, t[i], t[i + 1], xtol=1e-15, rtol=1e-15)
                     for i in change])
    return hits, clear


def smooth_random_grid(rng, kind):
    shape = tuple(int(n) for n in rng.integers(4, 8, 3))
    m = grid_matrix(rng.uniform(0.2, 0.5, 3), rng.uniform(-1, 1, 3))
    p = nodes(shape, m)
    lo, hi = p[0, 0, 0], p[-1, -1, -1]
    if kind == "sphere":
        centre = lo + rng.uniform(0.2, 0.8, 3) * (hi - lo)
        values = np.sum((p - centre) ** 2, axis=-1)
        isovalues = [(rng.uniform(0.1, 0.4) * np.linalg.norm(hi - lo)) ** 2]
    else:
        values = rng.uniform(-1, 1, shape)
        isovalues = list(rng.uniform(-0.5, 0.5, 2))
    return shape, m, p, lo, hi, values, isovalues


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("kind", ["sphere", "random"])
def test_isosurface_hits_agree_with_an_independent_root_finder(kind, seed):
    """A sphere-like field (|x - centre|^2 at the nodes: its trilinear interpolant is not a sphere)
    and random node values, random views and isovalues: the first hit's depth is the first root
    that dense sampling of SciPy's trilinear interpolant and Brent's method find, and the number of
    hits (from the alpha of surfaces of opacity 1/2: 1 - 2^-n) is the number of passages between
    {f < c} and {f >= c} along the ray, on every ray clear of near touches."""
    rng = np.random.default_rng(500 + seed)
    shape, m, p, lo, hi, values, isovalues = smooth_random_grid(rng, kind)
    camera = random_camera(rng, 0.5 * (lo + hi), 1.6 * np.linalg.norm(hi - lo))
    o, d, _ = reference.camera_rays(camera, 16, 14)
    checked = 0
    for value in isovalues:
        rgba, depth = reference.render_trilinear(values, m, camera, 16, 14, None, isosurfaces=[(value, (1, 1, 1), 0.5)],
                                                 return_depth=True)
        count = np.rint(-np.log2(np.maximum(1 - rgba.reshape(-1, 4)[:, 3], 1e-300))).astype(int)
        depth = depth.reshape(-1)
        hits, clear = independent_hits(values, m, o, d, lo, hi, value)
        want_count = np.array([len(h) for h in hits])
        want_first = np.array([h[0] if h else np.inf for h in hits])
        assert clear.mean() > 0.7
        assert np.array_equal(count[clear], want_count[clear])
        assert np.array_equal(np.isinf(depth[clear]), np.isinf(want_first[clear]))
        seen = clear & np.isfinite(want_first)
        assert np.abs(depth[seen] - want_first[seen]).max(initial=0) < 1e-12 * np.linalg.norm(hi - lo + 1)
        checked += seen.sum()
        if kind == "random":
            assert want_count[clear].max() >= 2     # rays meet the surface several times
    assert checked >= 20


def orthographic_camera(rng, centre, size):
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    return {"projection": "orthographic", "eye": (centre + 3 * size * direction).tolist(), "target": centre.tolist(),
            "up": [0.0, 0.0, 1.0], "height": 1.3 * size}


def slab_chord(o, d, lo, hi):
    t0, t1 = chord(o, d, lo, hi)
    return t0, t1, t1 - t0


def random_affine(rng, spacing):
    """A grid map with a random rotation, shear and translation: index coordinates of world points
    then round at their own scale, so rays meet node planes a few ulps off them."""
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    m = np.eye(4)
    m[:3, :3] = q @ np.array([[1, 0.2, -0.1], [0, 1, 0.3], [0, 0, 1]]) @ np.diag(spacing)
    m[:3, 3] = rng.uniform(-3, 3, 3)
    return m


def index_rays(m, o, d):
    inverse = np.linalg.inv(m)
    return o @ inverse[:3, :3].T + inverse[:3, 3], d @ inverse[:3, :3].T


@pytest.mark.parametrize("seed", range(8))
def test_plateaus_and_touching_follow_the_crossing_rule(seed):
    """The surface is the boundary of {f >= c}: a grid constant at c shows none; a block of nodes at
    c among higher values none; among lower values the block's box, entered and left (two hits);
    one node plane at c among lower values is touched (rising to c at the cells' shared face and
    falling after): one hit. Counted by the alpha of surfaces of opacity 1/2, against the rays'
    chords (in index space) through the block's box or plane, rays within 1e-6 of the box's edges
    left out; a rotated, sheared map, so the rays meet the node planes a few ulps off them."""
    rng = np.random.default_rng(600 + seed)
    shape = (8, 7, 9)
    m = random_affine(rng, rng.uniform(0.2, 0.4, 3))
    c = float(rng.uniform(-1, 1))
    upper = np.array(shape, dtype=float) - 1
    centre = m[:3, :3] @ (upper / 2) + m[:3, 3]
    size = np.linalg.norm(m[:3, :3] @ upper)
    while True:   # a view of the node plane below that is not edge-on
        camera = orthographic_camera(rng, centre, size)
        o, d, _ = reference.camera_rays(camera, 32, 32)
        oi, di = index_rays(m, o, d)
        if abs(di[0, 0]) > 0.5 * np.linalg.norm(di[0]):
            break
    iso = [(c, (1.0, 1.0, 1.0), 0.5)]

    def count(values):
        rgba, depth = reference.render_trilinear(values, m, camera, 32, 32, None, isosurfaces=iso, return_depth=True)
        alpha = rgba.reshape(-1, 4)[:, 3]
        n = np.rint(-np.log2(1 - alpha)).astype(int)
        assert np.array_equal(np.isfinite(depth.reshape(-1)), n > 0)
        return n

    assert np.all(count(np.full(shape, c)) == 0)
    block = np.zeros(shape, dtype=bool)
    block[2:6, 2:5, 3:7] = True
    assert np.all(count(np.where(block, c, c + rng.uniform(0.1, 2.0))) == 0)
    # Among lower values: {f >= c} is the box of the block's nodes.
    b_lo, b_hi = np.array([2.0, 2.0, 3.0]), np.array([5.0, 4.0, 6.0])
    _, _, through = slab_chord(oi, di, b_lo, b_hi)
    _, _, near = slab_chord(oi, di, b_lo - 1e-6, b_hi + 1e-6)
    _, _, far = slab_chord(oi, di, b_lo + 1e-6, b_hi - 1e-6)
    sure = (far > 1e-6) | (near <= 0)
    n = count(np.where(block, c, c - rng.uniform(0.1, 2.0, shape)))
    assert (sure & (through > 0)).sum() > 10 and (sure & (through <= 0)).sum() > 5
    assert np.array_equal(n[sure], np.where(through[sure] > 0, 2, 0))
    # One node plane at c among lower values: touched once.
    plane = np.zeros(shape, dtype=bool)
    plane[5] = True
    t_plane = (5.0 - oi[:, 0]) / di[:, 0]
    x = oi + t_plane[:, None] * di
    crosses = (x[:, 1:] > 1e-6).all(1) & (x[:, 1:] < upper[1:] - 1e-6).all(1)
    misses = (x[:, 1:] < -1e-6).any(1) | (x[:, 1:] > upper[1:] + 1e-6).any(1)
    n = count(np.where(plane, c, c - rng.uniform(0.1, 2.0, shape)))
    assert crosses.sum() > 20
    assert np.all(n[crosses] == 1) and np.all(n[misses] == 0)


def random_linear_scene(rng):
    shape = tuple(int(n) for n in rng.integers(4, 7, 3))
    m = grid_matrix(rng.uniform(0.2, 0.4, 3), rng.uniform(-1, 1, 3))
    p = nodes(shape, m)
    lo, hi = p[0, 0, 0], p[-1, -1, -1]
    values = p @ rng.normal(size=3) + rng.normal()
    g = p @ rng.normal(size=3) + rng.normal()
    f_lo, f_hi = values.min(), values.max()
    knots = np.sort(rng.uniform(f_lo, f_hi, 3))
    tf = np.array([[f_lo, 0.1, 0.2, 0.9, 0.0], [knots[0], 0.2, 0.8, 0.3, rng.uniform(0.5, 3)],
                   [knots[1], 0.9, 0.6, 0.1, 0.2], [knots[1], 1.0, 0.3, 0.2, rng.uniform(1, 4)],
                   [f_hi, 1.0, 1.0, 1.0, 0.5]])
    isos = [(knots[2], (0.3, 0.5, 1.0), 0.6), (0.5 * (knots[0] + knots[1]), (1.0, 0.7, 0.3), 0.8)]
    g_knots = np.sort(rng.uniform(g.min(), g.max(), 2))
    emission = np.array([[g_knots[0], 0, 0, 0], [g_knots[1], 1.0, 0.4, 0.1], [g_knots[1], 2.0, 1.0, 0.2],
                         [g.max(), 0.5, 0.8, 2.0]])
    camera = random_camera(rng, 0.5 * (lo + hi), 1.8 * np.linalg.norm(hi - lo))
    return m, values, g, tf, isos, emission, camera


@pytest.mark.parametrize("split", [6, 5])
@pytest.mark.parametrize("seed", range(3))
def test_linear_fields_with_isosurfaces_and_emission_agree_with_the_tet_reference(seed, split):
    """Random linear density and emission fields (where the split is exact), a transfer function and
    an emission with steps, two isosurfaces, random views and lights: the trilinear reference and
    the tet reference of the split render the same image and depth, smooth and flat normals alike."""
    rng = np.random.default_rng(700 + seed)
    m, values, g, tf, isos, emission, camera = random_linear_scene(rng)
    lights = [] if seed == 0 else [((1.0, -0.5, -1.0), np.array([1.0, 0.9, 0.8])),
                                   ((-1.0, 0.3, 0.2), np.array([0.2, 0.3, 1.0]))]
    shading = (0.1, 0.6, 0.4, 16.0, lights)
    mesh = tetvol.from_grid(values, m, split=split, fields={"g": g})
    for normals in ("smooth", "flat"):
        tri, tri_depth = reference.render_trilinear(values, m, camera, 28, 24, tf, isosurfaces=isos, shading=shading,
                                                    normals=normals, split=split, emission=(g, emission),
                                                    return_depth=True)
        tet, tet_depth = reference.render_reference(mesh.points, mesh.tets, mesh.point_data["value"], camera, 28, 24,
                                                    tf=tf, isosurfaces=isos, shading=shading, normals=normals,
                                                    emission=(mesh.point_data["g"], emission), jitter=0.0)
        assert np.isfinite(tri_depth).mean() > 0.05 and tri[..., 3].max() > 0.5
        assert np.abs(tri - tet).max() < 1e-9
        assert np.array_equal(np.isfinite(tri_depth), np.isfinite(tet_depth))
        hit = np.isfinite(tri_depth)
        assert np.abs(tri_depth[hit] - tet_depth[hit]).max() < 1e-12
    without = reference.render_trilinear(values, m, camera, 28, 24, tf, isosurfaces=isos, shading=shading, split=split)
    assert np.abs(without - tri).max() > 0.01         # the emission shows


def locate(points, tets, x):
    """The tet of the mesh holding each point x and its barycentric coordinates (the tet
    reference's geometry)."""
    _, _, inv, _ = reference.tet_geometry(points, tets, np.zeros(len(points)))
    lam123 = np.einsum("hmj,mji->hmi", x[:, None, :] - points[tets[:, 0]][None], inv)
    lam = np.concatenate([1 - lam123.sum(2, keepdims=True), lam123], axis=2)
    best = np.argmax(lam.min(axis=2), axis=1)
    return best, lam[np.arange(len(x)), best], lam.min(axis=2)


def test_grid_green_gauss_is_green_gauss_over_the_split():
    rng = np.random.default_rng(800)
    for split in (6, 5):
        shape = (5, 6, 4)
        m = grid_matrix(rng.uniform(0.2, 0.6, 3), rng.uniform(-1, 1, 3))
        m[:3, :3] = m[:3, :3] @ np.array([[1, 0.2, 0], [0, 1, -0.3], [0.1, 0, 1]])   # sheared
        values = rng.uniform(-1, 1, shape)
        mesh = tetvol.from_grid(values, m, split=split)
        want = reference.green_gauss(mesh.points, mesh.tets, mesh.point_data["value"])
        index = np.rint((mesh.points - m[:3, 3]) @ np.linalg.inv(m[:3, :3]).T).astype(int)
        got = reference.grid_green_gauss(values, m, split)[index[:, 0], index[:, 1], index[:, 2]]
        assert np.abs(got - want).max() < 1e-12 * np.abs(want).max()
        other = reference.grid_green_gauss(values, m, 11 - split)[index[:, 0], index[:, 1], index[:, 2]]
        assert np.abs(other - want).max() > 1e-2 * np.abs(want).max()   # the two splits differ


@pytest.mark.parametrize("split", [6, 5])
@pytest.mark.parametrize("seed", range(2))
def test_hit_normals_on_curved_fields(seed, split):
    """Random node values: at every hit (its depth from the render) the shade is that of the normal
    the tet reference's machinery gives there: the Green–Gauss gradients of from_grid's split
    interpolated in the split's tet holding the hit (smooth) or that tet's gradient (flat; hits
    within 1e-9 of a tet face left out); and, for normals='trilinear', the trilinear interpolant's
    gradient by central differences of SciPy's interpolant (hits within 1e-4 of a cell face left
    out). Three coloured lights make each channel one component's shade."""
    rng = np.random.default_rng(900 + seed)
    shape = tuple(int(n) for n in rng.integers(4, 7, 3))
    m = grid_matrix(rng.uniform(0.2, 0.5, 3), rng.uniform(-1, 1, 3))
    values = rng.uniform(-1, 1, shape)
    p = nodes(shape, m)
    lo, hi = p[0, 0, 0], p[-1, -1, -1]
    camera = random_camera(rng, 0.5 * (lo + hi), 1.6 * np.linalg.norm(hi - lo))
    lights = [((1.0, 0.3, -0.5), np.array([1.0, 0.0, 0.0])), ((-0.2, 1.0, 0.4), np.array([0.0, 1.0, 0.0])),
              ((0.3, -0.6, 1.0), np.array([0.0, 0.0, 1.0]))]
    shading = (0.05, 0.9, 0.3, 12.0, lights)
    value = float(rng.uniform(-0.3, 0.3))
    iso = [(value, (0.8, 0.9, 1.0), 1.0)]
    o, d, _ = reference.camera_rays(camera, 24, 20)
    mesh = tetvol.from_grid(values, m, split=split)
    gg = reference.green_gauss(mesh.points, mesh.tets, mesh.point_data["value"])
    _, grad, _, _ = reference.tet_geometry(mesh.points, mesh.tets, mesh.point_data["value"])
    f = trilinear_on_rays(values, m)
    inverse = np.linalg.inv(m)
    for normals in ("smooth", "flat", "trilinear"):
        rgba, depth = reference.render_trilinear(values, m, camera, 24, 20, None, isosurfaces=iso, shading=shading,
                                                 normals=normals, split=split, return_depth=True)
        rgba, depth = rgba.reshape(-1, 4), depth.reshape(-1)
        hit = np.nonzero(np.isfinite(depth))[0]
        assert len(hit) > 40
        x = o[hit] + depth[hit, None] * d[hit]
        if normals == "trilinear":
            local = x @ inverse[:3, :3].T + inverse[:3, 3]
            keep = np.all(np.abs(local - np.rint(local)) > 1e-4, axis=1)
            h = 1e-7
            n = np.stack([(f(x + h * e) - f(x - h * e)) / (2 * h) for e in np.eye(3)], axis=1)
            tol = 1e-6
        else:
            tet, lam, inside = locate(mesh.points, mesh.tets, x)
            assert inside.max(axis=1).min() > -1e-9
            n = np.einsum("hk,hkj->hj", lam, gg[mesh.tets[tet]]) if normals == "smooth" else grad[tet]
            keep = np.ones(len(hit), dtype=bool) if normals == "smooth" else np.sort(inside, axis=1)[:, -2] < -1e-9
            tol = 1e-9
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        want = reference._shade(np.broadcast_to(np.array(iso[0][1]), (len(hit), 3)), n, -d[hit], shading)
        assert keep.sum() > 30
        assert np.abs(rgba[hit[keep], :3] - want[keep]).max() < tol, normals
