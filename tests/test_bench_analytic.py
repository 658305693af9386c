# SPDX-License-Identifier: GPL-3.0-or-later
"""The analytic ground truth of the benchmark against closed forms: a linear field seen along its
gradient (optical depth and emission integrate in closed form), and its agreement with tetvol on
a field that a tet mesh represents exactly."""
import json
import math

import numpy as np

import tetvol
from tetvol import reference
from tetvol.bench import analytic

CAMERA = {"projection": "orthographic", "eye": [0.0, 0.0, 3.0], "target": [0.0, 0.0, 0.0], "up": [0, 1, 0],
          "height": 1.0}


def test_linear_field_closed_form():
    # f = z on [-1, 1]^3 seen down -z; TF: extinction 2 (f + 1) / 2 = f + 1, colour constant 0.5.
    tf = [[-1.0, 0.5, 0.5, 0.5, 0.0], [1.0, 0.5, 0.5, 0.5, 2.0]]
    image = analytic.render_analytic(lambda x, y, z: z, (-1, -1, -1), (1, 1, 1), CAMERA, 16, tf, steps=2048)
    depth = 2.0   # integral of (z + 1) over z in [-1, 1]
    assert np.allclose(image[..., 3], 1 - math.exp(-depth), atol=1e-6)
    assert np.allclose(image[..., 0], 0.5 * (1 - math.exp(-depth)), atol=1e-6)


def test_agrees_with_tetvol_where_the_mesh_is_exact():
    """A linear field is reproduced exactly by the tets, so the analytic truth and tetvol agree to
    tetvol's integration error."""
    camera = {"projection": "perspective", "eye": [2.0, -2.5, 1.5], "target": [0, 0, 0], "up": [0, 0, 1],
              "fov_y": 40}
    field = lambda x, y, z: 0.3 * x - 0.2 * y + 0.5 * z
    tf = [[-1.0, 0.1, 0.3, 0.9, 0.2], [1.0, 1.0, 0.6, 0.1, 2.0]]
    n = 9
    axis = np.linspace(-1, 1, n)
    x, y, z = np.meshgrid(axis, axis, axis, indexing="ij")
    h = 2 / (n - 1)
    mesh = tetvol.from_grid(field(x, y, z), np.array([[h, 0, 0, -1], [0, h, 0, -1], [0, 0, h, -1], [0, 0, 0, 1]]))
    fast = tetvol.render(mesh, tetvol.Camera.from_json(camera), 32, 32, tf=tetvol.TransferFunction(tf),
                         mode="exact", early_termination=None).rgba
    truth = analytic.render_analytic(field, (-1, -1, -1), (1, 1, 1), camera, 32, tf, stride=2, steps=4096)
    rows = reference.sample_pixels(32, 2)
    assert np.abs(fast[np.ix_(rows, rows)] - truth).max() < 1e-5


def test_benchmark_torus_is_closed_and_rays_reenter():
    from tetvol.bench.torus import torus_mesh
    mesh = torus_mesh(n_around=24, n_tube=12, n_radial=3, major=1.0, minor=0.4)
    report = mesh.report.as_dict()
    assert report["components"] == 1
    assert report["boundary_faces"] == 2 * 24 * 12       # two triangles per outer quad
    camera = tetvol.Camera.perspective(eye=[0.5, -3.9, 1.5], target=[0, 0, -0.05], up=[0, 0, 1], fov_y_deg=42)
    result = tetvol.render(mesh, camera, 48, 48, tf=tetvol.TransferFunction([(-2, 1, 1, 1, 0.5), (2, 1, 1, 1, 0.5)]))
    assert result.stats["reentries"] > 0


def test_bench_sections_update_their_part_of_the_report_in_place(tmp_path):
    """The viewport, discretisation and conversion sections, run alone, replace only their own part
    of performance.md and their entry of performance.json."""
    from tetvol.bench import conversion, discretisation, viewport
    (tmp_path / "performance.md").write_text("# head\n\nbody\n")
    (tmp_path / "performance.json").write_text('{"scenes": [1]}')
    rows = {"size": [640, 360], "tets": 10, "first_pass": [80, 45], "passes": 4, "edit_first_image_seconds": 0.02,
            "edit_full_image_seconds": 0.5, "edit_runs": 9, "orbit_views_submitted": 100, "orbit_coarse_images": 40,
            "orbit_coarse_per_second": 13.0, "orbit_coarse_latency_seconds": 0.03}
    viewport.update_in_place(tmp_path, rows)
    viewport.update_in_place(tmp_path, {**rows, "edit_first_image_seconds": 0.2})
    text = (tmp_path / "performance.md").read_text()
    assert text.startswith("# head\n\nbody\n") and text.count(viewport.BEGIN) == 1
    assert "| 200 ms | no |" in text and "| 20 ms |" not in text
    disc = [{"label": "g", "shape": [2, 2, 2], "stride": 1, "trilinear_seconds": 1.0,
             "splits": {"6": {"tets": 6, "tet_reference_vs_trilinear": 1e-3, "tetvol_vs_trilinear": 1e-3,
                              "tetvol_vs_tet_reference": 1e-7}}}]
    discretisation.update_in_place(tmp_path, disc)
    text = (tmp_path / "performance.md").read_text()
    assert text.count(discretisation.BEGIN) == 1 and text.count(viewport.BEGIN) == 1 and "1.00e-03" in text
    grid = {"label": "smooth field, 97^3 nodes", "shape": [97, 97, 97], "tets": 10, "points": 4,
            "convert_seconds": 0.3, "convert_runs": [0.3], "field_seconds": 0.01, "frame_seconds": 0.2,
            "frame_runs": [0.2], "first_frame_seconds": 0.25, "ratio": 1.55, "bytes_per_tet": 23.7,
            "memory_mib": 1.0, "tets_per_second": 33.0, "tet_steps": 5}
    conversion.update_in_place(tmp_path, [grid])
    conversion.update_in_place(tmp_path, [{**grid, "ratio": 2.5}])
    text = (tmp_path / "performance.md").read_text()
    assert text.count(conversion.BEGIN) == 1 and text.count(viewport.BEGIN) == 1
    assert "| <= 2x | 2.50x" in text and "2.50x (0.300 + 0.010 s against 0.200 s) | no |" in text
    data = json.loads((tmp_path / "performance.json").read_text())
    assert data["scenes"] == [1] and data["viewport"]["edit_first_image_seconds"] == 0.2 and data["discretisation"]
    assert data["conversion"][0]["ratio"] == 2.5


