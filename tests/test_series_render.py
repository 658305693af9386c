# SPDX-License-Identifier: GPL-3.0-or-later
"""Rendering a series (tetvol.render_series): every frame as tetvol.render gives it, named by the
pattern, serially and on a Dask LocalCluster that loses a worker mid-run; the sweep of cameras and
transfer functions; the errors before any frame is rendered; the CLI."""
import json
import os
import signal

import numpy as np
import pytest

import tetvol
from tetvol import cli
from tetvol.errors import InvalidArgumentError

OpenImageIO = pytest.importorskip("OpenImageIO")

CAMERA = tetvol.Camera("perspective", (0.5, -1.8, 0.9), (0.5, 0.5, 0.5), (0.0, 0.0, 1.0), fov_y=35.0)
TF = tetvol.TransferFunction([(0.0, 0.1, 0.2, 0.9, 0.0), (0.5, 0.9, 0.6, 0.2, 4.0), (1.5, 1.0, 1.0, 0.9, 9.0)])


def write_series(folder, steps, n=14, seed=0):
    """A numbered run of .npz meshes of a blob that moves and grows from step to step."""
    rng = np.random.default_rng(seed)
    x = np.linspace(0.0, 1.0, n)
    X, Y, Z = np.meshgrid(x, x, x, indexing="ij")
    paths = []
    for step in range(steps):
        c = np.array([0.3 + 0.4 * step / max(steps - 1, 1), 0.5, 0.5]) + rng.normal(0.0, 0.02, 3)
        values = (1.0 + 0.05 * step) * np.exp(-((X - c[0]) ** 2 + (Y - c[1]) ** 2 + (Z - c[2]) ** 2) / 0.05)
        mesh = tetvol.from_grid(values, np.diag([1.0 / (n - 1)] * 3 + [1.0]))
        path = folder / f"blob_{step:03d}.npz"
        tetvol.save(mesh, path)
        paths.append(path)
    return paths


def read(path):
    return np.asarray(OpenImageIO.ImageBuf(str(path)).get_pixels(OpenImageIO.FLOAT))


def test_serial_frames_are_the_renders_of_their_steps(tmp_path):
    """workers=0: each frame file holds what tetvol.render gives that step (written through
    write_image), named by step and time; progress counts every frame; no temporary file stays."""
    paths = write_series(tmp_path, 5)
    series = tetvol.load_series(paths[0])
    (tmp_path / "frames").mkdir()
    seen = []
    results = tetvol.render_series(series, tmp_path / "frames" / "f_{step:02d}_{time:g}.png", CAMERA, 40, 30, tf=TF,
                                   isosurfaces=[tetvol.Isosurface(0.6, (0.9, 0.9, 0.9), 0.5)],
                                   progress=lambda done, total: seen.append((done, total)))
    assert seen == [(k, 5) for k in range(1, 6)]
    assert [r["step"] for r in results] == list(range(5))
    for step, result in enumerate(results):
        assert result["out"] == str(tmp_path / "frames" / f"f_{step:02d}_{step:g}.png") and result["tet_steps"] > 0
        direct = tetvol.render(tetvol.load(paths[step]), CAMERA, 40, 30, tf=TF,
                               isosurfaces=[tetvol.Isosurface(0.6, (0.9, 0.9, 0.9), 0.5)])
        tetvol.write_image(tmp_path / "direct.png", direct.rgba)
        assert np.array_equal(read(result["out"]), read(tmp_path / "direct.png")), step
    assert sorted(os.listdir(tmp_path / "frames")) == [f"f_{s:02d}_{s:g}.png" for s in range(5)]
    # The frames differ (the blob moves): the steps are not one mesh rendered five times.
    assert not np.array_equal(read(results[0]["out"]), read(results[-1]["out"]))


