# SPDX-License-Identifier: GPL-3.0-or-later
"""One frame of a scene, from Blender data to pixels: shared by the render engine (F12, ``-f``/``-a``,
the viewport) and the render-to-image operator, so all give the same image.

:func:`read` takes from Blender what a frame needs (volumes, imported meshes, camera, lights,
settings, the transfer function over [0, 1]) into plain data, on the thread that may read Blender
data; :func:`build` converts what changed and places every volume with its world matrix in a
``tetvol.Scene``, reading no Blender data (the viewport runs it on its own thread); :func:`render`
ray-casts it (the core's film takes the samples per pixel, the depth along the camera axis and the
world colour behind), calling back per finished tile. Rows of the arrays it returns are top-down,
as in tetvol; Blender's are bottom-up.
"""
import dataclasses
import time
import warnings

import numpy as np

from . import native, scene_volumes, tf_nodes
from .logic import camera as camera_logic
from .logic import conversion
from .logic import transfer

DEFAULT_ISO_COLOR = (0.85, 0.85, 0.85)


@dataclasses.dataclass
class PreparedFrame:
    scene: object                     # tetvol.Scene: every volume and imported mesh, placed in the world
    camera: object
    width: int
    height: int
    samples: int
    render_arguments: dict
    stats: dict
    background: tuple | None = None   # linear RGB behind the volume, None: transparent film


@dataclasses.dataclass
class FrameInputs:
    """What a frame takes from Blender, as plain data: :func:`build` reads nothing else."""

    scene_name: str
    camera_arguments: dict            # tetvol.Camera keywords
    width: int
    height: int
    sources: list                     # conversion.VolumeSource per volume instance (file reads are deferred)
    meshes: list                      # scene_volumes.ImportedMesh
    unit_tf: object                   # tetvol.TransferFunction over [0, 1], mapped onto the data range
    range_mode: str                   # AUTO or MANUAL
    manual_range: tuple
    isosurfaces: list                 # (value, colour, opacity) of the enabled isosurfaces
    split: int
    threads: int
    tolerance: float | None           # conversion.quality_tolerance of Quality > Voxels (and Tolerance)
    samples: int
    render_arguments: dict            # tetvol.render keywords: mode, backend, threads, shading, early_termination
    background: tuple | None
    warnings: list
    cache_limit: int
    read_seconds: float = 0.0
    pixel_size: int = 1               # the viewport's final pixel size (F12 renders every pixel)
    # Volume Light = Scene Lights: (scene_volumes.scene_lights, scatter colour, anisotropy, the world's
    # colour); None: the volumes glow with their own light.
    lighting: tuple | None = None

    def key(self) -> tuple:
        """What the pixels depend on besides the volumes' data (for the viewport's change test)."""
        return (repr(self.camera_arguments), self.width, self.height,
                tuple((s.key, s.matrix_world.tobytes(), repr(s.emission)) for s in self.sources),
                tuple((id(m.mesh), m.field, np.asarray(m.matrix_world, dtype=np.float64).tobytes()) for m in self.meshes),
                repr(self.unit_tf.points.tolist()), self.range_mode, self.manual_range, repr(self.isosurfaces),
                self.split, self.tolerance, self.samples, repr(self.render_arguments), self.background,
                self.pixel_size, repr(self.lighting))


def image_size(scene) -> tuple:
    """The render's pixel size (resolution times its percentage)."""
    render = scene.render
    return camera_logic.render_size(render.resolution_x, render.resolution_y, render.resolution_percentage)


def cache_limit_bytes() -> int:
    """The conversion cache's size from the add-on preference (megabytes)."""
    import bpy

    from .properties import _package
    addon = bpy.context.preferences.addons.get(_package())
    limit = getattr(getattr(addon, "preferences", None), "cache_megabytes", None)
    return conversion.megabytes(limit) << 20


