# SPDX-License-Identifier: GPL-3.0-or-later
"""The viewport rows: smoke.vdb in a 640x360 view, its conversion cached, rendered as the add-on's
Rendered viewport renders it (``tetvol.progressive``: one background runner, coarse passes first).

- A transfer-function edit: time from submitting the new job to its first (coarse) image and to
  the full-resolution image (one sample), median of nine edits alternating between two transfer
  functions over the same cells (no conversion, as in the add-on's cache).
- Orbiting: the view turns around the volume with a new camera every 1/60 s for three seconds (a
  mouse drag); each new view cancels the job in flight once its coarse pass is done (that pass is
  never cancelled: see tetvol.progressive); counted: coarse images of distinct views
  finished per second.

Left out (Blender's share, on its main thread): reading the scene, fitting the ramp and curve to
the transfer function, and the texture upload of each image. Run alone with
``python -m tetvol.bench.viewport --data DIR --out docs``: it updates this section of
performance.md and performance.json in place; ``python -m tetvol.bench`` runs it too.
"""
from __future__ import annotations

import argparse
import json
import math
import statistics
import threading
import time
from pathlib import Path

import numpy as np

import tetvol
from tetvol import progressive

SCENES = Path(__file__).resolve().parent / "scenes"
SIZE = (640, 360)
BEGIN, END = "<!-- viewport rows: python -m tetvol.bench.viewport -->", "<!-- end of viewport rows -->"


def _orbit_camera(spec: dict, angle: float) -> tetvol.Camera:
    eye, target = np.array(spec["eye"], float), np.array(spec["target"], float)
    offset = eye - target
    c, s = math.cos(angle), math.sin(angle)
    turned = np.array([c * offset[0] + s * offset[2], offset[1], -s * offset[0] + c * offset[2]])  # about +Y (up)
    return tetvol.Camera.from_json({**spec, "eye": (target + turned).tolist()})


class _Watch:
    """Times each job's passes as they are published."""

    def __init__(self):
        self.lock = threading.Lock()
        self.events = []   # (job, pass, seconds since the job was submitted)

    def job(self, tag, submitted, scene, camera, plan, threads):
        def run(cancelled):
            def publish(step, result):
                with self.lock:
                    self.events.append((tag, step, time.perf_counter() - submitted))
            progressive.render_progressively(scene, lambda step: camera, plan, publish, cancelled, threads=threads)
        return run


def run(args, smoke_grid, log) -> dict | None:
    spec = json.loads((SCENES / "smoke.json").read_text())
    dense = smoke_grid(args.data / spec["file"], spec["grid"], args.blender_python) if args.data else None
    if dense is None:
        log("viewport: skipped (no smoke.vdb or no Blender Python to read it)")
        return None
    log("viewport: smoke.vdb at 640x360")
    tf = tetvol.TransferFunction.from_json(spec["tf"])
    warm = tetvol.TransferFunction(np.column_stack([tf.points[:, 0], tf.points[:, 1:4][:, ::-1], tf.points[:, 4]]))
    mesh = tetvol.from_grid(dense["values"], dense["index_to_world"], active=(tf, []))
    camera = tetvol.Camera.from_json(spec["camera"])
    width, height = SIZE
    plan = progressive.passes(width, height, 1)
    threads = args.threads
    runner = progressive.LatestJobRunner(name="tetvol-bench-viewport")
    watch = _Watch()
    try:
        first = tetvol.Scene()
        first.add(mesh, tf=tf)
        tetvol.render(first, camera, width, height, threads=threads)   # field set-up and psi table, once
        coarse, full = [], []
        for i in range(9):
            scene = tetvol.Scene()   # a new transfer function over the kept cells: what an edit builds
            submitted = time.perf_counter()
            scene.add(mesh, tf=warm if i % 2 == 0 else tf)
            runner.submit(watch.job(("edit", i), submitted, scene, camera, plan, threads))
            runner.wait_idle(60)
            mine = [(step, t) for tag, step, t in watch.events if tag == ("edit", i)]
            coarse.append(mine[0][1])
            full.append(next(t for step, t in mine if step.pixel_size == 1))
        scene = tetvol.Scene()
        scene.add(mesh, tf=tf)
        duration, interval = 3.0, 1.0 / 60.0
        start = time.perf_counter()
        views = 0
        while time.perf_counter() - start < duration:
            camera_now = _orbit_camera(spec["camera"], 0.5 * (time.perf_counter() - start))
            runner.submit(watch.job(("orbit", views), time.perf_counter(), scene, camera_now, plan, threads))
            views += 1
            time.sleep(interval)
        orbit_seconds = time.perf_counter() - start
        runner.wait_idle(60)
        with watch.lock:
            shown = {tag for tag, step, _ in watch.events if tag[0] == "orbit" and step == plan[0]}
            latency = [t for tag, step, t in watch.events if tag[0] == "orbit" and step == plan[0]]
    finally:
        runner.stop()
    out = {"size": list(SIZE), "tets": mesh.num_tets, "first_pass": [plan[0].width, plan[0].height],
           "passes": len(plan), "edit_first_image_seconds": statistics.median(coarse),
           "edit_full_image_seconds": statistics.median(full), "edit_runs": len(coarse),
           "orbit_views_submitted": views, "orbit_coarse_images": len(shown),
           "orbit_coarse_per_second": len(shown) / orbit_seconds,
           "orbit_coarse_latency_seconds": statistics.median(latency) if latency else None}
    log(f"  edit: first image {out['edit_first_image_seconds'] * 1e3:.0f} ms, full {out['edit_full_image_seconds']:.2f} s;"
        f" orbit: {out['orbit_coarse_per_second']:.1f} coarse images/s")
    return out


