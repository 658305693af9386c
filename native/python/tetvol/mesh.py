# SPDX-License-Identifier: GPL-3.0-or-later
"""The tetrahedral mesh and its validation report."""
from __future__ import annotations

import dataclasses
from typing import Mapping

import numpy as np

from . import _core
from ._checks import finite_vector, flag, real, real_array, thread_count
from .errors import InvalidArgumentError


@dataclasses.dataclass(frozen=True)
class MeshReport:
    """What validation found in a mesh and what it fixed.

    Counts of handled problems: ``duplicate_points`` (same position and values
    as an earlier point: merged), ``conflicting_duplicates`` (same position,
    different values: kept apart, so the faces between them are boundary and
    the field may jump there), ``collapsed_tets`` (left with a repeated vertex
    by merging, i.e. with an edge of zero length: dropped), ``zero_volume_tets`` (kept; they carry no weight
    in gradients), ``sliver_tets`` (quality below 1e-4), ``inverted_tets``
    (re-oriented), ``hanging_faces`` (boundary faces lying against another
    boundary face: non-conforming interfaces, rendered as boundary),
    ``inconsistent_neighbors`` (adjacent tets on the same side of their shared
    face: overlapping cells), ``components`` (face-connected parts).
    ``notes`` holds what a file reader skipped or converted.
    ``grid_error`` (meshes from :func:`tetvol.from_grid`, else None): for an
    adaptive mesh (``tolerance`` > 0), the largest deviation from the grid's
    trilinear interpolant that the measure counted in a tet left linear (at
    most the tolerance; tets rendering their cell's trilinear interpolant
    have none); 0 for the full split (every node a vertex).
    """

    num_points: int
    num_tets: int
    used_points: int
    duplicate_points: int
    conflicting_duplicates: int
    collapsed_tets: int
    zero_volume_tets: int
    removed_flat_tets: int
    sliver_tets: int
    inverted_tets: int
    interior_faces: int
    boundary_faces: int
    hanging_faces: int
    inconsistent_neighbors: int
    components: int
    min_quality: float
    bounds_min: tuple
    bounds_max: tuple
    notes: tuple = ()
    grid_error: float | None = None

    def as_dict(self) -> dict:
        out = dataclasses.asdict(self)
        out["notes"] = list(self.notes)
        return out

    def format(self) -> str:
        """The report as aligned lines of text, as `python -m tetvol info` prints it."""
        lines = [
            f"points                 {self.num_points:>12,}  ({self.used_points:,} used)",
            f"tetrahedra             {self.num_tets:>12,}",
            f"boundary faces         {self.boundary_faces:>12,}",
            f"components             {self.components:>12,}",
            f"duplicate points       {self.duplicate_points:>12,}  merged",
            f"conflicting duplicates {self.conflicting_duplicates:>12,}  same position, other values: kept apart",
            f"collapsed tets         {self.collapsed_tets:>12,}  zero-length edge after merging: dropped",
            f"zero-volume tets       {self.zero_volume_tets:>12,}  found",
            f"removed flat tets      {self.removed_flat_tets:>12,}  lying in the boundary: dropped",
            f"sliver tets            {self.sliver_tets:>12,}  quality < 1e-4",
            f"inverted tets          {self.inverted_tets:>12,}  re-oriented",
            f"hanging faces          {self.hanging_faces:>12,}  treated as boundary",
            f"overlapping neighbours {self.inconsistent_neighbors:>12,}",
            f"min quality            {self.min_quality:>12.3g}  (1 = regular tet)",
            "bounds                 " + _format_bounds(self.bounds_min, self.bounds_max),
        ]
        lines += [f"note: {note}" for note in self.notes]
        return "\n".join(lines)


def _format_bounds(lo, hi) -> str:
    return "(" + ", ".join(f"{v:.6g}" for v in lo) + ") to (" + ", ".join(f"{v:.6g}" for v in hi) + ")"


def _as_array(values, name: str) -> np.ndarray:
    try:
        return np.asarray(values)
    except (TypeError, ValueError):  # ragged nesting, or an object NumPy cannot read
        raise InvalidArgumentError(f"{name}: expected an array of numbers, got {type(values).__name__}") from None


def _mapping(value, name: str) -> dict:
    """``value`` (None: empty) as a dict; a list or string has no field names."""
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise InvalidArgumentError(f"{name}: expected a mapping of field names to arrays, got {type(value).__name__}")
    return dict(value)


