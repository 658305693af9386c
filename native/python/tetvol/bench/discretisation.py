# SPDX-License-Identifier: GPL-3.0-or-later
"""The discretisation rows: how far a grid's tet split (5 or 6 tets per cell) is from the grid's own
truth, its trilinear interpolant (what OpenVDB's samplers and Cycles evaluate), measured with the
float64 reference of that interpolant (``tetvol.reference.render_trilinear``) against the float64
reference of the tet mesh (``render_reference``) and against tetvol (exact mode) on the same grid,
camera and transfer function. The difference between the two references is the split's
discretisation error alone; tetvol's adds its float32 integration. tetvol on the same tets rendering
each cell's trilinear interpolant (``from_grid(..., tolerance=0)``) has no split error: its row is its
integration's. (tetvol and Cycles, speed against error against this truth: tetvol.bench.voxels.)

Scenes: the smooth test field on 97^3 nodes (also against its analytic field's integral) and
smoke.vdb, at 256^2 (every 2nd pixel in each direction on the smooth field, every 4th on smoke). Run alone with
``python -m tetvol.bench.discretisation --out docs``: it updates this section of performance.md
and performance.json in place.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

import tetvol
from tetvol import reference

BEGIN, END = ("<!-- discretisation rows: python -m tetvol.bench.discretisation -->",
              "<!-- end of discretisation rows -->")
SIZE = 256


def _rmse(a, b) -> float:
    return float(np.sqrt(np.mean((np.asarray(a, float) - np.asarray(b, float)) ** 2)))


def _measure(label, values, m, camera_json, tf, stride, log) -> dict:
    start = time.perf_counter()
    truth = reference.render_trilinear(values, m, camera_json, SIZE, SIZE, tf.points, stride=stride)
    truth_seconds = time.perf_counter() - start
    cols = reference.sample_pixels(SIZE, stride)
    row = {"label": label, "shape": list(values.shape), "stride": stride, "trilinear_seconds": truth_seconds,
           "splits": {}}
    # tolerance 0: the same tets rendering each cell's trilinear interpolant (docs/method.md, Trilinear cells).
    camera = tetvol.Camera.from_json(camera_json)
    for split in (6, 5):
        mesh = tetvol.from_grid(values, m, split=split, active=(tf, []), tolerance=0)
        image = tetvol.render(mesh, camera, SIZE, SIZE, tf=tf, mode="exact", early_termination=None).rgba
        row.setdefault("trilinear", {})[str(split)] = {"tets": mesh.num_tets,
                                                       "tetvol_vs_trilinear": _rmse(image[np.ix_(cols, cols)], truth)}
        log(f"  {label}, split {split}, trilinear cells: tetvol vs trilinear "
            f"{row['trilinear'][str(split)]['tetvol_vs_trilinear']:.2e}")
    for split in (6, 5):
        mesh = tetvol.from_grid(values, m, split=split, active=(tf, []))
        tets, _ = reference.render_reference(mesh.points, mesh.tets, mesh.point_data["value"], camera_json, SIZE,
                                             SIZE, tf=tf.points, stride=stride)
        fast = tetvol.render(mesh, tetvol.Camera.from_json(camera_json), SIZE, SIZE, tf=tf, mode="exact",
                             early_termination=None).rgba[np.ix_(cols, cols)]
        row["splits"][str(split)] = {"tets": mesh.num_tets, "tet_reference_vs_trilinear": _rmse(tets, truth),
                                     "tetvol_vs_trilinear": _rmse(fast, truth), "tetvol_vs_tet_reference":
                                     _rmse(fast, tets)}
        log(f"  {label}, split {split}: tets vs trilinear {row['splits'][str(split)]['tet_reference_vs_trilinear']:.2e}")
    return row


def run(args, smooth_grid, smoke_grid, log) -> list:
    log("discretisation: tet splits against the trilinear interpolant")
    from tetvol.bench.common import smoke_scene, smooth_scene
    rows = [_measure("smooth field, 97^3 nodes", *smooth_scene(smooth_grid, 97), 2, log)]
    smoke = smoke_scene(args, smoke_grid)
    if smoke is not None:
        rows.append(_measure("smoke.vdb", *smoke[:4], 4, log))
    return rows


def report(rows: list) -> list:
    if not rows:
        return []
    lines = [BEGIN, "## Discretisation: the tet split against the grid's trilinear interpolant", "",
             "A grid's truth is its trilinear interpolant; 5 or 6 tets per cell approximate it. RMSE over premultiplied "
             f"RGBA at {SIZE}^2 (every k-th pixel where k > 1) of the float64 tet reference and of tetvol (exact) "
             "against the float64 reference of the trilinear interpolant, and of tetvol against the tet reference "
             "(its integration error alone); and of tetvol rendering the same tets by each cell's trilinear "
             "interpolant (`from_grid(..., tolerance=0)`, docs/method.md, Trilinear cells), which has no split error. "
             "Speed against error on voxel data, with Cycles, is the section Voxel data against its trilinear truth.",
             "",
             "| grid | split | tets | tet reference vs trilinear | tetvol vs trilinear | tetvol vs tet reference | "
             "tetvol trilinear cells vs trilinear | k |",
             "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for row in rows:
        for split, r in row["splits"].items():
            tri = row.get("trilinear", {}).get(split)
            lines.append(f"| {row['label']} | {split} | {r['tets']:,} | {r['tet_reference_vs_trilinear']:.2e} | "
                         f"{r['tetvol_vs_trilinear']:.2e} | {r['tetvol_vs_tet_reference']:.2e} | "
                         f"{tri['tetvol_vs_trilinear']:.2e} | {row['stride']} |" if tri else
                         f"| {row['label']} | {split} | {r['tets']:,} | {r['tet_reference_vs_trilinear']:.2e} | "
                         f"{r['tetvol_vs_trilinear']:.2e} | {r['tetvol_vs_tet_reference']:.2e} | | {row['stride']} |")
    machine = next((r.get("machine") for r in rows if r.get("machine")), None)
    if machine:
        lines += ["", f"Measured on {machine}."]
    return lines + ["", END, ""]


def update_in_place(out: Path, rows) -> None:
    """This section of performance.md and the ``discretisation`` entry of performance.json, replaced in place."""
    from tetvol.bench.report import update_section
    update_section(out, BEGIN, END, report(rows), "discretisation", rows)


def main(argv=None) -> int:
    from tetvol.bench.report import run_grid_section
    return run_grid_section(argv, "python -m tetvol.bench.discretisation", __doc__, run, update_in_place)


if __name__ == "__main__":
    raise SystemExit(main())
