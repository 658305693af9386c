# SPDX-License-Identifier: GPL-3.0-or-later
"""The render API: outputs, statistics, caching, progress, cancellation, threads and argument errors."""
import os
import threading
import time

import numpy as np
import pytest

import tetvol
from tetvol import _core, errors
from meshes import grid_mesh

TF = tetvol.TransferFunction([(0.0, 0.2, 0.4, 1.0, 0.5), (1.0, 1.0, 0.6, 0.2, 2.0)])
CAMERA = tetvol.Camera.perspective([1.6, -1.8, 1.4], [0.5, 0.5, 0.5], [0, 0, 1], 40)


@pytest.fixture(scope="module")
def mesh():
    return grid_mesh(17, lambda x, y, z: x * y + z)


def os_thread_count() -> int:
    return len(os.listdir("/proc/self/task"))


def test01_outputs_and_statistics(mesh):
    result = tetvol.render(mesh, CAMERA, 40, 30, tf=TF, isosurfaces=[tetvol.Isosurface(0.8)])
    assert result.rgba.shape == (30, 40, 4) and result.rgba.dtype == np.float32
    assert result.depth.shape == (30, 40) and result.depth.dtype == np.float32
    stats = result.stats
    for key in ("rays", "tet_steps", "max_steps_per_ray", "reentries", "step_cap_hits", "preprocessing_seconds",
                "render_seconds", "bytes_per_tet", "tet_steps_per_second", "threads"):
        assert key in stats
    assert stats["rays"] == 1200 and stats["tet_steps"] > 1200 and stats["step_cap_hits"] == 0
    assert not result.cancelled
    # Premultiplied: colour never exceeds alpha times the largest TF colour here (1.0) plus shading.
    alpha = result.rgba[..., 3]
    assert np.all((alpha >= 0) & (alpha <= 1))
    # Depth: finite exactly where a surface was hit, and inside the camera's view of the box.
    hit = np.isfinite(result.depth)
    assert hit.any() and (~hit).any()
    assert np.all((result.depth[hit] > 1.0) & (result.depth[hit] < 5.0))


def test02_row_zero_is_the_top():
    # A field that is large only near z = 1 (the top of the view).
    top_heavy = grid_mesh(9, lambda x, y, z: z)
    camera = tetvol.Camera.orthographic([0.5, -2.0, 0.5], [0.5, 0.5, 0.5], [0, 0, 1], 1.2)
    tf = tetvol.TransferFunction([(0.0, 1, 1, 1, 0.0), (0.5, 1, 1, 1, 0.0), (1.0, 1, 1, 1, 5.0)])
    alpha = tetvol.render(top_heavy, camera, 20, 20, tf=tf).rgba[..., 3]
    assert alpha[:6].mean() > 0.5 > alpha[-6:].mean()


def test03_preprocessing_is_cached_on_the_mesh():
    fresh = grid_mesh(9, lambda x, y, z: x + y)
    first = tetvol.render(fresh, CAMERA, 16, 16, tf=TF)
    second = tetvol.render(fresh, tetvol.Camera.orthographic([0, 0, 3], [0.5, 0.5, 0.5], [0, 1, 0], 2), 16, 16,
                           tf=tetvol.TransferFunction([(0, 1, 1, 1, 1.0)]), isosurfaces=[tetvol.Isosurface(1.0)])
    assert first.stats["field_seconds"] > 0
    assert second.stats["field_seconds"] > 0  # the gradients, built when isosurfaces first need them
    again = [tetvol.render(fresh, CAMERA, 16, 16, tf=TF, isosurfaces=iso) for iso in ([tetvol.Isosurface(0.5)], [])]
    assert all(r.stats["field_seconds"] == 0 for r in again)  # no per-field work after that


def test04_early_termination(mesh):
    dense = tetvol.TransferFunction([(0.0, 1, 1, 1, 40.0), (2.0, 1, 1, 1, 40.0)])
    full = tetvol.render(mesh, CAMERA, 24, 24, tf=dense, early_termination=None)
    early = tetvol.render(mesh, CAMERA, 24, 24, tf=dense, early_termination=0.99)
    assert early.stats["tet_steps"] < full.stats["tet_steps"] / 2
    assert np.abs(early.rgba - full.rgba).max() < 0.011
    assert np.all(early.rgba[..., 3][full.rgba[..., 3] > 0.999] >= 0.99)


