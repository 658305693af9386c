# SPDX-License-Identifier: GPL-3.0-or-later
"""Hostile input and misuse: every bad argument or file gets a tetvol error that names the culprit,
and the command line prints one line for it (issue 11)."""
import json
import math
import os
import re
import struct
import subprocess
import sys
import threading
import zipfile

import meshio
import numpy as np
import pytest

import tetvol
from tetvol import errors

POINTS = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]], dtype=float)
TETS = np.array([[0, 1, 2, 3], [1, 2, 3, 4]])
CAMERA = {"projection": "perspective", "eye": [2.0, -2.0, 2.0], "target": [0.3, 0.3, 0.3], "up": [0, 0, 1],
          "fov_y": 40}
TF = {"points": [[0, 0.2, 0.3, 1.0, 0.5], [1, 1.0, 0.5, 0.2, 3.0]]}


@pytest.fixture
def mesh():
    return tetvol.TetMesh(POINTS, TETS, {"value": POINTS[:, 0]})


@pytest.fixture
def npz(tmp_path, mesh):
    """A valid .npz of three members (points, tets, value), written as tetvol.save writes it."""
    path = tmp_path / "mesh.npz"
    tetvol.save(mesh, path)
    return path


def zip_members(path):
    with zipfile.ZipFile(path) as archive:
        return {info.filename: info for info in archive.infolist()}


# --- .npz damage ---------------------------------------------------------------------------------

def member_data_offset(path, name):
    """Offset of the first compressed byte of member ``name``."""
    info = zip_members(path)[name]
    raw = path.read_bytes()
    name_len, extra_len = struct.unpack_from("<HH", raw, info.header_offset + 26)
    return info.header_offset + 30 + name_len + extra_len


@pytest.mark.parametrize("member", ["points.npy", "tets.npy", "value.npy"])
def test01_npz_member_failing_its_crc_is_named(npz, member):
    raw = bytearray(npz.read_bytes())
    at = member_data_offset(npz, member) + zip_members(npz)[member].compress_size // 2
    raw[at] ^= 0x10
    npz.write_bytes(raw)
    with pytest.raises(errors.FileFormatError, match=rf"mesh\.npz: member '{member}' is damaged"):
        tetvol.load(npz)


@pytest.mark.parametrize("member", ["points.npy", "value.npy"])
def test02_npz_member_shorter_than_its_header_is_named(tmp_path, member):
    path = tmp_path / "short.npz"
    arrays = {"points": POINTS, "tets": TETS, "value": POINTS[:, 0]}
    with zipfile.ZipFile(path, "w") as archive:
        for name, array in arrays.items():
            with archive.open(name + ".npy", "w") as handle:
                np.lib.format.write_array(handle, np.asarray(array))
        # Stored members whose data ends early: the CRC is right for the bytes there.
    raw = {}
    with zipfile.ZipFile(path) as archive:
        for info in archive.infolist():
            raw[info.filename] = archive.read(info)
    raw[member] = raw[member][:-8]
    with zipfile.ZipFile(path, "w") as archive:
        for name, data in raw.items():
            archive.writestr(name, data)
    with pytest.raises(errors.FileFormatError, match=rf"short\.npz: member '{member}': header promises"):
        tetvol.load(path)


@pytest.mark.parametrize("cut", [0.2, 0.5, 0.9, 0.999])
def test03_truncated_npz_is_named(npz, cut):
    raw = npz.read_bytes()
    npz.write_bytes(raw[:int(len(raw) * cut)])
    with pytest.raises(errors.FileFormatError, match=r"mesh\.npz: "):
        tetvol.load(npz)


def test04_npz_directory_that_hides_a_member_is_an_error(npz):
    """Two flipped bytes (the comment length of the second directory entry) swallow the third entry;
    zipfile then lists two members, and the field would be gone without a word."""
    raw = bytearray(npz.read_bytes())
    directory = raw.rfind(b"PK\x05\x06")
    start = struct.unpack_from("<I", raw, directory + 16)[0]
    first = start + 46 + sum(struct.unpack_from("<HHH", raw, start + 28))
    second_end = first + 46 + sum(struct.unpack_from("<HHH", raw, first + 28))
    struct.pack_into("<H", raw, first + 32, directory - second_end)
    npz.write_bytes(raw)
    with zipfile.ZipFile(npz) as archive:
        assert len(archive.infolist()) == 2  # what np.load would have used
    with pytest.raises(errors.FileFormatError, match=r"mesh\.npz: the zip directory declares 3 members but lists 2"):
        tetvol.load(npz)


