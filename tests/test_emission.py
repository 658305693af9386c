# SPDX-License-Identifier: GPL-3.0-or-later
"""Emission from a second field (tetvol.Emission): closed forms on boxes (constant extinction under a
linear emission field, emission alone), random volumes against the float64 reference in both modes,
the overlapping-media path against the one-volume path, coalesced duplicates, and bad input."""
import math

import numpy as np
import pytest

import tetvol
from tetvol import reference
from tetvol.errors import InvalidArgumentError

MODES = ("exact", "preint")


def grid_mesh(shape, spacing, fields):
    """A grid's 6-split with the named point fields given as functions of the points."""
    m = np.eye(4)
    m[:3, :3] = np.diag(spacing)
    base = tetvol.from_grid(np.zeros(shape), m)
    pts = base.points
    return tetvol.TetMesh(pts, base.tets, {name: f(pts) for name, f in fields.items()})


def along_x_camera(size):
    centre = size / 2
    return {"projection": "orthographic", "eye": [-2.0, centre[1], centre[2]], "target": [0.0, centre[1], centre[2]],
            "up": [0.0, 0.0, 1.0], "height": 0.8 * min(size[1], size[2])}


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("seed", range(5))
def test_constant_extinction_under_a_linear_emission_field(mode, seed):
    rng = np.random.default_rng(seed)
    shape, spacing = tuple(int(n) for n in rng.integers(3, 7, 3)), rng.uniform(0.2, 0.6, 3)
    size = (np.array(shape) - 1) * spacing
    g_entry, gamma = rng.uniform(0.5, 2.0), rng.uniform(-0.4, 0.4)
    mesh = grid_mesh(shape, spacing, {"d": lambda p: np.ones(len(p)), "g": lambda p: g_entry + gamma * p[:, 0]})
    k, colour, e = rng.uniform(0.1, 3.0), rng.uniform(0, 1, 3), rng.uniform(0, 2, 3)
    tf = tetvol.TransferFunction([(0.0, *colour, k), (2.0, *colour, k)])
    lo, hi = -10.0, 10.0
    emission = tetvol.Emission("g", [(lo, *(e * lo).clip(0)), (0.0, 0, 0, 0), (hi, *(e * hi))])
    result = tetvol.render(mesh, tetvol.Camera.from_json(along_x_camera(size)), 6, 6, tf=tf, field="d",
                           emission=emission, mode=mode, early_termination=None)
    length = size[0]
    decay = math.exp(-k * length)
    want = colour * (1 - decay) + e * (g_entry * (1 - decay) / k + gamma * (1 - decay * (1 + k * length)) / k ** 2)
    assert np.abs(result.rgba[..., :3] - want).max() < 2e-5 * max(1.0, want.max())
    assert np.abs(result.rgba[..., 3] - (1 - decay)).max() < 2e-6


@pytest.mark.parametrize("mode", MODES)
def test_emission_alone_is_its_path_integral(mode):
    rng = np.random.default_rng(9)
    for _ in range(5):
        shape, spacing = tuple(int(n) for n in rng.integers(3, 7, 3)), rng.uniform(0.2, 0.6, 3)
        size = (np.array(shape) - 1) * spacing
        g_entry, gamma = rng.uniform(0.5, 2.0), rng.uniform(-0.4, 0.4)
        mesh = grid_mesh(shape, spacing, {"d": lambda p: np.zeros(len(p)), "g": lambda p: g_entry + gamma * p[:, 0]})
        e = rng.uniform(0, 2, 3)
        tf = tetvol.TransferFunction([(0.0, 1, 1, 1, 0.0)])   # no extinction: light alone
        emission = tetvol.Emission("g", [(0.0, 0, 0, 0), (10.0, *(10 * e))])
        result = tetvol.render(mesh, tetvol.Camera.from_json(along_x_camera(size)), 5, 5, tf=tf, field="d",
                               emission=emission, mode=mode)
        want = e * (g_entry * size[0] + 0.5 * gamma * size[0] ** 2)
        assert np.abs(result.rgba[..., :3] - want).max() < 2e-5 * max(1.0, want.max())
        assert np.all(result.rgba[..., 3] == 0.0)


