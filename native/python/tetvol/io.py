# SPDX-License-Identifier: GPL-3.0-or-later
"""Reading and writing tetrahedral meshes.

* every volume format meshio reads (.vtu, .vtk, .msh, .xdmf, ...): tetrahedra,
  quadratic tetrahedra, hexahedra, wedges and pyramids, split conformingly
  (native/src/mesh/cell_split.h); lower-dimensional cells (boundary markers in
  a .msh file, say) are skipped and noted in the report;
* PLOT3D structured grids, one block or several, with IBLANK, solution and
  function files: ``load("grid.xyz", q="solution.q", function="extra.f")``
  (:mod:`tetvol.plot3d`: layouts, and the derived quantities offered);
* ``.npz`` with ``points`` (N, 3), ``tets`` (M, 4), one (N,) array per point
  field and one (M,) array ``cell_data/<name>`` per cell field;
* with the ``vtk`` package installed (``pip install tetvol[vtk]``), VTK's own
  readers (:mod:`tetvol.vtk_files`): image data (``.vti``, as a grid), ``.vts``,
  ``.vtr``, multi-block ``.vtm``/``.vtmb``, parallel ``.pvtu``/``.pvts``/``.pvtr``,
  and the ``.vtu``/``.vtk`` files meshio fails on.
"""
from __future__ import annotations

import contextlib
import urllib.parse
import io
import math
import os
import struct
import zipfile
import zlib
from pathlib import Path

import numpy as np

from . import _core, vtk_files
from ._checks import path_argument, regular_file, thread_count
from .errors import FileFormatError, InvalidArgumentError, NoVolumeCellsError, TetvolError, UnsupportedCellError
from .mesh import TetMesh
from .plot3d import load_plot3d

SPLITTABLE = ("tetra", "tetra10", "pyramid", "wedge", "hexahedron")


def load(path, q=None, *, function=None, cell_data: str = "cells", threads: int = 0,
         nonfinite: str = "skip") -> TetMesh:
    """Read a tetrahedral (or splittable) mesh from ``path``; see the module docstring for formats.

    ``q`` and ``function`` are a PLOT3D grid's solution and function files;
    :func:`tetvol.plot3d.load_plot3d` takes the PLOT3D options (layout, gas
    constant, gamma, function names). A file's cell data (one value per cell;
    split cells carry their cell's value) becomes the mesh's cell fields with
    ``cell_data="cells"``, or point fields of the same names, volume-weighted
    averages of the tets around each point, with ``cell_data="points"``
    (:meth:`TetMesh.cell_data_to_points`).

    ``nonfinite``: what an array with NaN or inf in it becomes. "skip" leaves it out, with a note
    naming it, how many values are bad and the first (a PLOT3D field derived where it is not
    defined, such as a Mach number at negative pressure, likewise); "mask" keeps it and leaves out
    the tets around every bad value instead (no medium there, whichever field is rendered), with a
    note. tetvol's own .npz files and PLOT3D grids and solutions are refused whole, naming the value.
    """
    path = regular_file(path_argument(path, "path"), FileFormatError)
    threads = thread_count(threads)
    cell_data = cell_data_mode(cell_data)
    mask = nonfinite_mode(nonfinite) == "mask"
    if q is not None or function is not None:
        if q is not None:
            q = regular_file(path_argument(q, "q"), FileFormatError, role="q, the PLOT3D solution file")
        given = q if q is not None else function
        suffix = path.suffix.lower()
        if suffix == ".npz" or suffix in WRITE_FORMATS:  # names no PLOT3D grid has; others are tried as one
            raise InvalidArgumentError(f"{given} is a PLOT3D {'solution' if q is not None else 'function'} "
                                       f"file, but {path} is a {suffix} file, not a PLOT3D grid")
        return load_plot3d(path, q, function=function, threads=threads, nonfinite=nonfinite)
    suffix = path.suffix.lower()
    if suffix == ".npz":
        mesh = _load_npz(path, threads)
    elif suffix in PLOT3D_GRID_SUFFIXES:
        return load_plot3d(path, None, threads=threads, nonfinite=nonfinite)
    elif suffix in SURFACE_SUFFIXES:
        raise NoVolumeCellsError(f"{path}: a VTK PolyData file ({suffix}) holds surfaces, lines and points, no volume "
                              "cells: tetvol renders volumes (tetrahedralise the volume a surface encloses first, "
                              "with TetGen or gmsh)")
    elif suffix in vtk_files.VTK_ONLY_SUFFIXES:
        if not vtk_files.available():
            raise FileFormatError(f"{path}: {suffix} files are read by VTK's own readers: pip install tetvol[vtk] "
                                  "(the vtk package)")
        mesh = vtk_files.load_vtk(path, threads, mask)
    elif suffix in vtk_files.VTK_SUFFIXES and vtk_files.available():
        try:   # meshio first (its notes and splits are the tested path), VTK where meshio cannot
            mesh = _load_meshio(path, threads, mask)
        except NoVolumeCellsError:   # meshio read it: there is nothing VTK could add
            raise
        except (FileFormatError, UnsupportedCellError) as meshio_error:
            try:
                mesh = vtk_files.load_vtk(path, threads, mask)
            except FileFormatError as vtk_error:
                if isinstance(vtk_error, NoVolumeCellsError):   # VTK read it: that is the whole answer
                    raise
                raise FileFormatError(f"{meshio_error}; VTK's reader: {vtk_error}") from None
            mesh._with_notes([f"read by VTK's reader (meshio could not: {meshio_error})"])
    else:
        try:
            mesh = _load_meshio(path, threads, mask)
        except (FileFormatError, UnsupportedCellError) as error:
            if suffix in vtk_files.VTK_SUFFIXES:
                raise type(error)(f"{error}; VTK's own reader may read it: pip install tetvol[vtk]") from None
            raise
    return mesh.cell_data_to_points(threads=threads) if cell_data == "points" and mesh.cell_field_names else mesh


