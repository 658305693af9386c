# SPDX-License-Identifier: GPL-3.0-or-later
"""The benchmark report: performance.md and speed_vs_error.png from the raw results."""
from __future__ import annotations

from pathlib import Path


def _ms(seconds):
    return f"{seconds * 1e3:,.0f}" if seconds is not None else "–"


def _frame(entry, size):
    for frame in entry.get("frames", []):
        if frame["size"] == size:
            return frame
    return None


def _fmt_error(entry):
    err = entry.get("error")
    if not isinstance(err, dict):
        return "–", "–", "–"
    return f"{err['rmse']:.2e}", f"{err['max_abs']:.2e}", f"{err['psnr']:.1f}"


def write(results: dict, out: Path) -> None:
    info = results["machine"]
    lines = [
        "# Performance: speed against error",
        "",
        f"Measured on **{info['cpu']}**, {info['cores']} cores, {info['memory_gib']} GiB "
        f"(AVX2: {'yes' if info['avx2'] else 'no'}), {info['platform']}, {info['date']}.",
        f"Command: `{results['command']}`; {results['repeats']} steady frames after a first frame, median shown "
        "with the range; all cores unless stated. Versions: "
        + ", ".join(f"{k} {v}" for k, v in info["versions"].items() if v) + ".",
        "",
        "Error is measured at 256^2 against the float64 reference renderer (`tetvol.bench.reference`: its own ray-tet "
        "intersection and Gauss–Legendre quadrature, no code shared with the fast path), over premultiplied RGBA; on "
        "the large scenes the reference samples every k-th pixel in each direction (stated per scene). `ERT` is early "
        "ray termination at the given opacity; without it every ray runs to the end.",
        "",
        "## Preprocessing",
        "",
        "| scene | tets | points | preprocessing (s) | M tets/s | bytes per tet |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for s in results["scenes"]:
        lines.append(f"| {s['label']} | {s['tets']:,} | {s['points']:,} | {s['preprocessing_seconds']:.3f} | "
                     f"{s['preprocessing_tets_per_second'] / 1e6:.2f} | {s['bytes_per_tet']:.1f} |")
    lines += ["", "Preprocessing is validation, face adjacency, render-time arrays, boundary BVH and per-field "
              "vertex records and Green–Gauss gradients (mesh construction plus the first render's field set-up; "
              "reading the file is not included).", ""]
    for s in results["scenes"]:
        lines += [f"## {s['label']}", ""]
        ref = s.get("reference")
        if ref:
            conv = ref.get("order8_vs_order16_max_abs")
            lines.append(f"Reference: {ref['size']}^2, every {ref['stride']}th pixel, {ref['seconds']:.0f} s"
                         + (f"; converged: Gauss–Legendre orders 8 and 16 differ by at most {conv:.1e}." if conv
                            is not None else "."))
            lines.append("")
        lines += ["| method | 512^2 (ms) | 1024^2 (ms) | first frame 512^2 (ms) | M tet steps/s (512^2) | RMSE | max abs "
                  "| PSNR (dB) |", "|---|---:|---:|---:|---:|---:|---:|---:|"]
        for name, entry in s["methods"].items():
            f5, f10 = _frame(entry, 512), _frame(entry, 1024)
            rmse, mx, psnr = _fmt_error(entry)
            lines.append(f"| tetvol {name} | {_ms(f5['median_seconds'])} ({_ms(f5['min_seconds'])}–"
                         f"{_ms(f5['max_seconds'])}) | {_ms(f10['median_seconds']) if f10 else '–'} | "
                         f"{_ms(f5['first_seconds'])} | {f5['tet_steps_per_second'] / 1e6:.0f} | {rmse} | {mx} | {psnr} |")
        for name, entry in s.get("vtk", {}).items():
            f5 = _frame(entry, 512)
            if f5 is None:
                lines.append(f"| VTK {name} | failed: {entry.get('error', '?')} | | | | | | |")
                continue
            rmse, mx, psnr = _fmt_error(entry)
            lines.append(f"| VTK {name} | {_ms(f5['median_seconds'])} ({_ms(f5['min_seconds'])}–"
                         f"{_ms(f5['max_seconds'])}) | – | {_ms(f5['first_seconds'])} | – | {rmse} | {mx} | {psnr} |")
        lines.append("")
        vtk = s.get("vtk", {})
        notes = sorted({note for entry in vtk.values() for note in entry.get("notes", [])})
        if notes:
            lines += ["VTK conventions that could not be matched:", ""] + [f"- {n}" for n in notes] + [""]
        ratios = _ratios(s)
        if ratios:
            lines += ["Speed-up of tetvol over each VTK method, against the fastest tetvol method with equal or "
                      "lower error (512^2):", ""]
            lines += [f"- VTK {v}: {r:.1f}x (tetvol {m})" for v, (r, m) in ratios.items()] + [""]
        if "reorder" in s:
            r = s["reorder"]
            lines += ["Morton reordering, on this mesh with its tets shuffled at random (512^2, preint): "
                      f"{_ms(r['reordered']['median_seconds'])} ms reordered against "
                      f"{_ms(r['input order']['median_seconds'])} ms in input order.", ""]
    lines += ["![time per frame against error](speed_vs_error.png)", ""]
    (out / "performance.md").write_text("\n".join(lines))
    _plot(results, out / "speed_vs_error.png")


def _ratios(scene):
    out = {}
    for vname, ventry in scene.get("vtk", {}).items():
        f5 = _frame(ventry, 512)
        verr = ventry.get("error")
        if f5 is None or not isinstance(verr, dict):
            continue
        best = None
        for name, entry in scene["methods"].items():
            err = entry.get("error")
            mine = _frame(entry, 512)
            if isinstance(err, dict) and mine and err["rmse"] <= verr["rmse"]:
                if best is None or mine["median_seconds"] < best[1]:
                    best = (name, mine["median_seconds"])
        if best:
            out[vname] = (f5["median_seconds"] / best[1], best[0])
    return out


def _plot(results, path: Path) -> None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return
    fig, ax = plt.subplots(figsize=(8, 5.5))
    markers = {"preint-256": "v", "preint-512": "o", "preint-1024": "^", "exact": "s", "preint-512, ERT 0.99": "D",
               "exact, ERT 0.99": "P"}
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, s in enumerate(results["scenes"]):
        color = colors[i % len(colors)]
        for name, entry in list(s["methods"].items()) + [("VTK " + k, v) for k, v in s.get("vtk", {}).items()]:
            f5, err = _frame(entry, 512), entry.get("error")
            if f5 is None or not isinstance(err, dict) or err["rmse"] <= 0:
                continue
            marker = markers.get(name, "x")
            ax.loglog(f5["median_seconds"], err["rmse"], marker=marker, color=color, linestyle="none",
                      markersize=8 if name.startswith("VTK") else 6,
                      label=f"{s['label']}: {name}")
    ax.set_xlabel("time per 512² frame (s)")
    ax.set_ylabel("RMSE at 256² against the float64 reference")
    ax.set_title(f"tetvol and VTK on {results['machine']['cpu']}, {results['machine']['cores']} cores")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=6, ncol=2, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