def random_fire(rng):
    shape, spacing = tuple(int(n) for n in rng.integers(4, 8, 3)), rng.uniform(0.2, 0.4, 3)
    a, b = rng.uniform(1, 3, 3), rng.uniform(0, 6, 3)
    mesh = grid_mesh(shape, spacing, {
        "density": lambda p: 0.5 + 0.5 * np.sin(a[0] * p[:, 0] + b[0]) * np.cos(a[1] * p[:, 1] + b[1]),
        "heat": lambda p: 1.0 + np.cos(a[2] * p[:, 2] + b[2]) + 0.5 * p[:, 0]})
    tf = tetvol.TransferFunction([(0.0, 0.2, 0.2, 0.3, 0.0), (0.3, 0.4, 0.4, 0.4, 0.4), (0.3, 0.5, 0.5, 0.5, 1.0),
                                  (1.0, 0.9, 0.9, 0.9, rng.uniform(0.5, 3.0))])
    heat = mesh.point_data["heat"]
    knots = np.sort(rng.uniform(heat.min(), heat.max(), 3))
    emission = tetvol.Emission("heat", [(knots[0], 0, 0, 0), (knots[1], 1.0, 0.3, 0.0), (knots[1], 1.5, 0.6, 0.1),
                                        (knots[2], 3.0, 2.0, 0.8)], scale=rng.uniform(0.3, 1.5))
    size = (np.array(shape) - 1) * spacing
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    camera = {"projection": "perspective", "eye": (size / 2 + 3 * np.linalg.norm(size) * direction).tolist(),
              "target": (size / 2).tolist(), "up": [0, 0, 1], "fov_y": 25.0}
    return mesh, tf, emission, camera


@pytest.mark.parametrize("seed", range(6))
def test_random_fires_against_the_float64_reference(seed):
    """Random density and heat fields, a transfer function with a step and an emission ramp with a
    step, random views: both modes within float of the reference (which shares no code)."""
    mesh, tf, emission, camera = random_fire(np.random.default_rng(40 + seed))
    want, _ = reference.render_reference(mesh.points, mesh.tets, mesh.point_data["density"], camera, 32, 28,
                                         tf=tf.points, emission=(mesh.point_data["heat"], emission.native_points()[:, :4]))
    without = tetvol.render(mesh, tetvol.Camera.from_json(camera), 32, 28, tf=tf, field="density",
                            early_termination=None).rgba
    assert np.abs(want - without).max() > 0.05          # the emission shows
    for mode in MODES:
        got = tetvol.render(mesh, tetvol.Camera.from_json(camera), 32, 28, tf=tf, field="density", emission=emission,
                            mode=mode, early_termination=None).rgba
        assert np.abs(got - want).max() < 2e-5 * max(1.0, want.max()), mode


@pytest.mark.parametrize("seed", range(4))
def test_overlapping_media_path_carries_the_emission(seed):
    """The same fire as two coincident volumes, one absorbing (the density's transfer function) and
    one emitting (zero extinction, the emission): overlapping media add, so the cluster path gives
    the one-volume image."""
    mesh, tf, emission, camera = random_fire(np.random.default_rng(60 + seed))
    cam = tetvol.Camera.from_json(camera)
    one = tetvol.render(mesh, cam, 32, 28, tf=tf, field="density", emission=emission, mode="exact",
                        early_termination=None).rgba
    dark = tetvol.TransferFunction([(0.0, 0.0, 0.0, 0.0, 0.0)])
    scene = tetvol.Scene()
    scene.add(mesh, field="density", tf=tf)
    scene.add(mesh, field="density", tf=dark, emission=emission)
    two = tetvol.render(scene, cam, 32, 28, mode="exact", early_termination=None).rgba
    assert np.abs(one - two).max() < 2e-5 * max(1.0, one.max())


