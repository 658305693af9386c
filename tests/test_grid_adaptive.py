# SPDX-License-Identifier: GPL-3.0-or-later
"""Adaptive grid conversion (``from_grid(..., tolerance=)``, issue 17): every grid value reproduced
within the tolerance (checked by locating each node in the mesh, in Python), conformity (no hanging
faces, the box's volume and surface), watertight chords under constant extinction on rays along grid
lines, through vertices and in face planes, the coarsest mesh for linear fields, tolerance 0 as the
full split, the transfer function's measure, further fields, gradients, and bad input. Every class
over many random grids, fields, maps and tolerances."""
import numpy as np
import pytest

import tetvol
from tetvol import errors, reference
from closed_forms import box_chord, linear_tf, plane_camera

WIDTH = 23


def random_map(rng, mirror=None):
    """A random rotation times positive scales plus an offset; mirrored (negative determinant) on request."""
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    if mirror:
        q[:, 1] = -q[:, 1]
    m = np.eye(4)
    m[:3, :3] = q @ np.diag(np.exp(rng.uniform(-1.5, 1.0, 3)))
    m[:3, 3] = rng.uniform(-5, 5, 3)
    return m


def random_field(rng, shape):
    """Gaussian bumps, a wave and a linear ramp over the index box: smooth in places, sharp in others."""
    i, j, k = np.meshgrid(*[np.linspace(0, 1, n) for n in shape], indexing="ij")
    f = rng.normal() * i + rng.normal() * j + rng.normal() * k
    for _ in range(int(rng.integers(1, 4))):
        c, w = rng.uniform(0, 1, 3), rng.uniform(0.05, 0.4)
        f = f + rng.normal() * np.exp(-((i - c[0]) ** 2 + (j - c[1]) ** 2 + (k - c[2]) ** 2) / w ** 2)
    return f + 0.2 * np.sin(rng.uniform(2, 9) * i + rng.uniform(0, 6) * j)


def node_coordinates(mesh, m):
    """Each vertex's grid index (i, j, k): the vertices are grid nodes."""
    inv = np.linalg.inv(m)
    idx = mesh.points @ inv[:3, :3].T + inv[:3, 3]
    rounded = np.rint(idx)
    assert np.abs(idx - rounded).max() < 1e-6
    return rounded.astype(np.int64)


def interpolate_at_nodes(mesh, m, shape, field="value"):
    """The mesh's interpolant of ``field`` at every grid node (NaN where no tet holds the node), found
    by locating the nodes of each tet's integer bounding box in it; tets with equal box sizes are
    done together. Asserts that the tets holding one node agree on its value."""
    idx = node_coordinates(mesh, m)
    f = mesh.point_data[field]
    p = idx[mesh.tets]                      # (T, 4, 3)
    lo, hi = p.min(axis=1), p.max(axis=1)
    out = np.full(shape, np.nan)
    extents = hi - lo
    for extent in np.unique(extents, axis=0):
        group = np.where(np.all(extents == extent, axis=1))[0]
        offsets = np.stack(np.meshgrid(*[np.arange(e + 1) for e in extent], indexing="ij"), -1).reshape(-1, 3)
        nodes = lo[group][:, None, :] + offsets[None]            # (G, B, 3)
        edges = (p[group, 1:] - p[group, :1]).transpose(0, 2, 1).astype(float)  # columns: v_r - v_0
        rel = (nodes - p[group, :1]).astype(float)               # (G, B, 3)
        lam = np.linalg.solve(edges[:, None], rel[..., None])[..., 0]   # (G, B, 3)
        lam = np.concatenate([1 - lam.sum(-1, keepdims=True), lam], -1)
        inside = np.all(lam >= -1e-9, axis=-1)
        value = np.einsum("gbv,gv->gb", lam, f[mesh.tets[group]])
        g, b = np.nonzero(inside)
        n = nodes[g, b]
        seen = out[n[:, 0], n[:, 1], n[:, 2]]
        both = ~np.isnan(seen)
        assert np.allclose(seen[both], value[g, b][both], rtol=0, atol=1e-9 * (1 + np.abs(f).max()))
        out[n[:, 0], n[:, 1], n[:, 2]] = value[g, b]
    return out


