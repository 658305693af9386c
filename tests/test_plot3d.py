# SPDX-License-Identifier: GPL-3.0-or-later
"""PLOT3D as CFD codes write it: every layout, several blocks joined, IBLANK, derived quantities,
function files, and the errors of malformed files.

The files are written here by a writer that shares nothing with the reader
(`write_plot3d`, straight from the format's description), and the derived
quantities are checked against states built from primitive variables (rho,
u, T), so that a formula restated in the reader would not agree with itself.
"""
import itertools
import struct

import numpy as np
import pytest

import tetvol
from tetvol import errors

R, GAMMA = 287.0, 1.3


def record(payload: bytes, order: str, markers: bool) -> bytes:
    if not markers:
        return payload
    mark = struct.pack(order + "i", len(payload))
    return mark + payload + mark


def write_plot3d(path, blocks, *, order=">", real="f4", markers=False, multiblock=None, planes=False,
                 iblank=None, headers=None, dims_extra=None, count=None):
    """Write blocks [(dims, values (nvars, n) in Fortran order)] as PLOT3D.

    iblank: per block int arrays (grids); headers: per block reals before the data (solutions);
    dims_extra: a fourth dimension per block (function files); count: the block count written.
    """
    multiblock = len(blocks) > 1 if multiblock is None else multiblock
    out = b""
    if multiblock:
        out += record(struct.pack(order + "i", len(blocks) if count is None else count), order, markers)
    dims = [list(d) + ([dims_extra[b]] if dims_extra else []) for b, (d, _) in enumerate(blocks)]
    out += record(np.array(dims, order + "i4").tobytes(), order, markers)
    for b, (d, values) in enumerate(blocks):
        if headers is not None:
            out += record(np.asarray(headers[b], order + real).tobytes(), order, markers)
        n = int(np.prod(d))
        slabs = d[2] if planes else 1
        m = n // slabs
        for k in range(slabs):
            part = values[:, k * m:(k + 1) * m].astype(order + real).tobytes()
            if iblank is not None:
                part += iblank[b][k * m:(k + 1) * m].astype(order + "i4").tobytes()
            out += record(part, order, markers)
    path.write_bytes(out)
    return path


def curvilinear(x, y, z):
    """A smooth, invertible map of the unit box: the grid is not Cartesian."""
    return np.stack([x + 0.08 * np.sin(2 * y), y + 0.1 * x * z, z + 0.05 * np.cos(x + y)])


def block_points(xs, ys, zs):
    x, y, z = np.meshgrid(xs, ys, zs, indexing="ij")
    flat = [a.ravel(order="F") for a in (x, y, z)]
    return (len(xs), len(ys), len(zs)), curvilinear(*flat)


XS_A, XS_B = np.linspace(0, 1, 4), np.array([1.0, 1.5, 2.0])
YS, ZS = np.linspace(0, 1, 3), np.linspace(0, 1.2, 4)


def linear_field(points):
    return 1.0 + 0.25 * points[0] - 0.5 * points[1] + 0.75 * points[2]


def solution_from_primitives(points, rng_seed=0):
    """Conserved variables of a state with known rho, u, T: returns (q (5, n), rho, u (3, n), T)."""
    x, y, z = points
    rho = 1.0 + 0.3 * x + 0.2 * y * y
    u = np.stack([0.4 - 0.7 * y, 0.7 * x + 0.1, 0.2 + 0.05 * z])  # rotation 0.7 about z plus a drift
    t = 300.0 + 40.0 * z + 10.0 * x * y
    p = rho * R * t
    energy = p / (GAMMA - 1.0) + 0.5 * rho * (u ** 2).sum(axis=0)
    return np.vstack([rho, rho * u, energy]), rho, u, t


@pytest.fixture
def two_blocks(tmp_path):
    """A grid of two blocks sharing the face x = 1, and the same grid as one block."""
    dims_a, pa = block_points(XS_A, YS, ZS)
    dims_b, pb = block_points(XS_B, YS, ZS)
    dims_u, pu = block_points(np.concatenate([XS_A, XS_B[1:]]), YS, ZS)
    return (dims_a, pa), (dims_b, pb), (dims_u, pu)


