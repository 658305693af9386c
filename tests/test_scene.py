# SPDX-License-Identifier: GPL-3.0-or-later
"""Scenes of several volumes: identities that must hold exactly (coincident instances, transformed
instances, disjoint volumes against one merged mesh) and overlapping media against the float64
reference extended to several meshes (tetvol.reference.render_reference_scene)."""
import warnings

import numpy as np
import pytest

import tetvol
from closed_forms import box_chord
from meshes import delaunay_mesh, grid_mesh, torus_mesh
from tetvol import reference

TF = tetvol.TransferFunction([(-1.5, 0.1, 0.2, 0.9, 0.3), (-0.2, 0.2, 0.8, 0.3, 1.2), (0.4, 0.9, 0.6, 0.1, 0.1),
                              (0.9, 1.0, 0.3, 0.2, 2.0), (1.6, 1.0, 1.0, 1.0, 0.6)])
ISOS = (tetvol.Isosurface(-0.4, (0.3, 0.5, 1.0), 0.5), tetvol.Isosurface(0.7, (1.0, 0.7, 0.3), 0.7))


def smooth(x, y, z):
    return np.sin(2 * x) * np.cos(3 * y) + 0.7 * z


def doubled(tf: tetvol.TransferFunction) -> tetvol.TransferFunction:
    points = tf.points
    points[:, 4] *= 2
    return tetvol.TransferFunction(points)


def random_affine(rng, scale_range=(0.5, 2.0)) -> np.ndarray:
    """A random rotation times a random non-uniform scale and shear, plus a translation."""
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    shear = np.eye(3) + np.triu(rng.uniform(-0.3, 0.3, (3, 3)), 1)
    m = np.eye(4)
    m[:3, :3] = q @ shear @ np.diag(rng.uniform(*scale_range, 3))
    m[:3, 3] = rng.uniform(-0.5, 0.5, 3)
    return m


def transformed(mesh: tetvol.TetMesh, matrix: np.ndarray) -> tetvol.TetMesh:
    points = mesh.points @ matrix[:3, :3].T + matrix[:3, 3]
    return tetvol.TetMesh(points, mesh.tets, mesh.point_data)


def render(scene, camera, size=(40, 32), **kwargs):
    kwargs.setdefault("early_termination", None)
    return tetvol.render(scene, camera, *size, **kwargs)


