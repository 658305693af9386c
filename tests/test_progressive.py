# SPDX-License-Identifier: GPL-3.0-or-later
"""Progressive rendering as pure logic: the pass plan, the newest-job runner (cancellation, no work
after it, dropped intermediate jobs, errors kept), and the passes against tetvol.render."""
import threading
import time

import numpy as np
import pytest

import tetvol
from tetvol import progressive
from tetvol.errors import InvalidArgumentError


@pytest.mark.parametrize("width,height,samples", [(640, 360, 1), (640, 360, 16), (1, 1, 4), (1920, 1080, 9),
                                                  (33, 7, 1), (4000, 10, 1)])
def test_passes_go_from_coarse_to_the_full_view_then_the_samples(width, height, samples):
    plan = progressive.passes(width, height, samples, first_pixels=4096)
    first = plan[0]
    assert first.width * first.height <= 4096 or first.pixel_size == 64
    sizes = [p.pixel_size for p in plan if p.samples == 1]
    assert sizes == sorted(sizes, reverse=True) and sizes[-1] == 1
    assert all(a == 2 * b for a, b in zip(sizes, sizes[1:]))
    for p in plan:
        assert p.width == -(-width // p.pixel_size) and p.height == -(-height // p.pixel_size)
        assert (p.width - 1) * p.pixel_size < width <= p.width * p.pixel_size
    assert plan[-1] == progressive.Pass(1, width, height, samples)
    assert sum(p.samples > 1 for p in plan) == (samples > 1)


@pytest.mark.parametrize("pixel_size", [1, 2, 3, 8])
def test_passes_stop_at_the_pixel_size(pixel_size):
    plan = progressive.passes(640, 360, 4, pixel_size=pixel_size)
    assert plan[-1] == progressive.Pass(pixel_size, -(-640 // pixel_size), -(-360 // pixel_size), 4)
    sizes = [p.pixel_size for p in plan]
    assert min(sizes) == pixel_size and all(s % pixel_size == 0 for s in sizes)
    assert sizes[:-1] == sorted(sizes[:-1], reverse=True)


def test_passes_refuse_bad_sizes():
    for bad in (0, -3, 2.5, True):
        with pytest.raises(InvalidArgumentError):
            progressive.passes(bad, 10)
        with pytest.raises(InvalidArgumentError):
            progressive.passes(10, 10, pixel_size=bad)


class Recorder:
    """Jobs that log their steps, each step waiting for a go-ahead, so tests order them exactly."""

    def __init__(self):
        self.log = []
        self.lock = threading.Lock()

    def job(self, name, steps=3, step_seconds=0.02):
        def run(cancelled):
            for step in range(steps):
                if cancelled():
                    with self.lock:
                        self.log.append((name, "cancelled", step))
                    return
                time.sleep(step_seconds)
                with self.lock:
                    self.log.append((name, "step", step))
            with self.lock:
                self.log.append((name, "done", steps))
        return run


def test_runner_runs_a_job_to_the_end():
    runner = progressive.LatestJobRunner()
    rec = Recorder()
    runner.submit(rec.job("a"))
    assert runner.wait_idle(5)
    assert rec.log == [("a", "step", 0), ("a", "step", 1), ("a", "step", 2), ("a", "done", 3)]
    assert runner.stop()


def test_a_new_job_cancels_the_one_in_flight_and_nothing_of_it_runs_after():
    runner = progressive.LatestJobRunner()
    rec = Recorder()
    started = threading.Event()

    def first(cancelled):
        started.set()
        rec.job("old", steps=1000, step_seconds=0.005)(cancelled)

    runner.submit(first)
    assert started.wait(5)
    time.sleep(0.03)
    runner.submit(rec.job("new"))
    assert runner.wait_idle(10)
    old = [entry for entry in rec.log if entry[0] == "old"]
    assert old[-1][1] == "cancelled" and len(old) < 100
    last_old = rec.log.index(old[-1])
    assert all(entry[0] == "new" for entry in rec.log[last_old + 1:])
    assert rec.log[-1] == ("new", "done", 3)
    assert runner.stop()


def test_a_burst_of_submissions_runs_only_the_newest_after_the_one_in_flight():
    runner = progressive.LatestJobRunner()
    rec = Recorder()
    gate = threading.Event()

    def blocker(cancelled):
        while not cancelled() and not gate.is_set():
            time.sleep(0.001)
        rec.log.append(("blocker", "left", 0))

    runner.submit(blocker)
    time.sleep(0.02)
    for i in range(20):
        runner.submit(rec.job(f"edit {i}", steps=1, step_seconds=0.0))
    assert runner.wait_idle(10)
    names = [entry[0] for entry in rec.log]
    assert names[0] == "blocker" and set(names[1:]) == {"edit 19"}
    assert runner.jobs_run == 2
    assert runner.stop()


def test_errors_are_kept_and_the_thread_lives_on():
    runner = progressive.LatestJobRunner()

    def broken(cancelled):
        raise RuntimeError("boom")

    runner.submit(broken)
    assert runner.wait_idle(5)
    assert isinstance(runner.error, RuntimeError)
    rec = Recorder()
    runner.submit(rec.job("after", steps=1))
    assert runner.wait_idle(5) and rec.log[-1] == ("after", "done", 1)
    assert runner.stop()


def test_stop_cancels_and_ends_the_thread():
    runner = progressive.LatestJobRunner()
    rec = Recorder()
    runner.submit(rec.job("long", steps=10000, step_seconds=0.001))
    time.sleep(0.02)
    assert runner.stop(timeout=5)
    assert rec.log[-1][1] == "cancelled"
    with pytest.raises(InvalidArgumentError):
        runner.submit(rec.job("late"))
    assert not any(t.name == "tetvol-progressive" and t.is_alive() for t in threading.enumerate())


def _cube_scene():
    points = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float)
    tets = np.array([[0, 1, 3, 7], [0, 3, 2, 7], [0, 2, 6, 7], [0, 6, 4, 7], [0, 4, 5, 7], [0, 5, 1, 7]])
    values = points @ np.array([0.2, 0.5, 0.3])
    mesh = tetvol.TetMesh(points, tets, {"v": values})
    tf = tetvol.TransferFunction([(0.0, 1, 0.5, 0.2, 0.5), (1.0, 0.2, 0.5, 1.0, 3.0)])
    scene = tetvol.Scene()
    scene.add(mesh, field="v", tf=tf)
    return scene


def test_render_progressively_publishes_every_pass_and_the_last_is_the_full_render():
    scene = _cube_scene()
    camera = tetvol.Camera.perspective((0.5, -3.0, 0.6), (0.5, 0.5, 0.5), (0, 0, 1), 35.0)
    plan = progressive.passes(64, 48, samples=4, first_pixels=64)
    published = []
    progressive.render_progressively(scene, lambda p: camera, plan, lambda p, r: published.append((p, r)),
                                     lambda: False, mode="exact")
    assert [p for p, _ in published] == plan
    for p, result in published:
        assert result.rgba.shape == (p.height, p.width, 4)
    full = tetvol.render(scene, camera, 64, 48, samples=4, mode="exact")
    assert np.array_equal(published[-1][1].rgba, full.rgba)


def test_render_progressively_finishes_only_the_first_pass_once_cancelled():
    """Cancelled from the start, the coarse first pass still shows (each view of an orbit gets an
    image); nothing after it runs."""
    scene = _cube_scene()
    camera = tetvol.Camera.perspective((0.5, -3.0, 0.6), (0.5, 0.5, 0.5), (0, 0, 1), 35.0)
    plan = progressive.passes(64, 48, samples=4, first_pixels=64)
    published = []
    progressive.render_progressively(scene, lambda p: camera, plan, lambda p, r: published.append(p), lambda: True)
    assert published == [plan[0]]


def test_render_progressively_does_nothing_once_cancelled():
    scene = _cube_scene()
    camera = tetvol.Camera.perspective((0.5, -3.0, 0.6), (0.5, 0.5, 0.5), (0, 0, 1), 35.0)
    plan = progressive.passes(64, 48, samples=4, first_pixels=64)
    published = []
    stop_after_first = lambda: len(published) >= 1
    progressive.render_progressively(scene, lambda p: camera, plan, lambda p, r: published.append(p),
                                     stop_after_first)
    assert published == [plan[0]]
