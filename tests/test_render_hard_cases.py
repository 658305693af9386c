# SPDX-License-Identifier: GPL-3.0-or-later
"""Numerically hard cases: rays through vertices and along edges, a camera inside the mesh,
non-convex meshes, far-off coordinates, slivers, isovalues equal to vertex values, flat
gradients, non-conforming interfaces and jumps in the field."""
import numpy as np
import pytest

import tetvol
from meshes import delaunay_mesh, flat_quad_mesh, grid_mesh, render_both, torus_mesh

TOL = 1e-4
TF = tetvol.TransferFunction([(-1.0, 0.2, 0.4, 1.0, 0.6), (0.0, 0.9, 0.9, 0.2, 2.0), (1.0, 1.0, 0.3, 0.1, 0.8),
                              (2.0, 1.0, 1.0, 1.0, 3.0)])
ISOS = [tetvol.Isosurface(0.35, (0.2, 0.6, 1.0), 0.5), tetvol.Isosurface(1.2, (1.0, 0.8, 0.4), 0.8)]


def smooth(x, y, z):
    return np.sin(3 * x) + np.cos(2 * y) * z + 0.3 * x * y


def check(result, rgba, tol=TOL):
    err = np.abs(result.rgba - rgba)
    where = np.unravel_index(err.argmax(), err.shape)
    assert err.max() < tol, f"max error {err.max():.3g} at {where}: {result.rgba[where[:2]]} vs {rgba[where[:2]]}"
    assert result.stats["step_cap_hits"] == 0
    assert result.stats["degenerate_steps"] == 0
    assert np.all(np.isfinite(result.rgba))


@pytest.mark.parametrize("split", [5, 6])
@pytest.mark.parametrize("axis", [0, 1, 2])
@pytest.mark.parametrize("mode", ["preint", "exact"])
def test01_axis_aligned_rays_through_vertices_and_edges(split, axis, mode):
    """Pixel centres land exactly on the grid's node lines: every ray runs along edges
    and through vertices, and those on the outer faces run inside boundary faces."""
    n = 9
    mesh = grid_mesh(n, smooth, split=split)
    eye = np.array([0.5, 0.5, 0.5])
    eye[axis] = -1.0
    up = [0, 0, 1] if axis != 2 else [0, 1, 0]
    pixels = n  # pixel spacing 1/8 = the grid spacing, centres on node lines
    camera = tetvol.Camera.orthographic(eye, [0.5, 0.5, 0.5], up, 1.0 + 1.0 / (n - 1))
    result, rgba, _ = render_both(mesh, camera, pixels, pixels, tf=TF, isosurfaces=ISOS, mode=mode)
    check(result, rgba)
    assert (rgba[..., 3] > 0).sum() >= (n - 1) ** 2  # rays really cross the mesh


@pytest.mark.parametrize("split", [5, 6])
def test02_diagonal_rays_through_vertices(split):
    """A perspective eye on a grid diagonal: rays through the eye and grid nodes meet many vertices."""
    mesh = grid_mesh(7, smooth, split=split)
    camera = tetvol.Camera.perspective([-1.0, -1.0, -1.0], [0.5, 0.5, 0.5], [0, 0, 1], 40)
    result, rgba, _ = render_both(mesh, camera, 31, 31, tf=TF, isosurfaces=ISOS)
    check(result, rgba)


@pytest.mark.parametrize("eye, target", [([0.4, 0.45, 0.3], [0.5, 0.5, 0.9]), ([0.5, 0.5, 0.5], [1.0, 0.2, 0.7])])
def test03_camera_inside_the_mesh(eye, target):
    mesh = grid_mesh(9, smooth)
    camera = tetvol.Camera.perspective(eye, target, [0, 0, 1], 80)
    result, rgba, _ = render_both(mesh, camera, 32, 32, tf=TF, isosurfaces=ISOS)
    assert result.stats["eye_inside"]
    check(result, rgba)
    ortho = tetvol.Camera.orthographic(eye, target, [0, 0, 1], 0.8)
    result, rgba, _ = render_both(mesh, ortho, 24, 24, tf=TF, isosurfaces=ISOS)
    check(result, rgba)