@pytest.mark.parametrize("arrays, message", [
    ({"points": POINTS}, "missing array 'tets'"),
    ({"tets": TETS}, "missing array 'points'"),
    ({"points": POINTS[:, :2], "tets": TETS}, r"member 'points\.npy' has shape \(5, 2\)"),
    ({"points": POINTS, "tets": TETS.astype(float)}, r"member 'tets\.npy' is float64"),
    ({"points": POINTS, "tets": TETS, "value": np.zeros(3)}, r"arrays \['value'\] are not one value per point"),
    ({"points": POINTS, "tets": TETS, "name": np.array(["a"] * 5)}, r"member 'name\.npy': expected numbers"),
    ({"points": POINTS, "tets": TETS, "value": np.zeros(5, complex)}, r"member 'value\.npy': expected numbers"),
])
def test05_npz_members_of_the_wrong_kind_are_named(tmp_path, arrays, message):
    path = tmp_path / "m.npz"
    np.savez(path, **arrays)
    with pytest.raises(errors.FileFormatError, match=message):
        tetvol.load(path)


@pytest.mark.filterwarnings("ignore:Duplicate name")
def test06_npz_with_a_pickle_or_a_foreign_member_is_refused(tmp_path):
    pickled = tmp_path / "pickled.npz"
    np.savez(pickled, points=POINTS, tets=TETS, value=np.array([{}] * 5, dtype=object))
    with pytest.raises(errors.FileFormatError, match=r"member 'value\.npy': expected numbers, got dtype object"):
        tetvol.load(pickled)
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, points=POINTS, tets=TETS)
    with zipfile.ZipFile(foreign, "a") as archive:
        archive.writestr("readme.txt", "hello")
        archive.writestr("points.npy", b"again")
    with pytest.raises(errors.FileFormatError, match=r"foreign\.npz: member '(points\.npy' appears more than once|"
                                                     r"readme\.txt' is not a \.npy array)"):
        tetvol.load(foreign)


def test07_npz_values_a_mesh_rejects_name_the_file(tmp_path):
    path = tmp_path / "nan.npz"
    np.savez(path, points=POINTS, tets=TETS, value=np.array([0, 1, np.nan, 3, 4.0]))
    with pytest.raises(errors.NonFiniteError, match=r"nan\.npz: point_data\['value'\]\[2\] = nan is not finite"):
        tetvol.load(path)


# --- Camera ----------------------------------------------------------------------------------------

@pytest.mark.parametrize("kwargs, message", [
    (dict(fov_y_deg="abc"), r"camera fov_y: expected a number, got 'abc'"),
    (dict(fov_y_deg=[40]), r"camera fov_y: expected a number, got \[40\]"),
    (dict(fov_y_deg=True), "camera fov_y: expected a number, got True"),
    (dict(fov_y_deg=None), "camera fov_y: a perspective camera needs one"),
    (dict(fov_y_deg=math.nan), r"camera fov_y must be in \(0, 180\)"),
    (dict(fov_y_deg=10 ** 400), "camera fov_y: .* is too large"),
    (dict(eye="abc"), "camera eye: expected 3 finite numbers"),
    (dict(eye=[1, 2]), "camera eye: expected 3 finite numbers"),
    (dict(eye=["1", "2", "3"]), "camera eye: expected 3 finite numbers"),
    (dict(eye=[True, 0, 0]), "camera eye: expected 3 finite numbers"),
    (dict(eye=[[1, 2], [3]]), "camera eye: expected 3 finite numbers"),
    (dict(target=[math.nan, 0, 0]), "camera target: expected 3 finite numbers"),
    (dict(target={"x": 1}), "camera target: expected 3 finite numbers"),
    (dict(eye=[1e308, 0, 0], target=[-1e308, 0, 0]), "eye and target are too far apart"),
    (dict(up=None), "camera up: expected 3 finite numbers"),
    (dict(up=[0, 0, 0]), "camera up: must not be the zero vector"),
    (dict(near="abc"), "camera near: expected a number, got 'abc'"),
    (dict(near=math.nan), "camera near: nan is not finite"),
    (dict(near=-1.0), "0 <= near < far"),
    (dict(far=None), "camera far: expected a number, got None"),
    (dict(far="10"), "camera far: expected a number, got '10'"),
    (dict(near=2.0, far=1.0), "0 <= near < far"),
    (dict(shift=5), "camera shift: expected 2 finite numbers"),
    (dict(shift=(1, 2, 3)), "camera shift: expected 2 finite numbers"),
    (dict(shift="ab"), "camera shift: expected 2 finite numbers"),
    (dict(shift=(math.inf, 0)), "camera shift: expected 2 finite numbers"),
    (dict(height=1.0), "camera height: only an orthographic camera has one"),
])
def test08_camera_arguments_are_named(kwargs, message):
    args = dict(eye=[0, 0, 5], target=[0, 0, 0], up=[0, 1, 0], fov_y_deg=40)
    args.update(kwargs)
    with pytest.raises(errors.InvalidArgumentError, match=message):
        tetvol.Camera.perspective(**args)