def random_case(rng, lo, hi, mirror=None):
    """A random grid shape (lo to hi - 1 nodes per axis), field on it and map."""
    shape = tuple(int(n) for n in rng.integers(lo, hi, 3))
    return shape, random_field(rng, shape), random_map(rng, mirror)


def volumes(mesh):
    q = mesh.points[mesh.tets]
    return np.linalg.det(q[:, 1:] - q[:, :1]) / 6


def boundary_area(mesh):
    faces = np.array([[1, 2, 3], [0, 3, 2], [0, 1, 3], [0, 2, 1]])
    neighbors = mesh.neighbors
    t, k = np.nonzero(neighbors < 0)
    tri = mesh.points[mesh.tets[t][np.arange(len(t))[:, None], faces[k]]]
    return 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()


def random_instances(seed, count):
    rng = np.random.default_rng(seed)
    for case in range(count):
        shape = tuple(int(n) for n in rng.integers(3, 19, 3))
        m = random_map(rng, mirror=case % 3 == 1)
        values = random_field(rng, shape)
        fraction = float(np.exp(rng.uniform(np.log(1e-4), np.log(0.3))))
        yield rng, shape, m, values, fraction * float(np.ptp(values))


def test01_every_grid_value_within_the_tolerance_and_conforming():
    """30 random grids, maps and tolerances: each node located in the mesh is off by at most the
    tolerance (and the report's worst error is that maximum), every node is covered, no hanging faces,
    one component, positive volumes summing to the box's, and the boundary is the box's surface."""
    adaptive_cases = 0
    for rng, shape, m, values, tol in random_instances(1700, 30):
        mesh = tetvol.from_grid(values, m, tolerance=tol)
        at_nodes = interpolate_at_nodes(mesh, m, shape)
        assert not np.isnan(at_nodes).any(), "a grid node outside every tet"
        error = np.abs(at_nodes - values)
        assert error.max() <= tol * (1 + 1e-9) + 1e-12, (shape, tol, error.max())
        assert mesh.report.grid_error == pytest.approx(error.max(), rel=1e-9, abs=1e-12)
        r = mesh.report
        assert r.hanging_faces == 0 and r.inconsistent_neighbors == 0 and r.inverted_tets == 0
        assert r.components == 1 and r.duplicate_points == 0
        v = volumes(mesh)
        box = abs(np.linalg.det(m[:3, :3])) * np.prod(np.array(shape) - 1)
        assert np.all(v > 0) and v.sum() == pytest.approx(box, rel=1e-9)
        a = m[:3, :3] * (np.array(shape) - 1)  # the box's edge vectors as columns
        surface = 2 * sum(np.linalg.norm(np.cross(a[:, x], a[:, y])) for x, y in ((0, 1), (1, 2), (0, 2)))
        assert boundary_area(mesh) == pytest.approx(surface, rel=1e-9)
        full = 6 * np.prod(np.array(shape) - 1)
        adaptive_cases += mesh.num_tets < full
        assert any("adaptive (tolerance" in n for n in r.notes)
    assert adaptive_cases >= 20  # the instances exercise coarse tets, not only the full split


