# SPDX-License-Identifier: GPL-3.0-or-later
"""Volumes to tetrahedra, cached so that moving, rotating, duplicating or instancing a volume
converts nothing.

A conversion depends on the grid's values, the split or the tolerance, and the value coverage kept (the cells the
transfer function and the isosurfaces can see), never on where the object is: meshes stay in the
grid's own space (Blender's object space) and each instance places its mesh with its world matrix
(``tetvol.Scene``). The values are identified without reading them where possible (a file's path,
size, modification time and grid name), else by a digest of the evaluated values. A transfer
function edit converts nothing while every cell it can see is among those kept (:func:`covers`).
The cache is bounded by memory, least recently used out first.
"""
from __future__ import annotations

import collections
import dataclasses
import hashlib
import math
import threading
import time
from typing import Callable

import numpy as np

DEFAULT_CACHE_MEGABYTES = 4096
#: Quality > Voxels: how a volume's voxels become what TetVol renders (docs/performance.md,
#: Discretisation, measures each against the voxels' trilinear interpolation, the truth Cycles and
#: OpenVDB sample). DRAFT: the full split's tets with their own linear blend; FINAL: the same tets
#: rendering each voxel's trilinear interpolation exactly (float precision, about 1.6 times a Draft
#: frame); COARSE: the adaptive mesh within Tolerance of the voxel values at the voxels (fewer tets
#: where the grid is nearly linear, a longer conversion). FINAL is the default: the truth, converted
#: as fast as Draft.
QUALITIES = ("DRAFT", "FINAL", "COARSE")
DEFAULT_QUALITY = "FINAL"
#: Quality > Tolerance's default for COARSE, a fraction of a volume's value range (docs/performance.md,
#: Adaptive conversion: on smooth data a fifth of the tets with a smaller error than the full split's;
#: on smoke.vdb half the tets at a slightly larger error, and a conversion 4 to 5 times as long).
DEFAULT_TOLERANCE = 0.001


def quality_tolerance(quality: str, tolerance: float = DEFAULT_TOLERANCE) -> float | None:
    """The conversion's tolerance for a Quality > Voxels choice: None (the tets' linear blend), 0
    (the trilinear interpolation exactly) or ``tolerance`` > 0 (the adaptive mesh, a fraction of the
    value range)."""
    if quality not in QUALITIES:
        raise ValueError(f"voxel quality must be one of {', '.join(QUALITIES)}, got {quality!r}")
    if quality == "DRAFT":
        return None
    if quality == "FINAL":
        return 0.0
    tolerance = float(tolerance)
    if not tolerance > 0:
        raise ValueError("Coarse needs a tolerance above 0")
    return tolerance


class ConversionError(ValueError):
    """A volume cannot be converted; the message names the object and the grid."""


@dataclasses.dataclass
class Grid:
    """A grid's values at voxel centres (nx, ny, nz) and the map from their indices to object space."""

    values: np.ndarray
    index_to_object: np.ndarray
    is_level_set: bool = False
    active_voxels: int | None = None  # the file's active voxels (values holds its dense, padded box); None: all
    emission_values: np.ndarray | None = None   # a second grid on the same nodes that gives light, or None


@dataclasses.dataclass(frozen=True)
class EmissionSettings:
    """How a volume's emission grid gives light (the Volume's TetVol panel): ``BLACKBODY`` as Cycles'
    Principled Volume (temperature = ``temperature`` kelvin times the grid, ``intensity`` its
    Blackbody Intensity, ``tint``; with ``units`` ``KELVIN`` the grid is the temperature itself, and
    ``AUTO`` takes it so where its largest value exceeds ``KELVIN_ABOVE``), ``COLOR`` (``color`` times
    ``strength`` times the grid), or ``RAMP`` (``ramp``: (u, r, g, b) points over the grid's range mapped
    to [0, 1], times ``strength``)."""

    grid: str
    mode: str = "BLACKBODY"
    intensity: float = 1.0
    temperature: float = 1000.0
    tint: tuple = (1.0, 1.0, 1.0)
    color: tuple = (1.0, 0.5, 0.1)
    strength: float = 1.0
    ramp: tuple = ()
    units: str = "SCALED"