@pytest.mark.parametrize("mode", ["exact", "preint"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test01_coincident_instances_double_the_extinction(mode, seed):
    """Two instances of one mesh in one place are one medium of twice the extinction (emission
    doubles with it, so the colour is unchanged): exact to float precision in both modes."""
    rng = np.random.default_rng(seed)
    mesh = delaunay_mesh(rng, 250)
    eye = rng.normal(size=3)
    camera = tetvol.Camera.perspective(3.2 * eye / np.linalg.norm(eye), [0, 0, 0], [0, 0, 1], 40)
    transform = random_affine(rng) if seed else None
    scene = tetvol.Scene()
    scene.add(mesh, tf=TF, transform=transform)
    scene.add(mesh, tf=TF, transform=transform)
    single = tetvol.Scene()
    single.add(mesh, tf=doubled(TF), transform=transform)
    two, one = render(scene, camera, mode=mode), render(single, camera, mode=mode)
    assert one.rgba[..., 3].max() > 0.3
    tolerance = 1e-5 if mode == "exact" else 1e-4
    assert np.abs(two.rgba - one.rgba).max() < tolerance
    assert two.stats["volumes"] == 2 and two.stats["num_tets"] == mesh.num_tets  # one mesh, shared


@pytest.mark.parametrize("seed", range(6))
def test02_transformed_instance_equals_transformed_points(seed):
    """A volume placed by an affine map renders as the mesh whose points went through that map:
    colour, isosurface shading (normals by the inverse transpose) and depth, for random rotations,
    non-uniform scales, shears and translations, both projections."""
    rng = np.random.default_rng(100 + seed)
    mesh = grid_mesh(7, smooth, lo=-1, hi=1)
    matrix = random_affine(rng)
    eye = rng.normal(size=3)
    eye = 3.5 * eye / np.linalg.norm(eye)
    if seed % 2:
        camera = tetvol.Camera.orthographic(eye, matrix[:3, 3], [0, 0, 1], 3.4)
    else:
        camera = tetvol.Camera.perspective(eye, matrix[:3, 3], [0, 0, 1], 45)
    scene = tetvol.Scene()
    scene.add(mesh, tf=TF, isosurfaces=ISOS, transform=matrix)
    moved = transformed(tetvol.TetMesh(mesh.points, mesh.tets, mesh.point_data), matrix)
    a = render(scene, camera, mode="exact")
    b = render(moved, camera, tf=TF, isosurfaces=ISOS, mode="exact")
    assert b.rgba[..., 3].max() > 0.3
    assert np.abs(a.rgba - b.rgba).max() < 2e-5
    hit = np.isfinite(b.depth)
    assert hit.any() and np.array_equal(hit, np.isfinite(a.depth))
    assert np.allclose(a.depth[hit], b.depth[hit], rtol=1e-5, atol=1e-6)


def test03_scaled_volume_is_optically_thicker():
    """Extinction is per world unit: a constant medium scaled by s along the ray transmits
    exp(-tau s L), which an orthographic ray through a box shows in closed form."""
    mesh = grid_mesh(3, lambda x, y, z: 0 * x + 1.0)
    tau = 0.7
    tf = tetvol.TransferFunction([(0.0, 1, 1, 1, tau), (2.0, 1, 1, 1, tau)])
    camera = tetvol.Camera.orthographic([0.5, 0.5, -5], [0.5, 0.5, 0], [0, 1, 0], 0.2)
    for s in (0.25, 1.0, 3.0):
        matrix = np.diag([1.0, 1.0, s, 1.0])
        scene = tetvol.Scene()
        scene.add(mesh, tf=tf, transform=matrix)
        alpha = render(scene, camera, size=(4, 4), mode="exact").rgba[..., 3]
        assert np.allclose(alpha, 1 - np.exp(-tau * s), atol=2e-6)


@pytest.mark.parametrize("mode", ["exact", "preint"])
def test04_disjoint_volumes_equal_one_merged_mesh(mode):
    """Two linked tori (rays leave one, cross the other and come back) as two volumes, and as one
    mesh holding both: the same image."""
    torus = torus_mesh(20, 8, 2)
    ring = np.eye(4)
    ring[:3, :3] = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]])  # rotated into the x-z plane
    ring[:3, 3] = [1.0, 0, 0]                                    # through the first one's hole
    scene = tetvol.Scene()
    scene.add(torus, tf=TF, isosurfaces=ISOS)
    scene.add(torus, tf=TF, isosurfaces=ISOS, transform=ring)
    other = transformed(torus, ring)
    merged = tetvol.TetMesh(np.concatenate([torus.points, other.points]),
                            np.concatenate([torus.tets, torus.tets + torus.num_points]),
                            {"value": np.concatenate([torus.point_data["value"], other.point_data["value"]])})
    for eye in ([0.6, -4.0, 2.2], [4.0, 0.3, 0.4], [0.5, 0.2, 4.0]):
        camera = tetvol.Camera.perspective(eye, [0.5, 0, 0], [0, 0, 1], 50)
        a = render(scene, camera, mode=mode)
        b = render(merged, camera, tf=TF, isosurfaces=ISOS, mode=mode)
        assert b.rgba[..., 3].max() > 0.3 and b.stats["reentries"] > 0
        assert np.abs(a.rgba - b.rgba).max() < 2e-5
        hit = np.isfinite(b.depth)
        assert np.array_equal(hit, np.isfinite(a.depth))
        assert np.allclose(a.depth[hit], b.depth[hit], rtol=1e-5, atol=1e-6)


