# SPDX-License-Identifier: GPL-3.0-or-later
"""Voxel data against its trilinear truth: speed against error.

Three voxel data sets, each measured against its own truth, the grid's trilinear interpolant (what
OpenVDB's samplers and Cycles read) rendered in float64 by ``tetvol.reference.render_trilinear``
(docs/method.md, References in the tests), at 256^2 (every k-th pixel in each direction, k per set):

- smoke.vdb (the dense grid of the shared data folder's file, its camera and transfer function from
  scenes/smoke.json);
- a generated cumulus cloud (``cloud_grid``: seeded fractal noise thresholded by overlapping
  ellipsoids over a flat base, 100 x 100 x 60 nodes, values 0 to 1 with sharp edges and a soft
  interior) under a white fog's transfer function (constant colour, extinction rising with density);
- the generated fire of tetvol.bench.fire (density absorbs, temperature glows through the blackbody
  term of Cycles' Principled Volume), whose truth adds ``emission=(temperature, points)``.

tetvol's rows: ``from_grid(values, m, active=(tf, []), tolerance=t)`` (with the fire's temperature and
emission) for t = None (the linear split: the tets' linear interpolant), 0 (the trilinear
interpolant itself, docs/method.md, Trilinear cells) and the adaptive mesh at 1e-3 and 1e-2 of the
value range (docs/method.md, Adaptive grid conversion): conversion (median of 3), the first 512^2
frame of the new mesh (its per-field set-up included) and the steady one (median of 5; both preint,
no early termination, so that the timed frame is the measured image), tets, bytes per tet, and the
RMSE over premultiplied RGBA at 256^2 against the truth. tetvol's time is conversion + first frame:
from the grid to its first pixels, as each Cycles render syncs its volume anew. Blender Cycles (CPU,
tetvol.bench.cycles_runner, the model of the other sections) by ray marching at step rates 1, 0.5 and
0.25 (4 and 16 samples) and by null scattering (4, 16 and 64): 512^2 time (median of 5 after a
first) and the 256^2 error against the same truth.

Run alone with ``python -m tetvol.bench.voxels --out docs`` (``--quick``: small images, single
timings and few Cycles runs, a dry run of the plumbing in about a minute; ``--sets smoke,cloud``): it
updates this section of performance.md, performance.json's ``voxels`` entry and draws
voxels_speed_vs_error.png in --out; ``python -m tetvol.bench`` runs it too.
"""
from __future__ import annotations

import argparse
import copy
import statistics
import time
from pathlib import Path

import numpy as np

import tetvol
from tetvol import reference

BEGIN, END = "<!-- voxels rows: python -m tetvol.bench.voxels -->", "<!-- end of voxels rows -->"
PLOT = "voxels_speed_vs_error.png"
SETS = ("smoke", "cloud", "fire")
#: tetvol's rows: from_grid's tolerance as a fraction of the value range (None: the linear split, 0: trilinear).
FRACTIONS = (None, 0.0, 1e-3, 1e-2)
#: The truth's pixel stride per data set (each truth well under two minutes on two cores).
STRIDES = {"smoke": 4, "cloud": 1, "fire": 1}
FULL = {"size": 256, "frame": 512, "conversions": 3, "frames": 5, "cycles_repeats": 5, "cycles_configs": (
    {"biased": True, "step_rate": 1.0, "error_samples": (4, 16), "time_samples": (4, 16)},
    {"biased": True, "step_rate": 0.5, "error_samples": (4, 16), "time_samples": (4, 16)},
    {"biased": True, "step_rate": 0.25, "error_samples": (4, 16), "time_samples": (4,)},
    {"biased": False, "step_rate": 1.0, "error_samples": (4, 16, 64), "time_samples": (4, 16, 64)})}
