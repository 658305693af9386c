# SPDX-License-Identifier: GPL-3.0-or-later
"""Volumes to tetrahedra, cached so that a re-render without changes converts nothing.

A conversion depends on the grid's values and placement, the split, and what the transfer function
and the isosurfaces can see (its support intervals and the isovalues): those make the cache key.
Each source (an object's grid) keeps its latest conversion; a scene with several volumes is one
merged mesh (tetvol renders one mesh per frame), cached on its parts' keys.
"""
from __future__ import annotations

import dataclasses
import hashlib
import time

import numpy as np


class ConversionError(ValueError):
    """A volume cannot be converted; the message names the object and the grid."""


@dataclasses.dataclass
class VolumeSource:
    """One grid to convert: ``values`` (nx, ny, nz) at voxel centres, ``index_to_world`` 4x4."""

    label: str                 # "object 'Smoke', grid 'density'"
    values: np.ndarray
    index_to_world: np.ndarray
    is_level_set: bool = False

    def digest(self) -> str:
        h = hashlib.blake2b(digest_size=16)
        h.update(str(self.values.shape).encode())
        h.update(np.ascontiguousarray(self.values).data)
        h.update(np.ascontiguousarray(self.index_to_world, dtype=np.float64).data)
        return h.hexdigest()


@dataclasses.dataclass
class Conversion:
    mesh: object               # tetvol.TetMesh
    voxels: int
    seconds: float
    cached: bool


def value_range(sources) -> tuple:
    """(low, high) of all sources' values, for the automatic data range."""
    lows = [float(np.min(s.values)) for s in sources]
    highs = [float(np.max(s.values)) for s in sources]
    return min(lows), max(highs)


def world_bounds(source) -> tuple:
    """(low corner, high corner) of a source's grid in world space."""
    n = np.array(source.values.shape, dtype=np.float64) - 1
    corners = np.array([[i, j, k, 1.0] for i in (0, n[0]) for j in (0, n[1]) for k in (0, n[2])])
    world = corners @ np.asarray(source.index_to_world).T
    return world[:, :3].min(axis=0), world[:, :3].max(axis=0)


def overlaps(sources) -> list:
    """Warnings for volumes whose boxes intersect: one mesh cannot hold two fields in one place, so
    the merged mesh would be wrong there (render them in separate passes or move them apart)."""
    boxes = [world_bounds(s) for s in sources]
    out = []
    for i in range(len(sources)):
        for j in range(i + 1, len(sources)):
            (lo_a, hi_a), (lo_b, hi_b) = boxes[i], boxes[j]
            if np.all(lo_a < hi_b) and np.all(lo_b < hi_a):
                out.append(f"{sources[i].label} and {sources[j].label} overlap; tetvol renders one field per "
                           "point of space, so the overlap will not look right")
    return out


class ConversionCache:
    def __init__(self):
        self._by_label = {}    # label -> (key, mesh)
        self._merged = None    # (keys, mesh)

    def clear(self):
        self._by_label.clear()
        self._merged = None

    def convert(self, sources, tf, isovalues, split: int = 6, progress=None, cancel=None, threads: int = 0) -> Conversion:
        """One mesh for ``sources`` (field ``value``), keeping the cells ``tf`` or ``isovalues`` can see."""
        import tetvol

        if not sources:
            raise ConversionError("no volume to convert")
        support = tuple(tuple(round(x, 12) for x in interval) for interval in tf.support()) if tf is not None else ()
        isos = tuple(float(v) for v in isovalues)
        start = time.perf_counter()
        keys, meshes, all_cached = [], [], True
        for index, source in enumerate(sources):
            key = (source.digest(), split, support, isos)
            hit = self._by_label.get(source.label)
            if hit is not None and hit[0] == key:
                mesh = hit[1]
            else:
                all_cached = False
                part = (lambda f, i=index: progress((i + f) / len(sources))) if progress else None
                try:
                    mesh = tetvol.from_grid(source.values, source.index_to_world, split=split,
                                            active=(tf, list(isos)), field="value", progress=part, cancel=cancel,
                                            threads=threads)
                except tetvol.errors.CancelledError:
                    raise
                except tetvol.errors.TetvolError as error:
                    raise ConversionError(f"{source.label}: {error}") from None
                self._by_label[source.label] = (key, mesh)
            keys.append(key)
            meshes.append(mesh)
        live = {s.label for s in sources}
        for label in [label for label in self._by_label if label not in live]:
            del self._by_label[label]
        if len(meshes) == 1:
            mesh = meshes[0]
        elif self._merged is not None and self._merged[0] == tuple(keys):
            mesh = self._merged[1]
        else:
            all_cached = False
            mesh = merge(meshes, threads)
            self._merged = (tuple(keys), mesh)
        voxels = sum(int(s.values.size) for s in sources)
        return Conversion(mesh, voxels, time.perf_counter() - start, all_cached)


def merge(meshes, threads: int = 0):
    """One mesh holding ``meshes`` side by side (their shading gradients kept)."""
    import tetvol

    meshes = [m for m in meshes if m.num_tets > 0]
    if not meshes:
        raise ConversionError("every volume is empty under the current transfer function and isosurfaces")
    if len(meshes) == 1:
        return meshes[0]
    offsets = np.cumsum([0] + [m.num_points for m in meshes[:-1]])
    points = np.concatenate([m.points for m in meshes])
    tets = np.concatenate([np.asarray(m.tets, dtype=np.int64) + o for m, o in zip(meshes, offsets)])
    values = np.concatenate([m.point_data["value"] for m in meshes])
    gradients = np.concatenate([m.vertex_gradients("value") for m in meshes])
    return tetvol.TetMesh(points, tets, {"value": values}, point_gradients={"value": gradients}, threads=threads)


CACHE = ConversionCache()
