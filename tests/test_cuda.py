# SPDX-License-Identifier: GPL-3.0-or-later
"""The CUDA backend: built wherever nvcc is (CI has nvcc and no GPU), reported honestly, and where a
GPU exists, images that match the CPU backend (max abs difference 1e-4 in preint, 1e-5 in exact).
The GPU tests skip cleanly without a usable device."""
import shutil

import numpy as np
import pytest

import tetvol
from tetvol import errors
from meshes import grid_mesh, torus_mesh

CUDA = tetvol.backends()["cuda"]
needs_gpu = pytest.mark.skipif(not CUDA["available"], reason=f"CUDA backend unavailable: {CUDA['reason']}")

TF = tetvol.TransferFunction([(-0.5, 0.1, 0.3, 0.9, 0.4), (0.2, 0.9, 0.7, 0.2, 3.0), (0.9, 1.0, 0.3, 0.1, 1.0)])
CAMERA = tetvol.Camera.perspective([1.7, -1.9, 1.3], [0.5, 0.5, 0.5], [0, 0, 1], 40)


def test01_backend_is_compiled_where_nvcc_is():
    if shutil.which("nvcc") is None:
        pytest.skip("no nvcc on PATH: a build here has no CUDA backend")
    assert CUDA["compiled"], CUDA["reason"]


def test02_status_is_reported_and_an_explicit_request_fails_clearly():
    assert isinstance(CUDA["available"], bool) and isinstance(CUDA["reason"], str)
    mesh = grid_mesh(3, lambda x, y, z: x)
    if CUDA["available"]:
        assert CUDA["device"] and CUDA["reason"] == ""
        assert tetvol.render(mesh, CAMERA, 4, 4, tf=TF, backend="auto").stats["backend"] == "cuda"
    else:
        assert CUDA["reason"]
        with pytest.raises(errors.BackendUnavailableError, match="cuda"):
            tetvol.render(mesh, CAMERA, 4, 4, tf=TF, backend="cuda")
        assert tetvol.render(mesh, CAMERA, 4, 4, tf=TF, backend="auto").stats["backend"] == "cpu"


def scenes():
    smooth = grid_mesh(12, lambda x, y, z: np.sin(3 * x) * np.cos(2 * y) + z - 0.3)
    return {
        "smooth grid": (smooth, CAMERA),
        "torus (re-entries)": (torus_mesh(), tetvol.Camera.perspective([0.3, -3.2, 1.1], [0, 0, 0], [0, 0, 1], 45)),
        "axis-aligned through vertices": (smooth, tetvol.Camera.orthographic([0.5, 0.5, -2], [0.5, 0.5, 0.5],
                                                                             [0, 1, 0], 1.0)),
        "eye inside": (smooth, tetvol.Camera.perspective([0.4, 0.45, 0.5], [0.9, 0.6, 0.3], [0, 0, 1], 70)),
    }


@needs_gpu
@pytest.mark.parametrize("name", list(scenes()))
@pytest.mark.parametrize("mode, tol", [("preint", 1e-4), ("exact", 1e-5)])
@pytest.mark.parametrize("thin", [True, False])
def test03_images_match_the_cpu_backend(name, mode, tol, thin):
    mesh, camera = scenes()[name]
    iso = [tetvol.Isosurface(0.1, color=(0.9, 0.8, 0.5), opacity=0.6)]
    kwargs = dict(tf=TF, isosurfaces=iso, mode=mode, early_termination=None, thin_polynomial=thin)
    cpu = tetvol.render(mesh, camera, 64, 48, backend="cpu", **kwargs)
    gpu = tetvol.render(mesh, camera, 64, 48, backend="cuda", **kwargs)
    assert gpu.stats["backend"] == "cuda"
    assert np.abs(gpu.rgba - cpu.rgba).max() <= tol
    hit = np.isfinite(cpu.depth)
    assert np.array_equal(hit, np.isfinite(gpu.depth))
    assert np.abs(gpu.depth[hit] - cpu.depth[hit]).max() <= 1e-4 * max(1.0, float(np.abs(cpu.depth[hit]).max()))
    for key in ("tet_steps", "reentries", "step_cap_hits"):
        assert gpu.stats[key] == cpu.stats[key], key


@needs_gpu
def test04_device_data_stays_across_frames_and_transfer_functions():
    mesh = grid_mesh(10, lambda x, y, z: x + y * z)
    first = tetvol.render(mesh, CAMERA, 32, 32, tf=TF, backend="cuda")
    assert first.stats["upload_seconds"] > 0 and first.stats["device_bytes_per_tet"] > 0
    other_tf = tetvol.TransferFunction([(0.0, 1, 1, 1, 0.5), (2.0, 1, 0, 0, 4.0)])
    again = tetvol.render(mesh, CAMERA, 32, 32, tf=other_tf, backend="cuda")
    assert again.stats["upload_seconds"] == 0
    assert again.stats["kernel_seconds"] > 0


@needs_gpu
def test05_progress_and_cancellation():
    mesh = grid_mesh(20, lambda x, y, z: x * y + z)
    seen = []
    result = tetvol.render(mesh, CAMERA, 256, 256, tf=TF, backend="cuda", progress=seen.append)
    assert not result.cancelled and seen and seen[-1] == pytest.approx(1.0)
    result = tetvol.render(mesh, CAMERA, 256, 256, tf=TF, backend="cuda", cancel=lambda: True)
    assert result.cancelled
