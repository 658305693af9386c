# SPDX-License-Identifier: GPL-3.0-or-later
"""PLOT3D files as CFD codes write them: grids (``.xyz``), solutions (``.q``) and
function files (``.f``).

Layouts read, all found from the file itself:

* one block, or several (a block count, then every block's dimensions);
* big- or little-endian; float32 or float64; with or without Fortran record
  markers (the 4-byte length before and after each record);
* grids with or without IBLANK (one int32 per point after the coordinates;
  0 marks a blanked point, any other value a used one);
* *whole* (each block's variables one after another) or *planes* (one record
  per k plane holding every variable of that plane). With record markers the
  record lengths tell the two apart; without them the bytes are the same
  size, so ``planes=True`` says which.

Each block's cells are its hexahedra, split conformingly into 6 tets; cells
touching a blanked point are left out. Points that coincide, with equal
values, on the faces of different blocks are one point, so the blocks join
there (the split's diagonals agree because they follow global point ids).

Fields from a solution file: the five conserved variables and what VTK's
PLOT3D reader derives from them, with the same defaults (gas constant
R = 1, ratio of specific heats gamma = 1.4). With density rho, momentum m,
total energy per unit volume E and velocity u = m / rho:

* ``density`` rho, ``momentum`` |m|, ``energy`` E;
* ``velocity_magnitude`` |u|;
* ``pressure`` p = (gamma - 1) (E - rho |u|^2 / 2);
* ``temperature`` T = p / (rho R);
* ``enthalpy`` h = gamma (E / rho - |u|^2 / 2), i.e. gamma / (gamma - 1) p / rho;
* ``mach_number`` |u| / c with the speed of sound c = sqrt(gamma p / rho);
* ``vorticity_magnitude`` |curl u|, with derivatives along the grid lines
  (central differences inside a block, one-sided on its faces) taken to x, y, z
  through the inverse of the grid's Jacobian; zero where the Jacobian is
  singular (a collapsed grid line), as VTK does.

A derived field that is not finite somewhere (density 0, or negative pressure
under a square root) is not offered, and the report says why and where; with
``nonfinite="mask"`` it is kept and the tets around those points are left out
of the mesh (no medium there for any field), with a note.

Function files carry ``nvars`` values per point per block (the dimension
record has four numbers per block). Their names come from ``function_names``,
else from a ``.nam`` file beside the function file (one name per line, the
convention of PLOT3D tools), else ``function_1``, ``function_2``, ...
"""
from __future__ import annotations

import dataclasses
import functools
import math
from pathlib import Path

import numpy as np

from . import _core
from ._checks import finite, path_argument, regular_file, thread_count
from .errors import FileFormatError, InvalidArgumentError, NonFiniteError, TetvolError
from .mesh import TetMesh

GAS_CONSTANT = 1.0
GAMMA = 1.4

_MAX_BLOCKS = 1 << 20
_MAX_POINTS = 1 << 31


@dataclasses.dataclass
class Block:
    """One block of a PLOT3D file: its dimensions, its variables (nvars, n) in
    Fortran order (i fastest), its IBLANK values or None, and the reals of its
    header record (a solution's Mach, alpha, Re, time) or None."""

    dims: tuple
    values: np.ndarray
    iblank: np.ndarray | None = None
    header: np.ndarray | None = None


@dataclasses.dataclass
class PlotFile:
    """What a PLOT3D file held and how it was written."""

    path: Path
    blocks: list
    real: np.dtype
    markers: bool
    multiblock: bool
    planes: bool
    trailing: int

    @functools.cached_property
    def values(self) -> np.ndarray:
        """Every block's variables side by side (nvars, total points), in block order."""
        return np.concatenate([b.values for b in self.blocks], axis=1)

    def describe(self) -> str:
        order = "big-endian" if self.real.byteorder == ">" else "little-endian"
        layout = "planes" if self.planes else "whole"
        framing = "with record markers" if self.markers else "without record markers"
        return f"float{self.real.itemsize * 8} {order}, {layout}, {framing}"


