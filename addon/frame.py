# SPDX-License-Identifier: GPL-3.0-or-later
"""One frame of a scene, from Blender data to pixels: shared by the render engine (F12, ``-f``/``-a``)
and the render-to-image operator, so both give the same image.

:func:`prepare` reads the scene (volumes, imported meshes, camera, lights, settings) and converts
what changed; :func:`render` ray-casts it, several rays per pixel if asked, calling back per
finished tile. Rows of the arrays it returns are top-down, as in tetvol; Blender's are bottom-up.
"""
import dataclasses
import time

import numpy as np

from . import native, scene_volumes, tf_nodes
from .logic import camera as camera_logic
from .logic import conversion

DEFAULT_ISO_COLOR = (0.85, 0.85, 0.85)


@dataclasses.dataclass
class PreparedFrame:
    mesh: object
    camera: object
    width: int
    height: int
    samples: int
    render_arguments: dict
    stats: dict
    background: tuple | None = None   # linear RGB behind the volume, None: transparent film


def image_size(scene) -> tuple:
    """The render's pixel size (resolution times its percentage)."""
    render = scene.render
    return camera_logic.render_size(render.resolution_x, render.resolution_y, render.resolution_percentage)


def prepare(depsgraph, scene, width: int, height: int, progress=None, cancel=None, region=None,
            camera_override=None) -> PreparedFrame:
    """Everything :func:`render` needs; raises ``SceneError``, ``NativeUnavailable`` or a tetvol error
    with a message for the artist. ``region`` (x0, y0, x1, y1), pixels from the bottom left: render
    only that part of the width x height image (the render border). Reads Blender data, writes none
    (the engine calls it on the render thread)."""
    tetvol = native.load()
    settings = scene.tetvol
    cam = scene_volumes.blender_camera(scene, depsgraph, camera_override)
    try:
        camera = tetvol.Camera(**camera_logic.tetvol_camera_arguments(cam, width, height, region))
    except (camera_logic.CameraError, tetvol.errors.InvalidArgumentError) as error:
        raise scene_volumes.SceneError(f"camera {cam.name!r}: {error}") from None
    if region is not None:
        width, height = region[2] - region[0], region[3] - region[1]

    start = time.perf_counter()
    sources = scene_volumes.volume_sources(depsgraph)
    meshes = scene_volumes.imported_meshes(depsgraph)
    if not sources and not meshes:
        raise scene_volumes.SceneError("nothing to render: the scene has no visible Volume object or imported "
                                       "tetrahedral mesh")
    read_seconds = time.perf_counter() - start

    if settings.range_mode == "AUTO":
        ranges = [conversion.value_range(sources)] if sources else []
        ranges += [m.value_range for m in meshes]
        low, high = min(r[0] for r in ranges), max(r[1] for r in ranges)
        if not high > low:
            high = low + 1.0
    else:
        low, high = settings.range_low, settings.range_high
        if not high > low:
            raise scene_volumes.SceneError(f"the manual data range is empty: High ({high}) must be above Low ({low})")

    isosurfaces = [tetvol.Isosurface(item.value, tuple(item.color), item.opacity)
                   for item in settings.isosurfaces if item.enabled]
    level_sets_only = bool(sources) and not meshes and all(s.is_level_set for s in sources)
    if level_sets_only and not isosurfaces:
        tf = None  # a level set's values are distances: its surface is what to see
        isosurfaces = [tetvol.Isosurface(0.0, DEFAULT_ISO_COLOR, 1.0)]
    else:
        tf = tf_nodes.transfer_function(settings, low, high)

    parts = []
    converted = None
    if sources:
        converted = conversion.CACHE.convert(sources, tf, [iso.value for iso in isosurfaces],
                                             split=int(settings.split), progress=progress, cancel=cancel,
                                             threads=settings.threads)
        parts.append(converted.mesh)
    parts += [m.mesh for m in meshes]
    mesh = parts[0] if len(parts) == 1 else conversion.merge(parts, settings.threads)

    lights = ()
    if settings.light_mode == "SUN":
        lights = tuple(tetvol.DirectionalLight(tuple(d), color, strength)
                       for d, color, strength in scene_volumes.sun_lights(depsgraph))
    shading = tetvol.Shading(settings.ambient, settings.diffuse, settings.specular, settings.shininess, lights)
    backend = settings.backend.lower()
    arguments = dict(tf=tf, isosurfaces=isosurfaces, field="value", mode=settings.mode.lower(), backend=backend,
                     threads=settings.threads, shading=shading,
                     early_termination=settings.early_termination if settings.use_early_termination else None)
    stats = {
        "voxels": converted.voxels if converted else 0,
        "tets": mesh.num_tets,
        "megabytes": mesh.num_tets * mesh.bytes_per_tet / 1e6,
        "read_seconds": read_seconds,
        "convert_seconds": converted.seconds if converted else 0.0,
        "converted": bool(converted) and not converted.cached,
        "range": (low, high),
        "tf_points": len(tf) if tf is not None else 0,
        "warnings": conversion.overlaps(sources),
    }
    background = None
    if not scene.render.film_transparent:
        background = world_colour(scene.world)
    LAST_RANGE[scene.name] = (low, high)
    return PreparedFrame(mesh, camera, width, height, int(settings.samples), arguments, stats, background)


