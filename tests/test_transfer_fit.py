# SPDX-License-Identifier: GPL-3.0-or-later
"""TransferFunction.fit: a piecewise-linear transfer function that follows a given colour and
extinction function (what the add-on makes of Blender's colour ramp and opacity curve) within its
stated tolerance, with kinks and steps where the caller says."""
import numpy as np
import pytest

import tetvol
from tetvol import errors


def linear(x):
    return np.stack([0.2 + 0.5 * x, 1 - 0.3 * x, 0.1 + 0 * x, 2 + 3 * x], axis=-1)


def smooth(x):
    return np.stack([0.5 + 0.5 * np.sin(6 * x), 0.5 + 0.5 * np.cos(4 * x), x * x, 8 * np.exp(-10 * (x - 0.4) ** 2)],
                    axis=-1)


def dense_error(tf, f, lo, hi, n=20001):
    x = np.linspace(lo, hi, n)
    got, want = tf.evaluate(x), f(x)
    err = np.abs(got - want)
    return err[:, :3].max(), err[:, 3].max() / want[:, 3].max()


def test01_a_linear_function_needs_only_its_ends():
    tf = tetvol.TransferFunction.fit(linear, 0.0, 1.0)
    assert len(tf) == 2
    assert max(dense_error(tf, linear, 0.0, 1.0)) < 1e-12


@pytest.mark.parametrize("tolerance", [1 / 64, 1 / 512, 1e-4])
def test02_a_smooth_function_is_followed_within_the_tolerance(tolerance):
    tf = tetvol.TransferFunction.fit(smooth, -0.5, 1.5, tolerance=tolerance, max_points=2000)
    colour, extinction = dense_error(tf, smooth, -0.5, 1.5)
    # Checked at 16 points per piece; between them a smooth function's error is a few per cent above.
    assert colour <= 1.1 * tolerance and extinction <= 1.1 * tolerance
    coarser = tetvol.TransferFunction.fit(smooth, -0.5, 1.5, tolerance=4 * tolerance, max_points=2000)
    assert len(coarser) < len(tf)


def test03_breaks_are_kept_and_jumps_become_steps():
    def constant_ramp(x):  # Blender's CONSTANT interpolation: a stop's colour holds up to the next stop
        return np.where((x < 0.3)[:, None], [[1.0, 0.0, 0.0, 1.0]], [[0.0, 0.0, 1.0, 5.0]])

    tf = tetvol.TransferFunction.fit(constant_ramp, 0.0, 1.0, jumps=[0.3])
    v = tf.values
    assert list(v) == [0.0, 0.3, 0.3, 1.0]
    assert tf.evaluate([0.29])[0] == pytest.approx([1, 0, 0, 1])
    assert tf.evaluate([0.31])[0] == pytest.approx([0, 0, 1, 5])
    kinked = tetvol.TransferFunction.fit(lambda x: np.stack([np.abs(x - 0.37)] * 4, axis=-1), 0.0, 1.0,
                                         breaks=[0.37])
    assert 0.37 in list(kinked.values) and len(kinked) == 3


def test04_the_point_budget_holds():
    tf = tetvol.TransferFunction.fit(smooth, 0.0, 1.0, tolerance=1e-7, max_points=12)
    assert len(tf) <= 12
    with pytest.raises(errors.InvalidArgumentError, match="max_points"):
        tetvol.TransferFunction.fit(smooth, 0.0, 1.0, breaks=np.linspace(0.1, 0.9, 9), max_points=5)


@pytest.mark.parametrize("kwargs, message", [
    (dict(lo=1.0, hi=1.0), "lo < hi"),
    (dict(lo=0.0, hi=np.inf), "lo < hi"),
    (dict(tolerance=0.0), "tolerance"),
    (dict(max_points=1), "max_points"),
    (dict(function=lambda x: np.zeros((len(x), 3))), "shape"),
    (dict(function=lambda x: -np.ones((len(x), 4))), "negative"),
])
def test05_bad_input_is_named(kwargs, message):
    args = dict(function=smooth, lo=0.0, hi=1.0)
    args.update(kwargs)
    with pytest.raises(errors.InvalidArgumentError, match=message):
        tetvol.TransferFunction.fit(**args)
