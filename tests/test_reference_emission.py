# SPDX-License-Identifier: GPL-3.0-or-later
"""The float64 reference with an emission field (radiance per unit length from a second point field,
added to the transfer function's colour times extinction) against closed forms on a box, over many
random instances: constant extinction under a linear emission field, emission alone (the path
integral of the emission), and a clamped emission ramp whose control values cut the segments."""
import math

import numpy as np
import pytest

import tetvol
from tetvol import reference


def box(rng):
    """A box mesh of random size and resolution, its x extent, and an orthographic camera looking
    along +x through its interior."""
    shape = tuple(int(n) for n in rng.integers(3, 7, 3))
    spacing = rng.uniform(0.2, 0.6, 3)
    m = np.eye(4)
    m[:3, :3] = np.diag(spacing)
    mesh = tetvol.from_grid(np.ones(shape), m)
    size = (np.array(shape) - 1) * spacing
    centre = size / 2
    camera = {"projection": "orthographic", "eye": [-2.0, centre[1], centre[2]], "target": [0.0, centre[1], centre[2]],
              "up": [0.0, 0.0, 1.0], "height": 0.8 * min(size[1], size[2])}
    return mesh, size[0], camera


@pytest.mark.parametrize("seed", range(8))
def test_constant_extinction_under_a_linear_emission_field(seed):
    rng = np.random.default_rng(seed)
    mesh, length, camera = box(rng)
    k = rng.uniform(0.1, 3.0)
    colour = rng.uniform(0.0, 1.0, 3)
    tf = np.array([[0.0, *colour, k], [2.0, *colour, k]])
    g_entry, gamma = rng.uniform(0.5, 2.0), rng.uniform(-0.4, 0.4)
    g = g_entry + gamma * mesh.points[:, 0]
    e = rng.uniform(0.0, 2.0, 3)
    lo, hi = g.min() - 1.0, g.max() + 1.0              # the ramp E(g) = e g holds over the field's range
    points = np.array([[lo, *(e * lo)], [hi, *(e * hi)]])
    rgba, _ = reference.render_reference(mesh.points, mesh.tets, mesh.point_data["value"], camera, 6, 6, tf=tf,
                                         emission=(g, points))
    decay = math.exp(-k * length)
    want = colour * (1 - decay) + e * (g_entry * (1 - decay) / k + gamma * (1 - decay * (1 + k * length)) / k ** 2)
    assert np.abs(rgba[..., :3] - want).max() < 1e-10
    assert np.abs(rgba[..., 3] - (1 - decay)).max() < 1e-12


@pytest.mark.parametrize("seed", range(8))
def test_emission_alone_is_the_path_integral_of_the_emission(seed):
    rng = np.random.default_rng(100 + seed)
    mesh, length, camera = box(rng)
    g_entry, gamma = rng.uniform(0.5, 2.0), rng.uniform(-0.4, 0.4)
    g = g_entry + gamma * mesh.points[:, 0]
    e = rng.uniform(0.0, 2.0, 3)
    points = np.array([[-10.0, *(-10 * e)], [10.0, *(10 * e)]])
    rgba, _ = reference.render_reference(mesh.points, mesh.tets, np.zeros(mesh.num_points), camera, 6, 6,
                                         emission=(g, points))
    assert np.abs(rgba[..., :3] - e * (g_entry * length + 0.5 * gamma * length ** 2)).max() < 1e-10
    assert np.all(rgba[..., 3] == 0.0)


@pytest.mark.parametrize("seed", range(8))
def test_a_clamped_emission_ramp_cuts_the_segments_at_its_control_values(seed):
    """E(g) rises from 0 at g = a to 1 at g = b and holds there; g = x along the ray: the integral is
    (b - a) / 2 + (L - b) where the ramp ends inside, in pure emission."""
    rng = np.random.default_rng(200 + seed)
    mesh, length, camera = box(rng)
    a = rng.uniform(0.05, 0.4) * length
    b = a + rng.uniform(0.1, 0.5) * (length - a)
    points = np.array([[a, 0.0, 0.0, 0.0], [b, 1.0, 0.5, 0.25]])
    rgba, _ = reference.render_reference(mesh.points, mesh.tets, np.zeros(mesh.num_points), camera, 5, 5,
                                         emission=(mesh.points[:, 0].copy(), points))
    want = 0.5 * (b - a) + (length - b)
    # 1e-8: a ray in a face plane of the split reads the field there by the reference's face rule
    # (barycentric coordinates below 1e-6 count as zero), which moves it by far less than that.
    assert np.abs(rgba[..., 0] - want).max() < 1e-8
    assert np.abs(rgba[..., 1] - 0.5 * want).max() < 1e-8 and np.abs(rgba[..., 2] - 0.25 * want).max() < 1e-8
