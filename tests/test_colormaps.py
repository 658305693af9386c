# SPDX-License-Identifier: GPL-3.0-or-later
"""Viewing as a ParaView user expects: transfer functions from named colormaps (through the cmap
package) over the data's range, a colormap name where a transfer function goes (render, Scene.add,
the CLI), the default field the first one that varies, and images that show themselves in a
notebook."""
import json
import subprocess
import sys

import cmap
import numpy as np
import pytest

import tetvol
from tetvol.errors import InvalidArgumentError
from tetvol.image import linear_to_srgb, srgb_to_linear
from meshes import grid_mesh

CAMERA = tetvol.Camera.perspective([1.8, -1.6, 1.5], [0.5, 0.5, 0.5], [0, 0, 1], 40)


@pytest.mark.parametrize("name, key", [("viridis", "viridis"), ("coolwarm", "matplotlib:coolwarm"),
                                       ("Cool to Warm", "paraview:coolwarm"), ("inferno", "inferno"),
                                       ("Viridis (matplotlib)", "viridis"), ("colorcet:fire", "colorcet:fire")])
@pytest.mark.parametrize("samples", [2, 7, 32, 256])
def test_colours_are_the_colormaps_in_linear_light(name, key, samples):
    """Control points evenly over the range take the colormap's own colours at those places,
    converted from sRGB to linear radiance (so an opaque region shows the colormap's colour)."""
    tf = tetvol.TransferFunction.from_colormap(name, (-2.0, 3.0), samples=samples)
    want = np.asarray(cmap.Colormap(key).lut(samples))[:, :3]
    assert len(tf) == samples
    assert np.allclose(tf.points[:, 0], np.linspace(-2.0, 3.0, samples))
    assert np.allclose(linear_to_srgb(tf.points[:, 1:4]), want, atol=1e-9)


def test_srgb_round_trip():
    c = np.linspace(0.0, 1.0, 1001)
    assert np.allclose(linear_to_srgb(srgb_to_linear(c)), c, atol=1e-12)


@pytest.mark.parametrize("seed", range(8))
def test_range_from_values_and_percentiles(seed):
    """The range is the finite values' minimum and maximum, or the requested percentiles of them;
    NaN and inf among them are left out, and a constant field gets a range around its value."""
    rng = np.random.default_rng(seed)
    values = rng.normal(rng.uniform(-1e3, 1e3), rng.uniform(0.1, 100.0), 500)
    dirty = np.concatenate([values, [np.nan, np.inf, -np.inf]])
    tf = tetvol.TransferFunction.from_colormap("viridis", values=dirty)
    assert tf.values[0] == values.min() and tf.values[-1] == values.max()
    lo, hi = sorted(rng.uniform(0, 100, 2))
    tf = tetvol.TransferFunction.from_colormap("viridis", values=dirty, percentiles=(lo, hi))
    assert np.allclose([tf.values[0], tf.values[-1]], np.percentile(values, [lo, hi]))
    constant = tetvol.TransferFunction.from_colormap("viridis", values=np.full(10, values[0]))
    assert constant.values[0] < values[0] < constant.values[-1]


@pytest.mark.parametrize("opacity, want", [("linear", lambda u: u), ("flat", lambda u: np.ones_like(u)),
                                           ([(0.0, 0.2), (0.5, 0.0), (1.0, 1.0)],
                                            lambda u: np.interp(u, [0, 0.5, 1], [0.2, 0.0, 1.0]))])
def test_opacity_is_scaled_by_density(opacity, want):
    tf = tetvol.TransferFunction.from_colormap("magma", (10.0, 20.0), opacity=opacity, density=2.5, samples=11)
    u = np.linspace(0.0, 1.0, 11)
    assert np.allclose(tf.points[:, 4], 2.5 * want(u))


