# SPDX-License-Identifier: GPL-3.0-or-later
"""The command line and image output."""
import json
import subprocess
import sys

import numpy as np
import OpenImageIO as oiio
import pytest

import tetvol
from tetvol import errors
from tetvol.image import to_srgb8
from meshes import grid_mesh


def run_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "tetvol", *map(str, args)], capture_output=True, text=True, cwd=cwd,
                          timeout=300)


@pytest.fixture
def scene(tmp_path):
    mesh = grid_mesh(9, lambda x, y, z: x + y * z)
    tetvol.save(mesh, tmp_path / "mesh.npz")
    (tmp_path / "tf.json").write_text(json.dumps({"points": [[0, 0.2, 0.3, 1.0, 0.5], [2, 1.0, 0.5, 0.2, 3.0]]}))
    (tmp_path / "camera.json").write_text(json.dumps(
        {"projection": "perspective", "eye": [1.8, -1.6, 1.5], "target": [0.5, 0.5, 0.5], "up": [0, 0, 1], "fov_y": 40}))
    return tmp_path


def read_image(path):
    inp = oiio.ImageInput.open(str(path))
    spec = inp.spec()
    data = inp.read_image("float")
    inp.close()
    return spec, data


def test01_render_writes_exr_png_and_stats(scene):
    out = run_cli("render", scene / "mesh.npz", "--tf", scene / "tf.json", "--camera", scene / "camera.json",
                  "--size", "48x32", "--out", scene / "out.exr", "--iso", "0.9:1,0.8,0.6,0.7", "--stats",
                  scene / "stats.json", "--mode", "exact", "--threads", "2")
    assert out.returncode == 0, out.stderr
    assert "tet steps" in out.stdout
    spec, data = read_image(scene / "out.exr")
    assert (spec.width, spec.height, spec.nchannels) == (48, 32, 5)
    assert list(spec.channelnames) == ["R", "G", "B", "A", "Z"]
    stats = json.loads((scene / "stats.json").read_text())
    assert stats["width"] == 48 and stats["mode"] == "exact" and stats["threads"] == 2
    # The EXR holds what the API renders (half precision).
    mesh = tetvol.load(scene / "mesh.npz")
    camera = tetvol.Camera.from_json(scene / "camera.json")
    tf = tetvol.TransferFunction.from_json(scene / "tf.json")
    api = tetvol.render(mesh, camera, 48, 32, tf=tf, isosurfaces=[tetvol.Isosurface(0.9, (1, 0.8, 0.6), 0.7)],
                        mode="exact")
    assert np.allclose(data[..., :4], api.rgba, atol=2e-3)
    png = run_cli("render", scene / "mesh.npz", "--tf", scene / "tf.json", "--camera", scene / "camera.json",
                  "--size", "48x32", "--out", scene / "out.png")
    assert png.returncode == 0, png.stderr
    spec, _ = read_image(scene / "out.png")
    assert (spec.width, spec.height, spec.nchannels) == (48, 32, 4)


def test02_info(scene, data_dir):
    out = run_cli("info", scene / "mesh.npz")
    assert out.returncode == 0 and "tetrahedra" in out.stdout and "3,072" in out.stdout
    out = run_cli("info", data_dir / "bluntfinxyz.bin", "--q", data_dir / "bluntfinq.bin", "--json")
    report = json.loads(out.stdout)
    assert report["fields"][:4] == ["density", "momentum", "energy", "velocity_magnitude"]
    assert "mach_number" in report["fields"] and "vorticity_magnitude" in report["fields"]
    assert any(note.startswith("PLOT3D grid, 1 block: block 0 (40x32x32)") for note in report["notes"])
    assert report["conflicting_duplicates"] == 39


