# SPDX-License-Identifier: GPL-3.0-or-later
"""Time series of meshes: .pvd collections, numbered runs, glob patterns and lists, loaded lazily."""
import numpy as np
import pytest

import tetvol
from tetvol import errors

POINTS = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float)
TETS = np.array([[0, 1, 2, 3]])


def write_steps(folder, name="flow_{:04d}.npz", steps=(3, 1, 2, 10)):
    paths = {}
    for step in steps:
        path = folder / name.format(step)
        tetvol.save(tetvol.TetMesh(POINTS, TETS, {"v": np.full(4, float(step))}), path)
        paths[step] = path
    return paths


def test01_a_numbered_run_in_number_order(tmp_path):
    paths = write_steps(tmp_path)
    (tmp_path / "flow_0002.txt").write_text("not a step")  # another suffix: not in the run
    (tmp_path / "other_0004.npz").write_bytes(paths[1].read_bytes())  # another name: not in the run
    series = tetvol.load_series(paths[2])
    assert len(series) == 4 and series.times == (1.0, 2.0, 3.0, 10.0)
    assert [p.name for p in series.paths] == ["flow_0001.npz", "flow_0002.npz", "flow_0003.npz", "flow_0010.npz"]
    assert series[3].point_data["v"][0] == 10.0 and series[-4].point_data["v"][0] == 1.0
    assert series.step_at(0.5) == 0 and series.step_at(2.5) == 1 and series.step_at(99) == 3
    assert series.at(3.0).point_data["v"][0] == 3.0
    assert series[1] is series[1]  # kept
    series[0], series[2], series[3]
    assert len(series._cache) == 2  # only the last two stay
    with pytest.raises(errors.InvalidArgumentError, match="out of range: the series has 4 steps"):
        series[4]


def test02_glob_list_and_pvd(tmp_path):
    paths = write_steps(tmp_path)
    assert tetvol.load_series(str(tmp_path / "flow_*.npz")).times == (1.0, 2.0, 3.0, 10.0)
    listed = tetvol.load_series([paths[10], paths[1]])
    assert listed.times == (0.0, 1.0) and listed[0].point_data["v"][0] == 10.0
    (tmp_path / "run.pvd").write_text(
        '<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1"><Collection>\n'
        '<DataSet timestep="0.5" part="0" file="flow_0003.npz"/>\n'
        '<DataSet timestep="0.25" part="0" file="flow_0010.npz"/>\n</Collection></VTKFile>\n')
    series = tetvol.load_series(tmp_path / "run.pvd")
    assert series.times == (0.25, 0.5) and series[0].point_data["v"][0] == 10.0


@pytest.mark.parametrize("text, message", [
    ("<VTKFile", "not a readable .pvd"),
    ('<VTKFile type="UnstructuredGrid"/>', "not a ParaView collection"),
    ('<VTKFile type="Collection"><Collection/></VTKFile>', "lists no DataSet"),
    ('<VTKFile type="Collection"><Collection><DataSet timestep="1"/></Collection></VTKFile>', "DataSet 0 names no file"),
    ('<VTKFile type="Collection"><Collection><DataSet timestep="x" file="flow_0001.npz"/></Collection></VTKFile>',
     "timestep 'x' is not a number"),
    ('<VTKFile type="Collection"><Collection><DataSet timestep="1" file="gone.vtu"/></Collection></VTKFile>',
     r"gone\.vtu: no such file \(DataSet 0 of bad\.pvd\)"),
])
def test03_bad_collections_say_what_is_wrong(tmp_path, text, message):
    write_steps(tmp_path, steps=(1, 2))
    (tmp_path / "bad.pvd").write_text(text)
    with pytest.raises(errors.FileFormatError, match=message):
        tetvol.load_series(tmp_path / "bad.pvd")


def test04_bad_sources(tmp_path):
    paths = write_steps(tmp_path, name="flow_{}.npz", steps=(1, 2))
    (tmp_path / "flow_01.npz").write_bytes(paths[1].read_bytes())
    with pytest.raises(errors.FileFormatError, match="has step 1 twice"):
        tetvol.load_series(paths[2])
    plain = tmp_path / "plain.npz"
    plain.write_bytes(paths[1].read_bytes())
    with pytest.raises(errors.FileFormatError, match="its name has no step number"):
        tetvol.load_series(plain)
    with pytest.raises(errors.FileFormatError, match="no files match"):
        tetvol.load_series(str(tmp_path / "none_*.vtu"))
    with pytest.raises(errors.InvalidArgumentError, match="cell_data: expected 'cells' or 'points'"):
        tetvol.load_series(paths[1], cell_data="nope")
    with pytest.raises(errors.InvalidArgumentError, match="keep: expected a positive integer"):
        tetvol.load_series(paths[1], keep=0)