@pytest.mark.parametrize("kwargs, match", [
    (dict(colormap="virdis", range=(0, 1)), "not a colormap the cmap package knows; similar: viridis"),
    (dict(colormap=3, range=(0, 1)), "expected a colormap name or a cmap.Colormap"),
    (dict(colormap="viridis"), r"give range=\(low, high\) or values="),
    (dict(colormap="viridis", range=(0, 1), values=[1, 2]), "not both"),
    (dict(colormap="viridis", range=(1, 1)), "low < high"),
    (dict(colormap="viridis", range=(0, np.nan)), "not finite"),
    (dict(colormap="viridis", values=[np.nan]), "no finite number"),
    (dict(colormap="viridis", values=[1, 2], percentiles=(50, 10)), "0 <= p_low < p_high <= 100"),
    (dict(colormap="viridis", range=(0, 1), percentiles=(1, 99)), "percentiles apply to values="),
    (dict(colormap="viridis", range=(0, 1), opacity="log"), "opacity must be 'linear', 'flat'"),
    (dict(colormap="viridis", range=(0, 1), opacity=[(0, 1.5)]), r"opacities must be in \[0, 1\]"),
    (dict(colormap="viridis", range=(0, 1), density=-1), "density must be >= 0"),
    (dict(colormap="viridis", range=(0, 1), samples=1), r"samples must be in \[2, 1024\]"),
])
def test_bad_colormap_arguments_name_the_problem(kwargs, match):
    with pytest.raises(InvalidArgumentError, match=match):
        tetvol.TransferFunction.from_colormap(**kwargs)


def test_a_colormap_name_renders_as_its_transfer_function():
    """render(tf="viridis") is the colormap over the field's range with the documented opacity (the
    mesh's diagonal sets its density), in render and in Scene.add alike."""
    mesh = grid_mesh(9, lambda x, y, z: 3.0 * x - y * z)
    values = mesh.point_data["value"]
    density = 3.0 / np.sqrt(3.0)   # the unit cube's diagonal
    explicit = tetvol.TransferFunction.from_colormap("viridis", values=values, density=density)
    by_name = tetvol.render(mesh, CAMERA, 40, 32, tf="viridis")
    assert np.array_equal(by_name.rgba, tetvol.render(mesh, CAMERA, 40, 32, tf=explicit).rgba)
    assert by_name.rgba[..., 3].max() > 0.3
    scene = tetvol.Scene()
    scene.add(mesh, tf="viridis")
    assert scene.volume(0).tf == explicit
    assert np.array_equal(tetvol.render(scene, CAMERA, 40, 32).rgba, by_name.rgba)
    with pytest.raises(InvalidArgumentError, match="similar: viridis"):
        tetvol.render(mesh, CAMERA, 8, 8, tf="virdis")


def test_the_default_field_is_the_first_that_varies():
    """A file whose first array is constant (the LOX post's density of 1) renders its first varying
    field by default, not an even fog; with every field constant the first is used."""
    base = grid_mesh(5, lambda x, y, z: x + 2 * y)
    n = base.num_points
    mesh = tetvol.TetMesh(base.points, base.tets, {"density": np.ones(n), "zero": np.zeros(n),
                                                   "pressure": base.point_data["value"]})
    assert mesh.resolve_field(None) == "pressure"
    assert mesh.resolve_field("density") == "density"
    flat = tetvol.TetMesh(base.points, base.tets, {"a": np.ones(n), "b": np.zeros(n)})
    assert flat.resolve_field(None) == "a"
    cells = tetvol.TetMesh(base.points, base.tets, {"a": np.ones(n)},
                           cell_data={"material": np.arange(base.num_tets) % 3})
    assert cells.resolve_field(None) == "material"


def test_images_show_themselves_in_a_notebook(tmp_path):
    mesh = grid_mesh(5, lambda x, y, z: x)
    result = tetvol.render(mesh, CAMERA, 24, 16, tf="viridis")
    png = result._repr_png_()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    path = tmp_path / "same.png"
    tetvol.write_image(path, result.rgba)
    assert path.read_bytes() == png


