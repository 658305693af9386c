# SPDX-License-Identifier: GPL-3.0-or-later
"""The fire rows: a generated two-grid fire (density absorbs, temperature glows) rendered by tetvol and
by Blender Cycles with the same grids, side by side, with times and errors.

The grids (80^3 nodes): a rising plume of smoke whose density falls off from its axis, and a hotter
core near its base; the temperature grid is normalised (kelvin / 2500 here, as the Principled
Volume's Temperature scales it). The model is the same on both sides: extinction and colour from the transfer function
on density (Cycles: Volume Absorption and Emission through ColorRamps, as the benchmark's other
scenes), plus the blackbody term of Cycles' Principled Volume on temperature (Cycles: the Principled
Volume itself at density 0, so its blackbody code is the one that runs; tetvol:
``Emission.blackbody``). Errors: RMSE over premultiplied RGBA at 256^2 against the float64 reference of
tetvol's tet mesh with the same emission (every 4th pixel in each direction), so Cycles' error
includes the difference between its trilinear grid and the tets (see Discretisation). Times: the
median of five steady 256^2 frames (tetvol), and of two renders after a first (Cycles, CPU, null
scattering). Writes docs/fire.png: tetvol exact, then Cycles at its largest sample count.

Run alone with ``python -m tetvol.bench.fire --out docs``; ``python -m tetvol.bench`` runs it too.
"""
from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import tempfile
from pathlib import Path

import numpy as np

import tetvol
from tetvol.bench.common import default_paths, image_grid
from tetvol import reference

BEGIN, END = "<!-- fire rows: python -m tetvol.bench.fire -->", "<!-- end of fire rows -->"
CYCLES_RUNNER = Path(__file__).resolve().parent / "cycles_runner.py"
SIZE, STRIDE, NODES = 256, 4, 80
CAMERA = {"projection": "perspective", "eye": [3.6, -3.0, 1.6], "target": [0.0, 0.0, 0.95], "up": [0, 0, 1],
          "fov_y": 42.0}
TF = [[0.0, 0.05, 0.05, 0.05, 0.0], [0.5, 0.12, 0.11, 0.1, 1.5], [2.0, 0.25, 0.23, 0.21, 4.0]]
BLACKBODY = {"intensity": 1.0, "temperature": 2500.0}   # kelvin per unit of the temperature grid


def fire_grids(n: int = NODES) -> tuple:
    """(density, temperature / 1000 K, index_to_world) of the generated fire, nodes on [-1, 1]^2 x [0, 2]."""
    x = np.linspace(-1.0, 1.0, n)
    z = np.linspace(0.0, 2.0, n)
    X, Y, Z = np.meshgrid(x, x, z, indexing="ij")
    sway = 0.15 * np.sin(3.0 * Z)
    r2 = (X - sway) ** 2 + Y ** 2
    width = 0.18 + 0.25 * Z
    density = 2.0 * np.exp(-r2 / width ** 2) * (1.0 - np.exp(-4.0 * Z)) * np.exp(-0.4 * Z)
    density *= 1.0 + 0.25 * np.sin(7 * X + 3 * Z) * np.cos(6 * Y - 2 * Z)
    temperature = 2.2 * np.exp(-r2 / (0.6 * width) ** 2) * np.exp(-1.6 * Z) * (1.0 - np.exp(-8.0 * Z))
    m = np.eye(4)
    m[:3, :3] = np.diag([2.0 / (n - 1), 2.0 / (n - 1), 2.0 / (n - 1)])
    m[:3, 3] = [-1.0, -1.0, 0.0]
    return np.maximum(density, 0.0), np.maximum(temperature, 0.0), m


def emission_for(temperature) -> tetvol.Emission:
    return tetvol.Emission.blackbody("temperature", float(temperature.min()), float(temperature.max()), **BLACKBODY)


def _rmse(a, b) -> float:
    return float(np.sqrt(np.mean((np.asarray(a, float) - np.asarray(b, float)) ** 2)))