def nonfinite_mode(value) -> str:
    """The ``nonfinite`` option of a load: 'skip' or 'mask'."""
    if not isinstance(value, str) or value not in ("skip", "mask"):
        raise InvalidArgumentError(f"nonfinite: expected 'skip' or 'mask', got {value!r}")
    return value


def mask_nonfinite(points, tets, fields: dict, cells: dict, notes: list, where) -> tuple:
    """(tets, fields, cells) without the tets around non-finite values: a tet goes where a point
    field is not finite at one of its vertices or a cell field in it; what is left uses no bad value
    (those are set to 0 where no tet reads them), so every field renders, with nothing where a value
    was missing. A note names the arrays and counts; an error if no tet is left."""
    bad_points = np.zeros(len(points), dtype=bool)
    named = []
    for name, values in fields.items():
        bad = ~np.isfinite(values)
        if bad.any():
            bad_points |= bad
            named.append(name)
    tets = np.asarray(tets)
    bad_tets = bad_points[tets].any(axis=1) if len(tets) else np.zeros(0, dtype=bool)
    for name, values in cells.items():
        bad = ~np.isfinite(values)
        if bad.any():
            bad_tets |= bad
            named.append(name)
    if not named:
        return tets, fields, cells
    if bad_tets.all():
        raise FileFormatError(f"{where}: masking where {', '.join(named)} are not finite leaves no tet")
    notes.append(f"masked where {', '.join(repr(n) for n in named)} are not finite ({int(bad_points.sum()):,} points, "
                 f"{int(bad_tets.sum()):,} tets): those tets are left out, no medium there for any field")
    keep = ~bad_tets
    fields = {name: np.where(np.isfinite(values), values, 0.0) for name, values in fields.items()}
    cells = {name: np.asarray(values)[keep] for name, values in cells.items()}
    return tets[keep], fields, cells


def cell_data_mode(value) -> str:
    """The ``cell_data`` option of a load: 'cells' or 'points'."""
    if not isinstance(value, str) or value not in ("cells", "points"):
        raise InvalidArgumentError(f"cell_data: expected 'cells' or 'points', got {value!r}")
    return value


PLOT3D_GRID_SUFFIXES = (".xyz", ".x", ".p3d", ".g", ".grd")
SURFACE_SUFFIXES = (".vtp", ".pvtp")   # VTK PolyData: never volume cells


