# SPDX-License-Identifier: GPL-3.0-or-later
"""Property tests of every reader: random bytes, truncations and byte flips of small valid files, and
random field dictionaries. The only outcomes allowed are a valid TetMesh or a TetvolError subclass:
no other exception, no crash, no hang (issue 11).

Deterministic (derandomized, no example database), so CI sees the same examples on every run.
"""
import contextlib
import os
import signal

try:
    import resource
except ImportError:  # not on Windows: the memory cap below is then left out
    resource = None

import meshio
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import tetvol
from tetvol.errors import TetvolError

POINTS = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1], [1, 1, 0]], dtype=float)
TETS = np.array([[0, 1, 2, 3], [1, 2, 3, 4], [1, 2, 4, 5]])
HANG_SECONDS = 20

FUZZ = settings(max_examples=60, derandomize=True, database=None, deadline=5000,
                suppress_health_check=[HealthCheck.too_slow])


class Hang(Exception):
    """Not a TetvolError: a reader that runs this long fails the test."""


@contextlib.contextmanager
def hard_stop(seconds):
    """The deadline only judges an example once it returns; this stops one that does not."""
    if not hasattr(signal, "setitimer"):
        yield
        return

    def expire(*_):
        raise Hang(f"no answer after {seconds} s")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def vm_size() -> int:
    with open("/proc/self/status") as status:
        for line in status:
            if line.startswith("VmSize:"):
                return int(line.split()[1]) * 1024
    raise RuntimeError("no VmSize")