def chord_cases(rng, count):
    """(normal, point, direction) for rays along grid lines, through a vertex, and in face planes of
    the hierarchy (node planes x_i = c and diagonal planes x_i +- x_j = c through a node)."""
    for k in range(count):
        kind = k % 4
        if kind == 0:  # along grid lines: a row of rays along an axis, spaced one node apart
            axis = k % 3
            normal = np.eye(3)[(axis + 1) % 3]
            yield "grid lines", normal, np.eye(3)[axis], True
        elif kind == 1:  # node plane, oblique in-plane directions
            normal = np.eye(3)[k % 3]
            d = np.cross(normal, rng.normal(size=3))
            yield "node plane", normal, d / np.linalg.norm(d), False
        else:  # diagonal planes x_i - x_j = c or x_i + x_j = c
            i, j = [(0, 1), (1, 2), (0, 2)][(k // 4) % 3]
            normal = np.zeros(3)
            normal[i], normal[j] = 1.0, (-1.0 if kind == 2 else 1.0)
            normal /= np.linalg.norm(normal)
            d = np.cross(normal, rng.normal(size=3))
            yield "diagonal plane", normal, d / np.linalg.norm(d), False


def check_watertight_chords(rng, count, convert, mode, tol):
    """Constant extinction over meshes `convert(values, m, case)` makes of random curved fields: each
    ray's opacity is that of its exact chord through the box, on `count` planes x 23 rays (along grid
    lines, through vertices and in face planes); a crack or an overlap at a face would show."""
    for case, (kind, normal, d, on_lines) in enumerate(chord_cases(rng, count)):
        shape = tuple(int(n) for n in rng.integers(5, 18, 3))
        h = float(np.exp(rng.uniform(np.log(0.05), np.log(3.0))))
        offset = rng.uniform(-2, 2, 3)
        m = np.diag([h, h, h, 1.0])
        m[:3, 3] = offset
        values = random_field(rng, shape)
        mesh = convert(values, m, case)
        lo, hi = offset, offset + h * (np.array(shape) - 1)
        tau = 0.9 / (h * max(shape))
        tf = linear_tf(float(values.min()) - 1, float(values.max()) + 1, tau, tau)
        node = offset + h * np.array([rng.integers(1, n - 1) for n in shape])
        span = (WIDTH * h) if on_lines else 1.4 * float((hi - lo).max())
        eye = node - 3.0 * float((hi - lo).max()) * d
        camera = plane_camera(eye, d, normal, span, WIDTH)
        result = tetvol.render(mesh, camera, WIDTH, 1, tf=tf, mode=mode, early_termination=None)
        assert result.stats["step_cap_hits"] == 0
        o, dirs = camera.rays(WIDTH, 1)
        _, _, length = box_chord(o[0], dirs[0], lo, hi)
        alpha = -np.expm1(-tau * length)
        # Rays whose origin rounding put them within 1e-9 of a boundary plane they run along (not on
        # it) are on the side rounding chose: left out. Rays exactly on one follow the rule.
        gap = np.minimum(np.abs(o[0] - lo), np.abs(o[0] - hi))
        ambiguous = np.any((dirs[0] == 0) & (gap > 0) & (gap < 1e-9 * h), axis=-1)
        assert (length[~ambiguous] > 0).sum() >= 3
        error = np.abs(result.rgba[0, :, 3] - alpha)[~ambiguous]
        assert error.max() < tol, (case, kind, shape, result.rgba[0, :, 3], alpha)


@pytest.mark.parametrize("mode, tol", [("exact", 1e-5), ("preint", 2e-4)])
def test02_watertight_constant_extinction_chords(mode, tol):
    """Adaptive meshes (check_watertight_chords); a non-conforming face would show."""
    rng = np.random.default_rng(1717 if mode == "exact" else 1718)

    def convert(values, m, case):
        mesh = tetvol.from_grid(values, m, tolerance=float(rng.uniform(0.01, 0.1)) * float(np.ptp(values)))
        assert mesh.num_tets < 6 * np.prod(np.array(values.shape) - 1)
        return mesh

    check_watertight_chords(rng, 24, convert, mode, tol)


def test03_linear_fields_convert_to_the_coarsest_mesh():
    """A linear field needs no refinement: on 2^L + 1 nodes per axis, the root cube's six tets; on any
    box, the same tets as an unbounded tolerance (only the box's boundary is cut), and every node
    exact; a curved field on the same box needs more."""
    rng = np.random.default_rng(1703)
    for case in range(12):
        if case < 4:
            shape = (2 ** (case + 1) + 1,) * 3
        else:
            shape = tuple(int(n) for n in rng.integers(3, 30, 3))
        m = random_map(rng, mirror=case % 2 == 0)
        i, j, k = np.meshgrid(*[np.arange(n, dtype=float) for n in shape], indexing="ij")
        a = rng.normal(size=4)
        values = a[0] * i + a[1] * j + a[2] * k + a[3]
        tol = 1e-9 * float(np.ptp(values))
        mesh = tetvol.from_grid(values, m, tolerance=tol)
        coarsest = tetvol.from_grid(values, m, tolerance=1e30)
        assert mesh.num_tets == coarsest.num_tets
        if case < 4:
            assert mesh.num_tets == 6
        at_nodes = interpolate_at_nodes(mesh, m, shape)
        assert np.abs(at_nodes - values).max() <= tol
        curved = tetvol.from_grid(values + 0.3 * np.ptp(values) * np.sin(i / 2.0), m, tolerance=1e-3 * np.ptp(values))
        assert curved.num_tets > mesh.num_tets


def test04_no_tolerance_is_the_full_split():
    """tolerance=None is the full split (tolerance 0, the grid's trilinear interpolant on the full
    split's tets, is tests/test_grid_trilinear.py's)."""
    rng = np.random.default_rng(1704)
    for _ in range(4):
        shape, values, m = random_case(rng, 3, 12)
        tf = tetvol.TransferFunction([(-0.5, 1, 1, 1, 0.0), (0.5, 1, 1, 1, 3.0)])
        for active in (None, (tf, [0.2])):
            full = tetvol.from_grid(values, m, active=active)
            again = tetvol.from_grid(values, m, active=active, tolerance=None)
            assert np.array_equal(again.tets, full.tets) and np.array_equal(again.points, full.points)
            assert again.report.grid_error == 0.0


def support_or_iso(a, b, intervals, isovalues):
    """Whether the closed interval [a, b] meets an open interval of positive extinction or holds an isovalue."""
    return any(a < hi and b > lo for lo, hi in intervals) or any(a <= c <= b for c in isovalues)


def test05_transfer_function_measure():
    """active=(tf, isovalues): every node held by a kept tet is within the tolerance, or the interval
    between its value and the mesh's meets no extinction and holds no isovalue (the measure the
    docstring states); the kept tets' interpolant is visible; invisible regions stay coarse."""
    rng = np.random.default_rng(1705)
    for case in range(12):
        shape, values, m = random_case(rng, 6, 20)
        lo, hi = np.quantile(values, [0.3, 0.6])
        tf = tetvol.TransferFunction([(lo, 1, 0.5, 0.2, 0.0), (hi, 1, 0.5, 0.2, 2.0), (values.max() + 1, 1, 1, 1, 2.0)])
        isovalues = [float(np.quantile(values, 0.1))] if case % 2 else []
        tol = float(rng.uniform(0.002, 0.05)) * float(np.ptp(values))
        mesh = tetvol.from_grid(values, m, active=(tf, isovalues), tolerance=tol)
        plain = tetvol.from_grid(values, m, tolerance=tol)
        assert mesh.num_tets < plain.num_tets
        at_nodes = interpolate_at_nodes(mesh, m, shape)
        held = ~np.isnan(at_nodes)
        u, v = at_nodes[held], values[held]
        support = tf.support()
        for a, b in zip(u, v):
            if abs(a - b) > tol * (1 + 1e-9):
                assert not support_or_iso(min(a, b), max(a, b), support, isovalues), (a, b, tol)
        # Kept where the grid's values are visible; the fitted values are within the tolerance of them.
        f = mesh.point_data["value"][mesh.tets]
        assert all(support_or_iso(t.min() - tol, t.max() + tol, support, isovalues) for t in f)
        assert mesh.report.hanging_faces == 0 and mesh.report.inconsistent_neighbors == 0


def test06_gradients_are_the_full_grids():
    """Shading gradients at the adaptive mesh's vertices are the full split's at the same nodes."""
    rng = np.random.default_rng(1706)
    for _ in range(5):
        shape, values, m = random_case(rng, 4, 14, mirror=True)
        full = tetvol.from_grid(values, m)
        mesh = tetvol.from_grid(values, m, tolerance=0.02 * np.ptp(values))
        idx_full, idx = node_coordinates(full, m), node_coordinates(mesh, m)
        by_node = {tuple(p): g for p, g in zip(idx_full, full.vertex_gradients())}
        expected = np.array([by_node[tuple(p)] for p in idx])
        assert np.allclose(mesh.vertex_gradients(), expected, rtol=1e-12, atol=1e-12 * np.abs(expected).max())


def test07_further_fields_within_their_share_of_the_tolerance():
    """A fire's heat beside its density: the heat is reproduced within the same fraction of its own
    range, and the emission keeps the tets where it glows."""
    rng = np.random.default_rng(1707)
    for _ in range(6):
        shape = tuple(int(n) for n in rng.integers(5, 16, 3))
        density, heat = random_field(rng, shape), 300 * random_field(rng, shape)
        m = random_map(rng)
        fraction = float(rng.uniform(0.003, 0.05))
        mesh = tetvol.from_grid(density, m, fields={"heat": heat}, tolerance=fraction * np.ptp(density))
        at_nodes = interpolate_at_nodes(mesh, m, shape, field="heat")
        assert np.abs(at_nodes - heat).max() <= fraction * np.ptp(heat) * (1 + 1e-9)
        dens_at = interpolate_at_nodes(mesh, m, shape)
        assert np.abs(dens_at - density).max() <= fraction * np.ptp(density) * (1 + 1e-9)
        # The emission's glow keeps tets whose density is invisible.
        tf = tetvol.TransferFunction([(density.max() + 1, 1, 1, 1, 0.0), (density.max() + 2, 1, 1, 1, 1.0)])
        glow = tetvol.Emission("heat", [(np.quantile(heat, 0.5), 0, 0, 0), (heat.max(), 1, 0.5, 0.1)])
        lit = tetvol.from_grid(density, m, fields={"heat": heat}, emission=glow, active=(tf, []),
                               tolerance=fraction * np.ptp(density))
        assert lit.num_tets > 0
        h = lit.point_data["heat"][lit.tets]
        # Kept on the grid's values; the fitted ones are within the heat's tolerance of them.
        assert np.all(h.max(axis=1) > np.quantile(heat, 0.5) - fraction * np.ptp(heat) * (1 + 1e-9))


def test08_renders_as_the_float64_reference_sees_it():
    """The walk over adaptive meshes: exact mode against the float64 reference on the same mesh."""
    rng = np.random.default_rng(1708)
    for _ in range(3):
        shape, values, m = random_case(rng, 8, 16)
        mesh = tetvol.from_grid(values, m, tolerance=0.01 * np.ptp(values))
        lo, hi = mesh.points.min(axis=0), mesh.points.max(axis=0)
        centre = 0.5 * (lo + hi)
        eye = centre + 2.5 * float(np.linalg.norm(hi - lo)) * np.array([0.6, -0.7, 0.4])
        camera = tetvol.Camera.perspective(eye, centre, [0, 0, 1], 35)
        tf = tetvol.TransferFunction([(values.min(), 0.2, 0.4, 1, 0.5 / np.linalg.norm(hi - lo)),
                                      (values.max(), 1, 0.6, 0.1, 4.0 / np.linalg.norm(hi - lo))])
        fast = tetvol.render(mesh, camera, 32, 32, tf=tf, mode="exact", early_termination=None).rgba
        ref, _ = reference.render_reference(mesh.points, mesh.tets, mesh.point_data["value"], camera.to_json(), 32,
                                            32, tf=tf.points)
        assert np.abs(fast - ref).max() < 2e-5


def test09_bad_tolerances_and_combinations():
    values = np.random.default_rng(0).random((5, 5, 5))
    for bad, match in ((-1.0, "tolerance must be finite and >= 0"), (float("nan"), "tolerance must be finite"),
                       (float("inf"), "tolerance must be finite"), ("fine", "tolerance: expected a number")):
        with pytest.raises(errors.InvalidArgumentError, match=match):
            tetvol.from_grid(values, np.eye(4), tolerance=bad)
    with pytest.raises(errors.InvalidArgumentError, match="tolerance needs split=6"):
        tetvol.from_grid(values, np.eye(4), split=5, tolerance=0.1)
    with pytest.raises(errors.InvalidArgumentError, match="cannot take a cell mask"):
        tetvol.from_grid(values, np.eye(4), active=np.ones((4, 4, 4), bool), tolerance=0.1)
    bad = values.copy()
    bad[1, 2, 3] = np.inf
    with pytest.raises(errors.NonFiniteError, match=r"values\[1, 2, 3\]"):
        tetvol.from_grid(bad, np.eye(4), tolerance=0.1)


def test10_progress_and_cancel():
    values = random_field(np.random.default_rng(1710), (60, 60, 60))
    seen = []
    tetvol.from_grid(values, np.eye(4), tolerance=1e-3 * np.ptp(values), progress=seen.append)
    assert seen == sorted(seen) and seen[-1] == 1.0 and len(seen) >= 8
    for after in (0.1, 0.5, 0.8):
        seen = []
        with pytest.raises(errors.CancelledError):
            tetvol.from_grid(values, np.eye(4), tolerance=1e-3 * np.ptp(values), progress=seen.append,
                             cancel=lambda: bool(seen) and seen[-1] >= after)
        assert seen[-1] >= after
