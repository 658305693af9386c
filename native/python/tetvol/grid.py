# SPDX-License-Identifier: GPL-3.0-or-later
"""Regular grids (an OpenVDB grid, a NumPy volume) to tetrahedral meshes."""
from __future__ import annotations

import math
import os
import warnings
from typing import Callable, Iterable

import numpy as np

from . import _core
from ._checks import real, real_array, thread_count
from .errors import InvalidArgumentError
from .mesh import TetMesh
from .transfer import TransferFunction


def from_grid(values, index_to_world=None, split: int = 6, active=None, *, field: str = "value",
              progress: Callable[[float], None] | None = None, cancel: Callable[[], bool] | None = None,
              threads: int = 0, fields: dict | None = None, emission=None, tolerance: float | None = None,
              fit: bool | None = None, max_memory: int | None = None) -> TetMesh:
    """Tetrahedralise a grid of node values.

    ``values`` (nx, ny, nz): samples at the grid nodes (for OpenVDB, voxel
    centres); ``index_to_world`` (4, 4) maps (i, j, k, 1) to world coordinates
    (identity if None). ``split``: 6 (Kuhn split, conforming by construction)
    or 5 (alternating 5-tet split). ``active`` keeps only some cells: a boolean
    array (nx-1, ny-1, nz-1), or a pair ``(transfer_function, isovalues)`` that
    drops every cell whose value range maps to zero extinction everywhere and
    contains no isovalue, since such a cell cannot change the image. Vertices
    are shared and compactly numbered. ``progress``/``cancel`` are polled
    during the conversion (cancelling raises :class:`tetvol.errors.CancelledError`).
    The field is stored under the name ``field``; the report's notes say how
    many cells were kept. Shading gradients are the Green–Gauss gradients of
    the whole grid at the kept nodes, so culling does not change the image.
    The mesh is built from the grid's structure in the core (tets, neighbours
    and boundary from templates, in parallel), with nothing left to validate.
    ``fields``: further grids of the same shape on the same nodes (a fire's
    heat beside its density), stored under their names: one conversion, one
    walk. ``emission`` (a :class:`~tetvol.Emission` on one of them): with
    ``active=(tf, isovalues)``, cells where its field gives light are kept too.

    ``tolerance`` (in the values' units) says how closely the mesh renders the grid's own truth, its
    trilinear interpolant (what OpenVDB's samplers and Cycles read). None: the tets' linear
    interpolant, which departs from it inside every curved voxel. 0: the trilinear interpolant itself
    in every kept cell, a cubic along each step through the full split's tets (float precision
    against a float64 reference, for about 1.6 times the linear frame's time); the report's notes
    say how many cells.

    ``tolerance`` > 0: an adaptive, conforming mesh instead, the leaves of the longest-edge bisection
    of the Kuhn (6-split) hierarchy, coarse where the grid's trilinear interpolant is close to linear,
    that renders the grid's truth within ``tolerance``: each tet is bisected while its linear
    interpolant is off the trilinear interpolant by more than ``tolerance`` somewhere inside it
    (bounded at the corners of the cells it covers, where a trilinear minus a linear function takes
    its extremes), and a cell's own Kuhn tet still over it renders the cell's trilinear interpolant.
    Each further field is held to the same fraction of its own range. With ``active=(tf,
    isovalues)`` an error counts only where it can show: where the interval between the mesh's value
    and the truth meets an open interval where the extinction is positive, or holds an isovalue (for
    the emission's field: meets an interval where it gives light); tets whose interpolant is
    invisible everywhere are dropped. Around isosurfaces every tet is trilinear or exact, so
    isosurfaces are the trilinear interpolant's. Vertices are grid nodes carrying the grid's values
    (``fit``, the least-squares vertex values of the earlier node measure, no longer applies: giving
    it warns and changes nothing). Gradients are the full grid's as above; the report's notes give the tets, how many render trilinear cells,
    the reduction against the full split and the largest deviation counted in a linear tet (also
    ``report.grid_error``, at most ``tolerance``). A cell mask cannot be combined with a tolerance > 0.

    ``max_memory`` (bytes) is the conversion's budget: once the kept cells are counted, and before
    any tet is made, a conversion whose mesh would take more (estimated from its tets and the
    grid's nodes: ``tetvol.grid.estimated_bytes``) stops with
    :class:`tetvol.errors.MemoryBudgetError`, naming the grid, the estimate and the budget, instead
    of exhausting the machine. None (the default): the memory available now
    (``available_memory``); 0: no budget.
    """
    grid = np.asarray(values)
    if grid.ndim != 3:
        raise InvalidArgumentError(f"values: expected a 3-D array (nx, ny, nz), got shape {grid.shape}")
    if grid.dtype.kind not in "fiu":
        raise InvalidArgumentError(f"values: expected numbers, got dtype {grid.dtype}")
    grid = np.ascontiguousarray(grid, dtype=np.float64)
    matrix = np.eye(4) if index_to_world is None else real_array(index_to_world, "index_to_world", "a 4x4 matrix")
    if matrix.shape != (4, 4):
        raise InvalidArgumentError(f"index_to_world: expected a 4x4 matrix, got shape {matrix.shape}")
    # Its entries, invertibility and last row: the core's one rule of affine maps (checked_affine).
    if split not in (5, 6):
        raise InvalidArgumentError(f"split must be 5 or 6, got {split!r}")
    if tolerance is not None:
        tolerance = real(tolerance, "tolerance")  # a number: not True, not '0.01'
        if not math.isfinite(tolerance) or tolerance < 0:
            raise InvalidArgumentError(f"tolerance must be finite and >= 0, got {tolerance!r}")
        if tolerance > 0 and split != 6:
            raise InvalidArgumentError("tolerance needs split=6: the adaptive mesh refines the Kuhn (6-split) "
                                       "hierarchy")
    adaptive = bool(tolerance)
    trilinear = tolerance == 0
    if fit is not None:
        warnings.warn("from_grid: fit= no longer applies (the adaptive mesh keeps the grid's own values, "
                      "its error held against the trilinear interpolant); it is ignored", DeprecationWarning,
                      stacklevel=2)
    if max_memory is None:
        max_bytes = available_memory() or 0
    else:
        budget = real(max_memory, "max_memory")
        if not math.isfinite(budget) or budget < 0:
            raise InvalidArgumentError(f"max_memory must be >= 0 bytes (0: no budget), got {max_memory!r}")
        max_bytes = int(budget)

    mask = None
    support_lo = support_hi = isovalues = np.zeros(0)
    cull = False
    if active is not None:
        if isinstance(active, tuple) and len(active) == 2 and (active[0] is None or isinstance(active[0], TransferFunction)):
            tf, isos = active
            isovalues = np.array([float(c) for c in _iso_values(isos)], dtype=np.float64)
            if tf is not None:
                intervals = tf.support()
                support_lo = np.array([lo for lo, _ in intervals], dtype=np.float64)
                support_hi = np.array([hi for _, hi in intervals], dtype=np.float64)
            cull = True
        else:
            mask_array = np.asarray(active)
            expected = tuple(n - 1 for n in grid.shape)
            if mask_array.shape != expected:
                raise InvalidArgumentError(f"active: expected a cell mask of shape {expected}, got {mask_array.shape}")
            mask = np.ascontiguousarray(mask_array != 0, dtype=np.uint8)

    poll = None
    if progress is not None or cancel is not None:
        def poll(fraction):
            if progress is not None:
                progress(fraction)
            return bool(cancel()) if cancel is not None else False

    extra = []
    names = [field]
    for name, array in (fields or {}).items():
        if not isinstance(name, str) or not name or name in names:
            raise InvalidArgumentError(f"fields: names must be distinct strings other than {field!r}, got {name!r}")
        other = np.asarray(array)
        if other.shape != grid.shape or other.dtype.kind not in "fiu":
            raise InvalidArgumentError(f"fields[{name!r}]: expected numbers of the values' shape {grid.shape}, got "
                                       f"{other.dtype} of shape {other.shape}")
        names.append(name)
        extra.append([name, np.ascontiguousarray(other, dtype=np.float64), np.zeros(0), np.zeros(0)])
    if emission is not None:
        from .emission import Emission
        if not isinstance(emission, Emission):
            raise InvalidArgumentError(f"emission: expected an Emission, got {type(emission).__name__}")
        entry = next((e for e in extra if e[0] == emission.field), None)
        if entry is None:
            raise InvalidArgumentError(f"emission field {emission.field!r} is not among fields "
                                       f"({', '.join(map(repr, names[1:])) or 'none given'})")
        intervals = emission.support()
        entry[2] = np.array([lo for lo, _ in intervals], dtype=np.float64)
        entry[3] = np.array([hi for _, hi in intervals], dtype=np.float64)
    tolerances = np.zeros(0)
    if adaptive:
        span = float(grid.max() - grid.min())
        fraction = tolerance / span if span > 0 else 0.0
        tolerances = np.array([tolerance] + [fraction * float(e[1].max() - e[1].min()) for e in extra])
    native, cells_total, cells_kept, max_error, trilinear_tets = _core.from_grid(
        grid, matrix, split, mask, support_lo, support_hi, isovalues, cull, field, thread_count(threads), poll,
        [tuple(e) for e in extra], tolerances, trilinear, max_bytes)
    shape = f"{grid.shape[0]}x{grid.shape[1]}x{grid.shape[2]}"
    notes = [f"grid {shape}: kept {cells_kept:,} of {cells_total:,} cells"]
    if trilinear:
        cells = int(native.trilinear_cells)
        notes.append(f"trilinear: the {cells:,} cells render the grid's trilinear interpolant")
    if adaptive:
        full = 6 * cells_kept
        tets = int(native.report["num_tets"])
        cells = int(native.trilinear_cells)
        notes.append(f"adaptive (tolerance {tolerance:.3g}): {tets:,} tets, {full / max(tets, 1):.1f}x fewer than the "
                     f"full split's {full:,}; {int(trilinear_tets):,} of them render the trilinear interpolant of "
                     f"{cells:,} cells, the others their linear one, off it by at most {max_error:.3g}")
    return TetMesh._from_native(native, names, tuple(notes), grid_error=float(max_error))


def estimated_bytes(nodes: int, tets: int) -> int:
    """The memory a grid conversion is estimated to hold at its peak: ``_core.GRID_BYTES_PER_TET`` a
    tet (the mesh and its render data, measured) and ``_core.GRID_BYTES_PER_NODE`` a grid node (the
    copy kept for gradients); what ``max_memory`` is held to."""
    return int(tets) * _core.GRID_BYTES_PER_TET + int(nodes) * _core.GRID_BYTES_PER_NODE


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation now: Linux's MemAvailable (free memory and the
    caches it can reclaim), else three quarters of the physical memory (``os.sysconf``); None where
    neither is known."""
    try:
        with open("/proc/meminfo") as info:
            for line in info:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") * 3 // 4)
    except (AttributeError, ValueError, OSError):
        return None


def _iso_values(isos: Iterable) -> list:
    out = []
    for iso in isos or ():
        value = getattr(iso, "value", iso)
        value = float(value)
        if not math.isfinite(value):
            raise InvalidArgumentError(f"isovalue {value} is not finite")
        out.append(value)
    return out
