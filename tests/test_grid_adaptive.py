# SPDX-License-Identifier: GPL-3.0-or-later
"""Adaptive grid conversion (``from_grid(..., tolerance=t)`` for t > 0, issue 23): the leaves of the
Kuhn hierarchy's longest-edge bisection, each rendering its own linear interpolant or, at the finest
level, its cell's trilinear one, so that the rendered field is within t of the grid's trilinear
interpolant wherever the difference can show.

Checked over many random grids, fields, maps and tolerances, each class able to fail: the rendered
field at random points located in the mesh (linear in linear tets, trilinear in trilinear ones)
against the trilinear interpolant, only where it shows; the mesh (tets, neighbours, boundary,
report) as the general build makes it of the same tets; watertight chords under constant extinction;
linear fields at the coarsest mesh; one curved spot, and one curved voxel at a grid corner, refining
only around it; isosurface depths against an independent root search of the trilinear interpolant;
images against the float64 trilinear reference within what the tolerance predicts; fires; gradients;
progress, cancellation and bad input."""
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


def random_case(rng, lo, hi, mirror=None):
    """A random grid shape (lo to hi - 1 nodes per axis), field on it and map."""
    shape = tuple(int(n) for n in rng.integers(lo, hi, 3))
    return shape, random_field(rng, shape), random_map(rng, mirror)


def node_coordinates(mesh, m):
    """Each vertex's grid index (i, j, k): the vertices are grid nodes."""
    inv = np.linalg.inv(m)
    idx = mesh.points @ inv[:3, :3].T + inv[:3, 3]
    rounded = np.rint(idx)
    assert np.abs(idx - rounded).max() < 1e-6
    return rounded.astype(np.int64)


def volumes(mesh):
    q = mesh.points[mesh.tets]
    return np.linalg.det(q[:, 1:] - q[:, :1]) / 6


def trilinear_at(values, points):
    """The grid's trilinear interpolant at index-space points (n, 3), float64."""
    upper = np.array(values.shape) - 1
    cell = np.clip(np.floor(points).astype(np.int64), 0, upper - 1)
    u = points - cell
    f = np.zeros(len(points))
    for c in range(8):
        d = np.array([c >> 2, (c >> 1) & 1, c & 1])
        w = np.prod(np.where(d == 1, u, 1 - u), axis=1)
        f += w * values[cell[:, 0] + d[0], cell[:, 1] + d[1], cell[:, 2] + d[2]]
    return f


def rendered_at(mesh, m, points, field="value"):
    """(tet, value) at index-space points (n, 3): the kept tet holding each point (-1: none) and the
    field the renderer sees there, the tet's linear interpolant of its vertex values or, in a tet
    rendering a trilinear cell (mesh.tet_cells), the trilinear interpolant of that cell's corners'
    values (mesh.cell_points)."""
    idx = node_coordinates(mesh, m).astype(float)
    f = np.asarray(mesh.point_data[field])
    corners = idx[mesh.tets]                                     # (T, 4, 3)
    inverse = np.linalg.inv((corners[:, 1:] - corners[:, :1]).transpose(0, 2, 1))
    cells, cell_points = mesh.tet_cells, mesh.cell_points
    tet = np.full(len(points), -1)
    value = np.full(len(points), np.nan)
    for s in range(0, len(points), 128):
        q = points[s:s + 128]
        lam = np.einsum("tij,ptj->pti", inverse, q[:, None, :] - corners[None, :, 0, :])
        lam = np.concatenate([1 - lam.sum(-1, keepdims=True), lam], -1)   # (P, T, 4)
        inside = np.all(lam >= -1e-12, axis=-1)
        for r in np.nonzero(inside.any(axis=1))[0]:
            t = int(np.argmax(inside[r]))
            tet[s + r] = t
            if cells[t] < 0:
                value[s + r] = lam[r, t] @ f[mesh.tets[t]]
                continue
            points8 = cell_points[cells[t]]                          # by parity
            at = idx[points8]
            origin = at.min(axis=0)
            u = q[r] - origin
            weights = np.prod(np.where(at - origin > 0.5, u, 1 - u), axis=1)
            value[s + r] = weights @ f[points8]
    return tet, value


