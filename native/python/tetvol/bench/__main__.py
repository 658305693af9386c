# SPDX-License-Identifier: GPL-3.0-or-later
"""Speed against error: ``python -m tetvol.bench --out docs``.

Times preprocessing and rendering of the benchmark scenes (Blunt Fin, post.vtk and smoke.vdb from
the shared data folder, a non-convex torus, and smooth analytic fields of about 100k, 1M and 5M
tets; cameras and transfer functions in ``scenes/*.json``) at 512^2 and 1024^2, and measures every
method's error at 256^2 against the float64 reference (tetvol.reference) and, for the
analytic fields, against the integral over the analytic field itself (tetvol.bench.analytic).
Peers on the same scene, camera and transfer function: VTK's unstructured-grid mappers on the 1M
scene, and Blender Cycles on the CPU (tetvol.bench.cycles_runner, run with the bpy environment's
Python) on the 1M scene written as a VDB and on smoke.vdb. Writes performance.md,
performance.json, speed_vs_error.png and montage.png into --out.

Timing: a first frame (with the per-field set-up and the psi table) is
reported apart; then the median, minimum and maximum of --repeats steady
frames (5 for VTK and Cycles). Error: RMSE, max abs and PSNR over premultiplied RGBA.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

import tetvol
from tetvol import reference
from tetvol.bench import machine

SCENES = Path(__file__).resolve().parent / "scenes"


def smooth_field(x, y, z):
    return np.sin(4 * x) * np.cos(3 * y) + 0.5 * np.sin(5 * z) + x * y


CACHE = Path("build") / "bench"


def smoke_grid(path: Path, grid: str, blender_python: Path | None):
    """The dense grid of a VDB file, read by Blender's OpenVDB module in a separate process (the
    core's environment has no OpenVDB), cached under build/bench; None where that cannot run."""
    if not path.is_file() or blender_python is None:
        return None
    CACHE.mkdir(parents=True, exist_ok=True)
    out = CACHE / f"{path.stem}_{grid}_{int(path.stat().st_mtime)}.npz"
    if not out.is_file():
        import subprocess
        subprocess.run([str(blender_python), str(CYCLES_RUNNER), "dump", str(path), grid, str(out)], check=True,
                       capture_output=True)
    return np.load(out)


CYCLES_RUNNER = Path(__file__).resolve().parent / "cycles_runner.py"


def set_cycles_arguments(args) -> None:
    """The Cycles runs every comparison uses: Blender 5.0's default volume integration (null
    scattering, unbiased) and its optional ray marching at the voxel step and at a quarter of it;
    sample counts for the 256^2 error and the 512^2 timing (median of 5 after a first)."""
    args.error_size = 256
    args.cycles_configs = (
        {"biased": False, "step_rate": 1.0, "error_samples": (4, 16, 64, 256), "time_samples": (4, 16, 64)},
        {"biased": True, "step_rate": 1.0, "error_samples": (4, 16, 64), "time_samples": (4, 16)},
        {"biased": True, "step_rate": 0.25, "error_samples": (4, 16), "time_samples": (4,)},
    )
    args.cycles_sizes = (512,)
    args.cycles_repeats = 5


def smooth_grid(n: int) -> tuple:
    axis = np.linspace(-1.0, 1.0, n)
    x, y, z = np.meshgrid(axis, axis, axis, indexing="ij")
    h = 2.0 / (n - 1)
    return smooth_field(x, y, z), np.array([[h, 0, 0, -1], [0, h, 0, -1], [0, 0, h, -1], [0, 0, 0, 1.0]])


def smooth_scene(smooth_grid, n: int) -> tuple:
    """(values, index_to_world, camera JSON, transfer function) of the smooth test field on n^3 nodes."""
    spec = json.loads((SCENES / "smooth.json").read_text())
    values, m = smooth_grid(n)
    return values, m, spec["camera"], tetvol.TransferFunction.from_json(spec["tf"])