def _reference_volume(mesh, matrix, tf, isosurfaces):
    points = mesh.points @ matrix[:3, :3].T + matrix[:3, 3]
    return dict(points=points, tets=mesh.tets, values=mesh.point_data["value"],
                tf=None if tf is None else tf.points, isosurfaces=[(i.value, i.color, i.opacity) for i in isosurfaces])


@pytest.mark.parametrize("mode", ["exact", "preint"])
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test05_overlapping_volumes_against_the_reference(mode, seed):
    """Partly overlapping volumes with different transfer functions and isosurfaces, shifted and
    turned at random: the overlapping media add, checked against the float64 reference."""
    rng = np.random.default_rng(200 + seed)
    first = delaunay_mesh(rng, 200)
    second = grid_mesh(6, smooth, lo=-1, hi=1)
    tf2 = tetvol.TransferFunction([(-1.0, 0.9, 0.2, 0.1, 0.8), (0.0, 0.3, 0.9, 0.4, 0.0), (1.0, 0.2, 0.3, 1.0, 1.5)])
    iso2 = (tetvol.Isosurface(0.3, (0.9, 0.9, 0.2), 0.4),)
    m1 = np.eye(4)
    m2 = random_affine(rng, (0.6, 1.0))
    m2[:3, 3] = rng.uniform(-0.8, 0.8, 3)
    scene = tetvol.Scene()
    scene.add(first, tf=TF, isosurfaces=ISOS[:1], transform=m1)
    scene.add(second, tf=tf2, isosurfaces=iso2, transform=m2)
    eye = rng.normal(size=3)
    camera = tetvol.Camera.perspective(3.6 * eye / np.linalg.norm(eye), [0, 0, 0], [0, 0, 1], 48)
    result = render(scene, camera, size=(28, 24), mode=mode)
    rgba, depth = reference.render_reference_scene(
        [_reference_volume(first, m1, TF, ISOS[:1]), _reference_volume(second, m2, tf2, iso2)],
        camera.to_json(), 28, 24)
    assert rgba[..., 3].max() > 0.3
    tolerance = 2e-5 if mode == "exact" else 1e-4
    err = np.abs(result.rgba - rgba)
    assert err.max() < tolerance, f"max error {err.max():.3g} at {np.unravel_index(err.argmax(), err.shape)}"
    hit = np.isfinite(depth)
    assert np.array_equal(hit, np.isfinite(result.depth))
    assert np.allclose(result.depth[hit], depth[hit], rtol=1e-4, atol=1e-5)


def test06_overlap_of_many_volumes():
    """Eight volumes overlapping (each shifted by a millionth of the box, so none is the same medium
    in the same place): against the reference, and close to one medium of eight times the
    extinction; a ninth is more than a ray walks at once, left out of those rays and counted."""
    mesh = grid_mesh(4, smooth, lo=-1, hi=1)
    camera = tetvol.Camera.perspective([2.5, -2.0, 1.5], [0, 0, 0], [0, 0, 1], 40)
    points = TF.points.copy()
    points[:, 4] *= 8
    single = tetvol.Scene()
    single.add(mesh, tf=tetvol.TransferFunction(points))
    scene = tetvol.Scene()

    def shifted(k):
        m = np.eye(4)
        m[0, 3] = 2e-6 * k
        return m
    for k in range(8):
        scene.add(mesh, tf=TF, transform=shifted(k))
    with warnings.catch_warnings():
        warnings.simplefilter("error", tetvol.errors.IncompleteImageWarning)  # eight fit: no warning
        a = render(scene, camera, size=(20, 16), mode="exact")
    rgba, _ = reference.render_reference_scene([_reference_volume(mesh, shifted(k), TF, ()) for k in range(8)],
                                               camera.to_json(), 20, 16)
    assert rgba[..., 3].max() > 0.5
    assert np.abs(a.rgba - rgba).max() < 5e-5 and a.stats["dropped_volumes"] == 0
    assert np.abs(a.rgba - render(single, camera, size=(20, 16), mode="exact").rgba).max() < 1e-3
    scene.add(mesh, tf=TF, transform=shifted(8))
    assert tetvol._core.MAX_OVERLAPPING_VOLUMES == 8
    with pytest.warns(tetvol.errors.IncompleteImageWarning, match="at most 8 overlapping volumes"):
        assert render(scene, camera, size=(20, 16), mode="exact").stats["dropped_volumes"] > 0


