# SPDX-License-Identifier: GPL-3.0-or-later
"""Time series of meshes: a ParaView ``.pvd`` collection or a numbered run of files
(``flow_0001.vtu``, ``flow_0002.vtu``, ...), one mesh per step, loaded when asked for.

``load_series(source)`` takes a ``.pvd`` file, one file of a numbered run (the
run is every file in its folder with the same name around the last group of
digits), a glob pattern (``"out/step_*.vtu"``), or a list of paths. A step's
time is the ``timestep`` of its ``.pvd`` entry, else the number in its name,
else its position. A ``.pvd`` step of several parts (the pieces a parallel run writes) is one
mesh of them joined. Loading is lazy; the last few meshes are kept.
"""
from __future__ import annotations

import bisect
import collections
import glob
import math
import re
import xml.etree.ElementTree as ElementTree
from pathlib import Path

import numpy as np

from ._checks import path_argument, regular_file, thread_count
from .errors import FileFormatError, InvalidArgumentError
from .io import cell_data_mode, load, nonfinite_mode

_DIGITS = re.compile(r"^(.*?)(\d+)(\D*)$")


class MeshSeries:
    """Steps of a time series: ``paths`` (per step a file, or a tuple of the files of a ``.pvd``
    step's parts) and ``times`` (increasing), ``len(series)``, ``series[i]`` (the mesh of step i,
    loaded on first use), ``series.step_at(time)`` (the last step at or before ``time``, the first
    before it), ``series.at(time)`` and ``series.render(...)`` (its frames into files)."""

    def __init__(self, paths, times, *, keep: int = 2, **load_options):
        self.paths = tuple(paths)
        self.times = tuple(float(t) for t in times)
        self._options = load_options
        self._keep = keep
        self._cache = collections.OrderedDict()

    def __len__(self) -> int:
        return len(self.paths)

    def __getitem__(self, step: int):
        if isinstance(step, bool) or not isinstance(step, int):
            raise InvalidArgumentError(f"series step: expected an integer, got {step!r}")
        if not -len(self) <= step < len(self):
            raise InvalidArgumentError(f"series step {step} out of range: the series has {len(self)} steps")
        step %= len(self)
        mesh = self._cache.pop(step, None)
        if mesh is None:
            mesh = load_step(self.paths[step], **self._options)
        self._cache[step] = mesh
        while len(self._cache) > self._keep:
            self._cache.popitem(last=False)
        return mesh

    def render(self, out, camera=None, width=None, height=None, **options) -> list:
        """Renders the series' frames into files named by the pattern ``out``, here or on a Dask
        cluster: :func:`tetvol.render_series`, which takes the options."""
        from .series_render import render_series
        return render_series(self, out, camera, width, height, **options)

    def step_at(self, time: float) -> int:
        return max(0, bisect.bisect_right(self.times, float(time)) - 1)

    def at(self, time: float):
        return self[self.step_at(time)]

    def __repr__(self) -> str:
        span = f"t = {self.times[0]:g} to {self.times[-1]:g}" if self.times else "empty"
        return f"MeshSeries({len(self)} steps, {span})"


def numbered_run(path: Path) -> list:
    """(number, path) of the files beside ``path`` with its name but another number, sorted by
    number; [] if the name holds no digits."""
    match = _DIGITS.match(path.name)
    if not match:
        return []
    head, _, tail = match.groups()
    pattern = re.compile(re.escape(head) + r"(\d+)" + re.escape(tail) + "$")
    run = []
    for candidate in path.parent.iterdir():
        found = pattern.match(candidate.name)
        if found and candidate.is_file():
            run.append((int(found.group(1)), candidate))
    numbers = [n for n, _ in run]
    if len(set(numbers)) != len(numbers):  # flow_1.vtu and flow_01.vtu
        repeated = sorted({n for n in numbers if numbers.count(n) > 1})
        raise FileFormatError(f"{path}: the run of files named like it has step {repeated[0]} twice")
    return sorted(run)


def _pvd_steps(path: Path) -> list:
    try:
        root = ElementTree.parse(path).getroot()
    except (ElementTree.ParseError, UnicodeDecodeError, ValueError) as error:
        raise FileFormatError(f"{path}: not a readable .pvd (XML) file ({error})") from None
    if root.tag != "VTKFile" or root.get("type") != "Collection" or root.find("Collection") is None:
        raise FileFormatError(f"{path}: not a ParaView collection (expected <VTKFile type=\"Collection\">"
                              "<Collection> ...)")
    steps = {}
    for index, entry in enumerate(root.find("Collection").iter("DataSet")):
        where = f"{path}: DataSet {index}"
        name = entry.get("file")
        if not name:
            raise FileFormatError(f"{where} names no file")
        try:
            time = float(entry.get("timestep", index))
        except ValueError:
            raise FileFormatError(f"{where}: timestep {entry.get('timestep')!r} is not a number") from None
        if not math.isfinite(time):
            raise FileFormatError(f"{where}: timestep {time} is not finite")
        file = regular_file(path.parent / name, FileFormatError, role=f"DataSet {index} of {path.name}")
        steps.setdefault(time, []).append(file)
    if not steps:
        raise FileFormatError(f"{path}: the collection lists no DataSet")
    # The parts of a step (the pieces of a parallel run, or several groups) are joined into one mesh.
    return sorted((time, files[0] if len(files) == 1 else tuple(files)) for time, files in steps.items())