def shows(a, b, support, isovalues):
    """Whether the closed interval between a and b meets an open interval of `support` or holds an isovalue."""
    lo, hi = min(a, b), max(a, b)
    return any(lo < h and hi > l for l, h in support) or any(lo <= c <= hi for c in isovalues)


def random_activity(rng, values, kind):
    """None, a transfer function seeing the upper part of the range, or that and an isovalue below it:
    (active, support intervals, isovalues, tf)."""
    if kind == 0:
        return None, [(-np.inf, np.inf)], [], None
    lo, hi = np.quantile(values, np.sort(rng.uniform(0.2, 0.7, 2)))
    tf = tetvol.TransferFunction([(lo, 1, 0.5, 0.2, 0.0), (hi, 1, 0.5, 0.2, 2.0), (values.max() + 1, 1, 1, 1, 2.0)])
    isovalues = [float(np.quantile(values, rng.uniform(0.05, 0.2)))] if kind == 2 else []
    return (tf, isovalues), tf.support(), isovalues, tf


def random_instances(seed, count, lo=4, hi=15):
    rng = np.random.default_rng(seed)
    for case in range(count):
        shape, values, m = random_case(rng, lo, hi, mirror=case % 2 == 1)
        fraction = float(np.exp(rng.uniform(np.log(1e-3), np.log(0.2))))
        yield case, rng, shape, m, values, fraction * float(np.ptp(values))


def test01_rendered_field_within_the_tolerance_of_the_trilinear_interpolant():
    """36 random grids, maps, tolerances, with and without a transfer function and isovalue: at 1500
    random points located in the mesh, the field the renderer sees is within the tolerance of the
    grid's trilinear interpolant, or the interval between them meets no extinction and holds no
    isovalue. Tets rendering a cell's interpolant carry the grid's own values at its corners, every
    vertex index & 7 is its node's parity, and the report's error is within the tolerance."""
    adaptive = trilinear = 0
    for case, rng, shape, m, values, tol in random_instances(2301, 36):
        active, support, isovalues, _ = random_activity(rng, values, case % 3)
        mesh = tetvol.from_grid(values, m, tolerance=tol, active=active)
        points = rng.uniform(0, 1, (1500, 3)) * (np.array(shape) - 1)
        tet, value = rendered_at(mesh, m, points)
        truth = trilinear_at(values, points)
        located = tet >= 0
        if active is None:
            assert located.all()
        assert located.sum() > 100
        for a, b in zip(value[located], truth[located]):
            if abs(a - b) > tol * (1 + 1e-9) + 1e-12:
                assert not shows(a, b, support, isovalues), (case, shape, tol, a, b)
        ijk = node_coordinates(mesh, m)
        used = np.unique(mesh.tets)
        parity = (ijk[:, 0] & 1) << 2 | (ijk[:, 1] & 1) << 1 | (ijk[:, 2] & 1)
        assert np.array_equal(parity[used], used & 7)
        f = mesh.point_data["value"]
        grid_at = values[ijk[:, 0], ijk[:, 1], ijk[:, 2]]
        assert np.array_equal(f[used], grid_at[used])
        cell_points = mesh.cell_points
        assert np.array_equal(parity[cell_points], np.broadcast_to(np.arange(8), cell_points.shape))
        assert np.array_equal(f[cell_points], grid_at[cell_points])
        for t in np.nonzero(mesh.tet_cells >= 0)[0]:  # a trilinear tet's vertices are its cell's corners
            assert set(mesh.tets[t]) <= set(cell_points[mesh.tet_cells[t]])
        assert 0 <= mesh.report.grid_error <= tol
        full = 6 * np.prod(np.array(shape) - 1)
        adaptive += mesh.num_tets < full
        trilinear += mesh.trilinear_cells > 0
        assert any("adaptive (tolerance" in n for n in mesh.report.notes)
    assert adaptive >= 20 and trilinear >= 10  # coarse tets and trilinear cells both exercised