# meshio formats that keep both the tetrahedra and every point field (a round trip
# through load() gives the mesh back). meshio writes the others too, but drops the
# tets (.stl, .off, .ply, ...) or the fields (.inp, .mesh, .bdf, ...) with at most
# a warning; and for .msh it would write ANSYS rather than gmsh.
# .npz members of cell fields: "cell_data/<name>"; every other member but points and tets is a point field.
NPZ_CELL_PREFIX = "cell_data/"

WRITE_FORMATS = {".vtu": "vtu", ".vtk": "vtk", ".msh": "gmsh", ".xdmf": "xdmf", ".xmf": "xdmf", ".avs": "avsucd",
                 ".dat": "tecplot", ".tec": "tecplot"}


def save(mesh: TetMesh, path) -> None:
    """Write ``mesh`` as .npz, or through meshio as one of WRITE_FORMATS (.vtu, .vtk, .msh (gmsh), ...)."""
    if not isinstance(mesh, TetMesh):
        raise InvalidArgumentError(f"save: mesh must be a TetMesh, got {type(mesh).__name__}")
    path = path_argument(path, "path")
    suffix = path.suffix.lower()
    # Checked before anything is opened, so that a wrong name cannot truncate an existing file.
    if suffix != ".npz" and suffix not in WRITE_FORMATS:
        raise InvalidArgumentError(f"{path}: cannot write '{suffix or path.name}' files: use .npz or one of "
                                   f"{', '.join(WRITE_FORMATS)} (other formats lose the tets or the fields)")
    if not path.parent.is_dir():
        raise InvalidArgumentError(f"{path}: folder {path.parent} does not exist")
    if suffix == ".npz":
        fields = {name: np.asarray(values) for name, values in mesh.point_data.items()}
        reserved = {"points", "tets"} & set(fields)
        if reserved or any(name.startswith(NPZ_CELL_PREFIX) for name in fields):
            raise InvalidArgumentError(f"field names {sorted(reserved) or sorted(fields)} clash with the .npz layout")
        fields.update({NPZ_CELL_PREFIX + name: np.asarray(values) for name, values in mesh.cell_data.items()})
        try:
            np.savez_compressed(path, points=mesh.points, tets=mesh.tets, **fields)
        except OSError as error:
            raise InvalidArgumentError(f"{path}: cannot be written ({error.strerror or error})") from None
        return
    meshio = _import_meshio()
    out = meshio.Mesh(np.asarray(mesh.points), [("tetra", np.asarray(mesh.tets))],
                      point_data={k: np.asarray(v) for k, v in mesh.point_data.items()},
                      cell_data={k: [np.asarray(v)] for k, v in mesh.cell_data.items()})
    try:
        out.write(path, file_format=WRITE_FORMATS[suffix])
    except OSError as error:
        raise InvalidArgumentError(f"{path}: cannot be written ({error.strerror or error})") from None
    except Exception as error:  # meshio's writers raise many types (a missing h5py for .xdmf, say)
        raise FileFormatError(f"{path}: meshio could not write it ({type(error).__name__}: {error})") from None


def _import_meshio():
    try:
        import meshio
    except ImportError:  # pragma: no cover - meshio is a declared dependency of the io extra
        raise FileFormatError("reading this format needs meshio: pip install meshio") from None
    return meshio


_LOWER_DIMENSIONAL = ("vertex", "line", "triangle", "quad", "polygon", "VTK_LAGRANGE_CURVE",
                      "VTK_LAGRANGE_TRIANGLE", "VTK_LAGRANGE_QUADRILATERAL")


def _cell_dimension(meshio, cell_type: str) -> int:
    try:
        from meshio._mesh import topological_dimension
    except ImportError:  # pragma: no cover - older or newer meshio layouts
        topological_dimension = {}
    if cell_type in topological_dimension:
        return topological_dimension[cell_type]
    return 2 if cell_type.startswith(_LOWER_DIMENSIONAL) else 3


