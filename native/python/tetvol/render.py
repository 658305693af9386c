# SPDX-License-Identifier: GPL-3.0-or-later
"""Rendering entry point: Python arguments to the core's frame settings (the core checks their
values and owns the frame: backend, psi table, fields, tiles and film)."""
from __future__ import annotations

import dataclasses
import functools
import math
import time
import warnings
from typing import Callable, Iterable

import numpy as np

from . import _core
from ._checks import flag, integer, thread_count
from .camera import Camera
from .errors import IncompleteImageWarning, InvalidArgumentError
from .mesh import TetMesh
from .scene import Isosurface, Scene, Shading
from .transfer import TransferFunction

MODES = ("preint", "exact")
BACKENDS = ("auto", "cpu", "cuda")
DEPTHS = ("ray", "camera")


def dropped_volumes_message(count: int) -> str:
    """What ``stats["dropped_volumes"]`` means, for a warning."""
    return (f"{count:,} meetings of a ray with a volume were left out: a ray walks at most "
            f"{_core.MAX_OVERLAPPING_VOLUMES} overlapping volumes at once and meets at most "
            f"{_core.MAX_RAY_VOLUMES} volumes in all (the farthest are left out)")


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


@dataclasses.dataclass
class RenderResult:
    """``rgba``: (H, W, 4) float32 premultiplied linear RGBA, alpha = 1 - transmittance (over the
    background, if one was given); ``depth``: (H, W) float32 distance to the first isosurface hit
    (+inf where none), along the ray or the camera axis; ``stats``: counters and timings of the
    frame; ``cancelled``: the frame stopped early (tiles not reached are zero)."""

    rgba: np.ndarray
    depth: np.ndarray
    stats: dict
    cancelled: bool = False

    def _repr_png_(self) -> bytes | None:
        """The image in a Jupyter notebook: PNG bytes (8-bit sRGB), or None (the text form) without
        OpenImageIO."""
        from .image import png_bytes
        try:
            return png_bytes(self.rgba)
        except (InvalidArgumentError, OSError):
            return None


def default_max_steps(num_tets: int) -> int:
    """Per-ray step cap: generous for any sane mesh, small enough that a looping ray cannot hang a frame."""
    return int(_core.default_max_steps(int(num_tets)))


def _integer(value, name: str, low: int = -2**31, high: int = 2**31 - 1) -> int:
    """``value`` as an int of the core's width; the core checks the range that makes sense."""
    number = integer(value, name)
    if not low <= number <= high:
        raise InvalidArgumentError(f"{name} must be an integer in [{low}, {high}], got {number}")
    return number


def _choice(value, name: str, options: Iterable[str]) -> str:
    if value not in options:
        raise InvalidArgumentError(f"{name} must be one of {', '.join(map(repr, options))}, got {value!r}")
    return value


def _background(value) -> tuple:
    try:
        c = [float(x) for x in value]
    except (TypeError, ValueError):
        raise InvalidArgumentError(f"background: expected (r, g, b) or (r, g, b, a), got {value!r}") from None
    if len(c) not in (3, 4) or not all(math.isfinite(x) and x >= 0 for x in c) or (len(c) == 4 and c[3] > 1):
        raise InvalidArgumentError(f"background: expected finite (r, g, b) >= 0, alpha in [0, 1], got {value!r}")
    alpha = c[3] if len(c) == 4 else 1.0
    return (c[0] * alpha, c[1] * alpha, c[2] * alpha, alpha)  # premultiplied


