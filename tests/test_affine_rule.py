# SPDX-License-Identifier: GPL-3.0-or-later
"""One rule of affine maps (the core's checked_affine) at every entry point that takes a 4x4 matrix:
a grid's index-to-world map (full split, trilinear, adaptive), a scene volume's transform and a stack
of instance transforms (a scene file's transforms go through Scene.add). The same matrix gives the
same verdict, and the same reason, everywhere."""
import numpy as np
import pytest

import tetvol


def _grid():
    x = np.linspace(0.0, 1.0, 4)
    return np.add.outer(np.add.outer(x, x), x)


MESH = tetvol.from_grid(_grid(), np.diag([0.5, 0.5, 0.5, 1.0]))
TF = tetvol.TransferFunction([(0.0, 1, 1, 1, 0.0), (3.0, 1, 1, 1, 1.0)])


def _entry_points():
    def grid(m):
        tetvol.from_grid(_grid(), m)

    def grid_trilinear(m):
        tetvol.from_grid(_grid(), m, tolerance=0.0)

    def grid_adaptive(m):
        tetvol.from_grid(_grid(), m, tolerance=0.1)

    def scene_add(m):
        tetvol.Scene().add(MESH, tf=TF, transform=m)

    def scene_instances(m):
        good = np.eye(4)
        tetvol.Scene().add_instances(MESH, np.stack([good, m, good]), tf=TF)

    return {"from_grid": grid, "from_grid trilinear": grid_trilinear, "from_grid adaptive": grid_adaptive,
            "Scene.add": scene_add, "Scene.add_instances": scene_instances}


ENTRY_POINTS = _entry_points()


def _bad_matrices():
    rng = np.random.default_rng(28)
    cases = {}
    m = np.eye(4)
    m[3, 0] = 1.0
    cases["last row (1, 0, 0, 1)"] = (m, "last row")
    m = np.eye(4)
    m[3, 3] = 2.0
    cases["last row (0, 0, 0, 2)"] = (m, "last row")
    cases["flat: diag(1, 1, 1e-13)"] = (np.diag([1.0, 1.0, 1e-13, 1.0]), "singular")
    m = np.eye(4)
    m[2, :3] = m[0, :3] + m[1, :3]
    cases["rank 2"] = (m, "singular")
    for k in range(4):   # random affine maps made flat along a random direction
        a = rng.normal(size=(3, 3))
        u, s, vt = np.linalg.svd(a)
        s[rng.integers(3)] = s.max() * 1e-14
        m = np.eye(4)
        m[:3, :3] = u @ np.diag(s) @ vt
        m[:3, 3] = rng.normal(size=3)
        cases[f"random flat {k}"] = (m, "singular")
    m = np.eye(4)
    m[1, 2] = np.nan
    cases["a NaN entry"] = (m, "not finite")
    m = np.eye(4)
    m[0, 3] = np.inf
    cases["an infinite entry"] = (m, "not finite")
    return cases


BAD = _bad_matrices()


@pytest.mark.parametrize("case", list(BAD))
def test_a_bad_matrix_gets_the_same_reason_everywhere(case):
    matrix, reason = BAD[case]
    verdicts = {}
    for name, entry in ENTRY_POINTS.items():
        with pytest.raises(tetvol.TetvolError) as caught:
            entry(matrix)
        verdicts[name] = caught.value
    for name, error in verdicts.items():
        assert reason in str(error), (name, str(error))
    assert len({type(e) for e in verdicts.values()}) == 1, {n: type(e).__name__ for n, e in verdicts.items()}


def test_good_affine_maps_pass_everywhere():
    rng = np.random.default_rng(5)
    for _ in range(6):
        m = np.eye(4)
        m[:3, :3] = rng.normal(size=(3, 3)) * 10.0 ** rng.uniform(-3, 3)
        m[:3, 3] = rng.normal(size=3)
        if abs(np.linalg.det(m[:3, :3])) < 1e-6 * np.abs(m[:3, :3]).max() ** 3:
            continue
        for name, entry in ENTRY_POINTS.items():
            entry(m)   # raises if any entry point refuses it