def scene_camera_arguments(depsgraph, scene, width: int, height: int, region=None, camera_override=None) -> dict:
    """tetvol.Camera keywords of the scene camera (or ``camera_override``) for a width x height image,
    or for its ``region`` (x0, y0, x1, y1) from the bottom left (the render border)."""
    cam = scene_volumes.blender_camera(scene, depsgraph, camera_override)
    try:
        arguments = camera_logic.tetvol_camera_arguments(cam, width, height, region)
        native.load().Camera(**arguments)
    except (camera_logic.CameraError, ValueError) as error:
        raise scene_volumes.SceneError(f"camera {cam.name!r}: {error}") from None
    return arguments


def read(depsgraph, scene, width: int, height: int, region=None, camera_override=None,
         camera_arguments=None, reuse_evaluated: bool = False) -> FrameInputs:
    """What a frame of ``scene`` needs from Blender; raises ``SceneError``, ``NativeUnavailable`` or a
    tetvol error with a message for the artist. ``region`` (x0, y0, x1, y1), pixels from the bottom
    left: only that part of the width x height image (the render border). ``camera_arguments``: a
    camera other than the scene's (the viewport's). Reads Blender data, writes none."""
    tetvol = native.load()
    settings = scene.tetvol
    if camera_arguments is None:
        camera_arguments = scene_camera_arguments(depsgraph, scene, width, height, region, camera_override)
    if region is not None:
        width, height = region[2] - region[0], region[3] - region[1]
    start = time.perf_counter()
    sources = scene_volumes.volume_sources(depsgraph, reuse_evaluated)
    meshes = scene_volumes.imported_meshes(depsgraph)
    if not sources and not meshes:
        raise scene_volumes.SceneError("nothing to render: the scene has no visible Volume object or imported "
                                       "tetrahedral mesh")
    scene_lights = tuple(scene_volumes.scene_lights(depsgraph))   # read once: isosurfaces and volumes use them
    suns = ()
    if settings.light_mode == "SUN":   # isosurfaces are shaded by the Sun lights alone
        suns = tuple(tetvol.DirectionalLight(light[1], light[2], light[3]) for light in scene_lights
                     if light[0] == "SUN")
    shading = tetvol.Shading(settings.ambient, settings.diffuse, settings.specular, settings.shininess, suns)
    notes = []
    backend = settings.backend.lower()
    if backend == "cuda":
        available, reason = native.cuda_status()
        if not available:  # a .blend saved where a GPU was: render anyway, and say so
            notes.append(f"backend CUDA cannot run here ({reason}): rendering on the CPU")
            backend = "cpu"
    arguments = dict(mode=settings.mode.lower(), backend=backend, threads=settings.threads, shading=shading,
                     early_termination=settings.early_termination if settings.use_early_termination else None)
    others = scene_volumes.unrendered_objects(depsgraph)
    if others:
        listed = ", ".join(repr(name) for name in others[:5]) + (f" and {len(others) - 5} more" if len(others) > 5 else "")
        notes.append(f"{len(others)} object{'s' if len(others) > 1 else ''} not rendered ({listed}): "
                     "TetVol renders Volume objects and imported tetrahedral meshes only")
    background = None
    if not scene.render.film_transparent:
        background, note = world_background(scene.world)
        if note:
            notes.append(note)
    lighting = None
    if settings.volume_light != "LIT":
        count = len(scene_lights)
        if count:
            notes.append(f"{count} light{'s' if count > 1 else ''} of the scene do{'es' if count == 1 else ''} not "
                         "light the volumes (Volume Light is Own Glow; Scene Lights lights them)")
    else:
        ambient = world_background(scene.world)[0]   # the world lights the volumes, shown behind them or not
        colours = {tuple(round(c, 3) for c in scene_volumes.light_colour(light)) for light in scene_lights}
        if len(colours) > 1:   # the light cache holds one colour per volume (docs/method.md, Lit smoke)
            notes.append(f"{len(scene_lights)} lights of {len(colours)} colours light the volumes in one colour, "
                         "their mix; lights of one colour light them exactly")
        if any(light[0] == "AREA" and light[-1] in ("DISK", "ELLIPSE") for light in scene_lights):
            notes.append("disk and ellipse area lights light the volumes as the rectangles they fit in")
        if not scene_lights and max(ambient) <= 0:
            notes.append("Volume Light is Scene Lights, but the scene has no visible light and a black world: "
                         "the volumes are black")
        lighting = (scene_lights, tuple(settings.scatter_color), float(settings.anisotropy), tuple(ambient))
    return FrameInputs(
        scene_name=scene.name, camera_arguments=camera_arguments, width=width, height=height, sources=sources,
        meshes=meshes, unit_tf=tf_nodes.unit_transfer_function(settings), range_mode=settings.range_mode,
        manual_range=(settings.range_low, settings.range_high),
        isosurfaces=[(item.value, tuple(item.color), item.opacity) for item in settings.isosurfaces if item.enabled],
        split=int(settings.split),
        tolerance=conversion.quality_tolerance(settings.voxel_quality, settings.conversion_tolerance),
        threads=settings.threads,
        samples=int(settings.samples),
        render_arguments=arguments, background=background, warnings=notes, cache_limit=cache_limit_bytes(),
        read_seconds=time.perf_counter() - start, lighting=lighting)


