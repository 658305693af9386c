# SPDX-License-Identifier: GPL-3.0-or-later
"""The benchmark report: performance.md and speed_vs_error.png from the raw results."""
from __future__ import annotations

import json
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
        "Error is measured at 256^2 against the float64 reference renderer (`tetvol.reference`: its own ray-tet "
        "intersection and Gauss–Legendre quadrature, no code shared with the fast path), over premultiplied RGBA; on "
        "the large scenes the reference samples every k-th pixel in each direction (stated per scene). `ERT` is early "
        "ray termination at the given opacity; without it every ray runs to the end. `preint-n` reads psi from an "
        "n x n table and `exact` evaluates its closed form, but both take fitted polynomials (within one float ulp) "
        "for psi and the transmittance of segments of optical depth a + b <= 1/2 (`native/src/kernels/psi.h`), "
        "nearly every segment on the fine meshes here; the rows marked `table only` and `closed forms only` switch "
        "the polynomials off (`thin_polynomial=False`) and measure the table and the closed forms alone.",
        "",
        *_floors(results),
        *_comparison_floors(results),
        *_scene_floors(results),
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
        lines += [f"## {s['label']}", ""] + _remeasured(s) + [f"Memory: tetvol's render data for this scene take "
                  f"{s['tets'] * s['bytes_per_tet'] / 2**20:.0f} MiB ({s['bytes_per_tet']:.1f} B/tet)"
                  + (f"; the Cycles process peaked at {s['cycles']['peak_hwm_mib']:.0f} MiB"
                     if s.get("cycles", {}).get("peak_hwm_mib") else "")
                  + (f"; the benchmark process (tetvol, the references and VTK) had peaked at "
                     f"{s['process_peak_rss_mib']:.0f} MiB by the end of this scene" if s.get("process_peak_rss_mib")
                     else "") + ".", ""]
        ref = s.get("reference")
        if ref:
            conv = ref.get("order8_vs_order16_max_abs")
            sampled = "every pixel" if ref["stride"] == 1 else f"one pixel in {ref['stride']} x {ref['stride']}"
            lines.append(f"Reference: {ref['size']}^2, {sampled}, {ref['seconds']:.0f} s"
                         + (f"; converged: Gauss–Legendre orders 8 and 16 differ by at most {conv:.1e}." if conv
                            is not None else "."))
            lines.append("")
        an = s.get("analytic")
        if an:
            conv = an.get("steps_2048_vs_4096_max_abs")
            lines += [f"Analytic truth: the integral over the analytic field itself ({an['steps']} midpoint steps per "
                      f"ray, {an['seconds']:.0f} s" + (f"; 2048 and 4096 steps differ by at most {conv:.1e}" if conv
                                                        is not None else "") + "). Its RMSE column shows each "
                      "method's discretisation plus integration error; the float64 reference column shows the "
                      "integration error on the mesh's own piecewise-linear field.", ""]
        analytic_column = " RMSE vs analytic |" if an else ""
        lines += ["| method | 512^2 (ms) | 1024^2 (ms) | first frame 512^2 (ms) | M tet steps/s (512^2) | RMSE | max abs "
                  "| PSNR (dB) |" + analytic_column,
                  "|---|---:|---:|---:|---:|---:|---:|---:|" + ("---:|" if an else "")]

        def analytic_cell(entry):
            if not an:
                return ""
            err = entry.get("error_analytic")
            return f" {err['rmse']:.2e} |" if isinstance(err, dict) else " – |"

        for name, entry in s["methods"].items():
            f5, f10 = _frame(entry, 512), _frame(entry, 1024)
            rmse, mx, psnr = _fmt_error(entry)
            lines.append(f"| tetvol {name} | {_ms(f5['median_seconds'])} ({_ms(f5['min_seconds'])}–"
                         f"{_ms(f5['max_seconds'])}) | {_ms(f10['median_seconds']) if f10 else '–'} | "
                         f"{_ms(f5['first_seconds'])} | {f5['tet_steps_per_second'] / 1e6:.0f} | {rmse} | {mx} | {psnr} |"
                         + analytic_cell(entry))
        for name, entry in s.get("vtk", {}).items():
            f5, f10 = _frame(entry, 512), _frame(entry, 1024)
            if f5 is None:
                lines.append(f"| VTK {name} | failed: {entry.get('error', '?')} | | | | | | |" + (" |" if an else ""))
                continue
            rmse, mx, psnr = _fmt_error(entry)
            lines.append(f"| VTK {name} | {_ms(f5['median_seconds'])} ({_ms(f5['min_seconds'])}–"
                         f"{_ms(f5['max_seconds'])}) | {_ms(f10['median_seconds']) if f10 else '–'} | "
                         f"{_ms(f5['first_seconds'])} | – | {rmse} | {mx} | {psnr} |" + analytic_cell(entry))
            if isinstance(entry.get("error_exact_pixels"), dict):
                rmse, mx, psnr = _fmt_error({"error": entry["error_exact_pixels"]})
                lines.append(f"| VTK {name}, rays through pixel centres (error only) | | | | | {rmse} | {mx} | {psnr} |"
                             + (" |" if an else ""))
        for entry in _cycles_rows(s):
            f5 = entry.get("frame")
            rmse, mx, psnr = _fmt_error(entry)
            timing = (f"{_ms(f5['median_seconds'])} ({_ms(min(f5['seconds']))}–{_ms(max(f5['seconds']))}) | – | "
                      f"{_ms(f5['first_seconds'])}" if f5 else "– | – | –")
            lines.append(f"| Cycles {entry['method']}, {entry['samples']} spp | {timing} | – | {rmse} | {mx} | {psnr} |"
                         + analytic_cell(entry))
        lines.append("")
        cycles = s.get("cycles", {})
        if cycles.get("runs"):
            lines += [f"Cycles: Blender {cycles.get('blender')} on the CPU. Conventions:", ""]
            lines += [f"- {n}" for n in cycles.get("notes", [])] + [""]
        vtk = s.get("vtk", {})
        notes = sorted({note for entry in vtk.values() for note in entry.get("notes", [])})
        if notes:
            lines += ["VTK conventions that could not be matched:", ""] + [f"- {n}" for n in notes] + [""]
        ratios = _ratios(s)
        if ratios:
            lines += ["Speed-up of tetvol over each peer, against the fastest tetvol method with equal or "
                      "lower error (512^2, error against the float64 reference):", ""]
            lines += [f"- {v}: {r:.1f}x (tetvol {m})" for v, (r, m) in ratios.items()] + [""]
        if "reorder" in s:
            r = s["reorder"]
            lines += ["Morton reordering, on this mesh with its tets shuffled at random (512^2, preint): "
                      f"{_ms(r['reordered']['median_seconds'])} ms reordered against "
                      f"{_ms(r['input order']['median_seconds'])} ms in input order.", ""]
    lines += ["![time per frame against error](speed_vs_error.png)", "",
              "`montage.png`: the 256^2 images, one row per scene; left to right tetvol preint-512, tetvol exact, "
              "VTK's ray caster with partial pre-integration and Cycles at its largest sample count (null scattering), "
              "where run "
              "(`montage.txt` lists each row).", "", "![the images side by side](montage.png)", ""]
    (out / "performance.md").write_text("\n".join(lines))
    _plot(results, out / "speed_vs_error.png")
    if (results.get("voxels") or {}).get("sets"):
        from tetvol.bench import voxels
        voxels.plot(results["voxels"], out / voxels.PLOT)


