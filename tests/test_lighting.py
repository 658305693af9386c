# SPDX-License-Identifier: GPL-3.0-or-later
"""Lit smoke (tetvol.lighting): the transmittance the light cache walks, against the chord through
random boxes placed by random affine maps; the scattered light of a slab lit by a sun and a world,
against its closed form; inverse-square falloff, spot cones and area lights; the phase function's
normalisation; and the errors of bad lights."""
import math

import numpy as np
import pytest

import tetvol
from tetvol import lighting
from tetvol.errors import InvalidArgumentError


def box_mesh(n=9):
    """The unit cube as a grid mesh of a constant field 1."""
    return tetvol.from_grid(np.ones((n, n, n)), np.diag([1.0 / (n - 1)] * 3 + [1.0]))


def constant_tf(sigma, colour=(1.0, 1.0, 1.0)):
    return tetvol.TransferFunction([(0.0, *colour, sigma), (2.0, *colour, sigma)])


def random_affine(rng):
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    m = np.eye(4)
    m[:3, :3] = q @ np.diag(rng.uniform(0.5, 2.0, 3))
    m[:3, 3] = rng.normal(size=3)
    return m


def chord_in_unit_cube(p, d):
    """Distance from p (inside the unit cube) back along -d to the cube's boundary, per row (d: the
    object-space image of a unit world direction, so the distance is in world units)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(d > 0, p / d, np.where(d < 0, (p - 1.0) / d, np.inf))
    return t.min(axis=1)


def test_transmittance_is_the_chord_through_random_boxes():
    rng = np.random.default_rng(26)
    mesh = box_mesh(7)
    for trial in range(8):
        sigma = rng.uniform(0.3, 3.0)
        m = random_affine(rng)
        scene = tetvol.Scene()
        scene.add(mesh, tf=constant_tf(sigma), transform=m)
        inside = rng.uniform(0.02, 0.98, (400, 3))
        ends = inside @ m[:3, :3].T + m[:3, 3]
        travel = rng.normal(size=(400, 3))
        travel /= np.linalg.norm(travel, axis=1)[:, None]
        starts = ends - 20.0 * travel          # from well outside the box
        t = lighting.transmittance(scene, starts, ends, early_termination=None, mode="exact")
        chord = chord_in_unit_cube(inside, travel @ np.linalg.inv(m[:3, :3]).T)
        expected = np.exp(-sigma * chord)
        assert np.abs(t - expected).max() < 2e-6, (trial, np.abs(t - expected).max())


def test_transmittance_multiplies_through_every_volume_of_the_scene():
    rng = np.random.default_rng(7)
    mesh = box_mesh(5)
    scene = tetvol.Scene()
    shift = np.eye(4)
    shift[2, 3] = 2.0                          # a second cube above the first
    scene.add(mesh, tf=constant_tf(1.0))
    scene.add(mesh, tf=constant_tf(0.5), transform=shift)
    ends = np.column_stack([rng.uniform(0.05, 0.95, (300, 2)), rng.uniform(0.05, 0.95, 300)])
    starts = ends + np.array([0.0, 0.0, 10.0])  # straight down through both
    t = lighting.transmittance(scene, starts, ends, early_termination=None)
    expected = np.exp(-0.5 * 1.0 - 1.0 * (1.0 - ends[:, 2]))
    assert np.abs(t - expected).max() < 2e-6
    # A segment that ends before the volumes sees nothing; one that starts inside counts from there.
    t = lighting.transmittance(scene, np.array([[0.5, 0.5, -3.0], [0.5, 0.5, 0.25]]),
                               np.array([[0.5, 0.5, -1.0], [0.5, 0.5, 0.75]]), early_termination=None)
    assert np.allclose(t, [1.0, math.exp(-0.5)], atol=2e-6)


def test_henyey_greenstein_integrates_to_one_with_mean_cosine_g():
    mu, w = np.polynomial.legendre.leggauss(400)
    for g in (-0.7, -0.2, 0.0, 0.3, 0.8):
        p = lighting.henyey_greenstein(mu, g)
        assert abs(2 * math.pi * np.sum(w * p) - 1.0) < 1e-6, g
        assert abs(2 * math.pi * np.sum(w * p * mu) - g) < 1e-6, g


@pytest.mark.parametrize("g", [0.0, 0.6])
@pytest.mark.parametrize("shadow_maps", [False, True])
def test_slab_lit_by_a_sun_and_the_world_is_its_closed_form(g, shadow_maps):
    """A cube of extinction sigma, lit from above by a sun of irradiance E and by a world of radiance
    A, seen from the side (orthographic, along +y): at height z the eye receives
    (a E T(z) p + a A)(1 - exp(-sigma)), T(z) = exp(-sigma (1 - z)), p the phase function at 90 degrees.
    The cache is linear between points, so with one ray per point the error falls as the mesh's
    spacing squared; a shadow map's depth cell at the face the light enters through holds the kink of
    T (1 above the face), which its linear interpolation rounds off: there the error falls as the
    spacing."""
    sigma, strength, albedo, world = 1.5, 3.0, np.array([0.9, 0.6, 0.3]), np.array([0.05, 0.1, 0.2])
    sun = tetvol.SunLight((0.0, 0.0, -1.0), strength=strength, color=(1.0, 1.0, 1.0))
    camera = tetvol.Camera("orthographic", (0.5, -2.0, 0.5), (0.5, 0.5, 0.5), (0, 0, 1), height=1.2)
    phase = lighting.henyey_greenstein(0.0, g)
    errors = []
    for n in (9, 17):
        mesh = box_mesh(n)
        tf = constant_tf(sigma)
        lit = tetvol.single_scattering(mesh, tf, [sun], eye=(0.5, -1e6, 0.5), albedo=albedo, anisotropy=g,
                                       ambient=world, shadow_maps=shadow_maps)
        image = tetvol.render(mesh, camera, 48, 48, tf=lit.tf, emission=lit.emission, mode="exact",
                              early_termination=None).rgba
        rows = np.arange(48)
        z = 0.5 + 0.6 - (rows + 0.5) * 1.2 / 48     # pixel centres' heights (row 0 at the top)
        x = 0.5 - 0.6 + (np.arange(48) + 0.5) * 1.2 / 48
        keep_z, keep_x = (z > 0.03) & (z < 0.97), (x > 0.03) & (x < 0.97)
        zz = z[keep_z][:, None]
        expected = (albedo * strength * np.exp(-sigma * (1.0 - zz))[..., None] * phase + albedo * world) * (
            1.0 - math.exp(-sigma))
        got = image[np.ix_(keep_z, keep_x)][..., :3]
        errors.append(float(np.abs(got - expected).max() / expected.max()))
    assert errors[1] < 4e-3 and errors[1] < (0.5 if shadow_maps else 0.4) * errors[0], errors


def test_point_spot_and_area_lights_fall_off_as_they_should():
    rng = np.random.default_rng(3)
    mesh = box_mesh(5)
    tf = constant_tf(1e-6)                    # nearly clear: transmittance 1
    points = mesh.points
    for light, expected in (
            (tetvol.PointLight((3.0, 0.5, 0.5), power=100.0),
             lambda d, c: 100.0 / (4 * math.pi * d ** 2)),
            (tetvol.AreaLight((0.5, 0.5, 40.0), size_x=0.5, size_y=0.5, power=100.0, samples=2),
             lambda d, c: 100.0 * c / (math.pi * d ** 2))):
        lit = tetvol.single_scattering(mesh, tf, [light], eye=(0.5, 0.5, 0.5), albedo=(1.0, 1.0, 1.0))
        position = np.array(light.position)
        d = np.linalg.norm(points - position, axis=1)
        cos_emit = np.abs(points[:, 2] - position[2]) / d
        irradiance = expected(d, cos_emit)
        travel = (points - position) / d[:, None]
        toward_eye = np.array([0.5, 0.5, 0.5]) - points
        norm = np.linalg.norm(toward_eye, axis=1)
        toward_eye = np.where(norm[:, None] > 0, toward_eye / np.maximum(norm, 1e-30)[:, None], 0.0)
        want = 1e-6 * irradiance * lighting.henyey_greenstein(np.einsum("ij,ij->i", travel, toward_eye), 0.0)
        assert np.allclose(lit.light, want, rtol=2e-3 if isinstance(light, tetvol.AreaLight) else 1e-5), light
    # A spot light lights its cone only, fading over `blend` of it.
    spot = tetvol.SpotLight((0.5, 0.5, 3.0), (0.0, 0.0, -1.0), power=100.0, spot_size=math.radians(8.0), blend=0.0)
    lit = tetvol.single_scattering(mesh, tf, [spot], eye=(0.5, 0.5, 0.5))
    off_axis = np.degrees(np.arctan2(np.hypot(points[:, 0] - 0.5, points[:, 1] - 0.5), 3.0 - points[:, 2]))
    assert (lit.light[off_axis > 4.01] == 0).all() and (lit.light[off_axis < 3.99] > 0).all()


def test_lit_medium_hue_is_the_lights_colour_times_the_albedo():
    mesh = box_mesh(5)
    sun = tetvol.SunLight((0.0, 0.0, -1.0), strength=2.0, color=(1.0, 0.5, 0.25))
    lit = tetvol.single_scattering(mesh, constant_tf(1.0), [sun], albedo=(0.5, 1.0, 1.0))
    rgb = np.array([0.5, 0.5, 0.25])
    assert np.allclose(lit.color, rgb / (rgb @ lighting.LUMINANCE))
    # One ray per point and light without a shadow map.
    assert tetvol.single_scattering(mesh, constant_tf(1.0), [sun], shadow_maps=False).rays == mesh.num_points
    dark = tetvol.single_scattering(mesh, constant_tf(1.0), [], ambient=(0.1, 0.1, 0.1))
    assert dark.emission is None and np.allclose(dark.tf.points[:, 1:4], 0.08)


@pytest.mark.parametrize("make, message", [
    (lambda: tetvol.SunLight((0, 0, 0)), "direction"),
    (lambda: tetvol.SunLight((0, 0, -1), strength=-1), "strength"),
    (lambda: tetvol.PointLight((0, 0, float("nan"))), "position"),
    (lambda: tetvol.SpotLight((0, 0, 0), (0, 0, -1), spot_size=4.0), "spot size"),
    (lambda: tetvol.AreaLight((0, 0, 0), axis_x=(1, 0, 0), axis_y=(1, 1, 0)), "perpendicular"),
    (lambda: tetvol.single_scattering(box_mesh(3), constant_tf(1.0), ["sun"]), "light 0"),
    (lambda: tetvol.single_scattering(box_mesh(3), constant_tf(1.0), [], anisotropy=1.0), "anisotropy"),
    (lambda: tetvol.single_scattering(box_mesh(3), constant_tf(1.0), [], albedo=(2, 0, 0)), "albedo"),
    (lambda: lighting.transmittance(tetvol.Scene(), np.zeros((2, 3)), np.zeros((3, 3))), "one shape"),
])
def test_bad_lights_are_named(make, message):
    with pytest.raises(InvalidArgumentError, match=message):
        make()


def test_emission_values_follow_their_mesh():
    mesh, other = box_mesh(3), box_mesh(5)
    values = np.linspace(0.0, 1.0, mesh.num_points)
    emission = tetvol.Emission("light", [(0.0, 0, 0, 0), (1.0, 1, 1, 1)], values=values)
    tetvol.render(mesh, tetvol.Camera("perspective", (3, 2, 1), (0.5, 0.5, 0.5), (0, 0, 1), fov_y=30), 8, 8,
                  tf=constant_tf(0.0), emission=emission)
    with pytest.raises(InvalidArgumentError, match="points"):
        tetvol.render(other, tetvol.Camera("perspective", (3, 2, 1), (0.5, 0.5, 0.5), (0, 0, 1), fov_y=30), 8, 8,
                      tf=constant_tf(0.0), emission=emission)
    with pytest.raises(InvalidArgumentError, match="not finite"):
        tetvol.Emission("light", [(0.0, 0, 0, 0)], values=[0.0, float("inf")])


def test_forward_scattering_is_brightest_looking_into_the_light():
    """With g > 0 an eye the light travels towards sees p(1) / p(-1) = ((1 + g) / (1 - g))^3 times what
    an eye behind the light sees (smoke glows in backlight)."""
    mesh = box_mesh(5)
    sun = tetvol.SunLight((0.0, 1.0, 0.0), strength=1.0)
    g = 0.5
    ahead = tetvol.single_scattering(mesh, constant_tf(0.5), [sun], eye=(0.5, 1e7, 0.5), anisotropy=g)
    behind = tetvol.single_scattering(mesh, constant_tf(0.5), [sun], eye=(0.5, -1e7, 0.5), anisotropy=g)
    ratio = ahead.light / behind.light
    assert np.allclose(ratio, ((1 + g) / (1 - g)) ** 3, rtol=1e-5)


def test_a_cache_serves_a_new_eye_without_rays():
    mesh = box_mesh(5)
    lights = [tetvol.SunLight((0.2, 0.1, -1.0), strength=2.0), tetvol.AreaLight((0.5, 0.5, 3.0), samples=2)]
    first = tetvol.single_scattering(mesh, constant_tf(1.0), lights, eye=(4.0, 0.0, 0.0), anisotropy=0.4)
    again = tetvol.single_scattering(mesh, constant_tf(1.0), lights, eye=(0.0, 4.0, 1.0), anisotropy=0.4, cache=first)
    fresh = tetvol.single_scattering(mesh, constant_tf(1.0), lights, eye=(0.0, 4.0, 1.0), anisotropy=0.4)
    assert first.rays > 0 and again.rays == 0 and np.allclose(again.light, fresh.light, rtol=1e-12)
    # Other lights are not the cache's: they cast their rays.
    moved = tetvol.single_scattering(mesh, constant_tf(1.0), lights[:1], eye=(0.0, 4.0, 1.0), cache=first)
    assert moved.rays > 0


def test_the_light_cache_reports_progress_and_can_be_cancelled():
    mesh = box_mesh(9)
    lights = [tetvol.SunLight((0.0, 0.0, -1.0)), tetvol.PointLight((0.5, 0.5, 3.0))]
    seen = []
    tetvol.single_scattering(mesh, constant_tf(1.0), lights, progress=seen.append)
    assert seen and seen[-1] == pytest.approx(1.0) and all(a <= b + 1e-12 for a, b in zip(seen, seen[1:]))
    with pytest.raises(tetvol.errors.CancelledError):
        tetvol.single_scattering(mesh, constant_tf(1.0), lights, cancel=lambda: True)


def test_a_light_on_a_mesh_point_gives_it_the_light_a_hundredth_of_the_spacing_away():
    """Point and spot lights exactly on random vertices of random meshes under random affine maps:
    that vertex gets the irradiance a hundredth of the mesh's spacing away (not an infinite one, which
    no float holds); every other point gets what it gets from a light a hair away."""
    rng = np.random.default_rng(1207)
    for trial in range(12):
        mesh = box_mesh(int(rng.integers(3, 7)))
        m = random_affine(rng)
        world = mesh.points @ m[:3, :3].T + m[:3, 3]
        hit = int(rng.integers(mesh.num_points))
        at, near = tuple(world[hit]), tuple(world[hit] + 1e-12)
        make = ((lambda p: tetvol.PointLight(p, power=100.0)) if trial % 2 else
                (lambda p: tetvol.SpotLight(p, tuple(rng.normal(size=3)), power=100.0, spot_size=math.pi)))
        on_vertex, beside = make(at), make(near)
        if isinstance(on_vertex, tetvol.SpotLight):
            beside = tetvol.SpotLight(near, on_vertex.direction, power=100.0, spot_size=math.pi)
        a = tetvol.single_scattering(mesh, constant_tf(0.5), [on_vertex], transform=m, shadow_maps=False)
        b = tetvol.single_scattering(mesh, constant_tf(0.5), [beside], transform=m, shadow_maps=False)
        assert np.isfinite(a.light).all(), trial
        others = np.arange(mesh.num_points) != hit
        assert np.allclose(a.light[others], b.light[others], rtol=1e-6), trial
        if isinstance(on_vertex, tetvol.SpotLight):
            continue   # (its cone has no direction at its own place: the vertex's light there is the cone's edge)
        scene = tetvol.Scene()
        scene.add(mesh, tf=constant_tf(0.5), transform=m)
        nearest = 0.01 * lighting._scene_spacing(scene)
        # albedo 0.8 x sigma 0.5 x intensity / nearest^2 x isotropic phase; T = 1 but for the ray's end,
        # 1 % inside a tet.
        expected = 0.8 * 0.5 * 100.0 / (4 * math.pi) / nearest ** 2 / (4 * math.pi)
        assert a.light[hit] == pytest.approx(expected, rel=2e-2), trial
