# SPDX-License-Identifier: GPL-3.0-or-later
"""Scenes: volumes placed in the world, their isosurfaces, and the shading of isosurface hits."""
from __future__ import annotations

import dataclasses
import math
import os

import numpy as np

from ._checks import real_array
from .errors import InvalidArgumentError, TetvolError


def _finite(value, name: str) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InvalidArgumentError(f"{name}: expected a number, got {value!r}") from None
    if not math.isfinite(x):
        raise InvalidArgumentError(f"{name}: expected a finite number, got {x}")
    return x


def _color(value, name: str) -> tuple:
    try:
        rgb = tuple(float(c) for c in value)
    except (TypeError, ValueError):
        raise InvalidArgumentError(f"{name}: expected (r, g, b), got {value!r}") from None
    if len(rgb) != 3 or not all(math.isfinite(c) and c >= 0 for c in rgb):
        raise InvalidArgumentError(f"{name}: expected three finite numbers >= 0, got {value!r}")
    return rgb


@dataclasses.dataclass(frozen=True)
class Isosurface:
    """The surface where the field equals ``value``, drawn with ``color`` and ``opacity`` (0 to 1)."""

    value: float
    color: tuple = (1.0, 1.0, 1.0)
    opacity: float = 1.0

    def __post_init__(self):
        object.__setattr__(self, "value", _finite(self.value, "isosurface value"))
        object.__setattr__(self, "color", _color(self.color, "isosurface color"))
        opacity = _finite(self.opacity, "isosurface opacity")
        if not 0.0 <= opacity <= 1.0:
            raise InvalidArgumentError(f"isosurface opacity must be in [0, 1], got {opacity}")
        object.__setattr__(self, "opacity", opacity)


@dataclasses.dataclass(frozen=True)
class DirectionalLight:
    """A light infinitely far away; ``direction`` is where its light travels (a sun's -Z axis in Blender)."""

    direction: tuple
    color: tuple = (1.0, 1.0, 1.0)
    intensity: float = 1.0

    def __post_init__(self):
        try:
            d = np.asarray(self.direction, dtype=np.float64)
        except (TypeError, ValueError):
            raise InvalidArgumentError(f"light direction: expected 3 numbers, got {self.direction!r}") from None
        if d.shape != (3,) or not np.all(np.isfinite(d)) or not np.linalg.norm(d) > 0:
            raise InvalidArgumentError(f"light direction: expected a non-zero finite 3-vector, got {self.direction!r}")
        object.__setattr__(self, "direction", tuple(float(x) for x in d / np.linalg.norm(d)))
        object.__setattr__(self, "color", _color(self.color, "light color"))
        intensity = _finite(self.intensity, "light intensity")
        if intensity < 0:
            raise InvalidArgumentError(f"light intensity must be >= 0, got {intensity}")
        object.__setattr__(self, "intensity", intensity)


@dataclasses.dataclass(frozen=True)
class Shading:
    """Two-sided Blinn–Phong: colour * (ambient + diffuse * N.L) + specular * (N.H)^shininess.

    With no lights the light is a headlight at the eye.
    """

    ambient: float = 0.2
    diffuse: float = 0.7
    specular: float = 0.3
    shininess: float = 32.0
    lights: tuple = ()

    def __post_init__(self):
        for name in ("ambient", "diffuse", "specular", "shininess"):
            value = _finite(getattr(self, name), f"shading {name}")
            if value < 0:
                raise InvalidArgumentError(f"shading {name} must be >= 0, got {value}")
            object.__setattr__(self, name, value)
        lights = tuple(self.lights)
        for light in lights:
            if not isinstance(light, DirectionalLight):
                raise InvalidArgumentError(f"shading lights must be DirectionalLight objects, got {light!r}")
        if len(lights) > 8:
            raise InvalidArgumentError(f"at most 8 directional lights, got {len(lights)}")
        object.__setattr__(self, "lights", lights)

    def native(self) -> tuple:
        params = {"ambient": self.ambient, "diffuse": self.diffuse, "specular": self.specular,
                  "shininess": self.shininess}
        lights = np.zeros((len(self.lights), 6), dtype=np.float32)
        for i, light in enumerate(self.lights):
            lights[i, :3] = -np.asarray(light.direction)
            lights[i, 3:] = np.asarray(light.color) * light.intensity
        return params, lights