def report(rows: dict | None) -> list:
    """Markdown lines of the viewport section (between markers, so it can be updated alone)."""
    if not rows:
        return []
    w, h = rows["size"]
    cw, ch = rows["first_pass"]
    edit1, edit2, orbit = rows["edit_first_image_seconds"], rows["edit_full_image_seconds"], rows["orbit_coarse_per_second"]
    return [BEGIN, "## Viewport (Rendered mode)", "",
            f"smoke.vdb ({rows['tets']:,} tets, conversion cached) in a {w}x{h} view through `tetvol.progressive` as "
            f"the add-on's viewport runs it: {rows['passes']} passes from {cw}x{ch} (large pixels) to {w}x{h}. "
            "Blender's main-thread share (reading the scene, fitting the ramp, uploading the texture) is not in "
            f"these times. Edit: median of {rows['edit_runs']} transfer-function edits. Orbit: a new view every "
            f"1/60 s for three seconds ({rows['orbit_views_submitted']} views), each cancelling the one in flight once its "
            "coarse pass is done."
            + (f" Measured on {rows['machine']}." if rows.get("machine") else ""), "",
            "| target | floor | measured | met |", "|---|---|---|---|",
            f"| first coarse image after a transfer-function edit | <= 100 ms | {edit1 * 1e3:.0f} ms | "
            f"{'yes' if edit1 <= 0.1 else 'no'} |",
            f"| full resolution after the edit | <= 1 s | {edit2:.2f} s | {'yes' if edit2 <= 1.0 else 'no'} |",
            f"| orbiting: coarse images of distinct views per second | >= 10 | {orbit:.1f} (median latency "
            f"{(rows['orbit_coarse_latency_seconds'] or 0) * 1e3:.0f} ms) | {'yes' if orbit >= 10 else 'no'} |",
            "", END, ""]


def update_in_place(out: Path, rows) -> None:
    """This section of performance.md and the ``viewport`` entry of performance.json, replaced in place."""
    from tetvol.bench.report import update_section
    update_section(out, BEGIN, END, report(rows), "viewport", rows)


def main(argv=None) -> int:
    from tetvol.bench import machine
    from tetvol.bench.common import default_paths, smoke_grid
    parser = argparse.ArgumentParser(prog="python -m tetvol.bench.viewport", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("docs"))
    parser.add_argument("--data", type=Path, default=Path("..") / "shared" / "data")
    parser.add_argument("--threads", type=int, default=0)
    parser.add_argument("--blender-python", type=Path, default=None)
    args = parser.parse_args(argv)
    default_paths(args)
    rows = run(args, smoke_grid, lambda text: print(text, flush=True))
    if rows is None:
        return 1
    info = machine.describe()
    rows["machine"] = f"{info['cpu']}, {info['cores']} cores, {info['memory_gib']} GiB; {info['date']}"
    update_in_place(args.out, rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
