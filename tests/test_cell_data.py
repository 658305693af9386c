# SPDX-License-Identifier: GPL-3.0-or-later
"""Cell data: fields constant in each tet, rendered as such (a jump at every face), against closed
forms and the float64 reference; moved to the points by volume-weighted averages; read from files
with split cells carrying their cell's value."""
import contextlib
import os
import subprocess
import sys

import meshio
import numpy as np
import pytest

import tetvol
from tetvol import errors
from tetvol import reference
from meshes import delaunay_mesh

TOLERANCE = {"exact": 1e-5, "preint": 1e-4}


def hex_row(n):
    """n unit cubes in a row along x: points and hexahedra (VTK order)."""
    x, y, z = np.meshgrid(np.arange(n + 1.0), [0.0, 1.0], [0.0, 1.0], indexing="ij")
    points = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)
    index = lambda i, j, k: (i * 2 + j) * 2 + k
    hexes = [[index(i, 0, 0), index(i + 1, 0, 0), index(i + 1, 1, 0), index(i, 1, 0),
              index(i, 0, 1), index(i + 1, 0, 1), index(i + 1, 1, 1), index(i, 1, 1)] for i in range(n)]
    return points, np.array(hexes)


def write_quietly(mesh, path, **kwargs):
    with open(os.devnull, "w") as sink, contextlib.redirect_stderr(sink), contextlib.redirect_stdout(sink):
        mesh.write(path, **kwargs)


def closed_form_row(values, tf_points):
    """Premultiplied RGBA of a ray crossing unit cubes of constant values in order."""
    v, rgbt = tf_points[:, 0], tf_points[:, 1:]
    colour, transmittance = np.zeros(3), 1.0
    for value in values:
        r, g, b, tau = (np.interp(value, v, rgbt[:, c]) for c in range(4))
        colour += transmittance * np.array([r, g, b]) * -np.expm1(-tau)
        transmittance *= np.exp(-tau)
    return np.append(colour, 1.0 - transmittance)


@pytest.mark.parametrize("mode", ["exact", "preint"])
def test01_rows_of_constant_cells_match_the_closed_form(tmp_path, mode):
    """Hexahedra with cell data, split into tets that carry their cell's value; a ray down the row
    crosses one constant per cube, some exactly on control values, some jumping across several."""
    rng = np.random.default_rng(11)
    for trial in range(12):
        n = int(rng.integers(2, 7))
        controls = np.sort(rng.uniform(0.0, 3.0, 4))
        tf_points = np.column_stack([controls, rng.uniform(0, 1, (4, 3)), rng.uniform(0, 1.5, 4)])
        values = rng.uniform(-0.5, 3.5, n)
        values[rng.integers(0, n)] = controls[rng.integers(0, 4)]  # a value exactly at a control value
        points, hexes = hex_row(n)
        path = tmp_path / f"row{trial}.vtu"
        write_quietly(meshio.Mesh(points, [("hexahedron", hexes)], cell_data={"c": [values]}), path)
        mesh = tetvol.load(path)
        assert mesh.cell_field_names == ["c"] and mesh.field_names == []
        assert np.array_equal(mesh.cell_data["c"], np.repeat(values, 6))  # 6 tets per cube, in cell order
        camera = tetvol.Camera.orthographic([-1.0, 0.5, 0.5], [0.0, 0.5, 0.5], [0, 0, 1], 0.6)
        result = tetvol.render(mesh, camera, 9, 7, tf=tetvol.TransferFunction(tf_points), field="c", mode=mode,
                               early_termination=None)
        expected = closed_form_row(values, tf_points)
        error = np.abs(result.rgba - expected).max()
        assert error < TOLERANCE[mode], (trial, error, values)


def exploded(mesh, cell_values):
    """The mesh with every tet on its own four points, holding its cell value: the float64 reference
    renders it as piecewise constant, with nothing of the fast path's cell handling."""
    tets = np.asarray(mesh.tets)
    points = np.asarray(mesh.points)[tets].reshape(-1, 3)
    return points, np.arange(len(points)).reshape(-1, 4), np.repeat(cell_values, 4)


TF = tetvol.TransferFunction([(-1.5, 0.1, 0.2, 0.9, 0.2), (-0.2, 0.2, 0.8, 0.3, 1.5), (0.4, 0.9, 0.6, 0.1, 0.0),
                              (0.9, 1.0, 0.3, 0.2, 3.0), (1.6, 1.0, 1.0, 1.0, 0.5)])


