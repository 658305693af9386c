# SPDX-License-Identifier: GPL-3.0-or-later
"""What several volumes cost: the smooth field's 1M-tet mesh as one volume, as two volumes side by
side (each ray meets one: the one-volume loops), against one merged mesh holding both, as two
volumes one behind the other (each ray meets both, one after the other), as two coincident volumes
(one medium of twice the extinction), as two volumes overlapping over most of their boxes (every
ray walks both together: overlapping media), and with a second volume that cannot show (zero
extinction over its field's range). 512^2, pre-integrated, no early termination, median of five
frames; each row says which share of its tet steps the packet tracer took.

Run alone with ``python -m tetvol.bench.scene_cost --out docs``: it updates this section of
performance.md and performance.json's ``several_volumes`` entry in place."""
from __future__ import annotations

import json
import statistics
from pathlib import Path

import numpy as np

import tetvol

SCENES = Path(__file__).resolve().parent / "scenes"
BEGIN, END = "<!-- several volumes rows: python -m tetvol.bench.scene_cost -->", "<!-- end of several volumes rows -->"


def _frame(scene, camera, threads, **kwargs) -> tuple:
    """(median seconds, the share of tet steps the packet tracer took, invisible volumes left out)."""
    tetvol.render(scene, camera, 512, 512, threads=threads, early_termination=None, **kwargs)
    runs = [tetvol.render(scene, camera, 512, 512, threads=threads, early_termination=None, **kwargs).stats
            for _ in range(5)]
    share = runs[0]["packet_tet_steps"] / max(runs[0]["tet_steps"], 1)
    return statistics.median(s["wall_seconds"] for s in runs), share, int(runs[0].get("invisible_volumes", 0))


def run(args, smooth_grid, log) -> dict:
    spec = json.loads((SCENES / "smooth.json").read_text())
    tf = tetvol.TransferFunction.from_json(spec["tf"])
    values, m = smooth_grid(spec["grids"]["1m"])
    mesh = tetvol.from_grid(values, m)
    camera = tetvol.Camera.from_json(spec["camera"])
    wide = tetvol.Camera.from_json({**spec["camera"], "eye": [3.3, -4.2, 2.85], "target": [0.0, 1.25, 0.0]})
    out = {"tets": mesh.num_tets}
    threads = getattr(args, "threads", 0)

    def measure(key, scene, view, **kwargs):
        seconds, share, invisible = _frame(scene, view, threads, **kwargs)
        out[f"{key}_seconds"], out[f"{key}_packet_share"] = seconds, share
        if invisible:
            out[f"{key}_invisible"] = invisible

    one = tetvol.Scene()
    one.add(mesh, tf=tf)
    measure("one_volume", one, camera)
    shift = np.eye(4)
    shift[1, 3] = 2.5
    side = tetvol.Scene()
    side.add(mesh, tf=tf)
    side.add(mesh, tf=tf, transform=shift)
    measure("side_by_side", side, wide)
    moved = np.asarray(mesh.points) + shift[:3, 3]
    merged = tetvol.TetMesh(np.concatenate([mesh.points, moved]),
                            np.concatenate([mesh.tets, np.asarray(mesh.tets) + mesh.num_points]),
                            {"value": np.concatenate([mesh.point_data["value"]] * 2)},
                            point_gradients={"value": np.concatenate([mesh.vertex_gradients()] * 2)})
    measure("merged_mesh", merged, wide, tf=tf)
    # One behind the other: the copy scaled about the eye so that it fills the same part of the view from
    # 2.5 box diagonals farther away (clear of the first along every ray): every ray through the first meets
    # the second.
    points = np.asarray(mesh.points)
    extent = np.linalg.norm(np.ptp(points, axis=0))
    centre = 0.5 * (points.min(axis=0) + points.max(axis=0))
    grow = 1.0 + 2.5 * extent / np.linalg.norm(centre - camera.eye)
    back = np.diag([grow, grow, grow, 1.0])
    back[:3, 3] = camera.eye * (1.0 - grow)
    behind = tetvol.Scene()
    behind.add(mesh, tf=tf)
    behind.add(mesh, tf=tf, transform=back)
    measure("behind", behind, camera)
    both = tetvol.Scene()
    both.add(mesh, tf=tf)
    both.add(mesh, tf=tf)
    measure("coincident", both, camera)
    half = np.eye(4)
    half[:3, 3] = [0.5, 0.4, 0.3]
    overlapping = tetvol.Scene()
    overlapping.add(mesh, tf=tf)
    overlapping.add(mesh, tf=tf, transform=half)
    measure("overlapping", overlapping, camera)
    lo, hi = float(np.min(values)), float(np.max(values))
    dark = tetvol.TransferFunction([(lo, 1.0, 1.0, 1.0, 0.0), (hi, 1.0, 1.0, 1.0, 0.0)])
    hidden = tetvol.Scene()
    hidden.add(mesh, tf=tf)
    hidden.add(mesh, tf=dark, transform=half)
    measure("invisible_second", hidden, camera)
    log(f"scenes: one volume {out['one_volume_seconds']:.3f} s; two side by side {out['side_by_side_seconds']:.3f} s "
        f"(one merged mesh {out['merged_mesh_seconds']:.3f} s); one behind the other {out['behind_seconds']:.3f} s; "
        f"two coincident {out['coincident_seconds']:.3f} s; two overlapping {out['overlapping_seconds']:.3f} s; "
        f"with one that cannot show {out['invisible_second_seconds']:.3f} s")
    return out