def render(scene: Scene | TetMesh, camera: Camera, width: int, height: int, tf: TransferFunction | None = None,
           isosurfaces: Iterable[Isosurface] = (), field: str | None = None, mode: str = "preint",
           backend: str = "auto", threads: int = 0, shading: Shading | None = None,
           progress: Callable[[float], None] | None = None, cancel: Callable[[], bool] | None = None, *,
           early_termination: float | None = 0.999, normals: str = "smooth", psi_size: int = 512,
           max_steps: int | None = None, tile_size: int | None = None, simd: bool = True,
           thin_polynomial: bool = True, samples: int = 1, depth: str = "ray", background=None,
           on_tile: Callable[..., None] | None = None, emission=None) -> RenderResult:
    """Ray-cast ``scene`` (a :class:`~tetvol.Scene`, or one mesh) through ``camera`` into a
    ``width`` x ``height`` image.

    For a mesh, ``tf`` maps the field (None: its first that varies) to colour and extinction: a
    :class:`~tetvol.TransferFunction`, or a colormap's name (``"viridis"``, ``"Cool to Warm"``: the
    colormap over the field's range, :func:`~tetvol.scene.colormap_for`); None: isosurfaces only,
    neither is an error. ``isosurfaces`` are composited in depth order with the volume; a scene carries these per volume
    (:meth:`Scene.add`). ``mode``: ``"preint"`` (psi table of ``psi_size``^2 entries, kept for the
    sizes used last) or ``"exact"`` (closed form, no table). ``early_termination``: stop a ray once
    its opacity reaches this value (None: never). ``normals``: ``"smooth"`` (Green–Gauss vertex
    gradients) or ``"flat"`` (per tet). ``samples``: rays per pixel, a square number n^2 on a
    regular sub-pixel grid (box filter). ``depth``: ``"ray"`` (distance along each ray) or
    ``"camera"`` (along the camera's forward axis, as Blender's Z pass). ``background``: colour
    (r, g, b[, a]) composited behind the image (None: transparent). ``emission`` (for a mesh; a
    scene's volumes carry theirs): a :class:`~tetvol.Emission` from a second field of the mesh.
    ``progress(fraction)``, ``cancel() -> bool`` and ``on_tile(x, y, width, height, rgba, depth)``
    are called on the calling thread while the frame renders; a cancelled frame returns promptly
    with ``cancelled=True``, and Ctrl-C stops a frame too. Preprocessing of a field is cached on its
    mesh. ``simd``: let the CPU step eight rays at once where the processor has AVX2 (the images are
    bit for bit the same; ``stats["simd"]`` says whether it ran). ``tile_size``: side in pixels of
    the square tiles the threads share out and progress reports (default 64). ``thin_polynomial``:
    segments of optical depth a + b <= 1/2 take psi and their transmittance from fitted
    polynomials (within one float ulp) in both modes; False makes every segment read the table
    (``preint``) or the closed forms (``exact``), for measuring those alone.
    """
    if isinstance(scene, TetMesh):
        mesh = scene
        scene = Scene()
        scene.add(mesh, field=field, tf=tf, isosurfaces=isosurfaces, emission=emission)
        if tf is None and not scene.volume(0).isosurfaces:
            # (It would be a transparent image, which looks like a failure rather than a choice.)
            raise InvalidArgumentError("render: nothing to draw; give the mesh a transfer function (tf=), "
                                       "isosurfaces= or both")
    elif isinstance(scene, Scene):
        if tf is not None or field is not None or emission is not None or (
                isinstance(isosurfaces, (tuple, list)) and isosurfaces):
            raise InvalidArgumentError("tf, isosurfaces and field belong to each volume of a Scene: pass them to "
                                       "Scene.add")
        mesh = None
    else:
        raise InvalidArgumentError(f"scene must be a Scene or a TetMesh, got {type(scene).__name__}")
    if not isinstance(camera, Camera):
        raise InvalidArgumentError(f"camera must be a Camera, got {type(camera).__name__}")
    width, height = _integer(width, "width"), _integer(height, "height")
    settings = _core.FrameSettings()
    settings.mode = _choice(mode, "mode", MODES)
    settings.normals = _choice(normals, "normals", ("smooth", "flat"))
    settings.backend = _choice(backend, "backend", BACKENDS)
    settings.psi_size = _integer(psi_size, "psi_size")
    settings.threads = thread_count(threads)
    settings.tile_size = 0 if tile_size is None else _integer(tile_size, "tile_size", 1)
    # 0 is the core's "default": here that is None.
    settings.max_steps = 0 if max_steps is None else _integer(max_steps, "max_steps", 1)
    settings.simd = flag(simd, "simd")
    settings.thin_polynomial = flag(thin_polynomial, "thin_polynomial")
    count = _integer(samples, "samples", 1)
    per_axis = math.isqrt(count)
    if per_axis * per_axis != count:
        raise InvalidArgumentError(f"samples must be a square number (1, 4, 9, 16, ...), got {count}")
    settings.samples_per_axis = per_axis
    settings.depth_along_axis = _choice(depth, "depth", DEPTHS) == "camera"
    settings.set_background(None if background is None else _background(background))
    if early_termination is None:
        settings.early_termination = None
    else:
        try:
            threshold = float(early_termination)
        except (TypeError, ValueError):
            raise InvalidArgumentError(f"early_termination must be a number in (0, 1] or None, got "
                                       f"{early_termination!r}") from None
        if not 0.0 < threshold <= 1.0:
            raise InvalidArgumentError(f"early_termination must be in (0, 1] or None, got {early_termination!r}")
        settings.early_termination = threshold
    shading = Shading() if shading is None else shading
    if not isinstance(shading, Shading):
        raise InvalidArgumentError(f"shading must be a Shading, got {type(shading).__name__}")
    params, lights = shading.native()
    settings.set_shading(params["ambient"], params["diffuse"], params["specular"], params["shininess"], lights)

    poll = None
    if progress is not None or cancel is not None or on_tile is not None:
        def poll(fraction, tiles, rgba, depth_image):
            if on_tile is not None:
                for x, y, w, h in tiles:
                    on_tile(x, y, w, h, rgba, depth_image)
            if progress is not None:
                progress(fraction)
            return bool(cancel()) if cancel is not None else False

    start = time.perf_counter()
    rgba, depth_image, stats = _core.render(scene._native, camera.native(width, height), width, height, settings,
                                            poll)
    stats["wall_seconds"] = time.perf_counter() - start
    stats["mode"] = mode
    stats["width"], stats["height"] = width, height
    stats["samples"] = count
    meshes = scene.meshes
    stats["preprocessing_seconds"] = sum(m.preprocessing_seconds for m in meshes) + stats["field_seconds"]
    if mesh is not None:
        stats["field"] = scene.volume(0).field
    seconds = stats["render_seconds"]
    stats["tet_steps_per_second"] = stats["tet_steps"] / seconds if seconds > 0 else 0.0
    if stats["dropped_volumes"]:
        warnings.warn(dropped_volumes_message(stats["dropped_volumes"]), IncompleteImageWarning, stacklevel=2)
    return RenderResult(rgba=rgba, depth=depth_image, stats=stats, cancelled=bool(stats["cancelled"]))