def test_coincident_copies_emit_twice():
    mesh, tf, emission, camera = random_fire(np.random.default_rng(80))
    cam = tetvol.Camera.from_json(camera)
    scene = tetvol.Scene()
    scene.add(mesh, field="density", tf=tf, emission=emission)
    scene.add(mesh, field="density", tf=tf, emission=emission)
    twice = tetvol.render(scene, cam, 24, 20, mode="exact", early_termination=None).rgba
    doubled_tf = tetvol.TransferFunction(tf.points * np.array([1, 1, 1, 1, 2]))
    doubled = tetvol.Emission(emission.field, emission.points, scale=2 * emission.scale)
    one = tetvol.render(mesh, cam, 24, 20, tf=doubled_tf, field="density", emission=doubled, mode="exact",
                        early_termination=None).rgba
    assert np.abs(twice - one).max() < 2e-5 * max(1.0, one.max())


def test_bad_emissions_are_named():
    mesh, tf, emission, camera = random_fire(np.random.default_rng(81))
    with pytest.raises(InvalidArgumentError, match="'nope' not found"):
        tetvol.render(mesh, tetvol.Camera.from_json(camera), 8, 8, tf=tf, field="density",
                      emission=tetvol.Emission("nope", [(0, 1, 1, 1)]))
    with pytest.raises(InvalidArgumentError, match="needs a transfer function"):
        tetvol.render(mesh, tetvol.Camera.from_json(camera), 8, 8, field="density", emission=emission,
                      isosurfaces=[tetvol.Isosurface(0.5)])
    for points, match in (([], "at least one"), ([(0, -1, 0, 0)], ">= 0"), ([(0, 1, 1)], "4 numbers"),
                          ([(math.nan, 1, 1, 1)], "finite")):
        with pytest.raises(InvalidArgumentError, match=match):
            tetvol.Emission("heat", points)
    with pytest.raises(InvalidArgumentError, match="scale"):
        tetvol.Emission("heat", [(0, 1, 1, 1)], scale=-1)
    with pytest.raises(InvalidArgumentError, match="Emission"):
        tetvol.Scene().add(mesh, field="density", tf=tf, emission={"field": "heat"})
    cells = tetvol.TetMesh(mesh.points, mesh.tets, {"density": mesh.point_data["density"]},
                           cell_data={"c": np.ones(mesh.num_tets)})
    with pytest.raises(InvalidArgumentError, match="cell data"):
        tetvol.render(cells, tetvol.Camera.from_json(camera), 8, 8, tf=tf, field="density",
                      emission=tetvol.Emission("c", [(0, 1, 1, 1)]))


def test_grids_convert_together_and_keep_the_cells_that_glow():
    """from_grid with further fields: one mesh holding every field at the same nodes; cells the
    density's transfer function cannot see but the emission lights are kept, and the image equals
    that of the full split."""
    rng = np.random.default_rng(5)
    shape = (9, 8, 10)
    idx = np.stack(np.meshgrid(*(np.arange(n, dtype=float) for n in shape), indexing="ij"), axis=-1)
    density = np.where(idx[..., 0] < 4, rng.uniform(0.5, 1.0, shape), 0.0)   # smoke on one side only
    heat = 1.0 + 0.3 * idx[..., 0] + 0.1 * idx[..., 2]
    m = np.diag([0.2, 0.2, 0.2, 1.0])
    tf = tetvol.TransferFunction([(0.0, 0.3, 0.3, 0.3, 0.0), (0.4, 0.4, 0.4, 0.4, 0.0), (1.0, 0.6, 0.6, 0.6, 2.0)])
    emission = tetvol.Emission("heat", [(2.0, 0, 0, 0), (2.5, 1.0, 0.5, 0.1), (3.0, 0, 0, 0)])   # a band of flame
    culled = tetvol.from_grid(density, m, active=(tf, []), field="density", fields={"heat": heat}, emission=emission)
    smoke_only = tetvol.from_grid(density, m, active=(tf, []), field="density")
    full = tetvol.from_grid(density, m, field="density", fields={"heat": heat})
    assert set(culled.point_data) == {"density", "heat"}
    assert smoke_only.num_tets < culled.num_tets < full.num_tets
    points = culled.points / 0.2
    assert np.allclose(culled.point_data["heat"], 1.0 + 0.3 * points[:, 0] + 0.1 * points[:, 2])
    camera = tetvol.Camera.perspective((4.5, -2.5, 1.2), (0.8, 0.7, 0.9), (0, 0, 1), 40.0)
    a = tetvol.render(culled, camera, 40, 32, tf=tf, field="density", emission=emission, mode="exact",
                      early_termination=None).rgba
    b = tetvol.render(full, camera, 40, 32, tf=tf, field="density", emission=emission, mode="exact",
                      early_termination=None).rgba
    assert a[..., :3].max() > 0.1 and np.abs(a - b).max() < 1e-5