def test04_torus_rays_leave_and_reenter():
    mesh = torus_mesh()
    assert mesh.report.hanging_faces == 0 and mesh.report.components == 1
    tf = tetvol.TransferFunction([(-0.6, 0.2, 0.5, 1.0, 1.5), (0.6, 1.0, 0.5, 0.2, 1.5)])
    camera = tetvol.Camera.perspective([0.3, -3.0, 1.2], [0, 0, 0], [0, 0, 1], 45)
    result, rgba, _ = render_both(mesh, camera, 40, 30, tf=tf, isosurfaces=[tetvol.Isosurface(0.1, (1, 1, 1), 0.5)])
    check(result, rgba)
    assert result.stats["reentries"] >= 10


@pytest.mark.parametrize("shape", ["tunnel", "cavity"])
def test05_cube_with_a_tunnel_and_a_closed_cavity(shape):
    active = np.ones((8, 8, 8), dtype=bool)
    if shape == "tunnel":
        active[3:5, 3:5, :] = False
    else:
        active[2:6, 2:6, 2:6] = False
    mesh = grid_mesh(9, smooth, active=active, own_gradients=True)
    expected_components = 1
    assert mesh.report.components == expected_components
    # Along the tunnel (rays pass through the hole), across it (rays leave and re-enter).
    cameras = [tetvol.Camera.perspective([0.5, 0.45, -2.0], [0.5, 0.5, 0.5], [0, 1, 0], 40),
               tetvol.Camera.perspective([-2.0, 0.45, 0.55], [0.5, 0.5, 0.5], [0, 0, 1], 40)]
    if shape == "cavity":  # an eye inside the cavity sees only the cavity's walls
        cameras.append(tetvol.Camera.perspective([0.5, 0.45, 0.5], [0.5, 0.5, 1.5], [0, 1, 0], 90))
    reentries = []
    for camera in cameras:
        result, rgba, _ = render_both(mesh, camera, 32, 32, tf=TF, isosurfaces=ISOS)
        check(result, rgba)
        reentries.append(result.stats["reentries"])
    assert reentries[1] > 0


def test06_far_from_the_origin_with_tiny_cells():
    """Offset 1e5, cells of 1e-3: float32 world coordinates would keep two digits of a cell."""
    offset = (1e5, -2e5, 1e5)
    scale = 8e-3
    f = lambda x, y, z: smooth((x - offset[0]) / scale, (y - offset[1]) / scale, (z - offset[2]) / scale)
    mesh = grid_mesh(9, f, lo=0.0, hi=scale, offset=offset)
    centre = np.array(offset) + scale / 2
    camera = tetvol.Camera.perspective(centre + np.array([0.6, -1.1, 0.8]) * 2 * scale, centre, [0, 0, 1], 40)
    tf = tetvol.TransferFunction([(p[0], p[1], p[2], p[3], p[4] / scale) for p in TF.points])
    result, rgba, _ = render_both(mesh, camera, 32, 32, tf=tf, isosurfaces=ISOS)
    check(result, rgba)
    assert rgba[..., 3].max() > 0.5


def test07_slivers():
    """Delaunay tets of a slightly jittered lattice: many nearly flat tets."""
    rng = np.random.default_rng(11)
    axis = np.linspace(-1, 1, 7)
    points = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), axis=-1).reshape(-1, 3)
    points = points + rng.normal(scale=1e-4, size=points.shape)
    from scipy.spatial import Delaunay

    tets = Delaunay(points).simplices
    mesh = tetvol.TetMesh(points, tets, {"value": smooth(*points.T)})
    assert mesh.report.sliver_tets > 50
    camera = tetvol.Camera.perspective([0.7, -3.2, 1.1], [0, 0, 0], [0, 0, 1], 40)
    result, rgba, _ = render_both(mesh, camera, 36, 36, tf=TF, isosurfaces=ISOS)
    check(result, rgba, tol=5e-4)


