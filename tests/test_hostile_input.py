# SPDX-License-Identifier: GPL-3.0-or-later
"""Hostile input to the native core (issue 11): thread requests are capped at the hardware threads
and checked. (Out-of-domain psi input: test_psi.py.)"""
import os
import threading

import numpy as np
import pytest

import tetvol
from tetvol import _core, errors
from meshes import grid_mesh

CAMERA = tetvol.Camera.perspective(eye=[2.2, 1.6, 1.9], target=[0.5, 0.5, 0.5], up=[0, 0, 1], fov_y_deg=35)
TF = tetvol.TransferFunction([(0.0, 0.2, 0.4, 0.9, 0.0), (2.0, 1.0, 0.5, 0.1, 3.0)])


def os_thread_count() -> int:
    return len(os.listdir("/proc/self/task"))


def test01_thread_requests_beyond_the_hardware_run_on_the_hardware_threads():
    hw = _core.hardware_threads()
    assert hw == os.cpu_count()
    before = os_thread_count()
    peak = [0]
    stop = threading.Event()

    def sample():
        while not stop.is_set():
            peak[0] = max(peak[0], os_thread_count())

    sampler = threading.Thread(target=sample)
    sampler.start()
    try:
        # 1.2M tets: enough chunks of work that every parallel loop would start a thread per request.
        mesh = grid_mesh(60, lambda x, y, z: x + y * z, split=6)
        mesh = tetvol.TetMesh(mesh.points, mesh.tets, mesh.point_data, threads=20000)
    finally:
        stop.set()
        sampler.join()
    assert peak[0] - (before + 1) <= hw - 1, (peak[0], before, hw)  # the caller and the sampler, then workers

    during = []
    result = tetvol.render(mesh, CAMERA, 96, 96, tf=TF, threads=20000,
                           progress=lambda fraction: during.append(os_thread_count()))
    assert result.stats["threads"] == hw and not result.cancelled
    assert during and max(during) <= before + hw, (during, before, hw)
    assert np.array_equal(result.rgba, tetvol.render(mesh, CAMERA, 96, 96, tf=TF, threads=1).rgba)


@pytest.mark.parametrize("threads", [-1, _core.MAX_THREADS + 1, 2**40, 1.5, "2", None])
def test02_absurd_thread_requests_are_rejected(threads):
    mesh = grid_mesh(3, lambda x, y, z: x)
    with pytest.raises(errors.InvalidArgumentError, match="threads"):
        tetvol.TetMesh(mesh.points, mesh.tets, mesh.point_data, threads=threads)
    with pytest.raises(errors.InvalidArgumentError, match="threads"):
        mesh.vertex_gradients(threads=threads)
    with pytest.raises(errors.InvalidArgumentError, match="threads"):
        mesh.locate([0.5, 0.5, 0.5], threads=threads)


@pytest.mark.parametrize("threads", [-1, _core.MAX_THREADS + 1])
def test03_the_native_boundary_rejects_them_too(threads):
    mesh = grid_mesh(3, lambda x, y, z: x)
    with pytest.raises(errors.InvalidArgumentError, match=f"threads = {threads}"):
        _core.Mesh(mesh.points, mesh.tets, {"value": mesh.point_data["value"]}, threads, True, {})
    with pytest.raises(errors.InvalidArgumentError, match=f"threads = {threads}"):
        mesh._native.tet_gradients("value", threads)
    if threads > 0:  # render() itself rejects negative counts
        with pytest.raises(errors.InvalidArgumentError, match=f"threads = {threads}"):
            tetvol.render(mesh, CAMERA, 8, 8, tf=TF, threads=threads)