@pytest.mark.parametrize("height, message", [
    ("abc", "camera height: expected a number, got 'abc'"),
    ([], r"camera height: expected a number, got \[\]"),
    (0.0, "camera height must be a positive number"),
    (math.inf, "camera height must be a positive number"),
])
def test09_orthographic_height_is_named(height, message):
    with pytest.raises(errors.InvalidArgumentError, match=message):
        tetvol.Camera.orthographic([0, 0, 5], [0, 0, 0], [0, 1, 0], height)


@pytest.mark.parametrize("change, message", [
    ({"fov_y": [40]}, r"camera fov_y: expected a number, got \[40\]"),
    ({"fov_y": "40"}, "camera fov_y: expected a number, got '40'"),
    ({"fov_y": None}, "camera fov_y: a perspective camera needs one"),
    ({"eye": "here"}, "camera eye: expected 3 finite numbers"),
    ({"near": [0]}, "camera near: expected a number"),
    ({"shift": {"x": 0}}, "camera shift: expected 2 finite numbers"),
    ({"fovy": 40}, "camera JSON: unknown key 'fovy'"),
    ({"height": 2.0}, "camera height: only an orthographic camera has one"),
    ({"projection": 5}, "camera JSON: unknown projection 5"),
    ({"projection": ["perspective"]}, r"camera JSON: unknown projection \['perspective'\]"),
])
def test10_camera_json_values_are_named(change, message):
    data = dict(CAMERA, **change)
    with pytest.raises(errors.InvalidArgumentError, match=message):
        tetvol.Camera.from_json(data)
    with pytest.raises(errors.InvalidArgumentError, match=message):
        tetvol.Camera.from_json(json.dumps(data))


# --- JSON files (camera and transfer function) ----------------------------------------------------

@pytest.mark.parametrize("reader", [tetvol.Camera.from_json, tetvol.TransferFunction.from_json])
def test11_json_files_that_are_not_files_or_not_json(tmp_path, reader):
    with pytest.raises(errors.InvalidArgumentError, match=r"missing\.json: no such file"):
        reader(tmp_path / "missing.json")
    with pytest.raises(errors.InvalidArgumentError, match="is a directory, not a regular file"):
        reader(tmp_path)
    binary = tmp_path / "binary.json"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(errors.InvalidArgumentError, match=r"binary\.json: not a UTF-8 text file"):
        reader(binary)
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100000 + "]" * 100000)
    with pytest.raises(errors.InvalidArgumentError, match=r"deep\.json: .*nested too deeply"):
        reader(deep)
    with pytest.raises(errors.InvalidArgumentError, match="expected"):
        reader(json.dumps([1, 2]))


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
@pytest.mark.parametrize("reader", [tetvol.Camera.from_json, tetvol.TransferFunction.from_json, tetvol.load])
def test12_a_fifo_is_named_and_never_opened(tmp_path, reader):
    fifo = tmp_path / "pipe.json"
    os.mkfifo(fifo)
    outcome = []

    def attempt():
        try:
            reader(fifo)
        except errors.TetvolError as error:
            outcome.append(error)

    worker = threading.Thread(target=attempt, daemon=True)  # opening a FIFO would block until a writer comes
    worker.start()
    worker.join(20)
    if worker.is_alive():
        with open(fifo, "w"):  # lets the blocked reader go, so the test fails instead of hanging
            pass
        pytest.fail(f"{reader.__qualname__} blocked on opening a FIFO")
    assert len(outcome) == 1 and "pipe.json: is a FIFO (named pipe), not a regular file" in str(outcome[0])


# --- TransferFunction --------------------------------------------------------------------------------

