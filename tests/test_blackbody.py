# SPDX-License-Identifier: GPL-3.0-or-later
"""tetvol.blackbody's invariants (Blender's own node is the reference in
tests/blender/test_blender_blackbody.py): luminance 1 where nothing is clipped, the hue running from
red to blue with temperature, Blender's range held, shapes kept, bad input refused."""
import numpy as np
import pytest

import tetvol
from tetvol.errors import InvalidArgumentError

LUMA = np.array([0.2126, 0.7152, 0.0722])


def test_luminance_is_one_where_no_component_is_clipped():
    t = np.geomspace(2500.0, 12000.0, 200)
    rgb = tetvol.blackbody(t)
    assert np.all(rgb > 0)
    assert np.abs(rgb @ LUMA - 1.0).max() < 2e-4   # the published matrix and weights are each rounded


def test_hue_runs_from_red_to_blue():
    rgb = tetvol.blackbody(np.geomspace(800.0, 12000.0, 300))
    assert np.all(np.diff(rgb[:, 2] / rgb[:, 0]) >= 0)       # blue over red rises with temperature
    assert rgb[0, 0] > 5 * rgb[0, 1] and rgb[-1, 2] > rgb[-1, 0]
    near_white = tetvol.blackbody(6500.0)                    # a 6500 K body is close to D65 white
    assert np.abs(near_white - 1.0).max() < 0.06


def test_blenders_range_is_held_and_shapes_kept():
    assert np.array_equal(tetvol.blackbody(300.0), tetvol.blackbody(800.0))
    assert np.array_equal(tetvol.blackbody(1e6), tetvol.blackbody(12000.0))
    assert tetvol.blackbody(np.ones((4, 5)) * 1500).shape == (4, 5, 3) and tetvol.blackbody(1500).shape == (3,)


@pytest.mark.parametrize("bad", [np.nan, np.inf, [1000.0, np.nan]])
def test_non_finite_temperatures_are_refused(bad):
    with pytest.raises(InvalidArgumentError, match="finite"):
        tetvol.blackbody(bad)