def smoke_scene(args, smoke_grid) -> tuple | None:
    """(values, index_to_world, camera JSON, transfer function, the dense grid's file) of smoke.vdb's
    dense grid (read as smoke_grid reads it), or None without the data or Blender's Python."""
    smoke = json.loads((SCENES / "smoke.json").read_text())
    dense = smoke_grid(args.data / smoke["file"], smoke["grid"], args.blender_python) if args.data else None
    if dense is None:
        return None
    return (np.asarray(dense["values"]), np.asarray(dense["index_to_world"]), smoke["camera"],
            tetvol.TransferFunction.from_json(smoke["tf"]), dense)


def load_scene(name: str, data_dir: Path | None, blender_python: Path | None = None):
    """(label, mesh, field, camera JSON, transfer function, build seconds) of a benchmark scene."""
    if name.startswith("smooth"):
        spec = json.loads((SCENES / "smooth.json").read_text())
        values, m = smooth_grid(spec["grids"][name.split("_")[1]])
        start = time.perf_counter()
        mesh = tetvol.from_grid(values, m, split=6)
        build = time.perf_counter() - start
        return f"smooth field, {mesh.num_tets / 1e6:.2f}M tets", mesh, "value", spec["camera"], \
            tetvol.TransferFunction.from_json(spec["tf"]), build
    if name == "torus":
        from tetvol.bench.torus import torus_mesh
        spec = json.loads((SCENES / "torus.json").read_text())
        start = time.perf_counter()
        mesh = torus_mesh(**spec["mesh"])
        build = time.perf_counter() - start
        return "torus (non-convex)", mesh, "value", spec["camera"], tetvol.TransferFunction.from_json(spec["tf"]), \
            build
    if data_dir is None or not data_dir.is_dir():
        return None
    if name == "bluntfin":
        spec = json.loads((SCENES / "bluntfin.json").read_text())
        start = time.perf_counter()
        mesh = tetvol.load(data_dir / spec["xyz"], q=data_dir / spec["q"])
        build = time.perf_counter() - start
        return "Blunt Fin (PLOT3D)", mesh, spec["field"], spec["camera"], tetvol.TransferFunction.from_json(spec["tf"]), \
            build
    if name == "smoke":
        spec = json.loads((SCENES / "smoke.json").read_text())
        dense = smoke_grid(data_dir / spec["file"], spec["grid"], blender_python)
        if dense is None:
            return None
        tf = tetvol.TransferFunction.from_json(spec["tf"])
        start = time.perf_counter()
        mesh = tetvol.from_grid(dense["values"], dense["index_to_world"], active=(tf, []))
        build = time.perf_counter() - start
        return "smoke.vdb (OpenVDB, culled to the TF)", mesh, "value", spec["camera"], tf, build
    if name == "post":
        spec = json.loads((SCENES / "post.json").read_text())
        start = time.perf_counter()
        mesh = tetvol.load(data_dir / spec["file"])
        build = time.perf_counter() - start
        values = mesh.point_data[spec["field"]]
        lo, hi = np.percentile(values, [5, 95])
        points = [[lo + v * (hi - lo), r, g, b, tau] for v, r, g, b, tau in spec["tf"]["points"]]
        return "post.vtk (LOX post)", mesh, spec["field"], spec["camera"], tetvol.TransferFunction(points), build
    raise ValueError(name)


def error_metrics(image: np.ndarray, ref: np.ndarray) -> dict:
    diff = np.asarray(image, dtype=np.float64) - ref
    rmse = float(np.sqrt(np.mean(diff * diff)))
    return {"rmse": rmse, "max_abs": float(np.abs(diff).max()),
            "psnr": float(20 * math.log10(1.0 / rmse)) if rmse > 0 else float("inf")}


def cpu_ticks() -> tuple:
    """(steal, total) clock ticks of all CPUs from /proc/stat: time the hypervisor gave our virtual
    CPUs to other guests, which slows a frame without any change in tetvol (None where unreadable)."""
    try:
        with open("/proc/stat") as f:
            fields = [int(x) for x in f.readline().split()[1:]]
        return fields[7], sum(fields[:8])
    except (OSError, ValueError, IndexError):
        return None


