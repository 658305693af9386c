# SPDX-License-Identifier: GPL-3.0-or-later
"""The fast renderer against the independent float64 reference (tetvol.reference)
on random meshes and on the real data sets."""
import numpy as np
import pytest

import tetvol
from meshes import delaunay_mesh, render_both

# Measured maxima on these scenes are about 3e-6 in both modes (float32 accumulation and shading).
TOLERANCE = {"exact": 1e-5, "preint": 1e-4}

TF = tetvol.TransferFunction([(-1.5, 0.1, 0.2, 0.9, 0.2), (-0.2, 0.2, 0.8, 0.3, 1.5), (0.4, 0.9, 0.6, 0.1, 0.0),
                              (0.9, 1.0, 0.3, 0.2, 3.0), (1.6, 1.0, 1.0, 1.0, 0.5)])
ISOS = [tetvol.Isosurface(-0.5, (0.3, 0.5, 1.0), 0.6), tetvol.Isosurface(0.7, (1.0, 0.7, 0.3), 0.9)]


def assert_close(result, rgba, mode, depth=None):
    err = np.abs(result.rgba - rgba)
    assert err.max() < TOLERANCE[mode], f"max error {err.max():.3g} at {np.unravel_index(err.argmax(), err.shape)}"
    assert result.stats["step_cap_hits"] == 0 and result.stats["degenerate_steps"] == 0
    assert result.stats["nan_pixels"] == 0 and np.all(np.isfinite(result.rgba))
    if depth is not None:
        hit = np.isfinite(depth)
        assert np.array_equal(hit, np.isfinite(result.depth))
        assert np.allclose(result.depth[hit], depth[hit], rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("mode", ["preint", "exact"])
def test01_random_delaunay_meshes(seed, mode):
    rng = np.random.default_rng(seed)
    mesh = delaunay_mesh(rng, 400)
    eye = rng.normal(size=3)
    eye *= 3.2 / np.linalg.norm(eye)
    camera = tetvol.Camera.perspective(eye, [0, 0, 0], [0, 0, 1], 42)
    result, rgba, depth = render_both(mesh, camera, 36, 30, tf=TF, isosurfaces=ISOS, mode=mode)
    assert_close(result, rgba, mode, depth)
    assert rgba[..., 3].max() > 0.5  # the scene is not empty


@pytest.mark.parametrize("mode", ["preint", "exact"])
def test02_volume_only_and_isosurfaces_only(mode):
    mesh = delaunay_mesh(np.random.default_rng(5), 300)
    camera = tetvol.Camera.orthographic([2.0, 2.5, 1.0], [0, 0, 0], [0, 0, 1], 2.6)
    result, rgba, _ = render_both(mesh, camera, 32, 32, tf=TF, mode=mode)
    assert_close(result, rgba, mode)
    result, rgba, depth = render_both(mesh, camera, 32, 32, isosurfaces=ISOS, mode=mode)
    assert_close(result, rgba, mode, depth)


def test03_flat_normals_and_directional_lights():
    mesh = delaunay_mesh(np.random.default_rng(6), 300)
    camera = tetvol.Camera.perspective([0.5, -3.0, 1.5], [0, 0, 0], [0, 0, 1], 40)
    shading = tetvol.Shading(0.1, 0.6, 0.5, 16, lights=[
        tetvol.DirectionalLight((1, 1, -1), (1.0, 0.9, 0.8), 1.2), tetvol.DirectionalLight((-1, 0, 0), (0.2, 0.3, 1.0))])
    for normals in ("smooth", "flat"):
        result, rgba, depth = render_both(mesh, camera, 32, 28, isosurfaces=ISOS, shading=shading, normals=normals,
                                          mode="exact")
        assert_close(result, rgba, "exact", depth)


@pytest.fixture(scope="module")
def blunt_fin(data_dir):
    return tetvol.load(data_dir / "bluntfinxyz.bin", q=data_dir / "bluntfinq.bin")


@pytest.mark.parametrize("mode", ["preint", "exact"])
def test04_blunt_fin(blunt_fin, mode):
    camera = tetvol.Camera.perspective([-10.0, -16.0, 14.0], [3.3, 4.2, 2.9], [0, 0, 1], 38)
    tf = tetvol.TransferFunction([(0.2, 0.1, 0.1, 0.8, 0.0), (0.9, 0.2, 0.5, 1.0, 0.05), (1.5, 1.0, 0.6, 0.1, 0.5),
                                  (2.4, 1.0, 1.0, 0.9, 2.0), (5.0, 1.0, 1.0, 1.0, 4.0)])
    isos = [tetvol.Isosurface(2.2, (0.9, 0.8, 0.6), 0.7)]
    result, rgba, depth = render_both(blunt_fin, camera, 40, 28, tf=tf, isosurfaces=isos, field="density", mode=mode)
    assert_close(result, rgba, mode, depth)
    assert rgba[..., 3].max() > 0.3


@pytest.mark.parametrize("mode", ["preint", "exact"])
def test05_post(data_dir, mode):
    mesh = tetvol.load(data_dir / "post.vtk")
    lo, hi = np.array(mesh.report.bounds_min), np.array(mesh.report.bounds_max)
    centre = (lo + hi) / 2
    pressure = mesh.point_data["Pressure"]
    p0, p1 = np.percentile(pressure, [5, 95])
    tf = tetvol.TransferFunction([(p0, 0.2, 0.3, 1.0, 0.0), (0.5 * (p0 + p1), 0.9, 0.9, 0.2, 0.6),
                                  (p1, 1.0, 0.2, 0.1, 2.0)])
    isos = [tetvol.Isosurface(float(np.percentile(pressure, 70)), (0.8, 0.8, 0.9), 0.5)]
    camera = tetvol.Camera.perspective(centre + [6.0, -7.0, 5.0], centre, [0, 0, 1], 40)
    result, rgba, depth = render_both(mesh, camera, 40, 32, tf=tf, isosurfaces=isos, field="Pressure", mode=mode)
    assert_close(result, rgba, mode, depth)
    # post.vtk has non-conforming interfaces: rays leave and re-enter through them.
    assert result.stats["reentries"] > 0
