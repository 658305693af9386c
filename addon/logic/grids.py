# SPDX-License-Identifier: GPL-3.0-or-later
"""Choosing a grid of a volume and reading it densely from an OpenVDB file.

The OpenVDB Python module is passed in (Blender bundles ``openvdb`` from 4.4 and ``pyopenvdb``
before), so this runs wherever either module exists. A grid is read as its active bounding box,
one voxel of background added on every side (so the field falls to the background at the edge,
as a sampler of the sparse grid sees it), with ``copyToArray``: a sparse iteration in Python is
about 50 times slower.
"""
from __future__ import annotations

import dataclasses
import os

import numpy as np

FLOAT_TYPES = ("FLOAT", "DOUBLE")
#: Largest active bounding box read densely: about 16 bytes per voxel are held while converting (the
#: float32 copy, its padded copy and the float64 one the converter takes), so this is about 4 GB.
MAX_DENSE_VOXELS = 256_000_000
VECTOR_TYPES = ("VECTOR_FLOAT", "VECTOR_DOUBLE", "VECTOR_INT")


class GridError(ValueError):
    """The volume has no usable grid, or the grid cannot be read; the message names the grid and file."""


def choose_grid(grids: list, requested: str = "") -> str:
    """Name of the grid to render among ``grids``, pairs (name, Blender data_type).

    ``requested`` if given; else ``density``; else the first float grid; else the first vector grid
    (rendered by its magnitude)."""
    types = dict(grids)
    listing = ", ".join(f"{name} ({kind.lower()})" for name, kind in grids) or "none"
    if requested:
        if requested not in types:
            raise GridError(f"no grid named {requested!r}; the volume has: {listing}")
        if types[requested] not in FLOAT_TYPES + VECTOR_TYPES:
            raise GridError(f"grid {requested!r} holds {types[requested].lower()} values; tetvol renders float "
                            f"grids and vector grids (by magnitude)")
        return requested
    if types.get("density") in FLOAT_TYPES + VECTOR_TYPES:
        return "density"
    for kinds in (FLOAT_TYPES, VECTOR_TYPES):
        for name, kind in grids:
            if kind in kinds:
                return name
    raise GridError(f"no float or vector grid to render; the volume has: {listing}")


@dataclasses.dataclass
class DenseGrid:
    """A grid's values at voxel centres, (nx, ny, nz) float32, and the index-to-grid-space matrix of
    element [0, 0, 0]."""

    name: str
    values: np.ndarray
    index_to_grid: np.ndarray
    is_level_set: bool
    background: float
    active_voxels: int


def _open(vdb, path: str, name: str):
    if not os.path.isfile(path):
        raise GridError(f"OpenVDB file not found: {path}")
    try:
        return vdb.read(path, name)
    except Exception as error:
        raise GridError(f"{path}: cannot read grid {name!r} ({type(error).__name__}: {error})") from None


def read_together(vdb, path: str, names: list) -> list:
    """Grids ``names`` of one file read onto one dense box (the union of their active boxes), so their
    values share nodes (a fire's density and flame); they must share one transform. Each grid is
    read from the file once."""
    grids = [_open(vdb, path, name) for name in names]
    try:
        boxes, matrices = [], []
        for name, grid in zip(names, grids):
            if int(grid.activeVoxelCount()) == 0:
                raise GridError(f"{path}: grid {name!r} is empty (no active voxels)")
            boxes.append(grid.evalActiveVoxelBoundingBox())
            matrices.append(_index_to_grid(grid, (0, 0, 0)))
        for name, matrix in zip(names[1:], matrices[1:]):
            if not np.allclose(matrix, matrices[0], rtol=1e-9, atol=1e-12):
                raise GridError(f"{path}: grids {names[0]!r} and {name!r} have different voxel transforms; they "
                                "must share one to be rendered together")
        lo = tuple(min(b[0][a] for b in boxes) for a in range(3))
        hi = tuple(max(b[1][a] for b in boxes) for a in range(3))
        return [_dense(grid, path, name, (lo, hi)) for name, grid in zip(names, grids)]
    finally:
        del grids  # OpenVDB 12's nanobind bindings warn about grids still referenced at exit


def read_dense(vdb, path: str, name: str) -> DenseGrid:
    """Read grid ``name`` of the OpenVDB file ``path`` with the OpenVDB module ``vdb`` (its active
    bounding box)."""
    grid = _open(vdb, path, name)
    try:
        return _dense(grid, path, name)
    finally:
        del grid  # OpenVDB 12's nanobind bindings warn about grids still referenced at exit


def _dense(grid, path: str, name: str, box=None) -> DenseGrid:
    """An open grid's values on its active bounding box, or on ``box`` ((i0, j0, k0), (i1, j1, k1))."""
    count = int(grid.activeVoxelCount())
    if count == 0:
        raise GridError(f"{path}: grid {name!r} is empty (no active voxels)")
    (i0, j0, k0), (i1, j1, k1) = box if box is not None else grid.evalActiveVoxelBoundingBox()
    shape = (i1 - i0 + 1, j1 - j0 + 1, k1 - k0 + 1)
    if shape[0] * shape[1] * shape[2] > MAX_DENSE_VOXELS:
        raise GridError(f"{path}: grid {name!r} has an active bounding box of {shape[0]}x{shape[1]}x{shape[2]} "
                        f"voxels, more than the {MAX_DENSE_VOXELS:,} tetvol reads at once; crop or resample it")
    value_type = str(grid.valueTypeName)
    is_vector = value_type.startswith("vec3")
    background = grid.background
    dtype = np.float64 if value_type in ("double", "vec3d") else np.float32
    dense = np.empty(shape + ((3,) if is_vector else ()), dtype=dtype)
    dense[...] = background
    grid.copyToArray(dense, ijk=(i0, j0, k0))
    if is_vector:
        dense = np.linalg.norm(dense, axis=-1)
        background = float(np.linalg.norm(np.asarray(background, dtype=np.float64)))
    background = float(background)
    grid_class = str(getattr(grid, "gridClass", "")).lower().replace("_", " ")
    padded = np.full(tuple(n + 2 for n in shape), background, dtype=np.float32)
    padded[1:-1, 1:-1, 1:-1] = dense
    if not np.all(np.isfinite(padded)):
        raise GridError(f"{path}: grid {name!r} has non-finite values")
    matrix = _index_to_grid(grid, (i0 - 1, j0 - 1, k0 - 1))
    return DenseGrid(name, padded, matrix, "level set" in grid_class, background, count)


def _index_to_grid(grid, origin) -> np.ndarray:
    """The affine map from the dense array's indices to the grid's space, from the grid transform."""
    transform = grid.transform
    o = np.asarray(transform.indexToWorld(tuple(float(c) for c in origin)), dtype=np.float64)
    matrix = np.eye(4)
    for axis in range(3):
        unit = list(float(c) for c in origin)
        unit[axis] += 1.0
        matrix[:3, axis] = np.asarray(transform.indexToWorld(tuple(unit)), dtype=np.float64) - o
    matrix[:3, 3] = o
    return matrix