def test_bad_grid_fields_are_named():
    values = np.zeros((3, 3, 3))
    with pytest.raises(InvalidArgumentError, match=r"fields\['heat'\]: expected numbers of the values' shape"):
        tetvol.from_grid(values, fields={"heat": np.zeros((3, 3, 2))})
    with pytest.raises(InvalidArgumentError, match="distinct"):
        tetvol.from_grid(values, fields={"value": values})
    with pytest.raises(InvalidArgumentError, match="not among fields"):
        tetvol.from_grid(values, emission=tetvol.Emission("heat", [(0, 1, 1, 1)]))
    bad = np.zeros((3, 3, 3))
    bad[1, 2, 0] = np.nan
    with pytest.raises(tetvol.errors.NonFiniteError, match=r"fields\['heat'\]\[1, 2, 0\]"):
        tetvol.from_grid(values, fields={"heat": bad})


def test_emission_support_is_where_it_glows():
    e = tetvol.Emission("g", [(0.0, 0, 0, 0), (1.0, 1, 0, 0), (2.0, 0, 0, 0), (3.0, 0, 0, 0), (4.0, 0, 1, 0)])
    assert e.support() == [(0.0, 2.0), (3.0, math.inf)]
    assert tetvol.Emission("g", [(1.0, 0, 0, 1)]).support() == [(-math.inf, math.inf)]   # held at both ends
    assert tetvol.Emission("g", [(0.0, 1, 1, 1), (1.0, 1, 1, 1)], scale=0.0).support() == []


def test_blackbody_emission_follows_cycles_principled_volume():
    """Emission.blackbody against its definition (Cycles' Principled Volume: tint * sigma (1 - I + I T^4)
    * blackbody(T), T = temperature * g), at and between its sample points."""
    e = tetvol.Emission.blackbody("t", 0.0, 3.0, intensity=0.8, temperature=1000.0, tint=(1.0, 0.9, 0.8))
    g = np.linspace(0.0, 3.0, 2001)
    t = 1000.0 * g
    want = np.array([1.0, 0.9, 0.8]) * ((5.670373e-14 / math.pi) * (0.2 + 0.8 * t ** 4))[:, None] * tetvol.blackbody(t)
    got = e.evaluate(g)
    assert np.abs(got - want).max() <= 1e-3 * want.max()
    nodes = e.points[:, 0]
    assert np.allclose(e.evaluate(nodes), np.array([1.0, 0.9, 0.8]) * (
        (5.670373e-14 / math.pi) * (0.2 + 0.8 * (1000.0 * nodes) ** 4))[:, None] * tetvol.blackbody(1000.0 * nodes),
        rtol=1e-12, atol=0)
    assert np.allclose(e.evaluate([5.0]), e.evaluate([3.0]))   # held beyond the range
    for kwargs, match in ((dict(low=1.0, high=1.0), "high > low"), (dict(intensity=2.0), r"\[0, 1\]"),
                          (dict(temperature=-1.0), ">= 0"), (dict(tint=(1, 1)), "tint")):
        args = {"low": 0.0, "high": 1.0, **kwargs}
        with pytest.raises(InvalidArgumentError, match=match):
            tetvol.Emission.blackbody("t", **args)


