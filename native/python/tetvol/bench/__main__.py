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
import statistics
import sys
import time
from pathlib import Path

import numpy as np

import tetvol
from tetvol import reference
from tetvol.bench import machine
from tetvol.bench.common import (default_paths, error_metrics, load_scene, run_cycles, set_cycles_arguments,
                                 smoke_grid, smooth_field, smooth_grid, time_frames)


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


def rerun_scenes(args, chosen, names, info, log, argv) -> int:
    """Measures the chosen scenes again (tetvol, the reference and VTK; Cycles' runs kept from the earlier
    performance.json, which must exist) and writes the merge: each scene measured again carries the date and
    command of this run, which performance.md states beside its rows."""
    from tetvol.bench import report
    unknown = [n for n in chosen if n not in names]
    if unknown:
        log(f"unknown scene(s) {', '.join(unknown)} (expected some of {', '.join(names)})")
        return 2
    path = args.out / "performance.json"
    if not path.is_file():
        log(f"--scenes merges into an earlier run: {path} not found (run python -m tetvol.bench --out {args.out} first)")
        return 2
    results = json.loads(path.read_text())
    earlier = {s["name"]: s for s in results.get("scenes", [])}
    args.no_cycles = True
    command = "python -m tetvol.bench " + " ".join(argv if argv is not None else sys.argv[1:])
    for name in chosen:
        scene = run_scene(name, args, log)
        if scene is None:
            continue
        scene.pop("_images", None)
        scene["measured"] = {"date": info["date"], "command": command, "repeats": args.repeats}
        before = earlier.get(name, {})
        if before.get("cycles"):
            scene["cycles"] = before["cycles"]
            scene["cycles_measured"] = (before.get("measured") or {}).get("date") or results["machine"]["date"]
        earlier[name] = scene
    results["scenes"] = [earlier[s["name"]] for s in results["scenes"]] + \
        [earlier[n] for n in chosen if n in earlier and n not in {s["name"] for s in results["scenes"]}]
    path.write_text(json.dumps(results, indent=2))
    report.write_scenes(results, args.out, [earlier[n]["label"] for n in chosen if n in earlier])
    log(f"wrote {args.out / 'performance.md'} and {path} (scenes {', '.join(chosen)} measured again; montage.png kept)")
    return 0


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
    parser.add_argument("--scenes", default=None,
                        help="comma-separated scenes (e.g. smooth_1m) to measure again alone, with their peers but "
                             "not Cycles, whose runs are kept from --out's performance.json; the other scenes and "
                             "sections are kept as they were and performance.md is written again from the merge")
    args = parser.parse_args(argv)
    default_paths(args)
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
    if args.scenes:
        return rerun_scenes(args, [n.strip() for n in args.scenes.split(",") if n.strip()], names, info, log, argv)
    results = {"machine": info, "command": "python -m tetvol.bench " + " ".join(argv if argv is not None else sys.argv[1:]),
               "repeats": args.repeats, "scenes": []}
    for name in names:
        scene = run_scene(name, args, log)
        if scene is not None:
            results["scenes"].append(scene)
    from tetvol.bench import (adaptive, conversion, discretisation, f12, fire, instances, lit, scene_cost, series,
                              viewport, voxels)
    results["conversion"] = conversion.run(args, smooth_grid, smoke_grid, log)
    results["several_volumes"] = scene_cost.run(args, smooth_grid, log)
    results["instances"] = instances.run(args, log)
    results["viewport"] = viewport.run(args, smoke_grid, log)
    results["discretisation"] = discretisation.run(args, smooth_grid, smoke_grid, log)
    results["adaptive"] = adaptive.run(args, smooth_grid, smoke_grid, log)
    results["fire"] = fire.run(args, log)
    lit_args = argparse.Namespace(**vars(args), size=256, samples=[64, 256, 1024])
    results["lit"] = lit.run(lit_args, log)
    results["voxels"] = voxels.run(args, smoke_grid, log)
    results["series"] = series.run(args, log)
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
