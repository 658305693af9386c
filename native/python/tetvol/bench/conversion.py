# SPDX-License-Identifier: GPL-3.0-or-later
"""Conversion beside rendering: how long a grid takes to become a renderable mesh, against one
steady frame of it, and the end-to-end time from a VDB file to pixels.

For each grid: ``tetvol.from_grid`` (median of three conversions), the first frame's field set-up
(the per-field vertex records, measured by an 8 x 8 frame right after the conversion), a steady
512^2 frame (median of five, the scene's camera and transfer function, pre-integrated, no early
termination), their ratio, and the render data per tet and the mesh's whole memory. For smoke.vdb
also the file read (Blender's OpenVDB module, to a dense array as the add-on reads it) and the
first 512^2 frame, which with the conversion make the time from file to pixels.

Run alone with ``python -m tetvol.bench.conversion --out docs`` (``--data``, ``--blender-python`` as
for the other grid sections): it updates this section of performance.md (the targets of grid
conversion and the conversion table) and performance.json's ``conversion`` entry."""
from __future__ import annotations

import json
import statistics
import time
from pathlib import Path

import tetvol

SCENES = Path(__file__).resolve().parent / "scenes"
BEGIN, END = "<!-- conversion rows: python -m tetvol.bench.conversion -->", "<!-- end of conversion rows -->"
#: The grids of the scenes issue (nodes per axis), where the caller names none.
GRIDS = (97, 129)


def measure(label, values, index_to_world, camera_json, tf, active, threads, log, read_seconds=None) -> dict:
    camera = tetvol.Camera.from_json(camera_json)
    converts = []
    for _ in range(3):
        start = time.perf_counter()
        mesh = tetvol.from_grid(values, index_to_world, active=active, threads=threads)
        converts.append(time.perf_counter() - start)
    field = tetvol.render(mesh, camera, 8, 8, tf=tf, threads=threads).stats["field_seconds"]
    start = time.perf_counter()
    first = tetvol.render(mesh, camera, 512, 512, tf=tf, threads=threads, early_termination=None)
    first_seconds = time.perf_counter() - start
    frames = [tetvol.render(mesh, camera, 512, 512, tf=tf, threads=threads, early_termination=None)
              .stats["wall_seconds"] for _ in range(5)]
    frame = statistics.median(frames)
    convert = statistics.median(converts)
    out = {"label": label, "shape": list(values.shape), "tets": mesh.num_tets, "points": mesh.num_points,
           "convert_seconds": convert,
           "convert_runs": converts, "field_seconds": field, "frame_seconds": frame, "frame_runs": frames,
           "first_frame_seconds": first_seconds, "ratio": (convert + field) / frame,
           "bytes_per_tet": mesh.bytes_per_tet, "memory_mib": mesh.memory_bytes / 2**20,
           "tets_per_second": mesh.num_tets / convert, "tet_steps": first.stats["tet_steps"]}
    if read_seconds is not None:
        out["read_seconds"] = read_seconds
        out["end_to_end_seconds"] = read_seconds + converts[0] + field + first_seconds
    log(f"  {label}: {mesh.num_tets:,} tets converted in {convert:.3f} s ({mesh.num_tets / convert / 1e6:.1f} M "
        f"tets/s) + field {field:.3f} s, frame {frame:.3f} s: ratio {out['ratio']:.2f}; "
        f"{mesh.bytes_per_tet:.1f} B/tet, {out['memory_mib']:.0f} MiB"
        + (f"; file to pixels {out['end_to_end_seconds']:.2f} s" if read_seconds is not None else ""))
    return out