def _remeasured(scene) -> list:
    """For a scene measured again alone (python -m tetvol.bench --scenes): when, and whose Cycles rows."""
    again = scene.get("measured")
    if not again:
        return []
    cycles = (f" Cycles' rows are those of the run of {scene['cycles_measured']} (the same scene, camera and "
              "transfer function)." if scene.get("cycles") and scene.get("cycles_measured") else "")
    return [f"Measured again alone on {again['date']} (`{again['command']}`, {again['repeats']} steady frames), "
            f"tetvol, its reference and VTK in one run.{cycles}", ""]


def _scene_floors(results) -> list:
    """The targets of the scenes issue: conversion against a frame, and the render data of a grid."""
    from tetvol.bench import (adaptive, conversion, discretisation, f12, fire, instances, lit, scene_cost, series,
                              viewport, voxels)
    return (conversion.section(results.get("conversion", [])) + scene_cost.report(results.get("several_volumes"))
            + instances.report(results.get("instances"))
            + viewport.report(results.get("viewport")) + discretisation.report(results.get("discretisation", []))
            + adaptive.report(results.get("adaptive", []))
            + fire.report(results.get("fire")) + lit.report(results.get("lit")) + voxels.report(results.get("voxels"))
            + f12.report(results.get("f12")) + series.report(results.get("series")))


