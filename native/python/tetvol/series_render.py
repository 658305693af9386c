# SPDX-License-Identifier: GPL-3.0-or-later
"""Rendering every frame of a series, here or on a Dask cluster.

A frame is one step of a :class:`tetvol.MeshSeries` seen by one camera through one transfer
function: ``render_series`` renders each step (or a sweep of cameras or transfer functions over
the steps) into files named by a pattern (``"frames/frame_{step:04d}.png"``), serially in this
process (``workers=0``), on a local cluster of worker processes (``workers=N``, Dask distributed's
``LocalCluster``) or on any running Dask scheduler (``scheduler="tcp://host:8786"``, for example
one that dask-jobqueue started on Slurm). Each task loads its own step from its file, so nothing
larger than a frame's description travels to a worker. An image is written to a temporary file
beside its name and renamed into place: a frame is either complete or absent, and a task that a
killed worker's death makes the scheduler run again writes the same bytes under the same name (a
temporary file the killed worker left is removed at the end).
"""
from __future__ import annotations

import dataclasses
import glob
import os
import string
import time
import uuid
from pathlib import Path

from .errors import CancelledError, InvalidArgumentError, TetvolError

_KEYS = ("step", "time", "camera", "tf")


@dataclasses.dataclass(frozen=True)
class FrameJob:
    """One frame to render: the step's file and how to load it, what to render and where to
    write it (everything a worker process needs, and small)."""
    step: int
    path: str | tuple          # a file, or the files of a .pvd step's parts
    load_options: dict
    camera: object
    width: int
    height: int
    tf: object
    isosurfaces: tuple
    field: str | None
    render_options: dict
    out: str


def render_frame(job: FrameJob) -> dict:
    """Loads the job's step, renders it and writes the image (a worker's task); returns the
    frame's output path, time and step count."""
    from .image import write_image
    from .render import render
    from .series import load_step
    start = time.perf_counter()
    mesh = load_step(job.path, **job.load_options)
    result = render(mesh, job.camera, job.width, job.height, tf=job.tf, isosurfaces=job.isosurfaces, field=job.field,
                    **job.render_options)
    out = Path(job.out)
    temporary = out.with_name(f".{out.stem}.{os.getpid()}-{uuid.uuid4().hex[:8]}.part{out.suffix}")
    try:
        write_image(temporary, result.rgba, depth=result.depth if out.suffix.lower() == ".exr" else None)
        os.replace(temporary, out)
    finally:
        if temporary.exists():
            temporary.unlink()
    return {"step": job.step, "out": str(out), "seconds": time.perf_counter() - start,
            "tet_steps": int(result.stats["tet_steps"])}


def _remove_leftovers(jobs) -> None:
    """The temporary files of frames whose worker was killed while writing them (render_frame's
    names: ".<stem>.<pid>-<hex>.part<suffix>" beside the frame)."""
    for job in jobs:
        out = Path(job.out)
        for stray in out.parent.glob(f".{glob.escape(out.stem)}.*-*.part{glob.escape(out.suffix)}"):
            try:
                stray.unlink()
            except OSError:
                pass


def _pattern_keys(pattern: str) -> set:
    try:
        fields = [name for _, name, _, _ in string.Formatter().parse(pattern) if name is not None]
    except ValueError as error:
        raise InvalidArgumentError(f"render_series: output pattern {pattern!r}: {error}") from None
    unknown = sorted({f for f in fields if f not in _KEYS})
    if unknown:
        raise InvalidArgumentError(f"render_series: output pattern {pattern!r} names {', '.join(unknown)}; it may "
                                   f"name {', '.join('{' + k + '}' for k in _KEYS)}")
    return set(fields)