def render(frame: PreparedFrame, on_tile=None, progress=None, cancel=None):
    """(rgba (H, W, 4) premultiplied linear, depth (H, W) along the camera axis, stats, cancelled).

    ``on_tile(x, y, w, h, rgba, depth)`` gets each finished tile in final-image pixels (top-down)."""
    tetvol = native.load()
    n = int(round(frame.samples ** 0.5))
    width, height = frame.width * n, frame.height * n
    x0, x1, y0, y1 = frame.camera.window(width, height)

    def axis_depth(depth, ys, xs):
        """tetvol's depth runs along each ray; Blender's Z pass along the camera axis."""
        if frame.camera.projection == "orthographic":
            return depth
        rows, columns = np.arange(height)[ys], np.arange(width)[xs]
        sx = x0 + (columns + 0.5) * (x1 - x0) / width
        sy = y1 - (rows + 0.5) * (y1 - y0) / height
        return depth / np.sqrt(1.0 + sx[None, :] ** 2 + sy[:, None] ** 2)

    def downsample(block, channels):
        if n > 1:
            h, w = block.shape[0] // n, block.shape[1] // n
            block = block.reshape(h, n, w, n, channels).mean(axis=(1, 3))
        if frame.background is not None:  # the world colour behind, as Blender's film does unless transparent
            block = block.copy()
            block[..., :3] += (1.0 - block[..., 3:4]) * np.asarray(frame.background, dtype=block.dtype)
            block[..., 3] = 1.0
        return block

    tile_callback = None
    if on_tile is not None:
        def tile_callback(x, y, w, h, rgba, depth):
            ys, xs = slice(y, y + h), slice(x, x + w)
            z = axis_depth(depth[ys, xs], ys, xs)
            on_tile(x // n, y // n, w // n, h // n, downsample(rgba[ys, xs], 4),
                    z.reshape(h // n, n, w // n, n).min(axis=(1, 3)) if n > 1 else z)

    tile_size = 64 - 64 % n
    try:
        result = tetvol.render(frame.mesh, frame.camera, width, height, progress=progress, cancel=cancel,
                               on_tile=tile_callback, tile_size=tile_size, **frame.render_arguments)
    except tetvol.errors.BackendUnavailableError as error:
        raise native.NativeUnavailable(f"backend {frame.render_arguments['backend'].upper()}: {error}") from None
    rgba = downsample(result.rgba, 4).astype(np.float32)
    z = axis_depth(result.depth, slice(None), slice(None))
    depth = (z.reshape(frame.height, n, frame.width, n).min(axis=(1, 3)) if n > 1 else z).astype(np.float32)
    return rgba, depth, result.stats, result.cancelled


def summary(stats: dict, render_stats: dict | None = None) -> str:
    """One line for the panel and the render stats."""
    text = (f"{stats['voxels']:,} voxels, {stats['tets']:,} tets, {stats['megabytes']:.1f} MB; "
            f"read {stats['read_seconds']:.2f} s, "
            + (f"converted in {stats['convert_seconds']:.2f} s" if stats["converted"] else "conversion cached"))
    if render_stats:
        text += f"; rendered in {render_stats.get('wall_seconds', 0.0):.2f} s"
    return text
LAST_STATS = {}  # scene name -> summary of its last TetVol frame, for the panel
LAST_RANGE = {}  # scene name -> the data range of its last frame


def world_colour(world) -> tuple:
    """The world's background colour: its Background node's when it uses nodes, else its colour."""
    if world is None:
        return (0.0, 0.0, 0.0)
    tree = world.node_tree if getattr(world, "use_nodes", True) else None
    if tree is not None:
        for node in tree.nodes:
            if node.type == "BACKGROUND" and not node.inputs["Color"].is_linked:
                strength = node.inputs["Strength"].default_value
                return tuple(c * strength for c in node.inputs["Color"].default_value[:3])
    return tuple(world.color)


def clear_state():
    LAST_STATS.clear()
    LAST_RANGE.clear()
