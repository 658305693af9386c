# SPDX-License-Identifier: GPL-3.0-or-later
"""The benchmark's non-convex scene: a solid torus, meshed from a structured grid in (angle around
the axis, radius, angle around the tube) that is periodic in both angles, split conformingly into
tets (tetvol's own cell splitting). Rays through its hole leave the mesh and enter it again."""
from __future__ import annotations

import numpy as np

import tetvol
from tetvol import _core


def torus_field(x, y, z):
    return np.sin(3 * x) * np.cos(2 * y) + 1.5 * z


def torus_mesh(n_around: int, n_tube: int, n_radial: int, major: float, minor: float) -> tetvol.TetMesh:
    phi = np.linspace(0, 2 * np.pi, n_around, endpoint=False)
    theta = np.linspace(0, 2 * np.pi, n_tube, endpoint=False)
    radii = np.linspace(0.0, minor, n_radial + 1)[1:]
    # Node (a, 0) is the tube's centre line at angle a; node (a, r, t) the ring r at tube angle t.
    per_slice = 1 + n_radial * n_tube
    centre = np.stack([major * np.cos(phi), major * np.sin(phi), np.zeros_like(phi)], axis=1)
    radial = np.stack([np.cos(phi), np.sin(phi), np.zeros_like(phi)], axis=1)
    rings = (centre[:, None, None, :]
             + radii[None, :, None, None] * (np.cos(theta)[None, None, :, None] * radial[:, None, None, :]
                                             + np.sin(theta)[None, None, :, None] * np.array([0, 0, 1.0])))
    points = np.concatenate([centre[:, None, :], rings.reshape(n_around, -1, 3)], axis=1).reshape(-1, 3)

    def node(a, r, t):
        a, t = np.asarray(a) % n_around, np.asarray(t) % n_tube
        return np.where(r == 0, a * per_slice, a * per_slice + 1 + (r - 1) * n_tube + t)

    a, t = np.meshgrid(np.arange(n_around), np.arange(n_tube), indexing="ij")
    a, t = a.ravel(), t.ravel()
    wedges = np.stack([node(a, 0, 0), node(a, 1, t), node(a, 1, t + 1),
                       node(a + 1, 0, 0), node(a + 1, 1, t), node(a + 1, 1, t + 1)], axis=1)
    cells = [_core.split_cells("wedge", wedges.astype(np.int64), points)]
    if n_radial > 1:
        a3, r3, t3 = (v.ravel() for v in np.meshgrid(np.arange(n_around), np.arange(1, n_radial), np.arange(n_tube),
                                                     indexing="ij"))
        hexes = np.stack([node(a3, r3, t3), node(a3, r3 + 1, t3), node(a3, r3 + 1, t3 + 1), node(a3, r3, t3 + 1),
                          node(a3 + 1, r3, t3), node(a3 + 1, r3 + 1, t3), node(a3 + 1, r3 + 1, t3 + 1),
                          node(a3 + 1, r3, t3 + 1)], axis=1)
        cells.append(_core.split_cells("hexahedron", hexes.astype(np.int64), points))
    values = torus_field(points[:, 0], points[:, 1], points[:, 2])
    return tetvol.TetMesh(points, np.concatenate(cells), {"value": values})
