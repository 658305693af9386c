# SPDX-License-Identifier: GPL-3.0-or-later
"""The CPU's eight-wide step renders the same bits as the scalar tracer, on every kind of scene."""
import numpy as np
import pytest

import tetvol
from meshes import delaunay_mesh, grid_mesh, torus_mesh

TF = tetvol.TransferFunction([(-1.0, 0.2, 0.4, 1.0, 0.6), (0.0, 0.9, 0.9, 0.2, 2.0), (1.0, 1.0, 0.3, 0.1, 0.8),
                              (2.0, 1.0, 1.0, 1.0, 3.0)])
ISOS = [tetvol.Isosurface(0.35, (0.2, 0.6, 1.0), 0.5), tetvol.Isosurface(1.2, (1.0, 0.8, 0.4), 0.8)]


def smooth(x, y, z):
    return np.sin(3 * x) + np.cos(2 * y) * z + 0.3 * x * y


def scenes():
    grid = grid_mesh(9, smooth)
    cavity = np.ones((8, 8, 8), dtype=bool)
    cavity[2:6, 2:6, 2:6] = False
    yield "delaunay", delaunay_mesh(np.random.default_rng(1), 400), \
        tetvol.Camera.perspective([2.5, -1.5, 1.2], [0, 0, 0], [0, 0, 1], 45), {}
    yield "axis-aligned ties", grid, tetvol.Camera.orthographic([0.5, 0.5, -1], [0.5, 0.5, 0.5], [0, 1, 0], 1.125), {}
    yield "eye inside", grid, tetvol.Camera.perspective([0.4, 0.45, 0.3], [0.5, 0.5, 0.9], [0, 1, 0], 80), {}
    yield "near and far clip", grid, tetvol.Camera.perspective([0.5, 0.4, -1.5], [0.5, 0.5, 0.5], [0, 1, 0], 40,
                                                               near=1.7, far=2.2), {}
    yield "torus", torus_mesh(), tetvol.Camera.perspective([0.3, -3.0, 1.2], [0, 0, 0], [0, 0, 1], 45), {}
    yield "cavity", grid_mesh(9, smooth, active=cavity), \
        tetvol.Camera.perspective([-2.0, 0.45, 0.55], [0.5, 0.5, 0.5], [0, 0, 1], 40), {}
    yield "early termination", grid, tetvol.Camera.perspective([1.6, -1.8, 1.4], [0.5, 0.5, 0.5], [0, 0, 1], 40), \
        dict(early_termination=0.9)
    yield "flat normals", grid, tetvol.Camera.perspective([1.6, -1.8, 1.4], [0.5, 0.5, 0.5], [0, 0, 1], 40), \
        dict(normals="flat")
    yield "step cap", grid, tetvol.Camera.perspective([1.6, -1.8, 1.4], [0.5, 0.5, 0.5], [0, 0, 1], 40), \
        dict(max_steps=7)


@pytest.mark.parametrize("mode", ["preint", "exact"])
@pytest.mark.parametrize("name, mesh, camera, extra", list(scenes()), ids=[s[0] for s in scenes()])
def test01_packets_match_scalar_bit_for_bit(name, mesh, camera, extra, mode):
    args = dict(tf=TF, isosurfaces=ISOS, mode=mode, early_termination=None)
    args.update(extra)
    wide = tetvol.render(mesh, camera, 37, 29, simd=True, **args)
    if not wide.stats["simd"]:
        pytest.skip("this processor has no AVX2: only the scalar tracer runs")
    scalar = tetvol.render(mesh, camera, 37, 29, simd=False, **args)
    assert not scalar.stats["simd"]
    assert np.array_equal(wide.rgba, scalar.rgba)
    assert np.array_equal(wide.depth, scalar.depth)
    for key in ("tet_steps", "max_steps_per_ray", "reentries", "step_cap_hits", "degenerate_steps"):
        assert wide.stats[key] == scalar.stats[key], key
    assert wide.rgba[..., 3].max() > 0