class _Mismatch(Exception):
    """A layout that does not fit the file: where it stopped fitting and why."""

    def __init__(self, progress: int, message: str):
        super().__init__(message)
        self.progress = progress
        self.message = message


@dataclasses.dataclass(frozen=True)
class _Kind:
    """What a kind of PLOT3D file holds per block."""

    name: str  # as errors say it
    dims_per_block: int  # 3, or 4 with the variable count (function files)
    header_reals: int  # reals in a record before each block's data (solution: 4)
    nvars: int  # variables per point (0: the fourth dimension says)
    iblank: bool  # an int32 per point may follow (grids)


GRID = _Kind("grid", 3, 0, 3, True)
SOLUTION = _Kind("solution", 3, 4, 5, False)
FUNCTION = _Kind("function", 4, 0, 0, False)


def _block_label(index: int, dims: tuple) -> str:
    return f"block {index} ({'x'.join(str(d) for d in dims)})"


class _Records:
    """Reads a PLOT3D file record by record, with or without markers."""

    def __init__(self, raw: bytes, order: str, markers: bool):
        self.raw, self.order, self.markers, self.pos = raw, order, markers, 0

    def peek_length(self) -> int:
        """Length of the next record (markers only), or -1 where none fits."""
        if self.pos + 4 > len(self.raw):
            return -1
        length = int(np.frombuffer(self.raw, self.order + "i4", 1, self.pos)[0])
        end = self.pos + 4 + length
        if length < 0 or end + 4 > len(self.raw):
            return -1
        if int(np.frombuffer(self.raw, self.order + "i4", 1, end)[0]) != length:
            return -1
        return length

    def take(self, nbytes: int, what: str) -> memoryview:
        """The next ``nbytes`` bytes as one record (markers: its length must be nbytes)."""
        if self.markers:
            length = self.peek_length()
            if length != nbytes:
                found = "no complete record" if length < 0 else f"a record of {length:,} bytes"
                raise _Mismatch(self.pos, f"{what}: expected a record of {nbytes:,} bytes, found {found}")
            start = self.pos + 4
            self.pos += nbytes + 8
        else:
            if self.pos + nbytes > len(self.raw):
                raise _Mismatch(self.pos, f"{what}: needs {nbytes:,} bytes, {len(self.raw) - self.pos:,} remain")
            start = self.pos
            self.pos += nbytes
        return memoryview(self.raw)[start:start + nbytes]

    def ints(self, count: int, what: str) -> np.ndarray:
        return np.frombuffer(self.take(4 * count, what), self.order + "i4").astype(np.int64)


def _plausible_dims(dims: np.ndarray, what: str) -> None:
    """Header numbers that are no block's dimensions: this layout's header does not fit (progress 0)."""
    if dims.min() < 1 or math.prod(int(d) for d in dims) > _MAX_POINTS:
        raise _Mismatch(0, f"{what}: {tuple(int(d) for d in dims)} are not dimensions of a 3-D block")


