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
        f"Measured on **{info['cpu']}** ({info.get('cpu_details') or 'no details'}), {info['cores']} cores, "
        f"{info['memory_gib']} GiB (AVX2: {'yes' if info['avx2'] else 'no'}), {info['platform']}, {info['date']}.",
        f"Command: `{results['command']}`; {results['repeats']} steady frames after a first frame, median shown "
        "with the range; all cores unless stated. Versions: "
        + ", ".join(f"{k} {v}" for k, v in info["versions"].items() if v) + ".",
        "",
        "Error is measured at 256^2 against the float64 reference renderer (`tetvol.bench.reference`: its own ray-tet "
        "intersection and Gauss–Legendre quadrature, no code shared with the fast path), over premultiplied RGBA; on "
        "the large scenes the reference samples every k-th pixel in each direction (stated per scene). `ERT` is early "
        "ray termination at the given opacity; without it every ray runs to the end. `preint-n` reads psi from an "
        "n x n table and `exact` evaluates its closed form, but both take fitted polynomials (within one float ulp) "
        "for psi and the transmittance of segments of optical depth a + b <= 1/2 (`native/src/kernels/psi.h`), "
        "nearly every segment on the fine meshes here; the rows marked `table only` and `closed forms only` switch "
        "the polynomials off (`thin_polynomial=False`) and measure the table and the closed forms alone.",
        "",
        *_floors(results),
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
            sampled = "every pixel" if ref["stride"] == 1 else f"one pixel in {ref['stride']} x {ref['stride']}"
            lines.append(f"Reference: {ref['size']}^2, {sampled}, {ref['seconds']:.0f} s"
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
            if isinstance(entry.get("error_exact_pixels"), dict):
                rmse, mx, psnr = _fmt_error({"error": entry["error_exact_pixels"]})
                lines.append(f"| VTK {name}, rays through pixel centres (error only) | | | | | {rmse} | {mx} | {psnr} |")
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


def _floors(results) -> list:
    """The targets of the native-core issue, checked on the 1M-tet scene."""
    scene = next((s for s in results["scenes"] if s["name"] == "smooth_1m"), None)
    if scene is None:
        return []
    preint = scene["methods"].get("preint-512", {})
    frame = _frame(preint, 512)
    rows = ["## Targets on the 1M-tet scene", "", "| target | floor | measured | met |", "|---|---|---|---|"]
    if frame:
        rate = frame["tet_steps_per_second"] / 1e6
        steal = frame.get("steal_fraction")
        noted = f" (hypervisor steal {100 * steal:.1f} % of CPU time during these frames)" if steal else ""
        rows.append(f"| tet steps per second, both cores, 512^2 (preint-512, median frame) | 100 M | {rate:.1f} M"
                    f"{noted} | {'yes' if rate >= 100 else 'no'} |")
    vtk = scene.get("vtk", {}).get("raycast_partial", {})
    vtk_frame = _frame(vtk, 512)
    if frame and vtk_frame:
        speedup = vtk_frame["median_seconds"] / frame["median_seconds"]
        lower = isinstance(vtk.get("error"), dict) and isinstance(preint.get("error"), dict) and \
            preint["error"]["rmse"] < vtk["error"]["rmse"]
        rows.append(f"| speed-up over VTK's ray caster with partial pre-integration, lower error | 10x | "
                    f"{speedup:.1f}x ({_ms(frame['median_seconds'])} against {_ms(vtk_frame['median_seconds'])} ms)"
                    f"{', lower error' if lower else ''} | {'yes' if speedup >= 10 and lower else 'no'} |")
    pre = scene["preprocessing_tets_per_second"] / 1e6
    rows.append(f"| preprocessing | 2 M tets/s | {pre:.2f} M tets/s | {'yes' if pre >= 2 else 'no'} |")
    rows.append(f"| render data | <= 64 B/tet | {scene['bytes_per_tet']:.1f} B/tet | "
                f"{'yes' if scene['bytes_per_tet'] <= 64 else 'no'} |")
    return rows + ["", "Frame times on this virtual machine vary by up to about 15 % between measurements of the "
                   "same work (on the smooth-field scenes early termination at 0.99 never triggers, so its rows repeat "
                   "the rows without it): partly from the hypervisor running other guests on its cores (the steal "
                   "time in /proc/stat, recorded per measurement in performance.json as `steal_fraction`), partly "
                   "from causes a guest cannot see. The medians are of 9 steady frames.", ""]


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
        from matplotlib.ticker import NullFormatter
    except ImportError:
        return
    scenes = [s for s in results["scenes"] if s["methods"]]
    columns = min(3, len(scenes)) or 1
    rows = (len(scenes) + columns - 1) // columns or 1
    fig, axes = plt.subplots(rows, columns, figsize=(5.2 * columns, 4.2 * rows), squeeze=False)
    markers = {"preint-512": "o", "exact": "s", "preint-256, table only": "v", "preint-512, table only": "<",
               "preint-1024, table only": "^", "exact, closed forms only": ">", "preint-512, ERT 0.99": "D",
               "exact, ERT 0.99": "P"}
    def span_decade(lo, hi):
        """Limits at least one decade wide around [lo, hi], so log axes keep readable ticks."""
        if hi / lo >= 10:
            return lo / 1.3, hi * 1.3
        middle = (lo * hi) ** 0.5
        return middle / 10 ** 0.5, middle * 10 ** 0.5

    for index, s in enumerate(scenes):
        ax = axes[index // columns][index % columns]
        for name, entry in s["methods"].items():
            f5, err = _frame(entry, 512), entry.get("error")
            if f5 is None or not isinstance(err, dict) or err["rmse"] <= 0:
                continue
            ax.loglog(f5["median_seconds"], err["rmse"], marker=markers.get(name, "x"), color="C0",
                      linestyle="none", label=f"tetvol {name}")
        for k, (name, entry) in enumerate(s.get("vtk", {}).items()):
            f5, err = _frame(entry, 512), entry.get("error")
            if f5 is None or not isinstance(err, dict) or err["rmse"] <= 0:
                continue
            ax.loglog(f5["median_seconds"], err["rmse"], marker="X", color=f"C{k + 1}", markersize=9,
                      linestyle="none", label=f"VTK {name}")
        points = [line.get_xydata()[0] for line in ax.get_lines()]
        if points:
            ax.set_xlim(*span_decade(min(p[0] for p in points), max(p[0] for p in points)))
            ax.set_ylim(*span_decade(min(p[1] for p in points), max(p[1] for p in points)))
        ax.xaxis.set_minor_formatter(NullFormatter())  # labels on decades only: no overlapping ticks
        ax.yaxis.set_minor_formatter(NullFormatter())
        ax.set_title(f"{s['label']} ({s['tets']:,} tets)", fontsize=9)
        ax.set_xlabel("time per 512² frame (s)")
        ax.set_ylabel("RMSE at 256² vs float64 reference")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6, loc="best")
    for index in range(len(scenes), rows * columns):
        axes[index // columns][index % columns].axis("off")
    fig.suptitle(f"Speed against error on {results['machine']['cpu']}, {results['machine']['cores']} cores",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