def test_a_sweep_renders_every_combination_and_a_colormap_keeps_one_scale(tmp_path):
    """cameras x transfer functions over the chosen steps, each file named by all three; a
    colormap's name spans the first frame's step's range in every frame."""
    paths = write_series(tmp_path, 4)
    series = tetvol.load_series(paths)
    side = tetvol.Camera("orthographic", (2.5, 0.5, 0.5), (0.5, 0.5, 0.5), (0.0, 0.0, 1.0), height=1.5)
    results = tetvol.render_series(series, str(tmp_path / "s{step}_c{camera}_t{tf}.exr"), None, 24, 20,
                                   steps=[3, 1], cameras=[CAMERA, side], tfs=[TF, "viridis"])
    assert [os.path.basename(r["out"]) for r in results] == [
        f"s{s}_c{c}_t{t}.exr" for s in (3, 1) for c in (0, 1) for t in (0, 1)]
    for result in results:
        assert os.path.isfile(result["out"])
    first = series[0]
    for options, expected in (
            ({}, tetvol.scene.colormap_for(first, first.resolve_field(None), "viridis")),
            ({"colormap_range": (0.1, 0.9)}, tetvol.scene.colormap_for(first, first.resolve_field(None), "viridis",
                                                                       (0.1, 0.9))),
            ({"colormap_percentiles": (5, 95)}, tetvol.scene.colormap_for(first, first.resolve_field(None), "viridis",
                                                                          None, (5, 95)))):
        jobs = tetvol.series_render.frame_jobs(series, str(tmp_path / "{step}.png"), CAMERA, 8, 8, tf="viridis",
                                               **options)
        assert len(jobs) == 4
        for job in jobs:
            assert np.array_equal(job.tf.points, expected.points), options
    assert not np.array_equal(tetvol.scene.colormap_for(first, "value", "viridis", None, (5, 95)).points,
                              tetvol.scene.colormap_for(first, "value", "viridis").points)


def test_bad_requests_fail_before_any_frame(tmp_path):
    paths = write_series(tmp_path, 3)
    series = tetvol.load_series(paths)
    pattern = str(tmp_path / "f{step}.png")
    cases = [
        (dict(out=str(tmp_path / "frame.png")), "must name {step}"),
        (dict(out=str(tmp_path / "f{frame}.png")), "names frame"),
        (dict(out=str(tmp_path / "f{step.png")), "output pattern"),
        (dict(out=str(tmp_path / "f{step}.jpg")), "must end in .png or .exr"),
        (dict(out=str(tmp_path / "missing" / "f{step}.png")), "does not exist"),
        (dict(tf=None), "nothing to draw"),
        (dict(cameras=[CAMERA]), "not both or neither"),
        (dict(cameras=[CAMERA, "camera"], camera=None, out=str(tmp_path / "{step}{camera}.png")), "camera 1"),
        (dict(tfs=[TF, TF]), "give tf or tfs"),
        (dict(steps=[0, 5]), "step 5"),
        (dict(steps=[True]), "step True"),
        (dict(width=0), "width"),
        (dict(workers=-1), "workers"),
        (dict(workers=2, scheduler="tcp://127.0.0.1:1"), "not both"),
        (dict(tf=TF, steps=[0, 0]), "both be written"),
    ]
    for change, message in cases:
        arguments = dict(out=pattern, camera=CAMERA, width=8, height=8, tf=TF)
        arguments.update(change)
        with pytest.raises(InvalidArgumentError, match=message.replace("{", r"\{").replace("}", r"\}")):
            tetvol.render_series(series, **arguments)
    with pytest.raises(InvalidArgumentError, match="MeshSeries"):
        tetvol.render_series(paths, pattern, CAMERA, 8, 8, tf=TF)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(p.name for p in paths)   # nothing written


def test_a_failing_step_raises_its_error(tmp_path):
    paths = write_series(tmp_path, 3)
    series = tetvol.load_series(paths)
    paths[1].write_bytes(b"not a mesh")
    with pytest.raises(tetvol.errors.TetvolError, match="blob_001"):
        tetvol.render_series(series, str(tmp_path / "f{step}.png"), CAMERA, 8, 8, tf=TF)