def _floors(results) -> list:
    """The targets of the native-core issue, checked on the 1M-tet scene."""
    scene = next((s for s in results["scenes"] if s["name"] == "smooth_1m"), None)
    if scene is None:
        return []
    preint = scene["methods"].get("preint-512", {})
    frame = _frame(preint, 512)
    rows = ["## Targets on the 1M-tet scene", ""] + _remeasured({k: v for k, v in scene.items() if k != "cycles"}) + [
        "| target | floor | measured | met |", "|---|---|---|---|"]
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
        rows.append(f"| the same, in the run that measures the tet steps per second (every medium on the fast path) | "
                    f"25x | {speedup:.1f}x | {'yes' if speedup >= 25 and lower else 'no'} |")
    pre = scene["preprocessing_tets_per_second"] / 1e6
    rows.append(f"| preprocessing | 2 M tets/s | {pre:.2f} M tets/s | {'yes' if pre >= 2 else 'no'} |")
    rows.append(f"| render data | <= 64 B/tet | {scene['bytes_per_tet']:.1f} B/tet | "
                f"{'yes' if scene['bytes_per_tet'] <= 64 else 'no'} |")
    return rows + ["", "Frame times on this virtual machine vary by up to about 15 % between measurements of the "
                   "same work (on the smooth-field scenes early termination at 0.99 never triggers, so its rows repeat "
                   "the rows without it): partly from the hypervisor running other guests on its cores (the steal "
                   "time in /proc/stat, recorded per measurement in performance.json as `steal_fraction`), partly "
                   f"from causes a guest cannot see. The medians are of {results['repeats']} steady frames.", ""]


