# SPDX-License-Identifier: GPL-3.0-or-later
"""Mesh files: meshio formats with conforming splits of every cell type, .npz, PLOT3D."""
import struct

import meshio
import numpy as np
import pytest

import tetvol
from tetvol import errors
from meshes import delaunay_mesh


def total_volume(mesh):
    p = mesh.points[mesh.tets]
    return np.abs(np.linalg.det(p[:, 1:] - p[:, :1])).sum() / 6


def structured_hexes(n, rng):
    """Hexahedra of an n^3-cell unit grid with randomly permuted node numbers."""
    axis = np.linspace(0, 1, n + 1)
    x, y, z = np.meshgrid(axis, axis, axis, indexing="ij")
    points = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)
    perm = rng.permutation(len(points))
    points_perm = np.empty_like(points)
    points_perm[perm] = points

    def node(i, j, k):
        return perm[(i * (n + 1) + j) * (n + 1) + k]

    hexes = [[node(i, j, k), node(i + 1, j, k), node(i + 1, j + 1, k), node(i, j + 1, k),
              node(i, j, k + 1), node(i + 1, j, k + 1), node(i + 1, j + 1, k + 1), node(i, j + 1, k + 1)]
             for i in range(n) for j in range(n) for k in range(n)]
    return points_perm, np.array(hexes)


def test01_hexahedra_split_conformingly_whatever_the_numbering(tmp_path, rng):
    points, hexes = structured_hexes(3, rng)
    path = tmp_path / "hex.vtu"
    meshio.write(path, meshio.Mesh(points, [("hexahedron", hexes)], point_data={"f": points[:, 0]}))
    mesh = tetvol.load(path)
    assert mesh.num_tets == 6 * 27
    assert mesh.report.hanging_faces == 0 and mesh.report.inverted_tets == 0
    assert mesh.report.boundary_faces == 2 * 6 * 9  # two triangles per outer quad
    assert total_volume(mesh) == pytest.approx(1.0)
    assert any("split 27 hexahedron cells into 162 tets" in note for note in mesh.report.notes)