@pytest.mark.parametrize("mode", ["exact", "preint"])
def test06b_coincident_volumes_with_different_media_against_the_reference(mode):
    """One mesh in one place with two transfer functions and isosurfaces: two media in every tet,
    walked together (only identical media merge into one), against the float64 reference."""
    mesh = grid_mesh(6, smooth, lo=-1, hi=1)
    tf2 = tetvol.TransferFunction([(-1.0, 0.9, 0.2, 0.1, 0.8), (0.0, 0.3, 0.9, 0.4, 0.0), (1.0, 0.2, 0.3, 1.0, 1.5)])
    iso2 = (tetvol.Isosurface(0.3, (0.9, 0.9, 0.2), 0.4),)
    scene = tetvol.Scene()
    scene.add(mesh, tf=TF, isosurfaces=ISOS)
    scene.add(mesh, tf=tf2, isosurfaces=iso2)
    camera = tetvol.Camera.perspective([2.4, -2.6, 1.5], [0, 0, 0], [0, 0, 1], 45)
    result = render(scene, camera, size=(24, 20), mode=mode)
    flat = tetvol.TetMesh(mesh.points, mesh.tets, mesh.point_data)  # the reference's own gradients
    rgba, depth = reference.render_reference_scene(
        [_reference_volume(flat, np.eye(4), TF, ISOS), _reference_volume(flat, np.eye(4), tf2, iso2)],
        camera.to_json(), 24, 20)
    assert rgba[..., 3].max() > 0.3
    assert np.abs(result.rgba - rgba).max() < (2e-5 if mode == "exact" else 1e-4)
    hit = np.isfinite(depth)
    assert np.array_equal(hit, np.isfinite(result.depth))


def test07_scene_validation():
    mesh = grid_mesh(3, smooth)
    scene = tetvol.Scene()
    with pytest.raises(tetvol.errors.InvalidArgumentError, match="singular"):
        scene.add(mesh, tf=TF, transform=np.diag([1.0, 0.0, 1.0, 1.0]))
    with pytest.raises(tetvol.errors.InvalidArgumentError, match="last row"):
        scene.add(mesh, tf=TF, transform=[[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1]])
    with pytest.raises(tetvol.errors.InvalidArgumentError, match="4x4"):
        scene.add(mesh, tf=TF, transform=np.eye(3))
    with pytest.raises(tetvol.errors.InvalidArgumentError, match="not finite"):
        scene.add(mesh, tf=TF, transform=np.diag([1.0, np.nan, 1.0, 1.0]))
    with pytest.raises(tetvol.errors.InvalidArgumentError, match="field 'nope'"):
        scene.add(mesh, field="nope", tf=TF)
    with pytest.raises(tetvol.errors.InvalidArgumentError, match="TetMesh"):
        scene.add("mesh", tf=TF)
    assert len(scene) == 0
    scene.add(mesh, tf=TF)
    camera = tetvol.Camera.perspective([2, 2, 2], [0.5, 0.5, 0.5], [0, 0, 1], 40)
    with pytest.raises(tetvol.errors.InvalidArgumentError, match="Scene.add"):
        tetvol.render(scene, camera, 8, 8, tf=TF)
    # An empty scene renders nothing, without error.
    empty = tetvol.render(tetvol.Scene(), camera, 8, 8)
    assert not empty.rgba.any() and empty.stats["volumes"] == 0