#: A temperature grid whose largest value exceeds this is taken to be in kelvin (``units`` AUTO): a
#: normalised grid (Blender's flame, 0 to 1; its temperature, a few units) stays far below it, and a
#: grid in kelvin above it (a flame is 1000 K and more, room temperature near 300 K).
KELVIN_ABOVE = 100.0


def kelvin_per_unit(settings: EmissionSettings, high: float) -> float:
    """Kelvin per unit of the emission grid, whose largest value is ``high``."""
    if settings.units == "KELVIN" or (settings.units == "AUTO" and high > KELVIN_ABOVE):
        return 1.0
    return settings.temperature


EMISSION_FIELD = "emission"   # the emission grid's name in the converted mesh


def emission_for(settings: EmissionSettings, low: float, high: float):
    """The tetvol.Emission of ``settings`` over the emission grid's value range [low, high]."""
    import tetvol

    if not high > low:
        high = low + 1.0
    if settings.mode == "RAMP":
        if not settings.ramp:
            raise ConversionError(f"emission grid {settings.grid!r}: the emission ramp was never created")
        return tetvol.Emission(EMISSION_FIELD, [((1.0 - u) * low + u * high, r * settings.strength,
                                                 g * settings.strength, b * settings.strength)
                                                for u, r, g, b in settings.ramp])
    if settings.mode == "COLOR":
        # Radiance colour * strength * g where the grid is positive, none where it is not.
        top = max(high, 0.0)
        rgb = [c * settings.strength * top for c in settings.color]
        points = [(min(low, 0.0), 0.0, 0.0, 0.0), (0.0, 0.0, 0.0, 0.0), (top if top > 0 else 1.0, *rgb)]
        return tetvol.Emission(EMISSION_FIELD, points)
    return tetvol.Emission.blackbody(EMISSION_FIELD, low, high, intensity=settings.intensity,
                                     temperature=kelvin_per_unit(settings, high), tint=settings.tint)


def digest_key(grid: Grid, name: str) -> tuple:
    """A data key for values that have no file to name them (evaluated volumes, modifiers)."""
    h = hashlib.blake2b(digest_size=16)
    h.update(str(grid.values.shape).encode())
    h.update(np.ascontiguousarray(grid.values).data)
    h.update(np.ascontiguousarray(grid.index_to_object, dtype=np.float64).data)
    if grid.emission_values is not None:
        h.update(b"emission")
        h.update(np.ascontiguousarray(grid.emission_values).data)
    return ("data", name, h.hexdigest(), grid.is_level_set)


class VolumeSource:
    """One volume instance of the frame: ``label`` (for messages and stats), ``key`` (identifies the
    grid's values), ``matrix_world`` (object to world) and ``read`` (returns the :class:`Grid`; called
    at most once per source, and only when the grid's range or a conversion needs it)."""

    def __init__(self, label: str, key: tuple, matrix_world, read: Callable[[], Grid],
                 emission: EmissionSettings | None = None):
        self.label = label
        self.key = key
        self.matrix_world = np.asarray(matrix_world, dtype=np.float64)
        self._read = read
        self.emission = emission
        self._grid = None

    @classmethod
    def from_grid(cls, label: str, grid: Grid, matrix_world=None, name: str = "value") -> "VolumeSource":
        source = cls(label, digest_key(grid, name), np.eye(4) if matrix_world is None else matrix_world,
                     lambda: grid)
        source._grid = grid
        return source

    def grid(self) -> Grid:
        if self._grid is None:
            self._grid = self._read()
        return self._grid

    @property
    def was_read(self) -> bool:
        return self._grid is not None


@dataclasses.dataclass(frozen=True)
class Coverage:
    """What a conversion keeps: cells whose value range meets an open ``support`` interval or holds
    an isovalue, of a grid split into ``split`` tets per cell (``support`` None: every cell), rendered
    as ``tolerance`` says (quality_tolerance: None the tets' linear blend, 0 the trilinear
    interpolation, > 0 the adaptive mesh of that tolerance as a fraction of the grid's range, whose
    error measure counts only where ``support`` and the isovalues see it)."""

    split: int
    support: tuple | None
    isovalues: tuple
    emission_support: tuple = ()   # open intervals of the emission grid where it gives light
    tolerance: float | None = None