def colormap_for(mesh, field: str, name: str, range=None, percentiles=None):
    """The transfer function a colormap name gives ``field`` of ``mesh`` with nothing else said: the
    colormap over ``range`` (default: the field's finite range, or those ``percentiles`` of its
    values), opacity rising linearly across it to
    an extinction of 3 over the mesh's bounding-box diagonal (a ray across the whole mesh through its
    densest values keeps about 5 % of the light behind it)."""
    from .transfer import TransferFunction
    report = mesh.report
    diagonal = float(np.linalg.norm(np.subtract(report.bounds_max, report.bounds_min)))
    density = 3.0 / diagonal if diagonal > 0 else 1.0
    if range is not None:
        return TransferFunction.from_colormap(name, range, density=density)
    return TransferFunction.from_colormap(name, values=mesh.field_values(field), percentiles=percentiles,
                                          density=density)


@dataclasses.dataclass(frozen=True)
class SceneVolume:
    """One volume of a :class:`Scene`: ``mesh`` (shared, in its own frame) showing ``field`` through
    ``tf`` and ``isosurfaces``, placed in the world by ``transform`` (4x4, object to world)."""

    mesh: object
    field: str
    tf: object
    isosurfaces: tuple
    transform: np.ndarray
    emission: object = None


def isosurface_arrays(isosurfaces) -> tuple:
    """(values (n,), colour and opacity (n, 4)) of a sequence of :class:`Isosurface`."""
    if isinstance(isosurfaces, Isosurface):
        isosurfaces = (isosurfaces,)
    try:
        items = list(isosurfaces)
    except TypeError:
        raise InvalidArgumentError(f"isosurfaces: expected a sequence of Isosurface, got {isosurfaces!r}") from None
    for iso in items:
        if not isinstance(iso, Isosurface):
            raise InvalidArgumentError(f"isosurfaces must be Isosurface objects, got {iso!r}")
    values = np.array([iso.value for iso in items], dtype=np.float64)
    rgba = np.array([[*iso.color, iso.opacity] for iso in items], dtype=np.float64).reshape(len(items), 4)
    return tuple(items), values, rgba