def _zip_declared_members(handle) -> int | None:
    """The member count the zip's end record declares, or None if the record is not found.

    zipfile parses the central directory by its byte size and never compares
    the count: a damaged comment length there hides the members after it.
    """
    handle.seek(0, os.SEEK_END)
    size = handle.tell()
    tail_size = min(size, 22 + 0xFFFF)  # the end record, after a comment of at most 64 KiB
    handle.seek(size - tail_size)
    tail = handle.read(tail_size)
    at = tail.rfind(b"PK\x05\x06")
    if at < 0 or at + 22 > len(tail):
        return None
    count = struct.unpack_from("<H", tail, at + 10)[0]
    if count == 0xFFFF and at >= 20 and tail[at - 20:at - 16] == b"PK\x06\x07":  # ZIP64: the true count is elsewhere
        offset = struct.unpack_from("<Q", tail, at - 12)[0]
        if offset + 56 > size:
            return None
        handle.seek(offset)
        record = handle.read(56)
        if record[:4] == b"PK\x06\x06":
            count = struct.unpack_from("<Q", record, 32)[0]
    return count


def _npy_member(archive, info, path: Path) -> np.ndarray:
    """One member read and checked in full: CRC (zipfile checks it once the member is read to its end),
    the .npy header, and a payload of exactly the size the header promises."""
    where = f"{path}: member '{info.filename}'"
    try:
        raw = archive.read(info)
    except (zipfile.BadZipFile, EOFError, zlib.error, NotImplementedError, RuntimeError, ValueError, OSError) as error:
        # BadZipFile: CRC or header mismatch; EOFError: truncated; NotImplementedError: compression
        # method; RuntimeError: encrypted (both as often a damaged flag as a real one); OSError: a
        # damaged offset makes zipfile seek before the start of the file.
        raise FileFormatError(f"{where} is damaged ({type(error).__name__}: {error or 'truncated'})") from None
    stream = io.BytesIO(raw)
    try:
        version = np.lib.format.read_magic(stream)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(stream)
        elif version in ((2, 0), (3, 0)):
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(stream)
        else:
            raise ValueError(f"unknown .npy version {version}")
    except (ValueError, SyntaxError, TypeError, OverflowError) as error:
        raise FileFormatError(f"{where} is not a .npy array ({error})") from None
    if dtype.kind not in "fiu" or dtype.hasobject or dtype.fields is not None or dtype.subdtype is not None:
        raise FileFormatError(f"{where}: expected numbers, got dtype {dtype}")
    if any(d < 0 for d in shape):
        raise FileFormatError(f"{where}: negative dimension in shape {shape}")
    payload = raw[stream.tell():]
    count = math.prod(shape)
    if count * dtype.itemsize != len(payload):
        raise FileFormatError(f"{where}: header promises {shape} of {dtype} ({count * dtype.itemsize} bytes), "
                              f"the member holds {len(payload)}")
    return np.frombuffer(payload, dtype=dtype).reshape(shape, order="F" if fortran else "C")


def _load_npz(path: Path, threads: int) -> TetMesh:
    """Read by hand rather than with np.load: it reads members lazily (damage surfaces later as raw
    zipfile errors), turns a member without .npy content into bytes, and checks no member count."""
    with open(path, "rb") as handle:
        try:
            archive = zipfile.ZipFile(handle)
        except (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError, OSError, ValueError, NotImplementedError) as error:
            # OSError: a damaged directory offset makes zipfile seek before the start of the file;
            # NotImplementedError: a damaged version field.
            raise FileFormatError(f"{path}: not a readable .npz file ({type(error).__name__}: {error})") from None
        with archive:
            members = archive.infolist()
            declared = _zip_declared_members(handle)
            if declared is not None and declared != len(members):
                raise FileFormatError(f"{path}: the zip directory declares {declared} members but lists "
                                      f"{len(members)}; the file is damaged")
            names = [info.filename for info in members]
            repeated = sorted({name for name in names if names.count(name) > 1})
            if repeated:
                raise FileFormatError(f"{path}: member '{repeated[0]}' appears more than once")
            odd = [name for name in names if not name.endswith(".npy")]
            if odd:
                raise FileFormatError(f"{path}: member '{odd[0]}' is not a .npy array")
            for key in ("points", "tets"):
                if key + ".npy" not in names:
                    raise FileFormatError(f"{path}: missing array '{key}' (expected points, tets and fields)")
            arrays = {info.filename[:-4]: _npy_member(archive, info, path) for info in members}
    points, tets = arrays.pop("points"), arrays.pop("tets")
    if points.ndim != 2 or points.shape[1] != 3:
        raise FileFormatError(f"{path}: member 'points.npy' has shape {points.shape}, expected (n, 3)")
    if tets.ndim != 2 or tets.shape[1] != 4 or tets.dtype.kind not in "iu":
        raise FileFormatError(f"{path}: member 'tets.npy' is {tets.dtype} of shape {tets.shape}, "
                              "expected integers of shape (m, 4)")
    n, m = len(points), len(tets)
    cells = {k[len(NPZ_CELL_PREFIX):]: arrays.pop(k) for k in list(arrays) if k.startswith(NPZ_CELL_PREFIX)}
    bad = [k for k, v in arrays.items() if v.ndim != 1 or len(v) != n]
    if bad:
        raise FileFormatError(f"{path}: arrays {bad} are not one value per point ({n} points)")
    bad = [k for k, v in cells.items() if v.ndim != 1 or len(v) != m]
    if bad:
        raise FileFormatError(f"{path}: cell arrays {bad} are not one value per tet ({m} tets)")
    return _mesh(path, points, tets, arrays, threads=threads, cell_data=cells)