def build(inputs: FrameInputs, progress=None, cancel=None) -> PreparedFrame:
    """The frame's ``tetvol.Scene``, converting what the cache lacks; reads no Blender data, so it may
    run on any thread (the conversion cache serialises conversions)."""
    tetvol = native.load()
    camera = tetvol.Camera(**inputs.camera_arguments)
    start = time.perf_counter()
    cache = conversion.CACHE
    cache.limit_bytes = inputs.cache_limit
    sources, meshes = inputs.sources, inputs.meshes
    low, high = _range(inputs.range_mode, inputs.manual_range, cache, sources, meshes)
    read_seconds = inputs.read_seconds + time.perf_counter() - start

    isosurfaces = [tetvol.Isosurface(value, color, opacity) for value, color, opacity in inputs.isosurfaces]
    # A level set's values are distances, not densities: its surfaces are what to see (the zero
    # surface unless isosurfaces are set), never the transfer function's fog over its narrow band.
    level_set_surfaces = isosurfaces or [tetvol.Isosurface(0.0, DEFAULT_ISO_COLOR, 1.0)]
    fog = bool(meshes) or not all(cache.is_level_set(s) for s in sources)
    tf = transfer.to_range(inputs.unit_tf, low, high) if fog else None

    entries = []   # (mesh, field, tf, isosurfaces, transform, emission) of each volume, in order
    conversions = []
    for index, source in enumerate(sources):
        part = (lambda f, i=index: progress((i + f) / len(sources))) if progress else None
        source_tf, source_isosurfaces = (None, level_set_surfaces) if cache.is_level_set(source) else \
            (tf, isosurfaces)
        emission = None
        if source.emission is not None:
            if source_tf is None:
                raise scene_volumes.SceneError(f"{source.label}: a level set renders as a surface and cannot give "
                                               "light; clear its Emission Grid")
            emission = conversion.emission_for(source.emission, *cache.emission_range(source))
        converted = cache.convert(source, source_tf, [iso.value for iso in source_isosurfaces],
                                  split=inputs.split, progress=part, cancel=cancel, threads=inputs.threads,
                                  emission=emission, tolerance=inputs.tolerance)
        conversions.append(converted)
        if converted.mesh.num_tets:
            entries.append((converted.mesh, "value", source_tf, source_isosurfaces, source.matrix_world, emission))
    for imported in meshes:
        entries.append((imported.mesh, imported.field, tf, isosurfaces, imported.matrix_world, None))
    light_seconds, light_rays = 0.0, 0
    if inputs.lighting is not None:
        entries, light_seconds, light_rays = _lit(tetvol, entries, inputs.lighting, camera, inputs.threads, progress,
                                                  cancel)
    volumes = tetvol.Scene()
    for mesh, field, volume_tf, volume_isosurfaces, transform, emission in entries:
        volumes.add(mesh, field=field, tf=volume_tf, isosurfaces=volume_isosurfaces, transform=transform,
                    emission=emission)
    if len(volumes) == 0:
        raise conversion.ConversionError("every volume is empty under the current transfer function and "
                                         "isosurfaces")
    distinct = volumes.meshes
    # Instances of one volume share its conversion: counted once, as one row with their number.
    by_mesh = {}
    for c in conversions:
        row = by_mesh.setdefault(id(c.mesh), [c.label.split(" (instance ", 1)[0], 0, True, 0.0, c.mesh.num_tets,
                                              c.voxels])
        row[1] += 1
        row[2] = row[2] and c.cached
        row[3] += 0.0 if c.cached else c.seconds
    stats = {
        "voxels": sum(row[5] for row in by_mesh.values()),
        "tets": sum(m.num_tets for m in distinct),
        "megabytes": sum(m.num_tets * m.bytes_per_tet for m in distinct) / 1e6,
        "read_seconds": read_seconds,
        "convert_seconds": sum(c.seconds for c in conversions if not c.cached),
        "converted": any(not c.cached for c in conversions),
        # (label, instances, cached, seconds converting, tets) per distinct conversion
        "objects": [tuple(row[:5]) for row in by_mesh.values()],
        "range": (low, high),
        "tf_points": len(tf) if tf is not None else 0,
        "warnings": list(inputs.warnings),
        "lit": inputs.lighting is not None,
        "lights": len(inputs.lighting[0]) if inputs.lighting is not None else 0,
        "light_seconds": light_seconds,
        "light_rays": light_rays,
    }
    LAST_RANGE[inputs.scene_name] = (low, high)
    return PreparedFrame(volumes, camera, inputs.width, inputs.height, inputs.samples, dict(inputs.render_arguments),
                         stats, inputs.background)


