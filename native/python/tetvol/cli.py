# SPDX-License-Identifier: GPL-3.0-or-later
"""Command line: ``python -m tetvol render|render-series|scene|info|demo``.

Bad input (a missing file, a malformed mesh, JSON or option) and a failing
file system print one line to stderr and exit with status 2; any other
exception is a bug in tetvol and prints one line naming it an internal error,
with status 70 (EX_SOFTWARE in sysexits.h). There is no traceback either way
unless TETVOL_TRACEBACK is set in the environment.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
import traceback
from pathlib import Path

from ._checks import thread_count
from .errors import TetvolError


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, status 2, like every other bad input
        raise _UsageError(f"{self.prog}: {message}")


class _UsageError(Exception):
    pass


def _size(text: str) -> tuple:
    try:
        w, h = text.lower().split("x")
        width, height = int(w), int(h)
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must look like 640x480, got {text!r}") from None
    if width <= 0 or height <= 0:
        raise argparse.ArgumentTypeError(f"size must be positive, got {text!r}")
    return width, height


def _iso(text: str):
    from .scene import Isosurface

    value, _, color = text.partition(":")
    try:
        number = float(value)
        parts = [float(x) for x in color.split(",")] if color else [1.0, 1.0, 1.0]
    except ValueError:
        raise argparse.ArgumentTypeError(f"isosurface must look like VALUE:R,G,B,A, got {text!r}") from None
    if len(parts) not in (3, 4):
        raise argparse.ArgumentTypeError(f"isosurface must look like VALUE:R,G,B,A, got {text!r}")
    try:  # Isosurface's own message (a value that is not finite, say)
        return Isosurface(number, tuple(parts[:3]), parts[3] if len(parts) == 4 else 1.0)
    except (TetvolError, ValueError) as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def _threads(text: str) -> int:
    try:
        return thread_count(int(text), "threads")
    except ValueError as error:  # int() failed, or InvalidArgumentError (a ValueError) from the check
        raise argparse.ArgumentTypeError(
            str(error) if isinstance(error, TetvolError) else f"expected an integer, got {text!r}") from None


def _steps(text: str) -> slice:
    parts = text.split(":")
    try:
        numbers = [int(p) if p.strip() else None for p in parts]
    except ValueError:
        numbers = []
    if not 2 <= len(parts) <= 3 or len(numbers) != len(parts):
        raise argparse.ArgumentTypeError(f"expected FIRST:END or FIRST:END:STRIDE (integers), got {text!r}")
    return slice(*numbers)


def _workers(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 0, got {text!r}")
    return value


def _threshold(text: str):
    if text.lower() in ("none", "off"):
        return None
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number in (0, 1] or 'none', got {text!r}") from None


def _frame_options(parser, camera_required: bool = True,
                   out_help: str = "output image, .exr (linear) or .png (sRGB)") -> None:
    """The options of a frame, shared by render, render-series and scene."""
    parser.add_argument("--camera", required=camera_required,
                        help="camera JSON" + ("" if camera_required else " (default: the scene's \"camera\")"))
    parser.add_argument("--size", required=True, type=_size, help="image size WxH")
    parser.add_argument("--out", required=True, help=out_help)
    parser.add_argument("--mode", choices=("preint", "exact"), default="preint")
    parser.add_argument("--threads", type=_threads, default=0, help="worker threads (0: all cores)")
    parser.add_argument("--ambient", type=float, default=0.2)
    parser.add_argument("--diffuse", type=float, default=0.7)
    parser.add_argument("--specular", type=float, default=0.3)
    parser.add_argument("--shininess", type=float, default=32.0)
    parser.add_argument("--normals", choices=("smooth", "flat"), default="smooth")
    parser.add_argument("--early-termination", type=_threshold, default=0.999, metavar="ALPHA",
                        help="stop a ray at this opacity ('none': never)")
    parser.add_argument("--psi-size", type=int, default=512, help="psi table size per axis (preint mode)")
    parser.add_argument("--samples", type=int, default=1, help="rays per pixel, a square number (1, 4, 9, ...)")
    parser.add_argument("--backend", default="auto", choices=("auto", "cpu", "cuda"))
    parser.add_argument("--stats", help="write the frame statistics to this JSON file")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="tetvol", description="Ray casting of tetrahedral meshes.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    render = sub.add_parser("render", help="render a mesh to an image")
    render.add_argument("mesh", help="mesh file (.vtu, .vtk, .msh, .npz, PLOT3D grid with --q, ...)")
    render.add_argument("--q", help="PLOT3D solution file for a PLOT3D grid")
    render.add_argument("--function", help="PLOT3D function file for a PLOT3D grid")
    render.add_argument("--field", help="point or cell field to render (default: the first point field)")
    render.add_argument("--cell-data", choices=("cells", "points"), default="cells",
                        help="a file's cell data as cell fields, or averaged to the points (for isosurfaces)")
    render.add_argument("--nonfinite", choices=("skip", "mask"), default="skip",
                        help="an array with NaN or inf: left out, or kept with the tets around those values "
                             "left out")
    render.add_argument("--tf", help="transfer function JSON: {\"points\": [[value, r, g, b, extinction], ...]}, "
                                     "or a colormap's name (viridis, coolwarm, 'Cool to Warm', ...) over the "
                                     "field's range (or --range)")
    render.add_argument("--range", type=float, nargs=2, metavar=("LOW", "HIGH"),
                        help="the values a colormap named by --tf spans (default: the field's range)")
    render.add_argument("--percentiles", type=float, nargs=2, metavar=("P_LOW", "P_HIGH"),
                        help="a colormap named by --tf spans these percentiles of the field's values "
                             "(e.g. 1 99: a few outliers do not squeeze the colours)")
    render.add_argument("--iso", action="append", type=_iso, default=[], metavar="VALUE:R,G,B,A",
                        help="isosurface at VALUE with colour and opacity (repeatable)")
    render.add_argument("--legend", action="store_true",
                        help="draw the transfer function's colour legend at the image's right edge")
    _frame_options(render)

    series = sub.add_parser("render-series", help="render every step of a time series, here or on a Dask cluster")
    series.add_argument("series", help="a .pvd collection, one file of a numbered run (flow_0001.vtu, ...) or a "
                                       "quoted glob pattern ('out/step_*.vtu')")
    series.add_argument("--field", help="point or cell field to render (default: the first that varies)")
    series.add_argument("--cell-data", choices=("cells", "points"), default="cells",
                        help="a file's cell data as cell fields, or averaged to the points (for isosurfaces)")
    series.add_argument("--nonfinite", choices=("skip", "mask"), default="skip",
                        help="an array with NaN or inf: left out, or kept with the tets around those values "
                             "left out")
    series.add_argument("--tf", help="transfer function JSON, or a colormap's name over --range (default: the "
                                     "first step's range, for every frame)")
    series.add_argument("--range", type=float, nargs=2, metavar=("LOW", "HIGH"),
                        help="the values a colormap named by --tf spans")
    series.add_argument("--percentiles", type=float, nargs=2, metavar=("P_LOW", "P_HIGH"),
                        help="a colormap named by --tf spans these percentiles of the first step's values")
    series.add_argument("--iso", action="append", type=_iso, default=[], metavar="VALUE:R,G,B,A",
                        help="isosurface at VALUE with colour and opacity (repeatable)")
    series.add_argument("--steps", type=_steps, metavar="FIRST:END[:STRIDE]",
                        help="the steps to render, as a Python slice (default: all)")
    series.add_argument("--workers", type=_workers, default=0,
                        help="worker processes of a local Dask cluster (0: render here, one frame after another)")
    series.add_argument("--scheduler", metavar="ADDRESS",
                        help="render on the running Dask scheduler at ADDRESS (tcp://host:8786) instead")
    _frame_options(series, out_help="output pattern naming {step} (or {time}), .exr or .png: "
                                    "'frames/frame_{step:04d}.png'")

    scene = sub.add_parser("scene", help="render a scene of several volumes (a JSON file) to an image")
    scene.add_argument("scene", help="scene JSON: {\"volumes\": [{\"mesh\": path, \"field\", \"tf\", "
                                     "\"isosurfaces\", \"transform\": 4x4}, ...], \"camera\": {...}}")
    _frame_options(scene, camera_required=False)


    info = sub.add_parser("info", help="print a mesh's validation report")
    info.add_argument("mesh")
    info.add_argument("--q", help="PLOT3D solution file for a PLOT3D grid")
    info.add_argument("--function", help="PLOT3D function file for a PLOT3D grid")
    info.add_argument("--json", action="store_true", help="print the report as JSON")
    info.add_argument("--nonfinite", choices=("skip", "mask"), default="skip",
                      help="an array with NaN or inf: left out, or kept with the tets around those values left out")

    demo = sub.add_parser("demo", help="make the demo scene and render it")
    demo.add_argument("--out", default="demo.png", help="output image")
    demo.add_argument("--scene", default="build/demo", help="folder for the scene files")
    demo.add_argument("--size", type=_size, default=(800, 600))
    return parser


def _writable(option: str, path: Path) -> None:
    if path.is_dir():
        raise _UsageError(f"tetvol render: {option} {path} is a directory")
    if not path.parent.is_dir():
        raise _UsageError(f"tetvol render: {option} {path}: folder {path.parent} does not exist")


def _check_outputs(args) -> None:
    if Path(args.out).suffix.lower() not in (".exr", ".png"):
        raise _UsageError(f"tetvol {args.command}: --out must end in .exr or .png, got {args.out}")
    # Before the render, which would otherwise be lost to an output that cannot be written.
    for option, path in (("--out", args.out), ("--stats", args.stats)):
        if path is not None:
            _writable(option, Path(path))


def _look(args):
    """(transfer function, whether --tf named a colormap) from --tf, --iso, --range and --percentiles:
    a file or JSON text is a transfer function (loaded here), any other word names a colormap (the
    name is returned: its range comes from the data)."""
    from .transfer import TransferFunction
    if not args.tf and not args.iso:
        raise _UsageError(f"tetvol {args.command}: nothing to draw; give --tf, --iso or both")
    colormap = bool(args.tf) and not Path(args.tf).exists() and not args.tf.lstrip().startswith("{")
    if (args.range is not None or args.percentiles is not None) and not colormap:
        raise _UsageError(f"tetvol {args.command}: --range and --percentiles apply to a colormap named by --tf")
    if args.range is not None and args.percentiles is not None:
        raise _UsageError(f"tetvol {args.command}: give --range or --percentiles, not both")
    if not args.tf:
        return None, False
    return (args.tf if colormap else TransferFunction.from_json(Path(args.tf))), colormap


def _render(args) -> int:
    from .camera import Camera
    from .io import load

    _check_outputs(args)
    camera = Camera.from_json(Path(args.camera))
    tf, colormap = _look(args)
    mesh = load(args.mesh, q=args.q, function=args.function, cell_data=args.cell_data, threads=args.threads,
                nonfinite=args.nonfinite)
    if colormap:
        from .scene import colormap_for
        tf = colormap_for(mesh, mesh.resolve_field(args.field), args.tf, args.range, args.percentiles)
    if args.legend and tf is None:
        raise _UsageError("tetvol render: --legend needs a transfer function (--tf)")
    legend = (tf, mesh.resolve_field(args.field)) if args.legend else None
    return _frame(args, mesh, camera, dict(tf=tf, isosurfaces=args.iso, field=args.field), legend)


def _render_series(args) -> int:
    from .camera import Camera
    from .scene import Shading
    from .series import load_series
    from .series_render import render_series

    if args.stats is not None:
        _writable("--stats", Path(args.stats))
    camera = Camera.from_json(Path(args.camera))
    tf, _ = _look(args)   # (a colormap's name is ranged by render_series on the first step)
    series = load_series(args.series, cell_data=args.cell_data, threads=args.threads, nonfinite=args.nonfinite)
    steps = range(len(series))[args.steps] if args.steps is not None else None
    if steps is not None and len(steps) == 0:
        raise _UsageError(f"tetvol render-series: --steps selects none of the series' {len(series)} steps")
    width, height = args.size
    shown = [0]

    def progress(done, total):   # a line that grows: one bar on a terminal, a few lines in a log
        if sys.stderr.isatty():
            bar = "#" * (30 * done // total)
            print(f"\rtetvol render-series: [{bar:<30}] {done}/{total} frames", end="" if done < total else "\n",
                  file=sys.stderr, flush=True)
        elif done == total or done * 10 // total > shown[0]:
            shown[0] = done * 10 // total
            print(f"tetvol render-series: {done}/{total} frames", file=sys.stderr, flush=True)

    start = time.perf_counter()
    results = render_series(series, args.out, camera, width, height, steps=steps, tf=tf, isosurfaces=args.iso,
                            field=args.field, colormap_range=tuple(args.range) if args.range else None,
                            colormap_percentiles=tuple(args.percentiles) if args.percentiles else None,
                            workers=args.workers, scheduler=args.scheduler,
                            threads=args.threads if args.threads else None, progress=progress,
                            mode=args.mode, backend=args.backend,
                            shading=Shading(args.ambient, args.diffuse, args.specular, args.shininess),
                            early_termination=args.early_termination, normals=args.normals, psi_size=args.psi_size,
                            samples=args.samples)
    where = (f"on {args.scheduler}" if args.scheduler else
             f"on {args.workers} local workers" if args.workers else "in this process")
    print(f"{len(results)} frames {where} in {time.perf_counter() - start:.2f} s: {results[0]['out']} ... "
          f"{results[-1]['out']}")
    if args.stats:
        with open(args.stats, "w", encoding="utf-8") as handle:
            json.dump(results, handle, indent=2)
    return 0


def _scene(args) -> int:
    from .camera import Camera
    from .scene import Scene
    from .transfer import _load_json

    _check_outputs(args)
    scene = Scene.from_json(Path(args.scene), threads=args.threads)
    if args.camera:
        camera = Camera.from_json(Path(args.camera))
    else:
        data = _load_json(Path(args.scene), "scene")
        if "camera" not in data:
            raise _UsageError("tetvol scene: the scene has no \"camera\"; give --camera")
        camera = Camera.from_json(data["camera"])
    return _frame(args, scene, camera, {})


def _frame(args, scene, camera, content: dict, legend=None) -> int:
    """Renders a mesh or a scene with the frame options and writes the image (and stats), with the
    colour legend of ``legend`` = (transfer function, title) drawn into it."""
    from .image import write_image
    from .render import render
    from .scene import Shading

    shading = Shading(args.ambient, args.diffuse, args.specular, args.shininess)
    width, height = args.size
    result = render(scene, camera, width, height, mode=args.mode, backend=args.backend, threads=args.threads,
                    shading=shading, early_termination=args.early_termination, normals=args.normals,
                    psi_size=args.psi_size, samples=args.samples, **content)
    rgba = result.rgba
    if legend is not None:
        from .image import draw_legend
        rgba = draw_legend(rgba, legend[0], title=legend[1])
    write_image(args.out, rgba, depth=result.depth if args.out.lower().endswith(".exr") else None)
    stats = result.stats
    print(f"{args.out}: {width}x{height}, {stats['tet_steps']:,} tet steps in {stats['render_seconds']:.3f} s "
          f"({stats['tet_steps_per_second'] / 1e6:.1f} M steps/s, {stats['threads']} threads)")
    if args.stats:
        with open(args.stats, "w", encoding="utf-8") as handle:
            json.dump(stats, handle, indent=2, default=float)
    return 0


def _info(args) -> int:
    from .io import load

    mesh = load(args.mesh, q=args.q, function=args.function, nonfinite=args.nonfinite)
    if args.json:
        out = mesh.report.as_dict()
        out["fields"] = mesh.field_names
        out["cell_fields"] = mesh.cell_field_names
        out["preprocessing_seconds"] = mesh.preprocessing_seconds
        print(json.dumps(out, indent=2))
    else:
        print(f"{args.mesh}")
        print(mesh.report.format())
        print("point fields           " + (", ".join(mesh.field_names) or "none"))
        print("cell fields            " + (", ".join(mesh.cell_field_names) or "none"))
        print(f"preprocessing          {mesh.preprocessing_seconds:12.3f} s")
    return 0


def _demo(args) -> int:
    from . import demo

    demo.write_scene(args.scene)
    scene = Path(args.scene)
    argv = ["render", str(scene / "mesh.npz"), "--tf", str(scene / "tf.json"), "--camera", str(scene / "camera.json"),
            "--size", f"{args.size[0]}x{args.size[1]}", "--out", args.out,
            "--stats", str(scene / "stats.json")]
    for iso in demo.ISOSURFACES:
        argv += ["--iso", iso]
    print("python -m tetvol " + " ".join(argv))
    return main(argv)


EXIT_USAGE = 2
EXIT_INTERNAL = 70


def _one_line(text: str) -> str:
    """Messages may carry a file's own text or a native error's newlines: kept to one line."""
    return " ".join(str(text).split())


def main(argv=None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        handler = {"render": _render, "render-series": _render_series, "scene": _scene, "info": _info,
                   "demo": _demo}[args.command]
        return handler(args)
    except _UsageError as error:
        print(_one_line(error), file=sys.stderr)
        return EXIT_USAGE
    except (TetvolError, OSError) as error:
        print(f"tetvol: {_one_line(error)}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("tetvol: interrupted", file=sys.stderr)
        return 130
    except MemoryError:
        print("tetvol: out of memory", file=sys.stderr)
        return EXIT_USAGE
    except Exception as error:  # a bug: still one line, but a distinct status, so scripts can tell
        if os.environ.get("TETVOL_TRACEBACK"):
            traceback.print_exc()
        print(f"tetvol: internal error (please report): {type(error).__name__}: {_one_line(error)}", file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
