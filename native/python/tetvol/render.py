# SPDX-License-Identifier: GPL-3.0-or-later
"""Rendering entry point and backend selection."""
from __future__ import annotations

import dataclasses
import functools
import math
import time
from typing import Callable, Iterable

import numpy as np

from . import _core
from .camera import Camera
from .errors import BackendUnavailableError, InvalidArgumentError
from .mesh import TetMesh
from .scene import Isosurface, Shading
from .transfer import TransferFunction

MODES = ("preint", "exact")
BACKENDS = ("auto", "cpu", "cuda")


@functools.lru_cache(maxsize=None)
def _cuda_status() -> tuple:
    status = _core.cuda_status()  # never raises: no driver or no device gives a reason
    return bool(status["compiled"]), bool(status["available"]), str(status["reason"]), str(status["device"])


def backends() -> dict:
    """For each backend: whether this build has it, whether it can run here, and why not
    (``cuda`` also names its device)."""
    compiled, available, reason, device = _cuda_status()
    return {
        "cpu": {"compiled": True, "available": True, "reason": ""},
        "cuda": {"compiled": compiled, "available": available, "reason": reason, "device": device},
    }


def _resolve_backend(backend: str) -> str:
    if backend not in BACKENDS:
        raise InvalidArgumentError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    info = backends()
    if backend == "auto":
        return "cuda" if info["cuda"]["available"] else "cpu"
    if not info[backend]["available"]:
        raise BackendUnavailableError(f"backend {backend!r} is not available: {info[backend]['reason']}")
    return backend


@dataclasses.dataclass
class RenderResult:
    """``rgba``: (H, W, 4) float32 premultiplied linear RGBA, alpha = 1 - transmittance;
    ``depth``: (H, W) float32 distance along each ray to the first isosurface hit (+inf where none);
    ``stats``: counters and timings of the frame; ``cancelled``: the frame stopped early
    (tiles not reached are zero)."""

    rgba: np.ndarray
    depth: np.ndarray
    stats: dict
    cancelled: bool = False


def _isosurface_arrays(isosurfaces: Iterable[Isosurface]) -> tuple:
    items = []
    for iso in isosurfaces:
        if not isinstance(iso, Isosurface):
            raise InvalidArgumentError(f"isosurfaces must be Isosurface objects, got {iso!r}")
        items.append(iso)
    items.sort(key=lambda iso: iso.value)
    values = np.array([iso.value for iso in items], dtype=np.float32)
    rgba = np.array([[*iso.color, iso.opacity] for iso in items], dtype=np.float32).reshape(len(items), 4)
    return values, rgba


def default_max_steps(num_tets: int) -> int:
    """Per-ray step cap: generous for any sane mesh, small enough that a looping ray cannot hang a frame."""
    return int(10000 + 8 * math.sqrt(max(num_tets, 1)))


def _cache_aligned(shape, fill) -> np.ndarray:
    """A float32 array starting on a 64-byte boundary: threads write neighbouring
    tiles, and a cache line straddling two tiles would be written by both."""
    count = int(np.prod(shape))
    raw = np.empty(count * 4 + 64, dtype=np.uint8)
    offset = (-raw.ctypes.data) % 64
    out = raw[offset:offset + count * 4].view(np.float32).reshape(shape)
    out.fill(fill)
    return out