@pytest.mark.parametrize("points, message", [
    (5, "transfer function points: expected a list, got int 5"),
    (None, "transfer function points: expected a list, got NoneType"),
    ("abc", "transfer function points: expected a list, got str"),
    ({"a": 1}, "transfer function points: expected a list, got dict"),
    ([5], "transfer function point 0: expected \\(value, r, g, b, extinction\\), got 5"),
    (["01234"], "transfer function point 0: expected \\(value, r, g, b, extinction\\), got '01234'"),
    ([[0, 1, 1, 1]], "transfer function point 0: expected 5 numbers"),
    ([[0, 1, 1, 1, 1], ["a", 1, 1, 1, 1]], "transfer function point 1 value: expected a number, got 'a'"),
    ([[0, 1, 1, True, 1]], "transfer function point 0 b: expected a number, got True"),
    ([[0, 1, 1, 1, None]], "transfer function point 0 extinction: expected a number, got None"),
    ([[0, 1, 1, 1, math.inf]], "transfer function point 0 extinction: inf is not finite"),
    ([[0, 1e39, 1, 1, 1]], "transfer function point 0: colour 1e\\+39 must be a number in \\[0, 3e38\\]"),
    ([[0, 1, -1, 1, 1]], "transfer function point 0: colour -1 must be a number in \\[0, 3e38\\]"),
    ([[0, 1, 1, 1, -0.5]], "transfer function point 0: extinction -0.5 must be a number >= 0"),
    ([[0, 1, 1, 1, 10 ** 400]], "transfer function point 0 extinction: .* is too large"),
])
def test13_transfer_function_points_are_named(points, message):
    with pytest.raises(errors.InvalidArgumentError, match=message):
        tetvol.TransferFunction(points)
    with pytest.raises(errors.InvalidArgumentError, match=message):
        tetvol.TransferFunction.from_json({"points": points})


@pytest.mark.parametrize("data, message", [
    ({"points": 5}, "transfer function points: expected a list, got int 5"),
    ({"points": TF["points"], "colours": []}, "transfer function JSON: unknown key 'colours'"),
    ({"pts": TF["points"]}, "transfer function JSON: expected"),
    ([TF["points"]], "transfer function JSON: expected"),
])
def test14_transfer_function_json_is_named(data, message):
    with pytest.raises(errors.InvalidArgumentError, match=message):
        tetvol.TransferFunction.from_json(json.dumps(data) if isinstance(data, dict) else data)


def ramp(x):
    return np.stack([x, x, x, 2 * x], axis=1)


@pytest.mark.parametrize("kwargs, message", [
    (dict(function=None), "fit: function must be callable, got None"),
    (dict(function=lambda x: "abc"), "fit: function must return numbers, got 'abc'"),
    (dict(function=lambda x: [[1, 2], [3]]), "fit: function must return numbers"),
    (dict(lo="abc"), "fit lo: expected a number, got 'abc'"),
    (dict(hi=None), "fit hi: expected a number, got None"),
    (dict(tolerance="0.1"), "fit tolerance: expected a number, got '0.1'"),
    (dict(tolerance=math.nan), "fit: tolerance must be a positive number"),
    (dict(max_points=2.5), "fit max_points: expected an integer, got 2.5"),
    (dict(max_points=True), "fit max_points: expected an integer, got True"),
    (dict(breaks=5), "fit breaks: expected a list, got int 5"),
    (dict(breaks=["a"]), "fit breaks\\[0\\]: expected a number, got 'a'"),
    (dict(jumps=[0.5, None]), "fit jumps\\[1\\]: expected a number, got None"),
])
def test15_fit_arguments_are_named(kwargs, message):
    args = dict(function=ramp, lo=0.0, hi=1.0)
    args.update(kwargs)
    with pytest.raises(errors.InvalidArgumentError, match=message):
        tetvol.TransferFunction.fit(**args)


def test16_fit_passes_the_callers_own_exception_through():
    def broken(x):
        raise ZeroDivisionError("the caller's bug")

    with pytest.raises(ZeroDivisionError, match="the caller's bug"):
        tetvol.TransferFunction.fit(broken, 0.0, 1.0)


def test17_evaluate_names_its_argument():
    tf = tetvol.TransferFunction(TF["points"])
    with pytest.raises(errors.InvalidArgumentError, match="evaluate: expected numbers, got 'abc'"):
        tf.evaluate("abc")


# --- TetMesh and locate --------------------------------------------------------------------------------

@pytest.mark.parametrize("kwargs, message", [
    (dict(point_data=[1, 2, 3, 4, 5]), "point_data: expected a mapping of field names to arrays, got list"),
    (dict(point_data="value"), "point_data: expected a mapping of field names to arrays, got str"),
    (dict(point_data={"a": [[1], [2, 3]]}), r"point_data\['a'\]: expected an array of numbers"),
    (dict(point_data={"a": [None] * 5}), r"point_data\['a'\]: expected numbers, got an array of dtype object"),
    (dict(points=[[0, 0], [1, 2, 3]]), "points: expected an array of numbers, got list"),
    (dict(points="abc"), "points: expected numbers"),
    (dict(tets=[[0, 1, 2], [1, 2, 3, 4]]), "tets: expected an array of numbers, got list"),
    (dict(threads=99999999999), r"threads must be an integer in \[0, 65536\]"),
    (dict(threads=-1), r"threads must be an integer in \[0, 65536\]"),
    (dict(threads=1.5), r"threads must be an integer in \[0, 65536\]"),
    (dict(threads="4"), r"threads must be an integer in \[0, 65536\]"),
    (dict(reorder="no"), "reorder: expected True or False, got 'no'"),
    (dict(point_gradients=[1]), "point_gradients: expected a mapping of field names to arrays, got list"),
    (dict(notes=5), "notes: expected a sequence of strings, got 5"),
    (dict(notes="one note"), "notes: expected a sequence of strings, got 'one note'"),
    (dict(notes=[1]), r"notes: expected a sequence of strings, got \[1\]"),
])
def test18_tet_mesh_arguments_are_named(kwargs, message):
    args = dict(points=POINTS, tets=TETS, point_data={"value": POINTS[:, 0]})
    args.update(kwargs)
    with pytest.raises(errors.InvalidArgumentError, match=message):
        tetvol.TetMesh(**args)


