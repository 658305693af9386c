# SPDX-License-Identifier: GPL-3.0-or-later
"""Every VTK file under a folder, as a ParaView user would open it: tetvol loads it (tetvol.load, or
tetvol.load_series for .pvd) and renders its default field through a colormap, VTK reads the same
file with its own readers, splits it into tets (vtkDataSetTriangleFilter) and renders that field
with its unstructured ray caster (tetvol.bench.vtk_peer, partial pre-integration) from the same
camera and transfer function; the two images are compared by the pixels they cover (IoU of alpha
> 0.05) and by RMSE. A file tetvol refuses is listed with its one-line message.

    .venv/bin/python tools/check_vtk_files.py FOLDER [--size 160x120] [--json OUT]

The truth here is VTK's own reading of the file (its readers, not meshio) and VTK's render of it.
Needs the vtk package. Files are not copied anywhere; FOLDER may be a checkout of VTK's test data.
"""
from __future__ import annotations

import argparse
import concurrent.futures
import json
import sys
import time
from pathlib import Path

import numpy as np

SUFFIXES = (".vtu", ".vtk", ".vti", ".vts", ".vtr", ".vtm", ".vtmb", ".pvtu", ".pvts", ".pvtr", ".pvd", ".vtp")


def vtk_tets(path: Path, field: str):
    """VTK's own reading of the file: points, tets and the point field ``field`` (a vector's
    magnitude for "name" where the file's array has components; a cell field averaged to the
    points), or None where VTK has no such array."""
    from vtkmodules.util.numpy_support import vtk_to_numpy
    from vtkmodules.vtkFiltersGeneral import vtkDataSetTriangleFilter
    from tetvol.vtk_files import _read, joined_blocks
    data = _read(path)
    if data.IsA("vtkCompositeDataSet"):
        data, _ = joined_blocks(data)
    name, _, component = field.partition(":")
    if data.GetPointData().GetArray(name) is None and data.GetCellData().GetArray(name) is not None:
        # A cell field: VTK's ray caster takes point values, so the cells' values averaged to the
        # points (the shape compared is then that of a smoothed field).
        from vtkmodules.vtkFiltersCore import vtkCellDataToPointData
        to_points = vtkCellDataToPointData()
        to_points.SetInputData(data)
        to_points.Update()
        data = to_points.GetOutput()
    split = vtkDataSetTriangleFilter()
    split.TetrahedraOnlyOn()
    split.SetInputData(data)
    split.Update()
    grid = split.GetOutput()
    array = grid.GetPointData().GetArray(name)
    if array is None:
        return None
    values = vtk_to_numpy(array).astype(np.float64)
    if values.ndim == 2:
        values = values[:, int(component)] if component.isdigit() else np.linalg.norm(values, axis=1)
    points = vtk_to_numpy(grid.GetPoints().GetData()).astype(np.float64)
    tets = vtk_to_numpy(grid.GetCells().GetConnectivityArray()).reshape(-1, 4).astype(np.int64)
    return points, tets, values


def camera_for(mesh) -> dict:
    lo, hi = np.array(mesh.report.bounds_min), np.array(mesh.report.bounds_max)
    centre, size = 0.5 * (lo + hi), float(np.linalg.norm(hi - lo))
    eye = centre + size * np.array([1.1, -1.5, 0.9])
    return {"projection": "perspective", "eye": eye.tolist(), "target": centre.tolist(), "up": [0, 0, 1],
            "fov_y": 30.0}


def check(path: Path, size, compare: bool = True) -> dict:
    import tetvol
    from tetvol.bench.vtk_peer import render_vtk
    from tetvol.scene import colormap_for
    row = {"file": str(path)}
    start = time.perf_counter()
    try:
        mesh = tetvol.load_series(path)[0] if path.suffix.lower() == ".pvd" else tetvol.load(path)
    except tetvol.errors.TetvolError as error:
        row.update(status="refused", message=str(error), surfaces=isinstance(error, tetvol.errors.NoVolumeCellsError))
        return row
    row.update(status="loaded", tets=mesh.num_tets, seconds=time.perf_counter() - start,
               fields=mesh.field_names, cell_fields=mesh.cell_field_names)
    if not mesh.field_names:
        row["render"] = "no point field (cell fields only)" if mesh.cell_field_names else "no field"
        field = mesh.cell_field_names[0] if mesh.cell_field_names else None
        if field is None:
            return row
    else:
        field = mesh.resolve_field(None)
    row["field"] = field
    tf = colormap_for(mesh, field, "viridis")
    camera = camera_for(mesh)
    image = tetvol.render(mesh, tetvol.Camera.from_json(camera), size[0], size[1], tf=tf, field=field).rgba
    row["covered"] = float((image[..., 3] > 0.05).mean())
    if not compare:
        return row
    if path.suffix.lower() == ".pvd":
        row["vtk"] = "not compared (a series)"
        return row
    peer = vtk_tets(path, field)
    if peer is None:
        row["vtk"] = f"VTK has no point array {field!r}"
        return row
    points, tets, values = peer
    result = render_vtk(points, tets, values, camera, size[0], size[1], tf.points, "raycast_partial", repeats=0)
    if "error" in result:
        row["vtk"] = f"VTK's render failed: {result['error']}"
        return row
    other = np.asarray(result["rgba"], dtype=np.float64)
    a, b = image[..., 3] > 0.05, other[..., 3] > 0.05
    row["iou"] = float((a & b).sum() / max((a | b).sum(), 1))
    row["rmse"] = float(np.sqrt(np.mean((image - other) ** 2)))
    row["vtk_tets"] = int(len(tets))
    if field in mesh.cell_field_names:
        row["vtk"] = "cell field: VTK's render of it averaged to the points"
    return row


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("folder", type=Path)
    parser.add_argument("--size", default="160x120")
    parser.add_argument("--json", type=Path)
    args = parser.parse_args(argv)
    size = tuple(int(v) for v in args.size.split("x"))
    files = sorted(p for p in args.folder.rglob("*") if p.suffix.lower() in SUFFIXES and p.is_file())
    # A multi-block's or a collection's own pieces are checked through it, not one by one.
    owned = set()
    for p in files:
        if p.suffix.lower() in (".vtm", ".vtmb", ".pvd", ".pvtu", ".pvts", ".pvtr"):
            owned |= {q for q in files if q.parent == p.with_suffix("") or q.parent.parent == p.with_suffix("")}
    rows = []
    for path in (p for p in files if p not in owned):
        # Each file in its own process: VTK's ray caster can crash on a mesh it finds degenerate.
        with concurrent.futures.ProcessPoolExecutor(max_workers=1) as pool:
            try:
                row = pool.submit(check, path, size).result()
            except concurrent.futures.process.BrokenProcessPool:
                row = check(path, size, compare=False)
                row["vtk"] = "VTK's render crashed on VTK's own split of the file"
        rows.append(row)
        if row["status"] == "refused":
            print(f"{path}: refused ({'surfaces only' if row['surfaces'] else 'error'}): {row['message']}")
        else:
            shape = (f"IoU {row['iou']:.3f}, RMSE {row['rmse']:.1e}" + (f" ({row['vtk']})" if "vtk" in row else "")
                     if "iou" in row else row.get("vtk", row.get("render")))
            print(f"{path}: {row['tets']:,} tets, field {row.get('field')!r}, covers {row.get('covered', 0):.0%}; "
                  f"against VTK: {shape}")
        sys.stdout.flush()
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