def test08_film_samples_depth_and_background():
    """samples = n^2 equals rendering n times larger and averaging; camera-axis depth is the ray
    depth times the cosine to the forward axis; a background is composited behind."""
    mesh = grid_mesh(5, smooth, lo=-1, hi=1)
    camera = tetvol.Camera.perspective([2.5, -2.5, 1.8], [0, 0, 0], [0, 0, 1], 40)
    fine = tetvol.render(mesh, camera, 48, 36, tf=TF, isosurfaces=ISOS)
    coarse = tetvol.render(mesh, camera, 16, 12, tf=TF, isosurfaces=ISOS, samples=9)
    assert np.abs(coarse.rgba - fine.rgba.reshape(12, 3, 16, 3, 4).mean(axis=(1, 3))).max() < 1e-6
    assert np.array_equal(coarse.depth, fine.depth.reshape(12, 3, 16, 3).min(axis=(1, 3)))
    axis = tetvol.render(mesh, camera, 48, 36, tf=TF, isosurfaces=ISOS, depth="camera")
    _, directions = camera.rays(48, 36)
    cosine = directions @ camera.forward
    hit = np.isfinite(fine.depth)
    assert hit.any() and np.allclose(axis.depth[hit], fine.depth[hit] * cosine[hit], rtol=1e-6)
    bg = (0.2, 0.3, 0.4)
    over = tetvol.render(mesh, camera, 48, 36, tf=TF, isosurfaces=ISOS, background=bg)
    expected = fine.rgba.copy()
    expected[..., :3] += (1 - fine.rgba[..., 3:4]) * np.asarray(bg)
    expected[..., 3] = 1
    assert np.abs(over.rgba - expected).max() < 1e-6
    with pytest.raises(tetvol.errors.InvalidArgumentError, match="square"):
        tetvol.render(mesh, camera, 8, 8, tf=TF, samples=8)


