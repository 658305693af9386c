# SPDX-License-Identifier: GPL-3.0-or-later
"""Reading VTK's files with VTK's own readers, where the ``vtk`` package is installed (an optional
dependency: ``pip install tetvol[vtk]``; about 600 MB, so the Blender extension does not bundle it).

* Image data (``.vti``, and legacy ``STRUCTURED_POINTS``) with point values is a grid: it converts
  through :func:`tetvol.from_grid`, as a VDB grid does, its first point array that varies the grid's
  field and the others further fields; with cell values only (an AMR block) it is split into tets
  that carry them, as below. AMR files are refused, naming the way around (resample to one image).
* Every other dataset (``.vtu``, ``.vts``, ``.vtr``, ``.pvtu``/``.pvts``/``.pvtr``, multi-block
  ``.vtm``/``.vtmb``, legacy ``.vtk`` of any dataset type) is split into tets by VTK
  (vtkDataSetTriangleFilter: linear and quadratic cells, prisms, polyhedra), the blocks of a
  multi-block file appended with coincident points merged; cell data follows each cell's tets.
* Arrays follow the same rules as the meshio path (:func:`tetvol.io.load`): vectors and tensors as
  magnitude plus ``name:i``, bookkeeping and non-numeric arrays skipped, an array with NaN or inf
  skipped with a note (or kept and masked: ``nonfinite="mask"``); field data is ignored. A file of
  surfaces, lines or points only is a :class:`tetvol.errors.NoVolumeCellsError`.

:func:`tetvol.io.load` reads with VTK the formats meshio cannot (``.vti``, ``.vts``, ``.vtr``, the
parallel and multi-block files), and a ``.vtu``/``.vtk`` file that meshio fails on (string field
data, cells it does not know, LZ4 compression, structured legacy grids).

VTK's readers can abort the process on a corrupted file (a C++ abort, not an exception), so they run
in a child process (``_child``: FILE OUT.npz) that hands back arrays: a file VTK
crashes on is an error here, never the end of an artist's session.
"""
from __future__ import annotations

import json
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from .errors import FileFormatError, NoVolumeCellsError

#: Formats only VTK's readers take here (meshio reads .vtu and .vtk itself).
VTK_ONLY_SUFFIXES = (".vti", ".vts", ".vtr", ".vtm", ".vtmb", ".pvtu", ".pvts", ".pvtr", ".pvti")
#: Formats VTK's readers take.
VTK_SUFFIXES = VTK_ONLY_SUFFIXES + (".vtu", ".vtk")


def available() -> bool:
    try:
        import vtkmodules.vtkIOXML  # noqa: F401
    except ImportError:
        return False
    return True


#: XML dataset types of adaptive mesh refinement: overlapping image blocks of several levels.
_AMR_TYPES = ("vtkHierarchicalBoxDataSet", "vtkOverlappingAMR", "vtkNonOverlappingAMR")


def _xml_type(path: Path) -> str:
    """The ``type`` of an XML VTK file's VTKFile element ("" if there is none in its first bytes)."""
    try:
        with open(path, "rb") as handle:
            head = handle.read(1024).decode("latin-1")
    except OSError:
        return ""
    found = re.search(r"<VTKFile[^>]*\stype=\"([^\"]+)\"", head)
    return found.group(1) if found else ""