LAYOUTS = list(itertools.product((">", "<"), ("f4", "f8"), (False, True), (False, True)))


@pytest.mark.parametrize("order,real,markers,planes", LAYOUTS)
def test01_every_layout_reads_the_same_two_block_grid(tmp_path, two_blocks, order, real, markers, planes):
    (da, pa), (db, pb), _ = two_blocks
    qa, qb = solution_from_primitives(pa)[0], solution_from_primitives(pb)[0]
    headers = [(0.5, 2.0, 1e6, 0.1)] * 2
    kw = dict(order=order, real=real, markers=markers, planes=planes)
    grid = write_plot3d(tmp_path / "g.xyz", [(da, pa), (db, pb)], **kw)
    q = write_plot3d(tmp_path / "g.q", [(da, qa), (db, qb)], headers=headers, **kw)
    plane_hint = True if planes and not markers else None  # without markers the bytes cannot say
    mesh = tetvol.load_plot3d(grid, q, planes=plane_hint, gas_constant=R, gamma=GAMMA)
    reference_grid = write_plot3d(tmp_path / "r.xyz", [(da, pa), (db, pb)], real="f8")
    reference_q = write_plot3d(tmp_path / "r.q", [(da, qa), (db, qb)], headers=headers, real="f8")
    reference = tetvol.load_plot3d(reference_grid, reference_q, gas_constant=R, gamma=GAMMA)
    assert np.array_equal(mesh.tets, reference.tets)
    tolerance = 1e-6 if real == "f4" else 0.0
    assert np.allclose(mesh.points, reference.points, rtol=tolerance, atol=tolerance)
    assert mesh.field_names == reference.field_names
    for name in reference.field_names:
        assert np.allclose(mesh.point_data[name], reference.point_data[name], rtol=1e-5 if tolerance else 0,
                           atol=1e-5 if tolerance else 0), name
    layout = next(note for note in mesh.report.notes if note.startswith("PLOT3D grid"))
    assert ("little-endian" if order == "<" else "big-endian") in layout
    assert ("planes" if planes else "whole") in layout and f"float{4 * int(real[1]) * 2}" in layout


def test02_blocks_join_where_their_face_points_coincide(tmp_path, two_blocks):
    """Two blocks sharing a face are one connected mesh, with no interface left as boundary; a linear
    field renders as the single block holding both does."""
    (da, pa), (db, pb), (du, pu) = two_blocks
    joined = tetvol.load_plot3d(write_plot3d(tmp_path / "two.xyz", [(da, pa), (db, pb)]))
    whole = tetvol.load_plot3d(write_plot3d(tmp_path / "one.xyz", [(du, pu)]))
    assert joined.num_tets == whole.num_tets == 6 * 5 * 2 * 3
    assert joined.num_points == whole.num_points
    report = joined.report
    assert report.components == 1 and report.hanging_faces == 0 and report.conflicting_duplicates == 0
    assert report.boundary_faces == whole.report.boundary_faces
    assert any(f"joined {3 * 4:,} points" in note for note in report.notes)
    tf = tetvol.TransferFunction([(0.0, 0.2, 0.4, 0.9, 0.5), (3.0, 0.9, 0.5, 0.1, 2.5)])
    camera = tetvol.Camera.perspective([4.0, -3.0, 2.5], [1.0, 0.5, 0.6], [0, 0, 1], 35)
    images = []
    for mesh in (joined, whole):
        mesh = tetvol.TetMesh(mesh.points, mesh.tets, {"f": linear_field(mesh.points.T)})
        images.append(tetvol.render(mesh, camera, 48, 40, tf=tf, field="f", mode="exact").rgba)
    assert images[0][..., 3].max() > 0.3
    assert np.abs(images[0] - images[1]).max() < 1e-5