@pytest.mark.parametrize("split", [5, 6])
def test08_isovalue_equal_to_vertex_values_gives_one_hit_per_crossing(split):
    """f = 4 z on a 9^3 grid over [0, 1]: every z-layer of nodes has an integer value. Rays along
    z through nodes and along edges cross the isovalue 2 exactly at vertices; each must count
    one hit (alpha 0.5 with an opacity of 0.5), neither two (0.75) nor none (0)."""
    mesh = grid_mesh(9, lambda x, y, z: 4 * z, split=split)
    camera = tetvol.Camera.orthographic([0.5, 0.5, -1.0], [0.5, 0.5, 0.5], [0, 1, 0], 1.0 + 1.0 / 8)
    iso = [tetvol.Isosurface(2.0, (1, 1, 1), 0.5)]
    result = tetvol.render(mesh, camera, 9, 9, isosurfaces=iso, early_termination=None)
    alpha = result.rgba[..., 3]
    # Rays on the mesh's outer faces are outside by the perturbation rule (row 0, column 0).
    assert np.all(alpha[1:, 1:] == pytest.approx(0.5, abs=1e-6))
    assert np.all((alpha == 0) | (np.abs(alpha - 0.5) < 1e-6))
    # Every isovalue that is a node value, at once: one hit each (alpha 1 - 0.5^k).
    isos = [tetvol.Isosurface(float(c), (1, 1, 1), 0.5) for c in (1, 2, 3)]
    result = tetvol.render(mesh, camera, 9, 9, isosurfaces=isos, early_termination=None)
    assert np.all(result.rgba[1:, 1:, 3] == pytest.approx(1 - 0.5 ** 3, abs=1e-6))
    # An oblique camera: against the reference, isovalues on vertex values.
    field = lambda x, y, z: np.round(8 * x) + np.round(8 * y) + np.round(8 * z)
    mesh = grid_mesh(9, field, split=split)
    camera = tetvol.Camera.perspective([1.8, -1.1, 2.2], [0.5, 0.5, 0.5], [0, 0, 1], 40)
    isos = [tetvol.Isosurface(float(c), (0.4 + 0.05 * c, 0.8, 0.6), 0.4) for c in (5, 9, 12)]
    result, rgba, _ = render_both(mesh, camera, 40, 40, isosurfaces=isos)
    check(result, rgba, tol=1e-4)


def test09_zero_gradients_get_a_fallback_normal():
    """A bowl whose minimum sits on a node: the Green–Gauss gradient vanishes there."""
    mesh = grid_mesh(9, lambda x, y, z: (x - 0.5) ** 2 + (y - 0.5) ** 2 + (z - 0.5) ** 2)
    grads = mesh.vertex_gradients()
    centre = np.argmin(np.linalg.norm(mesh.points - 0.5, axis=1))
    assert np.linalg.norm(grads[centre]) < 1e-12
    camera = tetvol.Camera.perspective([0.5, 0.5, -2.0], [0.5, 0.5, 0.5], [0, 1, 0], 20)
    isos = [tetvol.Isosurface(v, (1, 1, 1), 1.0) for v in (1e-7, 0.01)]
    result = tetvol.render(mesh, camera, 33, 33, isosurfaces=isos)
    assert np.all(np.isfinite(result.rgba)) and result.stats["nan_pixels"] == 0
    assert result.rgba[..., 3].max() == pytest.approx(1.0)
    # A constant field: no surface at its value (nothing crosses it), and a clean volume.
    flat = grid_mesh(5, lambda x, y, z: np.zeros_like(x))
    empty = tetvol.render(flat, camera, 16, 16, isosurfaces=[tetvol.Isosurface(0.0)])
    assert np.all(empty.rgba == 0)
    hazy = tetvol.render(flat, camera, 16, 16, tf=TF, isosurfaces=[tetvol.Isosurface(0.0)])
    assert np.all(np.isfinite(hazy.rgba)) and hazy.rgba[..., 3].max() > 0