def test02_the_mesh_is_what_the_general_build_makes_of_its_tets():
    """30 random cases: the adaptive mesh's neighbours, boundary and report are what the general
    (validating) construction finds in the same points and tets: conforming, no hanging faces, no
    flat or inverted tets; without culling the tets fill the box and are one component."""
    for case, rng, shape, m, values, tol in random_instances(2302, 30, 3, 19):
        active, _, _, _ = random_activity(rng, values, case % 3)
        mesh = tetvol.from_grid(values, m, tolerance=tol, active=active)
        general = tetvol.TetMesh(mesh.points, mesh.tets, mesh.point_data)
        assert np.array_equal(mesh.neighbors, general.neighbors), case
        assert np.array_equal(np.sort(mesh._native.boundary_faces), np.sort(general._native.boundary_faces))
        a, b = mesh.report, general.report
        for name in ("num_points", "num_tets", "used_points", "boundary_faces", "interior_faces", "components",
                     "inverted_tets", "zero_volume_tets", "sliver_tets", "hanging_faces", "inconsistent_neighbors",
                     "duplicate_points"):
            assert getattr(a, name) == getattr(b, name), (case, name)
        assert b.hanging_faces == 0 and b.inconsistent_neighbors == 0 and b.inverted_tets == 0
        assert a.min_quality == pytest.approx(b.min_quality, rel=1e-9)
        v = volumes(mesh)
        assert np.all(v > 0)
        if active is None:
            box = abs(np.linalg.det(m[:3, :3])) * np.prod(np.array(shape) - 1)
            assert v.sum() == pytest.approx(box, rel=1e-9) and a.components == 1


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
def test03_watertight_constant_extinction_chords(mode, tol):
    """Adaptive meshes with linear and trilinear tets side by side (check_watertight_chords); a
    non-conforming face would show."""
    rng = np.random.default_rng(2303 if mode == "exact" else 2304)

    mixed = []

    def convert(values, m, case):
        mesh = tetvol.from_grid(values, m, tolerance=float(np.exp(rng.uniform(np.log(0.003), np.log(0.1))))
                                * float(np.ptp(values)))
        mixed.append(mesh.num_tets < 6 * np.prod(np.array(values.shape) - 1) and mesh.trilinear_cells > 0)
        return mesh

    check_watertight_chords(rng, 24, convert, mode, tol)
    assert sum(mixed) >= 12  # coarse linear tets beside trilinear ones


def test04_linear_fields_convert_to_the_coarsest_mesh():
    """A linear field needs no refinement, whatever the tolerance: on 2^L + 1 nodes per axis the root
    cube's six tets, on any box the tets an unbounded tolerance gives (only the box's boundary is
    cut), no trilinear cell, every value exact; the same field made curved needs more."""
    rng = np.random.default_rng(2305)
    for case in range(12):
        shape = (2 ** (case + 1) + 1,) * 3 if case < 4 else tuple(int(n) for n in rng.integers(3, 30, 3))
        m = random_map(rng, mirror=case % 2 == 0)
        i, j, k = np.meshgrid(*[np.arange(n, dtype=float) for n in shape], indexing="ij")
        a = rng.integers(-8, 9, 4) / 4.0  # exactly representable: the interpolant is exact
        values = a[0] * i + a[1] * j + a[2] * k + a[3]
        tol = 1e-9 * max(float(np.ptp(values)), 1.0)
        mesh = tetvol.from_grid(values, m, tolerance=tol)
        coarsest = tetvol.from_grid(values, m, tolerance=1e30)
        assert mesh.num_tets == coarsest.num_tets and mesh.trilinear_cells == 0
        if case < 4:
            assert mesh.num_tets == 6
        points = rng.uniform(0, 1, (400, 3)) * (np.array(shape) - 1)
        _, value = rendered_at(mesh, m, points)
        assert np.abs(value - trilinear_at(values, points)).max() <= 1e-9 * (1 + np.abs(values).max())
        curved = tetvol.from_grid(values + 0.3 * max(np.ptp(values), 1.0) * np.sin(i / 2.0), m,
                                  tolerance=1e-3 * max(np.ptp(values), 1.0))
        assert curved.num_tets > mesh.num_tets


