# SPDX-License-Identifier: GPL-3.0-or-later
"""The tolerance curve: ``tetvol.from_grid(..., tolerance=)`` against the full 6-split, on the smooth
test field (97^3 nodes, every node kept) and on smoke.vdb (cells the transfer function shows,
``active=(tf, [])``, as the add-on converts). For each tolerance (a fraction of the field's range;
0 is the linear full split, tolerance None, and ``trilinear`` the full split's trilinear cells,
tolerance 0): tets, cells rendered trilinearly, conversion time and its cost per tet against the
trilinear full split's, bytes per tet, the largest deviation left in a linear tet, the time of a
512^2 frame (exact mode, median of 3 after one warm-up) and the RMSE of the 256^2 image (every k-th
pixel) against the float64 reference of the grid's trilinear interpolant (the data's own truth,
``tetvol.reference.render_trilinear``), against the linear full split's own image (what the
tolerance changes), and on the smooth field against the integral over the analytic field itself.

Run alone with ``python -m tetvol.bench.adaptive --out docs``: it updates this section of
performance.md, performance.json's ``adaptive`` entry, and redraws speed_vs_error.png from
performance.json with the tolerance curves added.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

import tetvol
from tetvol import reference

BEGIN, END = ("<!-- adaptive rows: python -m tetvol.bench.adaptive -->", "<!-- end of adaptive rows -->")
SIZE, FRAME = 256, 512
REFERENCE_STRIDE = 8  # pixels of the float64 reference of each mesh (its integration error): a few seconds each
#: The add-on's default tolerance (addon/logic/conversion.py DEFAULT_TOLERANCE; a test keeps them equal).
DEFAULT_FRACTION = 1e-3
FRACTIONS = (0.0, 1e-4, 3e-4, 1e-3, 2e-3, 3e-3, 1e-2)
# (fraction, trilinear): the linear full split (0), the trilinear full split (tolerance 0) and the
# adaptive meshes (the least-squares vertex fit is not part of this scheme: docs/method.md).
VARIANTS = [(0.0, False), (0.0, True)] + [(f, False) for f in FRACTIONS if f > 0]


def _rmse(a, b) -> float:
    return float(np.sqrt(np.mean((np.asarray(a, float) - np.asarray(b, float)) ** 2)))


def _measure(label, values, m, camera_json, tf, active, stride, analytic, log) -> dict:
    from tetvol.bench.common import time_frames
    camera = tetvol.Camera.from_json(camera_json)
    cols = reference.sample_pixels(SIZE, stride)
    start = time.perf_counter()
    truth = reference.render_trilinear(values, m, camera_json, SIZE, SIZE, tf.points, stride=stride)
    row = {"label": label, "shape": list(values.shape), "stride": stride,
           "trilinear_seconds": time.perf_counter() - start, "range": float(values.max() - values.min()),
           "tolerances": []}
    exact_truth = analytic(camera_json, tf, SIZE, stride) if analytic else None
    full_image = None
    per_tet_trilinear = None
    for fraction, trilinear in VARIANTS:
        tolerance = fraction * row["range"]
        seconds = []
        for _ in range(3):
            start = time.perf_counter()
            mesh = tetvol.from_grid(values, m, active=active, tolerance=0 if trilinear else (tolerance or None))
            seconds.append(time.perf_counter() - start)
        whole = tetvol.render(mesh, camera, SIZE, SIZE, tf=tf, mode="exact", early_termination=None).rgba
        image = whole[np.ix_(cols, cols)]
        # The float64 reference of the same mesh renders its tets linearly: tetvol's own error only on
        # meshes without trilinear cells (the others' is the vs-trilinear column's at tolerance 0).
        own = None
        if mesh.trilinear_cells == 0:
            own, _ = reference.render_reference(mesh.points, mesh.tets, mesh.point_data["value"], camera_json, SIZE,
                                                SIZE, tf=tf.points, stride=REFERENCE_STRIDE)
        coarse = reference.sample_pixels(SIZE, REFERENCE_STRIDE)
        if full_image is None:
            full_image = image
        # The tet steps do not vary with the machine's speed, which on this virtual machine does by tens of percent.
        frame = time_frames(mesh, camera, FRAME, 3, tf=tf, mode="exact")
        if trilinear:
            per_tet_trilinear = min(seconds) / mesh.num_tets
        entry = {"fraction": fraction, "trilinear": trilinear, "tolerance": tolerance, "tets": mesh.num_tets,
                 "trilinear_cells": mesh.trilinear_cells, "points": int(mesh.points.shape[0]),
                 "convert_seconds": min(seconds),
                 "cost_per_tet": (min(seconds) / mesh.num_tets / per_tet_trilinear) if per_tet_trilinear else None,
                 "bytes_per_tet": mesh.bytes_per_tet, "frame_seconds": frame["median_seconds"], "tet_steps": frame["tet_steps"],
                 "hanging_faces": mesh.report.hanging_faces,
                 "max_node_error": mesh.report.grid_error, "vs_trilinear": _rmse(image, truth),
                 "vs_full_split": _rmse(image, full_image)}
        if own is not None:
            entry["vs_own_reference"] = _rmse(whole[np.ix_(coarse, coarse)], own)
        if exact_truth is not None:
            entry["vs_analytic"] = _rmse(image, exact_truth)
        row["tolerances"].append(entry)
        values_note = " (trilinear full split)" if trilinear else ""
        log(f"  {label}, tolerance {fraction:g} of the range{values_note}: {entry['tets']:,} tets, convert "
            f"{entry['convert_seconds']:.2f} s, frame {entry['frame_seconds']:.3f} s, vs trilinear "
            f"{entry['vs_trilinear']:.2e}, vs full split {entry['vs_full_split']:.2e}"
            + (f", vs analytic {entry['vs_analytic']:.2e}" if "vs_analytic" in entry else ""))
    return row


def run(args, smooth_grid, smoke_grid, log) -> list:
    from tetvol.bench import analytic
    from tetvol.bench.common import smooth_field
    log("adaptive conversion: the tolerance curve")
    from tetvol.bench.common import smoke_scene, smooth_scene
    rows = []
    values, m, camera_json, tf = smooth_scene(smooth_grid, 97)

    def smooth_truth(camera_json, tf, size, stride):
        return analytic.render_analytic(smooth_field, (-1, -1, -1), (1, 1, 1), camera_json, size, tf.points,
                                        stride, steps=4096)

    rows.append(_measure("smooth field, 97^3 nodes", values, m, camera_json, tf, None, 2, smooth_truth, log))
    smoke = smoke_scene(args, smoke_grid)
    if smoke is not None:
        values, m, camera_json, tf, _ = smoke
        rows.append(_measure("smoke.vdb", values, m, camera_json, tf, (tf, []), 4, None, log))
    return rows


def report(rows: list) -> list:
    if not rows:
        return []
    lines = [BEGIN, "## Adaptive conversion: the tolerance curve", "",
             "`tetvol.from_grid(values, m, tolerance=t)`: the leaves of the Kuhn hierarchy's longest-edge bisection, "
             "each tet rendering its linear interpolant or, at the finest level, its cell's trilinear one, refined "
             "until the rendered field is within t of the grid's trilinear interpolant where it shows "
             "(docs/method.md, Adaptive grid conversion). t as a fraction of the field's range; 0 is the linear full "
             "6-split, `trilinear` its trilinear cells (tolerance 0), against whose conversion time per tet the "
             "cost column is. Frame: 512^2, "
             "exact mode, median of 3, and its tet steps (which do not vary with the machine). Errors: RMSE of the "
             "premultiplied RGBA at 256^2 (every k-th pixel) against "
             "the float64 reference of the grid's trilinear interpolant, against the full split's image, and on the "
             "smooth field against the integral over the analytic field; integration: against the float64 reference "
             f"of the same mesh (every {REFERENCE_STRIDE}th pixel), tetvol's own error, on meshes without trilinear "
             "cells (the reference renders tets linearly).", "",
             "| grid | tolerance | tets | fewer | trilinear cells | convert (s) | cost per tet | B/tet | max deviation | "
             "frame (s) | tet steps | vs trilinear | vs full split | vs analytic | integration | k |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for row in rows:
        full = row["tolerances"][0]["tets"]
        for e in row["tolerances"]:
            analytic = f"{e['vs_analytic']:.2e}" if "vs_analytic" in e else ""
            variant = "trilinear" if e.get("trilinear") else f"{e['fraction']:g}"
            cost = f"{e['cost_per_tet']:.2f}x" if e.get("cost_per_tet") else ""
            own = f"{e['vs_own_reference']:.1e}" if "vs_own_reference" in e else ""
            lines.append(f"| {row['label']} | {variant} | {e['tets']:,} | {full / e['tets']:.1f}x | "
                         f"{e.get('trilinear_cells', 0):,} | {e['convert_seconds']:.2f} | {cost} | "
                         f"{e['bytes_per_tet']:.1f} | {e['max_node_error']:.2e} | "
                         f"{e['frame_seconds']:.3f} | {e.get('tet_steps', 0) / 1e6:.1f} M | "
                         f"{e['vs_trilinear']:.2e} | {e['vs_full_split']:.2e} | "
                         f"{analytic} | {own} | {row['stride']} |")
    floor = _floor(rows[0])
    if floor:
        lines += ["", floor]
    for row in rows:
        at = next((e for e in row["tolerances"] if e["fraction"] == 1e-3 and not e.get("trilinear")), None)
        if at and at.get("cost_per_tet"):
            verdict = "met" if at["cost_per_tet"] <= 3 else "NOT met"
            lines += ["", f"Speed floor of issue 23 ({row['label']}, 1e-3 of the range): the conversion costs "
                          f"{at['cost_per_tet']:.2f}x the trilinear full split's per output tet (floor 3x): {verdict}."]
    machine = next((r.get("machine") for r in rows if r.get("machine")), None)
    if machine:
        lines += ["", f"Measured on {machine}."]
    return lines + ["", END, ""]


def _floor(row) -> str:
    """Issue 17's floor on the smooth field, set for the previous scheme (a tolerance held at the grid
    nodes only): at 1e-3 of the range, at most 1/4 of the full split's tets with an RMSE against the
    analytic field within 1.5x the full split's. The trilinear measure holds the field between the nodes
    too, so it keeps more tets at the same tolerance."""
    full = row["tolerances"][0]
    at = next((e for e in row["tolerances"] if e["fraction"] == 1e-3 and not e.get("trilinear")), None)
    if at is None or "vs_analytic" not in at:
        return ""
    tets, ratio = at["tets"] / full["tets"], at["vs_analytic"] / full["vs_analytic"]
    verdict = "met" if tets <= 0.25 and ratio <= 1.5 else "NOT met"
    return (f"Issue 17's floor (smooth field, tolerance 1e-3 of the range; set for the node measure): "
            f"{tets:.3f} of the full split's tets (floor 0.25), "
            f"RMSE against the analytic field {ratio:.2f}x the full split's (floor 1.5x): {verdict}.")


def update_in_place(out: Path, rows) -> None:
    """This section of performance.md and performance.json's ``adaptive`` entry, replaced in place;
    speed_vs_error.png redrawn from performance.json with the tolerance curves."""
    from tetvol.bench import report as bench_report
    bench_report.update_section(out, BEGIN, END, report(rows), "adaptive", rows)
    results = json.loads((out / "performance.json").read_text())
    if results.get("scenes"):
        bench_report._plot(results, out / "speed_vs_error.png")


def main(argv=None) -> int:
    from tetvol.bench.report import run_grid_section
    return run_grid_section(argv, "python -m tetvol.bench.adaptive", __doc__, run, update_in_place)


if __name__ == "__main__":
    raise SystemExit(main())
