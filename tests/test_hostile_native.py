# SPDX-License-Identifier: GPL-3.0-or-later
"""Hostile input to the native core (issue 11): degenerate meshes build in O(n log n) and count
duplicates as before, construction stops on Ctrl-C (or any signal handler's exception), and thread
requests are capped at the hardware threads and checked. (Out-of-domain psi input: test_psi.py.)"""
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

import tetvol
from tetvol import _core, errors
from meshes import grid_mesh

CAMERA = tetvol.Camera.perspective(eye=[2.2, 1.6, 1.9], target=[0.5, 0.5, 0.5], up=[0, 0, 1], fov_y_deg=35)
TF = tetvol.TransferFunction([(0.0, 0.2, 0.4, 0.9, 0.0), (2.0, 1.0, 0.5, 0.1, 3.0)])
# Time bounds are multiplied by this (scripts/sanitize.sh sets it: instrumented code is slower).
SLOWER = float(os.environ.get("TETVOL_TEST_TIME_SCALE", "1"))


def os_thread_count() -> int:
    return len(os.listdir("/proc/self/task"))


def test01_thread_requests_beyond_the_hardware_run_on_the_hardware_threads():
    hw = _core.hardware_threads()
    assert hw == os.cpu_count()
    before = os_thread_count()
    peak = [0]
    stop = threading.Event()

    def sample():
        while not stop.is_set():
            peak[0] = max(peak[0], os_thread_count())

    sampler = threading.Thread(target=sample)
    sampler.start()
    try:
        # 1.2M tets: enough chunks of work that every parallel loop would start a thread per request.
        mesh = grid_mesh(60, lambda x, y, z: x + y * z, split=6)
        mesh = tetvol.TetMesh(mesh.points, mesh.tets, mesh.point_data, threads=20000)
    finally:
        stop.set()
        sampler.join()
    assert peak[0] - (before + 1) <= hw - 1, (peak[0], before, hw)  # the caller and the sampler, then workers

    during = []
    result = tetvol.render(mesh, CAMERA, 96, 96, tf=TF, threads=20000,
                           progress=lambda fraction: during.append(os_thread_count()))
    assert result.stats["threads"] == hw and not result.cancelled
    assert during and max(during) <= before + hw, (during, before, hw)
    assert np.array_equal(result.rgba, tetvol.render(mesh, CAMERA, 96, 96, tf=TF, threads=1).rgba)


@pytest.mark.parametrize("threads", [-1, _core.MAX_THREADS + 1, 2**40, 1.5, "2", None])
def test02_absurd_thread_requests_are_rejected(threads):
    mesh = grid_mesh(3, lambda x, y, z: x)
    with pytest.raises(errors.InvalidArgumentError, match="threads"):
        tetvol.TetMesh(mesh.points, mesh.tets, mesh.point_data, threads=threads)
    with pytest.raises(errors.InvalidArgumentError, match="threads"):
        mesh.vertex_gradients(threads=threads)
    with pytest.raises(errors.InvalidArgumentError, match="threads"):
        mesh.locate([0.5, 0.5, 0.5], threads=threads)


@pytest.mark.parametrize("threads", [-1, _core.MAX_THREADS + 1])
def test03_the_native_boundary_rejects_them_too(threads):
    mesh = grid_mesh(3, lambda x, y, z: x)
    with pytest.raises(errors.InvalidArgumentError, match=f"threads = {threads}"):
        _core.TetMesh(mesh.points, mesh.tets, {"value": mesh.point_data["value"]}, threads, True, {})
    with pytest.raises(errors.InvalidArgumentError, match=f"threads = {threads}"):
        mesh._native.tet_gradients("value", threads)
    scene = tetvol.Scene()
    scene.add(mesh, tf=TF)
    settings = _core.FrameSettings()
    settings.threads = threads
    with pytest.raises(errors.InvalidArgumentError, match="threads"):
        _core.render(scene._native, CAMERA.native(8, 8), 8, 8, settings)


def grid_arrays(n, rng):
    mesh = tetvol.from_grid(rng.random((n, n, n)))
    return np.array(mesh.points), np.array(mesh.tets, dtype=np.int64), np.array(mesh.point_data["value"])