def _comparison_floors(results) -> list:
    """The targets of the comparison issue: VTK at 1024^2 on the 1M scene, exact against preint, and
    Cycles' best error reached by tetvol in a tenth of Cycles' time."""
    rows = ["## Targets of the comparison with VTK and Cycles", "", "| target | floor | measured | met |",
            "|---|---|---|---|"]
    scene = next((s for s in results["scenes"] if s["name"] == "smooth_1m"), None)
    if scene:
        preint, exact = scene["methods"].get("preint-512", {}), scene["methods"].get("exact", {})
        p10, e10 = _frame(preint, 1024), _frame(exact, 1024)
        vtk = scene.get("vtk", {}).get("raycast_partial", {})
        v10 = _frame(vtk, 1024)
        if p10 and v10:
            speedup = v10["median_seconds"] / p10["median_seconds"]
            lower = isinstance(vtk.get("error"), dict) and preint["error"]["rmse"] < vtk["error"]["rmse"]
            rows.append(f"| 1M tets, 1024^2: tetvol preint against VTK's ray caster (partial pre-integration), "
                        f"lower RMSE | 10x | {speedup:.1f}x ({_ms(p10['median_seconds'])} against "
                        f"{_ms(v10['median_seconds'])} ms){', lower RMSE' if lower else ''} | "
                        f"{'yes' if speedup >= 10 and lower else 'no'} |")
        if p10 and e10:
            ratio = e10["median_seconds"] / p10["median_seconds"]
            rows.append(f"| 1M tets, 1024^2: exact within 2x of preint | 2x | {ratio:.2f}x | "
                        f"{'yes' if ratio <= 2 else 'no'} |")
    from tetvol.bench import voxels
    # Voxel data is compared against its trilinear truth (the voxels section), not a tet mesh's reference.
    by_truth = voxels.target_rows(results.get("voxels"))
    rows += by_truth
    for s in results["scenes"]:
        if by_truth and s["name"] == "smoke":
            continue
        cycles = _cycles_rows(s)
        key = "error_analytic" if s.get("analytic") else "error"
        scored = [r for r in cycles if isinstance(r.get(key), dict)]
        if not scored:
            continue
        best = min(scored, key=lambda r: r[key]["rmse"])
        timed = [r for r in cycles if r.get("frame")]
        if not timed:
            continue
        # Cycles' time for its best error: its own time at that sample count where measured, else the
        # slowest timed count of the same method (a lower bound, as time grows with samples).
        same = [r for r in timed if r["method"] == best["method"]]
        if not same and not best.get("frame"):
            rows.append(f"| {s['label']}: tetvol reaches Cycles' best error in under a tenth of its time | 10x | "
                        f"Cycles {best['method']} was not timed at 512^2 | – |")
            continue
        frame = best.get("frame") or max((r["frame"] for r in same), key=lambda f: f["median_seconds"])
        lower_bound = best.get("frame") is None
        mine = _fastest_within(s, best[key]["rmse"], key)
        if not mine:
            rows.append(f"| {s['label']}: tetvol reaches Cycles' best error in under a tenth of its time | 10x | "
                        f"no tetvol method reaches RMSE {best[key]['rmse']:.1e} | no |")
            continue
        name, f5 = mine
        ratio = frame["median_seconds"] / f5["median_seconds"]
        against = "the analytic truth" if key == "error_analytic" else \
            "the float64 reference of tetvol's own mesh, not the grid's trilinear truth (see Discretisation)"
        rows.append(f"| {s['label']}: tetvol reaches Cycles' best error ({best['method']}, {best['samples']} spp, RMSE "
                    f"{best[key]['rmse']:.1e} against {against}) in under a tenth of its time (512^2) | 10x | "
                    f"{'at least ' if lower_bound else ''}{ratio:.0f}x (tetvol {name}: {_ms(f5['median_seconds'])} ms, "
                    f"RMSE {s['methods'][name][key]['rmse']:.1e}; Cycles {_ms(frame['median_seconds'])} ms"
                    f"{' at ' + str(max(r['samples'] for r in same)) + ' spp' if lower_bound else ''}) | "
                    f"{'yes' if ratio >= 10 else 'no'} |")
    return rows + [""] if len(rows) > 4 else []


def write_montage(results, images: dict, path: Path) -> None:
    """One row per scene of the 256^2 images side by side: tetvol, VTK's ray caster, Cycles at its
    largest sample count (over a dark background, sRGB)."""
    import numpy as np
    rows = []
    for s in results["scenes"]:
        shown = images.get(s["name"], {})
        picks = [k for k in ("tetvol preint-512", "tetvol exact", "VTK raycast_partial") if k in shown]
        cycles = sorted((k for k in shown if k.startswith("Cycles")), key=lambda k: int(k.rsplit(" ", 2)[-2]))
        picks += cycles[-1:]
        if picks:
            rows.append((s["label"], [(k, shown[k]) for k in picks]))
    if not rows:
        return
    size = rows[0][1][0][1].shape[0]
    columns = max(len(r[1]) for r in rows)
    canvas = np.full((len(rows) * size, columns * size, 3), 0.02, np.float32)
    for r, (_, tiles) in enumerate(rows):
        for c, (_, rgba) in enumerate(tiles):
            rgba = np.asarray(rgba, dtype=np.float32)[:size, :size]
            canvas[r * size:(r + 1) * size, c * size:(c + 1) * size] = rgba[..., :3] + (1 - rgba[..., 3:4]) * 0.02
    from tetvol.image import write_image
    opaque = np.concatenate([canvas, np.ones(canvas.shape[:2] + (1,), np.float32)], axis=-1)
    write_image(path, opaque)
    legend = "; ".join(f"{label}: " + ", ".join(k for k, _ in tiles) for label, tiles in rows)
    (path.with_suffix(".txt")).write_text("Rows, left to right: " + legend + "\n")


