# SPDX-License-Identifier: GPL-3.0-or-later
"""VTK's files through VTK's own readers (tetvol.vtk_files): image data as a grid, structured,
rectilinear, parallel and multi-block files, and the .vtu/.vtk files meshio cannot read (quadratic
hexahedra and wedges, LZ4 compression, string field data, legacy structured grids). Each file
holds a linear field, which tets interpolate exactly, so probing the loaded mesh anywhere inside
must give the field back."""
import numpy as np
import pytest

import tetvol
from tetvol import errors

vtk = pytest.importorskip("vtkmodules.all")
from vtkmodules.util.numpy_support import numpy_to_vtk  # noqa: E402


def linear(p):
    p = np.asarray(p, dtype=float)
    return 1.0 + 2.0 * p[..., 0] - p[..., 1] + 0.5 * p[..., 2]


def add_point_array(data, name, values):
    array = numpy_to_vtk(np.ascontiguousarray(values, dtype=np.float64), deep=True)
    array.SetName(name)
    data.GetPointData().AddArray(array)


def with_linear_field(data):
    points = np.array([data.GetPoint(i) for i in range(data.GetNumberOfPoints())])
    add_point_array(data, "f", linear(points))
    add_point_array(data, "velocity", np.column_stack([points[:, 0], 2 * points[:, 1], -points[:, 2]]))
    return data


def write(writer, data, path, **setup):
    writer.SetFileName(str(path))
    writer.SetInputData(data)
    for name, value in setup.items():
        getattr(writer, name)(*(value if isinstance(value, tuple) else (value,)))
    assert writer.Write() == 1
    return path


def structured(nx=4, ny=3, nz=5, warp=0.15):
    grid = vtk.vtkStructuredGrid()
    grid.SetDimensions(nx, ny, nz)
    points = vtk.vtkPoints()
    for k in range(nz):
        for j in range(ny):
            for i in range(nx):
                x, y, z = i / (nx - 1), j / (ny - 1), k / (nz - 1)
                points.InsertNextPoint(x + warp * y * z, y, z + warp * x * y)   # curvilinear, still a valid grid
    grid.SetPoints(points)
    return with_linear_field(grid)


def check_linear(mesh, inside):
    assert np.allclose(mesh.probe(inside, "f"), linear(inside), atol=1e-9)
    assert np.allclose(mesh.probe(inside, "velocity:1"), 2 * inside[:, 1], atol=1e-9)
    camera = tetvol.Camera.perspective([2.5, -2.0, 1.8], [0.5, 0.5, 0.5], [0, 0, 1], 40)
    image = tetvol.render(mesh, camera, 24, 20, tf="viridis", field="f")
    assert image.rgba[..., 3].max() > 0.05


def test_image_data_is_a_grid(tmp_path, rng):
    image = vtk.vtkImageData()
    image.SetDimensions(5, 4, 6)
    image.SetSpacing(0.25, 0.5, 0.2)
    image.SetOrigin(-0.1, 0.2, 0.05)
    with_linear_field(image)
    add_point_array(image, "constant", np.ones(image.GetNumberOfPoints()))
    path = write(vtk.vtkXMLImageDataWriter(), image, tmp_path / "grid.vti")
    mesh = tetvol.load(path)
    assert mesh.num_tets == 6 * 4 * 3 * 5 and "f" in mesh.field_names
    lo, hi = np.array([-0.1, 0.2, 0.05]), np.array([-0.1 + 1.0, 0.2 + 1.5, 0.05 + 1.0])
    assert np.allclose(mesh.points.min(0), lo) and np.allclose(mesh.points.max(0), hi)
    inside = rng.uniform(lo, hi, (200, 3))
    check_linear(mesh, inside)