def split_by_plane(mesh, rng):
    """The tets of ``mesh`` in two pieces at a random plane, each with only the points it uses (as
    a parallel run's pieces: they share the points on the cut)."""
    centres = mesh.points[mesh.tets].mean(axis=1)
    normal = rng.normal(size=3)
    side = centres @ normal < np.median(centres @ normal)
    pieces = []
    for keep in (side, ~side):
        tets = mesh.tets[keep]
        used = np.unique(tets)
        remap = np.full(mesh.num_points, -1)
        remap[used] = np.arange(len(used))
        pieces.append((mesh.points[used], remap[tets], {n: mesh.field_values(n)[used] for n in mesh.field_names},
                       {n: mesh.cell_data[n][keep] for n in mesh.cell_field_names}))
    return pieces


def test05_the_parts_of_a_pvd_step_join_into_one_mesh(tmp_path):
    """A step of two parts (random cuts of random grids, written as .vtu) is one mesh: the parts'
    shared points merged (the cut is no boundary), the fields every part has kept with the whole
    mesh's values at random points; a field one part lacks is left out with a note."""
    meshio = pytest.importorskip("meshio")
    rng = np.random.default_rng(12)
    for trial in range(4):
        n = int(rng.integers(4, 9))
        x = np.linspace(0.0, 1.0, n)
        X, Y, Z = np.meshgrid(x, x, x, indexing="ij")
        whole = tetvol.from_grid(np.sin(3 * X + rng.normal()) + Y * Z, np.diag([1.0 / (n - 1)] * 3 + [1.0]),
                                 field="f")
        entries = []
        for part, (points, tets, fields, _) in enumerate(split_by_plane(whole, rng)):
            if part == 1:
                fields["only_here"] = np.zeros(len(points))
            meshio.write(tmp_path / f"t{trial}_{part}.vtu", meshio.Mesh(points, [("tetra", tets)], point_data=fields))
            entries.append(f'<DataSet timestep="{trial}" part="{part}" file="t{trial}_{part}.vtu"/>')
        (tmp_path / f"s{trial}.pvd").write_text('<VTKFile type="Collection"><Collection>' + "".join(entries)
                                                + "</Collection></VTKFile>")
        series = tetvol.load_series(tmp_path / f"s{trial}.pvd")
        assert len(series) == 1 and isinstance(series.paths[0], tuple)
        joined = series[0]
        assert joined.num_tets == whole.num_tets and joined.field_names == ["f"]
        assert joined.report.boundary_faces == whole.report.boundary_faces and joined.report.components == 1
        assert any("left out only_here" in note for note in joined.report.notes)
        probe = rng.uniform(0.05, 0.95, (200, 3))
        assert np.allclose(joined.probe(probe, "f"), whole.probe(probe, "f"), atol=1e-12)


def test06_a_step_of_surfaces_says_so(tmp_path):
    """Parts without volume cells are left out of a step with a note; a step of none is one error."""
    meshio = pytest.importorskip("meshio")
    tetvol.save(tetvol.TetMesh(POINTS, TETS, {"v": np.zeros(4)}), tmp_path / "volume.vtu")
    meshio.write(tmp_path / "surface.vtu", meshio.Mesh(POINTS, [("triangle", np.array([[0, 1, 2]]))]))
    (tmp_path / "s.pvd").write_text('<VTKFile type="Collection"><Collection>'
                                    '<DataSet timestep="0" part="0" file="volume.vtu"/>'
                                    '<DataSet timestep="0" part="1" file="surface.vtu"/>'
                                    '<DataSet timestep="1" part="0" file="surface.vtu"/>'
                                    '<DataSet timestep="1" part="1" file="surface.vtu"/></Collection></VTKFile>')
    series = tetvol.load_series(tmp_path / "s.pvd")
    assert series[0].num_tets == 1
    assert any("left out part surface.vtu" in note for note in series[0].report.notes)
    with pytest.raises(errors.NoVolumeCellsError, match="none of the step's 2 parts"):
        series[1]