def render(mesh: TetMesh, camera: Camera, width: int, height: int, tf: TransferFunction | None = None,
           isosurfaces: Iterable[Isosurface] = (), field: str | None = None, mode: str = "preint",
           backend: str = "auto", threads: int = 0, shading: Shading | None = None,
           progress: Callable[[float], None] | None = None, cancel: Callable[[], bool] | None = None, *,
           early_termination: float | None = 0.999, normals: str = "smooth", psi_size: int = 512,
           max_steps: int | None = None, tile_size: int | None = None, simd: bool = True,
           thin_polynomial: bool = True,
           on_tile: Callable[..., None] | None = None) -> RenderResult:
    """Ray-cast ``mesh`` through ``camera`` into a ``width`` x ``height`` image.

    ``tf`` maps the field to colour and extinction (None: isosurfaces only);
    ``isosurfaces`` are composited in depth order with the volume. ``mode``:
    ``"preint"`` (psi table of ``psi_size``^2 entries, built once per process)
    or ``"exact"`` (closed form, no table). ``early_termination``: stop a ray
    once its opacity reaches this value (None: never). ``normals``:
    ``"smooth"`` (Green–Gauss vertex gradients) or ``"flat"`` (per tet).
    ``progress(fraction)``, ``cancel() -> bool`` and
    ``on_tile(x, y, width, height, rgba, depth)`` are called on the calling
    thread while the frame renders; a cancelled frame returns promptly with
    ``cancelled=True``. Preprocessing of the field is cached on the mesh.
    ``simd``: let the CPU step eight rays at once where the processor has
    AVX2 (the images are bit for bit the same; ``stats["simd"]`` says whether
    it ran). ``tile_size``: side in pixels of the square tiles the threads
    share out and progress reports (default 64). ``thin_polynomial``: segments
    of optical depth a + b <= 1/2 take psi and their transmittance from fitted
    polynomials (within one float ulp) in both modes; False makes every
    segment read the table (``preint``) or the closed forms (``exact``), for
    measuring those alone.
    """
    if not isinstance(mesh, TetMesh):
        raise InvalidArgumentError(f"mesh must be a TetMesh, got {type(mesh).__name__}")
    if not isinstance(camera, Camera):
        raise InvalidArgumentError(f"camera must be a Camera, got {type(camera).__name__}")
    if isinstance(width, bool) or isinstance(height, bool) or int(width) != width or int(height) != height:
        raise InvalidArgumentError(f"width and height must be integers, got {width!r} x {height!r}")
    width, height = int(width), int(height)
    if not (0 < width <= 32768 and 0 < height <= 32768):
        raise InvalidArgumentError(f"image size must be between 1 and 32768 pixels per side, got {width} x {height}")
    if tf is not None and not isinstance(tf, TransferFunction):
        raise InvalidArgumentError(f"tf must be a TransferFunction or None, got {type(tf).__name__}")
    if mode not in MODES:
        raise InvalidArgumentError(f"mode must be 'preint' or 'exact', got {mode!r}")
    if normals not in ("smooth", "flat"):
        raise InvalidArgumentError(f"normals must be 'smooth' or 'flat', got {normals!r}")
    if not (isinstance(psi_size, int) and 2 <= psi_size <= 8192):
        raise InvalidArgumentError(f"psi_size must be an integer in [2, 8192], got {psi_size!r}")
    if early_termination is None:
        threshold = 2.0
    else:
        threshold = float(early_termination)
        if not 0.0 < threshold <= 1.0:
            raise InvalidArgumentError(f"early_termination must be in (0, 1] or None, got {early_termination!r}")
    shading = shading or Shading()
    if not isinstance(shading, Shading):
        raise InvalidArgumentError(f"shading must be a Shading, got {type(shading).__name__}")
    if max_steps is None:
        max_steps = default_max_steps(mesh.num_tets)
    if not (isinstance(max_steps, int) and max_steps > 0):
        raise InvalidArgumentError(f"max_steps must be a positive integer, got {max_steps!r}")
    if not (isinstance(threads, int) and threads >= 0):
        raise InvalidArgumentError(f"threads must be an integer >= 0 (0: all cores), got {threads!r}")
    if tile_size is not None and not (isinstance(tile_size, int) and 1 <= tile_size <= 1024):
        raise InvalidArgumentError(f"tile_size must be an integer in [1, 1024], got {tile_size!r}")
    chosen = _resolve_backend(backend)
    field = mesh.resolve_field(field)

    if tf is None:
        tf_values, tf_rgbt = np.zeros(0, np.float32), np.zeros((0, 4), np.float32)
    else:
        tf_values, tf_rgbt = tf.native_arrays()
    iso_values, iso_rgba = _isosurface_arrays(isosurfaces)
    shading_params, lights = shading.native()

    rgba = _cache_aligned((height, width, 4), 0.0)
    depth = _cache_aligned((height, width), np.inf)
    poll = None
    if progress is not None or cancel is not None or on_tile is not None:
        def poll(fraction, tiles):
            if on_tile is not None:
                for x, y, w, h in tiles:
                    on_tile(x, y, w, h, rgba, depth)
            if progress is not None:
                progress(fraction)
            return bool(cancel()) if cancel is not None else False

    start = time.perf_counter()
    stats = _core.render(mesh._native, field, camera.native(width, height), tf_values, tf_rgbt, iso_values, iso_rgba,
                         mode, psi_size, shading_params, lights, normals, threshold, max_steps, threads, tile_size or 0,
                         bool(simd), bool(thin_polynomial), chosen, poll, rgba, depth)
    stats["wall_seconds"] = time.perf_counter() - start
    stats["backend"] = chosen
    stats["mode"] = mode
    stats["field"] = field
    stats["width"], stats["height"] = width, height
    stats["num_tets"] = mesh.num_tets
    stats["preprocessing_seconds"] = mesh.preprocessing_seconds + stats["field_seconds"]
    seconds = stats["render_seconds"]
    stats["tet_steps_per_second"] = stats["tet_steps"] / seconds if seconds > 0 else 0.0
    return RenderResult(rgba=rgba, depth=depth, stats=stats, cancelled=bool(stats["cancelled"]))