def test10_non_conforming_interface():
    """A fine block beside a coarse one: rays cross the hanging interface by re-entering."""
    fine = grid_mesh(5, smooth, lo=0.0, hi=1.0)
    coarse = grid_mesh(3, smooth, lo=0.0, hi=1.0, offset=(1.0, 0.0, 0.0))
    points = np.vstack([fine.points, coarse.points])
    tets = np.vstack([fine.tets, coarse.tets + len(fine.points)])
    values = np.concatenate([fine.point_data["value"], coarse.point_data["value"]])
    mesh = tetvol.TetMesh(points, tets, {"value": values})
    assert mesh.report.hanging_faces > 0
    camera = tetvol.Camera.perspective([-1.5, 0.45, 0.55], [1.5, 0.5, 0.5], [0, 0, 1], 30)
    result, rgba, _ = render_both(mesh, camera, 32, 32, tf=TF, isosurfaces=ISOS)
    check(result, rgba)
    assert result.stats["reentries"] > 0


def test11_jump_in_the_field_between_touching_parts():
    """Two blocks share a face position but not their values there: the field jumps."""
    left = grid_mesh(5, lambda x, y, z: x + 0.2 * y)
    right = grid_mesh(5, lambda x, y, z: x + 0.2 * y + 0.7, offset=(1.0, 0.0, 0.0))
    points = np.vstack([left.points, right.points])
    tets = np.vstack([left.tets, right.tets + len(left.points)])
    values = np.concatenate([left.point_data["value"], right.point_data["value"]])
    mesh = tetvol.TetMesh(points, tets, {"value": values})
    assert mesh.report.conflicting_duplicates == 25 and mesh.report.components == 2
    camera = tetvol.Camera.perspective([1.0, 0.5, -2.5], [1.0, 0.5, 0.5], [0, 1, 0], 60)
    tf = tetvol.TransferFunction([(0.0, 0.2, 0.3, 1.0, 0.5), (1.0, 1.0, 0.9, 0.2, 1.5), (2.7, 1.0, 0.2, 0.1, 2.5)])
    camera = tetvol.Camera.perspective([-1.5, 0.4, 0.45], [1.0, 0.5, 0.5], [0, 0, 1], 30)
    result, rgba, _ = render_both(mesh, camera, 24, 24, tf=tf, isosurfaces=[tetvol.Isosurface(1.05, (1, 1, 1), 0.5)])
    check(result, rgba)
    assert result.stats["reentries"] > 0


def test12_flat_tets_from_a_degenerate_delaunay():
    mesh = delaunay_mesh(np.random.default_rng(12345), 40, corners=True)
    assert mesh.report.zero_volume_tets > 0
    camera = tetvol.Camera.perspective([2.5, -2.0, 1.5], [0, 0, 0], [0, 0, 1], 45)
    result, rgba, _ = render_both(mesh, camera, 32, 32, tf=TF, isosurfaces=ISOS)
    check(result, rgba)


def test12b_flat_tet_inside_the_mesh():
    mesh = flat_quad_mesh()
    for eye in ([0.4, -2.5, 0.3], [0.45, 0.6, 3.0], [0.3, 0.4, -3.0]):
        camera = tetvol.Camera.perspective(eye, [0.5, 0.5, 0.0], [0, 0, 1] if eye[2] < 2 else [0, 1, 0], 50)
        tf = tetvol.TransferFunction([(0.0, 1, 0.5, 0.2, 1.0), (6.0, 0.2, 0.5, 1.0, 2.0)])
        result, rgba, _ = render_both(mesh, camera, 24, 24, tf=tf, isosurfaces=[tetvol.Isosurface(3.0, (1, 1, 1), 0.5)])
        check(result, rgba)


def test13_mesh_with_several_components():
    a = grid_mesh(5, smooth)
    b = grid_mesh(5, smooth, offset=(1.5, 0.0, 0.0))
    mesh = tetvol.TetMesh(np.vstack([a.points, b.points]), np.vstack([a.tets, b.tets + len(a.points)]),
                          {"value": np.concatenate([a.point_data["value"], b.point_data["value"]])})
    assert mesh.report.components == 2
    camera = tetvol.Camera.perspective([-1.5, 0.5, 0.45], [2.5, 0.5, 0.5], [0, 0, 1], 30)
    result, rgba, _ = render_both(mesh, camera, 24, 24, tf=TF, isosurfaces=ISOS)
    check(result, rgba)
    assert result.stats["reentries"] > 0
