# SPDX-License-Identifier: GPL-3.0-or-later
"""Hard cases, float32 range: field values, gradients, extinctions and coordinates far outside
what float32 products can hold render right (the core rescales by powers of two where needed),
never as a silent wrong picture. Each class over many random scales."""
import numpy as np
import pytest

import tetvol
from meshes import grid_mesh
from tetvol import errors, reference

BASE_TF = [(-1.0, 0.2, 0.4, 0.9, 0.4), (0.0, 0.9, 0.6, 0.2, 1.5), (1.0, 1.0, 0.9, 0.8, 0.7)]
CAMERA = tetvol.Camera.perspective([2.4, -2.1, 1.7], [0.5, 0.5, 0.5], [0, 0, 1], 40)


def field(x, y, z):
    return np.sin(3 * x) * np.cos(2 * y) + z - 0.5


def scaled_tf(value_scale=1.0, extinction_scale=1.0):
    return tetvol.TransferFunction([(v * value_scale, r, g, b, t * extinction_scale) for v, r, g, b, t in BASE_TF])


def reference_image(isosurfaces=()):
    mesh = grid_mesh(6, field)
    return tetvol.render(mesh, CAMERA, 24, 20, tf=scaled_tf(), isosurfaces=isosurfaces, mode="exact",
                         early_termination=None)


@pytest.mark.parametrize("exponent", [-300, -80, -40, -20, 20, 39, 60, 150, 300])
def test01_field_values_beyond_float32(exponent):
    """Values times 10^k, with the TF and isovalues scaled alike, give the unscaled image."""
    s = 10.0 ** exponent
    iso = [tetvol.Isosurface(0.25, (0.9, 0.9, 0.3), 0.6)]
    expected = reference_image(iso)
    mesh = grid_mesh(6, lambda x, y, z: s * field(x, y, z))
    result = tetvol.render(mesh, CAMERA, 24, 20, tf=scaled_tf(value_scale=s),
                           isosurfaces=[tetvol.Isosurface(0.25 * s, (0.9, 0.9, 0.3), 0.6)], mode="exact",
                           early_termination=None)
    assert expected.rgba[..., 3].max() > 0.3
    assert np.abs(result.rgba - expected.rgba).max() < 1e-5
    assert np.array_equal(np.isfinite(result.depth), np.isfinite(expected.depth))


@pytest.mark.parametrize("seed", range(4))
def test02_gradients_beyond_float32_shade_right(seed):
    """A steep field (gradients ~1e19 to 1e30, whose squares overflow float32) shades its
    isosurface like the gentle one."""
    rng = np.random.default_rng(seed)
    s = 10.0 ** rng.uniform(19, 30)
    iso_value = rng.uniform(-0.3, 0.3)
    expected = tetvol.render(grid_mesh(6, field), CAMERA, 24, 20,
                             isosurfaces=[tetvol.Isosurface(iso_value, (0.8, 0.7, 0.5), 1.0)])
    steep = tetvol.render(grid_mesh(6, lambda x, y, z: s * field(x, y, z)), CAMERA, 24, 20,
                          isosurfaces=[tetvol.Isosurface(iso_value * s, (0.8, 0.7, 0.5), 1.0)])
    assert expected.rgba[..., 3].max() > 0.9
    assert np.abs(steep.rgba - expected.rgba).max() < 1e-4


@pytest.mark.parametrize("extinction", [1e25, 1e30, 1e38, 1e39, 1e300])
def test03_huge_extinction_is_opaque(extinction):
    mesh = grid_mesh(4, lambda x, y, z: 0 * x + 0.5)
    tf = tetvol.TransferFunction([(0.0, 0.8, 0.4, 0.2, extinction), (1.0, 0.8, 0.4, 0.2, extinction)])
    camera = tetvol.Camera.orthographic([0.5, 0.5, -3], [0.5, 0.5, 0], [0, 1, 0], 0.5)
    for mode in ("exact", "preint"):
        result = tetvol.render(mesh, camera, 6, 6, tf=tf, mode=mode, early_termination=None)
        assert np.all(np.isfinite(result.rgba)) and result.stats["nan_pixels"] == 0
        assert np.allclose(result.rgba[..., 3], 1.0)
        assert np.allclose(result.rgba[..., 0], 0.8, atol=1e-6)  # the emission of an opaque medium: its colour