def _parse(raw: bytes, kind: _Kind, order: str, markers: bool, multiblock: bool, real: int, iblank: bool,
           planes: bool) -> tuple[list, int]:
    """Blocks of ``raw`` read in one layout; _Mismatch where it does not fit. Returns (blocks, end)."""
    records = _Records(raw, order, markers)
    if multiblock:
        count = int(records.ints(1, "block count")[0])
        if not 1 <= count <= _MAX_BLOCKS:
            raise _Mismatch(0, f"{count} is not a block count")
        if markers:
            length = records.peek_length()
            expected = 4 * kind.dims_per_block * count
            if length >= 0 and length != expected and length % (4 * kind.dims_per_block) == 0:
                held = length // (4 * kind.dims_per_block)
                raise _Mismatch(records.pos, f"the block count says {count} blocks, but the dimensions record "
                                             f"holds the dimensions of {held}")
    else:
        count = 1
    header = records.ints(kind.dims_per_block * count, "dimensions").reshape(count, kind.dims_per_block)
    for index, row in enumerate(header):
        _plausible_dims(row[:3], _block_label(index, tuple(row[:3])) if multiblock else "dimensions")
        if kind.dims_per_block == 4 and not 1 <= row[3] <= 4096:
            raise _Mismatch(0, f"block {index}: {row[3]} is not a count of functions")
    real_type = np.dtype(order + ("f4" if real == 4 else "f8"))
    blocks = []
    for index, row in enumerate(header):
        dims = tuple(int(d) for d in row[:3])
        nvars = int(row[3]) if kind.dims_per_block == 4 else kind.nvars
        label = f"{_block_label(index, dims)}" if multiblock else "data"
        n = math.prod(dims)
        extra = None
        if kind.header_reals:
            extra = np.frombuffer(records.take(real * kind.header_reals, f"{label}: free-stream record"),
                                  real_type).astype(np.float64)
        planes_here = planes and dims[2] > 1
        slabs = dims[2] if planes_here else 1
        m = n // slabs
        per_point = nvars * real + (4 if iblank else 0)
        what = {"grid": "coordinates" + (" and IBLANK" if iblank else ""), "solution": "solution",
                "function": f"{nvars} functions"}[kind.name]
        parts = [records.take(per_point * m, f"{label}: {what}" + (f" of plane {k}" if planes_here else ""))
                 for k in range(slabs)]
        values = np.empty((nvars, n), np.float64)
        marks = np.empty(n, np.int32) if iblank else None
        for k, part in enumerate(parts):
            values[:, k * m:(k + 1) * m] = np.frombuffer(part, real_type, nvars * m).reshape(nvars, m)
            if iblank:
                marks[k * m:(k + 1) * m] = np.frombuffer(part, order + "i4", m, nvars * m * real)
        blocks.append(Block(dims, values, marks, extra))
    return blocks, records.pos


def _layouts(raw: bytes, kind: _Kind, planes: bool | None):
    """Every layout worth trying: (order, markers, multiblock, real, iblank, planes)."""
    for order in (">", "<"):
        for markers in (False, True):
            for multiblock in (False, True):
                for real in (4, 8):
                    for iblank in ((False, True) if kind.iblank else (False,)):
                        for plane_layout in ((False, True) if planes is None and markers else (bool(planes),)):
                            yield order, markers, multiblock, real, iblank, plane_layout


def read(path, kind: _Kind = GRID, planes: bool | None = None) -> PlotFile:
    """Reads a PLOT3D file of ``kind`` in whichever layout its bytes fit.

    A layout fits when it reads the whole file, leaving at most zero bytes of
    padding (some writers pad; the Blunt Fin solution file has 484). Exactly
    one layout must fit; where none does, the error is the one of the layout
    that fitted furthest (it names the block and the record).
    """
    path = Path(path)
    raw = path.read_bytes()
    fits, misses = [], []
    for layout in _layouts(raw, kind, planes):
        order, markers, multiblock, real, iblank, plane_layout = layout
        try:
            blocks, end = _parse(raw, kind, order, markers, multiblock, real, iblank, plane_layout)
        except _Mismatch as miss:
            misses.append((miss, layout))
            continue
        trailing = len(raw) - end
        if trailing and any(raw[end:]):
            misses.append((_Mismatch(end, f"{trailing:,} bytes follow the last block"), layout))
            continue
        fits.append(PlotFile(path, blocks, np.dtype(order + ("f4" if real == 4 else "f8")), markers, multiblock,
                             plane_layout, trailing))
    if planes is None and len(fits) == 2 and {f.planes for f in fits} == {False, True}:
        # A one-plane-thick block, or blocks whose plane and whole records coincide: the same values.
        fits = [f for f in fits if not f.planes]
    if len(fits) == 1:
        return fits[0]
    if len(fits) > 1:
        listing = "; ".join(f.describe() + (", several blocks" if f.multiblock else "") for f in fits)
        raise FileFormatError(f"{path}: ambiguous PLOT3D {kind.name} file: it reads as {listing}")
    raise FileFormatError(_diagnosis(path, raw, kind, misses))


