# SPDX-License-Identifier: GPL-3.0-or-later
"""What several volumes cost: the smooth field's 1M-tet mesh as one volume, as two volumes side by
side (each ray meets one: the one-volume loops), against one merged mesh holding both, and as
two coincident volumes (every ray walks both together: overlapping media). 512^2, pre-integrated,
no early termination, median of five frames."""
from __future__ import annotations

import json
import statistics
from pathlib import Path

import numpy as np

import tetvol

SCENES = Path(__file__).resolve().parent / "scenes"


def _frame(scene, camera, threads, **kwargs) -> float:
    tetvol.render(scene, camera, 512, 512, threads=threads, early_termination=None, **kwargs)
    return statistics.median(tetvol.render(scene, camera, 512, 512, threads=threads, early_termination=None,
                                           **kwargs).stats["wall_seconds"] for _ in range(5))


def run(args, smooth_grid, log) -> dict:
    spec = json.loads((SCENES / "smooth.json").read_text())
    tf = tetvol.TransferFunction.from_json(spec["tf"])
    values, m = smooth_grid(spec["grids"]["1m"])
    mesh = tetvol.from_grid(values, m)
    camera = tetvol.Camera.from_json(spec["camera"])
    wide = tetvol.Camera.from_json({**spec["camera"], "eye": [3.3, -4.2, 2.85], "target": [0.0, 1.25, 0.0]})
    out = {"tets": mesh.num_tets}
    one = tetvol.Scene()
    one.add(mesh, tf=tf)
    out["one_volume_seconds"] = _frame(one, camera, args.threads)
    shift = np.eye(4)
    shift[1, 3] = 2.5
    side = tetvol.Scene()
    side.add(mesh, tf=tf)
    side.add(mesh, tf=tf, transform=shift)
    out["side_by_side_seconds"] = _frame(side, wide, args.threads)
    moved = np.asarray(mesh.points) + shift[:3, 3]
    merged = tetvol.TetMesh(np.concatenate([mesh.points, moved]),
                            np.concatenate([mesh.tets, np.asarray(mesh.tets) + mesh.num_points]),
                            {"value": np.concatenate([mesh.point_data["value"]] * 2)},
                            point_gradients={"value": np.concatenate([mesh.vertex_gradients()] * 2)})
    out["merged_mesh_seconds"] = _frame(merged, wide, args.threads, tf=tf)
    both = tetvol.Scene()
    both.add(mesh, tf=tf)
    both.add(mesh, tf=tf)
    out["coincident_seconds"] = _frame(both, camera, args.threads)
    half = np.eye(4)
    half[:3, 3] = [0.5, 0.4, 0.3]
    overlapping = tetvol.Scene()
    overlapping.add(mesh, tf=tf)
    overlapping.add(mesh, tf=tf, transform=half)
    out["overlapping_seconds"] = _frame(overlapping, camera, args.threads)
    log(f"scenes: one volume {out['one_volume_seconds']:.3f} s; two side by side {out['side_by_side_seconds']:.3f} s "
        f"(one merged mesh {out['merged_mesh_seconds']:.3f} s); two coincident {out['coincident_seconds']:.3f} s; "
        f"two overlapping {out['overlapping_seconds']:.3f} s")
    return out


def report(result: dict | None) -> list:
    if not result:
        return []
    return ["## Several volumes", "",
            f"The smooth field's {result['tets'] / 1e6:.2f}M-tet mesh at 512^2 (pre-integrated, no early termination, "
            "median of five frames):", "",
            "| scene | frame (s) |", "|---|---:|",
            f"| one volume | {result['one_volume_seconds']:.3f} |",
            f"| two volumes side by side (each ray meets one) | {result['side_by_side_seconds']:.3f} |",
            f"| the same two as one merged mesh | {result['merged_mesh_seconds']:.3f} |",
            f"| two coincident copies (one medium of twice the extinction) | {result['coincident_seconds']:.3f} |",
            f"| two volumes overlapping over most of their boxes (shifted by a quarter of the box) | "
            f"{result['overlapping_seconds']:.3f} |",
            "", "Volumes one behind the other or side by side run the one-volume loops (the packet tracer) with the "
            "ray's radiance carried from one to the next; copies of one medium in one place walk as one medium of "
            "the summed extinction; where different volumes overlap the ray walks them together in the scalar "
            "scene tracer and integrates the union of their segments (docs/method.md, Scenes), which the last row "
            "prices.", ""]