def random_cell_mesh(seed):
    rng = np.random.default_rng(seed)
    base = delaunay_mesh(rng, 250)
    centroids = np.asarray(base.points)[np.asarray(base.tets)].mean(axis=1)
    cells = np.sin(2.5 * centroids[:, 0]) + centroids[:, 1] + 0.4 * rng.normal(size=len(centroids))
    mesh = tetvol.TetMesh(base.points, base.tets, base.point_data, cell_data={"c": cells})
    return rng, mesh, cells


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("mode", ["preint", "exact"])
def test02_random_meshes_against_the_reference(seed, mode):
    rng, mesh, cells = random_cell_mesh(seed)
    eye = rng.normal(size=3)
    camera = tetvol.Camera.perspective(3.2 * eye / np.linalg.norm(eye), [0, 0, 0], [0, 0, 1], 42)
    result = tetvol.render(mesh, camera, 34, 28, tf=TF, field="c", mode=mode, early_termination=None)
    points, tets, values = exploded(mesh, cells)
    rgba, _ = reference.render_reference(points, tets, values, camera.to_json(), 34, 28, tf=TF.points)
    error = np.abs(result.rgba - rgba).max()
    assert error < TOLERANCE[mode], error
    assert rgba[..., 3].max() > 0.5 and result.stats["nan_pixels"] == 0
    # The same mesh's point field renders otherwise: the cell field is what was drawn.
    point_render = tetvol.render(mesh, camera, 34, 28, tf=TF, field="value", mode=mode, early_termination=None)
    assert np.abs(point_render.rgba - result.rgba).max() > 0.05


@pytest.mark.parametrize("mode", ["preint", "exact"])
def test03_packets_match_the_scalar_tracer_bit_for_bit(mode):
    _, mesh, _ = random_cell_mesh(4)
    camera = tetvol.Camera.perspective([2.4, -1.9, 1.2], [0, 0, 0], [0, 0, 1], 45)
    wide = tetvol.render(mesh, camera, 37, 29, tf=TF, field="c", mode=mode, simd=True)
    if not wide.stats["simd"]:
        pytest.skip("no eight-wide step on this machine")
    scalar = tetvol.render(mesh, camera, 37, 29, tf=TF, field="c", mode=mode, simd=False)
    assert np.array_equal(wide.rgba, scalar.rgba)


def test04_the_point_average_is_volume_weighted():
    """Two tets sharing a face, of volumes 1/6 and 5/6: the shared points take (a/6 + 5b/6) / 1."""
    points = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [2, 2, 2]], dtype=float)
    tets = np.array([[0, 1, 2, 3], [1, 2, 3, 4]])
    v0 = 1 / 6
    v1 = abs(np.linalg.det(points[[2, 3, 4]] - points[1])) / 6
    a, b = 2.0, 5.0
    mesh = tetvol.TetMesh(points, tets, cell_data={"c": [a, b]})
    moved = mesh.cell_data_to_points()
    assert moved.cell_field_names == [] and moved.field_names == ["c"]
    shared = (v0 * a + v1 * b) / (v0 + v1)
    assert np.allclose(moved.point_data["c"], [a, shared, shared, shared, b], rtol=1e-14)
    assert any("moved to the points" in note and "c" in note for note in moved.report.notes)
    assert mesh.cell_field_names == ["c"]  # the original mesh keeps its cell field
    # Isosurfaces work on the average, and are refused on the cell field with a pointer to it.
    iso = [tetvol.Isosurface(3.0, (1, 1, 1), 1.0)]
    camera = tetvol.Camera.perspective([3, -2, 2], [0.5, 0.5, 0.5], [0, 0, 1], 40)
    assert tetvol.render(moved, camera, 16, 16, isosurfaces=iso).rgba[..., 3].max() > 0.5
    with pytest.raises(errors.InvalidArgumentError, match="cell data .* no isosurfaces; average it to the points"):
        tetvol.render(mesh, camera, 16, 16, isosurfaces=iso, field="c")