def _read(path: Path):
    """The dataset (or multi-block) a VTK file holds."""
    kind = _xml_type(path) if path.suffix.lower() != ".vtk" else ""
    if kind in _AMR_TYPES:
        raise FileFormatError(f"{path}: an AMR dataset ({kind}: image blocks of several refinement levels that "
                              "overlap): not read; resample it to one image (ParaView: Resample To Image) and save "
                              "that as .vti")
    from vtkmodules.vtkIOLegacy import vtkGenericDataObjectReader
    from vtkmodules.vtkIOXML import vtkXMLGenericDataObjectReader
    import vtkmodules.vtkIOParallelXML  # noqa: F401  (registers the parallel XML readers)
    reader = vtkGenericDataObjectReader() if path.suffix.lower() == ".vtk" else vtkXMLGenericDataObjectReader()
    reader.SetFileName(str(path))
    if path.suffix.lower() == ".vtk":
        reader.ReadAllScalarsOn()
        reader.ReadAllVectorsOn()
        reader.ReadAllTensorsOn()
        reader.ReadAllFieldsOn()
    reader.Update()   # what VTK says goes to the child's stderr, which load_vtk quotes
    data = reader.GetOutputDataObject(0)
    if data is None or (hasattr(data, "GetNumberOfPoints") and data.GetNumberOfPoints() == 0
                        and not data.IsA("vtkMultiBlockDataSet")):
        raise FileFormatError(f"{path}: VTK could not read it")
    return data


def _arrays(attributes, kind: str, notes: list, taken=(), mask: bool = False) -> dict:
    """A VTK point or cell attribute set as tetvol fields, by tetvol.io's rules (add_arrays)."""
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from .io import add_arrays
    out = {}
    for i in range(attributes.GetNumberOfArrays()):
        array = attributes.GetArray(i)   # None for a string or other non-numeric array
        name = attributes.GetArrayName(i) or f"array {i}"
        if array is None:
            notes.append(f"skipped {kind} '{name}': not numbers")
            continue
        add_arrays(out, None, kind, name, vtk_to_numpy(array), notes, taken=taken, mask=mask)
    return out


def _image_arrays(path: Path, image, notes: list, mask: bool = False) -> dict:
    """Image data as grids of node values (nx, ny, nz) and its index-to-world matrix."""
    dims = image.GetDimensions()
    if min(dims) < 2:
        raise NoVolumeCellsError(f"{path}: image data of {dims[0]} x {dims[1]} x {dims[2]} points has no volume cells")
    fields = _arrays(image.GetPointData(), "point data", notes, mask=mask)
    if image.GetCellData().GetNumberOfArrays():
        notes.append(f"skipped the cell data of image data ({image.GetCellData().GetNumberOfArrays()} arrays): "
                     "a grid's values are at its points")
    if not fields:
        raise FileFormatError(f"{path}: image data with no numeric point array to render")
    m = np.eye(4)
    direction = np.array([[image.GetDirectionMatrix().GetElement(r, c) for c in range(3)] for r in range(3)])
    m[:3, :3] = direction @ np.diag(image.GetSpacing())
    m[:3, 3] = image.GetOrigin()
    grids = {name: np.ascontiguousarray(values.reshape(dims[2], dims[1], dims[0]).transpose(2, 1, 0))
             for name, values in fields.items()}
    return {"kind": "grid", "matrix": m, "grids": grids}


def joined_blocks(data) -> tuple:
    """(one dataset, how many blocks) of a multi-block's blocks that hold cells, joined where their
    points coincide (vtkAppendFilter); (None, 0) if none does."""
    from vtkmodules.vtkFiltersCore import vtkAppendFilter
    append = vtkAppendFilter()
    append.MergePointsOn()
    iterator = data.NewIterator()
    iterator.InitTraversal()
    blocks = 0
    while not iterator.IsDoneWithTraversal():
        block = iterator.GetCurrentDataObject()
        if block is not None and block.IsA("vtkDataSet") and block.GetNumberOfCells():
            append.AddInputData(block)
            blocks += 1
        iterator.GoToNextItem()
    if not blocks:
        return None, 0
    append.Update()
    return append.GetOutput(), blocks