@pytest.mark.parametrize("exponent", [-30, -20, -12, -6, 6, 12, 20, 30, 36])
@pytest.mark.parametrize("projection", ["perspective", "orthographic"])
def test04_coordinates_at_any_scale(exponent, projection):
    """The mesh and camera scaled by 10^k, extinction per unit length scaled by 10^-k, give the
    same image (and depths scaled by 10^k)."""
    s = 10.0 ** exponent
    iso = [tetvol.Isosurface(0.1, (0.4, 0.8, 0.9), 0.5)]
    if projection == "perspective":
        camera = CAMERA
        scaled_camera = tetvol.Camera.perspective(np.array([2.4, -2.1, 1.7]) * s, np.array([0.5, 0.5, 0.5]) * s,
                                                  [0, 0, 1], 40)
    else:
        camera = tetvol.Camera.orthographic([2.4, -2.1, 1.7], [0.5, 0.5, 0.5], [0, 0, 1], 1.6)
        scaled_camera = tetvol.Camera.orthographic(np.array([2.4, -2.1, 1.7]) * s, np.array([0.5, 0.5, 0.5]) * s,
                                                   [0, 0, 1], 1.6 * s)
    mesh = grid_mesh(6, field)
    expected = tetvol.render(mesh, camera, 24, 20, tf=scaled_tf(), isosurfaces=iso, mode="exact",
                             early_termination=None)
    small = grid_mesh(6, lambda x, y, z: field(x / s, y / s, z / s), lo=0.0, hi=s)
    result = tetvol.render(small, scaled_camera, 24, 20, tf=scaled_tf(extinction_scale=1 / s), isosurfaces=iso,
                           mode="exact", early_termination=None)
    assert expected.rgba[..., 3].max() > 0.3
    assert np.abs(result.rgba - expected.rgba).max() < 2e-5
    hit = np.isfinite(expected.depth)
    assert np.array_equal(hit, np.isfinite(result.depth))
    assert np.allclose(result.depth[hit], expected.depth[hit] * s, rtol=1e-5)


def offset_cases(rng, count):
    """(base, spread) pairs: a field's variation `spread` on top of `base`, |base| up to 1e8 times
    the spread, both at random magnitudes and signs."""
    for _ in range(count):
        spread = 10.0 ** rng.uniform(-3, 3)
        yield rng.choice([-1.0, 1.0]) * spread * 10.0 ** rng.uniform(1.5, 8), spread


@pytest.mark.parametrize("mode, tol", [("exact", 1e-5), ("preint", 2e-4)])
def test05_fields_far_from_zero_keep_their_resolution(mode, tol):
    """base + spread * f (pressures about 1e5, depths, temperatures in kelvin), the transfer function
    and isovalues moved alike: the image of f itself, and the float64 reference's, for bases up to
    1e8 times the spread (stored in float32 without an offset, 1e6 + [0, 2] erred by 4e-2)."""
    rng = np.random.default_rng(25)
    iso = (0.25, (0.9, 0.9, 0.3), 0.6)
    expected = tetvol.render(grid_mesh(6, field), CAMERA, 24, 20, tf=scaled_tf(),
                             isosurfaces=[tetvol.Isosurface(*iso)], mode=mode, early_termination=None)
    assert expected.rgba[..., 3].max() > 0.3
    for base, spread in offset_cases(rng, 10):
        mesh = grid_mesh(6, lambda x, y, z: base + spread * field(x, y, z))
        tf = tetvol.TransferFunction([(base + spread * v, r, g, b, t) for v, r, g, b, t in BASE_TF])
        isos = [tetvol.Isosurface(base + spread * iso[0], iso[1], iso[2])]
        result = tetvol.render(mesh, CAMERA, 24, 20, tf=tf, isosurfaces=isos, mode=mode, early_termination=None)
        assert np.abs(result.rgba - expected.rgba).max() < tol, (base, spread)
        assert np.array_equal(np.isfinite(result.depth), np.isfinite(expected.depth))
    # Against the float64 reference, which shares nothing with the fast path, on one of them.
    base, spread = 3.7e7, 0.5
    mesh = grid_mesh(5, lambda x, y, z: base + spread * field(x, y, z))
    tf = tetvol.TransferFunction([(base + spread * v, r, g, b, t) for v, r, g, b, t in BASE_TF])
    result = tetvol.render(mesh, CAMERA, 16, 12, tf=tf, mode=mode, early_termination=None)
    rgba, _ = reference.render_reference(mesh.points, mesh.tets, mesh.point_data["value"], CAMERA.to_json(), 16, 12,
                                         tf=tf.points)
    assert rgba[..., 3].max() > 0.3 and np.abs(result.rgba - rgba).max() < tol