def test_a_local_cluster_that_loses_a_worker_gives_the_serial_frames(tmp_path):
    """24 steps on a 2-worker LocalCluster, one worker killed (SIGKILL) once a few frames are done:
    every frame is written once, complete, and equal to the serial run's, in order."""
    distributed = pytest.importorskip("distributed")
    paths = write_series(tmp_path, 24, n=20)
    series = tetvol.load_series(paths)
    (tmp_path / "serial").mkdir()
    (tmp_path / "cluster").mkdir()
    options = dict(tf=TF, samples=4)
    serial = tetvol.render_series(series, str(tmp_path / "serial" / "f{step:02d}.png"), CAMERA, 96, 72, **options)
    killed = []

    def kill_one(done, total):
        if done == 3 and not killed:
            pids = distributed.default_client().run(os.getpid)
            address, pid = sorted(pids.items())[0]
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)

    cluster = tetvol.render_series(series, str(tmp_path / "cluster" / "f{step:02d}.png"), CAMERA, 96, 72,
                                   workers=2, progress=kill_one, **options)
    assert len(killed) == 1
    assert [r["step"] for r in cluster] == list(range(24))
    assert sorted(os.listdir(tmp_path / "cluster")) == [f"f{s:02d}.png" for s in range(24)]   # no temporaries
    for a, b in zip(serial, cluster):
        assert np.array_equal(read(a["out"]), read(b["out"])), b["out"]


def test_cli_render_series(tmp_path, capsys):
    paths = write_series(tmp_path, 4)
    camera = tmp_path / "camera.json"
    camera.write_text(json.dumps(CAMERA.to_json()))
    tf = tmp_path / "tf.json"
    tf.write_text(json.dumps(TF.to_json()))
    (tmp_path / "frames").mkdir()
    out = str(tmp_path / "frames" / "frame_{step:04d}.png")
    code = cli.main(["render-series", str(paths[0]), "--tf", str(tf), "--camera", str(camera), "--size", "20x16",
                     "--out", out, "--steps", "1:4:2", "--stats", str(tmp_path / "stats.json")])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert sorted(os.listdir(tmp_path / "frames")) == ["frame_0001.png", "frame_0003.png"]
    assert "2 frames in this process" in captured.out and "2/2 frames" in captured.err
    code = cli.main(["render-series", str(paths[0]), "--tf", "viridis", "--percentiles", "2", "98", "--camera",
                     str(camera), "--size", "20x16", "--out", out])
    assert code == 0, capsys.readouterr().err
    capsys.readouterr()
    for argv, message in ((["--steps", "9:12"], "selects none"), (["--steps", "a:b"], "FIRST:END"),
                          (["--range", "0", "1", "--percentiles", "1", "99"], "not both"),
                          (["--workers", "-2"], "whole number"), (["--out", str(tmp_path / "f.png")], "{step}")):
        arguments = ["render-series", str(paths[0]), "--tf", "viridis", "--camera", str(camera), "--size", "8x8",
                     "--out", out] + argv
        code = cli.main(arguments)
        err = capsys.readouterr().err.strip()
        assert code == 2 and message in err and len(err.splitlines()) == 1, err


def test_temporaries_a_killed_worker_leaves_are_removed(tmp_path):
    """A worker killed while writing a frame leaves its temporary file beside it: the call removes
    such files at the end (here planted, as the kill cannot be timed), not the frames or other files."""
    pytest.importorskip("distributed")
    paths = write_series(tmp_path, 2)
    series = tetvol.load_series(paths)
    (tmp_path / "out").mkdir()
    planted = [tmp_path / "out" / ".f0.4242-deadbeef.part.png", tmp_path / "out" / ".f1.17-0a1b2c3d.part.png"]
    keep = [tmp_path / "out" / "notes.txt", tmp_path / "out" / ".f0.png"]
    for path in planted + keep:
        path.write_bytes(b"x")
    tetvol.render_series(series, str(tmp_path / "out" / "f{step}.png"), CAMERA, 8, 8, tf=TF, workers=1)
    assert sorted(os.listdir(tmp_path / "out")) == sorted([".f0.png", "f0.png", "f1.png", "notes.txt"])
