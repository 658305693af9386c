# SPDX-License-Identifier: GPL-3.0-or-later
"""The demo scene: made from scratch, so it needs no data set.

A smooth analytic field (three Gaussian blobs on a wavy background) on a
48^3 grid, split into about 600k tetrahedra, with a warm transfer function,
two isosurfaces and a perspective camera. `python -m tetvol demo` writes the
scene files and renders them through the same CLI a user would call.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .grid import from_grid
from .io import save
from .transfer import TransferFunction

GRID = 48
ISOSURFACES = ("0.78:0.95,0.85,0.55,1.0", "0.45:0.35,0.6,0.95,0.35")

TRANSFER_FUNCTION = {
    "points": [
        [0.00, 0.05, 0.10, 0.30, 0.0],
        [0.15, 0.10, 0.25, 0.60, 0.4],
        [0.35, 0.60, 0.30, 0.70, 1.5],
        [0.60, 1.00, 0.55, 0.20, 4.0],
        [0.90, 1.00, 0.95, 0.70, 10.0],
    ]
}

CAMERA = {"projection": "perspective", "eye": [2.6, -3.2, 1.9], "target": [0.0, 0.0, 0.0], "up": [0, 0, 1],
          "fov_y": 36.0}


def field(x, y, z):
    """Three blobs plus a gentle wave, roughly in [0, 1]."""
    blobs = (np.exp(-((x - 0.35) ** 2 + (y + 0.2) ** 2 + (z - 0.1) ** 2) / 0.08)
             + 0.8 * np.exp(-((x + 0.4) ** 2 + (y - 0.3) ** 2 + (z + 0.25) ** 2) / 0.05)
             + 0.6 * np.exp(-((x + 0.1) ** 2 + (y + 0.45) ** 2 + (z + 0.45) ** 2) / 0.03))
    wave = 0.12 * (1 + np.sin(5 * x) * np.sin(4 * y) * np.cos(3 * z))
    return blobs + wave


def make_mesh(n: int = GRID):
    axis = np.linspace(-1.0, 1.0, n)
    x, y, z = np.meshgrid(axis, axis, axis, indexing="ij")
    spacing = axis[1] - axis[0]
    index_to_world = np.array([[spacing, 0, 0, -1.0], [0, spacing, 0, -1.0], [0, 0, spacing, -1.0], [0, 0, 0, 1]])
    return from_grid(field(x, y, z), index_to_world, split=6, field="density")


def write_scene(folder) -> Path:
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    save(make_mesh(), folder / "mesh.npz")
    TransferFunction.from_json(TRANSFER_FUNCTION)  # validates the constant
    (folder / "tf.json").write_text(json.dumps(TRANSFER_FUNCTION, indent=2))
    (folder / "camera.json").write_text(json.dumps(CAMERA, indent=2))
    return folder