def run(args, log) -> dict | None:
    if args.blender_python is None:
        log("fire: skipped (no Blender Python for Cycles)")
        return None
    log("fire: a generated two-grid fire, tetvol and Cycles")
    density, temperature, m = fire_grids()
    tf = tetvol.TransferFunction(TF)
    emission = emission_for(temperature)
    mesh = tetvol.from_grid(density, m, active=(tf, []), field="density", fields={"temperature": temperature},
                            emission=emission)
    camera = tetvol.Camera.from_json(CAMERA)
    cols = reference.sample_pixels(SIZE, STRIDE)
    truth, _ = reference.render_reference(mesh.points, mesh.tets, mesh.point_data["density"], CAMERA, SIZE, SIZE,
                                          tf=tf.points, stride=STRIDE,
                                          emission=(mesh.point_data["temperature"], emission.native_points()[:, :4]))
    out = {"nodes": NODES, "tets": mesh.num_tets, "size": SIZE, "stride": STRIDE, "tetvol": {}, "cycles": []}
    images = {}
    for mode in ("exact", "preint"):
        tetvol.render(mesh, camera, SIZE, SIZE, tf=tf, field="density", emission=emission, mode=mode)
        runs = [tetvol.render(mesh, camera, SIZE, SIZE, tf=tf, field="density", emission=emission, mode=mode,
                              early_termination=None) for _ in range(5)]
        images[mode] = runs[-1].rgba
        out["tetvol"][mode] = {"seconds": statistics.median(r.stats["wall_seconds"] for r in runs),
                               "rmse": _rmse(runs[-1].rgba[np.ix_(cols, cols)], truth)}
        log(f"  tetvol {mode}: {out['tetvol'][mode]['seconds'] * 1e3:.0f} ms, RMSE {out['tetvol'][mode]['rmse']:.1e}")
    # The same frame without the emission: what the light costs, as the ratio of medians of frames taken in
    # turns with and without it (so that a change in the machine's speed touches both alike).
    lit, plain = [], []
    for _ in range(7):
        for emitted, runs in ((emission, lit), (None, plain)):
            runs.append(tetvol.render(mesh, camera, SIZE, SIZE, tf=tf, field="density", emission=emitted,
                                      mode="exact", early_termination=None).stats["wall_seconds"])
    out["tetvol"]["no emission"] = {"seconds": statistics.median(plain[1:]),
                                    "light_cost": statistics.median(lit[1:]) / statistics.median(plain[1:])}
    log(f"  tetvol exact without the emission: {out['tetvol']['no emission']['seconds'] * 1e3:.0f} ms; "
        f"with it {out['tetvol']['no emission']['light_cost']:.2f}x")
    with tempfile.TemporaryDirectory(prefix="tetvol-fire-") as work:
        work = Path(work)
        np.savez(work / "grid.npz", values=density, index_to_world=m, temperature=temperature)
        job = {"vdb": str(work / "fire.vdb"), "values": str(work / "grid.npz"), "tf": TF,
               # The colour ramps span the transfer function's own ends (Blender clamps ramp positions to [0, 1])
               "low": float(TF[0][0]), "high": float(TF[-1][0]), "camera": CAMERA, "sizes": [SIZE],
               "configs": [{"biased": False, "samples": [16, 64, 256]}], "repeats": 2, "out": str(work),
               "emission": {"attribute": "temperature", **BLACKBODY},
               # Cycles samples a grid half a voxel beyond its outermost nodes, where the tets end
               "clip_box": [[-1.0, -1.0, 0.0], [1.0, 1.0, 2.0]]}
        (work / "job.json").write_text(json.dumps(job))
        done = subprocess.run([str(args.blender_python), str(CYCLES_RUNNER), str(work / "job.json")],
                              capture_output=True, text=True)
        if done.returncode != 0:
            log(f"  Cycles failed: {done.stderr.strip().splitlines()[-1] if done.stderr.strip() else done.returncode}")
            return out
        result = json.loads((work / "cycles_result.json").read_text())
        out["blender"] = result["blender"]
        for r in result["runs"]:
            image = _read_exr(r["image"], args.blender_python, work)
            images[f"cycles {r['samples']}"] = image
            out["cycles"].append({"samples": r["samples"], "seconds": r["median_seconds"],
                                  "rmse": _rmse(image[np.ix_(cols, cols)], truth)})
            log(f"  Cycles {r['samples']} spp: {r['median_seconds']:.2f} s, RMSE {out['cycles'][-1]['rmse']:.1e}")
    if args.out is not None and out["cycles"]:
        image_grid([[images["exact"], images[f"cycles {out['cycles'][-1]['samples']}"]]], args.out / "fire.png")
    return out