def _tet_arrays(path: Path, data, notes: list, mask: bool = False) -> dict:
    """Any other dataset (or multi-block) split into tets by VTK: points, tets, point and cell fields."""
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkCommonCore import vtkVersion
    from vtkmodules.vtkCommonDataModel import VTK_TETRA
    from vtkmodules.vtkFiltersGeneral import vtkDataSetTriangleFilter
    if data.IsA("vtkCompositeDataSet"):
        data, blocks = joined_blocks(data)
        if not blocks:
            raise NoVolumeCellsError(f"{path}: a multi-block file with no dataset of cells")
        notes.append(f"joined {blocks} blocks (coincident points merged)")
    if not data.IsA("vtkDataSet") or data.GetNumberOfCells() == 0:
        raise FileFormatError(f"{path}: no cells to render ({data.GetClassName()})")
    cells_in = data.GetNumberOfCells()
    split = vtkDataSetTriangleFilter()
    split.TetrahedraOnlyOn()   # volume cells only: surfaces, lines and points are dropped
    split.SetInputData(data)
    split.Update()
    grid = split.GetOutput()
    if grid.GetNumberOfCells() == 0:
        raise NoVolumeCellsError(f"{path}: no volume cells (its {cells_in:,} cells are surfaces, lines or points; "
                              "render volumes, not surfaces)")
    newer = (vtkVersion.GetVTKMajorVersion(), vtkVersion.GetVTKMinorVersion()) >= (9, 6)   # renamed in 9.6
    types = vtk_to_numpy(grid.GetCellTypes() if newer else grid.GetCellTypesArray())
    if (types != VTK_TETRA).any():
        raise FileFormatError(f"{path}: VTK's split left cells that are not tets")
    notes.append(f"split {cells_in:,} cells into {grid.GetNumberOfCells():,} tets (VTK's reader and "
                 "vtkDataSetTriangleFilter)")
    fields = _arrays(grid.GetPointData(), "point data", notes, mask=mask)
    cells = _arrays(grid.GetCellData(), "cell data", notes, taken=fields, mask=mask)
    return {"kind": "tets", "points": vtk_to_numpy(grid.GetPoints().GetData()).astype(np.float64),
            "tets": vtk_to_numpy(grid.GetCells().GetConnectivityArray()).reshape(-1, 4).astype(np.int64),
            "fields": fields, "cells": cells}


def extract(path: Path, mask: bool = False) -> dict:
    """What a VTK file holds as arrays (in the child process): a grid or tets, with the notes;
    ``mask``: arrays with NaN or inf kept (the parent masks them), else skipped."""
    notes = []
    data = _read(path)
    # Image data with point values is a grid; with cell values only, its cells split into tets carry
    # them (each cell's value constant in it, as VTK shows cell data).
    grid = data.IsA("vtkImageData") and (data.GetPointData().GetNumberOfArrays() > 0
                                         or data.GetCellData().GetNumberOfArrays() == 0)
    out = _image_arrays(path, data, notes, mask) if grid else _tet_arrays(path, data, notes, mask)
    out["notes"] = notes
    return out


def _write_result(result: dict, out: Path) -> None:
    members = {"meta": np.frombuffer(json.dumps({"kind": result["kind"], "notes": result["notes"],
                                                 "error": result.get("error"),
                                                 "no_volume": result.get("no_volume", False)}).encode(), np.uint8)}
    for group in ("grids", "fields", "cells"):
        for i, (name, values) in enumerate(result.get(group, {}).items()):
            members[f"{group}/{i}"] = values
            members[f"{group}/{i}/name"] = np.frombuffer(name.encode(), np.uint8)
    for key in ("matrix", "points", "tets"):
        if key in result:
            members[key] = result[key]
    np.savez(out, **members)


def _read_result(path: Path) -> dict:
    with np.load(path) as z:
        meta = json.loads(bytes(z["meta"]).decode())
        result = dict(meta)
        for group in ("grids", "fields", "cells"):
            count = sum(1 for k in z.files if k.startswith(group + "/") and not k.endswith("/name"))
            result[group] = {bytes(z[f"{group}/{i}/name"]).decode(): z[f"{group}/{i}"] for i in range(count)}
        for key in ("matrix", "points", "tets"):
            if key in z.files:
                result[key] = z[key]
    return result