def time_frames(mesh, camera, size, repeats, **kwargs) -> dict:
    first = tetvol.render(mesh, camera, size, size, **kwargs)
    walls, natives = [], []
    before = cpu_ticks()
    for _ in range(repeats):
        result = tetvol.render(mesh, camera, size, size, **kwargs)
        walls.append(result.stats["wall_seconds"])
        natives.append(result.stats["render_seconds"])
    after = cpu_ticks()
    steal = None
    if before and after and after[1] > before[1]:
        steal = (after[0] - before[0]) / (after[1] - before[1])
    stats = result.stats
    return {
        "steal_fraction": steal,
        "size": size,
        "first_seconds": first.stats["wall_seconds"],
        "median_seconds": statistics.median(walls),
        "min_seconds": min(walls),
        "max_seconds": max(walls),
        "tet_steps": stats["tet_steps"],
        "tet_steps_per_second": stats["tet_steps"] / statistics.median(natives),
        "threads": stats["threads"],
        "simd": stats["simd"],
        "bytes_per_tet": stats["bytes_per_tet"],
    }


METHODS = {
    # name: render keyword arguments. "table only" and "closed forms only" switch off the
    # thin-segment polynomials (kernels/psi.h), so the psi table sizes and the closed forms are
    # measured on their own.
    "preint-512": dict(mode="preint", psi_size=512, early_termination=None),
    "exact": dict(mode="exact", early_termination=None),
    "preint-256, table only": dict(mode="preint", psi_size=256, early_termination=None, thin_polynomial=False),
    "preint-512, table only": dict(mode="preint", psi_size=512, early_termination=None, thin_polynomial=False),
    "preint-1024, table only": dict(mode="preint", psi_size=1024, early_termination=None, thin_polynomial=False),
    "exact, closed forms only": dict(mode="exact", early_termination=None, thin_polynomial=False),
    "preint-512, ERT 0.99": dict(mode="preint", psi_size=512, early_termination=0.99),
    "exact, ERT 0.99": dict(mode="exact", early_termination=0.99),
}