def test05_progress_and_tiles(mesh):
    fractions, tiles = [], []
    result = tetvol.render(mesh, CAMERA, 64, 48, tf=TF, progress=fractions.append,
                           on_tile=lambda x, y, w, h, rgba, depth: tiles.append((x, y, w, h, rgba[y:y + h, x:x + w].copy())))
    assert fractions[-1] == 1.0 and fractions == sorted(fractions)
    covered = np.zeros((48, 64), dtype=int)
    for x, y, w, h, block in tiles:
        covered[y:y + h, x:x + w] += 1
        assert np.array_equal(block, result.rgba[y:y + h, x:x + w])  # tiles are final when reported
    assert np.all(covered == 1)


def test06_cancel_returns_quickly_and_leaves_no_thread():
    big = grid_mesh(49, lambda x, y, z: np.sin(6 * x) * np.cos(5 * y) + z)  # 663k tets
    threads_before = os_thread_count()
    started = []

    def cancel():
        started.append(time.perf_counter())
        return len(started) > 1  # cancel at the second poll, after real work began

    t0 = time.perf_counter()
    result = tetvol.render(big, CAMERA, 1024, 1024, tf=TF, cancel=cancel, early_termination=None)
    returned = time.perf_counter()
    assert result.cancelled and result.stats["cancelled"]
    assert result.stats["tiles_done"] < result.stats["tiles_total"]
    assert returned - started[-1] < 0.2
    assert os_thread_count() <= threads_before  # none left behind (others may end meanwhile)
    assert threading.active_count() == 1
    # Tiles never reached are empty.
    assert (result.rgba[..., 3] == 0).sum() > 0
    assert returned - t0 < 5.0


def test07_thread_count_is_respected_and_results_agree(mesh):
    one = tetvol.render(mesh, CAMERA, 32, 32, tf=TF, threads=1)
    many = tetvol.render(mesh, CAMERA, 32, 32, tf=TF, threads=3)
    # Requests beyond the hardware threads run on those (tests/test_hostile_input.py).
    assert one.stats["threads"] == 1 and many.stats["threads"] == min(3, _core.hardware_threads())
    assert np.array_equal(one.rgba, many.rgba)


def test08_exceptions_in_callbacks_propagate_and_stop_the_frame(mesh):
    def boom(_fraction):
        raise RuntimeError("callback failed")

    threads_before = os_thread_count()
    with pytest.raises(RuntimeError, match="callback failed"):
        tetvol.render(mesh, CAMERA, 256, 256, tf=TF, progress=boom)
    assert os_thread_count() <= threads_before  # none left behind (others may end meanwhile)


def test09_backends():
    info = tetvol.backends()
    assert info["cpu"] == {"compiled": True, "available": True, "reason": ""}
    assert {"compiled", "available", "reason"} <= set(info["cuda"])
    if not info["cuda"]["available"]:
        assert info["cuda"]["reason"]
        with pytest.raises(errors.BackendUnavailableError, match="cuda"):
            tetvol.render(grid_mesh(3, lambda x, y, z: x), CAMERA, 4, 4, tf=TF, backend="cuda")
    assert tetvol.render(grid_mesh(3, lambda x, y, z: x), CAMERA, 4, 4, tf=TF, backend="auto").stats["backend"]


@pytest.mark.parametrize("kwargs, message", [
    (dict(width=0), "image size"),
    (dict(width=2.5), "width: expected an integer"),
    (dict(mode="fast"), "mode must be"),
    (dict(field="nope"), "field 'nope' not found; the mesh has: value"),
    (dict(early_termination=1.5), "early_termination"),
    (dict(normals="bumpy"), "normals"),
    (dict(psi_size=1), "psi_size"),
    (dict(backend="opencl"), "backend must be"),
    (dict(tf=42), "tf must be a TransferFunction, a colormap name or None"),
    (dict(tf="no such map"), "not a colormap the cmap package knows"),   # a string names a colormap
    (dict(isosurfaces=[0.5]), "Isosurface objects"),
    (dict(threads=-1), "threads"),
    (dict(max_steps=0), "max_steps"),
])
def test10_bad_arguments(mesh, kwargs, message):
    args = dict(width=8, height=8, tf=TF)
    args.update(kwargs)
    with pytest.raises(errors.InvalidArgumentError, match=message):
        tetvol.render(mesh, CAMERA, **args)