def test06_cell_fields_far_from_zero_keep_their_resolution():
    """The same for a cell field: a value per tet on top of a large base, the transfer function moved
    alike, equals the image of the values alone."""
    rng = np.random.default_rng(26)
    mesh = grid_mesh(5, field)
    cells = rng.uniform(-1.0, 1.0, mesh.num_tets)
    plain = tetvol.TetMesh(mesh.points, mesh.tets, cell_data={"c": cells})
    expected = tetvol.render(plain, CAMERA, 20, 16, tf=scaled_tf(), mode="exact", early_termination=None)
    assert expected.rgba[..., 3].max() > 0.3
    for base, spread in offset_cases(rng, 6):
        shifted = tetvol.TetMesh(mesh.points, mesh.tets, cell_data={"c": base + spread * cells})
        tf = tetvol.TransferFunction([(base + spread * v, r, g, b, t) for v, r, g, b, t in BASE_TF])
        result = tetvol.render(shifted, CAMERA, 20, 16, tf=tf, mode="exact", early_termination=None)
        assert np.abs(result.rgba - expected.rgba).max() < 1e-5, (base, spread)


@pytest.mark.parametrize("exponent", [37, 38, 39, 100, 200, 300, -33, -36, -38, -45, -100, -300])
def test07_coordinates_beyond_float32_are_refused_by_name(exponent):
    """A scene too large or too small for float32 rays (box diagonal outside [1e-32, 1e37]) is an
    error naming the volume, its size and the range, placed by its points or by its transform;
    before, 1e38 rendered empty, 1e-38 partly, and 1e200 failed with 'up is parallel'."""
    s = 10.0 ** exponent
    camera = tetvol.Camera.perspective(np.array([2.4, -2.1, 1.7]) * s, np.array([0.5, 0.5, 0.5]) * s, [0, 0, 1], 40)
    big = grid_mesh(4, field, lo=0.0, hi=s)
    with pytest.raises(errors.InvalidArgumentError, match=r"volume 0: its world size .* outside .* 1e-32 to 1e\+37"):
        tetvol.render(big, camera, 8, 8, tf=scaled_tf(extinction_scale=1 / s))
    scene = tetvol.Scene()
    scene.add(grid_mesh(4, field), tf=scaled_tf())
    scene.add(grid_mesh(4, field), tf=scaled_tf(extinction_scale=1 / s), transform=np.diag([s, s, s, 1.0]))
    with pytest.raises(errors.InvalidArgumentError, match="volume 1: its world size"):
        tetvol.render(scene, CAMERA, 8, 8)


def test08_an_eye_too_far_away_is_refused_by_name():
    with pytest.raises(errors.InvalidArgumentError, match=r"volume 0 is .* world units from the camera's eye"):
        tetvol.render(grid_mesh(4, field), tetvol.Camera.perspective([3e38, 0, 0], [0.5, 0.5, 0.5], [0, 0, 1], 1e-30),
                      8, 8, tf=scaled_tf())


@pytest.mark.parametrize("exponent", [-300, -200, -45, 45, 200, 300])
def test09_meshes_of_any_size_keep_their_tets_and_render_once_placed(exponent):
    """Points at 1e-300 (or 1e300) keep every tet (their volumes were 0 in double, so every tet was
    dropped as flat), and the mesh placed at unit size by its transform renders as the unit mesh;
    from_grid likewise, where its index_to_world was called singular."""
    s = 10.0 ** exponent
    unit = grid_mesh(5, field)
    expected = tetvol.render(unit, CAMERA, 20, 16, tf=scaled_tf(), mode="exact", early_termination=None)
    tiny = tetvol.TetMesh(unit.points * s, unit.tets, unit.point_data)
    assert tiny.num_tets == unit.num_tets and tiny.report.zero_volume_tets == 0
    x = np.linspace(0.0, 1.0, 5)
    grid = tetvol.from_grid(field(*np.meshgrid(x, x, x, indexing="ij")), np.diag([0.25 * s] * 3 + [1.0]))
    assert grid.num_tets == unit.num_tets
    for mesh in (tiny, grid):
        scene = tetvol.Scene()
        scene.add(mesh, tf=scaled_tf(), transform=np.diag([1 / s, 1 / s, 1 / s, 1.0]))
        result = tetvol.render(scene, CAMERA, 20, 16, mode="exact", early_termination=None)
        assert np.abs(result.rgba - expected.rgba).max() < 2e-5


def test10_a_mesh_with_no_volume_is_refused_with_the_reason():
    flat = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [0.5, 0.5, 0.0]], dtype=float)
    with pytest.raises(errors.InvalidArgumentError, match=r"every one of the 2 tets has zero volume \(2 flat"):
        tetvol.TetMesh(flat, [[0, 1, 2, 4], [1, 2, 3, 4]], {"v": np.zeros(5)})
    with pytest.raises(errors.InvalidArgumentError, match=r"zero volume \(0 flat, 1 collapsed"):
        tetvol.TetMesh(np.zeros((4, 3)), [[0, 1, 2, 3]], {"v": np.zeros(4)})
