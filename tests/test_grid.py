# SPDX-License-Identifier: GPL-3.0-or-later
"""Regular grids to tetrahedra: counts, conformity, placement, and dropping cells that cannot be seen."""
import numpy as np
import pytest

import tetvol
from tetvol import errors
from meshes import grid_matrix


def volumes(mesh):
    p = mesh.points[mesh.tets]
    return np.linalg.det(p[:, 1:] - p[:, :1]) / 6


@pytest.mark.parametrize("split", [5, 6])
def test01_counts_conformity_and_volume(split):
    n = (4, 5, 6)
    values = np.random.default_rng(0).uniform(size=n)
    m = np.diag([0.5, 0.25, 2.0, 1.0])
    mesh = tetvol.from_grid(values, m, split=split)
    cells = 3 * 4 * 5
    assert mesh.num_tets == split * cells
    assert mesh.num_points == 4 * 5 * 6
    # Conforming: the only boundary faces are the box's, two triangles per cell face.
    box_faces = 2 * (3 * 4 + 4 * 5 + 3 * 5)
    assert mesh.report.boundary_faces == 2 * box_faces
    assert mesh.report.hanging_faces == 0 and mesh.report.inverted_tets == 0
    assert np.all(volumes(mesh) > 0)
    assert volumes(mesh).sum() == pytest.approx(1.5 * 1.0 * 10.0)


def test02_index_to_world_places_nodes():
    values = np.arange(2 * 3 * 4, dtype=float).reshape(2, 3, 4)
    m = np.array([[0, 2.0, 0, 10], [1.0, 0, 0, -5], [0, 0, 0.5, 1], [0, 0, 0, 1]])  # swaps axes, mirrors parity
    mesh = tetvol.from_grid(values, m)
    i, j, k = np.unravel_index(np.arange(values.size), values.shape)
    expected = (m[:3, :3] @ np.stack([i, j, k]) + m[:3, 3:]).T
    # Vertices come in the conversion's locality order; each node's value (its linear index here)
    # says which node it is.
    node = mesh.point_data["value"].astype(int)
    assert np.array_equal(np.sort(node), np.arange(values.size))
    assert np.allclose(mesh.points, expected[node])
    assert mesh.report.inverted_tets == 0 and np.all(volumes(mesh) > 0)


def test03_mask_keeps_cells_and_compacts_vertices():
    values = np.zeros((5, 5, 5))
    active = np.zeros((4, 4, 4), dtype=bool)
    active[0, 0, 0] = active[3, 3, 3] = True
    mesh = tetvol.from_grid(values, np.eye(4), active=active)
    assert mesh.num_tets == 12 and mesh.num_points == 16
    assert mesh.report.components == 2
    assert "kept 2 of 64 cells" in mesh.report.notes[0]


def test04_transfer_function_culling_drops_invisible_cells_only():
    i = np.arange(11, dtype=float)
    values = np.broadcast_to(i[:, None, None], (11, 11, 11)).copy()  # cell i spans [i, i + 1]
    tf = tetvol.TransferFunction([(0, 1, 1, 1, 0.0), (3, 1, 1, 1, 0.0), (5, 1, 1, 1, 2.0), (6, 1, 1, 1, 0.0)])
    mesh = tetvol.from_grid(values, np.eye(4), active=(tf, []))
    # Extinction > 0 on (3, 6): cells 3, 4 and 5 along x.
    assert mesh.points[:, 0].min() == 3 and mesh.points[:, 0].max() == 6
    assert mesh.num_tets == 3 * 100 * 6
    # An isovalue keeps the cells whose closed range contains it: 8 is a node value.
    with_iso = tetvol.from_grid(values, np.eye(4), active=(tf, [8.0]))
    assert with_iso.num_tets == (3 + 2) * 100 * 6
    assert tf.support() == [(3.0, 6.0)]