def _diagnosis(path: Path, raw: bytes, kind: _Kind, misses: list) -> str:
    what = f"{path}: not a PLOT3D {kind.name} file"
    if len(raw) < 12:
        return f"{what}: {len(raw)} bytes are too few"
    # Layouts with record markers whose header fitted first: their lengths were checked, and a file
    # without markers seldom fits them by chance. Among those, the one that read furthest.
    best = max(misses, key=lambda item: (item[1][1] and item[0].progress > 0, item[0].progress), default=None)
    if best is None or best[0].progress == 0:
        return f"{what}: its first numbers are neither a block count nor dimensions of a 3-D block"
    miss, (order, markers, multiblock, real, iblank, planes) = best
    if not markers:
        sizes = _sizes_without_markers(raw, kind, order, multiblock)
        if sizes:
            return f"{what}: {sizes}; the file has {len(raw):,} bytes"
    framing = "with" if markers else "without"
    return f"{what} ({'several blocks, ' if multiblock else ''}{framing} record markers): {miss.message}"


def _sizes_without_markers(raw: bytes, kind: _Kind, order: str, multiblock: bool) -> str:
    """The file sizes the header announces, for an error about a file without markers."""
    records = _Records(raw, order, False)
    try:
        count = int(records.ints(1, "count")[0]) if multiblock else 1
        header = records.ints(kind.dims_per_block * count, "dimensions").reshape(count, kind.dims_per_block)
    except _Mismatch:
        return ""
    points = [math.prod(int(d) for d in row[:3]) for row in header]
    nvars = [int(row[3]) if kind.dims_per_block == 4 else kind.nvars for row in header]
    options = []
    for real in (4, 8):
        for iblank in ((False, True) if kind.iblank else (False,)):
            size = records.pos + sum(n * (v * real + 4 * iblank) + kind.header_reals * real
                                     for n, v in zip(points, nvars))
            options.append(f"{size:,} bytes as float{real * 8}{' with IBLANK' if iblank else ''}")
    dims = ", ".join("x".join(str(int(d)) for d in row[:3]) for row in header)
    blocks = f"{count} blocks ({dims})" if multiblock else f"a {dims} block"
    return f"{blocks} would take {', '.join(options[:-1])} or {options[-1]}"


# --- meshing ----------------------------------------------------------------

def _hexahedra(dims: tuple) -> np.ndarray:
    ni, nj, nk = dims
    i, j, k = np.meshgrid(np.arange(ni - 1), np.arange(nj - 1), np.arange(nk - 1), indexing="ij")
    base = (i + ni * (j + nj * k)).ravel()
    di, dj, dk = 1, ni, ni * nj
    return np.stack([base, base + di, base + di + dj, base + dj,
                     base + dk, base + di + dk, base + di + dj + dk, base + dj + dk], axis=1)


def _face_points(dims: tuple) -> np.ndarray:
    """Indices of the points on a block's six faces: the only ones another block can share."""
    on = np.zeros(dims[::-1], bool)  # (k, j, i): Fortran order of the flat index
    on[0], on[-1], on[:, 0], on[:, -1], on[:, :, 0], on[:, :, -1] = True, True, True, True, True, True
    return np.flatnonzero(on.ravel())


def _join_blocks(grid: PlotFile, offsets: np.ndarray, points: np.ndarray, variables: list) -> np.ndarray:
    """Global ids after joining coincident face points of different blocks (same position and the same
    values of the files' variables): each maps to its first occurrence, so the blocks' cells share faces
    there. Derived fields are not compared: vorticity differs across a block face by its one-sided
    differences, and takes the first block's value."""
    ids = np.arange(len(points))
    if len(grid.blocks) < 2:
        return ids
    candidates = np.concatenate([offset + _face_points(b.dims) for b, offset in zip(grid.blocks, offsets)])
    rows = np.column_stack([points[candidates]] + [values[:, candidates].T for values in variables])
    rows = np.ascontiguousarray(rows)
    _, first, inverse = np.unique(rows, axis=0, return_index=True, return_inverse=True)
    ids[candidates] = candidates[first[inverse.ravel()]]
    return ids