def test_the_cli_takes_a_colormap_name(tmp_path):
    mesh = grid_mesh(7, lambda x, y, z: x + y * z)
    tetvol.save(mesh, tmp_path / "mesh.npz")
    (tmp_path / "camera.json").write_text(json.dumps(CAMERA.to_json()))

    def cli(*args):
        return subprocess.run([sys.executable, "-m", "tetvol", "render", str(tmp_path / "mesh.npz"), "--camera",
                               str(tmp_path / "camera.json"), "--size", "32x24", *args], capture_output=True,
                              text=True, timeout=300)

    run = cli("--tf", "Cool to Warm", "--out", str(tmp_path / "a.exr"))
    assert run.returncode == 0, run.stderr
    run = cli("--tf", "viridis", "--range", "0", "1", "--out", str(tmp_path / "b.png"))
    assert run.returncode == 0, run.stderr
    run = cli("--tf", "viridis", "--percentiles", "5", "95", "--out", str(tmp_path / "p.exr"))
    assert run.returncode == 0, run.stderr
    run = cli("--tf", "viridis", "--percentiles", "5", "95", "--range", "0", "1", "--out", str(tmp_path / "q.png"))
    assert run.returncode == 2 and "not both" in run.stderr
    assert cli("--tf", "viridis", "--out", str(tmp_path / "v.exr")).returncode == 0
    import OpenImageIO as oiio
    full, clipped = (np.asarray(oiio.ImageBuf(str(tmp_path / f)).get_pixels(oiio.FLOAT)) for f in ("v.exr", "p.exr"))
    assert np.abs(full[..., :4] - clipped[..., :4]).max() > 0.01   # the same colormap over a narrower range (RGBA; Z aside)
    run = cli("--tf", "virdis", "--out", str(tmp_path / "c.png"))
    assert run.returncode == 2 and run.stderr.count("\n") == 1 and "similar: viridis" in run.stderr
    (tmp_path / "tf.json").write_text(json.dumps({"points": [[0, 1, 1, 1, 1]]}))
    run = cli("--tf", str(tmp_path / "tf.json"), "--range", "0", "1", "--out", str(tmp_path / "d.png"))
    assert run.returncode == 2 and "--range and --percentiles apply to a colormap" in run.stderr


@pytest.mark.parametrize("name, height, ticks", [("viridis", 256, 5), ("Cool to Warm", 100, 2), ("inferno", 600, 11)])
def test_a_legend_shows_the_colours_from_low_to_high(name, height, ticks):
    """The legend's bar is the transfer function's colour, its highest value at the top; its labels
    are drawn beside it (pixels of text right of the bar); the rest is transparent."""
    tf = tetvol.TransferFunction.from_colormap(name, (-3.0, 40.0))
    key = tetvol.legend(tf, height, title="pressure", ticks=ticks)
    assert key.shape[0] == height and key.shape[2] == 4
    column = key[:, 9]   # inside the bar (margin 6, bar 13 wide at the default font size)
    rows = np.flatnonzero(column[:, 3] == 1.0)
    assert rows.size > 0.5 * height
    # Each end's colour is found at that end of the bar, within the colour two rows further in (the
    # tick marks, drawn in white, cover the end rows themselves).
    step = 43.0 / len(rows)
    for value, inward, end in ((40.0, -1, rows[0]), (-3.0, 1, rows[-1])):
        want = tf.evaluate(value)[:3]
        tolerance = np.abs(tf.evaluate(value + inward * 2 * step)[:3] - want).sum() + 1e-3
        distance = np.abs(column[rows, :3] - want).sum(-1)
        assert distance.min() < tolerance and abs(rows[np.argmin(distance)] - end) <= 2
    assert key[:, 25:, 3].max() > 0.5            # labels
    assert key[-1, :, 3].max() == 0.0            # a transparent margin


def test_draw_legend_touches_only_its_panel():
    mesh = grid_mesh(7, lambda x, y, z: x + y)
    result = tetvol.render(mesh, CAMERA, 160, 120, tf="viridis")
    tf = tetvol.TransferFunction.from_colormap("viridis", values=mesh.point_data["value"])
    drawn = tetvol.draw_legend(result.rgba, tf, title="value")
    changed = np.any(drawn != result.rgba, axis=-1)
    cols, rows = np.flatnonzero(changed.any(0)), np.flatnonzero(changed.any(1))
    assert cols.min() > 100 and cols.max() == 160 - 5 and rows.min() > 10 and rows.max() < 110
    left = tetvol.draw_legend(result.rgba, tf, corner="left")
    assert np.flatnonzero(np.any(left != result.rgba, axis=-1).any(0)).max() < 60
    with pytest.raises(InvalidArgumentError, match="too small for a legend"):
        tetvol.draw_legend(result.rgba[:50], tf)
    with pytest.raises(InvalidArgumentError, match="corner must be 'right' or 'left'"):
        tetvol.draw_legend(result.rgba, tf, corner="top")
    with pytest.raises(InvalidArgumentError, match=r"ticks must be in \[2, 20\]"):
        tetvol.legend(tf, ticks=1)


