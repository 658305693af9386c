# SPDX-License-Identifier: GPL-3.0-or-later
"""The benchmark's Cycles peer (tetvol.bench.cycles_runner) renders tetvol's emission-absorption
model: on a constant box its alpha and premultiplied colour match the closed form within the
Monte Carlo noise of the samples taken."""
import json
import math
import subprocess
import sys

import numpy as np
from blender_helpers import read_image
from conftest import REPO

RUNNER = REPO / "native" / "python" / "tetvol" / "bench" / "cycles_runner.py"


def test_constant_box_matches_the_closed_form(tmp_path):
    n = 8
    values = np.full((n, n, n), 0.5, np.float32)
    h = 2.0 / (n - 1)
    matrix = np.array([[h, 0, 0, -1], [0, h, 0, -1], [0, 0, h, -1], [0, 0, 0, 1.0]])
    np.savez(tmp_path / "grid.npz", values=values, index_to_world=matrix)
    tau, colour = 0.8, (0.9, 0.5, 0.2)
    job = {"vdb": str(tmp_path / "grid.vdb"), "values": str(tmp_path / "grid.npz"),
           "tf": [[0.0, *colour, tau], [1.0, *colour, tau]], "low": 0.0, "high": 1.0,
           "camera": {"projection": "orthographic", "eye": [0, 0, 5], "target": [0, 0, 0], "up": [0, 1, 0],
                      "height": 1.0},
           "clip_box": [[-1, -1, -1], [1, 1, 1]], "sizes": [16], "configs": [{"biased": False, "step_rate": 1.0, "samples": [64]}],
           "repeats": 0, "out": str(tmp_path)}
    (tmp_path / "job.json").write_text(json.dumps(job))
    run = subprocess.run([sys.executable, str(RUNNER), str(tmp_path / "job.json")], capture_output=True, text=True,
                         timeout=600)
    assert run.returncode == 0, run.stderr[-2000:]
    result = json.loads((tmp_path / "cycles_result.json").read_text())
    image = read_image(result["runs"][0]["image"])
    alpha = 1 - math.exp(-tau * 2.0)    # the clip box is 2 units deep
    assert abs(image[..., 3].mean() - alpha) < 0.01
    assert np.allclose(image[..., :3].mean(axis=(0, 1)), np.array(colour) * alpha, atol=0.01)