def _notes(notes) -> tuple:
    """Reader notes, as strings (a lone string would split into characters)."""
    try:
        items = None if isinstance(notes, str) else tuple(notes)
    except TypeError:  # not iterable
        items = None
    if items is None or not all(isinstance(note, str) for note in items):
        raise InvalidArgumentError(f"notes: expected a sequence of strings, got {notes!r}")
    return items


def _float_array(values, name: str, ndim: int, trailing: int | None = None) -> np.ndarray:
    array = _as_array(values, name)
    if array.dtype.kind not in "fiub" or array.dtype.kind == "b":
        raise InvalidArgumentError(f"{name}: expected numbers, got an array of dtype {array.dtype}")
    if array.ndim != ndim or (trailing is not None and array.shape[-1] != trailing):
        want = "(n,)" if ndim == 1 else f"(n, {trailing})"
        raise InvalidArgumentError(f"{name}: expected an array of shape {want}, got {array.shape}")
    return np.ascontiguousarray(array, dtype=np.float64)


def _index_array(values, name: str) -> np.ndarray:
    array = _as_array(values, name)
    if array.ndim != 2 or array.shape[1] != 4:
        raise InvalidArgumentError(f"{name}: expected an array of shape (m, 4), got {array.shape}")
    if array.dtype.kind not in "iu":
        raise InvalidArgumentError(f"{name}: expected integer vertex indices, got an array of dtype {array.dtype}")
    if array.dtype.kind == "u" and array.size and array.max() > np.iinfo(np.int64).max:
        raise InvalidArgumentError(f"{name}: index {array.max()} is too large")
    return np.ascontiguousarray(array, dtype=np.int64)