#: --quick: the same plumbing at small sizes (the 0.25 step is left untimed, as a run may be).
QUICK = {"size": 64, "frame": 128, "conversions": 1, "frames": 1, "cycles_repeats": 1, "cycles_configs": (
    {"biased": True, "step_rate": 1.0, "error_samples": (4,), "time_samples": (4,)},
    {"biased": True, "step_rate": 0.25, "error_samples": (4,), "time_samples": ()},
    {"biased": False, "step_rate": 1.0, "error_samples": (4,), "time_samples": (4,)})}

CLOUD_SHAPE, CLOUD_SPACING, CLOUD_SEED = (100, 100, 60), 0.04, 23
CLOUD_COLOUR = (0.92, 0.94, 0.97)
CLOUD_TF = [[0.0, *CLOUD_COLOUR, 0.0], [0.5, *CLOUD_COLOUR, 2.0], [1.0, *CLOUD_COLOUR, 6.0]]
CLOUD_CAMERA = {"projection": "perspective", "eye": [4.6, -5.8, 2.4], "target": [0.0, 0.0, 1.05], "up": [0, 0, 1],
                "fov_y": 30.0}
#: (centre, radii) of the cloud's ellipsoids, world units (the grid spans about 4 x 4 x 2.4).
CLOUD_BLOBS = (((0.0, 0.0, 0.9), (1.55, 1.2, 0.6)), ((0.5, 0.25, 1.35), (0.85, 0.7, 0.7)),
               ((-0.6, -0.15, 1.3), (0.75, 0.65, 0.62)), ((0.1, -0.3, 1.7), (0.55, 0.5, 0.42)),
               ((-1.0, 0.5, 1.0), (0.6, 0.55, 0.45)), ((1.1, -0.5, 1.0), (0.5, 0.5, 0.4)))


def fbm_noise(shape, seed: int, beta: float = 3.6, largest: float = 64.0) -> np.ndarray:
    """Fractal (fBm-like) noise of zero mean and unit variance on a grid: white noise shaped in
    Fourier space to a power spectrum k^-beta (isotropic in voxels), flat below 1 / ``largest``
    cycles per voxel. Periodic over the grid."""
    rng = np.random.default_rng(seed)
    spectrum = np.fft.rfftn(rng.standard_normal(shape), axes=(0, 1, 2))
    freqs = [np.fft.fftfreq(n) for n in shape[:2]] + [np.fft.rfftfreq(shape[2])]
    k = np.sqrt(sum(f ** 2 for f in np.meshgrid(*freqs, indexing="ij")))
    noise = np.fft.irfftn(spectrum * np.maximum(k, 1.0 / largest) ** (-beta / 2), s=shape, axes=(0, 1, 2))
    return (noise - noise.mean()) / noise.std()


def cloud_grid(shape=CLOUD_SHAPE, seed: int = CLOUD_SEED) -> tuple:
    """(density, index_to_world) of a generated cumulus: the union of a few ellipsoids (1 - the
    ellipsoidal radius, positive inside) cut by a flat base and displaced by fBm noise; density is a
    smoothstep over 0.05 of that signed field (a sharp edge, a voxel or two) times a soft interior
    rising from 0.55 to 1 and a finer noise, clipped to [0, 1]. z is up; zero within two voxels of
    the grid's faces."""
    nx, ny, nz = shape
    h = CLOUD_SPACING
    m = np.eye(4)
    m[:3, :3] = np.diag([h, h, h])
    m[:3, 3] = [-(nx - 1) * h / 2, -(ny - 1) * h / 2, 0.0]
    x, y, z = np.meshgrid(*[m[a, a] * np.arange(n) + m[a, 3] for a, n in enumerate(shape)], indexing="ij")
    inside = np.full(shape, -np.inf)
    for (cx, cy, cz), (rx, ry, rz) in CLOUD_BLOBS:
        radius = np.sqrt(((x - cx) / rx) ** 2 + ((y - cy) / ry) ** 2 + ((z - cz) / rz) ** 2)
        inside = np.maximum(inside, 1.0 - radius)
    inside = np.minimum(inside, 2.5 * (z - 0.45))   # a flat base
    s = inside + 0.22 * fbm_noise(shape, seed)
    # Zero within two voxels of the grid's faces, wherever the noise takes the cloud
    face = np.minimum.reduce([np.minimum(a, n - 1 - a) for a, n in
                              zip(np.meshgrid(*[np.arange(n) for n in shape], indexing="ij"), shape)])
    s = np.minimum(s, 0.05 * (face - 2.0))
    edge = np.clip(s / 0.05, 0.0, 1.0)
    edge = edge * edge * (3.0 - 2.0 * edge)
    interior = 0.55 + 0.45 * np.clip(s / 0.4, 0.0, 1.0)
    density = np.clip(edge * interior * (1.0 + 0.15 * fbm_noise(shape, seed + 1, beta=2.6)), 0.0, 1.0)
    return density, m