def test05_one_curved_spot_refines_only_around_it():
    """A linear field with one node raised (its eight cells curved): the mesh differs from the linear
    field's only near that node, the cells rendered trilinearly are among those eight, and the
    field is within the tolerance there (test01's measure)."""
    rng = np.random.default_rng(2306)
    for case in range(10):
        n = int(rng.integers(9, 33))
        shape = (n, n + int(rng.integers(0, 4)), n - int(rng.integers(0, 4)))
        m = random_map(rng, mirror=case % 2 == 1)
        i, j, k = np.meshgrid(*[np.arange(s, dtype=float) for s in shape], indexing="ij")
        a = rng.integers(-8, 9, 4) / 4.0
        base = a[0] * i + a[1] * j + a[2] * k + a[3]
        spot = tuple(int(rng.integers(1, s - 1)) for s in shape)
        bumped = base.copy()
        bumped[spot] += 1.0
        tol = float(rng.uniform(0.01, 0.3))
        plain = tetvol.from_grid(base, m, tolerance=tol)
        mesh = tetvol.from_grid(bumped, m, tolerance=tol)
        assert mesh.num_tets > plain.num_tets and mesh.trilinear_cells >= 1
        key = lambda msh: {tuple(sorted(map(tuple, node_coordinates(msh, m)[t]))) for t in msh.tets}
        changed = key(mesh) - key(plain)
        ijk = node_coordinates(mesh, m)
        # Tets not in the plain mesh grade away from the spot: each within twice its own size of it
        # (the closure bisects neighbours of a bisected tet's size, not farther), and few.
        for t in changed:
            v = np.array(t)
            lo, hi = v.min(axis=0), v.max(axis=0)
            distance = np.maximum(0, np.maximum(lo - spot, np.array(spot) - hi)).max()
            assert distance <= 2 * (hi - lo).max(), (case, shape, spot, t)
        assert len(changed) < 2000
        corner_sets = [ijk[mesh.cell_points[c]] for c in range(mesh.trilinear_cells)]
        for corners in corner_sets:
            lo = corners.min(axis=0)
            assert np.all(lo <= spot) and np.all(lo + 1 >= spot), (lo, spot)
        points = np.array(spot) + rng.uniform(-1.5, 1.5, (600, 3))
        points = np.clip(points, 0, np.array(shape) - 1)
        _, value = rendered_at(mesh, m, points)
        assert np.abs(value - trilinear_at(bumped, points)).max() <= tol * (1 + 1e-9)


def test05b_one_curved_voxel_refines_only_around_it():
    """A linear field with one of the grid's corner nodes raised: exactly one cell is curved. The mesh
    differs from the linear field's only near that cell (graded as in test05), that cell is the one
    rendered trilinearly, and the field is within the tolerance in and around it."""
    rng = np.random.default_rng(2316)
    for case in range(12):
        shape = tuple(int(n) for n in rng.integers(6, 30, 3))
        m = random_map(rng, mirror=case % 2 == 0)
        i, j, k = np.meshgrid(*[np.arange(s, dtype=float) for s in shape], indexing="ij")
        a = rng.integers(-8, 9, 4) / 4.0
        base = a[0] * i + a[1] * j + a[2] * k + a[3]
        spot = tuple(int(rng.integers(0, 2)) * (s - 1) for s in shape)  # a corner of the grid
        cell = np.array([min(c, s - 2) for c, s in zip(spot, shape)])  # its one cell's lowest corner
        bumped = base.copy()
        bumped[spot] += float(rng.choice([-1.0, 1.0])) * float(rng.uniform(0.5, 2.0))
        tol = float(rng.uniform(0.005, 0.2))
        plain = tetvol.from_grid(base, m, tolerance=tol)
        mesh = tetvol.from_grid(bumped, m, tolerance=tol)
        assert mesh.num_tets > plain.num_tets, case
        key = lambda msh: {tuple(sorted(map(tuple, node_coordinates(msh, m)[t]))) for t in msh.tets}
        changed = key(mesh) - key(plain)
        for t in changed:
            v = np.array(t)
            lo, hi = v.min(axis=0), v.max(axis=0)
            distance = np.maximum(0, np.maximum(lo - (cell + 1), cell - hi)).max()
            assert distance <= 2 * (hi - lo).max(), (case, shape, spot, t)
        assert len(changed) < 2000
        ijk = node_coordinates(mesh, m)
        # The bump (at least 0.5, over any tolerance here) is the measure's bound at that corner for
        # every tet of the cell: the cell renders its trilinear interpolant, and no other cell does.
        assert mesh.trilinear_cells == 1, case
        assert np.array_equal(ijk[mesh.cell_points[0]].min(axis=0), cell), (case, spot)
        points = cell + rng.uniform(-1.0, 2.0, (600, 3))
        points = np.clip(points, 0, np.array(shape) - 1)
        _, value = rendered_at(mesh, m, points)
        assert np.abs(value - trilinear_at(bumped, points)).max() <= tol * (1 + 1e-9)