def _read_exr(path, blender_python, work) -> np.ndarray:
    """An EXR's pixels, read by the Blender Python's OpenImageIO (this environment may have none)."""
    target = work / (Path(path).stem + ".npy")
    code = ("import bpy, numpy as np, sys; bpy.utils.expose_bundled_modules(); import OpenImageIO as o; "
            "np.save(sys.argv[2], np.asarray(o.ImageBuf(sys.argv[1]).get_pixels(o.FLOAT)))")
    subprocess.run([str(blender_python), "-c", code, str(path), str(target)], check=True, capture_output=True)
    return np.load(target)




def report(rows: dict | None) -> list:
    if not rows or not rows.get("cycles"):
        return []
    t, c = rows["tetvol"], rows["cycles"]
    best = min(c, key=lambda r: r["rmse"])
    lines = [BEGIN, "## Fire: emission from a second grid, against Cycles", "",
             f"A generated fire ({rows['nodes']}^3 nodes, {rows['tets']:,} tets kept): density absorbs through the "
             "transfer function, temperature glows as Cycles' Principled Volume's blackbody term (intensity "
             f"{BLACKBODY['intensity']:g}, {BLACKBODY['temperature']:g} K per unit). {rows['size']}^2; RMSE over "
             f"premultiplied RGBA against the float64 reference of the tet mesh with the same emission (every "
             f"{rows['stride']}th pixel), so Cycles' includes its trilinear grid's difference from the tets. "
             f"Cycles: Blender {rows.get('blender', '?')}, CPU, null scattering.", "",
             "| renderer | time 256^2 (s) | RMSE |", "|---|---:|---:|"]
    for mode in ("exact", "preint"):
        lines.append(f"| tetvol {mode} | {t[mode]['seconds']:.3f} | {t[mode]['rmse']:.1e} |")
    if "no emission" in t:
        lines.append(f"| tetvol exact without the emission (smoke only) | {t['no emission']['seconds']:.3f} | |")
    for r in c:
        lines.append(f"| Cycles {r['samples']} spp | {r['seconds']:.2f} | {r['rmse']:.1e} |")
    lines += ["", f"Cycles' lowest error here is at {best['samples']} spp, in {best['seconds']:.2f} s; tetvol exact "
              f"takes {t['exact']['seconds']:.3f} s at an error {best['rmse'] / max(t['exact']['rmse'], 1e-30):.0f}x "
              "lower against this reference. With the emission field the packet tracer carries the second field's "
              "value and its light's interval in lanes: a step on one interval of each function is one piece, "
              "integrated in lanes (thin ones in closed form, as the scalar rule, bit for bit), and a step that "
              "crosses a control value of either function is cut lane by lane and its pieces integrated in lanes "
              "(docs/method.md, The volume integral); its time against the smoke alone is what the light costs"
              + (f": {t['no emission']['light_cost']:.2f}x (frames in turns with and without the emission; "
                 "issue 24's floor is 1.5x)." if "light_cost" in t.get("no emission", {}) else "."), "",
              "![tetvol exact, then Cycles](fire.png)", "", END, ""]
    return lines


def update_in_place(out: Path, rows) -> None:
    from tetvol.bench.report import update_section
    update_section(out, BEGIN, END, report(rows), "fire", rows)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m tetvol.bench.fire", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("docs"))
    parser.add_argument("--blender-python", type=Path, default=None)
    args = parser.parse_args(argv)
    default_paths(args)
    rows = run(args, lambda text: print(text, flush=True))
    if rows is None or not rows.get("cycles"):
        return 1
    update_in_place(args.out, rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