def _vorticity_magnitude(block: Block, velocity: np.ndarray) -> np.ndarray:
    """|curl u| on one block from derivatives along its grid lines (see the module docstring)."""
    n = velocity.shape[1]
    if min(block.dims) < 2:
        return np.zeros(n)
    shape = block.dims[::-1]  # (k, j, i) views of Fortran-ordered arrays
    xyz = [block.values[c].reshape(shape) for c in range(3)]
    uvw = [velocity[c].reshape(shape) for c in range(3)]
    # d(.)/d(xi, eta, zeta): axes 2, 1, 0 of the (k, j, i) views.
    jac = np.empty((n, 3, 3))
    grad = np.empty((n, 3, 3))
    for a, axis in enumerate((2, 1, 0)):
        for c in range(3):
            jac[:, c, a] = np.gradient(xyz[c], axis=axis).ravel()
            grad[:, c, a] = np.gradient(uvw[c], axis=axis).ravel()
    det = np.linalg.det(jac)
    regular = det != 0
    dudx = np.zeros((n, 3, 3))
    with np.errstate(all="ignore"):
        dudx[regular] = grad[regular] @ np.linalg.inv(jac[regular])
    curl = np.stack([dudx[:, 2, 1] - dudx[:, 1, 2], dudx[:, 0, 2] - dudx[:, 2, 0], dudx[:, 1, 0] - dudx[:, 0, 1]])
    return np.sqrt((curl ** 2).sum(axis=0))


def derived_quantities(solution: PlotFile, grid: PlotFile, gas_constant: float = GAS_CONSTANT,
                       gamma: float = GAMMA, keep_nonfinite: bool = False) -> tuple[dict, list]:
    """Point fields of a solution, block after block (see the module docstring), and notes on any
    derived field left out (``keep_nonfinite``: kept, non-finite values and all, named in a note)."""
    q = solution.values
    rho, momentum, energy = q[0], q[1:4], q[4]
    fields = {"density": rho, "momentum": np.sqrt((momentum ** 2).sum(axis=0)), "energy": energy}
    notes = []
    with np.errstate(all="ignore"):
        u = momentum / rho
        u2 = (u ** 2).sum(axis=0)
        pressure = (gamma - 1.0) * (energy - 0.5 * rho * u2)
        vorticity = np.concatenate([_vorticity_magnitude(g, s.values[1:4] / s.values[0])
                                    for g, s in zip(grid.blocks, solution.blocks)])
        derived = {
            "velocity_magnitude": np.sqrt(u2),
            "pressure": pressure,
            "temperature": pressure / (rho * gas_constant),
            "enthalpy": gamma * (energy / rho - 0.5 * u2),
            "mach_number": np.sqrt(u2) / np.sqrt(gamma * pressure / rho),
            "vorticity_magnitude": vorticity,
        }
    starts = np.cumsum([0] + [math.prod(b.dims) for b in solution.blocks])
    for name, values in derived.items():
        bad = np.flatnonzero(~np.isfinite(values))
        if len(bad):
            block = int(np.searchsorted(starts, bad[0], side="right") - 1)
            where = f"block {block} point {int(bad[0] - starts[block])}" if len(solution.blocks) > 1 \
                else f"point {int(bad[0])}"
            cause = "density 0" if rho[bad[0]] == 0 else "negative pressure" if pressure[bad[0]] < 0 \
                else "values out of range"
            if keep_nonfinite:
                notes.append(f"{name}: not finite at {len(bad):,} points ({cause} at {where}), masked")
                fields[name] = values
            else:
                notes.append(f"{name} not derived: not finite at {len(bad):,} points ({cause} at {where})")
        else:
            fields[name] = values
    return fields, notes


