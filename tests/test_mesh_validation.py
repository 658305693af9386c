# SPDX-License-Identifier: GPL-3.0-or-later
"""Validation at the boundary: each problem raises its own error naming the array, index and value,
or is handled and counted in the report."""
import numpy as np
import pytest

import tetvol
from tetvol import errors
from meshes import grid_mesh

# Two tets sharing the face (1, 2, 3).
POINTS = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]], dtype=float)
TETS = np.array([[0, 1, 2, 3], [1, 2, 3, 4]])
VALUES = np.arange(5, dtype=float)


def test01_valid_mesh_report():
    mesh = tetvol.TetMesh(POINTS, TETS, {"f": VALUES})
    r = mesh.report
    assert (r.num_points, r.num_tets, r.used_points) == (5, 2, 5)
    assert (r.interior_faces, r.boundary_faces, r.components) == (1, 6, 1)
    assert r.duplicate_points == r.zero_volume_tets == r.hanging_faces == 0
    assert mesh.neighbors[0].tolist().count(-1) == 3
    assert mesh.point_data["f"].tolist() == VALUES.tolist()
    assert not mesh.points.flags.writeable


@pytest.mark.parametrize("value", [np.nan, np.inf, -np.inf])
def test02_non_finite_point(value):
    points = POINTS.copy()
    points[3, 1] = value
    with pytest.raises(errors.NonFiniteError, match=r"points\[3\] = \(0, (nan|inf|-inf), 1\) is not finite"):
        tetvol.TetMesh(points, TETS, {"f": VALUES})


def test03_non_finite_scalar():
    values = VALUES.copy()
    values[2] = np.nan
    with pytest.raises(errors.NonFiniteError, match=r"point_data\['density'\]\[2\] = nan is not finite"):
        tetvol.TetMesh(POINTS, TETS, {"density": values})


@pytest.mark.parametrize("bad", [5, -1, 99])
def test04_index_out_of_range(bad):
    tets = TETS.copy()
    tets[1, 2] = bad
    with pytest.raises(errors.IndexOutOfRangeError, match=rf"tets\[1\] = .*index {bad} is out of range for 5 points"):
        tetvol.TetMesh(POINTS, tets, {"f": VALUES})


def test05_repeated_vertex():
    tets = np.array([[0, 1, 2, 3], [1, 2, 1, 4]])
    with pytest.raises(errors.RepeatedVertexError, match=r"tets\[1\] = \(1, 2, 1, 4\) uses vertex 1 twice"):
        tetvol.TetMesh(POINTS, tets, {"f": VALUES})


def test06_face_shared_by_three_tets():
    points = np.vstack([POINTS, [[-1, -1, -1]]])
    tets = np.array([[0, 1, 2, 3], [1, 2, 3, 4], [1, 2, 3, 5]])
    with pytest.raises(errors.NonManifoldError, match=r"face \(1, 2, 3\) is shared by 3 tets \(0, 1, 2\)"):
        tetvol.TetMesh(points, tets, {"f": np.zeros(6)})


def test07_shape_and_dtype_errors():
    with pytest.raises(errors.InvalidArgumentError, match=r"points: expected an array of shape \(n, 3\)"):
        tetvol.TetMesh(POINTS[:, :2], TETS)
    with pytest.raises(errors.InvalidArgumentError, match=r"tets: expected an array of shape \(m, 4\)"):
        tetvol.TetMesh(POINTS, TETS[:, :3])
    with pytest.raises(errors.InvalidArgumentError, match="tets: expected integer vertex indices"):
        tetvol.TetMesh(POINTS, TETS.astype(float))
    with pytest.raises(errors.InvalidArgumentError, match=r"point_data\['f'\]: expected 5 values"):
        tetvol.TetMesh(POINTS, TETS, {"f": np.zeros(4)})
    with pytest.raises(errors.InvalidArgumentError, match="field names must be non-empty strings"):
        tetvol.TetMesh(POINTS, TETS, {3: VALUES})
    # Every input error is also a ValueError.
    with pytest.raises(ValueError):
        tetvol.TetMesh(POINTS, TETS, {"f": np.zeros(4)})


def test08_duplicate_points_are_merged():
    # Point 5 duplicates point 1 (same position and value); the second tet uses it.
    points = np.vstack([POINTS, POINTS[1]])
    values = np.append(VALUES, VALUES[1])
    tets = np.array([[0, 1, 2, 3], [5, 2, 3, 4]])
    mesh = tetvol.TetMesh(points, tets, {"f": values})
    assert mesh.report.duplicate_points == 1
    assert mesh.report.conflicting_duplicates == 0
    assert mesh.report.interior_faces == 1 and mesh.report.components == 1
    assert mesh.tets[1].tolist().count(1) == 1 and 5 not in mesh.tets