@pytest.mark.parametrize("kind", ["vts", "vtr", "pvtu", "vtk"])
def test_structured_rectilinear_parallel_and_legacy_files(tmp_path, rng, kind):
    if kind == "vtr":
        data = vtk.vtkRectilinearGrid()
        data.SetDimensions(4, 3, 5)
        for axis, count in zip(("X", "Y", "Z"), (4, 3, 5)):
            spacing = np.cumsum(rng.uniform(0.5, 1.5, count))   # uneven, as rectilinear grids are
            getattr(data, f"Set{axis}Coordinates")(numpy_to_vtk((spacing - spacing[0]) / (spacing[-1] - spacing[0]),
                                                                deep=True))
        data = with_linear_field(data)
        path = write(vtk.vtkXMLRectilinearGridWriter(), data, tmp_path / "grid.vtr")
    else:
        data = structured()
        if kind == "vts":
            path = write(vtk.vtkXMLStructuredGridWriter(), data, tmp_path / "grid.vts")
        elif kind == "vtk":   # legacy STRUCTURED_GRID, which meshio does not read
            path = write(vtk.vtkStructuredGridWriter(), data, tmp_path / "grid.vtk")
        else:
            to_tets = vtk.vtkDataSetTriangleFilter()
            to_tets.SetInputData(data)
            to_tets.Update()
            writer = vtk.vtkXMLPUnstructuredGridWriter()
            path = write(writer, to_tets.GetOutput(), tmp_path / "grid.pvtu", SetNumberOfPieces=1)
    mesh = tetvol.load(path)
    inside = rng.uniform(0.2, 0.8, (200, 3)) * [1.0, 1.0, 0.9]
    if kind != "vtr":   # the warped grid: sample where every warp keeps the point inside
        inside = inside * 0.8 + 0.1
    check_linear(mesh, inside)


def test_multi_block_files_join_where_points_coincide(tmp_path, rng):
    blocks = vtk.vtkMultiBlockDataSet()
    for b in range(2):
        grid = vtk.vtkStructuredGrid()
        grid.SetDimensions(3, 3, 3)
        points = vtk.vtkPoints()
        for k in range(3):
            for j in range(3):
                for i in range(3):
                    points.InsertNextPoint(0.5 * i / 2 + 0.5 * b, j / 2, k / 2)   # the blocks share x = 0.5
        grid.SetPoints(points)
        blocks.SetBlock(b, with_linear_field(grid))
    path = write(vtk.vtkXMLMultiBlockDataWriter(), blocks, tmp_path / "blocks.vtm")
    mesh = tetvol.load(path)
    assert mesh.report.used_points == 5 * 3 * 3       # the shared face's 9 points once
    assert mesh.report.components == 1 and mesh.report.hanging_faces == 0   # one conforming mesh
    assert any("joined 2 blocks" in note for note in mesh.report.notes)
    check_linear(mesh, rng.uniform(0.05, 0.95, (200, 3)))


@pytest.mark.parametrize("cell", ["hexahedron20", "wedge15", "lz4", "string field data"])
def test_vtu_files_meshio_cannot_read(tmp_path, rng, cell):
    """meshio fails on these; VTK's reader takes them, and the report says so."""
    grid = vtk.vtkUnstructuredGrid()
    points = vtk.vtkPoints()
    if cell in ("hexahedron20", "lz4", "string field data"):
        corners = [(0, 0, 0), (1, 0, 0), (1, 1, 0), (0, 1, 0), (0, 0, 1), (1, 0, 1), (1, 1, 1), (0, 1, 1)]
        edges = [(0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7)]
        kind, cell_type = vtk.vtkQuadraticHexahedron(), vtk.VTK_QUADRATIC_HEXAHEDRON
    else:
        corners = [(0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1), (1, 0, 1), (0, 1, 1)]
        edges = [(0, 1), (1, 2), (2, 0), (3, 4), (4, 5), (5, 3), (0, 3), (1, 4), (2, 5)]
        kind, cell_type = vtk.vtkQuadraticWedge(), vtk.VTK_QUADRATIC_WEDGE
    nodes = [np.array(c, float) for c in corners] + [0.5 * (np.array(corners[a]) + np.array(corners[b]))
                                                      for a, b in edges]
    for p in nodes:
        points.InsertNextPoint(*p)
    grid.SetPoints(points)
    ids = kind.GetPointIds()
    for i in range(len(nodes)):
        ids.SetId(i, i)
    grid.InsertNextCell(cell_type, ids)
    with_linear_field(grid)
    setup = {"SetDataModeToAscii": ()} if cell == "wedge15" else {}
    if cell == "lz4":
        setup = {"SetCompressorTypeToLZ4": ()}
    if cell == "string field data":
        names = vtk.vtkStringArray()
        names.SetName("Title")
        names.InsertNextValue("a crushed can")
        grid.GetFieldData().AddArray(names)
    path = write(vtk.vtkXMLUnstructuredGridWriter(), grid, tmp_path / "cell.vtu", **setup)
    mesh = tetvol.load(path)
    assert any("read by VTK's reader" in note for note in mesh.report.notes), mesh.report.notes
    inside = rng.uniform(0.05, 0.95, (300, 3))
    if cell == "wedge15":
        inside = inside[inside[:, 0] + inside[:, 1] < 0.95]
    check_linear(mesh, inside)