def coverage(split: int, tf, isovalues, emission=None, tolerance: float | None = None) -> Coverage:
    support = tuple(tuple(float(x) for x in interval) for interval in tf.support()) if tf is not None else ()
    emission_support = (tuple(tuple(float(x) for x in interval) for interval in emission.support())
                        if emission is not None else ())
    tolerance = None if tolerance is None else float(tolerance)
    # An adaptive mesh refines the 6-split's hierarchy, whatever the split says.
    adaptive = tolerance is not None and tolerance > 0
    return Coverage(6 if adaptive else int(split), support, tuple(sorted(float(v) for v in isovalues)),
                    emission_support,
                    tolerance)


def _inside(value: float, intervals) -> bool:
    return any(lo < value < hi for lo, hi in intervals)


def covers(kept: Coverage, needed: Coverage) -> bool:
    """Whether every cell ``needed`` keeps is among those ``kept`` keeps.

    A cell meeting an open interval meets any open interval containing it, and a cell holding
    value c meets every open interval around c: so each needed interval must lie in one kept
    interval (kept intervals never touch where the extinction is positive: the transfer function
    merges those), and each needed isovalue in a kept interval or among the kept isovalues; likewise
    each interval where the emission grid gives light in a kept one. The same test holds for adaptive
    meshes of one tolerance: a node's error counts where its interval meets the support or holds an
    isovalue, so a mesh within the tolerance for the kept coverage is within it for a narrower one.
    An adaptive mesh's isosurfaces, though, are the trilinear interpolant's only for the isovalues it
    was converted with (the tets around them render the cells' interpolant, tetvol.from_grid), so
    each needed isovalue must be among the kept ones."""
    if kept.split != needed.split or kept.tolerance != needed.tolerance:
        return False
    if kept.tolerance is not None and kept.tolerance > 0 and not all(c in kept.isovalues for c in needed.isovalues):
        return False
    if kept.support is None:
        return True
    for lo, hi in needed.support:
        if not any(a <= lo and hi <= b for a, b in kept.support):
            return False
    for lo, hi in needed.emission_support:
        if not any(a <= lo and hi <= b for a, b in kept.emission_support):
            return False
    return all(c in kept.isovalues or _inside(c, kept.support) for c in needed.isovalues)


@dataclasses.dataclass
class Conversion:
    """One source's mesh for the frame: ``cached`` when nothing was converted for it."""

    label: str
    mesh: object               # tetvol.TetMesh, in the grid's object space
    voxels: int
    seconds: float
    cached: bool


@dataclasses.dataclass
class _Entry:
    coverage: Coverage
    mesh: object
    voxels: int
    bytes: int


