# SPDX-License-Identifier: GPL-3.0-or-later
"""Face adjacency, per-tet gradients and Green–Gauss vertex gradients against direct computations."""
import itertools

import numpy as np
import pytest

import tetvol
from meshes import delaunay_mesh, grid_mesh

FACES = [(1, 2, 3), (0, 3, 2), (0, 1, 3), (0, 2, 1)]  # face k is opposite vertex k


def brute_force_adjacency(tets):
    faces = {}
    for t, tet in enumerate(tets):
        for k, f in enumerate(FACES):
            faces.setdefault(tuple(sorted(tet[list(f)])), []).append(4 * t + k)
    nb = -np.ones(4 * len(tets), dtype=np.int64)
    for refs in faces.values():
        if len(refs) == 2:
            nb[refs[0]], nb[refs[1]] = refs[1], refs[0]
    return nb.reshape(-1, 4)


@pytest.mark.parametrize("seed", [0, 1])
def test01_adjacency_matches_brute_force(seed):
    mesh = delaunay_mesh(np.random.default_rng(seed), 200)
    assert np.array_equal(mesh.neighbors, brute_force_adjacency(mesh.tets))
    nb = mesh.neighbors.ravel()
    inner = nb >= 0
    # Symmetric: the neighbour's neighbour is the face itself.
    assert np.array_equal(nb[nb[inner]], np.nonzero(inner)[0])
    assert mesh.report.boundary_faces == int((~inner).sum())


def test02_tets_are_positively_oriented_and_neighbours_consistent():
    mesh = delaunay_mesh(np.random.default_rng(3), 150)
    p = mesh.points[mesh.tets]
    assert np.all(np.linalg.det(p[:, 1:] - p[:, :1]) > 0)
    assert mesh.report.inconsistent_neighbors == 0


def test03_tet_gradients_exact_on_linear_field():
    g = np.array([0.7, -1.3, 2.1])
    mesh = delaunay_mesh(np.random.default_rng(4), 150, f=lambda p: p @ g + 3.0)
    assert np.allclose(mesh.tet_gradients(), g, rtol=0, atol=1e-9)


def test04_green_gauss_exact_on_linear_field_at_every_vertex():
    """A linear field has the same gradient in every tet, so the volume-weighted mean is exact
    at interior and boundary vertices alike."""
    g = np.array([-0.4, 0.9, 1.7])
    mesh = delaunay_mesh(np.random.default_rng(5), 200, f=lambda p: p @ g - 1.0)
    assert np.allclose(mesh.vertex_gradients(), g, rtol=0, atol=1e-9)


def boundary_vertex_mask(mesh):
    nb = mesh.neighbors
    mask = np.zeros(mesh.num_points, dtype=bool)
    for k, f in enumerate(FACES):
        on_boundary = nb[:, k] < 0
        for v in f:
            mask[mesh.tets[on_boundary, v]] = True
    return mask


def test05_green_gauss_on_a_curved_field():
    """Kuhn split of a regular grid: every interior vertex's star is point-symmetric, so the
    quadratic terms cancel and the estimate is exact there; boundary vertices see one side
    only and are first-order accurate (error shrinking like h)."""
    def f(x, y, z):
        return x * x + 0.5 * y * y - 0.8 * z * z + x * y - 0.3 * y * z + 2 * x

    def exact(p):
        x, y, z = p.T
        return np.stack([2 * x + y + 2, y + x - 0.3 * z, -1.6 * z - 0.3 * y], axis=1)

    errors = []
    for n in (5, 9, 17):
        mesh = grid_mesh(n, f)
        err = np.linalg.norm(mesh.vertex_gradients() - exact(mesh.points), axis=1)
        boundary = boundary_vertex_mask(mesh)
        assert err[~boundary].max() < 1e-10
        errors.append(err[boundary].max())
    assert errors[0] > 1e-3  # the boundary really is approximate
    assert errors[1] / errors[2] == pytest.approx(2.0, rel=0.15)  # first order


def test06_flat_tets_have_zero_gradient_and_no_weight():
    from meshes import flat_quad_mesh

    g = np.array([1.0, 2.0, 3.0])
    mesh = flat_quad_mesh()
    tg = mesh.tet_gradients()
    assert np.all(tg[0] == 0)  # the flat tet
    assert np.allclose(tg[1:], g)
    assert np.allclose(mesh.vertex_gradients(), g)


def test07_reordering_does_not_change_images():
    """Morton reordering of the render arrays is an internal layout choice."""
    rng = np.random.default_rng(6)
    base = delaunay_mesh(rng, 300)
    shuffled = tetvol.TetMesh(base.points, base.tets, base.point_data, reorder=False)
    cam = tetvol.Camera.perspective([0.3, -3, 0.5], [0, 0, 0], [0, 0, 1], 40)
    tf = tetvol.TransferFunction([(-1, 1, 0, 0, 1.0), (1, 0, 0, 1, 2.0)])
    a = tetvol.render(base, cam, 24, 24, tf=tf, isosurfaces=[tetvol.Isosurface(0.2)])
    b = tetvol.render(shuffled, cam, 24, 24, tf=tf, isosurfaces=[tetvol.Isosurface(0.2)])
    assert np.allclose(a.rgba, b.rgba, rtol=0, atol=1e-6)


def test08_bytes_per_tet_is_compact():
    mesh = grid_mesh(17, lambda x, y, z: x + y)
    # 20 B/tet of topology plus per-vertex data, boundary faces and BVH.
    assert 20 < mesh.bytes_per_tet < 32
    before = mesh.bytes_per_tet
    camera = tetvol.Camera.perspective([2, 2, 2], [0.5, 0.5, 0.5], [0, 0, 1], 40)
    tf = tetvol.TransferFunction([(0, 1, 1, 1, 1), (2, 1, 1, 1, 1)])
    tetvol.render(mesh, camera, 8, 8, tf=tf)
    assert mesh.bytes_per_tet == before  # a volume alone reads no gradients, so none are built
    tetvol.render(mesh, camera, 8, 8, tf=tf, isosurfaces=[tetvol.Isosurface(1.0)])
    assert mesh.bytes_per_tet == pytest.approx(before + 12 * mesh.num_points / mesh.num_tets)


def test09_locate_finds_the_containing_tet():
    mesh = delaunay_mesh(np.random.default_rng(7), 100, corners=True)
    rng = np.random.default_rng(8)
    for point in rng.uniform(-0.9, 0.9, (20, 3)):
        t = mesh.locate(point)
        p = mesh.points[mesh.tets[t]]
        lam = np.linalg.solve(np.vstack([p.T, np.ones(4)]), np.append(point, 1.0))
        assert lam.min() > -1e-9
    assert mesh.locate([5.0, 0, 0]) == -1