#: Light caches of the last frames, per (mesh, transform): a camera move casts no new shadow rays.
_LIGHT_CACHES = {}


def volume_lights(tetvol, lights) -> list:
    """tetvol lights from scene_volumes.scene_lights' plain data."""
    out = []
    for light in lights:
        kind = light[0]
        if kind == "SUN":
            out.append(tetvol.SunLight(light[1], strength=light[3], color=light[2]))
        elif kind == "POINT":
            out.append(tetvol.PointLight(light[1], power=light[3], color=light[2]))
        elif kind == "SPOT":
            out.append(tetvol.SpotLight(light[1], light[2], power=light[4], color=light[3], spot_size=light[5],
                                        blend=light[6]))
        else:
            out.append(tetvol.AreaLight(light[1], axis_x=light[2], axis_y=light[3], size_x=light[4], size_y=light[5],
                                        power=light[7], color=light[6]))
    return out


def _lit(tetvol, entries, lighting, camera, threads, progress=None, cancel=None) -> tuple:
    """The volumes lit by the scene's lights (tetvol.single_scattering), each shadowed by every volume:
    (entries, seconds, shadow rays cast); ``progress`` runs from 0 to 1 again over the lighting, and a
    ``cancel`` raises tetvol's CancelledError. A volume with an emission grid keeps its own glow (fire
    that lights its smoke is not modelled yet), and so does a volume of cell data (the light cache is per
    point); a level set stays a surface."""
    lights, albedo, anisotropy, ambient = lighting
    lights = volume_lights(tetvol, lights)
    shadows = tetvol.Scene()
    for mesh, field, tf, isosurfaces, transform, emission in entries:
        if tf is not None:
            shadows.add(mesh, field=field, tf=tf, isosurfaces=isosurfaces, transform=transform)
    # The eye the phase function sees: an orthographic camera's is far back along its axis.
    eye = np.asarray(camera.eye, dtype=np.float64)
    if camera.projection == "orthographic":
        eye = eye - 1e7 * np.asarray(camera.forward, dtype=np.float64)
    start, rays, out, kept = time.perf_counter(), 0, [], {}
    for index, (mesh, field, tf, isosurfaces, transform, emission) in enumerate(entries):
        if tf is None or emission is not None or mesh.resolve_field(field) in mesh.cell_field_names:
            out.append((mesh, field, tf, isosurfaces, transform, emission))
            continue
        part = (lambda f, i=index: progress((i + f) / len(entries))) if progress is not None else None
        key = (id(mesh), np.asarray(transform, dtype=np.float64).tobytes())
        lit = tetvol.single_scattering(mesh, tf, lights, eye, field=field, transform=transform, albedo=albedo,
                                       anisotropy=anisotropy, ambient=ambient, shadows=shadows, threads=threads,
                                       cache=_LIGHT_CACHES.get(key), progress=part, cancel=cancel)
        kept[key] = lit
        rays += lit.rays
        out.append((mesh, field, lit.tf, isosurfaces, transform, lit.emission))
    _LIGHT_CACHES.clear()
    _LIGHT_CACHES.update(kept)   # the last frame's only: no mesh outlives its frame here
    return out, time.perf_counter() - start, rays


