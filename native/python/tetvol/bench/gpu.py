# SPDX-License-Identifier: GPL-3.0-or-later
"""GPU timing: ``python -m tetvol.bench.gpu --out docs`` on a machine with a CUDA device.

Renders 1024^2 frames of Blunt Fin (when the shared data are there) and of the smooth-field meshes
of about 1M and 5M tets with ``backend="cuda"``: the first frame (which uploads the mesh) timed
apart, then warm-up frames, then the median of 20 frames, with the kernels' time from CUDA events.
Prints ms per frame, rays and tet steps per second and device memory per tet, checks each image
against the CPU backend, and writes ``performance_gpu.md`` and ``performance_gpu.json`` into --out.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

import tetvol

from .common import load_scene
from .machine import describe

SCENES = ("bluntfin", "smooth_1m", "smooth_5m")


def time_scene(name, data_dir, size, frames, warmup, log, backend="cuda"):
    loaded = load_scene(name, data_dir)
    if loaded is None:
        log(f"{name}: skipped (no shared data)")
        return None
    label, mesh, field, camera_json, tf, _ = loaded
    camera = tetvol.Camera.from_json(camera_json)
    common = dict(tf=tf, field=field, early_termination=None)
    start = time.perf_counter()
    first = tetvol.render(mesh, camera, size, size, backend=backend, **common)
    first_wall = time.perf_counter() - start
    for _ in range(warmup):
        tetvol.render(mesh, camera, size, size, backend=backend, **common)
    kernel, wall = [], []
    for _ in range(frames):
        r = tetvol.render(mesh, camera, size, size, backend=backend, **common)
        # The CPU dry run has no kernel events: its frame time stands in.
        kernel.append(r.stats.get("kernel_seconds", r.stats["render_seconds"]))
        wall.append(r.stats["render_seconds"])
    cpu = tetvol.render(mesh, camera, size, size, backend="cpu", **common)
    k = float(np.median(kernel))
    entry = {
        "scene": name, "label": label, "tets": mesh.num_tets, "size": size, "frames": frames,
        "first_frame_seconds": first_wall, "upload_seconds": first.stats.get("upload_seconds", 0.0),
        "kernel_seconds_median": k, "kernel_seconds_min": float(np.min(kernel)),
        "kernel_seconds_max": float(np.max(kernel)), "frame_seconds_median": float(np.median(wall)),
        "tet_steps": r.stats["tet_steps"], "rays": r.stats["rays"],
        "tet_steps_per_second": r.stats["tet_steps"] / k, "rays_per_second": r.stats["rays"] / k,
        "device_bytes_per_tet": r.stats.get("device_bytes_per_tet", r.stats["bytes_per_tet"]),
        "max_abs_difference_to_cpu": float(np.abs(r.rgba - cpu.rgba).max()),
        "cpu_frame_seconds": cpu.stats["render_seconds"],
    }
    log(f"{label}: {k * 1e3:.2f} ms per {size}^2 frame (kernels; {entry['frame_seconds_median'] * 1e3:.2f} ms with "
        f"copies), {entry['tet_steps_per_second'] / 1e9:.2f} G tet steps/s, {entry['rays_per_second'] / 1e6:.3g} M "
        f"rays/s, {entry['device_bytes_per_tet']:.1f} B/tet on the device, first frame {first_wall:.3f} s (upload "
        f"{entry['upload_seconds']:.3f} s), max |GPU - CPU| {entry['max_abs_difference_to_cpu']:.1e}")
    return entry


def write_report(results, out: Path) -> None:
    info = results["machine"]
    lines = ["# GPU performance", "",
             f"Device: **{results['device']}**; host {info['cpu']}, {info['cores']} cores; {info['date']}.",
             f"Command: `{results['command']}`; median of {results['frames']} frames after {results['warmup']} "
             "warm-up frames, kernel time from CUDA events; the first frame (mesh upload) is timed apart.", "",
             "| scene | tets | frame (ms, kernels) | frame (ms, with copies) | G tet steps/s | M rays/s | "
             "device B/tet | first frame (s) | upload (s) | max abs GPU - CPU |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for e in results["scenes"]:
        lines.append(f"| {e['label']} | {e['tets']:,} | {e['kernel_seconds_median'] * 1e3:.2f} | "
                     f"{e['frame_seconds_median'] * 1e3:.2f} | {e['tet_steps_per_second'] / 1e9:.2f} | "
                     f"{e['rays_per_second'] / 1e6:.3g} | {e['device_bytes_per_tet']:.1f} | "
                     f"{e['first_frame_seconds']:.3f} | {e['upload_seconds']:.3f} | "
                     f"{e['max_abs_difference_to_cpu']:.1e} |")
    (out / "performance_gpu.md").write_text("\n".join(lines) + "\n")
    (out / "performance_gpu.json").write_text(json.dumps(results, indent=1))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tetvol.bench.gpu", description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs"))
    parser.add_argument("--data", type=Path, default=None)
    parser.add_argument("--size", type=int, default=1024)
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--warmup", type=int, default=3)
    parser.add_argument("--scenes", nargs="*", default=list(SCENES))
    parser.add_argument("--dry-run", action="store_true",
                        help="run the same steps on the CPU backend (checks the script where no GPU is)")
    args = parser.parse_args(argv)
    status = tetvol.backends()["cuda"]
    backend = "cpu" if args.dry_run else "cuda"
    if not status["available"] and not args.dry_run:
        print(f"no usable CUDA device: {status['reason']}", file=sys.stderr)
        return 2
    if args.dry_run:
        status = dict(status, device="none (dry run on the CPU backend)")
    data_dir = args.data or Path(os.environ.get("TETVOL_DATA", Path.cwd().parent / "shared" / "data"))
    log = lambda text: print(text, flush=True)
    log(f"CUDA device: {status['device']}")
    entries = [e for e in (time_scene(n, data_dir, args.size, args.frames, args.warmup, log, backend)
                           for n in args.scenes) if e]
    args.out.mkdir(parents=True, exist_ok=True)
    results = {"device": status["device"], "machine": describe(), "frames": args.frames, "warmup": args.warmup,
               "command": "python -m tetvol.bench.gpu " + " ".join(argv if argv is not None else sys.argv[1:]),
               "scenes": entries}
    write_report(results, args.out)
    log(f"wrote {args.out / 'performance_gpu.md'} and {args.out / 'performance_gpu.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