def run_scene(name, args, log) -> dict | None:
    loaded = load_scene(name, args.data, args.blender_python)
    if loaded is None:
        log(f"{name}: skipped (no data in {args.data})")
        return None
    label, mesh, field, camera_json, tf, build_seconds = loaded
    camera = tetvol.Camera.from_json(camera_json)
    log(f"{label}: {mesh.num_tets:,} tets, built in {build_seconds:.2f} s")
    scene = {"name": name, "label": label, "tets": mesh.num_tets, "points": mesh.num_points,
             "load_seconds": build_seconds, "construction_seconds": mesh._native.construction_seconds,
             "geometry_seconds": mesh._native.geometry_seconds, "camera": camera_json, "tf": tf.to_json(),
             "methods": {}}
    common = dict(tf=tf, field=field, threads=args.threads)
    # Per-field preprocessing happens on the first render; time it on its own.
    field_run = tetvol.render(mesh, camera, 8, 8, **common)
    scene["field_seconds"] = field_run.stats["field_seconds"]
    pre = mesh.preprocessing_seconds + scene["field_seconds"]
    scene["preprocessing_seconds"] = pre
    scene["preprocessing_tets_per_second"] = mesh.num_tets / pre
    scene["bytes_per_tet"] = mesh.bytes_per_tet
    log(f"  preprocessing {pre:.3f} s ({mesh.num_tets / pre / 1e6:.2f} M tets/s), {mesh.bytes_per_tet:.1f} B/tet")

    size_err = args.error_size
    stride = max(1, int(round(math.sqrt(mesh.num_tets / args.reference_budget))))
    if args.no_reference:
        ref = None
    else:
        start = time.perf_counter()
        ref, _ = reference.render_reference(mesh.points, mesh.tets, mesh.point_data[field], camera_json, size_err,
                                            size_err, tf=tf.points, stride=stride)
        scene["reference"] = {"size": size_err, "stride": stride, "seconds": time.perf_counter() - start,
                              "order": 16}
        where = "every pixel" if stride == 1 else f"one pixel in {stride} x {stride}"
        log(f"  reference {size_err}^2 ({where}): {scene['reference']['seconds']:.1f} s")
        if name == args.convergence_scene:
            low, _ = reference.render_reference(mesh.points, mesh.tets, mesh.point_data[field], camera_json, size_err,
                                                size_err, tf=tf.points, stride=stride, order=8)
            scene["reference"]["order8_vs_order16_max_abs"] = float(np.abs(low - ref).max())
            log(f"  reference converged: order 8 vs 16 differ by {scene['reference']['order8_vs_order16_max_abs']:.1e}")
    rows = reference.sample_pixels(size_err, stride)
    truth = None
    if name.startswith("smooth") and not args.no_reference:
        truth = analytic_truth(name, camera_json, tf, size_err, stride, scene, args, log)
    images = {}

    for method, options in METHODS.items():
        entry = {"options": {k: v for k, v in options.items()}}
        if ref is not None:
            image = tetvol.render(mesh, camera, size_err, size_err, **common, **options).rgba
            images[f"tetvol {method}"] = image
            entry["error"] = error_metrics(image[np.ix_(rows, rows)], ref)
            if truth is not None:
                entry["error_analytic"] = error_metrics(image[np.ix_(rows, rows)], truth)
        entry["frames"] = [time_frames(mesh, camera, size, args.repeats, **common, **options) for size in args.sizes]
        scene["methods"][method] = entry
        err = f"RMSE {entry['error']['rmse']:.2e}" if ref is not None else ""
        times = ", ".join(f"{f['size']}^2 {f['median_seconds'] * 1e3:.0f} ms ({f['tet_steps_per_second'] / 1e6:.0f} M "
                          f"steps/s)" for f in entry["frames"])
        log(f"  tetvol {method}: {times} {err}")

    if not args.no_vtk and (name in args.vtk_scenes or name in args.vtk_partial_scenes):
        methods = args.vtk_methods if name in args.vtk_scenes else ("raycast_partial",)
        scene["vtk"] = run_vtk(mesh, field, camera_json, tf, ref, rows, args, log, truth, images, methods)
    if name in args.cycles_scenes and not args.no_cycles:
        scene["cycles"] = run_cycles(name, camera_json, tf, ref, truth, rows, args, log, images)
    import resource
    scene["process_peak_rss_mib"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    scene["_images"] = images
    if name == args.reorder_scene:
        scene["reorder"] = reorder_experiment(mesh, field, camera, tf, args, log)
    return scene


def analytic_truth(name, camera_json, tf, size, stride, scene, args, log):
    """The integral over the analytic field itself (tetvol.bench.analytic), shown converged."""
    from tetvol.bench import analytic
    start = time.perf_counter()
    truth = analytic.render_analytic(smooth_field, (-1, -1, -1), (1, 1, 1), camera_json, size, tf.points, stride,
                                     steps=4096)
    scene["analytic"] = {"steps": 4096, "seconds": time.perf_counter() - start}
    if name == args.convergence_scene:
        half = analytic.render_analytic(smooth_field, (-1, -1, -1), (1, 1, 1), camera_json, size, tf.points, stride,
                                        steps=2048)
        scene["analytic"]["steps_2048_vs_4096_max_abs"] = float(np.abs(half - truth).max())
    log(f"  analytic truth ({scene['analytic']['seconds']:.1f} s)"
        + (f", 2048 vs 4096 steps differ by {scene['analytic']['steps_2048_vs_4096_max_abs']:.1e}"
           if "steps_2048_vs_4096_max_abs" in scene["analytic"] else ""))
    return truth


def cycles_method(run) -> str:
    return f"ray marching, step rate {run['step_rate']:g}" if run["biased"] else "null scattering"


def run_cycles(name, camera_json, tf, ref, truth, rows, args, log, images, grid=None) -> dict:
    """Blender Cycles on the CPU (tetvol.bench.cycles_runner in the bpy environment) rendering the
    same field as an OpenVDB volume with tetvol's emission-absorption model. ``grid``: the caller's
    own volume instead of the named scene's, {"values", "index_to_world"} and optionally "fields"
    (further grids on the same nodes, by name), "clip_box" (world (lo, hi)) and "emission"
    (cycles_runner's {"attribute", "intensity", "temperature"}), written to a VDB in the run's folder."""
    import subprocess
    import tempfile
    if args.blender_python is None:
        log("  Cycles: skipped (no Blender Python; run scripts/setup.sh or pass --blender-python)")
        return {"error": "no Blender Python"}
    work = Path(tempfile.mkdtemp(prefix="tetvol-cycles-"))
    points = tf.points
    job = {"tf": points.tolist(), "low": float(points[0, 0]), "high": float(points[-1, 0]), "camera": camera_json,
           "out": str(work)}
    if grid is not None:
        np.savez(work / "grid.npz", values=grid["values"], index_to_world=grid["index_to_world"],
                 **grid.get("fields", {}))
        job.update(vdb=str(work / "grid.vdb"), values=str(work / "grid.npz"))
        job.update({key: grid[key] for key in ("clip_box", "emission") if grid.get(key) is not None})
    elif name.startswith("smooth"):
        spec = json.loads((SCENES / "smooth.json").read_text())
        values, m = smooth_grid(spec["grids"][name.split("_")[1]])
        np.savez(work / "grid.npz", values=values, index_to_world=m)
        job.update(vdb=str(work / "grid.vdb"), values=str(work / "grid.npz"), clip_box=[[-1, -1, -1], [1, 1, 1]])
    else:
        spec = json.loads((SCENES / f"{name}.json").read_text())
        job["vdb"] = str(args.data / spec["file"])
    out = {"notes": ["Cycles samples the grid trilinearly (tetvol: linearly on the tets over the same nodes); on the "
                     "analytic scenes the error against the analytic truth compares both discretisations fairly",
                     "pixel filter 0.01 px, so samples go through pixel centres; denoising and adaptive sampling off",
                     "the analytic scenes' shader is confined to the field's box [-1, 1]^3 (Cycles samples half a "
                     "voxel beyond the outermost voxel centres)"],
           "runs": []}
    runs = []
    for sizes, which, repeats in (((args.error_size,), "error_samples", 0),
                                  (tuple(args.cycles_sizes), "time_samples", args.cycles_repeats)):
        configs = [{"biased": c["biased"], "step_rate": c["step_rate"], "samples": list(c[which])}
                   for c in args.cycles_configs if c[which]]
        (work / "job.json").write_text(json.dumps({**job, "sizes": list(sizes), "configs": configs,
                                                   "repeats": repeats}))
        done = subprocess.run([str(args.blender_python), str(CYCLES_RUNNER), str(work / "job.json")],
                              capture_output=True, text=True)
        if done.returncode != 0:
            log(f"  Cycles: failed ({done.stderr.strip().splitlines()[-1] if done.stderr.strip() else done.returncode})")
            return {"error": done.stderr[-2000:]}
        result = json.loads((work / "cycles_result.json").read_text())
        out["blender"] = result["blender"]
        if result.get("peak_hwm_mib"):
            out["peak_hwm_mib"] = max(out.get("peak_hwm_mib", 0), result["peak_hwm_mib"])
        runs += result["runs"]
    import OpenImageIO as oiio
    for run in runs:
        entry = {k: run[k] for k in ("size", "biased", "step_rate", "samples", "first_seconds", "median_seconds",
                                     "seconds")}
        entry["method"] = cycles_method(run)
        if run["size"] == args.error_size and ref is not None:
            image = np.asarray(oiio.ImageBuf(run["image"]).get_pixels(oiio.FLOAT), dtype=np.float64)
            entry["error"] = error_metrics(image[np.ix_(rows, rows)], ref)
            if truth is not None:
                entry["error_analytic"] = error_metrics(image[np.ix_(rows, rows)], truth)
            images[f"Cycles {entry['method']}, {run['samples']} spp"] = image.astype(np.float32)
            log(f"  Cycles {entry['method']}, {run['samples']} spp: RMSE {entry['error']['rmse']:.2e}"
                + (f", against the analytic truth {entry['error_analytic']['rmse']:.2e}" if truth is not None else ""))
        elif run["median_seconds"] is not None:
            log(f"  Cycles {entry['method']}, {run['samples']} spp, {run['size']}^2: "
                f"{run['median_seconds'] * 1e3:.0f} ms (first {run['first_seconds'] * 1e3:.0f} ms)")
        out["runs"].append(entry)
    return out


def run_vtk(mesh, field, camera_json, tf, ref, rows, args, log, truth=None, images=None, methods=None) -> dict:
    try:
        from tetvol.bench import vtk_peer
    except ImportError as error:
        log(f"  VTK: not available ({error})")
        return {"error": str(error)}
    out = {}
    points, tets, values = np.asarray(mesh.points), np.asarray(mesh.tets), np.asarray(mesh.point_data[field])
    for method in methods or args.vtk_methods:
        entry = {}
        try:
            frames = []
            for size in (args.vtk_sizes_partial if method == "raycast_partial" else args.vtk_sizes):
                result = vtk_peer.render_vtk(points, tets, values, camera_json, size, size, tf.points, method,
                                             repeats=args.vtk_repeats)
                if "error" in result:
                    raise RuntimeError(result["error"])
                frames.append({"size": size, "first_seconds": result["first_seconds"],
                               "median_seconds": statistics.median(result["seconds"]),
                               "min_seconds": min(result["seconds"]), "max_seconds": max(result["seconds"])})
                entry["notes"] = result.get("notes", [])
            entry["frames"] = frames
            if ref is not None:
                small = vtk_peer.render_vtk(points, tets, values, camera_json, args.error_size, args.error_size,
                                            tf.points, method, repeats=0)
                entry["error"] = error_metrics(small["rgba"][np.ix_(rows, rows)], ref)
                if truth is not None:
                    entry["error_analytic"] = error_metrics(small["rgba"][np.ix_(rows, rows)], truth)
                if images is not None:
                    images[f"VTK {method}"] = np.asarray(small["rgba"], dtype=np.float32)
                if method.startswith("raycast"):
                    # The integrator's own accuracy, without VTK's display resampling (2 x 2 rays per pixel,
                    # each pixel read from the ray through its centre; see vtk_peer).
                    exact = vtk_peer.render_vtk(points, tets, values, camera_json, args.error_size,
                                                args.error_size, tf.points, method, repeats=0, pixel_mode="exact")
                    if "error" not in exact:
                        entry["error_exact_pixels"] = error_metrics(exact["rgba"][np.ix_(rows, rows)], ref)
            times = ", ".join(f"{f['size']}^2 {f['median_seconds'] * 1e3:.0f} ms" for f in frames)
            err = f"RMSE {entry['error']['rmse']:.2e}" if "error" in entry else ""
            log(f"  VTK {method}: {times} {err}")
        except Exception as error:  # a peer that cannot run here is reported, not fatal
            entry = {"error": f"{type(error).__name__}: {error}"}
            log(f"  VTK {method}: failed ({entry['error']})")
        out[method] = entry
    return out


def reorder_experiment(mesh, field, camera, tf, args, log) -> dict:
    """The same mesh with its tets in random order, rendered with and without Morton reordering."""
    rng = np.random.default_rng(0)
    perm = rng.permutation(mesh.num_tets)
    shuffled_tets = np.asarray(mesh.tets)[perm]
    out = {}
    for reorder in (True, False):
        shuffled = tetvol.TetMesh(mesh.points, shuffled_tets, {field: mesh.point_data[field]}, reorder=reorder)
        frame = time_frames(shuffled, camera, 512, args.repeats, tf=tf, field=field, threads=args.threads,
                            early_termination=None)
        out["reordered" if reorder else "input order"] = frame
        log(f"  shuffled tets, reorder={reorder}: {frame['median_seconds'] * 1e3:.0f} ms at 512^2")
    return out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tetvol.bench", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("docs"), help="folder for the report (default docs)")
    parser.add_argument("--data", type=Path, default=None,
                        help="shared data folder with bluntfin*.bin and post.vtk (default: $TETVOL_DATA or "
                             "../shared/data beside the current folder)")
    parser.add_argument("--quick", action="store_true", help="Blunt Fin and the 1M scene only, fewer frames")
    parser.add_argument("--threads", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=9)
    parser.add_argument("--no-vtk", action="store_true")
    parser.add_argument("--no-reference", action="store_true")
    parser.add_argument("--no-cycles", action="store_true")
    parser.add_argument("--blender-python", type=Path, default=None,
                        help="Python with the bpy module, for Cycles and for reading .vdb files "
                             "(default: .venv-blender/bin/python when it exists)")
    args = parser.parse_args(argv)
    if args.blender_python is None and Path(".venv-blender/bin/python").exists():
        args.blender_python = Path(".venv-blender/bin/python")
    if args.data is None:
        env = os.environ.get("TETVOL_DATA")
        args.data = Path(env) if env else Path.cwd().parent / "shared" / "data"
    args.sizes = (512, 1024)
    args.error_size = 256
    args.reference_budget = 250_000  # tets per reference pixel stride step: keeps each reference near a minute
    args.convergence_scene = "smooth_1m"
    args.reorder_scene = "smooth_1m"
    args.vtk_scenes = ("smooth_1m",)   # every VTK mapper
    # VTK's ray caster with partial pre-integration on the other scenes of moderate size (on smoke's 7M
    # and the 5M scene one frame takes minutes)
    args.vtk_partial_scenes = ("bluntfin", "post", "torus", "smooth_100k")
    args.vtk_methods = ("raycast_partial", "raycast_default", "raycast_linear", "zsweep", "projected_tetra")
    args.vtk_sizes = (512,)
    args.vtk_sizes_partial = (512, 1024)   # the comparison issue's floor is at 1024^2
    args.vtk_repeats = 5
    args.cycles_scenes = ("smooth_1m", "smoke")
    set_cycles_arguments(args)
    args.conversion_grids = (97, 129)   # the scenes issue's grids (nodes per axis)
    names = ["bluntfin", "post", "smoke", "torus", "smooth_100k", "smooth_1m", "smooth_5m"]
    if args.quick:
        names = ["bluntfin", "smooth_1m"]
        args.conversion_grids = (97,)
        args.repeats = min(args.repeats, 3)
        args.vtk_methods = ("raycast_partial",)
        args.vtk_partial_scenes = ()
        args.vtk_sizes_partial = (512,)
        args.vtk_repeats = 1
        args.cycles_configs = (
            {"biased": False, "step_rate": 1.0, "error_samples": (4, 16), "time_samples": (4,)},
            {"biased": True, "step_rate": 1.0, "error_samples": (4,), "time_samples": ()},
        )
        args.cycles_repeats = 1
    args.out.mkdir(parents=True, exist_ok=True)
    lines = []

    def log(text):
        print(text, flush=True)
        lines.append(text)

    info = machine.describe()
    log(f"{info['cpu']}, {info['cores']} cores, {info['memory_gib']} GiB, AVX2 {info['avx2']}; {info['date']}")
    results = {"machine": info, "command": "python -m tetvol.bench " + " ".join(argv if argv is not None else sys.argv[1:]),
               "repeats": args.repeats, "scenes": []}
    for name in names:
        scene = run_scene(name, args, log)
        if scene is not None:
            results["scenes"].append(scene)
    from tetvol.bench import (adaptive, conversion, discretisation, f12, fire, instances, scene_cost, viewport,
                              voxels)
    results["conversion"] = conversion.run(args, smooth_grid, smoke_grid, log)
    results["several_volumes"] = scene_cost.run(args, smooth_grid, log)
    results["instances"] = instances.run(args, log)
    results["viewport"] = viewport.run(args, smoke_grid, log)
    results["discretisation"] = discretisation.run(args, smooth_grid, smoke_grid, log)
    results["adaptive"] = adaptive.run(args, smooth_grid, smoke_grid, log)
    results["fire"] = fire.run(args, log)
    results["voxels"] = voxels.run(args, smoke_grid, log)
    args.extension_dir = Path("build") / "extension"
    results["f12"] = f12.run(args, log)
    images = {s["name"]: s.pop("_images") for s in results["scenes"]}
    (args.out / "performance.json").write_text(json.dumps(results, indent=2))
    from tetvol.bench import report

    report.write(results, args.out)
    report.write_montage(results, images, args.out / "montage.png")
    log(f"wrote {args.out / 'performance.md'}, {args.out / 'performance.json'}, {args.out / 'speed_vs_error.png'}, "
        f"{args.out / 'montage.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