def _require_finite(plot: PlotFile, names: tuple, used: np.ndarray, offsets: np.ndarray) -> None:
    """Non-finite values at used points, named by file, block, variable and point."""
    values = plot.values
    bad = ~np.isfinite(values[:, used])
    if bad.any():
        var, column = (int(i[0]) for i in np.nonzero(bad))
        point = int(used[column])
        block = int(np.searchsorted(offsets, point, side="right") - 1)
        where = f"block {block}: " if plot.multiblock else ""
        name = names[var] if var < len(names) else f"variable {var}"
        raise NonFiniteError(f"{plot.path}: {where}{name}[{point - offsets[block]}] = {values[var, point]} "
                             "is not finite")


def _matching(grid: PlotFile, other: PlotFile, role: str) -> None:
    if len(other.blocks) != len(grid.blocks):
        count = len(other.blocks)
        raise FileFormatError(f"{other.path}: the {role} has {count} block{'s' if count > 1 else ''}, the grid "
                              f"{grid.path.name} has {len(grid.blocks)}")
    for index, (g, o) in enumerate(zip(grid.blocks, other.blocks)):
        if g.dims != o.dims:
            raise FileFormatError(f"{other.path}: block {index}: {role} dimensions {o.dims} do not match "
                                  f"the grid's {g.dims}")


def _function_names(function: Path, count: int, names) -> list:
    if names is None:
        listing = function.with_suffix(".nam")
        if listing.is_file():
            names = [line.strip() for line in listing.read_text(errors="replace").splitlines() if line.strip()]
            if len(names) != count:
                raise FileFormatError(f"{listing}: names {len(names)} functions, {function.name} holds {count}")
        else:
            return [f"function_{i + 1}" for i in range(count)]
    if isinstance(names, str) or not all(isinstance(n, str) and n for n in names):
        raise InvalidArgumentError(f"function_names: expected a list of non-empty names, got {names!r}")
    names = list(names)
    if len(names) != count or len(set(names)) != count:
        raise InvalidArgumentError(f"function_names: {function.name} holds {count} functions, "
                                   f"got {len(names)} names{' with repeats' if len(set(names)) != len(names) else ''}")
    return names