def _node_box(shape, m) -> list:
    """The world box (lo, hi) of the grid's nodes (an axis-aligned map): where the tets end and the
    truth's domain, beyond which Cycles samples half a voxel."""
    corners = np.array([[i, j, k, 1.0] for i in (0, shape[0] - 1) for j in (0, shape[1] - 1)
                        for k in (0, shape[2] - 1)]) @ np.asarray(m, float).T
    return [corners[:, :3].min(0).tolist(), corners[:, :3].max(0).tolist()]


def data_sets(args, smoke_grid, names, log) -> list:
    """The data sets to measure, as dicts: values, index_to_world, camera, transfer function, truth
    stride, from_grid's and render's extra arguments, the truth's emission and Cycles' grid (None: the
    scene's own file)."""
    from tetvol.bench import fire
    from tetvol.bench.common import smoke_scene
    out = []
    for name in names:
        if name == "smoke":
            smoke = smoke_scene(args, smoke_grid)
            if smoke is None:
                log("voxels: smoke.vdb skipped (no data folder or no Blender Python to read it)")
                continue
            values, m, camera, tf, _ = smoke
            out.append({"name": "smoke", "label": "smoke.vdb", "values": values, "index_to_world": m,
                        "camera": camera, "tf": tf, "convert": {}, "render": {}, "truth_emission": None,
                        "cycles_grid": None})
        elif name == "cloud":
            values, m = cloud_grid()
            out.append({"name": "cloud", "label": "cloud (generated)",
                        "values": values, "index_to_world": m, "camera": CLOUD_CAMERA,
                        "tf": tetvol.TransferFunction(CLOUD_TF), "convert": {}, "render": {}, "truth_emission": None,
                        "cycles_grid": {"values": values, "index_to_world": m,
                                        "clip_box": _node_box(values.shape, m)}})
        elif name == "fire":
            density, temperature, m = fire.fire_grids()
            emission = fire.emission_for(temperature)
            out.append({"name": "fire", "label": "fire (generated; emission)",
                        "values": density, "index_to_world": m, "camera": fire.CAMERA,
                        "tf": tetvol.TransferFunction(fire.TF),
                        "convert": {"field": "density", "fields": {"temperature": temperature}, "emission": emission},
                        "render": {"field": "density", "emission": emission},
                        "truth_emission": (temperature, emission.native_points()[:, :4]),
                        "cycles_grid": {"values": density, "index_to_world": m, "fields": {"temperature": temperature},
                                        "clip_box": _node_box(density.shape, m),
                                        "emission": {"attribute": "temperature", **fire.BLACKBODY}}})
        else:
            raise ValueError(f"unknown data set {name!r} (expected one of {', '.join(SETS)})")
    return out


def _status_kib(key: str):
    try:
        for line in open("/proc/self/status"):
            if line.startswith(key + ":"):
                return int(line.split()[1]) * 1024
    except OSError:
        return None
    return None


