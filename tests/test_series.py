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
    ('<VTKFile type="Collection"><Collection><DataSet timestep="1" part="0" file="flow_0001.npz"/>'
     '<DataSet timestep="1" part="1" file="flow_0002.npz"/></Collection></VTKFile>', "a second part at timestep 1"),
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
