# SPDX-License-Identifier: GPL-3.0-or-later
"""The series rows: a time series of 24 .vtu files rendered by ``tetvol.render_series`` serially in
one process (each render on every core) and on a Dask LocalCluster of two worker processes (each
render on its share of the cores), with the images of both compared pixel for pixel.

The series: the Blunt Fin (PLOT3D, 6 tets per cell) written as 24 .vtu files whose density is the
real field plus a pulse that travels along the fin from step to step, so each frame differs and
each task must load (meshio's XML parsing and tetvol's preprocessing) and render its own step.
Times: wall clock of the whole call, cluster start-up and shut-down included for the cluster, the
median of the runs (``--repeats``). Run alone with ``python -m tetvol.bench.series --out docs``;
``python -m tetvol.bench`` runs it too.
"""
from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

import tetvol
from tetvol.bench.common import SCENES, default_paths

BEGIN, END = "<!-- series rows: python -m tetvol.bench.series -->", "<!-- end of series rows -->"
STEPS, SIZE = 24, 512


def write_series(data: Path, folder: Path) -> tuple:
    """The 24 .vtu steps in ``folder``; (paths, camera, transfer function, tets)."""
    spec = json.loads((SCENES / "bluntfin.json").read_text())
    mesh = tetvol.load(data / spec["xyz"], q=data / spec["q"])
    base = mesh.field_values(spec["field"])
    x = mesh.points[:, 0]
    lo, hi = float(x.min()), float(x.max())
    paths = []
    for step in range(STEPS):
        centre = lo + (hi - lo) * step / (STEPS - 1)
        pulse = 1.5 * np.exp(-((x - centre) / (0.08 * (hi - lo))) ** 2)
        stepped = tetvol.TetMesh(mesh.points, mesh.tets, {spec["field"]: base + pulse})
        path = folder / f"bluntfin_{step:04d}.vtu"
        tetvol.save(stepped, path)
        paths.append(path)
    return paths, tetvol.Camera.from_json(spec["camera"]), tetvol.TransferFunction.from_json(spec["tf"]), mesh.num_tets


def run(args, log) -> dict | None:
    if args.data is None or not (args.data / "bluntfinxyz.bin").is_file():
        log("series: skipped (no Blunt Fin data)")
        return None
    import importlib.util
    if importlib.util.find_spec("distributed") is None:   # (a dependency of tetvol; the rows need it)
        log("series: skipped (Dask distributed is not installed)")
        return None
    import OpenImageIO as oiio
    repeats = max(1, getattr(args, "repeats", 3))
    work = Path(tempfile.mkdtemp(prefix="tetvol-series-"))
    paths, camera, tf, tets = write_series(args.data, work)
    series = tetvol.load_series(paths[0])
    out = {"steps": STEPS, "size": SIZE, "tets": tets, "workers": 2, "runs": {}}
    images = {}
    for label, options in (("serial", dict(workers=0)), ("LocalCluster, 2 workers", dict(workers=2))):
        folder = work / label.split(",")[0].lower().replace(" ", "_")
        folder.mkdir()
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            results = tetvol.render_series(series, str(folder / "frame_{step:04d}.exr"), camera, SIZE, SIZE, tf=tf,
                                           **options)
            times.append(time.perf_counter() - start)
        per_frame = statistics.median(r["seconds"] for r in results)
        out["runs"][label] = {"seconds": statistics.median(times), "all_seconds": times,
                              "frame_seconds": per_frame}
        images[label] = [np.asarray(oiio.ImageBuf(r["out"]).get_pixels(oiio.FLOAT)) for r in results]
        log(f"  series {label}: {statistics.median(times):.2f} s for {STEPS} frames (a frame's task {per_frame:.2f} s)")
    from distributed import Client, LocalCluster
    start = time.perf_counter()   # what a call pays before its first frame and after its last
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as local:
        with Client(local) as client:
            client.submit(int, 1).result()
    out["cluster_start_stop_seconds"] = time.perf_counter() - start
    serial, cluster = images["serial"], images["LocalCluster, 2 workers"]
    out["identical"] = all(np.array_equal(a, b) for a, b in zip(serial, cluster))
    log(f"  series: cluster frames identical to the serial ones: {out['identical']}")
    from tetvol.bench import machine
    info = machine.describe()
    out["machine"] = f"{info['cpu']}, {info['cores']} cores; {info['date']}"
    return out


def report(rows: dict | None) -> list:
    if not rows:
        return []
    serial, cluster = rows["runs"]["serial"], rows["runs"]["LocalCluster, 2 workers"]
    lines = [BEGIN, "## A series on Dask", "",
             f"`tetvol.render_series` over {rows['steps']} .vtu steps of the Blunt Fin ({rows['tets']:,} tets, a "
             f"pulse travelling along it), {rows['size']}^2 EXR frames; wall time of the whole call (the cluster's "
             "start and shut-down included), median of the runs. A frame's task loads its step (meshio's XML "
             "parsing and tetvol's preprocessing) and renders it.", "",
             "| where | wall (s) | a frame's task (s) |", "|---|---:|---:|",
             f"| serial, in one process (each render on every core) | {serial['seconds']:.2f} | "
             f"{serial['frame_seconds']:.2f} |",
             f"| LocalCluster, 2 worker processes (each render on one core) | {cluster['seconds']:.2f} | "
             f"{cluster['frame_seconds']:.2f} |", "",
             f"The cluster's frames are {'identical to' if rows['identical'] else 'NOT identical to'} the serial "
             "run's, pixel for pixel. tests/test_series_render.py kills one of the two workers mid-run and checks "
             "the same.", "",
             f"Here the cluster takes {cluster['seconds'] / serial['seconds']:.2f}x the serial time: a render already "
             "uses every core of one process, so two workers on two cores gain only where a step's loading runs on "
             "one core, and starting and stopping the cluster (two worker processes that import tetvol, then one "
             f"task) takes {rows['cluster_start_stop_seconds']:.1f} s of each call. The cluster is for more cores than "
             "one process uses well, and for machines beyond this one (`scheduler=`)."]
    if rows.get("machine"):
        lines += ["", f"Measured on {rows['machine']}."]
    return lines + ["", END, ""]


def update_in_place(out: Path, rows) -> None:
    from tetvol.bench.report import update_section
    update_section(out, BEGIN, END, report(rows), "series", rows)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tetvol.bench.series", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("docs"))
    parser.add_argument("--data", type=Path, default=None)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    default_paths(args)
    rows = run(args, lambda text: print(text, flush=True))
    if rows is None:
        return 1
    update_in_place(args.out, rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