def load_step(path, **options):
    """The mesh of one step: a file (:func:`tetvol.load`), or the parts of a ``.pvd`` step (a tuple
    of files) joined into one mesh (:func:`join_parts`)."""
    if isinstance(path, tuple):
        return join_parts(path, **options)
    return load(path, **options)


def join_parts(paths, **options):
    """One mesh of the parts ``paths`` (each read by :func:`tetvol.load`), their points and tets
    side by side: where parts share points (the pieces of a parallel run meet at faces) the mesh
    merges coincident points, so the pieces join into one volume. The fields every part has are
    kept; a part with no volume cells (a surface among the pieces) is left out with a note."""
    from .errors import NoVolumeCellsError
    from .mesh import TetMesh
    meshes, notes = [], []
    for path in paths:
        try:
            meshes.append((path, load(path, **options)))
        except NoVolumeCellsError as error:
            notes.append(f"left out part {Path(path).name}: {error}")
    if not meshes:
        raise NoVolumeCellsError(f"{Path(paths[0]).parent}: none of the step's {len(paths)} parts "
                                 f"({', '.join(Path(p).name for p in paths)}) holds volume cells")
    point_names = [n for n in meshes[0][1].field_names if all(n in m.field_names for _, m in meshes)]
    cell_names = [n for n in meshes[0][1].cell_field_names if all(n in m.cell_field_names for _, m in meshes)]
    for path, mesh in meshes:
        dropped = sorted(set(mesh.field_names + mesh.cell_field_names) - set(point_names + cell_names))
        if dropped:
            notes.append(f"part {Path(path).name}: left out {', '.join(dropped)} (not in every part)")
    offsets = np.cumsum([0] + [m.num_points for _, m in meshes[:-1]])
    points = np.concatenate([m.points for _, m in meshes])
    tets = np.concatenate([m.tets.astype(np.int64) + offset for (_, m), offset in zip(meshes, offsets)])
    point_data = {n: np.concatenate([m.field_values(n) for _, m in meshes]) for n in point_names}
    cell_data = {n: np.concatenate([m.cell_data[n] for _, m in meshes]) for n in cell_names}
    notes.insert(0, f"joined {len(meshes)} parts")
    return TetMesh(points, tets, point_data, cell_data=cell_data, threads=options.get("threads", 0), notes=notes)


def load_series(source, *, cell_data: str = "cells", threads: int = 0, keep: int = 2,
                nonfinite: str = "skip") -> MeshSeries:
    """The time series ``source`` names (see the module docstring); meshes load with
    :func:`tetvol.load` and ``cell_data``, ``threads`` and ``nonfinite``; ``keep`` meshes stay
    loaded."""
    threads = thread_count(threads)
    cell_data = cell_data_mode(cell_data)
    nonfinite = nonfinite_mode(nonfinite)
    if isinstance(keep, bool) or not isinstance(keep, int) or keep < 1:
        raise InvalidArgumentError(f"keep: expected a positive integer, got {keep!r}")
    options = dict(cell_data=cell_data, threads=threads, nonfinite=nonfinite)
    if isinstance(source, (list, tuple)):
        if not source:
            raise InvalidArgumentError("load_series: the list of files is empty")
        paths = [regular_file(path_argument(p, "series file"), FileFormatError) for p in source]
        return MeshSeries(paths, range(len(paths)), keep=keep, **options)
    text = str(path_argument(source, "source"))
    if any(c in text for c in "*?["):
        paths = sorted(Path(p) for p in glob.glob(text))
        if not paths:
            raise FileFormatError(f"{text}: no files match")
        numbers = [_DIGITS.match(p.name) for p in paths]
        if all(numbers):
            pairs = sorted((int(m.group(2)), p) for m, p in zip(numbers, paths))
            return MeshSeries([p for _, p in pairs], [n for n, _ in pairs], keep=keep, **options)
        return MeshSeries(paths, range(len(paths)), keep=keep, **options)
    path = regular_file(Path(text), FileFormatError)
    if path.suffix.lower() == ".pvd":
        steps = _pvd_steps(path)
        return MeshSeries([p for _, p in steps], [t for t, _ in steps], keep=keep, **options)
    run = numbered_run(path)
    if not run:
        raise FileFormatError(f"{path}: not a .pvd collection and its name has no step number")
    return MeshSeries([p for _, p in run], [n for n, _ in run], keep=keep, **options)