def test_voxels_section_states_the_floors_from_its_rows(tmp_path):
    """The voxel-data section, run alone, replaces only its part of the report, and says whether
    each floor is met from its own rows: the fastest tetvol row within Cycles' error against a third
    (best error) or a quarter (ray marching, step 1, 4 spp) of Cycles' time."""
    from tetvol.bench import voxels
    (tmp_path / "performance.md").write_text("# head\n")
    (tmp_path / "performance.json").write_text("{}")

    def tet(fraction, seconds, rmse):
        return {"fraction": fraction, "configuration": voxels._what(fraction), "tolerance": fraction, "tets": 10,
                "points": 4, "trilinear_cells": 0, "grid_error": 0.0, "bytes_per_tet": 25.0,
                "convert_seconds": seconds / 2, "convert_runs": [seconds / 2], "first_seconds": seconds / 2,
                "frame_seconds": seconds / 3, "frame_min_seconds": seconds / 3, "frame_max_seconds": seconds / 3,
                "tet_steps": 100, "steal_fraction": None, "error": {"rmse": rmse}, "time_seconds": seconds}

    def cycles(method, biased, step, samples, seconds, rmse):
        return {"method": method, "biased": biased, "step_rate": step, "samples": samples,
                "median_seconds": seconds, "first_seconds": seconds, "error": {"rmse": rmse}}

    row = {"name": "smoke", "label": "smoke.vdb", "shape": [3, 3, 3], "stride": 4, "range": 1.0, "truth_seconds": 1.0,
           "camera": {}, "tf": [], "tetvol": [tet(None, 0.5, 1.5e-3), tet(0.0, 0.9, 1e-7)],
           "cycles": {"runs": [cycles("ray marching, step rate 1", True, 1.0, 4, 2.0, 2.4e-4),
                               cycles("ray marching, step rate 0.25", True, 0.25, 4, 6.0, 7e-5)]}}
    result = {"machine": "test", "quick": False, "size": 256, "frame": 512, "conversions": 3, "frames": 5,
              "cycles_repeats": 5, "sets": [row]}
    voxels.update_in_place(tmp_path, result)
    text = (tmp_path / "performance.md").read_text()
    assert text.startswith("# head\n") and text.count(voxels.BEGIN) == 1
    verdicts = [met for _, met in voxels._comparisons(row)]
    assert verdicts == [True, False]   # 0.9 s <= 6 / 3; 0.9 s > 2 / 4
    assert "NOT met" in text and ": met" in text
    targets = voxels.target_rows(result)    # the headline targets table's rows, against the trilinear truth
    assert len(targets) == 2 and targets[0].endswith("| yes |") and targets[1].endswith("| no |")
    assert json.loads((tmp_path / "performance.json").read_text())["voxels"]["sets"][0]["name"] == "smoke"


def test_f12_section_reports_each_quality(tmp_path):
    """The Blender F12 section writes one row per Quality > Voxels choice, its ratio the first F12
    against the median of the next ones, into its own part of the report."""
    from tetvol.bench import f12
    rows = {"blender": "5.0.1", "size": 512, "machine": "test",
            "qualities": {"FINAL": {"first_seconds": 0.8, "again_seconds": [0.4, 0.5, 0.45], "sequence_seconds": [0.7, 0.8]},
                          "DRAFT": {"first_seconds": 0.6, "again_seconds": [0.3, 0.3, 0.3], "sequence_seconds": [0.5]}}}
    f12.update_in_place(tmp_path, rows)
    text = (tmp_path / "performance.md").read_text()
    assert text.count(f12.BEGIN) == 1 and "| 0.80 | 0.45 | 1.78 | 0.75 |" in text and "| 0.60 | 0.30 | 2.00 | 0.50 |" in text