def test05_culling_does_not_change_the_image():
    axis = np.linspace(-1, 1, 13)
    x, y, z = np.meshgrid(axis, axis, axis, indexing="ij")
    values = np.exp(-3 * (x * x + y * y + z * z))
    m = grid_matrix(13, -1, 1)
    tf = tetvol.TransferFunction([(0.0, 0, 0, 0, 0.0), (0.4, 0, 0, 0, 0.0), (0.7, 1, 0.5, 0.2, 3.0), (1.0, 1, 1, 1, 6.0)])
    iso = [tetvol.Isosurface(0.2, (0.3, 0.6, 1.0), 0.4)]
    full = tetvol.from_grid(values, m)
    culled = tetvol.from_grid(values, m, active=(tf, iso))
    assert culled.num_tets < full.num_tets / 2
    cam = tetvol.Camera.perspective([1.5, -3.0, 1.0], [0, 0, 0], [0, 0, 1], 35)
    a = tetvol.render(full, cam, 40, 32, tf=tf, isosurfaces=iso, early_termination=None)
    b = tetvol.render(culled, cam, 40, 32, tf=tf, isosurfaces=iso, early_termination=None)
    assert np.abs(a.rgba - b.rgba).max() < 1e-5
    assert b.stats["reentries"] > 0


def test06_progress_and_cancel():
    values = np.zeros((120, 120, 80))  # over a million cells: enough for several progress calls
    active = np.zeros((119, 119, 79), dtype=bool)
    active[0, 0, 0] = True
    seen = []
    tetvol.from_grid(values, np.eye(4), active=active, progress=seen.append)
    assert seen and all(0 <= f <= 1 for f in seen)
    assert seen == sorted(seen) and seen[-1] == 1.0   # to the end, the render geometry included
    assert sum(f > 0.6 for f in seen) >= 4
    with pytest.raises(errors.CancelledError):
        tetvol.from_grid(values, np.eye(4), cancel=lambda: True)


@pytest.mark.parametrize("after", [0.1, 0.5, 0.7, 0.9])
def test06b_cancel_at_every_stage(after):
    """Cancelling late, while the render geometry is built, stops the conversion too."""
    values = np.random.default_rng(1).random((40, 40, 40))
    seen = []

    def progress(fraction):
        seen.append(fraction)

    with pytest.raises(errors.CancelledError):
        tetvol.from_grid(values, np.eye(4), progress=progress, cancel=lambda: bool(seen) and seen[-1] >= after)
    assert seen[-1] >= after and seen[-1] < 1.0


def test07_bad_grids():
    with pytest.raises(errors.InvalidArgumentError, match="3-D array"):
        tetvol.from_grid(np.zeros((4, 4)), np.eye(4))
    with pytest.raises(errors.InvalidArgumentError, match="split must be 5 or 6"):
        tetvol.from_grid(np.zeros((3, 3, 3)), np.eye(4), split=4)
    with pytest.raises(errors.InvalidArgumentError, match="singular"):
        tetvol.from_grid(np.zeros((3, 3, 3)), np.zeros((4, 4)))
    with pytest.raises(errors.InvalidArgumentError, match=r"active: expected a cell mask of shape \(2, 2, 2\)"):
        tetvol.from_grid(np.zeros((3, 3, 3)), np.eye(4), active=np.ones((3, 3, 3)))
    bad = np.zeros((3, 3, 3))
    bad[1, 2, 0] = np.nan
    with pytest.raises(errors.NonFiniteError, match=r"values\[1, 2, 0\] = nan"):
        tetvol.from_grid(bad, np.eye(4))
    with pytest.raises(errors.InvalidArgumentError, match="at least 2 nodes"):
        tetvol.from_grid(np.zeros((1, 3, 3)), np.eye(4))