def _child_command(path: Path, out: Path, mask: bool = False) -> list:
    # (Not ``-m tetvol.vtk_files``: the package imports this module first, and runpy warns of it.)
    return [sys.executable, "-c", "import sys; from tetvol.vtk_files import _child; sys.exit(_child(sys.argv[1:]))",
            str(path), str(out)] + (["mask"] if mask else [])


_ESCAPES = re.compile(r"\x1b\[[0-9;]*m")


def _vtk_said(stderr: str) -> str:
    """The end of what VTK printed, on one line without its terminal colours."""
    return " ".join(_ESCAPES.sub("", stderr).split())[-300:]


def load_vtk(path: Path, threads: int = 0, mask: bool = False):
    """A TetMesh of what a VTK file holds (see the module docstring), VTK running in a child process;
    ``mask``: non-finite values masked (:func:`tetvol.io.mask_nonfinite`; a grid's cells around them
    left out) rather than their arrays skipped."""
    from .grid import from_grid
    from .io import _mesh
    with tempfile.TemporaryDirectory(prefix="tetvol-vtk-") as folder:
        out = Path(folder) / "result.npz"
        run = subprocess.run(_child_command(path, out, mask), capture_output=True, text=True, errors="replace")
        said = _vtk_said(run.stderr)   # VTK's own messages
        if not out.is_file():
            how = f"stopped by signal {-run.returncode}" if run.returncode < 0 else f"exited with status {run.returncode}"
            raise FileFormatError(f"{path}: VTK's reader failed on it ({how}{'; ' + said if said else ''})")
        result = _read_result(out)
    if result.get("error"):
        kind = NoVolumeCellsError if result.get("no_volume") else FileFormatError
        raise kind(result["error"] + (f" (VTK said: {said})" if said and not result.get("no_volume") else ""))
    notes = result["notes"]
    if result["kind"] == "grid":
        grids = result["grids"]
        names = list(grids)
        active = None
        bad = np.zeros(next(iter(grids.values())).shape, dtype=bool)
        for values in grids.values():
            bad |= ~np.isfinite(values)
        if bad.any():   # (only when masking: else such grids were skipped) the cells around them go
            touched = np.zeros(tuple(n - 1 for n in bad.shape), dtype=bool)
            for corner in np.ndindex(2, 2, 2):
                touched |= bad[tuple(slice(c, c + n - 1) for c, n in zip(corner, bad.shape))]
            if touched.all():
                raise FileFormatError(f"{path}: masking the non-finite values leaves no cell")
            active = ~touched
            notes.append(f"masked where {', '.join(repr(n) for n, v in grids.items() if not np.isfinite(v).all())} "
                         f"are not finite ({int(bad.sum()):,} points): the {int(touched.sum()):,} cells around them are "
                         "left out, no medium there for any field")
            grids = {n: np.where(np.isfinite(v), v, 0.0) for n, v in grids.items()}
        first = next((n for n in names if np.ptp(grids[n]) > 0), names[0])
        others = {n: grids[n] for n in names if n != first}
        return from_grid(grids[first], result["matrix"], active=active, field=first, fields=others or None,
                         threads=threads)._with_notes(notes)
    return _mesh(path, result["points"], result["tets"], result["fields"], threads=threads, notes=notes,
                 cell_data=result["cells"], mask=mask)


def _child(argv) -> int:
    """The child process: VTK reads FILE (argv[0]) and the arrays go to OUT.npz (argv[1])."""
    path, out = Path(argv[0]), Path(argv[1])
    try:
        result = extract(path, mask=argv[2:] == ["mask"])
    except FileFormatError as error:
        result = {"kind": "error", "notes": [], "error": str(error),
                  "no_volume": isinstance(error, NoVolumeCellsError)}
    _write_result(result, out)
    return 0


if __name__ == "__main__":
    sys.exit(_child(sys.argv[1:]))