def frame_jobs(series, out, camera=None, width=None, height=None, *, steps=None, cameras=None, tfs=None, tf=None,
               isosurfaces=(), field=None, colormap_range=None, colormap_percentiles=None, **render_options) -> list:
    """The frames of ``series`` to render, as :class:`FrameJob` (see :func:`render_series`)."""
    from .camera import Camera
    from .series import MeshSeries
    from .transfer import TransferFunction
    if not isinstance(series, MeshSeries):
        raise InvalidArgumentError(f"render_series: expected a MeshSeries (tetvol.load_series), got "
                                   f"{type(series).__name__}")
    if len(series) == 0:
        raise InvalidArgumentError("render_series: the series has no steps")
    for name, value in (("width", width), ("height", height)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise InvalidArgumentError(f"render_series: {name} must be a positive integer, got {value!r}")
    if (camera is None) == (cameras is None):
        raise InvalidArgumentError("render_series: give camera (one for every frame) or cameras (a sweep), not "
                                   "both or neither")
    views = [camera] if cameras is None else list(cameras)
    for index, view in enumerate(views):
        if not isinstance(view, Camera):
            raise InvalidArgumentError(f"render_series: camera {index} must be a tetvol.Camera, got "
                                       f"{type(view).__name__}")
    if tf is not None and tfs is not None:
        raise InvalidArgumentError("render_series: give tf or tfs (a sweep), not both")
    looks = [tf] if tfs is None else list(tfs)
    for index, look in enumerate(looks):
        if look is not None and not isinstance(look, (TransferFunction, str)):
            raise InvalidArgumentError(f"render_series: transfer function {index} must be a TransferFunction or a "
                                       f"colormap name, got {type(look).__name__}")
    if not views or not looks:
        raise InvalidArgumentError("render_series: the sweep of cameras or transfer functions is empty")
    if all(look is None for look in looks) and not isosurfaces:
        raise InvalidArgumentError("render_series: nothing to draw; give a transfer function, isosurfaces or both")
    chosen = range(len(series)) if steps is None else list(steps)
    for step in chosen:
        if isinstance(step, bool) or not isinstance(step, int) or not -len(series) <= step < len(series):
            raise InvalidArgumentError(f"render_series: step {step!r} is not a step of the series "
                                       f"({len(series)} steps)")
    if any(isinstance(look, str) for look in looks):
        # A colormap by name spans the first frame's step's range in every frame: one colour scale
        # for the whole series (a TransferFunction.from_colormap with a range gives another).
        from .scene import colormap_for
        first = series[chosen[0] if chosen else 0]
        name = first.resolve_field(field)
        looks = [colormap_for(first, name, look, colormap_range, colormap_percentiles) if isinstance(look, str)
                 else look for look in looks]
    pattern = os.fspath(out)
    keys = _pattern_keys(pattern)
    for key, count in (("step", len(chosen)), ("camera", len(views)), ("tf", len(looks))):
        if count > 1 and key not in keys and not (key == "step" and "time" in keys):
            raise InvalidArgumentError(f"render_series: output pattern {pattern!r} must name {{{key}}}: there are "
                                       f"{count} of them")
    if Path(pattern).suffix.lower() not in (".png", ".exr"):
        raise InvalidArgumentError(f"render_series: output pattern {pattern!r} must end in .png or .exr")
    jobs, seen = [], {}
    for step in chosen:
        step %= len(series)
        for c, view in enumerate(views):
            for t, look in enumerate(looks):
                name = pattern.format(step=step, time=series.times[step], camera=c, tf=t)
                if name in seen:
                    raise InvalidArgumentError(f"render_series: frames {seen[name]} and {(step, c, t)} would both "
                                               f"be written to {name}")
                seen[name] = (step, c, t)
                folder = Path(name).parent
                if not folder.is_dir():
                    raise InvalidArgumentError(f"render_series: folder {folder} of {name} does not exist")
                where = series.paths[step]
                where = tuple(str(p) for p in where) if isinstance(where, tuple) else str(where)
                jobs.append(FrameJob(step, where, dict(series._options), view, width, height, look,
                                     tuple(isosurfaces), field, dict(render_options), name))
    return jobs


def render_series(series, out, camera=None, width=None, height=None, *, steps=None, cameras=None, tfs=None,
                  tf=None, isosurfaces=(), field=None, colormap_range=None, colormap_percentiles=None,
                  workers: int = 0,
                  scheduler: str | None = None,
                  threads: int | None = None, progress=None, cancel=None, **render_options) -> list:
    """Renders frames of ``series`` into files named by the pattern ``out``, which may name
    ``{step}``, ``{time}``, ``{camera}`` and ``{tf}`` (Python format fields: ``{step:04d}``) and must
    name each that takes several values. Every step (or ``steps``) is rendered by ``camera`` with
    ``tf`` and ``isosurfaces``; or a sweep:
    ``cameras`` and/or ``tfs`` (lists) render every combination. ``render_options`` go to
    :func:`tetvol.render` (mode, shading, samples, ...). A transfer function may be a colormap's
    name: it spans ``colormap_range`` (low, high), else ``colormap_percentiles`` (p_low, p_high) of
    the first frame's step's values, else that step's range of the field, in every frame (one colour
    scale for the series).

    Where: ``workers=0`` in this process, one frame after another; ``workers=N`` on a Dask
    ``LocalCluster`` of N worker processes started for the call; ``scheduler`` (an address) on a
    running Dask cluster. ``threads``: each render's threads (None: all cores in this process,
    the cores shared out among a local cluster's workers, one on a remote scheduler's). A worker
    that dies has its frames run again elsewhere (Dask's scheduler reschedules them); a frame that
    fails raises its error here, after the other frames have been cancelled.

    ``progress(done, total)`` is called as frames finish, ``cancel() -> bool`` polled between
    them (a cancel raises :class:`tetvol.errors.CancelledError`). Returns the results, one per
    frame in the order of steps, cameras and transfer functions: dicts of ``step``, ``out``,
    ``seconds`` and ``tet_steps``."""
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 0:
        raise InvalidArgumentError(f"render_series: workers must be an integer >= 0, got {workers!r}")
    if scheduler is not None and workers:
        raise InvalidArgumentError("render_series: give workers (a local cluster) or scheduler (a running one), "
                                   "not both")
    if threads is None:
        threads = 0 if scheduler is None and workers == 0 else (max(1, (os.cpu_count() or 1) // workers) if workers
                                                                 else 1)
    jobs = frame_jobs(series, out, camera, width, height, steps=steps, cameras=cameras, tfs=tfs, tf=tf,
                      isosurfaces=isosurfaces, field=field, colormap_range=colormap_range,
                      colormap_percentiles=colormap_percentiles, threads=threads, **render_options)
    total = len(jobs)
    if scheduler is None and workers == 0:
        results = []
        for job in jobs:
            if cancel is not None and cancel():
                raise CancelledError("series rendering cancelled")
            results.append(render_frame(job))
            if progress is not None:
                progress(len(results), total)
        return results
    try:
        return _render_on_dask(jobs, workers, scheduler, progress, cancel)
    finally:
        _remove_leftovers(jobs)


def _render_on_dask(jobs, workers, scheduler, progress, cancel) -> list:
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:  # a dependency of the package: missing only where it was installed without it
        raise TetvolError("render_series: Dask distributed is not installed (pip install distributed)") from None
    cluster = None
    try:
        if scheduler is not None:
            try:
                client = Client(scheduler, timeout="20s")
            except (OSError, TimeoutError) as error:
                raise TetvolError(f"render_series: cannot reach the Dask scheduler at {scheduler} ({error})") from None
        else:
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None)
            client = Client(cluster)
        with client:
            futures = client.map(render_frame, jobs, pure=False)
            order = {future.key: index for index, future in enumerate(futures)}
            results = [None] * len(jobs)
            done = 0
            try:
                for future in as_completed(futures):
                    if cancel is not None and cancel():
                        raise CancelledError("series rendering cancelled")
                    results[order[future.key]] = future.result()   # (a frame's error is raised here)
                    done += 1
                    if progress is not None:
                        progress(done, len(jobs))
            except BaseException:
                client.cancel(futures)
                raise
            return results
    finally:
        if cluster is not None:
            cluster.close()