def test03_three_blocks_and_values_that_differ_across_a_face(tmp_path):
    """Three blocks in a row join; where the solution differs across a shared face the points stay
    apart (the field jumps there, as two media)."""
    xs = [np.linspace(0, 1, 3), np.linspace(1, 2, 4), np.linspace(2, 2.5, 2)]
    blocks = [block_points(x, YS, ZS) for x in xs]
    mesh = tetvol.load_plot3d(write_plot3d(tmp_path / "three.xyz", blocks, markers=True, order="<"))
    assert mesh.report.components == 1 and mesh.report.hanging_faces == 0
    assert mesh.num_tets == 6 * (2 + 3 + 1) * 2 * 3
    solutions = [np.full((5, int(np.prod(d))), 1.0) for d, _ in blocks]
    for s in solutions:
        s[1:4] = 0.0
        s[4] = 2.5
    solutions[2][0] = 2.0  # block 2's density differs, on its shared face too
    q = write_plot3d(tmp_path / "three.q", list(zip([d for d, _ in blocks], solutions)),
                     headers=[(0.3, 0, 1e5, 0)] * 3, markers=True, order="<")
    mesh = tetvol.load_plot3d(tmp_path / "three.xyz", q)
    assert mesh.report.conflicting_duplicates == 3 * 4  # the face between blocks 1 and 2
    assert mesh.report.components == 2


def test04_iblank_leaves_out_the_cells_touching_blanked_points(tmp_path, rng):
    dims, points = block_points(np.linspace(0, 1, 5), np.linspace(0, 1, 4), np.linspace(0, 1, 3))
    n = int(np.prod(dims))
    for trial in range(10):
        marks = np.where(rng.random(n) < 0.15, 0, rng.choice([1, 2, -3], n)).astype(np.int32)
        points_with_garbage = points.copy()
        points_with_garbage[:, marks == 0] = np.nan  # blanked points may hold anything
        grid = write_plot3d(tmp_path / f"b{trial}.xyz", [(dims, points_with_garbage)], iblank=[marks],
                            markers=bool(trial % 2), real="f8" if trial % 3 == 0 else "f4")
        ni, nj, nk = dims
        blanked = (marks == 0).reshape(nk, nj, ni)
        touching = np.zeros((nk - 1, nj - 1, ni - 1), bool)
        for dk, dj, di in itertools.product((0, 1), repeat=3):
            touching |= blanked[dk:nk - 1 + dk, dj:nj - 1 + dj, di:ni - 1 + di]
        kept = int((~touching).sum())
        if kept == 0:
            with pytest.raises(errors.FileFormatError, match="no cells that are not blanked"):
                tetvol.load_plot3d(grid)
            continue
        mesh = tetvol.load_plot3d(grid)
        assert mesh.num_tets == 6 * kept
        left_out = touching.size - kept
        assert any(f"{int(blanked.sum()):,} blanked points; {left_out:,} cells" in note for note in mesh.report.notes)
        assert np.all(np.isfinite(mesh.points))


def test05_derived_quantities_against_the_primitive_state(tmp_path, two_blocks):
    (da, pa), (db, pb), _ = two_blocks
    blocks = [(da, pa), (db, pb)]
    states = [solution_from_primitives(p) for _, p in blocks]
    grid = write_plot3d(tmp_path / "g.xyz", blocks, real="f8")
    q = write_plot3d(tmp_path / "g.q", [(d, s[0]) for (d, _), s in zip(blocks, states)], real="f8",
                     headers=[(0.8, 0, 1e6, 0)] * 2)
    mesh = tetvol.load_plot3d(grid, q, gas_constant=R, gamma=GAMMA)
    # The mesh holds each distinct point once, in file order: match them by position.
    points = np.concatenate([p for _, p in blocks], axis=1).T
    rho = np.concatenate([s[1] for s in states])
    u = np.concatenate([s[2] for s in states], axis=1)
    t = np.concatenate([s[3] for s in states])
    _, first = np.unique(points, axis=0, return_index=True)
    order = np.lexsort(mesh.points.T[::-1])
    expected_order = first[np.lexsort(points[first].T[::-1])]
    assert np.array_equal(mesh.points[order], points[expected_order])
    speed = np.sqrt((u ** 2).sum(axis=0))
    expected = {
        "density": rho, "velocity_magnitude": speed, "temperature": t, "pressure": rho * R * t,
        "enthalpy": GAMMA / (GAMMA - 1) * R * t, "mach_number": speed / np.sqrt(GAMMA * R * t),
        "vorticity_magnitude": np.full_like(t, 1.4),  # u = (0.4 - 0.7 y, 0.7 x + 0.1, ...): curl_z = 1.4
    }
    for name, values in expected.items():
        assert np.allclose(mesh.point_data[name][order], values[expected_order], rtol=1e-9, atol=1e-9), name