@pytest.mark.parametrize("point", ["abc", None, [math.nan, 0, 0], [0, math.inf, 0], [0.1, 0.1], [[0.1], [0.1, 0.1]],
                                   ["0.1", "0.1", "0.1"]])
def test19_locate_refuses_what_is_not_a_finite_point(mesh, point):
    with pytest.raises(errors.InvalidArgumentError, match="locate point: expected 3 finite numbers"):
        mesh.locate(point)


def test20_locate_threads_and_a_point_that_is_fine(mesh):
    with pytest.raises(errors.InvalidArgumentError, match=r"threads must be an integer in \[0, 65536\]"):
        mesh.locate([0.1, 0.1, 0.1], threads=2 ** 40)
    assert mesh.locate([0.1, 0.1, 0.1]) == 0
    assert mesh.locate(np.array([5.0, 5.0, 5.0])) == -1


# --- save and load: paths, file kinds, the file blamed ---------------------------------------------------

@pytest.mark.parametrize("name, message", [
    ("x.foo", r"x\.foo: cannot write '\.foo' files"),
    ("x", "x: cannot write 'x' files"),
    ("x.stl", r"x\.stl: cannot write '\.stl' files: .*lose the tets or the fields"),
    ("x.inp", r"x\.inp: cannot write '\.inp' files"),
])
def test21_save_refuses_formats_it_cannot_write_without_loss(tmp_path, mesh, name, message):
    path = tmp_path / name
    path.write_text("precious")
    with pytest.raises(errors.InvalidArgumentError, match=message):
        tetvol.save(mesh, path)
    assert path.read_text() == "precious"  # nothing was opened


def test22_save_arguments_and_what_it_writes(tmp_path, mesh):
    with pytest.raises(errors.InvalidArgumentError, match="save: mesh must be a TetMesh, got int"):
        tetvol.save(5, tmp_path / "m.npz")
    with pytest.raises(errors.InvalidArgumentError, match="path: expected a file path, got 5"):
        tetvol.save(mesh, 5)
    for name in ("m.msh", "m.avs", "m.dat"):  # .msh is gmsh (meshio alone would write ANSYS)
        tetvol.save(mesh, tmp_path / name)
        back = tetvol.load(tmp_path / name)
        assert back.num_tets == mesh.num_tets and back.field_names == ["value"]
    assert (tmp_path / "m.msh").read_bytes().startswith(b"$MeshFormat")


def test23_save_xdmf_round_trips_where_h5py_is_installed(tmp_path, mesh):
    pytest.importorskip("h5py")
    tetvol.save(mesh, tmp_path / "m.xdmf")
    back = tetvol.load(tmp_path / "m.xdmf")
    assert back.num_tets == mesh.num_tets and back.field_names == ["value"]


def test24_load_names_what_a_path_is(tmp_path):
    with pytest.raises(errors.InvalidArgumentError, match="path: expected a file path, got 5"):
        tetvol.load(5)
    with pytest.raises(errors.FileFormatError, match="is a directory, not a regular file"):
        tetvol.load(tmp_path)
    with pytest.raises(errors.FileFormatError, match=r"nowhere\.vtu: no such file"):
        tetvol.load(tmp_path / "nowhere.vtu")
    (tmp_path / "file").write_text("x")
    with pytest.raises(errors.FileFormatError, match="no such file; a part of the path is not a directory"):
        tetvol.load(tmp_path / "file" / "mesh.vtu")
    with pytest.raises(errors.InvalidArgumentError, match=r"threads must be an integer in \[0, 65536\]"):
        tetvol.load(tmp_path / "file", threads=-2)


def small_plot3d(tmp_path):
    """A 3x3x2 grid and its solution, big-endian without record markers."""
    dims = (3, 3, 2)
    axes = np.meshgrid(*[np.arange(n, dtype=np.float32) for n in dims], indexing="ij")
    grid = tmp_path / "grid.bin"
    grid.write_bytes(np.array(dims, ">i4").tobytes()
                     + np.stack([a.ravel(order="F") for a in axes]).astype(">f4").tobytes())
    solution = tmp_path / "solution.bin"
    q = np.ones((5, 18), ">f4")
    solution.write_bytes(np.array(dims, ">i4").tobytes() + np.array([0.5, 0, 1e6, 0], ">f4").tobytes() + q.tobytes())
    return grid, solution


