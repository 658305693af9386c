# SPDX-License-Identifier: GPL-3.0-or-later
"""Progressive rendering for interactive views: coarse passes first, each replaced by a finer one, and
one background thread that always works on the newest request.

:func:`passes` plans the refinement of a view: large pixels first (about ``first_pixels`` of them),
the pixel size halved pass by pass down to one, then the requested samples per pixel. A
:class:`LatestJobRunner` runs jobs on one thread; submitting a job cancels the one in flight (its
``cancelled()`` turns true, which ``tetvol.render``'s ``cancel`` polls between tiles), and jobs
submitted while another runs are dropped for the newest, so a burst of edits costs one render.
:func:`render_progressively` is the job body a view uses: every pass through ``tetvol.render``,
each image handed to ``publish`` as it is done, nothing after the first pass once cancelled.
"""
from __future__ import annotations

import dataclasses
import math
import threading
from typing import Callable

from .errors import InvalidArgumentError


@dataclasses.dataclass(frozen=True)
class Pass:
    """One refinement step: an image of ``width`` x ``height`` pixels, each ``pixel_size`` view pixels
    wide, with ``samples`` rays per pixel."""

    pixel_size: int
    width: int
    height: int
    samples: int


def passes(width: int, height: int, samples: int = 1, first_pixels: int = 4096, pixel_size: int = 1) -> list:
    """The passes refining a ``width`` x ``height`` view: ``pixel_size`` times a power of two giving at
    most ``first_pixels`` pixels (and at most 64 times ``pixel_size``), halved each pass down to
    ``pixel_size`` (1: the view's own pixels; larger is faster, as Cycles' viewport pixel size), then
    ``samples`` per pixel at that size."""
    for name, value in (("width", width), ("height", height), ("samples", samples), ("first_pixels", first_pixels),
                        ("pixel_size", pixel_size)):
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise InvalidArgumentError(f"passes: {name} must be a positive integer, got {value!r}")
    size = pixel_size
    while size < 64 * pixel_size and math.ceil(width / size) * math.ceil(height / size) > first_pixels:
        size *= 2
    plan = []
    while size >= pixel_size:
        plan.append(Pass(size, math.ceil(width / size), math.ceil(height / size), 1))
        size //= 2
    if samples > 1:
        last = plan[-1]
        plan.append(Pass(pixel_size, last.width, last.height, samples))
    return plan


class LatestJobRunner:
    """One daemon thread running the newest submitted job.

    A job is ``job(cancelled)`` where ``cancelled()`` says whether a newer job (or :meth:`stop`)
    superseded it; it should return soon after. An exception a job raises is kept in
    :attr:`error` (the newest one) for the owner to show, and does not stop the thread.
    """

    def __init__(self, name: str = "tetvol-progressive"):
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._pending = None
        self._current_cancel = threading.Event()
        self._busy = False
        self._stopped = False
        self.error = None
        self.jobs_run = 0
        self._thread = threading.Thread(target=self._loop, name=name, daemon=True)
        self._thread.start()

    def submit(self, job: Callable[[Callable[[], bool]], None]) -> None:
        """Run ``job`` next, cancelling the job in flight and dropping any not yet started."""
        with self._lock:
            if self._stopped:
                raise InvalidArgumentError("this runner was stopped")
            self._pending = job
            self._current_cancel.set()
            self._wake.notify()

    @property
    def idle(self) -> bool:
        """Nothing running and nothing waiting."""
        with self._lock:
            return not self._busy and self._pending is None

    def wait_idle(self, timeout: float | None = None) -> bool:
        """Block until :attr:`idle` (for scripts and tests); False if ``timeout`` passed first."""
        with self._lock:
            return self._wake.wait_for(lambda: not self._busy and self._pending is None, timeout)

    def stop(self, timeout: float = 10.0) -> bool:
        """Cancel the job in flight, drop the waiting one and end the thread; True once it ended."""
        with self._lock:
            self._stopped = True
            self._pending = None
            self._current_cancel.set()
            self._wake.notify_all()
        if threading.current_thread() is not self._thread:
            self._thread.join(timeout)
        return not self._thread.is_alive()

    def _loop(self):
        while True:
            with self._lock:
                self._busy = False
                self._wake.notify_all()
                while self._pending is None and not self._stopped:
                    self._wake.wait()
                if self._stopped:
                    return
                job, self._pending = self._pending, None
                cancel = threading.Event()
                self._current_cancel = cancel
                self._busy = True
            try:
                job(cancel.is_set)
            except Exception as error:  # noqa: BLE001 - kept for the owner, who reports it; the thread lives on
                self.error = error
            finally:
                self.jobs_run += 1


def render_progressively(scene, camera_for: Callable[[Pass], object], plan: list,
                         publish: Callable[[Pass, object], None], cancelled: Callable[[], bool], **render_arguments):
    """Render ``scene`` pass by pass (``camera_for(pass)`` gives each pass's camera), handing each
    finished image to ``publish(pass, result)``; once ``cancelled()`` turns true no pass starts and the
    one under way stops, except the first: it is small (a few thousand pixels, tens of milliseconds),
    and finishing it is what gives each view of a continuous change (an orbit sending a new view
    every frame) its image, where cancelling it would show none until the change stops."""
    from .render import render

    for index, step in enumerate(plan):
        if index > 0 and cancelled():
            return
        result = render(scene, camera_for(step), step.width, step.height, samples=step.samples,
                        cancel=cancelled if index > 0 else None, **render_arguments)
        if result.cancelled:
            return
        publish(step, result)