@pytest.mark.parametrize("args, message", [
    (["render", "missing.vtu", "--camera", "camera.json", "--size", "8x8", "--out", "o.png", "--tf", "tf.json"],
     "no such file"),
    (["render", "mesh.npz", "--camera", "camera.json", "--size", "8by8", "--out", "o.png"], "size must look like"),
    (["render", "mesh.npz", "--camera", "camera.json", "--size", "8x8", "--out", "o.jpg", "--tf", "tf.json"],
     "must end in .exr or .png"),
    (["render", "mesh.npz", "--camera", "camera.json", "--size", "8x8", "--out", "o.png"], "nothing to draw"),
    (["render", "mesh.npz", "--camera", "nocam.json", "--size", "8x8", "--out", "o.png", "--tf", "tf.json"],
     "no such file"),
    (["render", "mesh.npz", "--camera", "camera.json", "--size", "8x8", "--out", "o.png", "--iso", "x:1,2"],
     "isosurface must look like"),
    (["render", "mesh.npz", "--camera", "camera.json", "--size", "8x8", "--out", "o.png", "--tf", "tf.json",
      "--field", "pressure"], "field 'pressure' not found"),
    (["render", "mesh.npz", "--camera", "camera.json", "--size", "8x8", "--out", "o.png", "--tf", "tf.json",
      "--backend", "cuda"], "not available"),
    (["info", "tf.json"], "meshio could not read it"),
])
def test03_bad_input_prints_one_line_and_exits_2(scene, args, message):
    out = run_cli(*args, cwd=scene)
    assert out.returncode == 2
    assert message in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and "Traceback" not in out.stderr


def test04_bad_mesh_file_reports_the_problem(scene):
    points = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [np.nan, 0, 1]])
    np.savez(scene / "bad.npz", points=points, tets=np.array([[0, 1, 2, 3]]), value=np.zeros(4))
    out = run_cli("info", scene / "bad.npz")
    assert out.returncode == 2 and "points[3] = (nan, 0, 1) is not finite" in out.stderr


def test05_png_is_srgb_with_straight_alpha(tmp_path):
    rgba = np.zeros((2, 3, 4), dtype=np.float32)
    rgba[0, 0] = [0.25, 0.1, 0.0, 0.5]   # premultiplied: straight colour (0.5, 0.2, 0)
    rgba[0, 1] = [0.0031308, 0.0, 1.0, 1.0]
    rgba[1, 2] = [0.0, 0.0, 0.0, 0.0]
    tetvol.write_image(tmp_path / "a.png", rgba)
    cfg = oiio.ImageSpec()
    cfg.attribute("oiio:UnassociatedAlpha", 1)
    inp = oiio.ImageInput.open(str(tmp_path / "a.png"), cfg)
    data = inp.read_image("uint8")
    inp.close()
    assert np.array_equal(data, to_srgb8(rgba))
    srgb = lambda c: 1.055 * c ** (1 / 2.4) - 0.055
    assert data[0, 0].tolist() == [round(srgb(0.5) * 255), round(srgb(0.2) * 255), 0, 128]
    assert data[0, 1].tolist() == [round(0.0031308 * 12.92 * 255), 0, 255, 255]


def test06_exr_is_linear_premultiplied(tmp_path):
    rgba = np.random.default_rng(0).uniform(size=(5, 7, 4)).astype(np.float32)
    tetvol.write_image(tmp_path / "f.exr", rgba, exr_type="float")
    _, data = read_image(tmp_path / "f.exr")
    assert np.array_equal(data, rgba)
    tetvol.write_image(tmp_path / "h.exr", rgba)
    _, data = read_image(tmp_path / "h.exr")
    assert np.allclose(data, rgba, atol=1e-3)


def test07_image_errors(tmp_path):
    with pytest.raises(errors.InvalidArgumentError, match="shape"):
        tetvol.write_image(tmp_path / "a.png", np.zeros((4, 4, 3)))
    with pytest.raises(errors.InvalidArgumentError, match="NaN"):
        tetvol.write_image(tmp_path / "a.png", np.full((2, 2, 4), np.nan))
    with pytest.raises(errors.InvalidArgumentError, match="unsupported image format"):
        tetvol.write_image(tmp_path / "a.tif", np.zeros((2, 2, 4)))
    with pytest.raises(errors.InvalidArgumentError, match="does not exist"):
        tetvol.write_image(tmp_path / "no" / "a.png", np.zeros((2, 2, 4)))