def test25_plot3d_errors_blame_the_file_at_fault(tmp_path):
    grid, solution = small_plot3d(tmp_path)
    # Momentum (1, 1, 1) with energy 1: negative pressure, so no Mach number.
    assert tetvol.load(grid, q=solution).field_names == ["density", "momentum", "energy", "velocity_magnitude",
                                                          "pressure", "temperature", "enthalpy",
                                                          "vorticity_magnitude"]
    missing_q = r"^/nonexistent: no such file \(q, the PLOT3D solution file\)$"
    with pytest.raises(errors.FileFormatError, match=missing_q):
        tetvol.load(grid, q="/nonexistent")
    with pytest.raises(errors.FileFormatError, match=missing_q):
        tetvol.load_plot3d(grid, q="/nonexistent")
    with pytest.raises(errors.FileFormatError, match=r"nope\.bin: no such file$"):
        tetvol.load(tmp_path / "nope.bin", q=solution)
    junk = tmp_path / "junk.bin"
    junk.write_bytes(b"\x01" * 30)
    # The solution file is checked before the grid is read: a missing one is not reported as a bad grid.
    for reader in (tetvol.load, tetvol.load_plot3d):
        with pytest.raises(errors.FileFormatError, match=missing_q):
            reader(junk, q="/nonexistent")
    with pytest.raises(errors.FileFormatError, match=r"is a directory, not a regular file \(q, the PLOT3D"):
        tetvol.load(grid, q=tmp_path)
    with pytest.raises(errors.FileFormatError, match=r"junk\.bin: not a PLOT3D grid file"):
        tetvol.load(junk, q=solution)
    raw = bytearray(solution.read_bytes())
    raw[12 + 16 + 4 * 20:12 + 16 + 4 * 21] = np.array([np.nan], ">f4").tobytes()  # x-momentum of point 2
    solution.write_bytes(raw)
    with pytest.raises(errors.NonFiniteError, match=r"solution\.bin: x-momentum\[2\] = nan is not finite"):
        tetvol.load(grid, q=solution)
    npz = tmp_path / "m.npz"
    np.savez(npz, points=POINTS, tets=TETS)
    with pytest.raises(errors.InvalidArgumentError, match=r"m\.npz is a \.npz file, not a PLOT3D grid"):
        tetvol.load(npz, q=grid)


# --- meshio bookkeeping arrays are not fields ------------------------------------------------------------

def test26_gmsh_tags_are_neither_offered_nor_the_default_field(tmp_path):
    path = tmp_path / "tags.msh"
    meshio.Mesh(POINTS, [("tetra", TETS)], point_data={"temperature": POINTS[:, 2]},
                cell_data={"gmsh:physical": [np.array([1, 2])], "gmsh:geometrical": [np.array([1, 1])]}
                ).write(path, file_format="gmsh")
    assert "gmsh:dim_tags" in meshio.read(path).point_data  # meshio does offer it
    mesh = tetvol.load(path)
    assert mesh.field_names == ["temperature"]
    assert mesh.resolve_field(None) == "temperature"
    assert any("'gmsh:dim_tags' (gmsh bookkeeping" in note for note in mesh.report.notes)


@pytest.mark.parametrize("name, values, kept", [
    ("vtkOriginalPointIds", np.arange(5), False),
    ("vtkGhostType", np.zeros(5, np.uint8), False),
    ("vtkValidPointMask", np.ones(5, np.int8), False),
    ("GlobalNodeId", np.arange(5), False),
    ("PedigreeIds", np.arange(5), False),
    ("medit:ref", np.ones(5, int), False),
    ("pair", np.ones((5, 2), int), False),
    ("label", np.array([0, 1, 1, 2, 2]), True),  # one integer per point is data (a label volume)
    ("GlobalNodeId", np.linspace(0, 1, 5), True),  # not integers: not ids
    ("velocity", np.ones((5, 3)), True),
    ("huge", np.full((5, 3), 1.5e308), False),  # finite components, a magnitude beyond float64
])
def test27_bookkeeping_arrays_are_skipped_by_what_they_are(tmp_path, name, values, kept):
    path = tmp_path / "m.vtu"
    meshio.Mesh(POINTS, [("tetra", TETS)], point_data={name: values, "density": POINTS[:, 0]}).write(path)
    mesh = tetvol.load(path)
    assert (name in mesh.field_names) == kept
    assert kept or any(f"'{name}'" in note and "skipped" in note for note in mesh.report.notes)