@pytest.fixture(scope="module", autouse=True)
def bounded_memory():
    """Some of meshio's readers size an array by a number in the file (gmsh's largest node tag): a
    damaged one asks for gigabytes. Capped, that is a MemoryError, which load reports as a
    FileFormatError; uncapped, it would load a shared CI machine for seconds."""
    try:
        soft, hard = resource.getrlimit(resource.RLIMIT_AS)
        cap = vm_size() + (2 << 30)
    except (AttributeError, OSError, RuntimeError):  # no resource module, no /proc
        yield
        return
    if soft != resource.RLIM_INFINITY:
        cap = min(cap, soft)
    resource.setrlimit(resource.RLIMIT_AS, (cap, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


def check(load):
    """Run a reader: a valid TetMesh or a TetvolError, nothing else."""
    try:
        with hard_stop(HANG_SECONDS):
            mesh = load()
    except TetvolError as error:
        assert str(error), "an error must say what is wrong"
        return None
    assert isinstance(mesh, tetvol.TetMesh)
    n, m = mesh.num_points, mesh.num_tets
    assert mesh.points.shape == (n, 3) and mesh.tets.shape == (m, 4)
    assert m == 0 or (mesh.tets.min() >= 0 and mesh.tets.max() < n)
    assert np.all(np.isfinite(mesh.points))
    for name, values in mesh.point_data.items():
        assert values.shape == (n,) and np.all(np.isfinite(values)), name
    return mesh


def plot3d_files(folder):
    """A 3x3x2 grid and solution: big-endian, no record markers; little-endian with markers."""
    dims = (3, 3, 2)
    axes = np.meshgrid(*[np.arange(k, dtype=np.float32) for k in dims], indexing="ij")
    coords = np.stack([a.ravel(order="F") for a in axes])
    solution = np.linspace(0.5, 2.0, 5 * 18, dtype=np.float32).reshape(5, 18)

    def record(payload):
        return np.int32(len(payload)).astype("<i4").tobytes() + payload + np.int32(len(payload)).astype("<i4").tobytes()

    (folder / "grid.xyz").write_bytes(np.array(dims, ">i4").tobytes() + coords.astype(">f4").tobytes())
    (folder / "grid.q").write_bytes(np.array(dims, ">i4").tobytes() + np.array([0.5, 0, 1e6, 0], ">f4").tobytes()
                                    + solution.astype(">f4").tobytes())
    (folder / "le.xyz").write_bytes(record(np.array(dims, "<i4").tobytes()) + record(coords.astype("<f4").tobytes()))


@pytest.fixture(scope="module")
def valid(tmp_path_factory):
    """name -> bytes of small valid files in each format tetvol.io reads."""
    folder = tmp_path_factory.mktemp("valid")
    mesh = tetvol.TetMesh(POINTS, TETS, {"density": POINTS[:, 0], "pressure": POINTS[:, 1] * 2})
    tetvol.save(mesh, folder / "mesh.npz")
    data = {"density": POINTS[:, 0], "velocity": POINTS * 0.5}
    hexes = meshio.Mesh(POINTS[[0, 1, 5, 2, 3]].tolist() + [[1, 0, 1], [1, 1, 1], [0, 1, 1]],
                        [("hexahedron", np.array([[0, 1, 2, 3, 4, 5, 6, 7]]))], point_data={"t": np.arange(8.0)})
    tet_mesh = meshio.Mesh(POINTS, [("tetra", TETS), ("triangle", TETS[:, :3])], point_data=data)
    only_tets = meshio.Mesh(POINTS, [("tetra", TETS)], point_data=data)  # gmsh wants entity tags for two blocks
    with contextlib.redirect_stderr(open(os.devnull, "w")):  # meshio warns that ASCII is for debugging
        tet_mesh.write(folder / "binary.vtu")
        tet_mesh.write(folder / "ascii.vtu", binary=False)
        tet_mesh.write(folder / "binary.vtk")
        tet_mesh.write(folder / "ascii.vtk", binary=False)
        hexes.write(folder / "hexes.vtk", binary=False)
        only_tets.write(folder / "binary.msh", file_format="gmsh")
        # Without point data: meshio 5.3 cannot read back the ASCII gmsh point data it writes.
        bare = meshio.Mesh(POINTS, [("tetra", TETS)])
        bare.write(folder / "ascii.msh", file_format="gmsh", binary=False)
        bare.write(folder / "ascii22.msh", file_format="gmsh22", binary=False)
    plot3d_files(folder)
    files = {path.name: path.read_bytes() for path in folder.iterdir()}
    for name in files:  # the fuzzing starts from files every reader accepts
        path = folder / name
        if name != "grid.q":
            assert tetvol.load(path, q=folder / "grid.q" if name == "grid.xyz" else None).num_tets > 0, name
    return files


NAMES = ["mesh.npz", "binary.vtu", "ascii.vtu", "binary.vtk", "ascii.vtk", "hexes.vtk", "binary.msh", "ascii.msh",
         "ascii22.msh", "grid.xyz", "le.xyz"]


def load_variant(folder, name, content):
    """Write ``content`` as file ``name`` (a PLOT3D solution goes with the valid grid) and load it."""
    path = folder / name
    path.write_bytes(content)
    if name == "grid.q":
        return check(lambda: tetvol.load(folder / "grid.xyz", q=path))
    return check(lambda: tetvol.load(path))


@pytest.fixture(scope="module")
def work(tmp_path_factory, valid):
    folder = tmp_path_factory.mktemp("fuzz")
    (folder / "grid.xyz").write_bytes(valid["grid.xyz"])
    return folder


def flipped(data: bytes, flips) -> bytes:
    out = bytearray(data)
    for position, value in flips:
        out[position % len(out)] = value
    return bytes(out)


FLIPS = st.lists(st.tuples(st.integers(0, 1 << 20), st.integers(0, 255)), min_size=1, max_size=4)


@pytest.mark.parametrize("name", NAMES + ["grid.q"])
@FUZZ
@given(flips=FLIPS)
def test01_byte_flips(valid, work, name, flips):
    load_variant(work, "f-" + name if name != "grid.q" else name, flipped(valid[name], flips))


@pytest.mark.parametrize("name", NAMES + ["grid.q"])
@FUZZ
@given(fraction=st.floats(0, 1, exclude_max=True))
def test02_truncations(valid, work, name, fraction):
    data = valid[name]
    load_variant(work, "t-" + name if name != "grid.q" else name, data[:int(len(data) * fraction)])


@pytest.mark.parametrize("suffix", [".npz", ".vtu", ".vtk", ".msh", ".xyz", ".bin"])
@FUZZ
@given(content=st.binary(max_size=512))
def test03_random_bytes(work, suffix, content):
    load_variant(work, "random" + suffix, content)


@pytest.mark.parametrize("name", ["mesh.npz", "ascii.vtk", "ascii22.msh"])
@FUZZ
@given(flips=FLIPS, cut=st.floats(0.5, 1))
def test04_flips_then_truncation(valid, work, name, flips, cut):
    data = flipped(valid[name], flips)
    load_variant(work, "ft-" + name, data[:int(len(data) * cut)])


FIELD_NAMES = st.one_of(st.text(max_size=8), st.integers(-2, 2), st.none(), st.just(""), st.just("points"))
FIELD_VALUES = st.one_of(
    hnp.arrays(st.sampled_from([np.float64, np.float32, np.int32, np.uint8, np.bool_, np.complex64]),
               st.sampled_from([(6,), (5,), (6, 1), (6, 3), (0,), (6, 2, 2)])),
    st.lists(st.one_of(st.floats(allow_nan=True), st.integers(-10, 10), st.text(max_size=2), st.none()), max_size=7),
    st.floats(), st.text(max_size=4), st.none(), st.dictionaries(st.text(max_size=2), st.integers(), max_size=2))
FIELDS = st.one_of(st.dictionaries(FIELD_NAMES, FIELD_VALUES, max_size=3), st.lists(FIELD_VALUES, max_size=2),
                   st.text(max_size=3), st.none(), st.integers())


@FUZZ
@given(fields=FIELDS)
def test05_random_field_dictionaries_to_tet_mesh(fields):
    check(lambda: tetvol.TetMesh(POINTS, TETS, fields))


ARRAY_FIELDS = st.dictionaries(
    st.text(st.characters(codec="ascii", categories=("L", "N")), min_size=1, max_size=6),
    hnp.arrays(st.sampled_from([np.float64, np.float32, np.int64, np.uint8, np.int8]),
               st.sampled_from([(6,), (5,), (6, 1), (6, 3), (6, 2)])),
    max_size=3)


@pytest.mark.parametrize("suffix", [".npz", ".vtu", ".vtk", ".msh"])
@FUZZ
@given(fields=ARRAY_FIELDS)
def test06_random_field_dictionaries_through_the_files(work, suffix, fields):
    """Arrays of every kind written by the format's own writer, then read back."""
    path = work / ("fields" + suffix)
    fields = {name: values for name, values in fields.items() if name not in ("points", "tets")}
    if suffix == ".npz":
        np.savez(path, points=POINTS, tets=TETS, **fields)
    else:
        try:
            with contextlib.redirect_stderr(open(os.devnull, "w")):
                meshio.Mesh(POINTS, [("tetra", TETS)], point_data=fields).write(
                    path, file_format=tetvol.io.WRITE_FORMATS[suffix])  # .msh: gmsh, not meshio's ANSYS
        except (ValueError, TypeError, KeyError, meshio.WriteError):
            return  # meshio's writer refused: nothing to read
    mesh = check(lambda: tetvol.load(path))
    if mesh is not None:
        for name in fields:  # loses nothing: each field is read, or the report says why not
            assert name in mesh.field_names or any(f"'{name}'" in note for note in mesh.report.notes), name
        for name in mesh.field_names:  # and a field read kept its values (a vector: magnitude, name:i)
            whole, _, component = name.rpartition(":") if name not in fields else (name, "", "")
            source = np.asarray(fields[whole], dtype=np.float64)
            expected = source.reshape(len(POINTS), -1)
            if component:
                expected = expected[:, int(component)]
            else:
                expected = expected[:, 0] if expected.shape[1] == 1 else np.hypot.reduce(expected, axis=1)
            assert np.allclose(mesh.point_data[name], expected, rtol=1e-6), name
