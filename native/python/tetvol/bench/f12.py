# SPDX-License-Identifier: GPL-3.0-or-later
"""The F12 rows: what an artist waits for in Blender. smoke.vdb imported as a Volume object in headless
Blender (the extension installed from its zip, bench/f12_runner.py), rendered by the TETVOL engine at
512^2 for each Quality > Voxels choice: the first F12 from nothing (reading the file, converting, the
first frame), the next ones (the conversion cached), and a sequence of four frames that are copies of
the file under frame-numbered names, so that each frame converts anew, as each frame of a simulation's
cache does.

Run alone with ``python -m tetvol.bench.f12 --out docs`` (it needs .venv-blender and the extension zip
that scripts/setup.sh builds); ``python -m tetvol.bench`` runs it too.
"""
from __future__ import annotations

import argparse
import glob
import json
import statistics
import subprocess
import tempfile
from pathlib import Path

BEGIN, END = "<!-- f12 rows: python -m tetvol.bench.f12 -->", "<!-- end of f12 rows -->"
RUNNER = Path(__file__).resolve().parent / "f12_runner.py"
QUALITIES = ("FINAL", "DRAFT", "COARSE")
VIEW = (0.3, -1.6, 0.6)   # the camera's offset from the volume's centre, in units of its half diagonal


def run(args, log) -> dict | None:
    zips = sorted(glob.glob(str(Path(args.extension_dir) / "tetvol-*.zip")))
    vdb = Path(args.data) / "smoke.vdb"
    if args.blender_python is None or not zips or not vdb.is_file():
        log("f12: skipped (needs .venv-blender, the extension zip of scripts/setup.sh and smoke.vdb)")
        return None
    log("f12: smoke.vdb in headless Blender, F12 per Quality > Voxels")
    with tempfile.TemporaryDirectory(prefix="tetvol-f12-") as work:
        job = {"zip": zips[-1], "vdb": str(vdb.resolve()), "size": 512, "view": list(VIEW),
               "qualities": list(QUALITIES), "repeats": 3, "sequence": 4, "out": str(Path(work) / "f12.json")}
        (Path(work) / "job.json").write_text(json.dumps(job))
        done = subprocess.run([str(args.blender_python), str(RUNNER), str(Path(work) / "job.json")],
                              capture_output=True, text=True)
        if done.returncode != 0:
            log(f"  failed: {done.stderr.strip().splitlines()[-1] if done.stderr.strip() else done.returncode}")
            return None
        out = json.loads((Path(work) / "f12.json").read_text())
    for quality, q in out["qualities"].items():
        log(f"  {quality}: first {q['first_seconds']:.2f} s, then {statistics.median(q['again_seconds']):.2f} s, "
            f"a sequence frame {statistics.median(q['sequence_seconds']):.2f} s")
    return out


def report(rows: dict | None) -> list:
    if not rows or not rows.get("qualities"):
        return []
    names = {"FINAL": "Final (default: the voxels' trilinear interpolation)",
             "DRAFT": "Draft (the tets' linear blend)", "COARSE": "Coarse (the adaptive mesh, Tolerance 0.001)"}
    lines = [BEGIN, "## F12 in Blender", "",
             f"smoke.vdb as a Volume object in headless Blender {rows.get('blender', '?')} (the extension installed "
             f"from its zip), the TETVOL engine at {rows['size']}^2: the first F12 from nothing (the file read, the "
             "conversion, the first frame), the next ones with the conversion cached (median of "
             f"{len(next(iter(rows['qualities'].values()))['again_seconds'])}), and one F12 per frame of a sequence "
             "of copies of the file under frame-numbered names, each frame converting anew as a simulation's "
             "frames do (median). Ratio: the first F12 against the next.", "",
             "| Quality > Voxels | first F12 (s) | next F12 (s) | ratio | a sequence frame (s) |",
             "|---|---:|---:|---:|---:|"]
    for quality, q in rows["qualities"].items():
        again = statistics.median(q["again_seconds"])
        lines.append(f"| {names.get(quality, quality)} | {q['first_seconds']:.2f} | {again:.2f} | "
                     f"{q['first_seconds'] / again:.2f} | {statistics.median(q['sequence_seconds']):.2f} |")
    machine = rows.get("machine")
    if machine:
        lines += ["", f"Measured on {machine}."]
    return lines + ["", END, ""]


def update_in_place(out: Path, rows) -> None:
    from tetvol.bench.report import update_section
    update_section(out, BEGIN, END, report(rows), "f12", rows)


def main(argv=None) -> int:
    from tetvol.bench import machine
    from tetvol.bench.common import default_paths
    parser = argparse.ArgumentParser(prog="python -m tetvol.bench.f12", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("docs"))
    parser.add_argument("--data", type=Path, default=Path("..") / "shared" / "data")
    parser.add_argument("--blender-python", type=Path, default=None)
    parser.add_argument("--extension-dir", type=Path, default=Path("build") / "extension")
    args = parser.parse_args(argv)
    default_paths(args)
    rows = run(args, lambda text: print(text, flush=True))
    if rows is None:
        return 1
    info = machine.describe()
    rows["machine"] = f"{info['cpu']}, {info['cores']} cores; {info['date']}"
    update_in_place(args.out, rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