def load_plot3d(xyz, q=None, *, function=None, function_names=None, planes: bool | None = None,
                gas_constant: float = GAS_CONSTANT, gamma: float = GAMMA, threads: int = 0,
                nonfinite: str = "skip") -> TetMesh:
    """A PLOT3D grid with its solution and function files as a tetrahedral mesh (see the module
    docstring); ``nonfinite`` as :func:`tetvol.load` takes it, for the derived fields."""
    from .io import nonfinite_mode
    xyz = regular_file(path_argument(xyz, "xyz"), FileFormatError)
    threads = thread_count(threads)
    mask = nonfinite_mode(nonfinite) == "mask"
    # Checked before the grid is read, so that their errors name the right file.
    if q is not None:
        q = regular_file(path_argument(q, "q"), FileFormatError, role="q, the PLOT3D solution file")
    if function is not None:
        function = regular_file(path_argument(function, "function"), FileFormatError,
                                role="the PLOT3D function file")
    if planes is not None and not isinstance(planes, bool):
        raise InvalidArgumentError(f"planes: expected True, False or None, got {planes!r}")
    gas_constant = finite(gas_constant, "gas_constant")
    gamma = finite(gamma, "gamma")
    if gas_constant <= 0 or gamma <= 1:
        raise InvalidArgumentError(f"gas_constant must be > 0 and gamma > 1, got {gas_constant} and {gamma}")

    grid = read(xyz, GRID, planes)
    sizes = [math.prod(b.dims) for b in grid.blocks]
    offsets = np.cumsum([0] + sizes)
    described = ", ".join(_block_label(i, b.dims) for i, b in enumerate(grid.blocks))
    notes = [f"PLOT3D grid, {len(grid.blocks)} block{'s' if len(grid.blocks) > 1 else ''}: {described}; "
             f"{grid.describe()}"]
    if grid.trailing:
        notes.append(f"{xyz.name}: ignored {grid.trailing} trailing zero bytes")

    fields, sources = {}, []
    if q is not None:
        solution = read(q, SOLUTION, planes)
        sources.append(solution)
        _matching(grid, solution, "solution")
        if solution.trailing:
            notes.append(f"{q.name}: ignored {solution.trailing} trailing zero bytes")
    if function is not None:
        functions = read(function, FUNCTION, planes)
        _matching(grid, functions, "function file")
        counts = {b.values.shape[0] for b in functions.blocks}
        if len(counts) != 1:
            raise FileFormatError(f"{function}: blocks hold different numbers of functions ({sorted(counts)})")
        names = _function_names(function, counts.pop(), function_names)
        sources.append(functions)

    # Cells: each block's hexahedra without those touching a blanked point.
    hexes, left_out, blanked = [], 0, 0
    for block, offset in zip(grid.blocks, offsets):
        if min(block.dims) < 2:
            notes.append(f"{_block_label(len(hexes), block.dims)} has no cells")
            hexes.append(np.empty((0, 8), np.int64))
            continue
        cells = _hexahedra(block.dims)
        if block.iblank is not None:
            hidden = block.iblank == 0
            blanked += int(hidden.sum())
            keep = ~hidden[cells].any(axis=1)
            left_out += int(len(cells) - keep.sum())
            cells = cells[keep]
        hexes.append(cells + offset)
    hexes = np.concatenate(hexes)
    if grid.blocks[0].iblank is not None:
        notes.append(f"IBLANK: {blanked:,} blanked points; {left_out:,} cells touching them left out")
    if len(hexes) == 0:
        raise FileFormatError(f"{xyz}: the grid has no cells" + (" that are not blanked" if left_out else ""))
    used = np.unique(hexes)

    points = grid.values.T
    _require_finite(grid, ("x", "y", "z"), used, offsets)
    if q is not None:
        _require_finite(solution, ("density", "x-momentum", "y-momentum", "z-momentum", "energy"), used, offsets)
        derived, derived_notes = derived_quantities(solution, grid, gas_constant, gamma, keep_nonfinite=mask)
        fields.update(derived)
        notes += derived_notes
        mach, alpha, reynolds, time = (float(x) for x in solution.blocks[0].header)
        notes.append(f"free stream: Mach {mach:g}, alpha {alpha:g}, Re {reynolds:g}, time {time:g}")
    if function is not None:
        _require_finite(functions, tuple(names), used, offsets)
        for name, column in zip(names, functions.values):
            if name in fields:
                raise FileFormatError(f"{function}: function '{name}' has the name of a solution field")
            fields[name] = column

    # Only used points travel on (blanked regions may hold anything), renumbered in file order.
    variables = [plot.values for plot in sources]
    ids = _join_blocks(grid, offsets, points, variables)
    joined = int((ids != np.arange(len(ids)))[used].sum())
    if joined:
        notes.append(f"joined {joined:,} points shared by block faces")
    hexes = ids[hexes]
    used = np.unique(hexes)
    compact = np.full(len(points), -1, np.int64)
    compact[used] = np.arange(len(used))
    hexes = compact[hexes]
    points = np.ascontiguousarray(points[used])
    fields = {name: np.ascontiguousarray(values[used]) for name, values in fields.items()}
    tets = _core.split_cells("hexahedron", np.ascontiguousarray(hexes, dtype=np.int64), points)
    notes.append(f"split {len(hexes):,} hexahedra into {len(tets):,} tets")
    if mask:
        from .io import mask_nonfinite
        tets, fields, _ = mask_nonfinite(points, tets, fields, {}, notes, xyz)
    try:
        return TetMesh(points, tets, fields, threads=threads, notes=notes)
    except TetvolError as error:  # from validation: name the file too
        raise type(error)(f"{xyz}: {error}") from None