def prepare(depsgraph, scene, width: int, height: int, progress=None, cancel=None, region=None,
            camera_override=None) -> PreparedFrame:
    """:func:`read` then :func:`build`: everything :func:`render` needs (the engine calls it on the
    render thread)."""
    return build(read(depsgraph, scene, width, height, region, camera_override), progress, cancel)


def _range(mode, manual, cache, sources, meshes) -> tuple:
    """The values the colour ramp and opacity curve span: the manual range, else the rendered data's
    (level sets' distances count only in a scene of level sets alone)."""
    if mode == "MANUAL":
        low, high = manual
        if not high > low:
            raise scene_volumes.SceneError(f"the manual data range is empty: High ({high}) must be above Low ({low})")
        return low, high
    return _automatic_range(cache, sources, meshes)


def _automatic_range(cache, sources, meshes) -> tuple:
    densities = [s for s in sources if not cache.is_level_set(s)]
    counted = densities if densities or meshes else sources
    return conversion.value_range([cache.value_range(s) for s in counted] + [m.value_range for m in meshes])


def automatic_range(depsgraph) -> tuple | None:
    """The range an automatic frame maps, read from the visible volumes and imported meshes (None
    when there are none); raises what :func:`prepare` raises for an unreadable one."""
    sources = scene_volumes.volume_sources(depsgraph)
    meshes = scene_volumes.imported_meshes(depsgraph)
    return _automatic_range(conversion.CACHE, sources, meshes) if sources or meshes else None


def data_range(scene, depsgraph) -> tuple:
    """The range a frame of ``scene`` would map now (what new isosurfaces and presets' isovalues are
    placed in): the manual range, else the automatic one; with nothing readable to render, the last
    frame's range or the range settings."""
    settings = scene.tetvol
    if settings.range_mode == "MANUAL":
        return settings.range_low, settings.range_high
    try:
        found = automatic_range(depsgraph)
    except (ValueError, OSError, native.NativeUnavailable):  # the render will say why; until then the last range
        found = None
    return found or LAST_RANGE.get(scene.name, (settings.range_low, settings.range_high))


def render(frame: PreparedFrame, on_tile=None, progress=None, cancel=None):
    """(rgba (H, W, 4) premultiplied linear, depth (H, W) along the camera axis, stats, cancelled).

    ``on_tile(x, y, w, h, rgba, depth)`` gets each finished tile's pixels (top-down rows, (x, y) its
    top-left corner in the image)."""
    tetvol = native.load()
    tile_callback = None
    if on_tile is not None:
        def tile_callback(x, y, w, h, rgba, depth):
            on_tile(x, y, w, h, rgba[y:y + h, x:x + w], depth[y:y + h, x:x + w])
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", tetvol.errors.IncompleteImageWarning)
            result = tetvol.render(frame.scene, frame.camera, frame.width, frame.height, progress=progress,
                                   cancel=cancel, on_tile=tile_callback, samples=frame.samples, depth="camera",
                                   background=frame.background, **frame.render_arguments)
    except tetvol.errors.BackendUnavailableError as error:
        raise native.NativeUnavailable(f"backend {frame.render_arguments['backend'].upper()}: {error}") from None
    # The image is drawn but not all of the scene is in it: the engine reports these as warnings.
    result.stats["warnings"] = [str(w.message) for w in caught
                                if issubclass(w.category, tetvol.errors.IncompleteImageWarning)]
    return result.rgba, result.depth, result.stats, result.cancelled