ROWS = (("one_volume", "one volume"),
        ("side_by_side", "two volumes side by side (each ray meets one)"),
        ("merged_mesh", "the same two as one merged mesh"),
        ("behind", "two volumes one behind the other (the second a magnified copy farther away: each ray through "
                   "the first meets the second)"),
        ("coincident", "two coincident copies (one medium of twice the extinction)"),
        ("overlapping", "two volumes overlapping over most of their boxes (shifted by a quarter of the box)"),
        ("invisible_second", "the volume and a second one that cannot show (zero extinction over its field's range), "
                             "overlapping it"))


def report(result: dict | None) -> list:
    if not result:
        return []
    one = result["one_volume_seconds"]
    lines = [BEGIN, "## Several volumes", "",
             f"The smooth field's {result['tets'] / 1e6:.2f}M-tet mesh at 512^2 (pre-integrated, no early termination, "
             "median of five frames); in packets: the share of the frame's tet steps the packet tracer took "
             "(`stats[\"packet_tet_steps\"]` of `stats[\"tet_steps\"]`), the rest being the scalar tracers'.", "",
             "| scene | frame (s) | against one volume | in packets |", "|---|---:|---:|---:|"]
    for key, label in ROWS:
        if f"{key}_seconds" not in result:
            continue
        seconds = result[f"{key}_seconds"]
        share = result.get(f"{key}_packet_share")
        lines.append(f"| {label} | {seconds:.3f} | {seconds / one:.2f}x | "
                     f"{'' if share is None else f'{100 * share:.0f} %'} |")
    lines += ["", "Rays that meet one volume run that volume's packet loop (side by side); copies of one medium in "
              "one place walk as one medium of the summed extinction; a ray that meets several volumes whose boxes "
              "do not overlap along it runs each one's packet loop in depth order, the radiance carried from one to "
              "the next (one behind the other); only where boxes overlap along a ray does the scalar scene tracer "
              "walk them together, integrating the union of their segments (docs/method.md, Scenes), which the "
              "overlapping row prices. "
              "A volume that cannot show (no extinction, isosurface or light over its fields' ranges) is left out "
              "when the frame is planned (`stats[\"invisible_volumes\"]`): its row costs what one volume costs.",
              END, ""]
    return lines


def main(argv=None) -> int:
    import argparse

    from tetvol.bench import machine
    from tetvol.bench.common import smooth_grid
    from tetvol.bench.report import update_section
    parser = argparse.ArgumentParser(prog="python -m tetvol.bench.scene_cost", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("docs"))
    parser.add_argument("--threads", type=int, default=0)
    args = parser.parse_args(argv)
    result = run(args, smooth_grid, lambda text: print(text, flush=True))
    info = machine.describe()
    result["machine"] = f"{info['cpu']}, {info['cores']} cores; {info['date']}"
    lines = report(result)
    lines.insert(-2, f"\nMeasured on {result['machine']}.")
    update_section(args.out, BEGIN, END, lines[:-1], "several_volumes", result)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