def _mesh(path: Path, points, tets, fields, *, mask: bool = False, **kwargs) -> TetMesh:
    """TetMesh of what a file held; its errors (non-finite values, bad indices, ...) name the file too.
    ``mask``: non-finite values masked (:func:`mask_nonfinite`) rather than refused."""
    if mask:
        notes = list(kwargs.pop("notes", ()))
        tets, fields, cells = mask_nonfinite(points, tets, fields, dict(kwargs.pop("cell_data", None) or {}), notes,
                                             path)
        kwargs.update(notes=notes, cell_data=cells)
    try:
        return TetMesh(points, tets, fields, **kwargs)
    except TetvolError as error:
        raise type(error)(f"{path}: {error}") from None


def _read_with_meshio(meshio, path: Path):
    """meshio.read with what meshio prints (warnings to stderr, rejected formats to stdout) kept:
    returned as lines for the report, or put into the error; a command line then prints one line."""
    printed = io.StringIO()
    try:
        with contextlib.redirect_stdout(printed), contextlib.redirect_stderr(printed):
            data = meshio.read(path)
    except (Exception, SystemExit) as error:  # meshio raises many types, and some readers call sys.exit
        said = " ".join(printed.getvalue().split())
        detail = f"{type(error).__name__}: {error}" + (f"; meshio said: {said}" if said else "")
        raise FileFormatError(f"{path}: meshio could not read it ({detail})") from None
    return data, [" ".join(line.split()) for line in printed.getvalue().splitlines() if line.strip()]


# Arrays a reader makes from a file's bookkeeping rather than its data: they are
# ids, tags and masks, so not scalar fields, and are skipped (with a note):
# * "<format>:<name>" arrays, meshio's own convention for what it copies out of a
#   format's structure (gmsh:dim_tags, gmsh:physical, medit:ref, nastran:ref, ...);
# * "vtk" + capital arrays, VTK's pipeline bookkeeping (vtkOriginalPointIds,
#   vtkGhostType, vtkValidPointMask, ...);
# * integer arrays named as ids by VTK, ParaView and Exodus (GlobalNodeId, ...);
# * integer arrays of several components: tuples of ids, whose magnitude means nothing.
# Integer arrays of one component otherwise stay fields (a label volume is one).
_ID_NAMES = ("GlobalNodeId", "GlobalNodeIds", "GlobalIds", "PedigreeNodeId", "PedigreeIds", "ObjectId",
             "GlobalElementId", "GlobalElementIds", "PedigreeElementId")


def _bookkeeping(meshio, name: str, values: np.ndarray) -> str | None:
    """Why the point or cell array ``name`` is not a field, or None if it is one."""
    prefix, colon, _ = name.partition(":")
    if colon and meshio is not None and prefix in {t for types in meshio.extension_to_filetypes.values() for t in types}:
        return f"{prefix} bookkeeping"
    if len(name) > 3 and name.startswith("vtk") and name[3].isupper():
        return "VTK bookkeeping"
    if values.dtype.kind in "iu" and name in _ID_NAMES:
        return "ids"
    if values.dtype.kind in "iu" and values.ndim == 2 and values.shape[1] > 1:
        return f"{values.shape[1]} integers per point (tags or ids)"
    return None