def test02_mixed_cells_conform(tmp_path, rng):
    """Hexes, hexes cut into two wedges and hexes cut into six pyramids around a centre node,
    side by side: every shared quad is cut the same way."""
    points, hexes = structured_hexes(3, rng)
    points = list(points)
    kept_hexes, wedges, pyramids = [], [], []
    for index, h in enumerate(hexes):
        # Cells are numbered (i, j, k) with k fastest. A whole column in k is cut
        # into wedges the same way, so their triangles meet triangles; columns
        # alternate between hexes, wedges and pyramids.
        kind = (index // 3) % 3
        if kind == 0:
            kept_hexes.append(h)
        elif kind == 1:  # cut along the diagonal plane through edges 0-4 and 2-6
            wedges.append([h[0], h[1], h[2], h[4], h[5], h[6]])
            wedges.append([h[0], h[2], h[3], h[4], h[6], h[7]])
        else:
            centre = len(points)
            points.append(np.mean([points[v] for v in h], axis=0))
            for quad in ([0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]):
                pyramids.append([h[quad[0]], h[quad[1]], h[quad[2]], h[quad[3]], centre])
    points = np.array(points)
    path = tmp_path / "mixed.vtu"
    cells = [("hexahedron", np.array(kept_hexes)), ("wedge", np.array(wedges)), ("pyramid", np.array(pyramids))]
    meshio.write(path, meshio.Mesh(points, cells, point_data={"f": points[:, 1]}))
    mesh = tetvol.load(path)
    assert mesh.num_tets == 6 * len(kept_hexes) + 3 * len(wedges) + 2 * len(pyramids)
    assert mesh.report.hanging_faces == 0
    assert mesh.report.boundary_faces == 2 * 6 * 9
    assert mesh.report.components == 1
    assert total_volume(mesh) == pytest.approx(1.0)


def test03_quadratic_tets_split_into_eight(tmp_path, rng):
    linear = delaunay_mesh(rng, 40)
    points = list(linear.points)
    midpoint = {}

    def mid(a, b):
        key = (min(a, b), max(a, b))
        if key not in midpoint:
            midpoint[key] = len(points)
            points.append(0.5 * (linear.points[a] + linear.points[b]))
        return midpoint[key]

    quadratic = []
    for a, b, c, d in linear.tets:
        quadratic.append([a, b, c, d, mid(a, b), mid(b, c), mid(a, c), mid(a, d), mid(b, d), mid(c, d)])
    points = np.array(points)
    path = tmp_path / "quadratic.vtu"
    meshio.write(path, meshio.Mesh(points, [("tetra10", np.array(quadratic))], point_data={"f": points[:, 2]}))
    mesh = tetvol.load(path)
    assert mesh.num_tets == 8 * linear.num_tets
    assert mesh.report.hanging_faces == 0
    assert mesh.report.boundary_faces == 4 * linear.report.boundary_faces
    assert total_volume(mesh) == pytest.approx(total_volume(linear))


def test04_unsupported_cells_are_named_with_their_count(tmp_path, monkeypatch):
    """Cells meshio's path cannot split are named with their count and the way around (VTK's reader,
    which tests/test_vtk_files.py shows reading them)."""
    points = np.random.default_rng(0).uniform(size=(20, 3))
    path = tmp_path / "hex20.vtu"
    meshio.write(path, meshio.Mesh(points, [("hexahedron20", np.arange(20).reshape(1, 20))]))
    monkeypatch.setattr(tetvol.vtk_files, "available", lambda: False)
    with pytest.raises(errors.UnsupportedCellError, match=r"cannot split 1 hexahedron20 cells into tetrahedra.*"
                                                          r"VTK's own reader may read it: pip install tetvol\[vtk\]"):
        tetvol.load(path)


def test05_surface_cells_are_skipped_and_noted(tmp_path, rng):
    linear = delaunay_mesh(rng, 30)
    triangles = linear.tets[:5, :3]
    path = tmp_path / "with_triangles.vtu"
    velocity = rng.normal(size=(linear.num_points, 3))
    meshio.write(path, meshio.Mesh(linear.points, [("tetra", linear.tets), ("triangle", triangles)],
                                   point_data={"velocity": velocity, "p": linear.point_data["value"]}))
    mesh = tetvol.load(path)
    assert mesh.num_tets == linear.num_tets
    assert any("skipped 5 triangle cells" in note for note in mesh.report.notes)
    assert np.allclose(mesh.point_data["velocity"], np.linalg.norm(velocity, axis=1))
    assert any("'velocity' has 3 components" in note for note in mesh.report.notes)


def test06_npz_and_vtu_round_trip(tmp_path, rng):
    mesh = delaunay_mesh(rng, 50)
    for name in ("m.npz", "m.vtu", "m.vtk"):
        tetvol.save(mesh, tmp_path / name)
        back = tetvol.load(tmp_path / name)
        assert np.allclose(back.points, mesh.points)
        assert np.array_equal(back.tets, mesh.tets)
        assert np.allclose(back.point_data["value"], mesh.point_data["value"])


def test07_bad_files(tmp_path):
    with pytest.raises(errors.FileFormatError, match="no such file"):
        tetvol.load(tmp_path / "missing.vtu")
    junk = tmp_path / "junk.vtu"
    junk.write_text("this is not a mesh")
    with pytest.raises(errors.FileFormatError, match="meshio could not read it"):
        tetvol.load(junk)
    bad_npz = tmp_path / "bad.npz"
    np.savez(bad_npz, points=np.zeros((4, 3)))
    with pytest.raises(errors.FileFormatError, match="missing array 'tets'"):
        tetvol.load(bad_npz)
    short = tmp_path / "grid.xyz"
    short.write_bytes(b"\x00\x00\x00\x02" * 3 + b"\x00" * 10)
    with pytest.raises(errors.FileFormatError, match="PLOT3D"):
        tetvol.load(short)


def test08_blunt_fin(data_dir):
    mesh = tetvol.load(data_dir / "bluntfinxyz.bin", q=data_dir / "bluntfinq.bin")
    assert mesh.num_points == 40 * 32 * 32
    # 6 per cell, the conforming split; the grid's collapsed line on the boundary
    # gives flat tets lying in the boundary surface, which are dropped.
    assert any("split 37,479 hexahedra into 224,874 tets" in note for note in mesh.report.notes)
    assert mesh.num_tets + mesh.report.removed_flat_tets == 224_874
    assert mesh.report.removed_flat_tets == mesh.report.zero_volume_tets == 115
    assert set(mesh.field_names) == {"density", "momentum", "energy", "velocity_magnitude", "pressure",
                                     "temperature", "enthalpy", "mach_number", "vorticity_magnitude"}
    # Points on the collapsed line coincide with other values (the field jumps there),
    # so the faces along it touch without being shared.
    assert mesh.report.conflicting_duplicates == 39 and mesh.report.hanging_faces > 0
    assert mesh.report.components == 1 and mesh.report.inverted_tets == 0
    assert any("Mach" in note for note in mesh.report.notes)


def test09_blunt_fin_matches_vtk(data_dir):
    vtk = pytest.importorskip("vtk")
    from vtk.util.numpy_support import vtk_to_numpy

    reader = vtk.vtkMultiBlockPLOT3DReader()
    reader.SetXYZFileName(str(data_dir / "bluntfinxyz.bin"))
    reader.SetQFileName(str(data_dir / "bluntfinq.bin"))
    reader.SetScalarFunctionNumber(100)  # density
    reader.SetVectorFunctionNumber(202)  # momentum
    reader.AddFunction(163)  # energy... stagnation energy is 163
    reader.Update()
    block = reader.GetOutput().GetBlock(0)
    points = vtk_to_numpy(block.GetPoints().GetData())
    pd = block.GetPointData()
    mesh = tetvol.load(data_dir / "bluntfinxyz.bin", q=data_dir / "bluntfinq.bin")
    assert np.allclose(mesh.points, points)
    assert np.allclose(mesh.point_data["density"], vtk_to_numpy(pd.GetArray("Density")))
    momentum = vtk_to_numpy(pd.GetArray("Momentum"))
    assert np.allclose(mesh.point_data["momentum"], np.linalg.norm(momentum, axis=1), rtol=1e-6)
    assert np.allclose(mesh.point_data["energy"], vtk_to_numpy(pd.GetArray("StagnationEnergy")), rtol=1e-6)


def test09b_blunt_fin_derived_quantities_match_vtk(data_dir):
    """Pressure, temperature, enthalpy, velocity and Mach number, and vorticity through the grid's
    metrics, as VTK's reader derives them (it computes in float32)."""
    vtk = pytest.importorskip("vtk")
    from vtk.util.numpy_support import vtk_to_numpy

    reader = vtk.vtkMultiBlockPLOT3DReader()
    reader.SetXYZFileName(str(data_dir / "bluntfinxyz.bin"))
    reader.SetQFileName(str(data_dir / "bluntfinq.bin"))
    for number in (110, 112, 120, 130, 153, 201):  # pressure, Mach, temperature, enthalpy, |velocity|, vorticity
        reader.AddFunction(number)
    reader.Update()
    pd = reader.GetOutput().GetBlock(0).GetPointData()
    mesh = tetvol.load(data_dir / "bluntfinxyz.bin", q=data_dir / "bluntfinq.bin")
    theirs = {"pressure": "Pressure", "mach_number": "MachNumber", "temperature": "Temperature",
              "enthalpy": "Enthalpy", "velocity_magnitude": "VelocityMagnitude"}
    for ours, name in theirs.items():
        values = vtk_to_numpy(pd.GetArray(name)).astype(np.float64)
        assert np.abs(mesh.point_data[ours] - values).max() < 1e-6 * np.abs(values).max(), ours
    vorticity = np.linalg.norm(vtk_to_numpy(pd.GetArray("Vorticity")).astype(np.float64), axis=1)
    assert np.abs(mesh.point_data["vorticity_magnitude"] - vorticity).max() < 1e-6 * vorticity.max()
    assert vorticity.max() > 0


def test10_plot3d_little_endian_with_record_markers(tmp_path, data_dir):
    """The same grid written little-endian with Fortran record markers reads the same."""
    raw = (data_dir / "bluntfinxyz.bin").read_bytes()
    dims = struct.unpack(">3i", raw[:12])
    coords = np.frombuffer(raw, dtype=">f4", offset=12).astype("<f4")
    rec = lambda payload: struct.pack("<i", len(payload)) + payload + struct.pack("<i", len(payload))
    path = tmp_path / "le.xyz"
    path.write_bytes(rec(struct.pack("<3i", *dims)) + rec(coords.tobytes()))
    a = tetvol.load(path)
    b = tetvol.load_plot3d(data_dir / "bluntfinxyz.bin")
    assert np.array_equal(a.points, b.points) and np.array_equal(a.tets, b.tets)


def test11_post_vtk(data_dir):
    mesh = tetvol.load(data_dir / "post.vtk")
    assert mesh.num_tets == 8750 and mesh.num_points == 2288
    assert "Pressure" in mesh.field_names
    assert mesh.report.components >= 1


def test12_vectors_and_tensors_keep_their_components(tmp_path, rng):
    """A vector or tensor array loads as its magnitude under its own name and each component as
    name:i (row-major for a tensor), point and cell data alike; name:magnitude names the magnitude,
    and a component renders as the scalar field it is."""
    mesh = delaunay_mesh(rng, 60)
    n, m = mesh.num_points, mesh.num_tets
    velocity = rng.normal(size=(n, 3))
    stress = rng.normal(size=(m, 3, 3))   # written as 9 components (meshio's XML writer takes (m, 9))
    path = tmp_path / "fea.vtu"
    meshio.Mesh(mesh.points, [("tetra", mesh.tets)], point_data={"velocity": velocity},
                cell_data={"stress": [stress.reshape(m, 9)]}).write(path)
    loaded = tetvol.load(path)
    assert loaded.field_names == ["velocity", "velocity:0", "velocity:1", "velocity:2"]
    assert loaded.cell_field_names == ["stress"] + [f"stress:{i}" for i in range(9)]
    order = _point_order(mesh.points, loaded.points)
    assert np.allclose(loaded.point_data["velocity"], np.linalg.norm(velocity, axis=1)[order])
    for i in range(3):
        assert np.array_equal(loaded.point_data[f"velocity:{i}"], velocity[order, i])
    cells = _tet_order(loaded, mesh.points[mesh.tets])
    for i in range(9):
        assert np.array_equal(loaded.cell_data[f"stress:{i}"], stress.reshape(m, 9)[cells, i])
    assert np.allclose(loaded.cell_data["stress"], np.linalg.norm(stress.reshape(m, 9), axis=1)[cells])
    assert loaded.resolve_field("velocity:magnitude") == "velocity"
    assert any("'velocity:0' to 'velocity:2' its components" in note for note in loaded.report.notes)
    camera = tetvol.Camera.perspective([3.0, -2.5, 2.0], [0.0, 0.0, 0.0], [0, 0, 1], 40)
    alone = tetvol.TetMesh(loaded.points, loaded.tets, {"vy": loaded.point_data["velocity:1"]})
    tf = tetvol.TransferFunction([(-2, 0.1, 0.2, 0.9, 0.5), (2, 0.9, 0.5, 0.1, 3.0)])
    assert np.array_equal(tetvol.render(loaded, camera, 24, 20, tf=tf, field="velocity:1").rgba,
                          tetvol.render(alone, camera, 24, 20, tf=tf).rgba)


def _point_order(original, loaded):
    """For each loaded point, the index of the original point at the same place."""
    lookup = {tuple(p): i for i, p in enumerate(np.asarray(original))}
    return np.array([lookup[tuple(p)] for p in np.asarray(loaded)])


def _tet_order(loaded, original_corners):
    """For each loaded tet, the index of the original tet with the same corners."""
    lookup = {tuple(sorted(map(tuple, c))): i for i, c in enumerate(original_corners)}
    corners = loaded.points[loaded.tets]
    return np.array([lookup[tuple(sorted(map(tuple, c)))] for c in corners])


def test13_a_component_name_taken_by_another_array_is_noted(tmp_path, rng):
    """A scalar named like another array's component ('v:0' beside a vector 'v') is not overwritten
    silently: the second of the two is skipped with a note."""
    mesh = delaunay_mesh(rng, 30)
    n = mesh.num_points
    path = tmp_path / "clash.vtu"
    vector, scalar = rng.normal(size=(n, 3)), rng.normal(size=n)
    meshio.Mesh(mesh.points, [("tetra", mesh.tets)], point_data={"v": vector, "v:0": scalar}).write(path)
    loaded = tetvol.load(path)
    assert loaded.field_names.count("v:0") == 1
    assert any("'v:0': another array has that name" in note for note in loaded.report.notes)


@pytest.mark.parametrize("seed", range(4))
def test14_an_array_with_nan_or_inf_is_skipped_and_the_rest_kept(tmp_path, seed):
    """A file with NaN or inf in some arrays loads (it was refused whole): those arrays are skipped
    with a note naming the array, how many entries are bad and the first; the others are kept."""
    rng = np.random.default_rng(70 + seed)
    mesh = delaunay_mesh(rng, 40)
    n, m = mesh.num_points, mesh.num_tets
    good, bad, vector, cells = (rng.normal(size=n), rng.normal(size=n), rng.normal(size=(n, 3)),
                                rng.normal(size=m))
    bad_points = np.sort(rng.choice(n, int(rng.integers(1, 6)), replace=False))
    bad[bad_points] = rng.choice([np.nan, np.inf, -np.inf], len(bad_points))
    vector[bad_points[-1], int(rng.integers(3))] = np.nan
    bad_cell = int(rng.integers(m))
    cells[bad_cell] = np.inf
    path = tmp_path / "holes.vtu"
    meshio.Mesh(mesh.points, [("tetra", mesh.tets)], point_data={"good": good, "bad": bad, "vector": vector},
                cell_data={"cells": [cells]}).write(path)
    loaded = tetvol.load(path)
    assert loaded.field_names == ["good"] and loaded.cell_field_names == []
    notes = " | ".join(loaded.report.notes)
    assert (f"skipped point data 'bad': {len(bad_points)} of its {n} points are not finite (NaN or inf; the first "
            f"is point {bad_points[0]})") in notes
    assert f"skipped point data 'vector': 1 of its {n} points are not finite" in notes
    assert f"skipped cell data 'cells': 1 of its cells are not finite (NaN or inf; the first is cell {bad_cell} " \
           "of the tetra cells)" in notes


@pytest.mark.parametrize("seed", range(4))
def test15_masking_keeps_the_arrays_and_leaves_out_the_tets_around_bad_values(tmp_path, seed):
    """nonfinite="mask": every array is kept; exactly the tets with a bad value at a vertex or in
    their cell are left out, the others keep their values (probed at their centres), and a render
    is finite; a note says what was masked. An unknown mode is refused."""
    rng = np.random.default_rng(90 + seed)
    mesh = delaunay_mesh(rng, 40)
    n, m = mesh.num_points, mesh.num_tets
    good, bad, cells = rng.normal(size=n), rng.normal(size=n), rng.normal(size=m)
    bad_points = rng.choice(n, int(rng.integers(1, 4)), replace=False)
    bad[bad_points] = rng.choice([np.nan, np.inf, -np.inf], len(bad_points))
    bad_cell = int(rng.integers(m))
    cells[bad_cell] = np.nan
    path = tmp_path / "holes.vtu"
    meshio.Mesh(mesh.points, [("tetra", mesh.tets)], point_data={"good": good, "bad": bad},
                cell_data={"cells": [cells]}).write(path)
    loaded = tetvol.load(path, nonfinite="mask")
    assert loaded.field_names == ["good", "bad"] and loaded.cell_field_names == ["cells"]
    left_out = np.isin(mesh.tets, bad_points).any(axis=1)
    left_out[bad_cell] = True
    assert loaded.num_tets == m - int(left_out.sum())
    kept = mesh.tets[~left_out]
    centres = mesh.points[kept].mean(axis=1)
    assert np.allclose(loaded.probe(centres, "good"), good[kept].mean(axis=1), atol=1e-9)
    assert np.allclose(loaded.probe(centres, "bad"), bad[kept].mean(axis=1), atol=1e-9)
    assert np.allclose(loaded.probe(centres, "cells"), cells[~left_out])
    assert np.isnan(loaded.probe(mesh.points[mesh.tets[bad_cell]].mean(axis=0)[None], "good")).all()
    assert any(note.startswith("masked where 'bad', 'cells' are not finite") for note in loaded.report.notes)
    camera = tetvol.Camera.perspective([3.0, -3.0, 2.0], [0.5, 0.5, 0.5], [0, 0, 1], 40)
    image = tetvol.render(loaded, camera, 24, 20, tf="viridis", field="bad").rgba
    assert np.isfinite(image).all() and image[..., 3].max() > 0
    with pytest.raises(tetvol.errors.InvalidArgumentError, match="nonfinite: expected 'skip' or 'mask'"):
        tetvol.load(path, nonfinite="zero")


def test_legacy_vtk_names_are_shown_as_written(tmp_path):
    """A legacy .vtk file writes a name's spaces as %20 (VTK's writer; its reader and ParaView show
    the space): the field is named as its author wrote it, point and cell data alike."""
    path = tmp_path / "named.vtk"
    path.write_text("# vtk DataFile Version 3.0\nnamed\nASCII\nDATASET UNSTRUCTURED_GRID\nPOINTS 4 double\n"
                    "0 0 0\n1 0 0\n0 1 0\n0 0 1\nCELLS 1 5\n4 0 1 2 3\nCELL_TYPES 1\n10\n"
                    "POINT_DATA 4\nSCALARS Nodal%20Stress double 1\nLOOKUP_TABLE default\n0 1 2 3\n"
                    "CELL_DATA 1\nSCALARS Von%20Mises%25 double 1\nLOOKUP_TABLE default\n7\n")
    mesh = tetvol.load(path)
    assert mesh.field_names == ["Nodal Stress"] and mesh.cell_field_names == ["Von Mises%"]
    assert np.array_equal(mesh.field_values("Nodal Stress"), [0, 1, 2, 3])