class Scene:
    """Volumes rendered together.

    Each :meth:`add` places a mesh in the world with an object-to-world matrix; the mesh stays in
    its own frame and is shared, so one mesh added twice is two volumes and one copy of the data.
    Rays, not points, are transformed, and extinction is per world unit: a volume scaled up is
    optically thicker. Where volumes overlap they are overlapping media (their extinctions and
    emissions add), and the isosurfaces of all volumes are composited in depth order. Render with
    :func:`tetvol.render`.
    """

    def __init__(self):
        from . import _core
        self._native = _core.Scene()
        # Runs of volumes added together: (first index, mesh, field, tf, isosurfaces, transforms
        # (count, 4, 4), emission). One run per add or add_instances call, so a scene of a million
        # instances holds a few arrays, not a million records.
        self._runs = []
        self._count = 0

    def _media(self, mesh, field, tf, isosurfaces, emission) -> tuple:
        """The checked parts a volume's instances share: (field, tf (a colormap name made a
        TransferFunction), isosurfaces, their arrays, tf points, emission field, emission points, the emission's
        values prepared for the mesh or None)."""
        from .emission import Emission
        from .mesh import TetMesh
        from .transfer import TransferFunction
        if not isinstance(mesh, TetMesh):
            raise InvalidArgumentError(f"scene volume: mesh must be a TetMesh, got {type(mesh).__name__}")
        if isinstance(tf, str):
            tf = colormap_for(mesh, mesh.resolve_field(field), tf)
        if tf is not None and not isinstance(tf, TransferFunction):
            raise InvalidArgumentError(f"scene volume: tf must be a TransferFunction, a colormap name or None, got "
                                       f"{type(tf).__name__}")
        if emission is not None and not isinstance(emission, Emission):
            raise InvalidArgumentError(f"scene volume: emission must be an Emission or None, got "
                                       f"{type(emission).__name__}")
        field = mesh.resolve_field(field)
        items, iso_values, iso_rgba = isosurface_arrays(isosurfaces)
        points = tf.points if tf is not None else np.zeros((0, 5))
        return (field, tf, items, iso_values, iso_rgba, np.ascontiguousarray(points, dtype=np.float64),
                emission.field if emission is not None else "",
                emission.native_points() if emission is not None else np.zeros((0, 5)),
                emission.prepared_for(mesh) if emission is not None else None)

    def add(self, mesh, field: str | None = None, tf=None, isosurfaces=(), transform=None, emission=None) -> int:
        """Adds ``mesh`` showing ``field`` (None: its first that varies) through ``tf`` (a
        :class:`~tetvol.TransferFunction`; a colormap name, which :func:`colormap_for` spans over
        the field's range; or None for isosurfaces only) and ``isosurfaces``, placed by
        ``transform``, a 4x4 affine object-to-world matrix (None: the identity); ``emission``
        (a :class:`~tetvol.Emission`): light from a second point field of the mesh. Returns the
        volume's index."""
        field, tf, items, iso_values, iso_rgba, points, emission_field, emission_points, emission_values = \
            self._media(mesh, field, tf, isosurfaces, emission)
        if transform is None:
            matrix = np.eye(4)
        else:
            matrix = real_array(transform, "scene volume transform", "a 4x4 matrix of numbers")
            if matrix.shape != (4, 4):
                raise InvalidArgumentError(f"scene volume transform: expected a 4x4 matrix, got shape {matrix.shape}")
        index = self._native.add(mesh._native, field, points, iso_values, iso_rgba, np.ascontiguousarray(matrix),
                                 emission_field, emission_points, emission_values)
        self._append_run(index, mesh, field, tf, items, matrix[None], emission)
        return index

    def add_instances(self, mesh, transforms, field: str | None = None, tf=None, isosurfaces=(),
                      emission=None) -> range:
        """Adds one volume many times (a particle-like scene, an array of copies), placed by each of
        ``transforms``, an (n, 4, 4) stack of object-to-world matrices; the rest as for :meth:`add`,
        shared by all. The same as n calls of :meth:`add`, in one step (a million instances in about
        a second). Returns the range of the new volumes' indices; a bad matrix is named by its
        position, and then none is added."""
        field, tf, items, iso_values, iso_rgba, points, emission_field, emission_points, emission_values = \
            self._media(mesh, field, tf, isosurfaces, emission)
        matrices = real_array(transforms, "scene instances: transforms", "an (n, 4, 4) array of numbers")
        if matrices.ndim != 3 or matrices.shape[1:] != (4, 4):
            raise InvalidArgumentError(f"scene instances: transforms must have shape (n, 4, 4), got {matrices.shape}")
        matrices = np.ascontiguousarray(matrices)
        first = self._native.add_instances(mesh._native, field, points, iso_values, iso_rgba, matrices,
                                           emission_field, emission_points, emission_values)
        self._append_run(first, mesh, field, tf, items, matrices, emission)
        return range(first, first + len(matrices))

    def _append_run(self, first, mesh, field, tf, items, matrices, emission) -> None:
        matrices.setflags(write=False)
        self._runs.append((first, mesh, field, tf, items, matrices, emission))
        self._count = first + len(matrices)

    @property
    def meshes(self) -> list:
        """The distinct meshes of the scene's volumes, in the order they were first added."""
        return list({id(run[1]): run[1] for run in self._runs}.values())

    def volume(self, index: int) -> SceneVolume:
        """The volume with this index (as :meth:`add` returned it)."""
        if not isinstance(index, (int, np.integer)) or not 0 <= index < self._count:
            raise InvalidArgumentError(f"scene volume index must be in [0, {self._count}), got {index!r}")
        firsts = [run[0] for run in self._runs]
        first, mesh, field, tf, items, matrices, emission = self._runs[int(np.searchsorted(firsts, index, "right")) - 1]
        return SceneVolume(mesh, field, tf, items, matrices[index - first], emission)

    @classmethod
    def from_json(cls, source, threads: int = 0) -> "Scene":
        """A scene from a dict, JSON string or path (relative mesh and transfer-function paths are
        relative to the file)::

            {"volumes": [{"mesh": "a.vtu", "q": "a_q.bin", "field": "density",
                          "tf": "tf.json" or {"points": [...]},
                          "isosurfaces": [{"value": 1.0, "color": [r, g, b], "opacity": 0.5}],
                          "transform": [[4 x 4 rows, object to world]]}, ...]}

        Only ``mesh`` is required. A mesh file named by several volumes is loaded once and shared."""
        from pathlib import Path

        from .io import load
        from .transfer import TransferFunction, _load_json

        data = _load_json(source, "scene")
        from_file = isinstance(source, os.PathLike) or (isinstance(source, str) and
                                                        not source.lstrip().startswith(("{", "[")))
        base = Path(os.fspath(source)).parent if from_file else Path.cwd()
        if not isinstance(data, dict) or not isinstance(data.get("volumes"), list):
            raise InvalidArgumentError('scene JSON: expected {"volumes": [{"mesh": ...}, ...]}')
        unknown = [k for k in data if k not in ("volumes", "camera")]
        if unknown:
            raise InvalidArgumentError(f"scene JSON: unknown key {unknown[0]!r} (keys: volumes, camera)")
        scene, meshes = cls(), {}
        keys = ("mesh", "q", "field", "tf", "isosurfaces", "transform")
        for index, volume in enumerate(data["volumes"]):
            where = f"scene JSON volume {index}"
            if not isinstance(volume, dict) or not isinstance(volume.get("mesh"), str):
                raise InvalidArgumentError(f"{where}: expected an object with a \"mesh\" path")
            unknown = [k for k in volume if k not in keys]
            if unknown:
                raise InvalidArgumentError(f"{where}: unknown key {unknown[0]!r} (keys: {', '.join(keys)})")
            try:
                path = base / volume["mesh"]
                q = base / volume["q"] if volume.get("q") else None
                key = (str(path), str(q))
                if key not in meshes:
                    meshes[key] = load(path, q=q, threads=threads)
                tf = volume.get("tf")
                if isinstance(tf, str):
                    tf = base / tf
                tf = TransferFunction.from_json(tf) if tf is not None else None
                isos = []
                for item in volume.get("isosurfaces", ()):
                    if not isinstance(item, dict) or "value" not in item:
                        raise InvalidArgumentError(f"isosurfaces: expected {{\"value\": ...}}, got {item!r}")
                    isos.append(Isosurface(item["value"], tuple(item.get("color", (1.0, 1.0, 1.0))),
                                           item.get("opacity", 1.0)))
                scene.add(meshes[key], field=volume.get("field"), tf=tf, isosurfaces=isos,
                          transform=volume.get("transform"))
            except TetvolError as error:
                raise type(error)(f"{where}: {error}") from None
        return scene

    @property
    def volumes(self) -> list:
        """The volumes, in the order they were added."""
        return [SceneVolume(mesh, field, tf, items, m, emission)
                for first, mesh, field, tf, items, matrices, emission in self._runs for m in matrices]

    def __len__(self) -> int:
        return self._count

    def __repr__(self) -> str:
        return f"Scene({self._count} volumes)"