def _reset_peak_memory():
    """Resets this process's peak resident memory (Linux: /proc/self/clear_refs 5) and returns the
    resident memory now, or None where that cannot be done. Memory freed earlier goes back to the
    system first (glibc's malloc_trim), so that a conversion reusing it still counts it: without,
    a later conversion in the process can show no growth at all."""
    import ctypes
    import gc
    gc.collect()
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except (OSError, AttributeError):
        pass
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        return None
    return _status_kib("VmRSS")


def _peak_memory():
    """This process's peak resident memory since the last reset (VmHWM), or None."""
    return _status_kib("VmHWM")


def _every(stride: int) -> str:
    return "every pixel" if stride == 1 else f"one pixel in {stride} x {stride}"


def _what(fraction) -> str:
    if fraction is None:
        return "linear split (tolerance None)"
    if fraction == 0:
        return "trilinear (tolerance 0)"
    return f"adaptive, tolerance {fraction:g} of the range"


def _measure(data, settings, args, log) -> dict:
    from tetvol.bench.common import error_metrics, run_cycles, set_cycles_arguments, time_frames
    values, m, camera_json, tf = data["values"], data["index_to_world"], data["camera"], data["tf"]
    size, frame_size = settings["size"], settings["frame"]
    stride = STRIDES[data["name"]] if size == FULL["size"] else max(1, STRIDES[data["name"]] // 2)
    cols = reference.sample_pixels(size, stride)
    camera = tetvol.Camera.from_json(camera_json)
    start = time.perf_counter()
    truth = reference.render_trilinear(values, m, camera_json, size, size, tf.points, stride=stride,
                                       emission=data["truth_emission"])
    row = {"name": data["name"], "label": data["label"], "shape": list(values.shape), "stride": stride,
           "range": float(np.ptp(values)), "truth_seconds": time.perf_counter() - start, "camera": camera_json,
           "tf": tf.points.tolist(), "tetvol": []}
    log(f"  {data['label']}: truth {size}^2 ({_every(stride)}) in {row['truth_seconds']:.1f} s")
    options = dict(tf=tf, mode="preint", early_termination=None, **data["render"])
    for fraction in FRACTIONS:
        tolerance = None if fraction is None else fraction * row["range"]
        seconds, peaks = [], []
        for _ in range(settings["conversions"]):
            mesh = None   # the previous conversion's mesh is freed first
            before = _reset_peak_memory()
            start = time.perf_counter()
            mesh = tetvol.from_grid(values, m, active=(tf, []), tolerance=tolerance, **data["convert"])
            seconds.append(time.perf_counter() - start)
            peak = _peak_memory()
            if before is not None and peak is not None:
                peaks.append(peak - before)
        frame = time_frames(mesh, camera, frame_size, settings["frames"], **options)   # the mesh's first frames
        image = tetvol.render(mesh, camera, size, size, **options).rgba[np.ix_(cols, cols)]
        entry = {"fraction": fraction, "configuration": _what(fraction), "tolerance": tolerance,
                 "tets": mesh.num_tets, "points": mesh.num_points,
                 "trilinear_cells": int(getattr(mesh, "trilinear_cells", 0) or 0),
                 "grid_error": mesh.report.grid_error, "bytes_per_tet": frame["bytes_per_tet"],
                 "memory_bytes": int(mesh.memory_bytes), "conversion_peak_bytes": max(peaks) if peaks else None,
                 "convert_seconds": statistics.median(seconds), "convert_runs": seconds,
                 "first_seconds": frame["first_seconds"], "frame_seconds": frame["median_seconds"],
                 "frame_min_seconds": frame["min_seconds"], "frame_max_seconds": frame["max_seconds"],
                 "tet_steps": frame["tet_steps"], "steal_fraction": frame["steal_fraction"],
                 "error": error_metrics(image, truth)}
        entry["time_seconds"] = entry["convert_seconds"] + entry["first_seconds"]
        row["tetvol"].append(entry)
        log(f"  tetvol {entry['configuration']}: {entry['tets']:,} tets, convert {entry['convert_seconds']:.2f} s, "
            f"first {frame_size}^2 frame {entry['first_seconds']:.3f} s, steady {entry['frame_seconds']:.3f} s, "
            f"RMSE {entry['error']['rmse']:.2e}")
        del mesh
    if getattr(args, "no_cycles", False):
        row["cycles"] = {"error": "skipped (--no-cycles)"}
        return row
    reused = _earlier_cycles(getattr(args, "reuse_cycles", None), row)
    if reused is not None:
        log(f"  Cycles: the runs of {args.reuse_cycles} (same data set, camera, transfer function and sizes)")
        row["cycles"] = dict(reused, measured=reused.get("measured") or _earlier_machine(args.reuse_cycles))
        return row
    cycles_args = copy.copy(args)
    set_cycles_arguments(cycles_args)
    cycles_args.error_size, cycles_args.cycles_sizes = size, (frame_size,)
    cycles_args.cycles_configs, cycles_args.cycles_repeats = settings["cycles_configs"], settings["cycles_repeats"]
    row["cycles"] = run_cycles(data["name"], camera_json, tf, truth, None, cols, cycles_args, log, {},
                               grid=data["cycles_grid"])
    return row


def _earlier_cycles(path, row):
    """Cycles' runs of an earlier run of this section (a performance.json) for the same data set, shape,
    camera, transfer function and stride, so that tetvol's rows can be measured again alone (Cycles is
    nine tenths of the section's time); None where there are none."""
    if path is None:
        return None
    import json
    earlier = json.loads(Path(path).read_text()).get("voxels") or {}
    for old in earlier.get("sets", []):
        same = all(old.get(k) == row[k] for k in ("name", "shape", "camera", "tf", "stride"))
        if same and isinstance(old.get("cycles"), dict) and old["cycles"].get("runs"):
            return old["cycles"]
    return None


def _earlier_machine(path) -> str | None:
    """The machine and date of an earlier run of this section."""
    import json
    return (json.loads(Path(path).read_text()).get("voxels") or {}).get("machine")


def run(args, smoke_grid, log) -> dict | None:
    """Every data set of ``args.sets`` (default all), at --quick's sizes where ``args.quick``."""
    from tetvol.bench import machine
    settings = QUICK if getattr(args, "quick", False) else FULL
    names = getattr(args, "sets", None) or SETS
    log("voxels: voxel data against its trilinear truth, tetvol's conversions and Cycles")
    sets = data_sets(args, smoke_grid, names, log)
    if not sets:
        return None
    # The psi table is built once per process: a tiny frame first, so that no row's first frame pays for it.
    tiny = tetvol.from_grid(np.arange(27, dtype=float).reshape(3, 3, 3))
    tetvol.render(tiny, tetvol.Camera.from_json(CLOUD_CAMERA), 8, 8, tf=tetvol.TransferFunction(CLOUD_TF))
    info = machine.describe()
    out = {"machine": f"{info['cpu']}, {info['cores']} cores; {info['date']}", "quick": settings is QUICK,
           "size": settings["size"], "frame": settings["frame"], "conversions": settings["conversions"],
           "frames": settings["frames"], "cycles_repeats": settings["cycles_repeats"], "sets": []}
    for data in sets:
        out["sets"].append(_measure(data, settings, args, log))
    return out


def _cycles_points(row) -> list:
    """(method, samples, frame median seconds, first seconds, RMSE) of each Cycles configuration run for
    both the error and the time, sorted by method then samples."""
    cycles = row.get("cycles")
    runs = cycles.get("runs", []) if isinstance(cycles, dict) else []
    errors = {(r["method"], r["samples"]): r["error"]["rmse"] for r in runs if isinstance(r.get("error"), dict)}
    times = {(r["method"], r["samples"]): (r["median_seconds"], r["first_seconds"]) for r in runs
             if r.get("median_seconds")}
    return sorted((k[0], k[1], times[k][0], times[k][1], errors[k]) for k in errors if k in times)


def _fastest_within(row, rmse):
    within = [e for e in row["tetvol"] if e["error"]["rmse"] <= rmse]
    return min(within, key=lambda e: e["time_seconds"]) if within else None


def _comparisons(row) -> list:
    """The two comparisons of the floors (issue 23) on this data set, as (text, met): the fastest
    tetvol row within Cycles' best timed error against a third of Cycles' time for it, and within the
    error of ray marching at step rate 1, 4 spp, against a quarter of that run's time; empty without
    timed Cycles runs."""
    points = _cycles_points(row)
    if not points:
        return []
    out = []
    best = min(points, key=lambda p: (p[4], p[2]))
    marching = next((p for p in points if p[0] == "ray marching, step rate 1" and p[1] == 4), None)
    for what, point, share in (("Cycles' best timed error", best, 3),
                               ("Cycles' ray marching at step rate 1, 4 spp", marching, 4)):
        if point is None:
            out.append((f"{what}: not run.", None))
            continue
        method, samples, seconds, _, error = point
        head = f"{what} ({method}, {samples} spp)" if share == 3 else what
        head = (f"{head}: RMSE {error:.2e} in {seconds:.2f} s; the floor is 1/{share} of that, "
                f"{seconds / share:.2f} s.")
        mine = _fastest_within(row, error)
        if mine is None:
            out.append((f"{head} No tetvol row is within that error: not met.", False))
            continue
        met = mine["time_seconds"] <= seconds / share
        out.append((f"{head} The fastest tetvol row within it, {mine['configuration']} (RMSE "
                    f"{mine['error']['rmse']:.2e}), takes {mine['time_seconds']:.2f} s (conversion "
                    f"{mine['convert_seconds']:.2f} + first frame {mine['first_seconds']:.2f}; its steady frame "
                    f"{mine['frame_seconds']:.2f}): Cycles' time is {seconds / mine['time_seconds']:.1f}x tetvol's "
                    f"(floor {share}x): {'met' if met else 'NOT met'}.", met))
    return out


def target_rows(result) -> list:
    """The targets table's rows for smoke.vdb (issue 23's floors), against the trilinear truth: the
    fastest tetvol row (conversion + first frame) within Cycles' best timed error against a third of
    Cycles' time for it, and within ray marching's error at step rate 1, 4 spp, against a quarter."""
    row = next((r for r in (result or {}).get("sets", []) if r["name"] == "smoke"), None)
    if row is None:
        return []
    out = []
    for (text, met), share in zip(_comparisons(row), (3, 4)):
        what = ("Cycles' best timed error" if share == 3 else "the error of Cycles' ray marching at step rate 1, 4 spp")
        out.append(f"| smoke.vdb, against its trilinear truth: tetvol reaches {what} in under 1/{share} of Cycles' time, "
                   f"conversion included (512^2) | {share}x | {text} | {'–' if met is None else ('yes' if met else 'no')} |")
    return out


def report(result) -> list:
    if not result or not result.get("sets"):
        return []
    size, frame = result["size"], result["frame"]
    lines = [BEGIN, "## Voxel data against its trilinear truth: speed against error", "",
             "The truth of a voxel grid is its trilinear interpolant (what OpenVDB's samplers and Cycles read), "
             "rendered in float64 by `tetvol.reference.render_trilinear` (docs/method.md, References in the tests), "
             f"with the fire's emission grid as its own trilinear interpolant; RMSE over premultiplied RGBA at "
             f"{size}^2 (every k-th pixel in each direction) against it. tetvol: `from_grid(values, m, "
             "active=(tf, []), tolerance=t)` with t None (the linear split), 0 (the trilinear interpolant, "
             "docs/method.md, Trilinear cells) and the adaptive mesh at a fraction of the value range; "
             f"conversion (median of {result['conversions']}; the mesh's memory and the process's peak resident "
             "memory above its start during the conversion, the grid given as float64), the new mesh's first "
             f"{frame}^2 frame (its field "
             f"set-up included) and its steady frame (median of {result['frames']}), preint, no early termination. "
             "tetvol's time is conversion + first frame, from the grid to its first pixels, as each Cycles render "
             f"syncs its volume anew. Cycles: Blender {_blender(result)}, CPU, the emission-absorption shader of "
             f"the other sections (the fire's glow its Principled Volume's blackbody term), {frame}^2 time the "
             f"median of {result['cycles_repeats']} after a first, error at {size}^2.", ""]
    for row in result["sets"]:
        lines += [f"### {row['label']}", "",
                  f"{' x '.join(map(str, row['shape']))} nodes, value range {row['range']:.3g}; truth at "
                  f"{_every(row['stride'])}, {row['truth_seconds']:.0f} s.", "",
                  f"| renderer | configuration | tets | B/tet | mesh (MiB) | conversion peak (MiB) | convert (s) | "
                  "first frame (s) | frame (s) | time (s) | RMSE vs trilinear |",
                  "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for e in row["tetvol"]:
            mib = lambda b: f"{b / 2 ** 20:.0f}" if b else ""
            lines.append(f"| tetvol | {e['configuration']} | {e['tets']:,} | {e['bytes_per_tet']:.1f} | "
                         f"{mib(e.get('memory_bytes'))} | {mib(e.get('conversion_peak_bytes'))} | "
                         f"{e['convert_seconds']:.2f} | {e['first_seconds']:.3f} | {e['frame_seconds']:.3f} | "
                         f"{e['time_seconds']:.2f} | {e['error']['rmse']:.2e} |")
        for method, samples, seconds, first, error in _cycles_points(row):
            lines.append(f"| Cycles | {method}, {samples} spp | | | | | | {first:.2f} | {seconds:.2f} | {seconds:.2f} | "
                         f"{error:.2e} |")
        cycles = row.get("cycles")
        if isinstance(cycles, dict) and cycles.get("error") and not cycles.get("runs"):
            lines += ["", f"Cycles: {str(cycles['error']).strip().splitlines()[-1]}"]
        if isinstance(cycles, dict) and cycles.get("measured"):
            lines += ["", f"Cycles' rows are those of an earlier run of this section ({cycles['measured']}; the same "
                      "data, camera, transfer function and sizes); tetvol's rows were measured again alone."]
        comparisons = _comparisons(row)
        if comparisons:
            floors = row["name"] == "smoke"
            lines += ["", "Floors of issue 23 (smoke.vdb):" if floors else "The same comparisons (no floor here):", ""]
            lines += [f"- {text}" for text, _ in comparisons]
        lines.append("")
    if not any(r["name"] == "smoke" for r in result["sets"]):
        lines += ["The floors of issue 23 are on smoke.vdb, not measured in this run.", ""]
    if result.get("quick"):
        lines += ["A --quick run: small images, single timings and few Cycles runs, not the benchmark's numbers.", ""]
    lines += [f"Measured on {result['machine']}.", "", f"![time against error on voxel data]({PLOT})", "", END, ""]
    return lines


def _blender(result) -> str:
    for row in result["sets"]:
        cycles = row.get("cycles")
        if isinstance(cycles, dict) and cycles.get("blender"):
            return cycles["blender"]
    return "?"


def plot(result, path: Path) -> None:
    """One log-log panel per data set: time (tetvol: conversion + first frame; Cycles: a render) against
    the RMSE against the trilinear truth; tetvol's points labelled, Cycles' curves per method."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from matplotlib.ticker import NullFormatter
    except ImportError:
        return
    rows = result["sets"]
    fig, axes = plt.subplots(1, len(rows), figsize=(5.4 * len(rows), 4.4), squeeze=False)
    short = {None: "linear split", 0.0: "trilinear"}
    for ax, row in zip(axes[0], rows):
        for index, e in enumerate(row["tetvol"]):
            rmse = max(e["error"]["rmse"], 1e-12)
            ax.loglog(e["time_seconds"], rmse, marker="o", color="C0", linestyle="none")
            label = short[e["fraction"]] if e["fraction"] in short else f"adaptive {e['fraction']:g}"
            ax.annotate(label, (e["time_seconds"], rmse), fontsize=7, textcoords="offset points",
                        xytext=(4, 3 if index % 2 == 0 else -10))   # alternate sides: close points stay legible
        ax.plot([], [], marker="o", color="C0", linestyle="none", label="tetvol (conversion + first frame)")
        points = _cycles_points(row)
        for k, method in enumerate(sorted({p[0] for p in points})):
            mine = [p for p in points if p[0] == method]
            ax.loglog([p[2] for p in mine], [p[4] for p in mine], marker="*^sD"[k % 4], color=f"C{k + 1}",
                      linestyle="-", label=f"Cycles {method} ({', '.join(str(p[1]) for p in mine)} spp)")
            for p in mine:
                ax.annotate(str(p[1]), (p[2], p[4]), fontsize=6, color=f"C{k + 1}", textcoords="offset points",
                            xytext=(3, -8))
        xy = [p for line in ax.get_lines() for p in line.get_xydata()]
        if xy:   # room for the labels beside the outermost points
            ax.set_xlim(min(p[0] for p in xy) / 1.5, max(p[0] for p in xy) * 2.0)
            ax.set_ylim(min(p[1] for p in xy) / 3.0, max(p[1] for p in xy) * 3.0)
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.yaxis.set_minor_formatter(NullFormatter())
        ax.set_title(row["label"], fontsize=9)
        ax.set_xlabel(f"time to a {result['frame']}² image (s)")
        ax.set_ylabel(f"RMSE at {result['size']}² vs the trilinear truth")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6, loc="best")
    fig.suptitle(f"Voxel data against its trilinear truth: {result['machine']}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def update_in_place(out: Path, result) -> None:
    """This section of performance.md and performance.json's ``voxels`` entry, replaced in place, and
    the plot redrawn."""
    from tetvol.bench.report import update_section
    update_section(out, BEGIN, END, report(result), "voxels", result)
    if result and result.get("sets"):
        plot(result, out / PLOT)


def main(argv=None) -> int:
    from tetvol.bench.common import default_paths, smoke_grid
    parser = argparse.ArgumentParser(prog="python -m tetvol.bench.voxels", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("docs"))
    parser.add_argument("--data", type=Path, default=None,
                        help="shared data folder with smoke.vdb (default: $TETVOL_DATA or ../shared/data)")
    parser.add_argument("--blender-python", type=Path, default=None,
                        help="Python with bpy, for Cycles and for reading smoke.vdb (default .venv-blender/bin/python)")
    parser.add_argument("--quick", action="store_true",
                        help=f"{QUICK['size']}^2 error, {QUICK['frame']}^2 frames, single timings, few Cycles runs")
    parser.add_argument("--sets", type=lambda text: [s.strip() for s in text.split(",") if s.strip()],
                        default=list(SETS), help=f"comma-separated data sets (default {','.join(SETS)})")
    parser.add_argument("--no-cycles", action="store_true")
    parser.add_argument("--reuse-cycles", type=Path, default=None, metavar="PERFORMANCE_JSON",
                        help="take Cycles' runs from an earlier run of this section where its data set, camera, "
                             "transfer function and sizes are this run's (tetvol's rows measured again alone)")
    args = parser.parse_args(argv)
    unknown = [s for s in args.sets if s not in SETS]
    if unknown:
        parser.error(f"unknown data sets {unknown} (expected {', '.join(SETS)})")
    default_paths(args)
    result = run(args, smoke_grid, lambda text: print(text, flush=True))
    if result is None:
        return 1
    args.out.mkdir(parents=True, exist_ok=True)
    update_in_place(args.out, result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
