# SPDX-License-Identifier: GPL-3.0-or-later
"""Lit smoke: single scattering from lights with volumetric shadows, noise-free.

A medium of extinction tau (its transfer function's) that scatters the fraction ``albedo`` of what
it stops, lit by lights of irradiance E_l arriving along the direction w_l, sends towards the eye,
per unit length,

    J(x) = albedo tau(x) sum_l E_l(x) T_l(x) p(w_l . w_o(x)),

T_l the transmittance from the light to x through every volume of the scene that absorbs, p the
Henyey–Greenstein phase function of anisotropy g (0: the same in every direction, > 0: forward, as
smoke in backlight glows) and w_o the direction from x to the eye. J is computed at every point of
the volume's mesh (the light cache: each T_l by the renderer's own watertight walk, read from a
shadow map whose columns walk the scene once per light, or one ray from the light to each point
where no map applies or the map bends too sharply there), is linear in each tet like an emission
field, and the
renderer integrates it exactly with the medium's extinction (:class:`tetvol.Emission` with values).
The world adds an ambient term, albedo tau(x) times the world's average radiance, unshadowed, as the
transfer function's colour.

Units are Blender's (Cycles'): a sun's strength is its irradiance (W/m^2); a point or spot light of
power P has the radiant intensity P / (4 pi) W/sr; an area light of power P emits the radiance
P / (pi A) from its front side. The lights' colours are mixed: the cache holds one value per point
(the luminance of J) and the light's hue is J's average, exact when the lights share a colour (a key
light of any colour with a world of another is exact: the world is apart). A light cache depends on
the eye only through the phase function: with g = 0 it holds for every camera.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from . import _core
from ._checks import finite
from .errors import CancelledError, InvalidArgumentError

#: Rec. 709 luminance weights of linear RGB (Blender's default scene-linear space).
LUMINANCE = np.array([0.2126, 0.7152, 0.0722])


def _vector(value, name: str, unit: bool = False) -> np.ndarray:
    try:
        v = np.array(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise InvalidArgumentError(f"{name}: expected three numbers, got {value!r}") from None
    if v.shape != (3,) or not np.isfinite(v).all():
        raise InvalidArgumentError(f"{name}: expected three finite numbers, got {value!r}")
    if unit:
        length = float(np.linalg.norm(v))
        if not length > 0:
            raise InvalidArgumentError(f"{name}: expected a direction (not zero), got {value!r}")
        v = v / length
    return v


def _colour(value, name: str) -> np.ndarray:
    c = _vector(value, name)
    if c.min() < 0:
        raise InvalidArgumentError(f"{name}: expected (r, g, b) >= 0, got {value!r}")
    return c


def _non_negative(value, name: str) -> float:
    v = finite(value, name)
    if v < 0:
        raise InvalidArgumentError(f"{name} must be >= 0, got {value!r}")
    return v


@dataclass(frozen=True)
class SunLight:
    """Parallel light travelling along ``direction`` (Blender: the sun object's -Z axis), of irradiance
    ``strength`` (W/m^2, Blender's Strength) times ``color``."""
    direction: tuple
    strength: float = 1.0
    color: tuple = (1.0, 1.0, 1.0)

    def __post_init__(self):
        object.__setattr__(self, "direction", tuple(_vector(self.direction, "sun direction", unit=True)))
        object.__setattr__(self, "strength", _non_negative(self.strength, "sun strength"))
        object.__setattr__(self, "color", tuple(_colour(self.color, "sun color")))


@dataclass(frozen=True)
class PointLight:
    """Light from ``position`` in every direction, of power ``power`` (W, Blender's Power: radiant
    intensity power / (4 pi)) times ``color``."""
    position: tuple
    power: float = 1000.0
    color: tuple = (1.0, 1.0, 1.0)

    def __post_init__(self):
        object.__setattr__(self, "position", tuple(_vector(self.position, "point light position")))
        object.__setattr__(self, "power", _non_negative(self.power, "point light power"))
        object.__setattr__(self, "color", tuple(_colour(self.color, "point light color")))


@dataclass(frozen=True)
class SpotLight:
    """A point light limited to a cone around ``direction``: ``spot_size`` its full angle (radians),
    ``blend`` (0 to 1) the share of the cone over which it fades out (Blender's Spot Size and Blend)."""
    position: tuple
    direction: tuple
    power: float = 1000.0
    color: tuple = (1.0, 1.0, 1.0)
    spot_size: float = math.radians(45.0)
    blend: float = 0.15

    def __post_init__(self):
        object.__setattr__(self, "position", tuple(_vector(self.position, "spot light position")))
        object.__setattr__(self, "direction", tuple(_vector(self.direction, "spot light direction", unit=True)))
        object.__setattr__(self, "power", _non_negative(self.power, "spot light power"))
        object.__setattr__(self, "color", tuple(_colour(self.color, "spot light color")))
        size = finite(self.spot_size, "spot size")
        if not 0 < size <= math.pi:
            raise InvalidArgumentError(f"spot size must be in (0, pi] radians, got {self.spot_size!r}")
        blend = finite(self.blend, "spot blend")
        if not 0 <= blend <= 1:
            raise InvalidArgumentError(f"spot blend must be in [0, 1], got {self.blend!r}")
        object.__setattr__(self, "spot_size", size)
        object.__setattr__(self, "blend", blend)


@dataclass(frozen=True)
class AreaLight:
    """A rectangle of ``size_x`` by ``size_y`` centred at ``position`` in the plane of the unit axes
    ``axis_x`` and ``axis_y``, shining from its front (along -(axis_x x axis_y), Blender's -Z), of
    power ``power`` (W) times ``color``; sampled at ``samples`` x ``samples`` points."""
    position: tuple
    axis_x: tuple = (1.0, 0.0, 0.0)
    axis_y: tuple = (0.0, 1.0, 0.0)
    size_x: float = 1.0
    size_y: float = 1.0
    power: float = 1000.0
    color: tuple = (1.0, 1.0, 1.0)
    samples: int = 3

    def __post_init__(self):
        object.__setattr__(self, "position", tuple(_vector(self.position, "area light position")))
        ax = _vector(self.axis_x, "area light axis_x", unit=True)
        ay = _vector(self.axis_y, "area light axis_y", unit=True)
        if abs(float(ax @ ay)) > 1e-6:
            raise InvalidArgumentError("area light: axis_x and axis_y must be perpendicular")
        object.__setattr__(self, "axis_x", tuple(ax))
        object.__setattr__(self, "axis_y", tuple(ay))
        for name in ("size_x", "size_y"):
            v = finite(getattr(self, name), f"area light {name}")
            if not v > 0:
                raise InvalidArgumentError(f"area light {name} must be > 0, got {getattr(self, name)!r}")
            object.__setattr__(self, name, v)
        object.__setattr__(self, "power", _non_negative(self.power, "area light power"))
        object.__setattr__(self, "color", tuple(_colour(self.color, "area light color")))
        if not isinstance(self.samples, (int, np.integer)) or not 1 <= self.samples <= 16:
            raise InvalidArgumentError(f"area light samples must be an integer in [1, 16], got {self.samples!r}")


LIGHTS = (SunLight, PointLight, SpotLight, AreaLight)


def henyey_greenstein(cos_theta, g: float) -> np.ndarray:
    """The Henyey–Greenstein phase function (per steradian, integrating to 1 over the sphere) at the
    cosine of the angle between the light's direction of travel and the scattered direction."""
    c = np.asarray(cos_theta, dtype=np.float64)
    denominator = np.maximum(1.0 + g * g - 2.0 * g * c, 1e-12) ** 1.5
    return (1.0 - g * g) / (4.0 * math.pi * denominator)


def _smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


@dataclass
class _Emitter:
    """One emitter's light at the points: ``origin`` (None for a sun, whose rays start beyond the
    scene), the irradiance before colour and transmittance (n,) and its ``color``, and the direction of
    travel at each point (:meth:`travel`, computed when asked: the phase function needs it where
    g != 0, and a sun's is one direction)."""
    origin: np.ndarray | None
    irradiance: np.ndarray
    color: np.ndarray
    direction: np.ndarray | None = None     # a sun's direction of travel (the same at every point)
    _offset: np.ndarray | None = None       # points - origin
    _distance: np.ndarray | None = None

    def travel(self, n: int) -> np.ndarray:
        if self.direction is not None:
            return np.broadcast_to(self.direction, (n, 3))
        return self._offset / np.maximum(self._distance, 1e-30)[:, None]


def _emitters(light, points: np.ndarray, nearest: float = 1e-30):
    """The light's emitters (:class:`_Emitter`): one for a sun, point or spot, samples^2 for an area
    light. A point nearer an emitter than ``nearest`` gets the irradiance at that distance (a light on
    a mesh vertex would give it an infinite one)."""
    color = np.array(light.color)
    if isinstance(light, SunLight):
        yield _Emitter(None, np.broadcast_to(np.float64(light.strength), (len(points),)), color,
                       direction=np.array(light.direction))
        return

    def towards(origin):
        offset = points - origin
        return offset, np.sqrt(np.einsum("ij,ij->i", offset, offset))

    if isinstance(light, (PointLight, SpotLight)):
        origin = np.array(light.position)
        offset, distance = towards(origin)
        irradiance = (light.power / (4.0 * math.pi)) / np.maximum(distance, nearest) ** 2
        if isinstance(light, SpotLight):
            half = math.cos(0.5 * light.spot_size)
            t = (offset @ np.array(light.direction)) / np.maximum(distance, 1e-30)
            smooth = (1.0 - half) * light.blend
            fade = (t > half).astype(np.float64) if smooth <= 0 else _smoothstep((t - half) / smooth)
            irradiance = irradiance * fade
        yield _Emitter(origin, irradiance, color, _offset=offset, _distance=distance)
        return
    # Area light: stratified sample points, each a patch of area A / n^2 of radiance P / (pi A), one-sided.
    n = light.samples
    ax, ay = np.array(light.axis_x), np.array(light.axis_y)
    front = -np.cross(ax, ay)
    for i in range(n):
        for j in range(n):
            u = ((i + 0.5) / n - 0.5) * light.size_x
            v = ((j + 0.5) / n - 0.5) * light.size_y
            origin = np.array(light.position) + u * ax + v * ay
            offset, distance = towards(origin)
            cos_emit = np.maximum((offset @ front) / np.maximum(distance, 1e-30), 0.0)
            irradiance = light.power / (math.pi * n * n) * cos_emit / np.maximum(distance, nearest) ** 2
            yield _Emitter(origin, irradiance, color, _offset=offset, _distance=distance)


def _scene_reach(scene) -> tuple:
    """(centre, radius) of a sphere holding every volume of the scene (world space)."""
    corners = _scene_corners(scene)
    centre = 0.5 * (corners.min(axis=0) + corners.max(axis=0))
    return centre, float(np.linalg.norm(corners - centre, axis=1).max())


def transmittance(scene, origins, ends, *, threads: int = 0, early_termination: float | None = 0.999,
                  mode: str = "preint", progress=None, cancel=None) -> np.ndarray:
    """The transmittance of the scene along each segment from ``origins[i]`` to ``ends[i]`` ((n, 3)
    arrays, world space): every volume that absorbs on the way counts (isosurfaces are opaque), by
    the renderer's own walk (one ray per segment, in lanes of the frame's tiles). Rays stop once
    nearly opaque (``early_termination``; None: never). ``progress(fraction)`` and ``cancel() ->
    bool`` are called on this thread while the rays are traced; a cancel raises
    :class:`tetvol.errors.CancelledError`."""
    from .scene import Scene
    if not isinstance(scene, Scene):
        raise InvalidArgumentError(f"transmittance: expected a Scene, got {type(scene).__name__}")
    a = np.ascontiguousarray(origins, dtype=np.float64)
    b = np.ascontiguousarray(ends, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3 or a.shape != b.shape:
        raise InvalidArgumentError(f"transmittance: origins and ends must be (n, 3) arrays of one shape, got "
                                   f"{a.shape} and {b.shape}")
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        raise InvalidArgumentError("transmittance: origins and ends must be finite")
    n = len(a)
    if n == 0:
        return np.ones(0)
    # Rows of 1024 rays (the frame's tiles keep neighbouring rays together); the last row is padded
    # with copies of the last ray.
    width = min(n, 1024)
    height = -(-n // width)
    rays = np.empty((width * height, 6))
    rays[:n, :3] = a
    rays[:n, 3:] = b - a
    rays[n:] = rays[n - 1]
    settings = _core.FrameSettings()
    settings.mode = mode
    settings.threads = threads
    settings.early_termination = early_termination
    camera = {"projection": "rays", "near": 0.0, "far": 1e300, "rays": rays}   # each ray ends at its segment's end

    def poll(fraction, _tiles, _rgba, _depth):
        if progress is not None:
            progress(fraction)
        return bool(cancel()) if cancel is not None else False

    rgba, _, stats = _core.render(scene._native, camera, width, height, settings, poll)
    if stats["cancelled"]:
        raise CancelledError("light cache cancelled")
    alpha = np.asarray(rgba).reshape(-1, 4)[:n, 3].astype(np.float64)
    return np.clip(1.0 - alpha, 0.0, 1.0)


def _scene_corners(scene) -> np.ndarray:
    """The world corners of every volume's bounding box, (8 n, 3)."""
    corners = []
    for v in scene.volumes:
        report = v.mesh.report
        lo, hi = np.array(report.bounds_min), np.array(report.bounds_max)
        box = np.array([np.where([(k >> a) & 1 for a in range(3)], hi, lo) for k in range(8)])
        m = np.asarray(v.transform)
        corners.append(box @ m[:3, :3].T + m[:3, 3])
    return np.concatenate(corners) if corners else np.zeros((0, 3))


def _scene_spacing(scene, sample: int = 4096, volumes: int = 64) -> float:
    """The length a shadow map of the scene resolves: the median edge of a sample of each volume's
    tets in world units (the first ``volumes`` volumes: a scene of many instances repeats a few
    meshes), the smallest over them."""
    rng = np.random.default_rng(0)
    spacing = math.inf
    for v in scene.volumes[:volumes]:
        tets = v.mesh.tets
        if len(tets) == 0:
            continue
        pick = tets[rng.integers(0, len(tets), min(sample, len(tets)))]
        points = v.mesh.points[pick] @ np.asarray(v.transform)[:3, :3].T
        edges = np.concatenate([points[:, i] - points[:, j] for i, j in ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))])
        spacing = min(spacing, float(np.median(np.linalg.norm(edges, axis=1))))
    return spacing


def _basis(w: np.ndarray) -> tuple:
    """Two unit vectors perpendicular to the unit w and to each other."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(w[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(w, helper)
    u /= np.linalg.norm(u)
    return u, np.cross(w, u)


#: A shadow map's columns start a little off the spacing's multiples (the golden ratio's fraction of
#: it): a sun along a grid axis would otherwise send columns along the faces of the grid's tets.
_COLUMN_OFFSET = 0.381966

#: The most samples (columns x depths) a shadow map holds: 128 MB of float32 optical depths. Past it
#: the map's spacing grows to fit.
MAX_SHADOW_MAP_SAMPLES = 32 * 1024 * 1024

#: A point light whose view of the scene is wider than this (the tangent of the half angle from the
#: map's axis to a box corner) keeps one ray per point: a map in one plane would be stretched too far.
_WIDEST_MAP = 2.0


@dataclass
class ShadowMap:
    """The optical depth from one light through a scene, on a grid of (column, column, depth) laid
    across its beam: parallel columns for a sun, columns fanning out from a point light. A world
    point's grid coordinates are (axes (x - origin) - lo) / step, a point light's u and v divided by
    w first; points read it by :meth:`transmittance`."""
    depth: np.ndarray          # (nu, nv, samples) float32 optical depths
    origin: np.ndarray         # a point light's position; a sun's map: the world's origin
    axes: np.ndarray           # (3, 3): u, v, w (w: along the light's travel)
    lo: np.ndarray             # the grid's first (u, v) coordinate, and its first depth
    step: np.ndarray           # spacing of (u, v) and of the depths
    point: bool                # columns from a point (u, v are then slopes: offsets per unit depth)
    rays: int
    steps: int
    seconds: float

    def transmittance(self, x: np.ndarray, threads: int = 0) -> tuple:
        """(transmittance, bend) at world points x (n, 3): exp(-optical depth) trilinear in the grid
        (across the columns around a point, those that pass through the medium at its depth), and
        the largest second difference of the grid's transmittances along any axis at the corners of
        the point's cell: where the interpolation may be off (a shadow's edge, detail finer than the
        map). Off the grid: 1 and 0. The core's rule (render/shadow_map.h)."""
        points = np.ascontiguousarray(x, dtype=np.float64)
        return _core.sample_shadow_map(np.ascontiguousarray(self.depth, dtype=np.float32), self.origin,
                                       np.ascontiguousarray(self.axes), self.lo, self.step, self.point, points,
                                       threads)


def shadow_map(scene, light_origin, travel, spacing: float | None = None, *, threads: int = 0,
               early_termination: float | None = 0.9999, mode: str = "preint", progress=None,
               cancel=None) -> ShadowMap | None:
    """The shadow map of ``scene`` for a sun travelling along ``travel`` (``light_origin`` None) or
    a point light at ``light_origin`` (``travel``: the map's axis, from the light towards the
    scene). Its columns and depths are ``spacing`` apart (None: the scene's median tet edge; a
    point light's columns are that far apart halfway through the scene's depth), more where the
    map would exceed MAX_SHADOW_MAP_SAMPLES. None where a map does not apply: a point light inside
    the scene's box or seeing it wider than the map covers. Each column is one ray of the renderer's
    walk through every volume, recording the optical depth at each depth
    (``_core.depth_profiles``); a column stops once its transmittance falls below 1 -
    ``early_termination`` and holds that optical depth beyond (the default's transmittances are then
    at most 1e-4 too high past it: a dense cloud's far side costs no steps). Progress and cancel as
    :func:`transmittance` takes them."""
    start = time.perf_counter()
    corners = _scene_corners(scene)
    if len(corners) == 0:
        return None
    h = _scene_spacing(scene) if spacing is None else float(spacing)
    if not (h > 0 and math.isfinite(h)):
        return None
    w = np.asarray(travel, dtype=np.float64)
    w = w / np.linalg.norm(w)
    u, v = _basis(w)
    axes = np.array([u, v, w])
    point = light_origin is not None
    if point:
        origin = np.asarray(light_origin, dtype=np.float64)
        local = (corners - origin) @ axes.T
        z = local[:, 2]
        if z.min() <= 1e-6 * (z.max() - z.min() + 1e-300):
            return None                                   # the light is inside the box, or beside it
        uv = local[:, :2] / z[:, None]
        if np.abs(uv).max() > _WIDEST_MAP:
            return None
        z0, z1 = max(z.min() - h, 0.5 * z.min()), z.max() + h
        z_mid = 0.5 * (z.min() + z.max())
        du = h / z_mid                                    # h apart at the scene's middle
    else:
        local = corners @ axes.T
        uv, z = local[:, :2], local[:, 2]
        origin = np.zeros(3)
        z0, z1 = z.min() - h, z.max() + h
        du = h
    uv_lo, uv_hi = uv.min(axis=0) - du * (1.0 + _COLUMN_OFFSET), uv.max(axis=0) + du
    counts = np.ceil((uv_hi - uv_lo) / du).astype(np.int64) + 1
    samples = int(math.ceil((z1 - z0) / h)) + 1
    total = float(counts.prod()) * samples
    if total > MAX_SHADOW_MAP_SAMPLES:                     # coarser, to fit
        grow = (total / MAX_SHADOW_MAP_SAMPLES) ** (1.0 / 3.0) * 1.01
        h *= grow
        du *= grow
        counts = np.ceil((uv_hi - uv_lo) / du).astype(np.int64) + 1
        samples = max(2, int(math.ceil((z1 - z0) / h)) + 1)
    iu, iv = np.meshgrid(np.arange(counts[0]), np.arange(counts[1]), indexing="ij")
    cu = uv_lo[0] + du * iu.reshape(-1)
    cv = uv_lo[1] + du * iv.reshape(-1)
    if point:
        direction = w + cu[:, None] * u + cv[:, None] * v      # per unit depth
        starts = origin + z0 * direction
        vectors = (z1 - z0) * direction
    else:
        starts = cu[:, None] * u + cv[:, None] * v + z0 * w
        vectors = np.broadcast_to((z1 - z0) * w, starts.shape)
    rays = np.ascontiguousarray(np.hstack([starts, vectors]))
    settings = _core.FrameSettings()
    settings.mode = mode
    settings.threads = threads
    settings.early_termination = early_termination

    def poll(fraction):
        if progress is not None:
            progress(fraction)
        return bool(cancel()) if cancel is not None else False

    depth, stats = _core.depth_profiles(scene._native, rays, samples, settings, poll)
    if stats["cancelled"]:
        raise CancelledError("light cache cancelled")
    step = np.array([du, du, (z1 - z0) / (samples - 1)])
    return ShadowMap(np.asarray(depth).reshape(counts[0], counts[1], samples), origin, axes,
                     np.array([uv_lo[0], uv_lo[1], z0]), step, point, len(rays), int(stats["tet_steps"]),
                     time.perf_counter() - start)


def _ray_ends(mesh, matrix, which: np.ndarray) -> np.ndarray:
    """Where the light rays of the points ``which`` (indices) end (world space): a hundredth of the
    way from each point towards the centre of a tet holding it, so that a point on the boundary gets
    the light just inside the medium (the value its tets interpolate), not that of a ray grazing the
    boundary in a face's plane (a sun along a grid axis)."""
    tet = mesh._native.first_tets_of(np.asarray(which, dtype=np.int64))   # (a point no tet uses: -1)
    points = mesh.points[which]
    used = tet >= 0
    points[used] += 0.01 * (mesh.points[mesh.tets[tet[used]]].mean(axis=1) - points[used])
    return points @ matrix[:3, :3].T + matrix[:3, 3]


def _shadows_key(shadows) -> tuple | None:
    """What a shadowing scene's transmittances depend on: its volumes' meshes, fields, extinctions,
    isosurfaces and placements (a new Scene of the same volumes has the same key)."""
    if shadows is None:
        return None
    return tuple((id(v.mesh._native), v.field, v.tf.points.tobytes() if v.tf is not None else b"",
                  repr(v.isosurfaces), np.asarray(v.transform).tobytes()) for v in shadows.volumes)


@dataclass
class LitMedium:
    """A volume's lit look: render its mesh with ``tf`` (the medium's extinction; colour: the world's
    ambient light it scatters) and ``emission`` (the light it scatters from the lights; None where
    none reaches it), as :meth:`tetvol.Scene.add` takes them."""
    tf: object
    emission: object
    light: np.ndarray = field(repr=False)      # per point: the scattered light's luminance per unit length
    color: tuple = (0.0, 0.0, 0.0)             # its hue (luminance 1)
    seconds: float = 0.0
    rays: int = 0                              # the rays this call cast (0 where it reused a cache)
    # What the transmittances depend on, and the transmittances themselves (per emitter, over the
    # points that scatter): passed back as `cache`, they serve a new eye or albedo without new rays.
    _key: tuple = field(default=(), repr=False)
    _transmittances: list = field(default_factory=list, repr=False)
    _ends: tuple = field(default=(), repr=False)   # (which points scatter, where their rays end)


def single_scattering(mesh, tf, lights=(), eye=(0.0, 0.0, 0.0), *, field: str | None = None, transform=None,
                      albedo=(0.8, 0.8, 0.8), anisotropy: float = 0.0, ambient=(0.0, 0.0, 0.0), shadows=None,
                      threads: int = 0, cache: LitMedium | None = None, shadow_maps: bool = True,
                      shadow_tolerance: float = 0.3, progress=None, cancel=None) -> LitMedium:
    """The light cache of one volume: ``mesh`` showing ``field`` with the extinction of ``tf``, placed
    by ``transform``, lit by ``lights`` (:class:`SunLight`, :class:`PointLight`, :class:`SpotLight`,
    :class:`AreaLight`) and the world's average radiance ``ambient``, seen from ``eye`` (for the phase
    function). ``albedo`` (r, g, b in [0, 1]) is the share of the light the medium stops that it
    scatters (Cycles' Principled Volume: Color), ``anisotropy`` the phase function's g in (-1, 1).
    ``shadows``: the scene whose volumes cast shadows (None: the volume alone). ``cache``: an earlier
    result for the same mesh, field, tf, lights, transform and shadows (a scene of the same volumes), whose
    transmittances are reused (a camera move, a new albedo, anisotropy or ambient cast no rays; anything
    else casts them anew). ``shadow_maps``: each light's transmittances read from a shadow map
    (:func:`shadow_map`: one ray per column of a grid across the light's beam, the scene's median
    tet edge apart) where one applies (a sun; a point, spot or area light outside the scene's box),
    and a ray of its own for each point where the map's transmittances bend by more than
    ``shadow_tolerance`` (the largest second difference at its cell's corners; 0: every point its
    own ray, inf: none); else one ray per point and light (False: always). ``progress(fraction)`` and ``cancel() ->
    bool``, as :func:`transmittance` takes them, over all the lights. See the module's description
    for the model."""
    from .mesh import TetMesh
    from .scene import Scene
    from .emission import Emission
    from .transfer import TransferFunction
    start = time.perf_counter()
    if not isinstance(mesh, TetMesh):
        raise InvalidArgumentError(f"single_scattering: mesh must be a TetMesh, got {type(mesh).__name__}")
    if not isinstance(tf, TransferFunction):
        raise InvalidArgumentError(f"single_scattering: tf must be a TransferFunction, got {type(tf).__name__}")
    lights = tuple(lights)
    for index, light in enumerate(lights):
        if not isinstance(light, LIGHTS):
            raise InvalidArgumentError(f"single_scattering: light {index} must be a SunLight, PointLight, SpotLight "
                                       f"or AreaLight, got {type(light).__name__}")
    colour = _colour(albedo, "albedo")
    if colour.max() > 1:
        raise InvalidArgumentError(f"albedo must be in [0, 1] per channel, got {albedo!r}")
    g = finite(anisotropy, "anisotropy")
    if not -1 < g < 1:
        raise InvalidArgumentError(f"anisotropy must be in (-1, 1), got {anisotropy!r}")
    world = _colour(ambient, "ambient")
    eye = _vector(eye, "eye")
    field = mesh.resolve_field(field)
    if field in mesh.cell_field_names:
        raise InvalidArgumentError(f"single_scattering: field {field!r} is a cell field; the light cache needs a "
                                   "point field (the light each point scatters), so render it with its own glow")
    matrix = np.eye(4) if transform is None else np.asarray(transform, dtype=np.float64)
    try:
        tolerance = float(shadow_tolerance)
    except (TypeError, ValueError):
        tolerance = math.nan
    if not tolerance >= 0:    # inf is allowed: no point takes its own ray
        raise InvalidArgumentError(f"shadow_tolerance must be a number >= 0, got {shadow_tolerance!r}")
    key = (id(mesh._native), field, tf.points.tobytes(), lights, matrix.tobytes(), _shadows_key(shadows),
           bool(shadow_maps), tolerance)
    if shadows is None:
        shadows = Scene()
        shadows.add(mesh, field=field, tf=tf, transform=matrix)
    elif not isinstance(shadows, Scene):
        raise InvalidArgumentError(f"single_scattering: shadows must be a Scene or None, got {type(shadows).__name__}")


    reuse = cache._transmittances if isinstance(cache, LitMedium) and cache._key == key else None
    kept = []
    extinction = np.interp(mesh.field_values(field), tf.points[:, 0], tf.points[:, 4])   # (tf.evaluate's 4th channel)
    if reuse is not None:
        lit, where = cache._ends
    else:
        lit = extinction > 0          # points of no extinction scatter nothing: no rays for them
        where = mesh.points[lit] @ matrix[:3, :3].T + matrix[:3, 3]
    lit_index = np.flatnonzero(lit)
    toward_eye = None
    if g != 0:                                           # (the phase function is constant at g = 0)
        toward_eye = eye - where
        toward_eye /= np.maximum(np.linalg.norm(toward_eye, axis=1), 1e-30)[:, None]
    # What the points scatter, summed over the emitters without an (n, 3) array per light: each
    # point's luminance factor (colour . albedo-weighted luminance) and the colours' total over tau.
    seen = colour * LUMINANCE
    tau = extinction[lit]
    scattered = np.zeros(len(where))     # per point: sum of weight x (the light's colour . seen)
    total = np.zeros(3)                  # albedo-free: sum of (tau . weight) x the light's colour
    rays = 0
    centre, radius = _scene_reach(shadows) if len(shadows) else (np.zeros(3), 0.0)
    # A hundredth of the mesh's spacing: nearer a light than that, a point gets the light there.
    spacing = _scene_spacing(shadows) if len(shadows) else math.inf   # (the shadow maps' too)
    nearest = 0.01 * spacing if math.isfinite(spacing) and spacing > 0 else 1e-30
    emitters = (e for light in lights for e in _emitters(light, where, nearest))   # one at a time: an area light has many
    count = sum(light.samples ** 2 if isinstance(light, AreaLight) else 1 for light in lights)
    for index, emitter in enumerate(emitters):
        if cancel is not None and cancel():   # (a light's rays poll it too, while they are traced)
            raise CancelledError("light cache cancelled")
        part = (lambda f, i=index: progress((i + f) / count)) if progress is not None else None
        origin, irradiance = emitter.origin, emitter.irradiance
        reaching = irradiance > 0
        if reuse is not None:
            t = reuse[index]
        else:
            t = np.ones(len(where), dtype=np.float32)
            if reaching.any():
                light_map = None
                if shadow_maps and len(shadows):
                    axis = emitter.direction if origin is None else centre - origin
                    if np.linalg.norm(axis) > 0:
                        light_map = shadow_map(shadows, origin, axis, spacing, threads=threads, progress=part,
                                               cancel=cancel)
                if light_map is not None:
                    # Where the map bends more than the tolerance around a point (a shadow's edge, the medium's
                    # side seen by columns that miss it, detail finer than the map), the point takes its own ray.
                    if reaching.all():    # (a sun's light reaches every point: no copies of them)
                        t, bend = light_map.transmittance(where, threads)
                        own = np.flatnonzero(bend > tolerance)
                    else:
                        t[reaching], bend = light_map.transmittance(where[reaching], threads)
                        own = np.flatnonzero(reaching)[bend > tolerance]
                    rays += light_map.rays
                else:
                    own = np.flatnonzero(reaching)
                if len(own):
                    ends = _ray_ends(mesh, matrix, lit_index[own])
                    if origin is None:    # a sun: from beyond the scene, back along its direction of travel
                        reach = np.linalg.norm(ends - centre, axis=1) + radius + 1e-3 * max(radius, 1e-30)
                        starts = ends - emitter.direction * reach[:, None]
                    else:
                        starts = np.broadcast_to(origin, ends.shape)
                    t[own] = transmittance(shadows, starts, ends, threads=threads,
                                           progress=part if light_map is None else None, cancel=cancel)
                    rays += len(own)
        kept.append(t)
        if reaching.any():
            weight = irradiance * t
            if g == 0:                                  # the same in every direction
                weight = weight * (1.0 / (4.0 * math.pi))
            else:
                cosine = (toward_eye @ emitter.direction if origin is None
                          else np.einsum("ij,ij->i", emitter.travel(len(where)), toward_eye))
                weight = weight * henyey_greenstein(cosine, g)
            scattered += weight * float(emitter.color @ seen)
            total += float(tau @ weight) * emitter.color
    # What each point sends per unit length, albedo x tau x scattered: its luminance, and the sum's colour.
    luminance = np.zeros(mesh.num_points)
    luminance[lit] = tau * scattered
    total = colour * total
    hue = total / max(float(total @ LUMINANCE), 1e-300) if total.max() > 0 else np.zeros(3)
    tf_points = tf.points.copy()
    tf_points[:, 1:4] = colour * world                     # the world's light, scattered: albedo x ambient
    lit_tf = TransferFunction(tf_points)
    top = float(luminance.max()) if len(luminance) else 0.0
    emission = None
    if top > 0:
        emission = Emission("scattered light", [(0.0, 0.0, 0.0, 0.0), (top, *(hue * top))], values=luminance)
    return LitMedium(lit_tf, emission, luminance, tuple(hue), time.perf_counter() - start, rays, key, kept,
                     (lit, where))