def test05_tetra10_file_with_cell_data(tmp_path):
    """Quadratic tets with a cell stress and a vector cell field, beside boundary triangles: split
    cells carry their values, a vector its magnitude and its components, with cell_data="points" all
    are averaged."""
    corners = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]], dtype=float)
    cells, points = [], list(corners)
    edges = {}

    def mid(i, j):
        key = (min(i, j), max(i, j))
        if key not in edges:
            edges[key] = len(points)
            points.append(0.5 * (corners[i] + corners[j]))
        return edges[key]

    for a, b, c, d in ([0, 1, 2, 3], [1, 2, 3, 4]):
        cells.append([a, b, c, d, mid(a, b), mid(b, c), mid(a, c), mid(a, d), mid(b, d), mid(c, d)])
    stress = np.array([3.0, 7.0])
    velocity = np.array([[3.0, 4.0, 0.0], [0.0, 0.0, 2.0]])
    data = meshio.Mesh(np.array(points), [("tetra10", np.array(cells)), ("triangle", np.array([[0, 1, 2]]))],
                       cell_data={"stress": [stress, np.zeros(1)], "velocity": [velocity, np.zeros((1, 3))]})
    path = tmp_path / "fea.vtu"
    write_quietly(data, path)
    mesh = tetvol.load(path)
    components = ["velocity:0", "velocity:1", "velocity:2"]
    assert mesh.cell_field_names == ["stress", "velocity"] + components
    assert np.array_equal(mesh.cell_data["stress"], np.repeat(stress, 8))
    assert np.allclose(mesh.cell_data["velocity"], np.repeat([5.0, 2.0], 8))
    assert any("cell data 'velocity' has 3 components" in note for note in mesh.report.notes)
    averaged = tetvol.load(path, cell_data="points")
    assert averaged.field_names == ["stress", "velocity"] + components and averaged.cell_field_names == []
    assert np.array_equal(mesh.cell_data["velocity:2"], np.repeat(velocity[:, 2], 8))
    values = averaged.point_data["stress"]
    assert np.isclose(values[0], 3.0) and np.isclose(values[4], 7.0)
    assert np.all((values >= 3.0 - 1e-12) & (values <= 7.0 + 1e-12)) and 3.5 < values[1] < 6.5
    with pytest.raises(errors.InvalidArgumentError, match="cell_data: expected 'cells' or 'points'"):
        tetvol.load(path, cell_data="faces")


def test06_validation_keeps_cell_values_with_their_tets():
    """A duplicate point that collapses a tet: it is dropped and the other tets keep their values,
    in order."""
    points = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1], [0, 0, 0]], dtype=float)
    tets = np.array([[0, 1, 2, 3], [0, 5, 2, 3], [1, 2, 3, 4]])
    mesh = tetvol.TetMesh(points, tets, {"p": np.zeros(6)}, cell_data={"c": [1.0, 2.0, 3.0]})
    assert mesh.report.collapsed_tets == 1
    assert list(mesh.cell_data["c"]) == [1.0, 3.0]
    with pytest.raises(errors.InvalidArgumentError, match=r"cell_data\['c'\]: expected 3 values \(one per tet\)"):
        tetvol.TetMesh(points, tets, cell_data={"c": [1.0, 2.0]})
    with pytest.raises(errors.NonFiniteError, match=r"cell_data\['c'\]\[1\] = nan"):
        tetvol.TetMesh(points, tets, cell_data={"c": [1.0, np.nan, 2.0]})
    with pytest.raises(errors.InvalidArgumentError, match="point_data has a field of that name too"):
        tetvol.TetMesh(points, tets, {"c": np.zeros(6)}, cell_data={"c": [1.0, 2.0, 3.0]})
    with pytest.raises(errors.InvalidArgumentError, match=r"not found; the mesh has: p, c \(cells\)"):
        mesh.resolve_field("q")


def test07_files_keep_cell_data(tmp_path):
    _, mesh, cells = random_cell_mesh(3)
    for name in ("m.npz", "m.vtu"):
        tetvol.save(mesh, tmp_path / name)
        back = tetvol.load(tmp_path / name)
        assert back.cell_field_names == ["c"] and np.allclose(back.cell_data["c"], mesh.cell_data["c"])
    out = subprocess.run([sys.executable, "-m", "tetvol", "info", str(tmp_path / "m.npz")], capture_output=True,
                         text=True)
    assert out.returncode == 0 and "cell fields            c" in out.stdout, out.stderr