@pytest.mark.parametrize("seed", range(6))
def test_packets_render_fires_bit_for_bit_as_the_scalar_tracer(seed):
    """Random fires in the packet tracer (lanes on dark steps, the scalar rule per lane where a step
    glows or crosses a control value): the scalar tracer's image bit for bit (simd=False), with
    isosurfaces, clipping and early termination among them, and most steps taken in packets."""
    rng = np.random.default_rng(90 + seed)
    mesh, tf, emission, camera = random_fire(rng)
    cam = tetvol.Camera.from_json(camera)
    kwargs = dict(tf=tf, field="density", emission=emission, early_termination=[None, 0.9][seed % 2])
    if seed % 3 == 1:
        d = mesh.point_data["density"]
        kwargs["isosurfaces"] = [tetvol.Isosurface(float(np.quantile(d, 0.6)), (0.9, 0.8, 0.3), 0.5)]
    for mode in MODES:
        packets = tetvol.render(mesh, cam, 32, 28, mode=mode, **kwargs)
        scalar = tetvol.render(mesh, cam, 32, 28, mode=mode, simd=False, **kwargs)
        assert np.array_equal(packets.rgba, scalar.rgba) and np.array_equal(packets.depth, scalar.depth), mode
        if packets.stats["simd"]:
            assert packets.stats["packet_tet_steps"] > 0.5 * packets.stats["tet_steps"]


@pytest.mark.parametrize("tolerance", [0.0, 0.02])
@pytest.mark.parametrize("seed", range(3))
def test_packets_render_grid_fires_bit_for_bit_as_the_scalar_tracer(seed, tolerance):
    """A grid fire by its trilinear interpolant (tolerance 0: every cell; 0.02: coarse linear tets and
    trilinear cells side by side) in the packet tracer: the scalar tracer's image bit for bit."""
    rng = np.random.default_rng(300 + seed)
    n = int(rng.integers(6, 12))
    x = np.linspace(0.0, 1.0, n)
    X, Y, Z = np.meshgrid(x, x, x, indexing="ij")
    c = rng.uniform(0.3, 0.7, 3)
    r2 = (X - c[0]) ** 2 + (Y - c[1]) ** 2 + (Z - c[2]) ** 2
    density = np.exp(-r2 / 0.15) * (1 + 0.3 * np.sin(7 * X) * np.cos(5 * Y))
    heat = np.exp(-r2 / 0.05) * rng.uniform(0.5, 1.5)
    tf = tetvol.TransferFunction([(0.0, 0.1, 0.1, 0.1, 0.0), (0.4, 0.3, 0.3, 0.3, 2.0), (1.5, 0.6, 0.5, 0.4, 4.0)])
    emission = tetvol.Emission("heat", [(0.0, 0, 0, 0), (0.3, 2.0, 0.5, 0.1), (0.6, 6.0, 3.0, 0.5), (1.2, 9, 8, 6)])
    m = np.diag([1.0 / (n - 1)] * 3 + [1.0])
    mesh = tetvol.from_grid(density, m, fields={"heat": heat}, emission=emission, tolerance=tolerance)
    cam = tetvol.Camera.perspective(list(rng.uniform(-1.5, 2.5, 2)) + [2.8], [0.5, 0.5, 0.5], [0, 0, 1], 35)
    for mode in MODES:
        kwargs = dict(tf=tf, emission=emission, mode=mode, early_termination=None)
        packets = tetvol.render(mesh, cam, 28, 24, **kwargs)
        scalar = tetvol.render(mesh, cam, 28, 24, simd=False, **kwargs)
        assert packets.rgba[..., :3].max() > 0.05
        assert np.array_equal(packets.rgba, scalar.rgba), (mode, np.abs(packets.rgba - scalar.rgba).max())
        if packets.stats["simd"]:
            assert packets.stats["packet_tet_steps"] > 0.5 * packets.stats["tet_steps"]