def _cycles_rows(scene) -> list:
    """One row per sample count: the 256^2 error run joined with the 512^2 timing run."""
    runs = scene.get("cycles", {}).get("runs", [])
    rows = {}
    for run in runs:
        key = (run.get("biased", False), run.get("step_rate", 1.0), run["samples"])
        row = rows.setdefault(key, {"samples": run["samples"], "method": run.get("method", "null scattering")})
        if "error" in run:
            row["error"], row["error_analytic"] = run["error"], run.get("error_analytic")
        elif run.get("median_seconds") is not None and run["size"] == 512:
            row["frame"] = run
    return [rows[k] for k in sorted(rows)]


def _ratios(scene):
    out = {}
    peers = [(f"VTK {k}", v, _frame(v, 512)) for k, v in scene.get("vtk", {}).items()]
    peers += [(f"Cycles {r['method']}, {r['samples']} spp", r, r.get("frame")) for r in _cycles_rows(scene)]
    for vname, ventry, f5 in peers:
        verr = ventry.get("error")
        if f5 is None or not isinstance(verr, dict):
            continue
        best = _fastest_within(scene, verr["rmse"], "error")
        if best:
            name, frame = best
            out[vname] = (f5["median_seconds"] / frame["median_seconds"], name)
    return out


def _fastest_within(scene, rmse: float, key: str):
    """(name, 512^2 frame) of the fastest tetvol method whose ``key`` error is at most ``rmse``, or None."""
    within = [(name, _frame(entry, 512)) for name, entry in scene["methods"].items()
              if isinstance(entry.get(key), dict) and entry[key]["rmse"] <= rmse and _frame(entry, 512)]
    return min(within, key=lambda m: m[1]["median_seconds"]) if within else None