def test09_conflicting_duplicates_stay_apart():
    points = np.vstack([POINTS, POINTS[1]])
    values = np.append(VALUES, 42.0)
    tets = np.array([[0, 1, 2, 3], [5, 2, 3, 4]])
    mesh = tetvol.TetMesh(points, tets, {"f": values})
    assert mesh.report.duplicate_points == 0
    assert mesh.report.conflicting_duplicates == 1
    # The shared face is no longer shared: two components that touch.
    assert mesh.report.interior_faces == 0 and mesh.report.components == 2
    assert mesh.report.hanging_faces == 2


def test10_inverted_tets_are_reoriented():
    tets = np.array([[0, 2, 1, 3], [1, 2, 3, 4]])  # the first is negatively oriented
    mesh = tetvol.TetMesh(POINTS, tets, {"f": VALUES})
    assert mesh.report.inverted_tets == 1
    p = mesh.points[mesh.tets]
    det = np.linalg.det(p[:, 1:] - p[:, :1])
    assert np.all(det > 0)


def test11_flat_tets_inside_are_kept_and_in_the_boundary_dropped():
    from meshes import flat_quad_mesh

    mesh = flat_quad_mesh()
    assert mesh.report.zero_volume_tets == 1 and mesh.report.removed_flat_tets == 0
    assert mesh.num_tets == 5 and mesh.report.boundary_faces == 8
    assert mesh.report.min_quality == pytest.approx(0.0, abs=1e-12)
    # Point 4 inside the triangle (0, 1, 2): the flat tet (0, 1, 2, 4) lies in the
    # boundary of the tet below it, and no orientation makes both its sides face out.
    points = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [0.25, 0.25, 0.0]])
    capped = tetvol.TetMesh(points, np.array([[0, 1, 2, 4], [0, 1, 2, 3]]), {"f": np.arange(5.0)})
    assert capped.report.zero_volume_tets == 1 and capped.report.removed_flat_tets == 1
    assert capped.num_tets == 1 and capped.report.boundary_faces == 4


def test12_disconnected_components_and_unused_points():
    points = np.vstack([POINTS, POINTS + 5.0])
    tets = np.vstack([TETS, TETS + 5])
    mesh = tetvol.TetMesh(points, tets, {"f": np.arange(10.0)})
    assert mesh.report.components == 2
    extra = tetvol.TetMesh(np.vstack([POINTS, [[9, 9, 9]]]), TETS, {"f": np.arange(6.0)})
    assert extra.report.used_points == 5


def test13_hanging_faces_of_a_non_conforming_interface():
    # A 2x2x2 cell block beside a 1-cell block of the same size: the coarse block's
    # face against the fine block is not matched by the fine block's faces.
    fine = grid_mesh(3, lambda x, y, z: x, lo=0.0, hi=1.0)
    coarse = grid_mesh(2, lambda x, y, z: x, lo=0.0, hi=1.0, offset=(1.0, 0.0, 0.0))
    points = np.vstack([fine.points, coarse.points])
    tets = np.vstack([fine.tets, coarse.tets + len(fine.points)])
    values = np.concatenate([fine.point_data["value"], coarse.point_data["value"]])
    mesh = tetvol.TetMesh(points, tets, {"value": values})
    # The four shared corners merge, yet no face matches: the fine side's 8
    # triangles and the coarse side's 2 lie against each other.
    assert mesh.report.duplicate_points == 4
    assert mesh.report.hanging_faces == 10
    assert mesh.report.components == 2


def test14_non_manifold_error_is_value_error_and_mesh_error():
    points = np.vstack([POINTS, [[-1, -1, -1]]])
    tets = np.array([[0, 1, 2, 3], [1, 2, 3, 4], [1, 2, 3, 5]])
    with pytest.raises(errors.MeshError):
        tetvol.TetMesh(points, tets, {"f": np.zeros(6)})
    with pytest.raises(ValueError):
        tetvol.TetMesh(points, tets, {"f": np.zeros(6)})


def test15_tets_collapsed_by_merging_are_dropped():
    # Points 0 and 5 coincide with equal values: the tet (0, 5, 2, 3) loses an edge.
    points = np.vstack([POINTS, POINTS[0]])
    tets = np.array([[0, 1, 2, 3], [1, 2, 3, 4], [5, 0, 2, 4]])
    mesh = tetvol.TetMesh(points, tets, {"f": np.append(VALUES, VALUES[0])})
    assert mesh.report.duplicate_points == 1
    assert mesh.report.collapsed_tets == 1
    assert mesh.num_tets == 2