def test06_isosurface_depths_are_the_trilinear_roots():
    """Isosurfaces of adaptive meshes at random tolerances (the tets whose range widened by their
    deviation holds the isovalue render their cells' interpolant, so no surface is stepped over at a
    linear face beside a trilinear one): the first crossing along each ray against an independent
    float64 root search of the trilinear interpolant (dense samples, then bisection); a ray whose
    samples miss a near-tangent crossing may disagree, a handful at most."""
    from test_grid_trilinear import camera_towards, trilinear_first_crossing
    rng = np.random.default_rng(2307)
    for case in range(9):
        shape, values, m = random_case(rng, 5, 11, case % 2 == 1)
        c = float(np.quantile(values, rng.uniform(0.3, 0.7)))
        tol = float(np.exp(rng.uniform(np.log(0.005), np.log(0.2)))) * float(np.ptp(values))
        active = (None, [c]) if case % 3 else (linear_tf(float(values.min()), float(values.max()), 0.0, 0.5), [c])
        mesh = tetvol.from_grid(values, m, active=active, tolerance=tol)
        assert mesh.num_tets < 6 * np.prod(np.array(shape) - 1) or mesh.trilinear_cells > 0
        size = 24
        camera = camera_towards(rng, mesh.points[np.unique(mesh.tets)], distance=1.4)
        result = tetvol.render(mesh, tetvol.Camera.from_json(camera), size, size,
                               isosurfaces=[tetvol.Isosurface(c, color=(1, 1, 1), opacity=1.0)])
        depth = trilinear_first_crossing(values, m, camera, size, c, samples_per_cell=200)
        hit, expected = np.isfinite(result.depth), np.isfinite(depth)
        assert np.count_nonzero(hit != expected) <= 1, case
        both = hit & expected
        assert both.sum() >= 10
        scale = np.linalg.norm(np.ptp(mesh.points, axis=0))
        assert np.abs(result.depth[both] - depth[both]).max() < 5e-6 * scale, case


def lipschitz(points, column):
    """The largest slope of a piecewise-linear table's column (value, ...), and its largest value."""
    points = np.asarray(points, float)
    x, y = points[:, 0], points[:, column]
    slopes = np.abs(np.diff(y)) / np.maximum(np.diff(x), 1e-300)
    return float(slopes.max(initial=0.0)), float(np.abs(y).max())


