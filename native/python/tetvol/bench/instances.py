# SPDX-License-Identifier: GPL-3.0-or-later
"""Scenes of many instances: a particle-like scene of N small cubes (one mesh, one transfer
function, each instance translated on a lattice and turned by a random rotation), as an array
modifier or a forest of cloud instances makes it.

For N = 10,000, 100,000 and 1,000,000: building the Scene (``Scene.add_instances``, and
``Scene.add`` per instance timed on up to 10,000),
the frame's planning (coalescing the media, per-volume tables and screen bounds; the ``setup_seconds``
of the frame's stats), a 512^2 frame (the tracing, ``render_seconds``) and the cancel latency: the
time from the first ``cancel()`` that returns True to ``render`` returning, once asked during the
planning and once during the tracing. Peak memory of the process is read after the largest scene.

Run alone with ``python -m tetvol.bench.instances --out docs``: it updates this section of
performance.md and performance.json's ``instances`` entry in place."""
from __future__ import annotations

import argparse
import resource
import time
from pathlib import Path

import numpy as np

import tetvol

BEGIN, END = "<!-- instances rows: python -m tetvol.bench.instances -->", "<!-- end of instances rows -->"
COUNTS = (10_000, 100_000, 1_000_000)
SIZE = 512


def lattice(n: int, seed: int = 0) -> np.ndarray:
    """(n, 4, 4): a unit cube's maps to the lattice points of spacing 2, each turned by a random
    rotation about the cube's centre."""
    rng = np.random.default_rng(seed)
    q, r = np.linalg.qr(rng.normal(size=(n, 3, 3)))
    q *= np.sign(np.diagonal(r, axis1=1, axis2=2))[:, None, :]  # uniform over rotations and reflections
    side = int(np.ceil(n ** (1 / 3)))
    i = np.arange(n)
    m = np.zeros((n, 4, 4))
    m[:, :3, :3] = q
    m[:, :3, 3] = 2.0 * np.stack([i % side, (i // side) % side, i // (side * side)], axis=1) - q @ [0.5, 0.5, 0.5]
    m[:, 3, 3] = 1.0
    return m


def build_scene(n: int, seed: int = 0):
    """N instances of a unit cube of one medium (Scene.add_instances), the seconds that took, the
    seconds per instance of Scene.add (timed on up to 10,000 of them), and a camera that sees the
    whole lattice."""
    cube = tetvol.from_grid(np.ones((2, 2, 2)), np.eye(4))
    tf = tetvol.TransferFunction([(0.0, 0.9, 0.6, 0.3, 0.8), (2.0, 0.9, 0.6, 0.3, 0.8)])
    maps = lattice(n, seed)
    start = time.perf_counter()
    scene = tetvol.Scene()
    scene.add_instances(cube, maps, tf=tf)
    build = time.perf_counter() - start
    one_by_one = tetvol.Scene()
    few = maps[:10_000]
    start = time.perf_counter()
    for m in few:
        one_by_one.add(cube, tf=tf, transform=m)
    per_add = (time.perf_counter() - start) / len(few)
    side = int(np.ceil(n ** (1 / 3)))
    c = side - 1.0
    camera = tetvol.Camera.perspective([c - 2.2 * 2 * side, c - 1.7 * 2 * side, c + 1.3 * 2 * side], [c, c, c],
                                       [0, 0, 1], 35)
    return scene, camera, build, per_add


def cancel_latency(scene, camera, threads: int, after: float) -> float:
    """Seconds from the first cancel() answering True (once `after` seconds have passed since the
    call began) to render returning."""
    start = time.perf_counter()
    asked = []

    def cancel():
        now = time.perf_counter()
        if now - start >= after:
            if not asked:
                asked.append(now)
            return True
        return False
    result = tetvol.render(scene, camera, SIZE, SIZE, threads=threads, cancel=cancel)
    end = time.perf_counter()
    if not result.cancelled or not asked:
        return float("nan")  # finished before the request
    return end - asked[0]


def measure(n: int, threads: int, log) -> dict:
    scene, camera, build, per_add = build_scene(n)
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", tetvol.errors.IncompleteImageWarning)  # rays meeting > 64 cubes
        tetvol.render(scene, camera, 8, 8, threads=threads)  # fields prepared once, as in a session
        frames = [tetvol.render(scene, camera, SIZE, SIZE, threads=threads).stats for _ in range(3)]
        frame = sorted(frames, key=lambda s: s["wall_seconds"])[1]
        plan = frame["setup_seconds"]
        # Cancel during the planning (right away) and during the tracing (halfway through it).
        during_plan = cancel_latency(scene, camera, threads, 0.0)
        during_trace = cancel_latency(scene, camera, threads, plan + 0.5 * frame["render_seconds"])
    row = {"instances": n, "build_seconds": build, "add_seconds_each": per_add, "plan_seconds": plan, "trace_seconds": frame["render_seconds"],
           "frame_seconds": frame["wall_seconds"], "cancel_planning_seconds": during_plan,
           "cancel_tracing_seconds": during_trace, "dropped_volumes": frame["dropped_volumes"],
           "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}
    log(f"  {n:,} instances: Scene built in {build:.2f} s (Scene.add: {per_add * 1e6:.1f} us each); planned in {plan:.3f} s, traced in "
        f"{frame['render_seconds']:.3f} s ({SIZE}^2); cancel {during_plan * 1e3:.1f} ms while planning, "
        f"{during_trace * 1e3:.1f} ms while tracing; peak RSS {row['peak_rss_mib']:.0f} MiB")
    return row


def run(args, log) -> list:
    log("many instances")
    return [measure(n, getattr(args, "threads", 0), log) for n in getattr(args, "instance_counts", COUNTS)]


def report(rows) -> list:
    """Markdown lines of the section, between its markers."""
    if not rows:
        return []
    hundred = next((r for r in rows if r["instances"] == 100_000), None)
    lines = [BEGIN, "## Many instances", ""]
    if hundred is not None:
        plan_met = hundred["plan_seconds"] < 1.0
        cancel = max(hundred["cancel_planning_seconds"], hundred["cancel_tracing_seconds"])
        lines += ["| target | floor | measured | met |", "|---|---|---|---|",
                  f"| 100,000 instances: the frame's planning | < 1 s | {hundred['plan_seconds']:.3f} s | "
                  f"{'yes' if plan_met else 'no'} |",
                  f"| 100,000 instances: cancel, while planning and while tracing | <= 0.1 s | "
                  f"{hundred['cancel_planning_seconds'] * 1e3:.1f} ms and {hundred['cancel_tracing_seconds'] * 1e3:.1f} "
                  f"ms | {'yes' if cancel <= 0.1 else 'no'} |", ""]
    lines += [f"A particle-like scene: N unit cubes of one medium on a lattice, each turned by a random rotation, "
              f"all in view ({SIZE}^2, pre-integrated, early termination at 0.999; the median of three frames). "
              "Planning: coalescing the media (hashed by mesh, field, transform and media), per-volume tables and "
              "screen bounds. Tracing: each tile lists the volumes whose screen bounds meet it, and in a tile of "
              "more than eight each ray tests those of its 8x8-pixel block. Cancel: from the first `cancel()` "
              "returning True to `render` returning (the planning polls every 1,024 volumes, a tile between rays). "
              "Scene built: `Scene.add_instances` with the (N, 4, 4) maps; `Scene.add` per instance costs "
              f"{rows[0]['add_seconds_each'] * 1e6:.0f} us each in Python (timed on up to 10,000).", "",
              "| instances | Scene built (s) | planning (s) | tracing (s) | cancel while planning (ms) | cancel while "
              "tracing (ms) | the process's peak memory so far (MiB) |", "|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['instances']:,} | {r['build_seconds']:.2f} | {r['plan_seconds']:.3f} | "
                     f"{r['trace_seconds']:.3f} | {r['cancel_planning_seconds'] * 1e3:.1f} | "
                     f"{r['cancel_tracing_seconds'] * 1e3:.1f} | {r['peak_rss_mib']:.0f} |")
    if rows and "machine" in rows[0]:
        lines += ["", f"Measured on {rows[0]['machine']}."]
    return lines + [END, ""]


def main(argv=None) -> int:
    from tetvol.bench import machine
    from tetvol.bench.report import update_section
    parser = argparse.ArgumentParser(prog="python -m tetvol.bench.instances", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("docs"))
    parser.add_argument("--threads", type=int, default=0)
    parser.add_argument("--counts", type=int, nargs="+", default=list(COUNTS))
    args = parser.parse_args(argv)
    args.instance_counts = args.counts
    rows = run(args, lambda text: print(text, flush=True))
    info = machine.describe()
    if rows:
        rows[0]["machine"] = f"{info['cpu']}, {info['cores']} cores; {info['date']}"
    update_section(args.out, BEGIN, END, report(rows)[:-1], "instances", rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