class ConversionCache:
    """Meshes by data key (each with the coverage it was made for) and each key's value range and
    level-set flag, least recently used first out once the meshes exceed ``limit_bytes``. Safe to use
    from several threads (F12's render thread and the viewport's): one lookup or conversion at a time."""

    def __init__(self, limit_bytes: int = DEFAULT_CACHE_MEGABYTES << 20):
        self.limit_bytes = int(limit_bytes)
        self._meshes = collections.OrderedDict()  # key -> [_Entry], most recently used last
        self._ranges = {}                           # key -> (low, high, is_level_set)
        self._lock = threading.RLock()

    def clear(self):
        with self._lock:
            self._meshes.clear()
            self._ranges.clear()

    @property
    def bytes(self) -> int:
        with self._lock:
            return sum(e.bytes for entries in self._meshes.values() for e in entries)

    def __len__(self) -> int:
        with self._lock:
            return sum(len(entries) for entries in self._meshes.values())

    def _describe(self, source: VolumeSource) -> tuple:
        with self._lock:
            return self._describe_locked(source)

    def _describe_locked(self, source: VolumeSource) -> tuple:
        hit = self._ranges.get(source.key)
        if hit is None:
            grid = source.grid()
            values = grid.values
            emission_values = grid.emission_values
            hit = (float(np.min(values)), float(np.max(values)), bool(grid.is_level_set),
                   None if emission_values is None else (float(np.min(emission_values)), float(np.max(emission_values))))
            self._ranges[source.key] = hit
        return hit

    def emission_range(self, source: VolumeSource) -> tuple | None:
        """(low, high) of the source's emission grid (None without one), read once per data key."""
        return self._describe(source)[3]

    def value_range(self, source: VolumeSource) -> tuple:
        """(low, high) of the source's values, read once per data key."""
        low, high, _, _ = self._describe(source)
        return low, high

    def is_level_set(self, source: VolumeSource) -> bool:
        return self._describe(source)[2]

    def convert(self, source: VolumeSource, tf, isovalues, split: int = 6, progress=None, cancel=None,
                threads: int = 0, emission=None, tolerance: float | None = None) -> Conversion:
        """The source's mesh (field ``value``, and ``emission`` where the source has an emission grid)
        keeping at least the cells ``tf`` or ``isovalues`` can see and those ``emission`` (a
        tetvol.Emission on the emission grid) lights; ``tolerance`` as quality_tolerance gives it
        (None: the tets' linear blend; 0: the trilinear interpolation; > 0, a fraction of the grid's
        value range: the adaptive mesh within that tolerance)."""
        with self._lock:
            return self._convert_locked(source, tf, isovalues, split, progress, cancel, threads, emission,
                                        tolerance)

    def _convert_locked(self, source, tf, isovalues, split, progress, cancel, threads, emission,
                        tolerance) -> Conversion:
        import tetvol

        needed = coverage(split, tf, isovalues, emission, tolerance)
        start = time.perf_counter()
        entries = self._meshes.get(source.key, [])
        for entry in entries:
            if covers(entry.coverage, needed):
                self._meshes.move_to_end(source.key)
                return Conversion(source.label, entry.mesh, entry.voxels, time.perf_counter() - start, True)
        grid = source.grid()
        try:
            fields = {EMISSION_FIELD: grid.emission_values} if grid.emission_values is not None else None
            low, high = self._describe_locked(source)[:2]
            absolute = needed.tolerance
            if absolute is not None and absolute > 0:  # the adaptive mesh: a fraction of the range
                absolute = absolute * (high - low) if high > low else None
            mesh = tetvol.from_grid(grid.values, grid.index_to_object, split=needed.split,
                                    active=(tf, list(isovalues)), field="value", progress=progress, cancel=cancel,
                                    threads=threads, fields=fields, emission=emission if fields else None,
                                    tolerance=absolute)
        except tetvol.errors.CancelledError:
            raise
        except tetvol.errors.TetvolError as error:
            raise ConversionError(f"{source.label}: {error}") from None
        voxels = grid.values.size if grid.active_voxels is None else grid.active_voxels
        entry = _Entry(needed, mesh, int(voxels), int(mesh.memory_bytes))
        # A new conversion for this key covers what the narrower ones did not; keep the others only
        # while they are not covered by it.
        entries = [e for e in entries if not covers(needed, e.coverage)] + [entry]
        self._meshes[source.key] = entries
        self._meshes.move_to_end(source.key)
        self._evict(keep=entry)
        return Conversion(source.label, mesh, entry.voxels, time.perf_counter() - start, False)

    def _evict(self, keep: _Entry):
        while self.bytes > self.limit_bytes:
            key = next(iter(self._meshes))
            entries = self._meshes[key]
            victims = [e for e in entries if e is not keep]
            if not victims:
                if len(self._meshes) == 1:
                    return  # only the mesh just made is left: it is needed now, whatever its size
                self._meshes.move_to_end(key)
                continue
            entries.remove(victims[0])
            if not entries:
                del self._meshes[key]


def value_range(ranges) -> tuple:
    """The union of (low, high) ranges, widened to a unit range when empty (a constant field)."""
    low = min(r[0] for r in ranges)
    high = max(r[1] for r in ranges)
    if not high > low:
        high = low + 1.0
    return low, high


def megabytes(limit) -> int:
    """A cache limit in MB from the preference (positive and finite, else the default)."""
    try:
        value = float(limit)
    except (TypeError, ValueError):
        return DEFAULT_CACHE_MEGABYTES
    return int(value) if math.isfinite(value) and value > 0 else DEFAULT_CACHE_MEGABYTES


CACHE = ConversionCache()