def test28_medit_refs_are_skipped(tmp_path):
    path = tmp_path / "m.mesh"
    meshio.Mesh(POINTS, [("tetra", TETS)], point_data={"medit:ref": np.arange(5)}).write(path)
    mesh = tetvol.load(path)
    assert mesh.field_names == [] and mesh.cell_field_names == []  # medit:ref cell data is bookkeeping too
    with pytest.raises(errors.InvalidArgumentError, match="no point or cell data"):
        mesh.resolve_field(None)


def test29_meshio_cell_blocks_are_named(tmp_path):
    path = tmp_path / "bad.vtu"
    meshio.Mesh(POINTS, [("tetra", TETS), ("hexahedron", np.array([[0, 1, 2, 3, 4, 0, 1, 9]]))]).write(path)
    with pytest.raises(errors.IndexOutOfRangeError, match=r"bad\.vtu: cell block 1 \(hexahedron\): .*refers to point 9"):
        tetvol.load(path)


# --- the command line --------------------------------------------------------------------------------------

def run_cli(*args, cwd, env=None):
    return subprocess.run([sys.executable, "-m", "tetvol", *map(str, args)], capture_output=True, text=True, cwd=cwd,
                          timeout=120, env=env)


@pytest.fixture
def scene(tmp_path, npz):
    (tmp_path / "tf.json").write_text(json.dumps(TF))
    (tmp_path / "camera.json").write_text(json.dumps(CAMERA))
    return tmp_path


def render_args(**change):
    args = {"mesh": "mesh.npz", "--camera": "camera.json", "--tf": "tf.json", "--size": "8x8", "--out": "o.png"}
    args.update(change)
    out = ["render", args.pop("mesh")]
    for key, value in args.items():
        out += [key, value]
    return out


def write(path, content):
    path.write_bytes(content) if isinstance(content, bytes) else path.write_text(content)
    return path.name


def damaged_npz(path):
    raw = bytearray(path.read_bytes())
    raw[member_data_offset(path, "tets.npy") + 4] ^= 0xFF
    return bytes(raw)


@pytest.mark.parametrize("setup, message", [
    (lambda d: render_args(**{"--camera": write(d / "c.json", json.dumps(dict(CAMERA, fov_y=[40])))}),
     r"tetvol: camera fov_y: expected a number, got \[40\]"),
    (lambda d: render_args(**{"--tf": write(d / "t.json", '{"points": 5}')}),
     "tetvol: transfer function points: expected a list, got int 5"),
    (lambda d: render_args(**{"--tf": write(d / "t.json", b"\x89PNG\r\n")}), r"t\.json: not a UTF-8 text file"),
    (lambda d: render_args(**{"--threads": "99999999999"}), r"threads must be an integer in \[0, 65536\]"),
    (lambda d: render_args(**{"--threads": "many"}), "argument --threads: expected an integer, got 'many'"),
    (lambda d: render_args(mesh=write(d / "cut.npz", (d / "mesh.npz").read_bytes()[:300])),
     r"tetvol: cut\.npz: not a readable \.npz file"),
    (lambda d: render_args(mesh=write(d / "crc.npz", damaged_npz(d / "mesh.npz"))),
     r"tetvol: crc\.npz: member 'tets\.npy' is damaged"),
    (lambda d: render_args(mesh=str(d)), "is a directory, not a regular file"),
    (lambda d: ["info", "mesh.npz", "--q", "/nonexistent"], r"tetvol: /nonexistent: no such file \(q, the PLOT3D"),
    (lambda d: ["info", write(d / "junk.bin", b"\x01" * 30), "--q", "/nonexistent"],
     r"tetvol: /nonexistent: no such file \(q, the PLOT3D"),
    (lambda d: ["info", "missing.bin", "--q", "tf.json"], r"tetvol: missing\.bin: no such file"),
    (lambda d: render_args(**{"--out": "/nonexistent/o.png"}), "--out /nonexistent/o.png: folder /nonexistent does not"),
    (lambda d: render_args(**{"--stats": str(d)}), "--stats .* is a directory"),  # found before rendering
    (lambda d: render_args(**{"--iso": "1e400"}), "argument --iso: isosurface value: expected a finite number"),
    (lambda d: render_args(**{"--camera": write(d / "c.json", "{\n  \"projection\": \n")}),
     r"tetvol: c\.json: not valid JSON"),
])
def test30_cli_prints_one_line_and_exits_2(scene, setup, message):
    out = run_cli(*setup(scene), cwd=scene)
    assert out.returncode == 2, out.stderr
    assert "Traceback" not in out.stderr
    assert len(out.stderr.splitlines()) == 1, out.stderr
    assert re.search(message, out.stderr), out.stderr


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
def test31_cli_does_not_block_on_a_fifo(scene):
    os.mkfifo(scene / "pipe.vtu")
    out = run_cli("info", "pipe.vtu", cwd=scene)  # run_cli's timeout fails the test if it blocks
    assert out.returncode == 2 and out.stderr.strip() == "tetvol: pipe.vtu: is a FIFO (named pipe), not a regular file"