def test_without_vtk_the_error_names_the_way_around(tmp_path, monkeypatch):
    image = vtk.vtkImageData()
    image.SetDimensions(2, 2, 2)
    with_linear_field(image)
    path = write(vtk.vtkXMLImageDataWriter(), image, tmp_path / "grid.vti")
    monkeypatch.setattr(tetvol.vtk_files, "available", lambda: False)
    with pytest.raises(errors.FileFormatError, match=r"grid\.vti: \.vti files are read by VTK's own readers: "
                                                     r"pip install tetvol\[vtk\]"):
        tetvol.load(path)


def test_a_file_vtk_cannot_read_names_both_readers(tmp_path):
    path = tmp_path / "broken.vtu"
    path.write_text("<VTKFile type='UnstructuredGrid'><nonsense/></VTKFile>")
    with pytest.raises(errors.FileFormatError, match=r"broken\.vtu: .*VTK's reader: .*broken\.vtu"):
        tetvol.load(path)


def test_a_reader_that_crashes_is_an_error_not_the_end_of_the_process(tmp_path, monkeypatch):
    """VTK's readers can abort on a corrupted file (the byte-flip fuzzing found one); they run in a
    child process, so that is an error naming the file and the signal."""
    import sys
    path = write(vtk.vtkXMLStructuredGridWriter(), structured(), tmp_path / "grid.vts")
    monkeypatch.setattr(tetvol.vtk_files, "_child_command",
                        lambda path, out, mask=False: [sys.executable, "-c", "import os; os.abort()"])
    with pytest.raises(errors.FileFormatError, match=r"grid\.vts: VTK's reader failed on it \(stopped by signal 6"):
        tetvol.load(path)


def surface(rng):
    """Random triangles and a line: polygon data, no volume cells."""
    data = vtk.vtkPolyData()
    points = vtk.vtkPoints()
    for p in rng.uniform(0.0, 1.0, (6, 3)):
        points.InsertNextPoint(*p)
    data.SetPoints(points)
    cells = vtk.vtkCellArray()
    for triangle in ((0, 1, 2), (2, 3, 4), (1, 4, 5)):
        cells.InsertNextCell(3, triangle)
    data.SetPolys(cells)
    return with_linear_field(data)


def test_surface_files_say_so_in_one_line(tmp_path, rng):
    """Legacy POLYDATA .vtk (which meshio refuses), .vtp, surface-only blocks of a .vtm and a .vtu of
    triangles: each a NoVolumeCellsError of one line naming the file and what it holds, without
    meshio's refusal or VTK's chatter."""
    paths = [write(vtk.vtkPolyDataWriter(), surface(rng), tmp_path / "legacy.vtk"),
             write(vtk.vtkXMLPolyDataWriter(), surface(rng), tmp_path / "surface.vtp")]
    blocks = vtk.vtkMultiBlockDataSet()
    blocks.SetNumberOfBlocks(1)
    blocks.SetBlock(0, surface(rng))
    paths.append(write(vtk.vtkXMLMultiBlockDataWriter(), blocks, tmp_path / "blocks.vtm"))
    append = vtk.vtkAppendFilter()
    append.AddInputData(surface(rng))
    append.Update()
    paths.append(write(vtk.vtkXMLUnstructuredGridWriter(), append.GetOutput(), tmp_path / "triangles.vtu"))
    for path in paths:
        with pytest.raises(errors.NoVolumeCellsError) as caught:
            tetvol.load(path)
        message = str(caught.value)
        assert message.startswith(str(path)) and "volume cells" in message, message
        assert "\n" not in message and "meshio" not in message and "VTK said" not in message, message


def test_vtk_messages_are_vtks_own_and_amr_files_name_the_way_around(tmp_path):
    """What VTK prints reaches an error without terminal colours or Python's own warnings; an AMR
    file (image blocks at several levels) is refused naming the kind and how to resample it."""
    broken = tmp_path / "broken.vts"
    broken.write_text("<VTKFile type='StructuredGrid'><nonsense/></VTKFile>")
    with pytest.raises(errors.FileFormatError) as caught:
        tetvol.load(broken)
    assert "\x1b" not in str(caught.value) and "RuntimeWarning" not in str(caught.value), str(caught.value)
    amr = tmp_path / "levels.vtm"
    amr.write_text('<?xml version="1.0"?>\n<VTKFile type="vtkOverlappingAMR" version="1.1">'
                   '<vtkOverlappingAMR origin="0 0 0" grid_description="XYZ"></vtkOverlappingAMR></VTKFile>')
    with pytest.raises(errors.FileFormatError, match=r"levels\.vtm: an AMR dataset \(vtkOverlappingAMR.*Resample To "
                                                     r"Image"):
        tetvol.load(amr)