def test11_camera_and_scene_validation():
    with pytest.raises(errors.InvalidArgumentError, match="same point"):
        tetvol.Camera.perspective([0, 0, 0], [0, 0, 0], [0, 0, 1], 40)
    with pytest.raises(errors.InvalidArgumentError, match="parallel"):
        tetvol.Camera.perspective([0, 0, 0], [0, 0, 1], [0, 0, 1], 40)
    with pytest.raises(errors.InvalidArgumentError, match="fov_y"):
        tetvol.Camera.perspective([0, 0, 0], [1, 0, 0], [0, 0, 1], 180)
    with pytest.raises(errors.InvalidArgumentError, match="height"):
        tetvol.Camera.orthographic([0, 0, 0], [1, 0, 0], [0, 0, 1], -1)
    with pytest.raises(errors.InvalidArgumentError, match="opacity"):
        tetvol.Isosurface(0.5, (1, 1, 1), 2.0)
    with pytest.raises(errors.InvalidArgumentError, match="not finite"):
        tetvol.TransferFunction([(0, 1, 1, 1, np.nan)])
    with pytest.raises(errors.InvalidArgumentError, match=">= 0"):
        tetvol.TransferFunction([(0, 1, 1, 1, -1)])
    with pytest.raises(errors.InvalidArgumentError, match="at least one"):
        tetvol.TransferFunction([])


def test12_json_round_trips(tmp_path):
    tf = tetvol.TransferFunction([(1.0, 0.5, 0.5, 0.5, 2.0), (0.0, 1, 0, 0, 0.0)])
    assert tf.points[0, 0] == 0.0  # sorted
    path = tmp_path / "tf.json"
    import json

    path.write_text(json.dumps(tf.to_json()))
    assert tetvol.TransferFunction.from_json(path) == tf
    for camera in (CAMERA, tetvol.Camera.orthographic([0, 0, 5], [0, 0, 0], [0, 1, 0], 3.0, near=0.5, far=9.0)):
        again = tetvol.Camera.from_json(json.dumps(camera.to_json()))
        assert again.to_json() == camera.to_json()
    with pytest.raises(errors.InvalidArgumentError, match="fov_y"):
        tetvol.Camera.from_json({"projection": "perspective", "eye": [0, 0, 0], "target": [1, 0, 0], "up": [0, 0, 1]})
    with pytest.raises(errors.InvalidArgumentError, match="not valid JSON"):
        tetvol.TransferFunction.from_json("{nope")


def test13_empty_render_and_nothing_to_draw(mesh):
    # A mesh with neither a transfer function nor isosurfaces is a mistake, said so (issue 27: it was a
    # silent transparent image); a view that misses the mesh is an empty image.
    with pytest.raises(tetvol.errors.InvalidArgumentError, match="nothing to draw; give the mesh a transfer function"):
        tetvol.render(mesh, CAMERA, 8, 8)
    away = tetvol.Camera.perspective([5, 5, 5], [10, 10, 10], [0, 0, 1], 30)
    assert np.all(tetvol.render(mesh, away, 8, 8, tf=TF).rgba == 0)


def test14_near_and_far_clip():
    slab = grid_mesh(9, lambda x, y, z: np.zeros_like(x))
    tf = tetvol.TransferFunction([(0, 1, 1, 1, 1.0)])
    base = dict(tf=tf, early_termination=None)
    camera = lambda **kw: tetvol.Camera.orthographic([0.5, 0.5, -1.0], [0.5, 0.5, 0.5], [0, 1, 0], 0.5, **kw)
    full = tetvol.render(slab, camera(), 4, 4, **base).rgba[..., 3]
    clipped = tetvol.render(slab, camera(near=1.25, far=1.75), 4, 4, **base).rgba[..., 3]
    assert np.allclose(full, 1 - np.exp(-1.0), atol=1e-5)
    assert np.allclose(clipped, 1 - np.exp(-0.5), atol=1e-5)