def exploded(points, tets, values, rng, conflict=0.0):
    """Every tet with its own four points (copies), in shuffled order; a fraction `conflict` of the
    copies get another value, and copies of a zero coordinate are -0 at random."""
    ids = tets.reshape(-1)
    p = points[ids].copy()
    p[(p == 0) & (rng.random(p.shape) < 0.5)] = -0.0
    v = values[ids] + (rng.random(len(ids)) < conflict) * rng.integers(1, 3, len(ids))
    perm = rng.permutation(len(ids))
    inverse = np.empty_like(perm)
    inverse[perm] = np.arange(len(ids))
    return p[perm], inverse.reshape(-1, 4), v[perm]


def expected_duplicates(points, tets, fields):
    """The report's definition, counted with dictionaries: in index order, a point at an earlier
    point's position merges into the first point there with its values, or starts a group."""
    groups = {}
    first = np.arange(len(points))
    duplicates = conflicting = 0
    for i in np.unique(tets):
        position = tuple(points[i] + 0.0)
        values = tuple(f[i] + 0.0 for f in fields)
        seen = groups.setdefault(position, {})
        if values in seen:
            first[i] = seen[values]
            duplicates += 1
            continue
        conflicting += bool(seen)
        seen[values] = i
    merged = first[tets]
    collapsed = sum(len(set(t)) < 4 for t in merged.tolist())
    return duplicates, conflicting, collapsed


@pytest.mark.parametrize("n, conflict, two_fields", [(6, 0.0, False), (7, 0.3, False), (6, 0.5, True)])
def test04_duplicate_counts_are_those_of_the_definition(rng, n, conflict, two_fields):
    points, tets, values = grid_arrays(n, rng)
    p, t, v = exploded(points, tets, values, rng, conflict)
    fields = {"f": v, "g": np.round(v * 0.5)} if two_fields else {"f": v}
    mesh = tetvol.TetMesh(p, t, fields)
    r = mesh.report
    assert (r.duplicate_points, r.conflicting_duplicates, r.collapsed_tets) == expected_duplicates(
        p, t, list(fields.values()))
    if conflict == 0:
        # All copies merge back: the grid's own mesh, face for face.
        grid = tetvol.TetMesh(points, tets, {"f": values})
        assert r.duplicate_points == len(p) - len(points)
        assert (r.num_tets, r.interior_faces, r.boundary_faces, r.components, r.used_points) == (
            grid.report.num_tets, grid.report.interior_faces, grid.report.boundary_faces, 1, len(points))


def test05_collapsed_tets_follow_the_definition(rng):
    # Coincident points at a few positions with values from a small set: duplicates, conflicts and
    # tets collapsed by merging all at once.
    n = 4000
    points = rng.integers(0, 3, (n, 3)).astype(float)
    values = rng.integers(0, 4, n).astype(float)
    tets = np.arange(n).reshape(-1, 4)
    r = tetvol.TetMesh(points, tets, {"f": values}).report
    assert (r.duplicate_points, r.conflicting_duplicates, r.collapsed_tets) == expected_duplicates(
        points, tets, [values])
    assert r.conflicting_duplicates > 0 and r.collapsed_tets > 0


