# SPDX-License-Identifier: GPL-3.0-or-later
"""Property-based tests (hypothesis, derandomized): random small grid meshes, fields, cameras,
transfer functions and isosurfaces against the float64 reference (tetvol.reference), with the
hard cases of issue 11 drawn on purpose: cameras on grid planes and diagonals (rays lying in face
planes, through vertices and along edges), plateaus, isovalues and transfer function jumps at node
values, thin bright media. Configurations whose outcome rounding decides (docs/method.md,
Isosurfaces: rays in a level set of a tet's linear field, or exactly through an edge or vertex in a
direction no frame keeps exact) are kept out of the draws. Tolerances: 2e-4 per channel in exact
mode, 5e-4 in preint (the reference integrates by quadrature; the renderer's geometry is float32),
relative to the brightest colour where that exceeds 1."""
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import tetvol
from closed_forms import box_grid
from meshes import render_both

SETTINGS = settings(max_examples=150, deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
SIZE = 11  # odd: the middle row and column are the camera's own planes


@st.composite
def scenes(draw):
    n = tuple(draw(st.integers(3, 5)) for _ in range(3))
    h = draw(st.sampled_from([0.25, 0.5, 1.0, 2.0, 0.37]))
    offset = np.array([draw(st.integers(-8, 8)) / 4 for _ in range(3)])
    split = draw(st.sampled_from([5, 6]))
    kind = draw(st.sampled_from(["constant", "linear", "plateau", "labels", "smooth"]))
    g = np.array([draw(st.integers(-4, 4)) / 2 for _ in range(3)]) / h
    level = draw(st.integers(-2, 2)) / 2
    if kind == "constant":
        f = lambda x, y, z: np.full_like(x, level)
    elif kind == "linear":
        f = lambda x, y, z: g[0] * (x - offset[0]) + g[1] * (y - offset[1]) + g[2] * (z - offset[2]) + level
    elif kind == "plateau":
        f = lambda x, y, z: np.minimum(g[0] * (x - offset[0]) + g[1] * (y - offset[1]) + level, level + 1.0)
    elif kind == "labels":
        seed = draw(st.integers(0, 2**16))
        blocks = np.random.default_rng(seed).integers(1, 4, (3, 3, 3)).astype(float)
        cells = lambda v, a: np.clip(((v - offset[a]) / h / 2).astype(int), 0, 2)
        f = lambda x, y, z: blocks[cells(x, 0), cells(y, 1), cells(z, 2)]
    else:
        f = lambda x, y, z: np.sin((x - offset[0]) / h) + np.cos(0.7 * (y - offset[1]) / h) * (z - offset[2]) / h
    # Node values in float32 as tetvol keeps them, and without rounding residues (0, not 2e-16).
    mesh, lo, hi = box_grid(n, h, offset, lambda x, y, z: np.round(f(x, y, z), 9).astype(np.float32).astype(float),
                            split=split)
    values = np.unique(mesh.point_data["value"])
    # The camera: from a random direction, or on a grid plane, axis or diagonal through the box.
    centre, size = 0.5 * (lo + hi), float((hi - lo).max())
    node = lo + h * np.array([draw(st.integers(0, k - 1)) for k in n])
    view = draw(st.sampled_from(["random", "plane", "axis", "diagonal"]))
    if view == "random":  # off the axes even for the floats hypothesis likes best (0, the bounds)
        angles = (draw(st.floats(0, 2 * np.pi)) + 0.3137, draw(st.floats(-1.3, 1.3)) + 0.0713)
        direction = np.array([np.cos(angles[0]) * np.cos(angles[1]), np.sin(angles[0]) * np.cos(angles[1]),
                              np.sin(angles[1])])
        target = centre + np.array([0.0123, 0.0317, -0.0071]) * size  # no pixel ray through a grid line
        eye = target - 2.5 * size * direction
    elif view == "plane":  # eye and target at the height of a node plane
        a = draw(st.integers(-6, 6)) / 2
        eye = node + np.array([-3.0 * size, a * h, 0.0])
        target = node + np.array([0.0, -a * h, 0.0])
    elif view == "axis":
        eye, target = node - np.array([0.0, 0.0, 3.0 * size]), node
    else:
        eye, target = node - 3.0 * size * np.array([1.0, 1.0, draw(st.sampled_from([0.0, 1.0]))]), node
    up = [0, 0, 1] if view != "axis" else [0, 1, 0]
    # A camera through grid points sends some rays exactly through edges and vertices in directions
    # no frame keeps exact (docs/method.md, Isosurfaces): off them by an irrational step, keeping
    # the grid plane of the views that have one (an orthographic camera along an axis keeps its
    # rays along grid lines: their frame is exact).
    perspective = draw(st.booleans())
    step = np.array({"plane": (0.0, 1.0, 0.0), "axis": (1.0, 0.618, 0.0) if perspective else (0.0, 0.0, 0.0),
                     "diagonal": (0.0, 0.0, 1.0)}.get(view, (0.0, 0.0, 0.0))) * 0.0377 * h
    eye, target = eye + step, target + step
    if perspective:
        camera = tetvol.Camera.perspective(eye, target, up, draw(st.sampled_from([20.0, 35.0, 50.0])))
    else:
        camera = tetvol.Camera.orthographic(eye, target, up, 1.2 * size)
    # Values for control points and isovalues: node values, and values between them. What rounding
    # decides stays out (docs/method.md, Isosurfaces): a camera on a grid plane may see rays lying
    # exactly in a level set {f = c} of a tet's linear field (not a plateau), so there only node
    # values that bound no such level set (a constant or a plateau's value, the extreme labels); a
    # diagonal camera's rays lie only near its diagonal plane (their origin, moved along the ray,
    # rounds off it), so none; and between-values off the grid's dyadic ones.
    between = list(values[:-1] + 0.3819660112501051 * np.diff(values)) + [values.min() - 1.0]
    if view == "random":
        special = list(values)
    elif view == "diagonal":
        special = []
    else:
        special = {"constant": [level], "plateau": [level + 1.0], "labels": [values.min(), values.max()]}.get(kind, [])
    candidates = [float(v) for v in special + between]
    # The transfer function: control values at those values, maybe a jump.
    tau = draw(st.sampled_from([0.3, 1.0, 3.0, 1e-6])) / h
    bright = 1.0 if tau * h > 1e-3 else 1e5
    picks = sorted(draw(st.lists(st.sampled_from(candidates), min_size=1, max_size=3)))
    points = []
    for v in picks:
        c = np.array(draw(st.sampled_from([(0.9, 0.3, 0.1), (0.1, 0.6, 0.9), (0.5, 0.5, 0.5)]))) * bright
        points.append((v, *c, tau * draw(st.sampled_from([0.0, 0.5, 1.0, 2.0]))))
        if draw(st.booleans()):  # a jump
            points.append((v, *(c[::-1]), tau * draw(st.sampled_from([0.0, 1.0, 3.0]))))
    isos = [tetvol.Isosurface(float(v), (1.0, 0.8, 0.3), draw(st.sampled_from([0.0, 0.4, 1.0])))
            for v in draw(st.lists(st.sampled_from(candidates), max_size=2, unique=True))]
    tf = tetvol.TransferFunction(points) if draw(st.booleans()) or not isos else None
    return mesh, camera, tf, isos


def check(mesh, camera, tf, isos, mode, tol):
    result, rgba, _ = render_both(mesh, camera, SIZE, SIZE, tf=tf, isosurfaces=isos, mode=mode)
    assert result.stats["step_cap_hits"] == 0 and result.stats["degenerate_steps"] == 0
    scale = np.maximum(1.0, np.abs(rgba[..., :3]).max())
    err = np.abs(result.rgba - rgba) / np.array([scale, scale, scale, 1.0])
    where = np.unravel_index(err.argmax(), err.shape)
    assert err.max() < tol, f"error {err.max():.3g} at {where}: {result.rgba[where[:2]]} vs {rgba[where[:2]]}"


@SETTINGS
@given(scenes())
def test01_random_scenes_against_the_reference_exact(scene):
    check(*scene, "exact", 2e-4)


@SETTINGS
@given(scenes())
def test02_random_scenes_against_the_reference_preint(scene):
    check(*scene, "preint", 5e-4)