class TetMesh:
    """A validated tetrahedral mesh with scalar fields on its points and cells.

    ``points`` (N, 3) and ``tets`` (M, 4) vertex indices, VTK_TETRA order;
    ``point_data`` maps field names to (N,) arrays, linear in each tet;
    ``cell_data`` maps names to (M,) arrays, one value per tet, constant in it
    (a finite-volume code's cell-centred data): rendered as such, with each
    face between tets the jump it is; tets dropped by validation take their
    values with them. A name is a point field or a cell field, not both.
    Construction validates the
    input (raising a subclass of :class:`tetvol.errors.MeshError` that names
    the array, the index and the value), fixes what can be fixed, builds the
    face adjacency and the render-time arrays. ``report`` says what it found.
    The arrays exposed are read-only views of the validated (fixed) mesh.
    ``point_gradients`` optionally gives (N, 3) shading gradients for a field
    instead of the Green–Gauss estimate over this mesh.
    """

    def __init__(self, points, tets, point_data: Mapping[str, object] | None = None, *, threads: int = 0,
                 reorder: bool = True, point_gradients: Mapping[str, object] | None = None, notes=(),
                 cell_data: Mapping[str, object] | None = None):
        points = _float_array(points, "points", 2, 3)
        tets = _index_array(tets, "tets")
        point_data = _mapping(point_data, "point_data")
        cell_data = _mapping(cell_data, "cell_data")
        point_gradients = _mapping(point_gradients, "point_gradients")
        threads = thread_count(threads)
        reorder = flag(reorder, "reorder")
        notes = _notes(notes)
        fields = {}
        for name, values in point_data.items():
            if not isinstance(name, str) or not name:
                raise InvalidArgumentError(f"point_data: field names must be non-empty strings, got {name!r}")
            array = _float_array(values, f"point_data[{name!r}]", 1)
            if array.shape[0] != points.shape[0]:
                raise InvalidArgumentError(
                    f"point_data[{name!r}]: expected {points.shape[0]} values (one per point), got {array.shape[0]}")
            fields[name] = array
        gradients = {}
        for name, values in point_gradients.items():
            if name not in fields:
                raise InvalidArgumentError(f"point_gradients[{name!r}]: no point_data field of that name")
            gradients[name] = _float_array(values, f"point_gradients[{name!r}]", 2, 3)
        cells = {}
        for name, values in cell_data.items():
            if not isinstance(name, str) or not name:
                raise InvalidArgumentError(f"cell_data: field names must be non-empty strings, got {name!r}")
            cells[name] = _float_array(values, f"cell_data[{name!r}]", 1)
        self._native = _core.TetMesh(points, tets, fields, threads, reorder, gradients, cells)
        self._field_order = list(point_data.keys())
        self._cell_order = list(cell_data.keys())
        self._report = MeshReport(**self._native.report, notes=tuple(notes))

    @classmethod
    def _from_native(cls, native, field_order, notes=(), grid_error=None) -> "TetMesh":
        """A mesh the core built and validated itself (tetvol.from_grid)."""
        mesh = cls.__new__(cls)
        mesh._native = native
        mesh._field_order = list(field_order)
        mesh._cell_order = []
        mesh._report = MeshReport(**native.report, notes=tuple(notes), grid_error=grid_error)
        return mesh

    def _with_notes(self, notes) -> "TetMesh":
        """This mesh, its report's notes followed by ``notes`` (a reader's, for a mesh built otherwise)."""
        self._report = dataclasses.replace(self._report, notes=self._report.notes + _notes(notes))
        return self

    @property
    def points(self) -> np.ndarray:
        return self._native.points

    @property
    def tets(self) -> np.ndarray:
        return self._native.tets

    @property
    def neighbors(self) -> np.ndarray:
        """(M, 4) face references ``4 * tet + face`` across each face (face k is opposite vertex k), -1 on the boundary."""
        return self._native.neighbors

    @property
    def point_data(self) -> dict:
        return {name: self._native.field(name) for name in self._field_order}

    @property
    def field_names(self) -> list:
        """The point fields' names (cell_field_names: the cell fields')."""
        return list(self._field_order)

    @property
    def cell_data(self) -> dict:
        """Cell fields: name -> (M,) values, one per tet of ``tets``."""
        return {name: self._native.cell_field(name) for name in self._cell_order}

    def field_values(self, name: str) -> np.ndarray:
        """The values of one point field (N,) or cell field (M,), by name."""
        if name in self._cell_order:
            return self._native.cell_field(name)
        return self._native.field(self.resolve_field(name))

    @property
    def cell_field_names(self) -> list:
        return list(self._cell_order)

    def is_cell_field(self, name: str) -> bool:
        return name in self._cell_order

    def cell_data_to_points(self, names=None, *, threads: int = 0) -> "TetMesh":
        """A mesh with the cell fields ``names`` (None: all) moved to its points: at each point the
        average of the values of the tets around it, weighted by their volumes (a plain average where
        they all have zero volume), so that isosurfaces and smooth rendering work. The fields keep their
        names; the report notes which were moved. This mesh stays as it is."""
        names = self.cell_field_names if names is None else ([names] if isinstance(names, str) else list(names))
        for name in names:
            if name not in self._cell_order:
                known = ", ".join(self._cell_order) or "none"
                raise InvalidArgumentError(f"cell field {name!r} not found; the mesh has: {known}")
        points, tets = np.asarray(self.points), np.asarray(self.tets)
        corners = points[tets]
        volume = np.abs(np.einsum("ij,ij->i", corners[:, 1] - corners[:, 0],
                                  np.cross(corners[:, 2] - corners[:, 0], corners[:, 3] - corners[:, 0]))) / 6.0
        at = tets.ravel()
        weight = np.bincount(at, np.repeat(volume, 4), minlength=len(points))
        count = np.bincount(at, minlength=len(points))
        flat = weight == 0  # only zero-volume tets around (or an unused point): a plain average
        moved = {}
        for name in names:
            values = np.asarray(self._native.cell_field(name))
            summed = np.bincount(at, np.repeat(volume * values, 4), minlength=len(points))
            plain = np.bincount(at, np.repeat(values, 4), minlength=len(points))
            with np.errstate(invalid="ignore", divide="ignore"):
                moved[name] = np.where(flat, plain / np.maximum(count, 1), summed / np.where(flat, 1.0, weight))
        point_data = {**self.point_data, **moved}
        cell_data = {name: values for name, values in self.cell_data.items() if name not in moved}
        notes = self._report.notes + (f"cell data moved to the points (volume-weighted average): "
                                      f"{', '.join(moved)}",) if moved else self._report.notes
        return TetMesh(points, tets, point_data, cell_data=cell_data, threads=threads, notes=notes)

    @property
    def report(self) -> MeshReport:
        return self._report

    @property
    def num_points(self) -> int:
        return self._report.num_points

    @property
    def num_tets(self) -> int:
        return self._report.num_tets

    @property
    def bytes_per_tet(self) -> float:
        """Render-time memory per tet for one field: records, vertex data, boundary faces and BVH."""
        return self._native.bytes_per_tet

    @property
    def trilinear_cells(self) -> int:
        """Grid cells rendered by their trilinear interpolant (``from_grid(..., tolerance=)``; 0 otherwise)."""
        return int(self._native.trilinear_cells)

    @property
    def tet_cells(self) -> np.ndarray:
        """Per tet, the grid cell (a row of ``cell_points``) whose trilinear interpolant it renders, or -1
        for a tet rendered by its own linear interpolant (``from_grid``; all -1 for other meshes)."""
        return self._native.tet_cells

    @property
    def cell_points(self) -> np.ndarray:
        """(trilinear_cells, 8): each trilinear cell's corners as points, by the corner's grid parity
        ``(i & 1) << 2 | (j & 1) << 1 | (k & 1)``."""
        return self._native.cell_points

    @property
    def memory_bytes(self) -> int:
        """Host memory this mesh holds: the validated arrays, the render arrays and the fields prepared
        so far."""
        return int(self._native.memory_bytes)

    @property
    def preprocessing_seconds(self) -> float:
        """Validation, adjacency and render geometry; per-field work is counted by the render."""
        return self._native.construction_seconds + self._native.geometry_seconds

    def resolve_field(self, field: str | None) -> str:
        """The field a render uses: the one named (a point or a cell field; a vector's or tensor's
        ``name:i`` is its component i and ``name:magnitude`` or ``name`` its magnitude), else the first point
        field that varies, else the first cell field that varies, else the first field (a file's
        first array is often a constant, as the LOX post's density of 1, which renders as an even fog)."""
        if field is None:
            names = self._field_order + self._cell_order
            if not names:
                raise InvalidArgumentError("the mesh has no point or cell data to render")
            return next((name for name in names if self._varies(name)), names[0])
        if field not in self._field_order and field not in self._cell_order:
            whole = field.removesuffix(":magnitude")   # a vector's magnitude is stored under its own name
            if whole != field and f"{whole}:0" in self._field_order + self._cell_order:
                return self.resolve_field(whole)
            known = ", ".join(self._field_order + [f"{name} (cells)" for name in self._cell_order]) or "none"
            raise InvalidArgumentError(f"field {field!r} not found; the mesh has: {known}")
        return field

    def _varies(self, name: str) -> bool:
        """Whether a field takes more than one finite value (kept: fields do not change)."""
        cache = self.__dict__.setdefault("_varies_cache", {})
        if name not in cache:
            values = self.field_values(name)
            finite = values[np.isfinite(values)]
            cache[name] = finite.size > 0 and bool(finite.min() < finite.max())
        return cache[name]

    def tet_gradients(self, field: str | None = None, threads: int = 0) -> np.ndarray:
        """(M, 3) gradient of the linear interpolant in each tet (zero in flat tets)."""
        return self._native.tet_gradients(self.resolve_field(field), thread_count(threads))

    def vertex_gradients(self, field: str | None = None, threads: int = 0) -> np.ndarray:
        """(N, 3) vertex gradients used for shading: the given ``point_gradients``, else Green–Gauss
        (volume-weighted) over the mesh; see native/src/mesh/gradients.h."""
        return self._native.vertex_gradients(self.resolve_field(field), thread_count(threads))

    def locate(self, point, threads: int = 0) -> int:
        """Index of the tet that contains ``point``, or -1."""
        # A NaN coordinate fails every inside test in a way the walk does not expect: refused here.
        point = finite_vector(point, "locate point", 3)
        return self._native.locate(point.tolist(), thread_count(threads))

    def probe(self, points, field: str | None = None, *, outside: float = np.nan, threads: int = 0) -> np.ndarray:
        """The field's values at ``points`` ((n, 3), or one point), as the renderer sees it: a point
        field interpolated linearly in the tet holding each point, a cell field its tet's value;
        ``outside`` (NaN by default) where a point lies in no tet. ``field``: as for render (None:
        the first that varies)."""
        name = self.resolve_field(field)
        single = np.ndim(points) == 1
        where = real_array(np.atleast_2d(points) if single else points, "probe points", "an (n, 3) array of numbers")
        if where.ndim != 2 or where.shape[1] != 3:
            raise InvalidArgumentError(f"probe points: expected an array of shape (n, 3), got {where.shape}")
        outside = real(outside, "probe outside")
        tets, weights = self._native.locate_points(np.ascontiguousarray(where, dtype=np.float64),
                                                   thread_count(threads))
        values = self.field_values(name)
        found = tets >= 0
        out = np.full(len(where), outside, dtype=np.float64)
        if name in self._cell_order:
            out[found] = values[tets[found]]
        else:
            corners = self._native.tets[tets[found]]
            out[found] = np.einsum("ij,ij->i", weights[found], values[corners])
        return out[0] if single else out

    def __repr__(self) -> str:
        fields = ", ".join(self._field_order + [f"{name} (cells)" for name in self._cell_order]) or "no fields"
        return f"TetMesh({self.num_points:,} points, {self.num_tets:,} tets; {fields})"