def test06_coincident_points_with_different_values_build_fast():
    # 80,000 points at one position, all with other values: 19 s when each point was compared with
    # the earlier ones at its position.
    # (Each mesh also holds one proper tet elsewhere: a mesh whose every tet is flat is refused.)
    proper = np.array([[10.0, 0, 0], [11, 0, 0], [10, 1, 0], [10, 0, 1]])
    n = 80000
    start = time.perf_counter()
    mesh = tetvol.TetMesh(np.concatenate([np.zeros((n, 3)), proper]), np.arange(n + 4).reshape(-1, 4),
                          {"f": np.arange(float(n + 4))})
    assert time.perf_counter() - start < 3.0 * SLOWER
    r = mesh.report
    assert (r.duplicate_points, r.conflicting_duplicates, r.num_tets) == (0, n - 1, 1)
    assert r.zero_volume_tets == r.removed_flat_tets == n // 4
    # And a mix: 400,000 points at 64 positions with values from 10, in pairs of equal points so
    # that every tet collapses when merged.
    rng = np.random.default_rng(5)
    n = 400000
    points = np.repeat(rng.integers(0, 4, (n // 2, 3)).astype(float), 2, axis=0)
    values = np.repeat(rng.integers(0, 10, n // 2) * 1.0, 2)
    order = rng.permutation(n)
    start = time.perf_counter()
    r = tetvol.TetMesh(np.concatenate([points[order], proper]),
                       np.concatenate([np.argsort(order), np.arange(n, n + 4)]).reshape(-1, 4),
                       {"f": np.concatenate([values[order], np.zeros(4)])}).report
    assert time.perf_counter() - start < 5.0 * SLOWER
    assert (r.duplicate_points, r.conflicting_duplicates, r.collapsed_tets) == (n - 640, 64 * 9, n // 4)


def test07_flat_regions_are_removed_and_oriented_in_linear_time(rng):
    # A grid squashed flat: every tet is flat and reached from the boundary. Peeling one layer a
    # time, with an adjacency each, took eight times a normal construction at this size.
    # Such a mesh is refused once its flat tets are found (nothing would be left to render).
    points, tets, values = grid_arrays(50, rng)
    start = time.perf_counter()
    tetvol.TetMesh(points, tets, {"f": values})
    normal = time.perf_counter() - start
    flat_points = points.copy()
    flat_points[:, 2] = 0.0
    start = time.perf_counter()
    with pytest.raises(tetvol.errors.InvalidArgumentError, match=f"every one of the {len(tets)} tets has zero volume"):
        tetvol.TetMesh(flat_points, tets, {"f": values})
    assert time.perf_counter() - start < 3 * normal + 0.05
    # The interior squashed onto one plane: flat tets enclosed by proper ones, kept and oriented
    # consistently with their neighbours whatever the order of the tets.
    inner = np.all((points > 0) & (points < 49), axis=1)
    squashed = points.copy()
    squashed[inner, 2] = 1.0
    reports = []
    for order in (np.arange(len(tets)), rng.permutation(len(tets))):
        r = tetvol.TetMesh(squashed, tets[order], {"f": values}).report
        reports.append((r.num_tets, r.zero_volume_tets, r.removed_flat_tets, r.inconsistent_neighbors))
    assert reports[0] == reports[1] and reports[0][1] > len(tets) // 2 and reports[0][3] == 0


CHILD = r"""
import signal, sys, time
import numpy as np
import tetvol
signal.signal(signal.SIGINT, signal.default_int_handler)  # also where the shell started us ignoring it
n = int(sys.argv[1])
rng = np.random.default_rng(0)
points, values = np.zeros((n, 3)), rng.random(n)
tets = rng.permutation(n).reshape(-1, 4).astype(np.int64)
print("start", flush=True)
start = time.perf_counter()
try:
    tetvol.TetMesh(points, tets, {"f": values})
except KeyboardInterrupt:
    print(f"KeyboardInterrupt after {time.perf_counter() - start:.2f} s", flush=True)
    sys.exit(3)
print(f"finished after {time.perf_counter() - start:.2f} s", flush=True)
"""


def test08_ctrl_c_stops_a_huge_mesh_promptly():
    # 8M coincident points: seconds of construction (and 1 GB) even in O(n log n).
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(8_000_000)], stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "start"
        time.sleep(0.5)
        sent = time.perf_counter()
        child.send_signal(signal.SIGINT)
        out, err = child.communicate(timeout=120)
        latency = time.perf_counter() - sent
    finally:
        child.kill()
        child.wait()
    assert "KeyboardInterrupt after" in out and child.returncode == 3, (out, err[-3000:])
    assert latency < 2.0 * SLOWER, out


def test09_a_signal_handlers_exception_propagates_and_leaves_no_thread():
    class Alarm(Exception):
        pass

    def raise_alarm(signum, frame):
        raise Alarm()

    rng = np.random.default_rng(1)
    n = 4_000_000
    points, values = np.zeros((n, 3)), rng.random(n)
    tets = rng.permutation(n).reshape(-1, 4)
    threads_before = os_thread_count()
    previous = signal.signal(signal.SIGALRM, raise_alarm)
    try:
        signal.setitimer(signal.ITIMER_REAL, 0.3)
        start = time.perf_counter()
        with pytest.raises(Alarm):
            tetvol.TetMesh(points, tets, {"f": values})
        assert time.perf_counter() - start < 2.0 * SLOWER
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
    assert os_thread_count() <= threads_before  # none left behind (others may end meanwhile)
