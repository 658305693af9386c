# SPDX-License-Identifier: GPL-3.0-or-later
"""What the benchmark's sections share: the scenes (the smooth analytic field, smoke.vdb's grid read
through Blender's OpenVDB, the named scenes of ``scenes/*.json``), frame timing, error metrics and
the Cycles runs. Kept apart from ``__main__`` (the full run) so that each section imports it without
importing the command, which ``python -m tetvol.bench`` would otherwise load twice."""
from __future__ import annotations

import json
import os
import math
import statistics
import time
from pathlib import Path

import numpy as np

import tetvol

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


def default_paths(args) -> None:
    """The command line's defaults for where the Blender Python and the shared data are:
    .venv-blender/bin/python when it exists, and $TETVOL_DATA or ../shared/data (for commands that
    take --data)."""
    if getattr(args, "blender_python", None) is None and Path(".venv-blender/bin/python").exists():
        args.blender_python = Path(".venv-blender/bin/python")
    if hasattr(args, "data") and args.data is None:
        env = os.environ.get("TETVOL_DATA")
        args.data = Path(env) if env else Path.cwd().parent / "shared" / "data"


def image_grid(rows, path: Path) -> None:
    """Premultiplied RGBA images over black as one PNG (write_image encodes sRGB): ``rows`` is a list
    of rows, each a list of images of one size, laid out left to right, top to bottom."""
    strips = [np.concatenate([np.asarray(im[..., :3], dtype=np.float32) for im in row], axis=1) for row in rows]
    grid = np.concatenate(strips, axis=0)
    tetvol.write_image(str(path), np.concatenate([grid, np.ones(grid.shape[:2] + (1,), np.float32)], axis=2))