def image_bound(values, m, camera_json, size, stride, tf_points, tol, emission=None):
    """Per pixel, what a field within tol of the truth (where it shows) can change in the image: with
    the extinction tau and the radiance E = C tau of the transfer function Lipschitz in the field
    (constants L_tau, L_E), along a chord of length l the opacity moves by at most L_tau tol l and
    the colour by tol l (L_E + E_max L_tau l / 2) (|exp(-a) - exp(-b)| <= |a - b|); an emission
    field (g, its points, its tolerance) adds its own L l tol_g."""
    o, d, _ = reference.camera_rays(camera_json, size, size, stride)
    inv = np.linalg.inv(m)
    oi, di = o @ inv[:3, :3].T + inv[:3, 3], d @ inv[:3, :3].T
    _, _, length = box_chord(oi, di, np.zeros(3), np.array(values.shape, float) - 1)
    # box_chord's parameter is the ray's (unit world direction): the chord in world units.
    l_tau, _ = lipschitz(tf_points, 4)
    x = np.linspace(tf_points[0][0], tf_points[-1][0], 20001)
    radiance = np.interp(x, tf_points[:, 0], tf_points[:, 4])[:, None] * np.stack(
        [np.interp(x, tf_points[:, 0], tf_points[:, c]) for c in (1, 2, 3)], -1)
    l_e = float(np.abs(np.diff(radiance, axis=0)).max() / (x[1] - x[0])) * 1.01
    e_max = float(radiance.max())
    colour = tol * length * (l_e + e_max * l_tau * length / 2)
    if emission is not None:
        g_points, g_tol = emission
        l_g = max(lipschitz(g_points, c)[0] for c in (1, 2, 3))
        e_max += max(lipschitz(g_points, c)[1] for c in (1, 2, 3))
        colour = (tol * l_e + g_tol * l_g) * length + e_max * tol * l_tau * length ** 2 / 2
    alpha = tol * l_tau * length
    return np.stack([colour, colour, colour, alpha], -1)  # (rays, 4), rows of the image in order


@pytest.mark.parametrize("seed", range(6))
def test07_images_against_the_float64_trilinear_reference(seed):
    """Random grids, maps, transfer functions and tolerances: every pixel within what the tolerance
    bounds (image_bound, plus float integration) of the float64 reference of the trilinear
    interpolant, in both modes, and the error falls with the tolerance."""
    from test_grid_trilinear import camera_towards, random_tf
    rng = np.random.default_rng(2310 + seed)
    shape, values, m = random_case(rng, 6, 13, seed % 2 == 1)
    tf = random_tf(rng, float(values.min()), float(values.max()))
    active = (tf, []) if seed % 2 == 0 else None
    size = 32
    corners = np.array([[a, b, c] for a in (0, 1) for b in (0, 1) for c in (0, 1)]) * (np.array(shape) - 1)
    camera = camera_towards(rng, corners @ m[:3, :3].T + m[:3, 3])
    truth = reference.render_trilinear(values, m, camera, size, size, tf.points, order=12)
    errors_seen = []
    for fraction in (1e-3, 1e-2, 1e-1):
        tol = fraction * float(np.ptp(values))
        mesh = tetvol.from_grid(values, m, active=active, tolerance=tol)
        bound = image_bound(values, m, camera, size, 1, np.asarray(tf.points), tol).reshape(size, size, 4)
        for mode in ("exact", "preint"):
            image = tetvol.render(mesh, tetvol.Camera.from_json(camera), size, size, tf=tf, mode=mode,
                                  early_termination=None).rgba
            assert np.all(np.abs(image - truth) <= bound + 2e-5), (seed, fraction, mode)
        errors_seen.append(float(np.sqrt(np.mean((image - truth) ** 2))))
    assert errors_seen[0] <= errors_seen[2] + 1e-6