def test_image_data_with_cell_values_renders_its_cells(tmp_path, rng):
    """Image data whose values are on its cells (an AMR block, a simulation's output) loads as tets
    carrying each cell's value, constant in the cell: probing anywhere in a cell gives its value."""
    image = vtk.vtkImageData()
    image.SetDimensions(5, 4, 3)
    image.SetSpacing(0.5, 0.25, 1.0)
    image.SetOrigin(1.0, -1.0, 0.5)
    values = rng.uniform(0.0, 2.0, 4 * 3 * 2)
    array = numpy_to_vtk(values, deep=True)
    array.SetName("phi")
    image.GetCellData().AddArray(array)
    mesh = tetvol.load(write(vtk.vtkXMLImageDataWriter(), image, tmp_path / "cells.vti"))
    assert mesh.cell_field_names == ["phi"] and mesh.num_tets % 24 == 0
    cell = rng.integers(0, [4, 3, 2], (100, 3))
    inside = np.array([1.0, -1.0, 0.5]) + (cell + rng.uniform(0.1, 0.9, (100, 3))) * [0.5, 0.25, 1.0]
    expected = values[cell[:, 0] + 4 * (cell[:, 1] + 3 * cell[:, 2])]
    assert np.allclose(mesh.probe(inside, "phi"), expected)


def test_masking_through_vtks_readers(tmp_path, rng):
    """nonfinite="mask" through VTK's readers: a structured grid's array with NaN is kept and the
    tets around the bad points are left out; image data keeps its grid with the cells around a bad
    node left out; without the option such arrays are skipped."""
    grid = structured(6, 5, 4)
    values = rng.normal(size=grid.GetNumberOfPoints())
    values[[3, 40]] = np.nan
    add_point_array(grid, "holes", values)
    path = write(vtk.vtkXMLStructuredGridWriter(), grid, tmp_path / "holes.vts")
    assert "holes" not in tetvol.load(path).field_names
    masked = tetvol.load(path, nonfinite="mask")
    whole = tetvol.load(path)
    assert "holes" in masked.field_names and 0 < masked.num_tets < whole.num_tets
    assert np.isfinite(masked.field_values("holes")).all()
    assert any(note.startswith("masked where 'holes'") for note in masked.report.notes)
    image = vtk.vtkImageData()
    image.SetDimensions(6, 5, 4)
    with_linear_field(image)
    node = rng.normal(size=6 * 5 * 4)
    node[17] = np.inf
    add_point_array(image, "g", node)
    path = write(vtk.vtkXMLImageDataWriter(), image, tmp_path / "holes.vti")
    masked = tetvol.load(path, nonfinite="mask")
    full = tetvol.load(path)
    assert "g" in masked.field_names and "g" not in full.field_names
    assert masked.report.notes and any("cells around them are left out" in n for n in masked.report.notes)
    assert masked.num_tets < full.num_tets


def test_legacy_names_with_any_characters_read_as_vtk_reads_them(tmp_path, rng):
    """Random array names with spaces and punctuation, written by VTK's legacy writer (which escapes
    them as %XX) and read back by tetvol's meshio path: each named as VTK's own reader names it."""
    alphabet = list("abcXYZ019 _-%().,#:/")
    for trial in range(8):
        names = set()
        while len(names) < 3:
            name = "".join(rng.choice(alphabet, int(rng.integers(1, 12))))
            if name.strip() and ":" not in name:   # (tetvol's own "name:i" syntax for components)
                names.add(name)
        grid = vtk.vtkUnstructuredGrid()
        points = vtk.vtkPoints()
        for p in ((0, 0, 0), (1, 0, 0), (0, 1, 0), (0, 0, 1)):
            points.InsertNextPoint(*p)
        grid.SetPoints(points)
        grid.InsertNextCell(vtk.VTK_TETRA, 4, [0, 1, 2, 3])
        for name in sorted(names):
            add_point_array(grid, name, rng.normal(size=4))
        path = write(vtk.vtkUnstructuredGridWriter(), grid, tmp_path / f"names{trial}.vtk")
        reader = vtk.vtkUnstructuredGridReader()
        reader.SetFileName(str(path))
        reader.ReadAllScalarsOn()
        reader.Update()
        data = reader.GetOutput().GetPointData()
        as_vtk_reads = {data.GetArrayName(i) for i in range(data.GetNumberOfArrays())}
        assert as_vtk_reads == names
        assert set(tetvol.load(path).field_names) == names, (names, tetvol.load(path).field_names)