def summary(stats: dict, render_stats: dict | None = None) -> str:
    """One line for the panel and the render stats: per volume object, converted or cached."""
    parts = []
    for label, instances, cached, seconds, tets in stats.get("objects", ()):
        name = label.removeprefix("object ")
        parts.append(f"{name}: " + ("cached" if cached else f"converted in {seconds:.2f} s") + f" ({tets:,} tets"
                     + (f", {instances} instances" if instances > 1 else "") + ")")
    text = "; ".join(parts) + "; " if parts else ""
    if parts:
        text += f"{stats['voxels']:,} active voxels, "
    text += (f"{stats['tets']:,} tets, {stats['megabytes']:.1f} MB; read {stats['read_seconds']:.2f} s"
             + ("; conversion cached" if parts and not stats["converted"] else ""))
    if stats.get("lit") and not stats.get("lights", 1):
        text += "; lit by the world alone (no lights)"
    elif stats.get("lit"):
        text += (f"; lit: {stats['light_rays']:,} shadow rays in {stats['light_seconds']:.2f} s" if stats["light_rays"]
                 else f"; lit: shadows cached ({stats['light_seconds']:.2f} s)")
    if render_stats:
        text += f"; rendered in {render_stats.get('wall_seconds', 0.0):.2f} s"
    return text


LAST_STATS = {}  # scene name -> summary of its last TetVol frame, for the panel
LAST_RANGE = {}  # scene name -> the data range of its last frame


def background_node(world):
    """The Background node feeding the world's active output, else any Background node, else None."""
    if not _uses_nodes(world):
        return None
    tree = world.node_tree
    backgrounds = [node for node in tree.nodes if node.type == "BACKGROUND"]
    for node in tree.nodes:
        if node.type == "OUTPUT_WORLD" and node.is_active_output and node.inputs["Surface"].is_linked:
            linked = node.inputs["Surface"].links[0].from_node
            if linked.type == "BACKGROUND":
                return linked
    return backgrounds[0] if backgrounds else None


def world_background(world) -> tuple:
    """(linear RGB, note): the plain colour TetVol puts behind the volumes, and why it is not the
    world's node colour where it cannot be (None when it is). TetVol renders a colour, not an
    environment: a Background colour or strength fed by other nodes (a texture, a sky) gives way to
    the world's own Color, and the note says so."""
    if world is None:
        return (0.0, 0.0, 0.0), None
    fallback = tuple(world.color)
    if not _uses_nodes(world):
        return fallback, None
    node = background_node(world)
    if node is None:
        return fallback, (f"world {world.name!r} has no Background node: TetVol shows the world's Color "
                          f"{_rgb(fallback)} behind the volumes")
    color, strength = node.inputs["Color"], node.inputs["Strength"]
    linked = [socket.name for socket in (color, strength) if socket.is_linked]
    if linked:
        verb = "comes" if len(linked) == 1 else "come"
        return fallback, (f"world {world.name!r}: the Background's {' and '.join(linked)} {verb} from other nodes, "
                          f"which TetVol does not evaluate: it shows the world's Color {_rgb(fallback)} behind the "
                          "volumes")
    return tuple(c * strength.default_value for c in color.default_value[:3]), None


def _uses_nodes(world) -> bool:
    """Whether the world's colour comes from its nodes (always from Blender 5.0, which deprecates
    ``World.use_nodes``)."""
    if world is None or world.node_tree is None:
        return False
    import bpy
    return bpy.app.version >= (5, 0, 0) or world.use_nodes


def _rgb(color) -> str:
    return "(" + ", ".join(f"{c:.3g}" for c in color) + ")"


def clear_state():
    LAST_STATS.clear()
    LAST_RANGE.clear()
    _LIGHT_CACHES.clear()