def test_the_cli_draws_a_legend(tmp_path):
    mesh = grid_mesh(7, lambda x, y, z: x + y * z)
    tetvol.save(mesh, tmp_path / "mesh.npz")
    (tmp_path / "camera.json").write_text(json.dumps(CAMERA.to_json()))
    base = [sys.executable, "-m", "tetvol", "render", str(tmp_path / "mesh.npz"), "--camera",
            str(tmp_path / "camera.json"), "--size", "160x120", "--tf", "viridis"]
    plain = subprocess.run(base + ["--out", str(tmp_path / "a.exr")], capture_output=True, text=True, timeout=300)
    keyed = subprocess.run(base + ["--out", str(tmp_path / "b.exr"), "--legend"], capture_output=True, text=True,
                           timeout=300)
    assert plain.returncode == 0 and keyed.returncode == 0, plain.stderr + keyed.stderr
    import OpenImageIO as oiio
    a, b = (np.asarray(oiio.ImageBuf(str(tmp_path / f)).get_pixels(oiio.FLOAT)) for f in ("a.exr", "b.exr"))
    differs = np.any(a != b, axis=-1)
    assert differs[:, 100:].any() and not differs[:, :80].any()


@pytest.mark.parametrize("seed", range(6))
def test_probe_returns_the_field_where_the_points_are(seed):
    """mesh.probe: a linear field (which the tets interpolate exactly) is returned as it is at random
    points inside, NaN (or the given value) outside; on a random Delaunay mesh the tet found holds the
    point, as the brute-force locate says; a cell field gives its tet's value."""
    rng = np.random.default_rng(400 + seed)
    a = rng.normal(size=4)
    mesh = grid_mesh(int(rng.integers(3, 9)), lambda x, y, z: a[0] + a[1] * x + a[2] * y + a[3] * z)
    inside = rng.uniform(0.0, 1.0, (500, 3))
    want = a[0] + inside @ a[1:]
    assert np.allclose(mesh.probe(inside), want, atol=1e-12)
    assert np.isclose(mesh.probe(inside[0]), want[0], atol=1e-12)           # one point: one value
    out = rng.uniform(1.01, 2.0, (50, 3)) * rng.choice([-1, 1], (50, 3))
    assert np.isnan(mesh.probe(out)).all() and (mesh.probe(out, outside=-7.0) == -7.0).all()
    assert np.allclose(mesh.probe(mesh.points), mesh.point_data["value"], atol=1e-12)   # at the vertices

    from meshes import delaunay_mesh
    cloud = delaunay_mesh(rng, 80)
    values = rng.normal(size=cloud.num_tets)
    cells = tetvol.TetMesh(cloud.points, cloud.tets, cloud.point_data, cell_data={"c": values})
    sample = rng.uniform(-1.0, 1.0, (40, 3))
    got = cells.probe(sample, "c")
    for point, value in zip(sample, got):
        tet = cells.locate(point)
        assert (np.isnan(value) and tet < 0) or value == values[tet]


def test_probe_checks_its_points():
    mesh = grid_mesh(3, lambda x, y, z: x)
    with pytest.raises(InvalidArgumentError, match=r"expected an array of shape \(n, 3\)"):
        mesh.probe(np.zeros((4, 2)))
    with pytest.raises(InvalidArgumentError, match="probe points"):
        mesh.probe("here")
    with pytest.raises(InvalidArgumentError, match="field 'nope' not found"):
        mesh.probe([0.5, 0.5, 0.5], "nope")
    assert np.isnan(mesh.probe([np.nan, 0.5, 0.5]))