def test32_cli_reports_a_bug_as_an_internal_error_in_one_line(scene):
    code = ("import sys, tetvol.io, tetvol.cli\n"
            "def broken(*args, **kwargs):\n"
            "    raise KeyError('a bug\\nover two lines')\n"
            "tetvol.io.load = broken\n"
            "sys.exit(tetvol.cli.main(['info', 'mesh.npz']))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=scene, timeout=120)
    assert out.returncode == 70
    assert "Traceback" not in out.stderr and len(out.stderr.splitlines()) == 1, out.stderr
    assert out.stderr.startswith("tetvol: internal error (please report): KeyError: 'a bug\\nover two lines'")


def test33_cli_meshio_chatter_stays_out_of_the_error_line(scene):
    """meshio prints what it tried to stdout and stderr; the error line carries it instead."""
    write(scene / "junk.msh", "this is not a mesh\n" * 3)
    out = run_cli("info", "junk.msh", cwd=scene)
    assert out.returncode == 2 and len(out.stderr.splitlines()) == 1, out.stderr
    assert out.stdout == "" and "junk.msh: meshio could not read it" in out.stderr


def _residue_cases(tmp_path, mesh):
    """The raw exceptions issue 25 found at tetvol entry points, each with the tetvol error's text."""
    return [
        (lambda: tetvol.save(mesh, tmp_path / "missing" / "m.vtu"), r"m\.vtu: folder .*missing does not exist"),
        (lambda: tetvol.save(mesh, tmp_path / "missing" / "m.npz"), r"m\.npz: folder .*missing does not exist"),
        (lambda: tetvol.load("mesh\x00.vtu"), "contains a NUL byte"),
        (lambda: tetvol.load(tmp_path / "a.x", q="q\x00.q"), "contains a NUL byte"),
        (lambda: tetvol.write_image(tmp_path / "x.png", np.full((2, 2, 4), "a")), "rgba: .* got strings"),
        (lambda: tetvol.write_image(tmp_path / "x.exr", np.zeros((2, 2, 4)), depth=np.full((2, 2), "z")),
         "depth: .* got strings"),
        (lambda: tetvol.Scene().add(mesh, transform=np.eye(4) * (1 + 1j)), "transform: .* got complex numbers"),
        (lambda: tetvol.Scene().add_instances(mesh, np.eye(4)[None] + 0j), "transforms: .* got complex numbers"),
        (lambda: tetvol.from_grid(np.ones((3, 3, 3)), np.eye(4) + 0j), "index_to_world: .* got complex numbers"),
        (lambda: tetvol.from_grid(np.ones((3, 3, 3)), np.eye(4), tolerance=True), "tolerance: expected a number"),
        (lambda: tetvol.from_grid(np.ones((3, 3, 3)), np.eye(4), tolerance="0.01"), "tolerance: expected a number"),
        (lambda: tetvol.from_grid(np.ones((3, 3, 3)), np.eye(4), max_memory="1e9"), "max_memory: expected a number"),
        (lambda: tetvol.Emission("e", [(0, 1e300, 1, 1), (1, 1, 1, 1)]), "emission point 0: radiance 1e\\+300"),
        (lambda: tetvol.Emission("e", [(0, 1e30, 1, 1)], scale=1e10), "emission point 0: .* times scale 1e\\+10"),
    ]


def test34_residues_of_round_three_are_tetvol_errors(tmp_path, mesh):
    """Each entry point refuses what it cannot take with a tetvol error naming it (no meshio
    FileNotFoundError, no ValueError for a NUL byte, no TypeError for strings, no silently dropped
    imaginary part, no boolean or string tolerance, no 'transfer function' for an emission)."""
    (tmp_path / "a.x").write_bytes(b"\0" * 64)  # a grid file for the solution file's check to be reached
    for call, message in _residue_cases(tmp_path, mesh):
        with pytest.raises(errors.TetvolError, match=message):
            call()
    tetvol.save(mesh, tmp_path / "m.vtu")  # the folder exists: written
    assert tetvol.load(tmp_path / "m.vtu").num_tets == mesh.num_tets
    if os.geteuid() != 0:  # root writes anywhere
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        with pytest.raises(errors.InvalidArgumentError, match="cannot be written"):
            tetvol.save(mesh, locked / "m.npz")