def test09_scene_from_json_and_the_command_line(tmp_path):
    """A scene file names meshes, fields, transfer functions, isosurfaces and transforms; the CLI
    renders it to the same image as the API, and a mesh named twice is loaded once."""
    import json
    import subprocess
    import sys

    mesh = grid_mesh(5, smooth, lo=-1, hi=1)
    tetvol.save(mesh, tmp_path / "grid.npz")
    (tmp_path / "tf.json").write_text(json.dumps(TF.to_json()))
    shifted = np.eye(4)
    shifted[:3, 3] = [0.8, 0.3, 0.0]
    camera = tetvol.Camera.perspective([3.0, -3.0, 2.0], [0.4, 0, 0], [0, 0, 1], 45)
    doc = {"volumes": [{"mesh": "grid.npz", "tf": "tf.json"},
                       {"mesh": "grid.npz", "tf": TF.to_json(), "transform": shifted.tolist(),
                        "isosurfaces": [{"value": 0.2, "color": [0.9, 0.8, 0.3], "opacity": 0.6}]}],
           "camera": camera.to_json()}
    (tmp_path / "scene.json").write_text(json.dumps(doc))
    scene = tetvol.Scene.from_json(tmp_path / "scene.json")
    assert len(scene) == 2 and scene.volumes[0].mesh is scene.volumes[1].mesh
    expected = tetvol.render(scene, camera, 24, 20, backend="cpu")
    assert expected.rgba[..., 3].max() > 0.3
    out = tmp_path / "scene.exr"
    run = subprocess.run([sys.executable, "-m", "tetvol", "scene", str(tmp_path / "scene.json"), "--size", "24x20",
                          "--out", str(out), "--backend", "cpu"], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    import OpenImageIO
    written = OpenImageIO.ImageInput.open(str(out)).read_image("float")
    assert np.abs(written[..., :4] - expected.rgba).max() < 1e-3  # the EXR's half floats
    doc["volumes"][1]["transform"] = [[1, 0, 0], [0, 1, 0]]
    (tmp_path / "bad.json").write_text(json.dumps(doc))
    run = subprocess.run([sys.executable, "-m", "tetvol", "scene", str(tmp_path / "bad.json"), "--size", "8x8",
                          "--out", str(out)], capture_output=True, text=True)
    assert run.returncode == 2 and "Traceback" not in run.stderr and len(run.stderr.strip().splitlines()) == 1
    assert "volume 1" in run.stderr and "4x4" in run.stderr


def _random_instances(rng, count, region):
    """Random rigid maps times a uniform scale in [0.3, 0.8], half of them mirrored, with translations
    in [0, region)^3: placed independently, so some overlap."""
    out = []
    for _ in range(count):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        if (np.linalg.det(q) > 0) == (rng.uniform() < 0.5):
            q[:, 0] = -q[:, 0]
        m = np.eye(4)
        m[:3, :3] = q * rng.uniform(0.3, 0.8)
        m[:3, 3] = rng.uniform(0, region, 3)
        out.append(m)
    return out


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("projection", ["perspective", "orthographic"])
def test10_many_instances_against_closed_form_chords(seed, projection):
    """Hundreds of random instances (rotated, scaled, mirrored, some overlapping) of a unit cube of
    one constant medium, in small tiles so that each tile holds many: every pixel's optical depth is
    the extinction times the sum of the ray's chords through the cubes, in float64, whichever path
    the ray took (one volume's loops, or the scene tracer where volumes overlap or line up)."""
    rng = np.random.default_rng(seed)
    cube = tetvol.from_grid(np.ones((2, 2, 2)), np.eye(4))
    sigma, color = 0.9, np.array([0.2, 0.5, 0.9])
    tf = tetvol.TransferFunction([(0.0, *color, sigma), (2.0, *color, sigma)])
    region = 9.0
    instances = _random_instances(rng, 400, region)
    scene = tetvol.Scene()
    for m in instances:
        scene.add(cube, tf=tf, transform=m)
    c = region / 2
    eye = np.array([c, c, c]) + np.array([-2.2, -1.7, 1.3]) * region + rng.uniform(-1, 1, 3)
    if projection == "perspective":
        camera = tetvol.Camera.perspective(eye, [c, c, c], [0, 0, 1], 30)
    else:
        camera = tetvol.Camera.orthographic(eye, [c, c, c], [0, 0, 1], 1.3 * region)
    width, height = 44, 36
    result = render(scene, camera, size=(width, height), tile_size=16, mode="exact")
    o, d = camera.rays(width, height)
    depth = np.zeros((height, width))
    for m in instances:
        inverse = np.linalg.inv(m)
        lo_t, hi_t, _ = box_chord(o @ inverse[:3, :3].T + inverse[:3, 3], d @ inverse[:3, :3].T, 0.0, 1.0)
        if projection == "perspective":
            lo_t = np.maximum(lo_t, 0.0)
        depth += np.where(hi_t > lo_t, hi_t - lo_t, 0.0)  # d is a unit world direction: t is world length
    alpha = -np.expm1(-sigma * depth)
    assert (alpha > 0.05).mean() > 0.3 and result.stats["dropped_volumes"] == 0
    assert np.abs(result.rgba[..., 3] - alpha).max() < 2e-5
    assert np.abs(result.rgba[..., :3] - alpha[..., None] * color).max() < 2e-5


def test11_a_large_scene_cancels_while_it_is_planned():
    """Cancelling before any tile: the frame returns cancelled, with nothing drawn, from the
    planning of a scene of many instances (polled every 1,024 volumes)."""
    cube = tetvol.from_grid(np.ones((2, 2, 2)), np.eye(4))
    scene = tetvol.Scene()
    for k in range(3000):
        m = np.eye(4)
        m[:3, 3] = [2.0 * (k % 15), 2.0 * (k // 15 % 15), 2.0 * (k // 225)]
        scene.add(cube, tf=TF, transform=m)
    camera = tetvol.Camera.perspective([-20, -25, 20], [15, 15, 14], [0, 0, 1], 40)
    fractions = []
    result = tetvol.render(scene, camera, 32, 24, progress=fractions.append, cancel=lambda: True)
    assert result.cancelled and result.stats["tiles_done"] == 0
    assert fractions == [0.0] and not result.rgba.any()
    assert tetvol.render(scene, camera, 32, 24).rgba[..., 3].max() > 0.5


def test12_add_instances_is_add_many_times():
    """Scene.add_instances renders bit for bit as the same volumes added one by one, indexes them the
    same way, and a bad matrix is named by its position and leaves the scene as it was."""
    rng = np.random.default_rng(7)
    mesh = grid_mesh(3, smooth, lo=-1, hi=1)
    maps = np.stack(_random_instances(rng, 40, 6.0))
    one_by_one, batched = tetvol.Scene(), tetvol.Scene()
    one_by_one.add(mesh, tf=TF)
    for m in maps:
        one_by_one.add(mesh, tf=TF, isosurfaces=ISOS, transform=m)
    batched.add(mesh, tf=TF)
    assert batched.add_instances(mesh, maps, tf=TF, isosurfaces=ISOS) == range(1, 41)
    assert len(batched) == 41 and batched.meshes == [mesh] and len(batched.volumes) == 41
    assert np.array_equal(batched.volume(17).transform, maps[16]) and batched.volume(17).isosurfaces == ISOS
    camera = tetvol.Camera.perspective([-8, -9, 7], [3, 3, 3], [0, 0, 1], 40)
    a, b = render(one_by_one, camera, tile_size=16), render(batched, camera, tile_size=16)
    assert a.rgba[..., 3].max() > 0.3 and np.array_equal(a.rgba, b.rgba) and np.array_equal(a.depth, b.depth)
    bad = maps.copy()
    bad[23, 3] = [0, 0, 1, 1]
    with pytest.raises(tetvol.errors.InvalidArgumentError, match="instance 23: transform: the last row"):
        batched.add_instances(mesh, bad, tf=TF)
    bad = maps.copy()
    bad[5, :3, :3] = 0
    with pytest.raises(tetvol.errors.InvalidArgumentError, match="instance 5: .*singular"):
        batched.add_instances(mesh, bad, tf=TF)
    with pytest.raises(tetvol.errors.InvalidArgumentError, match=r"shape \(n, 4, 4\)"):
        batched.add_instances(mesh, maps[0], tf=TF)
    with pytest.raises(tetvol.errors.InvalidArgumentError, match="volume index"):
        batched.volume(41)
    assert len(batched) == 41 and len(batched._native) == 41


def test13_media_that_cannot_show_are_left_out_when_planned():
    """A volume with no extinction over its field's range, no isosurface in it and no light from its
    emission field is left out of the frame (stats["invisible_volumes"]), and the image is the other
    volume's alone, bit for bit; one extinction at an interior control point, one isosurface or
    one glowing emission value in range keeps it, and it shows."""
    x = np.linspace(0.0, 1.0, 5)
    gx, gy, gz = np.meshgrid(x, x, x, indexing="ij")
    mesh = tetvol.from_grid(0.2 + 0.6 * gx, np.diag([0.25, 0.25, 0.25, 1.0]), fields={"glow": gy})
    visible = tetvol.TransferFunction([(0.0, 0.3, 0.6, 0.9, 1.0), (1.0, 0.9, 0.6, 0.3, 1.0)])
    behind = np.eye(4)
    behind[:3, 3] = [0.3, 0.4, -0.5]
    camera = tetvol.Camera.perspective([0.5, 0.5, 3.5], [0.5, 0.5, 0.0], [0, 1, 0], 40)
    alone = tetvol.Scene()
    alone.add(mesh, tf=visible)
    expected = render(alone, camera)
    zero = [(0.0, 1, 1, 1, 0.0), (1.0, 1, 1, 1, 0.0), (1.2, 1, 1, 1, 5.0)]  # extinction only beyond the range
    cases = [  # (tf points, isosurfaces, emission, invisible)
        (zero, (), None, True),
        ([(0.0, 1, 1, 1, 2.0), (0.1, 1, 1, 1, 0.0), (1.0, 1, 1, 1, 0.0)], (), None, True),  # held end: 0 over [0.2, 0.8]
        ([(0.4, 1, 1, 1, 0.0), (0.5, 1, 1, 1, 3.0), (0.6, 1, 1, 1, 0.0)], (), None, False),  # an interior peak
        ([(0.8, 1, 1, 1, 0.0), (0.8, 1, 1, 1, 2.0)], (), None, False),  # a jump at the range's end
        (None, (tetvol.Isosurface(0.9, (1, 1, 1), 1.0),), None, True),
        (None, (tetvol.Isosurface(0.5, (1, 1, 1), 1.0),), None, False),
        (zero, (), tetvol.Emission("glow", [(0.0, 0, 0, 0), (1.5, 0, 0, 0), (2.0, 5, 5, 5)]), True),  # dark on [0, 1]
        (zero, (), tetvol.Emission("glow", [(1.5, 5, 5, 5), (2.0, 0, 0, 0)]), False),  # held below 1.5: glows
        (zero, (), tetvol.Emission("glow", [(0.0, 0, 0, 0), (0.5, 4, 2, 1), (1.0, 0, 0, 0)]), False),
    ]
    for points, isos, emission, invisible in cases:
        scene = tetvol.Scene()
        scene.add(mesh, tf=visible)
        scene.add(mesh, tf=None if points is None else tetvol.TransferFunction(points), isosurfaces=isos,
                  transform=behind, emission=emission)
        result = render(scene, camera)
        assert result.stats["invisible_volumes"] == int(invisible), (points, isos, emission)
        assert np.array_equal(result.rgba, expected.rgba) == invisible, (points, isos)
        if invisible:
            assert np.array_equal(result.depth, expected.depth)


@pytest.mark.parametrize("mode", ["exact", "preint"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test14_volumes_one_behind_another_in_packets(mode, seed):
    """Three to six volumes in a row along the view (random turns and media, isosurfaces, some rows
    overlapping), so that most rays meet several one after another: those rays run each volume's
    packet loop with the radiance carried, bit for bit the scalar scene tracer's image (simd=False),
    and against the float64 reference."""
    rng = np.random.default_rng(1400 + seed)
    mesh = grid_mesh(4, smooth, lo=-1, hi=1)
    tfs = [TF, tetvol.TransferFunction([(-1.0, 0.9, 0.2, 0.1, 0.8), (0.0, 0.3, 0.9, 0.4, 0.0), (1.0, 0.2, 0.3, 1.0, 1.5)])]
    scene, volumes = tetvol.Scene(), []
    for k in range(int(rng.integers(3, 7))):
        m = random_affine(rng, (0.5, 0.8))
        m[:3, 3] = [rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), -3.5 * k]  # a row along -z, boxes apart
        tf = tfs[k % 2]
        isos = ISOS[:1] if k % 3 == 0 else ()
        scene.add(mesh, tf=tf, isosurfaces=isos, transform=m)
        volumes.append(_reference_volume(tetvol.TetMesh(mesh.points, mesh.tets, mesh.point_data), m, tf, isos))
    camera = tetvol.Camera.perspective([0.2, 0.1, 6.0], [0.0, 0.0, -5.0], [0, 1, 0], 30)
    packets = render(scene, camera, size=(24, 20), mode=mode)
    scalar = render(scene, camera, size=(24, 20), mode=mode, simd=False)
    assert np.array_equal(packets.rgba, scalar.rgba) and np.array_equal(packets.depth, scalar.depth)
    if packets.stats["simd"]:
        assert packets.stats["packet_tet_steps"] > 0.5 * packets.stats["tet_steps"]
    assert scalar.stats["packet_tet_steps"] == 0
    rgba, depth = reference.render_reference_scene(volumes, camera.to_json(), 24, 20)
    assert rgba[..., 3].max() > 0.5
    assert np.abs(packets.rgba - rgba).max() < (5e-5 if mode == "exact" else 2e-4)
    assert np.array_equal(np.isfinite(depth), np.isfinite(packets.depth))