def test06_derived_fields_that_are_not_finite_are_left_out_with_a_note(tmp_path):
    dims, points = block_points(XS_A, YS, ZS)
    q, *_ = solution_from_primitives(points)
    q[4, 5] = 0.0  # energy 0 with motion: negative pressure at point 5
    grid = write_plot3d(tmp_path / "g.xyz", [(dims, points)])
    mesh = tetvol.load_plot3d(grid, write_plot3d(tmp_path / "g.q", [(dims, q)], headers=[(0.5, 0, 1, 0)]))
    assert "mach_number" not in mesh.field_names and "pressure" in mesh.field_names
    assert any("mach_number not derived" in n and "negative pressure at point 5" in n for n in mesh.report.notes)
    q[0, 7] = 0.0
    mesh = tetvol.load_plot3d(grid, write_plot3d(tmp_path / "z.q", [(dims, q)], headers=[(0.5, 0, 1, 0)]))
    assert "density" in mesh.field_names and "temperature" not in mesh.field_names
    assert any("density 0 at point 7" in n for n in mesh.report.notes)
    # Masked: the derived fields are kept and the tets around points 5 and 7 left out.
    masked = tetvol.load_plot3d(grid, tmp_path / "z.q", nonfinite="mask")
    assert {"mach_number", "temperature", "pressure"} <= set(masked.field_names)
    assert 0 < masked.num_tets < mesh.num_tets
    assert all(np.isfinite(masked.field_values(name)).all() for name in masked.field_names)
    assert any(n.startswith("masked where") and "'mach_number'" in n for n in masked.report.notes)
    assert tetvol.load(grid, q=tmp_path / "z.q", nonfinite="mask").num_tets == masked.num_tets


def test07_function_files_and_their_names(tmp_path, two_blocks):
    (da, pa), (db, pb), _ = two_blocks
    grid = write_plot3d(tmp_path / "g.xyz", [(da, pa), (db, pb)], markers=True)
    values = [np.vstack([linear_field(p), p[0] * p[1]]) for p in (pa, pb)]
    function = write_plot3d(tmp_path / "g.f", [(da, values[0]), (db, values[1])], dims_extra=[2, 2], markers=True)
    mesh = tetvol.load(grid, function=function)
    assert mesh.field_names == ["function_1", "function_2"]
    assert np.allclose(mesh.point_data["function_1"], linear_field(mesh.points.T), atol=1e-5)
    (tmp_path / "g.nam").write_text("linear\nproduct\n")
    mesh = tetvol.load_plot3d(grid, function=function)
    assert mesh.field_names == ["linear", "product"]
    assert tetvol.load_plot3d(grid, function=function, function_names=["a", "b"]).field_names == ["a", "b"]
    with pytest.raises(errors.InvalidArgumentError, match="holds 2 functions, got 3 names"):
        tetvol.load_plot3d(grid, function=function, function_names=["a", "b", "c"])
    (tmp_path / "g.nam").write_text("only\n")
    with pytest.raises(errors.FileFormatError, match=r"g\.nam: names 1 functions, g\.f holds 2"):
        tetvol.load_plot3d(grid, function=function)