@pytest.mark.parametrize("seed", range(4))
def test08_fires_against_the_float64_trilinear_reference(seed):
    """A density that absorbs and a heat that emits (a ramp with a step) in one adaptive mesh, the heat
    held to the same fraction of its range: the heat field at random points within its tolerance of
    its trilinear interpolant where it glows, and the image within the bound both fields' tolerances
    give of the trilinear reference's."""
    from test_grid_trilinear import camera_towards, random_tf
    rng = np.random.default_rng(2320 + seed)
    shape, density, m = random_case(rng, 5, 11, seed % 2 == 0)
    heat = 300 * random_field(rng, shape)
    tf = random_tf(rng, float(density.min()), float(density.max()))
    g_lo, g_hi = float(heat.min()), float(heat.max())
    mid = 0.5 * (g_lo + g_hi)
    emission = tetvol.Emission("heat", [(g_lo, 0.0, 0.0, 0.0), (mid, 0.4, 0.1, 0.0), (mid + 1e-9 * (g_hi - g_lo), 1.5, 0.6, 0.1),
                                        (g_hi, 2.5, 1.6, 0.4)], scale=float(rng.uniform(0.5, 2.0)))
    fraction = float(np.exp(rng.uniform(np.log(3e-3), np.log(0.05))))
    tol, heat_tol = fraction * float(np.ptp(density)), fraction * float(np.ptp(heat))
    mesh = tetvol.from_grid(density, m, field="density", fields={"heat": heat}, emission=emission,
                            active=(tf, []), tolerance=tol)
    points = rng.uniform(0, 1, (1500, 3)) * (np.array(shape) - 1)
    tet, value = rendered_at(mesh, m, points, field="heat")
    truth = trilinear_at(heat, points)
    glow = emission.support()
    for a, b in zip(value[tet >= 0], truth[tet >= 0]):
        if abs(a - b) > heat_tol * (1 + 1e-9):
            assert not shows(a, b, glow, []), (a, b, heat_tol)
    size = 28
    camera = camera_towards(rng, mesh.points[np.unique(mesh.tets)], distance=1.8)
    points_e = emission.native_points()[:, :4]
    want = reference.render_trilinear(density, m, camera, size, size, tf.points, emission=(heat, points_e))
    bound = image_bound(density, m, camera, size, 1, np.asarray(tf.points), tol,
                        emission=(points_e, heat_tol)).reshape(size, size, 4)
    for mode in ("exact", "preint"):
        got = tetvol.render(mesh, tetvol.Camera.from_json(camera), size, size, tf=tf, field="density",
                            emission=emission, mode=mode, early_termination=None).rgba
        assert np.all(np.abs(got - want) <= bound + 2e-5 * max(1.0, want.max())), mode


def test09_gradients_are_the_full_grids():
    """Shading gradients at the adaptive mesh's vertices are the full split's at the same nodes."""
    rng = np.random.default_rng(2309)
    for _ in range(5):
        shape, values, m = random_case(rng, 4, 14, mirror=True)
        full = tetvol.from_grid(values, m)
        mesh = tetvol.from_grid(values, m, tolerance=0.02 * np.ptp(values))
        idx_full, idx = node_coordinates(full, m), node_coordinates(mesh, m)
        by_node = {tuple(p): g for p, g in zip(idx_full, full.vertex_gradients())}
        used = np.unique(mesh.tets)
        expected = np.array([by_node[tuple(p)] for p in idx[used]])
        assert np.allclose(mesh.vertex_gradients()[used], expected, rtol=1e-12, atol=1e-12 * np.abs(expected).max())


def test10_bad_tolerances_and_combinations():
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


def test11_progress_and_cancel():
    values = random_field(np.random.default_rng(2311), (60, 60, 60))
    seen = []
    tetvol.from_grid(values, np.eye(4), tolerance=1e-3 * np.ptp(values), progress=seen.append)
    assert seen == sorted(seen) and seen[-1] == 1.0 and len(seen) >= 8
    for after in (0.1, 0.5, 0.8):
        seen = []
        with pytest.raises(errors.CancelledError):
            tetvol.from_grid(values, np.eye(4), tolerance=1e-3 * np.ptp(values), progress=seen.append,
                             cancel=lambda: bool(seen) and seen[-1] >= after)
        assert seen[-1] >= after


def test_fit_no_longer_applies_and_says_so():
    """fit= (the earlier scheme's least-squares vertex values) warns and changes nothing: the mesh
    keeps the grid's values."""
    values = np.random.default_rng(3).random((6, 6, 6))
    plain = tetvol.from_grid(values, np.eye(4), tolerance=0.05)
    for fit in (True, False):
        with pytest.warns(DeprecationWarning, match="fit= no longer applies"):
            mesh = tetvol.from_grid(values, np.eye(4), tolerance=0.05, fit=fit)
        assert np.array_equal(mesh.tets, plain.tets) and np.array_equal(mesh.point_data["value"],
                                                                        plain.point_data["value"])