def _load_meshio(path: Path, threads: int, mask: bool = False) -> TetMesh:
    meshio = _import_meshio()
    data, printed = _read_with_meshio(meshio, path)
    notes = [f"meshio: {line}" for line in printed]
    try:
        points = np.asarray(data.points, dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise FileFormatError(f"{path}: points are not numbers ({error})") from None
    if points.ndim != 2 or points.shape[1] != 3:
        raise FileFormatError(f"{path}: expected 3-D points, got an array of shape {points.shape}")
    parts = []
    origins = []  # per block of volume cells: (block index, the cell of the block each of its tets came from)
    skipped = {}
    unsupported = {}
    for index, block in enumerate(data.cells):
        cell_type = block.type
        dim = _cell_dimension(meshio, cell_type)
        if cell_type in SPLITTABLE:
            where = f"{path}: cell block {index} ({cell_type})"
            try:
                cells = np.asarray(block.data)
            except (TypeError, ValueError):
                raise FileFormatError(f"{where}: cells are not an array of point indices") from None
            if cells.dtype.kind not in "iu":
                raise FileFormatError(f"{where}: expected integer point indices, got dtype {cells.dtype}")
            try:
                tets = _core.split_cells(cell_type, np.ascontiguousarray(cells, dtype=np.int64), points)
            except TetvolError as error:
                raise type(error)(f"{where}: {error}") from None
            # Every cell of a type splits into the same number of tets, in cell order.
            parent = np.repeat(np.arange(len(cells)), len(tets) // len(cells)) if len(cells) else np.zeros(0, int)
            if cell_type != "tetra":
                # A degenerate cell (e.g. a hexahedron collapsed to a wedge) yields
                # tets with a repeated vertex: drop those, they have no volume.
                s = np.sort(tets, axis=1)
                collapsed = np.any(s[:, 1:] == s[:, :-1], axis=1)
                if collapsed.any():
                    notes.append(f"dropped {int(collapsed.sum()):,} collapsed tets from degenerate {cell_type} cells")
                    tets = tets[~collapsed]
                    parent = parent[~collapsed]
                notes.append(f"split {len(cells):,} {cell_type} cells into {len(tets):,} tets")
            parts.append(tets)
            origins.append((index, parent))
        elif dim < 3:
            skipped[cell_type] = skipped.get(cell_type, 0) + len(block.data)
        else:
            unsupported[cell_type] = unsupported.get(cell_type, 0) + len(block.data)
    if unsupported:
        listing = ", ".join(f"{count:,} {name}" for name, count in unsupported.items())
        raise UnsupportedCellError(
            f"{path}: cannot split {listing} cells into tetrahedra (supported: {', '.join(SPLITTABLE)})")
    for name, count in skipped.items():
        notes.append(f"skipped {count:,} {name} cells (not volume cells)")
    if not parts:
        raise NoVolumeCellsError(f"{path}: no volume cells (found: {', '.join(b.type for b in data.cells) or 'none'}; "
                                 "render volumes, not surfaces)")
    tets = np.concatenate(parts)
    # Legacy .vtk files write a name's spaces and other special characters as %XX (VTK's writer and
    # reader agree on it; meshio keeps the escapes): names as the file's author wrote them.
    as_written = (lambda name: urllib.parse.unquote(str(name))) if path.suffix.lower() == ".vtk" else str
    fields = {}
    for name, values in data.point_data.items():
        add_arrays(fields, meshio, "point data", as_written(name), values, notes, mask=mask)
    cell_fields = {}
    for name, per_block in data.cell_data.items():
        name = as_written(name)
        try:
            blocks = [np.asarray(per_block[index]) for index, _ in origins]
            shapes = {b.shape[1:] for b in blocks}
            if len(shapes) != 1 or any(len(b) != len(data.cells[i].data) for b, (i, _) in zip(blocks, origins)):
                raise ValueError
        except (TypeError, ValueError, IndexError):
            notes.append(f"skipped cell data '{name}': not one array of one shape per cell block")
            continue
        where = [(data.cells[i].type, _not_finite(b)) for b, (i, _) in zip(blocks, origins)]
        bad = [(kind, found) for kind, found in where if found is not None]
        if bad and not mask:
            count = sum(found[0] for _, found in bad)
            kind, (_, first) = bad[0]
            notes.append(f"skipped cell data '{name}': {count:,} of its cells are not finite (NaN or inf; the first "
                         f"is cell {first} of the {kind} cells); the other arrays are kept")
            continue
        values = np.concatenate([b[parent] for b, (_, parent) in zip(blocks, origins)])
        add_arrays(cell_fields, meshio, "cell data", name, values, notes, taken=fields, checked=True)
    return _mesh(path, points, tets, fields, threads=threads, notes=notes, cell_data=cell_fields, mask=mask)


def _not_finite(values):
    """(count, first index) of the entries of a float array with a NaN or inf in them, else None
    (None too for what is not a float array: the field rules say what that is)."""
    try:
        values = np.asarray(values)
    except (TypeError, ValueError):
        return None
    if values.dtype.kind != "f" or values.ndim == 0:
        return None
    good = np.isfinite(values).reshape(len(values), -1).all(axis=1)
    if good.all():
        return None
    return int((~good).sum()), int(np.argmin(good))


def add_arrays(into: dict, meshio, kind: str, name: str, values, notes: list, taken=(), checked=False,
               mask=False) -> None:
    """A file's array into ``into`` as fields (:func:`_field_arrays`' rules), or a note on why not:
    NaN or inf in it (unless ``checked``: the caller has looked and named the place better), or a name
    ``into`` or ``taken`` (the point fields, for cell data) already has ('v:0' beside a vector 'v')."""
    bad = None if checked or mask else _not_finite(values)   # (masked: kept, the mesh masks the values)
    if bad is not None:
        unit = "points" if kind == "point data" else "cells"
        notes.append(f"skipped {kind} '{name}': {bad[0]:,} of its {len(values):,} {unit} are not finite (NaN or "
                     f"inf; the first is {unit[:-1]} {bad[1]}); the other arrays are kept")
        return
    for key, array in _field_arrays(meshio, kind, name, values, notes).items():
        if key in into or key in taken:
            notes.append(f"skipped {kind} '{key}': {'a point field' if key in taken else 'another array'} has that "
                         "name")
            continue
        into[key] = array


def _field_arrays(meshio, kind: str, name: str, values, notes: list) -> dict:
    """A file's point or cell array as fields of one float per entry: a scalar as itself; a vector
    or tensor as its magnitude (Euclidean, Frobenius) under its own name and each component as
    ``name:i`` (row-major for a tensor), as ParaView lists them; {} with a note on why it is none."""
    try:
        values = np.asarray(values)
    except (TypeError, ValueError):
        notes.append(f"skipped {kind} '{name}': not an array")
        return {}
    if values.dtype.kind not in "fiu":
        notes.append(f"skipped {kind} '{name}' of dtype {values.dtype}")
        return {}
    reason = _bookkeeping(meshio, name, values)
    if reason:
        notes.append(f"skipped {kind} '{name}' ({reason}, not a scalar field)")
        return {}
    if values.ndim == 3:   # a tensor per entry
        values = values.reshape(len(values), -1)
    if values.ndim == 2 and values.shape[1] == 1:
        values = values[:, 0]
    if values.ndim > 2 or (values.ndim == 2 and values.shape[1] == 0):
        notes.append(f"skipped {kind} '{name}' of shape {values.shape} (neither a scalar, a vector nor a tensor)")
        return {}
    if values.ndim == 1:
        return {name: values}
    components = values.astype(np.float64)
    count = components.shape[1]
    out = {f"{name}:{i}": np.ascontiguousarray(components[:, i]) for i in range(count)}
    with np.errstate(over="ignore"):
        magnitude = np.hypot.reduce(components, axis=1)  # a norm whose squares cannot overflow
    if np.any(np.isinf(magnitude) & np.all(np.isfinite(components), axis=1)):
        notes.append(f"skipped {kind} '{name}': its magnitude exceeds the float64 range (its components "
                     f"'{name}:0' to '{name}:{count - 1}' are kept)")
        return out
    notes.append(f"{kind} '{name}' has {count} components: '{name}' is its magnitude, '{name}:0' to "
                 f"'{name}:{count - 1}' its components")
    return {name: magnitude, **out}