def test08_malformed_files_name_the_file_and_the_block(tmp_path, two_blocks):
    (da, pa), (db, pb), _ = two_blocks
    blocks = [(da, pa), (db, pb)]
    bad_count = write_plot3d(tmp_path / "count.xyz", blocks, markers=True, count=3)
    with pytest.raises(errors.FileFormatError,
                       match=r"count\.xyz: .*block count says 3 blocks, but the dimensions record holds .* of 2"):
        tetvol.load(bad_count)
    n_b = int(np.prod(db))
    short_blank = [np.ones(int(np.prod(da)), np.int32), np.ones(n_b - 2, np.int32)]
    raw = b"".join([record(struct.pack(">i", 2), ">", True), record(np.array([da, db], ">i4").tobytes(), ">", True)]
                   + [record(p.astype(">f4").tobytes() + m.astype(">i4").tobytes(), ">", True)
                      for (_, p), m in zip(blocks, short_blank)])
    (tmp_path / "blank.xyz").write_bytes(raw)
    with pytest.raises(errors.FileFormatError, match=r"blank\.xyz: .*block 1 \(3x3x4\): coordinates and IBLANK: "
                                                       r"expected a record of 576 bytes, found a record of 568"):
        tetvol.load(tmp_path / "blank.xyz")
    no_markers = write_plot3d(tmp_path / "nm.xyz", blocks)
    (tmp_path / "cut.xyz").write_bytes(no_markers.read_bytes()[:-8])
    with pytest.raises(errors.FileFormatError, match=r"cut\.xyz: not a PLOT3D grid file: 2 blocks \(4x3x4, "
                                                     r"3x3x4\) would take [\d,]+ bytes as float32, "):
        tetvol.load(tmp_path / "cut.xyz")
    grid = write_plot3d(tmp_path / "g.xyz", blocks)
    one_block_q = write_plot3d(tmp_path / "one.q", [(da, np.ones((5, int(np.prod(da)))))], headers=[(1, 0, 1, 0)])
    with pytest.raises(errors.FileFormatError, match=r"one\.q: the solution has 1 block, the grid g\.xyz has 2"):
        tetvol.load(grid, q=one_block_q)
    swapped = write_plot3d(tmp_path / "swap.q", [(db, np.ones((5, n_b))), (da, np.ones((5, int(np.prod(da)))))],
                           headers=[(1, 0, 1, 0)] * 2)
    with pytest.raises(errors.FileFormatError, match=r"swap\.q: block 0: solution dimensions \(3, 3, 4\) do not"):
        tetvol.load(grid, q=swapped)
    nan_q = [np.ones((5, int(np.prod(d)))) for d, _ in blocks]
    nan_q[1][2, 4] = np.nan
    nan_q = write_plot3d(tmp_path / "nan.q", [(d, v) for (d, _), v in zip(blocks, nan_q)], headers=[(1, 0, 1, 0)] * 2)
    with pytest.raises(errors.NonFiniteError, match=r"nan\.q: block 1: y-momentum\[4\] = nan is not finite"):
        tetvol.load(grid, q=nan_q)
    with pytest.raises(errors.InvalidArgumentError, match="gamma > 1"):
        tetvol.load_plot3d(grid, gamma=1.0)


def test09_blocks_without_cells_and_vtk_agreement(tmp_path, two_blocks):
    """A flat block (a surface) contributes no cells; VTK's reader reads the files written here alike."""
    (da, pa), (db, pb), _ = two_blocks
    flat_dims, flat = block_points(np.linspace(3, 4, 3), YS, np.array([0.0]))
    grid = write_plot3d(tmp_path / "f.xyz", [(da, pa), (db, pb), (flat_dims, flat)], markers=True)
    mesh = tetvol.load(grid)
    assert mesh.num_tets == 6 * 5 * 2 * 3
    assert any("block 2 (3x3x1) has no cells" in note for note in mesh.report.notes)
    vtk = pytest.importorskip("vtk")
    from vtk.util.numpy_support import vtk_to_numpy
    reader = vtk.vtkMultiBlockPLOT3DReader()
    reader.SetXYZFileName(str(grid))
    reader.AutoDetectFormatOn()
    reader.Update()
    output = reader.GetOutput()
    assert output.GetNumberOfBlocks() == 3
    theirs = vtk_to_numpy(output.GetBlock(1).GetPoints().GetData())
    assert np.allclose(theirs, pb.T.astype(np.float32))
