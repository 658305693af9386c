# SPDX-License-Identifier: GPL-3.0-or-later
"""Shadow maps (tetvol.lighting.shadow_map, the core's depth profiles): the optical depth recorded
along rays against the chord through random boxes under random affine maps, its sum over volumes and
its end at an opaque isosurface; maps for suns and point lights against one ray per point on random
smooth media; where a map does not apply; and cancellation."""

import numpy as np
import pytest

import tetvol
from tetvol import _core, lighting
from tetvol.errors import CancelledError, InvalidArgumentError

from test_lighting import box_mesh, constant_tf, random_affine


def profiles(scene, starts, ends, samples, **settings):
    s = _core.FrameSettings()
    s.early_termination = None
    for key, value in settings.items():
        setattr(s, key, value)
    rays = np.ascontiguousarray(np.hstack([starts, ends - starts]))
    depth, stats = _core.depth_profiles(scene._native, rays, samples, s)
    return np.asarray(depth, dtype=np.float64), stats


def chord_so_far(o, d, length, samples):
    """Per ray, the length of [0, t_k] inside the unit cube for the object-space line o + t d (d: the
    image of a unit world direction), t_k = k length / (samples - 1)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t0, t1 = np.where(d != 0, -o / d, -np.inf), np.where(d != 0, (1.0 - o) / d, np.inf)
        inside_o = (o >= 0) & (o <= 1)
        t0 = np.where(d == 0, np.where(inside_o, -np.inf, np.inf), t0)
        t1 = np.where(d == 0, np.where(inside_o, np.inf, -np.inf), t1)
    lo = np.minimum(t0, t1).max(axis=1)
    hi = np.maximum(t0, t1).min(axis=1)
    t = length[:, None] * np.linspace(0.0, 1.0, samples)[None, :]
    return np.clip(np.minimum(t, hi[:, None]) - np.maximum(lo, 0.0)[:, None], 0.0, None) * (hi > lo)[:, None]


@pytest.mark.parametrize("mode", ["preint", "exact"])
def test_depth_profiles_are_the_chord_through_random_boxes(mode):
    rng = np.random.default_rng(41)
    mesh = box_mesh(6)
    for trial in range(10):
        sigma = rng.uniform(0.2, 4.0)
        m = random_affine(rng)
        scene = tetvol.Scene()
        scene.add(mesh, tf=constant_tf(sigma), transform=m)
        n = 300
        # Rays from outside and from inside the box, to points inside, beyond it or beside it.
        starts = np.where(rng.random((n, 1)) < 0.3, rng.uniform(0, 1, (n, 3)), rng.normal(0.5, 2.0, (n, 3)))
        ends = rng.normal(0.5, 1.5, (n, 3))
        starts, ends = (p @ m[:3, :3].T + m[:3, 3] for p in (starts, ends))
        samples = int(rng.integers(2, 40))
        depth, stats = profiles(scene, starts, ends, samples, mode=mode)
        inverse = np.linalg.inv(m)
        length = np.linalg.norm(ends - starts, axis=1)
        o = starts @ inverse[:3, :3].T + inverse[:3, 3]
        d = ((ends - starts) / length[:, None]) @ inverse[:3, :3].T
        expected = sigma * chord_so_far(o, d, length, samples)
        assert np.abs(depth - expected).max() < 2e-6 * max(1.0, expected.max()), trial
        assert stats["rays"] == n and stats["tet_steps"] > 0
        assert (np.diff(depth, axis=1) >= 0).all()          # never falls along a ray


def test_depth_profiles_add_over_volumes_and_end_at_an_opaque_surface():
    rng = np.random.default_rng(3)
    mesh = box_mesh(5)
    shifted = np.eye(4)
    shifted[:3, 3] = (0.5, 0.0, 0.0)                     # overlapping the first over half its width
    scene = tetvol.Scene()
    scene.add(mesh, tf=constant_tf(1.0))
    scene.add(mesh, tf=constant_tf(0.25), transform=shifted)
    starts = np.column_stack([rng.uniform(0.0, 1.5, 200), rng.uniform(0.05, 0.95, 200), np.full(200, -1.0)])
    ends = starts + (0.0, 0.0, 3.0)                       # straight up through both
    depth, _ = profiles(scene, starts, ends, 31)
    z = np.linspace(-1.0, 2.0, 31)[None, :]
    inside = np.clip(np.minimum(z, 1.0), 0.0, None)       # length so far inside z in [0, 1]
    x = starts[:, :1]
    expected = inside * (1.0 * ((x >= 0) & (x <= 1)) + 0.25 * ((x >= 0.5) & (x <= 1.5)))
    assert np.abs(depth - expected).max() < 2e-6
    # A field rising with z and an opaque isosurface at 0.5: infinite optical depth past it.
    n = 6
    values = np.broadcast_to(np.linspace(0.0, 1.0, n)[None, None, :], (n, n, n)).copy()
    ramp = tetvol.from_grid(values, np.diag([1.0 / (n - 1)] * 3 + [1.0]))
    scene = tetvol.Scene()
    scene.add(ramp, tf=constant_tf(0.5), isosurfaces=[tetvol.Isosurface(0.5, opacity=1.0)])
    depth, _ = profiles(scene, starts[:20] * (0.5, 1, 1), ends[:20] * (0.5, 1, 1), 31)
    assert np.isinf(depth[:, z[0] > 0.55]).all()
    assert np.abs(depth[:, z[0] < 0.45] - 0.5 * inside[:20, z[0] < 0.45]).max() < 2e-6


def blobs(rng, n=20):
    """A smooth random medium: a few Gaussian puffs on an n^3 grid of the unit cube, 0 at its sides."""
    x = np.linspace(0.0, 1.0, n)
    X, Y, Z = np.meshgrid(x, x, x, indexing="ij")
    values = np.zeros((n, n, n))
    for _ in range(int(rng.integers(3, 7))):
        c = rng.uniform(0.25, 0.75, 3)
        r = rng.uniform(0.08, 0.2)
        values += rng.uniform(0.5, 1.0) * np.exp(-((X - c[0]) ** 2 + (Y - c[1]) ** 2 + (Z - c[2]) ** 2) / r ** 2)
    return values, np.diag([1.0 / (n - 1)] * 3 + [1.0])


def random_direction(rng):
    d = rng.normal(size=3)
    return d / np.linalg.norm(d)


@pytest.mark.parametrize("tolerance, rms_bound, worst_bound", [(0.3, 8e-3, 0.15), (0.05, 1.5e-3, 5e-2)])
def test_shadow_maps_agree_with_one_ray_per_point_on_random_media(tolerance, rms_bound, worst_bound):
    """Suns from random directions and point lights from random places outside, over random smooth
    media (as the grid meshes of smoke are, with detail at a few cells), trilinear or linear: the
    scattered light from a shadow map within a few thousandths (RMS) of the brightest point's from one
    ray per point, closer with a smaller shadow_tolerance (more points take their own rays)."""
    rng = np.random.default_rng(2612)
    errors = []
    for trial in range(12):
        values, m = blobs(rng)
        mesh = tetvol.from_grid(values, m, tolerance=None if trial % 2 else 0.0)
        tf = tetvol.TransferFunction([(0.0, 1, 1, 1, 0.0), (0.2, 1, 1, 1, 2.0), (1.5, 1, 1, 1, 12.0)])
        if trial % 3 == 2:
            light = tetvol.PointLight(tuple(0.5 + 2.5 * random_direction(rng)), power=300.0)
        else:
            light = tetvol.SunLight(tuple(random_direction(rng)), strength=3.0)
        eye = tuple(0.5 + 4.0 * random_direction(rng))
        mapped = tetvol.single_scattering(mesh, tf, [light], eye, anisotropy=0.3, shadow_tolerance=tolerance)
        traced = tetvol.single_scattering(mesh, tf, [light], eye, anisotropy=0.3, shadow_maps=False)
        assert mapped.rays < traced.rays, trial                 # columns, not points
        top = traced.light.max()
        error = np.abs(mapped.light - traced.light)
        errors.append((np.sqrt(np.mean(error ** 2)) / top, error.max() / top))
    rms, worst = np.array(errors).T
    assert rms.max() < rms_bound and worst.max() < worst_bound, errors


def test_a_shadow_map_is_not_made_where_it_does_not_apply():
    mesh = box_mesh(5)
    scene = tetvol.Scene()
    scene.add(mesh, tf=constant_tf(1.0))
    assert lighting.shadow_map(scene, (0.5, 0.5, 0.5), (0.0, 0.0, -1.0)) is None    # a light inside the box
    assert lighting.shadow_map(scene, (0.5, 0.5, 1.01), (0.0, 0.0, -1.0)) is None   # too close: too wide
    assert lighting.shadow_map(scene, (0.5, 0.5, 4.0), (0.0, 0.0, -1.0)) is not None
    assert lighting.shadow_map(tetvol.Scene(), None, (0.0, 0.0, -1.0)) is None
    inside = tetvol.single_scattering(mesh, constant_tf(1.0), [tetvol.PointLight((0.45, 0.55, 0.6))])
    assert inside.rays == mesh.num_points                    # one ray per point instead


def test_a_shadow_map_can_be_cancelled_and_checks_its_rays():
    mesh = box_mesh(9)
    scene = tetvol.Scene()
    scene.add(mesh, tf=constant_tf(1.0))
    seen = []
    built = lighting.shadow_map(scene, None, (0.3, 0.2, -1.0), progress=seen.append)
    assert seen and seen[-1] == pytest.approx(1.0) and built.steps > 0
    with pytest.raises(CancelledError):
        lighting.shadow_map(scene, None, (0.3, 0.2, -1.0), spacing=0.002, cancel=lambda: True)
    with pytest.raises(InvalidArgumentError, match="samples"):
        _core.depth_profiles(scene._native, np.zeros((2, 6)), 1, _core.FrameSettings())
    with pytest.raises(InvalidArgumentError, match="rays"):
        _core.depth_profiles(scene._native, np.zeros((2, 5)), 8, _core.FrameSettings())
    with pytest.raises(InvalidArgumentError, match="shadow_tolerance"):
        tetvol.single_scattering(mesh, constant_tf(1.0), [], shadow_tolerance=-1.0)
    cells = tetvol.TetMesh(mesh.points, mesh.tets, cell_data={"c": np.ones(mesh.num_tets)})
    with pytest.raises(InvalidArgumentError, match="cell field"):
        tetvol.single_scattering(cells, constant_tf(1.0), [tetvol.SunLight((0, 0, -1))])


@pytest.mark.parametrize("mode", ["preint", "exact"])
def test_depth_profiles_in_packets_are_the_scalar_tracers_bit_for_bit(mode):
    """The packet tracer records the same optical depths as the scalar tracer, on linear and
    trilinear meshes of random media and through an overlapping second volume."""
    rng = np.random.default_rng(77)
    for trial in range(4):
        values, m = blobs(rng, 16)
        mesh = tetvol.from_grid(values, m, tolerance=0.0 if trial % 2 else None)
        tf = tetvol.TransferFunction([(0.0, 1, 1, 1, 0.0), (0.3, 1, 1, 1, 3.0), (1.2, 1, 1, 1, 8.0)])
        scene = tetvol.Scene()
        scene.add(mesh, tf=tf)
        shifted = np.eye(4)
        shifted[:3, 3] = (0.3, 0.1, 0.0)
        scene.add(mesh, tf=tf, transform=random_affine(rng) if trial >= 2 else shifted)
        starts = 0.5 + 2.0 * np.array([random_direction(rng) for _ in range(500)])
        ends = rng.uniform(0.0, 1.0, (500, 3))
        scalar, s_stats = profiles(scene, starts, ends, 17, mode=mode, simd=False)
        packed, p_stats = profiles(scene, starts, ends, 17, mode=mode, simd=True)
        if not p_stats["simd"]:
            pytest.skip("no AVX2: the packet tracer does not run here")
        assert s_stats["tet_steps"] == p_stats["tet_steps"] and p_stats["packet_tet_steps"] > 0
        assert np.array_equal(scalar, packed), (trial, np.abs(scalar - packed).max())


def shadow_map_model(depth, origin, axes, lo, step, point, x):
    """render/shadow_map.h's rule in float64 NumPy, written from its description: (transmittance,
    bend) at the points x."""
    d = np.minimum(depth.astype(np.float64), 80.0)
    t = np.exp(-d)
    bends = np.zeros_like(t)
    for axis in range(3):
        inner = [slice(None)] * 3
        inner[axis] = slice(1, -1)
        second = np.abs(np.diff(t, n=2, axis=axis))
        bends[tuple(inner)] = np.maximum(bends[tuple(inner)], second)
    local = (x - origin) @ axes.T
    if point:
        local[:, :2] /= local[:, 2:3]
    n = np.array(depth.shape)
    c = (local - lo) / step
    inside = np.all((c >= 0) & (c <= n - 1), axis=1)
    transmittance, bend = np.ones(len(x)), np.zeros(len(x))
    for p in np.flatnonzero(inside):
        base = np.minimum(c[p].astype(np.int64), n - 2)
        f = c[p] - base
        i, j, k = base
        total = weight = plain = worst = 0.0
        for di in (0, 1):
            for dj in (0, 1):
                near, far = d[i + di, j + dj, k], d[i + di, j + dj, k + 1]
                w = (f[0] if di else 1 - f[0]) * (f[1] if dj else 1 - f[1])
                value = near + f[2] * (far - near)
                plain += w * value
                if far > near:
                    total, weight = total + w * value, weight + w
                worst = max(worst, bends[i + di, j + dj, k], bends[i + di, j + dj, k + 1])
        transmittance[p] = np.exp(-(total / weight if weight > 1e-6 else plain))
        bend[p] = worst
    return transmittance, bend


def test_shadow_map_sampling_is_its_rule_on_random_maps():
    """Transmittance and bend at random points of random maps (columns without medium, opaque
    surfaces, sun and point-light maps) equal a NumPy model of the rule."""
    rng = np.random.default_rng(31)
    for trial in range(24):
        n = rng.integers(2, 24, 3)
        depth = np.cumsum(rng.exponential(0.4, n) * (rng.random(n) < 0.6), axis=2).astype(np.float32)
        depth[rng.random(n[:2]) < 0.6] = 0.0                  # columns that miss the medium
        if trial % 3 == 0:
            depth[..., -1][rng.random(n[:2]) < 0.2] = np.inf   # an opaque surface at the end
        axes = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        origin = rng.normal(size=3)
        point = bool(trial % 2)
        lo = rng.uniform(-1.0, 1.0, 3)
        step = rng.uniform(0.3, 1.5, 3)
        if point:   # columns fanning from the origin: slopes within +-1, depths in front of it
            lo[:2], step[:2] = -1.0, 2.0 / (n[:2] - 1)
            lo[2] = 0.5
            local = np.column_stack([rng.uniform(-1.1, 1.1, (400, 2)), rng.uniform(0.3, 0.5 + step[2] * n[2], 400)])
            local[:, :2] *= local[:, 2:3]
        else:
            local = lo + rng.uniform(-0.1, 1.1, (400, 3)) * step * (n - 1)
        x = local @ axes + origin
        t, bend = _core.sample_shadow_map(depth, origin, axes, lo, step, point, x, 2)
        t_model, bend_model = shadow_map_model(depth, origin, axes, lo, step, point, x)
        assert np.allclose(t, t_model, rtol=2e-5, atol=1e-6), (trial, np.abs(t - t_model).max())
        assert np.allclose(bend, bend_model, rtol=0.0, atol=2e-6), (trial, np.abs(bend - bend_model).max())
        assert (bend > 0).any() and (t < 1).any()


def test_first_tets_of_finds_the_lowest_tet_holding_each_point():
    """first_tets_of (where a light ray of a point on the medium's boundary ends) on random meshes:
    the lowest index of a tet with the point as a vertex, -1 for a point no tet uses, repeated
    indices answered each time; an index outside the mesh is refused."""
    rng = np.random.default_rng(8)
    for trial in range(6):
        values, m = blobs(rng, 10)
        mesh = tetvol.from_grid(values, m, tolerance=None if trial % 2 else 0.0)
        points, tets = mesh.points, mesh.tets
        extra = rng.normal(size=(5, 3))           # points no tet uses
        free = tetvol.TetMesh(np.vstack([points, extra]), tets)
        which = rng.integers(0, free.num_points, 300)
        which[:5] = np.arange(len(points), free.num_points)
        which[5:10] = which[10:15]
        found = free._native.first_tets_of(which)
        first = np.full(free.num_points, -1)
        flat = free.tets.reshape(-1)
        order = np.arange(len(flat))[::-1]        # written last to first: the lowest index stays
        first[flat[order]] = order // 4
        assert np.array_equal(found, first[which])
        assert (found[:5] == -1).all() and (found >= 0).sum() > 200
    with pytest.raises(InvalidArgumentError, match="outside"):
        mesh._native.first_tets_of(np.array([0, mesh.num_points]))
