# SPDX-License-Identifier: GPL-3.0-or-later
"""The discretisation rows: how far a grid's tet split (5 or 6 tets per cell) is from the grid's own
truth, its trilinear interpolant (what OpenVDB's samplers and Cycles evaluate), measured with the
float64 reference of that interpolant (``tetvol.reference.render_trilinear``) against the float64
reference of the tet mesh (``render_reference``) and against tetvol (exact mode) on the same grid,
camera and transfer function. The difference between the two references is the split's
discretisation error alone; tetvol's adds its float32 integration.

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


def _against_truth(values, m, camera_json, tf, truth, stride, log) -> list:
    """tetvol on the full split and on the adaptive mesh of the add-on's default tolerance, both modes:
    the 512^2 frame (median of 5) and the 256^2 error against the trilinear truth."""
    from tetvol.bench.__main__ import time_frames
    from tetvol.bench.adaptive import DEFAULT_FRACTION
    camera = tetvol.Camera.from_json(camera_json)
    cols = reference.sample_pixels(SIZE, stride)
    out = []
    for fraction in (0.0, DEFAULT_FRACTION):
        mesh = tetvol.from_grid(values, m, active=(tf, []), tolerance=fraction * float(np.ptp(values)) or None)
        for mode in ("preint", "exact"):
            image = tetvol.render(mesh, camera, SIZE, SIZE, tf=tf, mode=mode).rgba[np.ix_(cols, cols)]
            entry = {"tolerance": fraction, "mode": mode, "tets": mesh.num_tets,
                     "frame_seconds": time_frames(mesh, camera, 512, 5, tf=tf, mode=mode)["median_seconds"],
                     "vs_trilinear": _rmse(image, truth)}
            out.append(entry)
            log(f"  tetvol {mode}, tolerance {fraction:g}: {entry['frame_seconds'] * 1e3:.0f} ms at 512^2, "
                f"{entry['vs_trilinear']:.2e} against the trilinear truth")
    return out


def _cycles_against_truth(args, camera_json, tf, truth, stride, log) -> dict:
    """Blender Cycles on smoke.vdb (tetvol.bench.__main__.run_cycles, the full benchmark's runs)
    measured against the trilinear truth instead of a tet mesh's reference."""
    import copy

    from tetvol.bench import __main__ as bench
    if getattr(args, "no_cycles", False):
        return {"error": "skipped (--no-cycles)"}
    args = copy.copy(args)
    if not hasattr(args, "cycles_configs"):
        bench.set_cycles_arguments(args)
    return bench.run_cycles("smoke", camera_json, tf, truth, None, reference.sample_pixels(SIZE, stride), args, log,
                            {})


def _measure(label, values, m, camera_json, tf, stride, log, args=None) -> dict:
    start = time.perf_counter()
    truth = reference.render_trilinear(values, m, camera_json, SIZE, SIZE, tf.points, stride=stride)
    truth_seconds = time.perf_counter() - start
    cols = reference.sample_pixels(SIZE, stride)
    row = {"label": label, "shape": list(values.shape), "stride": stride, "trilinear_seconds": truth_seconds,
           "splits": {}}
    if args is not None:  # the comparison the README's headline comes from
        row["tetvol"] = _against_truth(values, m, camera_json, tf, truth, stride, log)
        row["cycles"] = _cycles_against_truth(args, camera_json, tf, truth, stride, log)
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
    from tetvol.bench.__main__ import smoke_scene, smooth_scene
    rows = [_measure("smooth field, 97^3 nodes", *smooth_scene(smooth_grid, 97), 2, log)]
    smoke = smoke_scene(args, smoke_grid)
    if smoke is not None:
        rows.append(_measure("smoke.vdb", *smoke[:4], 4, log, args))
    return rows


def report(rows: list) -> list:
    if not rows:
        return []
    lines = [BEGIN, "## Discretisation: the tet split against the grid's trilinear interpolant", "",
             "A grid's truth is its trilinear interpolant; 5 or 6 tets per cell approximate it. RMSE over premultiplied "
             f"RGBA at {SIZE}^2 (every k-th pixel where k > 1) of the float64 tet reference and of tetvol (exact) "
             "against the float64 reference of the trilinear interpolant, and of tetvol against the tet reference "
             "(its integration error alone).", "",
             "| grid | split | tets | tet reference vs trilinear | tetvol vs trilinear | tetvol vs tet reference | k |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for row in rows:
        for split, r in row["splits"].items():
            lines.append(f"| {row['label']} | {split} | {r['tets']:,} | {r['tet_reference_vs_trilinear']:.2e} | "
                         f"{r['tetvol_vs_trilinear']:.2e} | {r['tetvol_vs_tet_reference']:.2e} | {row['stride']} |")
    for row in rows:
        if row.get("tetvol"):
            lines += _truth_comparison(row)
    machine = next((r.get("machine") for r in rows if r.get("machine")), None)
    if machine:
        lines += ["", f"Measured on {machine}."]
    return lines + ["", END, ""]


def _cycles_points(row) -> list:
    """(method, samples, 512^2 median seconds, 256^2 RMSE against the trilinear truth) of each Cycles
    configuration run for both."""
    runs = row.get("cycles", {}).get("runs", []) if isinstance(row.get("cycles"), dict) else []
    errors = {(r["method"], r["samples"]): r["error"]["rmse"] for r in runs if isinstance(r.get("error"), dict)}
    times = {(r["method"], r["samples"]): r["median_seconds"] for r in runs if r.get("median_seconds")}
    return sorted((k[0], k[1], times[k], errors[k]) for k in errors if k in times)


def headline(row) -> str:
    """Cycles' best error against the trilinear truth among its timed runs, and how much sooner tetvol
    (any mode, full split or the default tolerance) gets as close or closer."""
    points = _cycles_points(row)
    if not points or not row.get("tetvol"):
        return ""
    method, samples, seconds, error = min(points, key=lambda p: (p[3], p[2]))
    within = [e for e in row["tetvol"] if e["vs_trilinear"] <= error]
    if not within:
        return (f"Against the trilinear truth, Cycles' best timed error is {error:.2e} ({method}, {samples} spp, "
                f"{seconds:.1f} s at 512^2), below every tetvol row.")
    best = min(within, key=lambda e: e["frame_seconds"])
    what = "full split" if best["tolerance"] == 0 else f"tolerance {best['tolerance']:g}"
    return (f"Against the trilinear truth, Cycles' best timed error is {error:.2e} ({method}, {samples} spp, "
            f"{seconds:.1f} s at 512^2); tetvol ({best['mode']}, {what}) is closer, {best['vs_trilinear']:.2e}, "
            f"in {best['frame_seconds'] * 1e3:.0f} ms: {seconds / best['frame_seconds']:.0f}x faster.")


def _truth_comparison(row) -> list:
    lines = ["", f"{row['label']} against its trilinear truth, tetvol and Blender Cycles (CPU): frame at 512^2 "
             f"(median of 5), RMSE at {SIZE}^2 (every {row['stride']}th pixel).", "",
             "| renderer | configuration | tets | frame (s) | vs trilinear |", "|---|---|---:|---:|---:|"]
    for e in row["tetvol"]:
        what = "full split" if e["tolerance"] == 0 else f"tolerance {e['tolerance']:g}"
        lines.append(f"| tetvol | {e['mode']}, {what} | {e['tets']:,} | {e['frame_seconds']:.3f} | "
                     f"{e['vs_trilinear']:.2e} |")
    for method, samples, seconds, error in _cycles_points(row):
        lines.append(f"| Cycles | {method}, {samples} spp | | {seconds:.2f} | {error:.2e} |")
    text = headline(row)
    return lines + (["", text] if text else [])


def update_in_place(out: Path, rows) -> None:
    """This section of performance.md and the ``discretisation`` entry of performance.json, replaced in place."""
    from tetvol.bench.report import update_section
    update_section(out, BEGIN, END, report(rows), "discretisation", rows)


def main(argv=None) -> int:
    from tetvol.bench.report import run_grid_section
    return run_grid_section(argv, "python -m tetvol.bench.discretisation", __doc__, run, update_in_place)


if __name__ == "__main__":
    raise SystemExit(main())