def run(args, smooth_grid, smoke_grid, log) -> list:
    """The conversion rows: the smooth field on 97^3 and 129^3 nodes, and smoke.vdb."""
    spec = json.loads((SCENES / "smooth.json").read_text())
    tf = tetvol.TransferFunction.from_json(spec["tf"])
    rows = []
    log("conversion beside a frame")
    threads = getattr(args, "threads", 0)
    for n in getattr(args, "conversion_grids", GRIDS):
        values, m = smooth_grid(n)
        rows.append(measure(f"smooth field, {n}^3 nodes", values, m, spec["camera"], tf, None, threads, log))
    from tetvol.bench.common import smoke_scene
    smoke = smoke_scene(args, smoke_grid)
    if smoke is not None:
        values, m, camera_json, smoke_tf, dense = smoke
        read = float(dense["read_seconds"]) if "read_seconds" in dense else None
        rows.append(measure("smoke.vdb (culled to the TF)", values, m, camera_json, smoke_tf, (smoke_tf, []),
                            threads, log, read_seconds=read))
    return rows


def section(rows: list) -> list:
    """Markdown lines of the targets of grid conversion and the conversion table, between the markers."""
    if not rows:
        return []
    return [BEGIN, *targets(rows), *report(rows), END, ""]


def targets(rows: list) -> list:
    """The targets table of grid conversion: the 97^3 grid's conversion against a frame, and its render data."""
    grid = next((r for r in rows if r["shape"][0] == 97), None)
    if grid is None:
        return []
    return ["## Targets of grid conversion", "", "| target | floor | measured | met |", "|---|---|---|---|",
            f"| 97^3 grid: from_grid plus the first frame's field set-up, against one steady 512^2 frame | <= 2x | "
            f"{grid['ratio']:.2f}x ({grid['convert_seconds']:.3f} + {grid['field_seconds']:.3f} s against "
            f"{grid['frame_seconds']:.3f} s) | {'yes' if grid['ratio'] <= 2 else 'no'} |",
            f"| render data of a grid-derived mesh | <= 24 B/tet | {grid['bytes_per_tet']:.1f} B/tet (a volume; "
            f"isosurfaces add the gradients, 12 B per vertex: {12 * grid['points'] / grid['tets']:.1f} B/tet) | "
            f"{'yes' if grid['bytes_per_tet'] <= 24 else 'no'} |", ""]


def report(rows: list) -> list:
    """Markdown lines of the conversion section."""
    if not rows:
        return []
    lines = ["## Conversion beside a frame", "",
             "`tetvol.from_grid` builds the renderable mesh from the grid's structure in the core (tets, neighbours, "
             "boundary and Green–Gauss gradients from templates, in parallel; no validation pass). Conversion: median "
             "of three; field set-up: the first frame's per-field vertex records; frame: a steady 512^2 frame, median "
             "of five (pre-integrated, no early termination); ratio: (conversion + field set-up) / frame. Memory: "
             "everything the mesh holds (validated arrays, render data, the field).", "",
             "| grid | tets | conversion (s) | M tets/s | field set-up (s) | frame 512^2 (s) | ratio | render data "
             "(B/tet) | memory (MiB) |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['label']} | {r['tets']:,} | {r['convert_seconds']:.3f} | {r['tets_per_second'] / 1e6:.1f} | "
                     f"{r['field_seconds']:.3f} | {r['frame_seconds']:.3f} | {r['ratio']:.2f} | "
                     f"{r['bytes_per_tet']:.1f} | {r['memory_mib']:.0f} |")
    ends = [r for r in rows if "end_to_end_seconds" in r]
    for r in ends:
        lines += ["", f"{r['label']}, file to pixels: read {r['read_seconds']:.2f} s (Blender's OpenVDB, to a dense "
                  f"array), conversion {r['convert_runs'][0]:.2f} s, field set-up {r['field_seconds']:.3f} s, first "
                  f"512^2 frame {r['first_frame_seconds']:.2f} s: **{r['end_to_end_seconds']:.2f} s**."]
    return lines + [""]


def update_in_place(out: Path, rows) -> None:
    """This section of performance.md and the ``conversion`` entry of performance.json, replaced in place."""
    from tetvol.bench.report import update_section
    update_section(out, BEGIN, END, section(rows)[:-1], "conversion", rows)


def main(argv=None) -> int:
    from tetvol.bench.report import run_grid_section
    return run_grid_section(argv, "python -m tetvol.bench.conversion", __doc__, run, update_in_place)


if __name__ == "__main__":
    raise SystemExit(main())