@pytest.mark.parametrize("split", [5, 6])
@pytest.mark.parametrize("seed", range(5))
def test09_structure_agrees_with_the_general_build(split, seed):
    """The mesh built from the grid's structure (tets, neighbours, boundary, report) is what general
    validation and adjacency make of the same tets, for random sizes, masks (several components,
    holes) and index-to-world maps of either handedness."""
    rng = np.random.default_rng(seed)
    shape = tuple(int(n) for n in rng.integers(3, 9, 3))
    values = rng.uniform(size=shape)
    m = np.eye(4)
    m[:3, :3] = np.diag(rng.uniform(0.3, 2.0, 3)) * rng.choice([-1, 1], 3)
    m[:3, :3] = m[:3, :3][rng.permutation(3)]
    m[:3, 3] = rng.uniform(-2, 2, 3)
    active = rng.uniform(size=tuple(n - 1 for n in shape)) < 0.6
    mesh = tetvol.from_grid(values, m, split=split, active=active)
    general = tetvol.TetMesh(mesh.points, mesh.tets, mesh.point_data)
    assert np.array_equal(mesh.neighbors, general.neighbors)
    assert np.array_equal(np.sort(mesh._native.boundary_faces), np.sort(general._native.boundary_faces))
    a, b = mesh.report, general.report
    for name in ("num_points", "num_tets", "used_points", "boundary_faces", "interior_faces", "components",
                 "inverted_tets", "zero_volume_tets", "sliver_tets", "hanging_faces", "inconsistent_neighbors"):
        assert getattr(a, name) == getattr(b, name), name
    assert a.min_quality == pytest.approx(b.min_quality, rel=1e-12)
    assert np.allclose(a.bounds_min, b.bounds_min) and np.allclose(a.bounds_max, b.bounds_max)
    assert np.all(volumes(mesh) > 0)


@pytest.mark.parametrize("split", [5, 6])
def test10_numbering_and_components_on_a_large_grid(split):
    """On a grid large enough for every pass to split across threads and the first-use rounds to poll
    between rounds (over 2^20 nodes and cells), vertices are numbered by first use along the kept cells
    in rank order, each cell's corners in corner order, as a serial pass numbers them; the components
    are the mask's face-connected ones (scipy's labelling)."""
    from scipy import ndimage
    rng = np.random.default_rng(7)
    shape = (121, 101, 90)
    active = rng.uniform(size=tuple(n - 1 for n in shape)) < 0.35  # above percolation: one large part, many small
    mesh = tetvol.from_grid(np.zeros(shape), np.eye(4), split=split, active=active)
    assert mesh.report.components == ndimage.label(active)[1]
    # The vertices of each kept cell (its tets are consecutive, cells in rank order) by corner index
    # 4 di + 2 dj + dk, the identity map giving the nodes' indices.
    ids = mesh.tets.reshape(-1, 4 * split)
    nodes = np.rint(mesh.points[ids]).astype(np.int64)
    offset = nodes - nodes.min(axis=1, keepdims=True)
    corner = 4 * offset[..., 0] + 2 * offset[..., 1] + offset[..., 2]
    by_corner = np.full((len(ids), 8), -1)
    by_corner[np.arange(len(ids))[:, None], corner] = ids
    assert np.all(by_corner >= 0)
    vertices, first = np.unique(by_corner.ravel(), return_index=True)
    assert np.array_equal(vertices[np.argsort(first)], np.arange(mesh.num_points))