def _plot(results, path: Path) -> None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from matplotlib.ticker import NullFormatter
    except ImportError:
        return
    scenes = [s for s in results["scenes"] if s["methods"]]
    curves = [row for row in results.get("adaptive") or [] if row.get("tolerances")]
    panels = len(scenes) + len(curves)
    columns = min(3, panels) or 1
    rows = (panels + columns - 1) // columns or 1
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
        methods = sorted({r["method"] for r in _cycles_rows(s)})
        for k, method in enumerate(methods):
            cyc = [(r["frame"]["median_seconds"], r["error"]["rmse"], r["samples"]) for r in _cycles_rows(s)
                   if r["method"] == method and r.get("frame") and isinstance(r.get("error"), dict)]
            if cyc:
                ax.loglog([c[0] for c in cyc], [c[1] for c in cyc], marker="**P"[k % 3], color=f"C{7 + k}",
                          markersize=9, linestyle="-",
                          label=f"Cycles {method} ({', '.join(str(c[2]) for c in cyc)} spp)")
        points = [p for line in ax.get_lines() for p in line.get_xydata()]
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
    for offset, row in enumerate(curves):
        # The tolerance curve (tetvol.bench.adaptive): each tolerance's mesh, the tet steps of its 512^2
        # frame (its cost, which unlike the time does not vary with the machine) against its error; the
        # full split is the point at tolerance 0.
        index = len(scenes) + offset
        ax = axes[index // columns][index % columns]
        # (The linear meshes: the full split and the adaptive ones; the trilinear full split is the
        # discretisation's point, and the previous scheme's fit=False variant is left out.)
        entries = [e for e in row["tolerances"] if e.get("fit", True) and not e.get("trilinear") and e.get("tet_steps")]
        for key, label, colour in (("vs_analytic", "against the analytic field", "C3"),
                                   ("vs_trilinear", "against the trilinear interpolant", "C2"),
                                   ("vs_full_split", "against the full split", "C0")):
            points = [(e["tet_steps"] / 1e6, e[key], e["fraction"]) for e in entries if e.get(key, 0) > 0]
            if not points:
                continue
            ax.loglog([p[0] for p in points], [p[1] for p in points], marker="o", color=colour, label=label)
            for x, y, fraction in points:
                ax.annotate(f"{fraction:g}", (x, y), fontsize=6, textcoords="offset points", xytext=(3, 3))
        if entries:
            ax.axvline(entries[0]["tet_steps"] / 1e6, color="0.6", linestyle=":", linewidth=1)
        ax.set_title(f"{row['label']}: tolerance curve (full split {row['tolerances'][0]['tets']:,} tets)", fontsize=9)
        ax.set_xlabel("tet steps per 512² frame (millions)")
        ax.set_ylabel("RMSE at 256²")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6, loc="best", title="labels: tolerance / range", title_fontsize=6)
    for index in range(panels, rows * columns):
        axes[index // columns][index % columns].axis("off")
    fig.suptitle(f"Speed against error on {results['machine']['cpu']}, {results['machine']['cores']} cores",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def run_grid_section(argv, prog: str, doc: str, run, update_in_place) -> int:
    """A benchmark section over the grid scenes, run alone: ``run(args, smooth_grid, smoke_grid, log)``
    measures (--data: the shared data folder; --blender-python: the bpy environment, to read the VDB),
    the first row is stamped with the machine, and ``update_in_place(out, rows)`` writes its part."""
    import argparse

    from tetvol.bench import machine
    from tetvol.bench.common import default_paths, smoke_grid, smooth_grid
    parser = argparse.ArgumentParser(prog=prog, description=doc.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("docs"))
    parser.add_argument("--data", type=Path, default=Path("..") / "shared" / "data")
    parser.add_argument("--blender-python", type=Path, default=None)
    args = parser.parse_args(argv)
    default_paths(args)
    rows = run(args, smooth_grid, smoke_grid, lambda text: print(text, flush=True))
    info = machine.describe()
    if rows:
        rows[0]["machine"] = f"{info['cpu']}, {info['cores']} cores; {info['date']}"
    update_in_place(args.out, rows)
    return 0


def _sections(text: str) -> dict:
    """performance.md's "## " sections by heading: each from its heading to the next heading or section
    marker (``<!-- ``), whichever comes first."""
    found, lines = {}, text.split("\n")
    for i, line in enumerate(lines):
        if line.startswith("## "):
            j = i + 1
            while j < len(lines) and not lines[j].startswith(("## ", "<!-- ")):
                j += 1
            found[line] = (i, j)
    return found


def write_scenes(results: dict, out: Path, labels: list) -> None:
    """Rewrite in performance.md only what the scenes measured again change: the targets tables, the
    preprocessing table and those scenes' own sections (the sections other benchmarks update in place
    stay as they are), and the speed-against-error plot."""
    import tempfile
    with tempfile.TemporaryDirectory() as tmp:
        write(results, Path(tmp))
        fresh = (Path(tmp) / "performance.md").read_text()
    md = out / "performance.md"
    text = md.read_text()
    wanted = ["## Targets on the 1M-tet scene", "## Targets of the comparison with VTK and Cycles", "## Preprocessing",
              *[f"## {label}" for label in labels]]
    fresh_lines = fresh.split("\n")
    new = _sections(fresh)
    for heading in wanted:
        old = _sections(text)
        if heading not in new or heading not in old:
            continue
        lines = text.split("\n")
        (i, j), (a, b) = old[heading], new[heading]
        text = "\n".join(lines[:i] + fresh_lines[a:b] + lines[j:])
    md.write_text(text)
    _plot(results, out / "speed_vs_error.png")


def update_section(out: Path, begin: str, end: str, lines: list, key: str, rows) -> None:
    """Replace the part of performance.md between the markers ``begin`` and ``end`` (appended where
    there is none yet) with ``lines``, and performance.json's entry ``key`` with ``rows``: a section
    measured alone, without rerunning the whole benchmark."""
    md = out / "performance.md"
    text = md.read_text() if md.is_file() else ""
    section = "\n".join(lines)
    if begin in text and end in text:
        head, rest = text.split(begin, 1)
        text = head + section.rstrip("\n") + rest.split(end, 1)[1]
    else:
        text = text.rstrip("\n") + "\n\n" + section
    md.write_text(text)
    js = out / "performance.json"
    data = json.loads(js.read_text()) if js.is_file() else {}
    data[key] = rows
    js.write_text(json.dumps(data, indent=2))