def test_grid_gradients_wait_for_their_first_reader():
    """A full split's Green–Gauss gradients are computed on first use, from the grid the mesh keeps
    for them (freed then: the mesh's memory trades 12 bytes per grid node for 24 per vertex), a
    frame with isosurfaces gets them, and they are the same whether a frame or vertex_gradients()
    asks first, on both splits and a mirrored map."""
    rng = np.random.default_rng(4242)
    for split in (5, 6):
        values = rng.random((9, 8, 10))
        m = np.diag([0.5, -0.4, 0.3, 1.0])
        first = tetvol.from_grid(values, m, split=split)
        second = tetvol.from_grid(values, m, split=split)
        camera = tetvol.Camera.perspective(eye=[6, -5, 4], target=[2, -1.5, 1.3], up=[0, 0, 1], fov_y_deg=40)
        iso = [tetvol.Isosurface(0.5, color=(1, 1, 1), opacity=1.0)]
        image = tetvol.render(first, camera, 24, 24, isosurfaces=iso).rgba
        assert image[..., 3].max() > 0.5
        before = second.memory_bytes
        grads = second.vertex_gradients()                          # asked directly first
        assert second.memory_bytes - before == 24 * second.num_points - 12 * values.size
        assert np.array_equal(grads, first.vertex_gradients())     # asked by the frame first
        assert np.array_equal(tetvol.render(second, camera, 24, 24, isosurfaces=iso).rgba, image)


@pytest.mark.parametrize("tolerance", [None, 0.0, 0.05])
def test11_memory_budget_stops_before_building(tolerance):
    """A conversion whose mesh would take more than max_memory stops with a MemoryBudgetError naming the
    grid, the tets, the kept cells and the budget, before it builds anything; under the budget (or
    with none) the same grid converts. The estimate counts the cells culling keeps, not the grid's."""
    rng = np.random.default_rng(5)
    tf = tetvol.TransferFunction([[0.0, 1, 1, 1, 0.0], [0.2, 1, 1, 1, 0.0], [1.0, 1, 1, 1, 3.0]])
    for case in range(4):
        shape = tuple(int(n) for n in rng.integers(6, 21, 3))
        values = rng.random(shape)
        values[:, :, : shape[2] // 2] *= rng.uniform(0.0, 0.2)  # part of the grid invisible under tf
        kept = tetvol.from_grid(values, np.eye(4), active=(tf, []), max_memory=0)
        cells = int(kept.report.notes[0].split("kept ")[1].split(" of")[0].replace(",", ""))
        estimate = tetvol.grid.estimated_bytes(values.size, 6 * cells)
        assert estimate < tetvol.grid.estimated_bytes(values.size, 6 * np.prod(np.array(shape) - 1))  # culling counts
        with pytest.raises(errors.MemoryBudgetError) as caught:
            tetvol.from_grid(values, np.eye(4), active=(tf, []), tolerance=tolerance, max_memory=estimate - 1)
        text = str(caught.value)
        assert f"grid {shape[0]}x{shape[1]}x{shape[2]}" in text and f"{6 * cells} tets from" in text, text
        assert "memory budget" in text
        assert isinstance(caught.value, MemoryError) and isinstance(caught.value, errors.TetvolError)
        mesh = tetvol.from_grid(values, np.eye(4), active=(tf, []), tolerance=tolerance, max_memory=estimate)
        assert mesh.num_tets > 0, case
    with pytest.raises(errors.InvalidArgumentError, match="max_memory"):
        tetvol.from_grid(values, np.eye(4), max_memory=-1)


def test12_default_budget_is_the_memory_available(monkeypatch):
    """By default the budget is the memory available now (known on this machine): with less available
    than a grid's mesh needs, the default conversion is refused; max_memory=0 lifts the budget."""
    available = tetvol.grid.available_memory()
    assert available is not None and available > 2**20
    values = np.random.default_rng(2).random((12, 12, 12))
    need = tetvol.grid.estimated_bytes(values.size, 6 * 11 ** 3)
    monkeypatch.setattr(tetvol.grid, "available_memory", lambda: need - 1)
    with pytest.raises(errors.MemoryBudgetError, match="grid 12x12x12"):
        tetvol.from_grid(values, np.eye(4))
    assert tetvol.from_grid(values, np.eye(4), max_memory=0).num_tets == 6 * 11 ** 3
    monkeypatch.setattr(tetvol.grid, "available_memory", lambda: need)
    assert tetvol.from_grid(values, np.eye(4)).num_tets == 6 * 11 ** 3
