# SPDX-License-Identifier: GPL-3.0-or-later
"""A grid rendered by its own trilinear interpolant (``from_grid(..., tolerance=0)``): the tets of
the full split carry their cells' interpolant, a cubic along each step. Checked against the float64
reference of the trilinear interpolant (``tetvol.reference.render_trilinear``, which has no tets), on
many random grids, maps (mirrored and sheared), splits, transfer functions and cameras; against an
independent root search for isosurface depths; against the linear split where the grid is linear
(the interpolants agree); clip planes by composition; constant fields by the box's chords; and the
mesh itself (the full split's tets, vertices numbered by their grid parity)."""
import numpy as np
import pytest

import tetvol
from tetvol import reference
from test_grid_adaptive import check_watertight_chords, node_coordinates, random_case, random_field, random_map


def rmse(a, b):
    return float(np.sqrt(np.mean((np.asarray(a, float) - np.asarray(b, float)) ** 2)))


def random_tf(rng, lo, hi, jump=False):
    """3 to 6 control points over [lo, hi] with random colours and extinctions, one jump on request."""
    n = int(rng.integers(3, 7))
    values = np.sort(rng.uniform(lo, hi, n))
    values[0], values[-1] = lo, hi
    if jump:
        values[n // 2] = values[n // 2 - 1]
    scale = rng.uniform(0.3, 3.0)
    points = [(v, *rng.uniform(0.05, 1.0, 3), scale * rng.uniform(0.0, 1.0)) for v in values]
    return tetvol.TransferFunction(points)


def camera_towards(rng, points, distance=2.4, fov=35.0):
    """A perspective camera on a random side of the points' box, looking at its centre."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre = 0.5 * (lo + hi)
    direction = rng.normal(size=3)
    direction /= np.linalg.norm(direction)
    up = np.cross(direction, rng.normal(size=3))
    return {"projection": "perspective", "eye": (centre + distance * np.linalg.norm(hi - lo) * direction).tolist(),
            "target": centre.tolist(), "up": (up / np.linalg.norm(up)).tolist(), "fov_y": fov}


def reference_image(values, m, camera, size, tf):
    return reference.render_trilinear(values, m, camera, size, size, tf.points, order=12)


@pytest.mark.parametrize("seed", range(8))
def test01_random_grids_against_the_trilinear_reference(seed):
    """Random fields, maps (half of them mirrored), both splits, random transfer functions (some
    with a jump), culling to what the transfer function sees: tetvol within float of the float64
    truth, where the linear split is visibly off."""
    rng = np.random.default_rng(9100 + seed)
    shape, values, m = random_case(rng, 4, 11, seed % 2 == 1)
    tf = random_tf(rng, float(values.min()), float(values.max()), jump=seed % 3 == 0)
    split = 6 if seed % 4 < 2 else 5
    active = (tf, []) if seed % 2 == 0 else None
    mesh = tetvol.from_grid(values, m, split=split, active=active, tolerance=0)
    linear = tetvol.from_grid(values, m, split=split, active=active)
    size = 40
    camera = camera_towards(rng, linear.points)
    truth = reference_image(values, m, camera, size, tf)
    for mode in ("exact", "preint"):
        image = tetvol.render(mesh, tetvol.Camera.from_json(camera), size, size, tf=tf, mode=mode,
                              early_termination=None).rgba
        assert rmse(image, truth) < 5e-7, (mode, rmse(image, truth))
        assert np.abs(image - truth).max() < 2e-5
    split_error = rmse(tetvol.render(linear, tetvol.Camera.from_json(camera), size, size, tf=tf,
                                     early_termination=None).rgba, truth)
    assert split_error > 20 * rmse(image, truth)


def test02_linear_grids_render_as_the_linear_split():
    """Where the grid's values are linear in i, j, k every cell's bubble vanishes: the trilinear mesh
    gives the linear split's image (to the integration rules' rounding), on random maps and fields."""
    rng = np.random.default_rng(9200)
    for case in range(6):
        shape = tuple(int(n) for n in rng.integers(3, 8, 3))
        i, j, k = np.meshgrid(*[np.arange(n, dtype=float) for n in shape], indexing="ij")
        a = rng.normal(size=4)
        values = a[0] * i + a[1] * j + a[2] * k + a[3]
        m = random_map(rng, mirror=case % 2 == 1)
        tf = random_tf(rng, float(values.min()), float(values.max()))
        tri = tetvol.from_grid(values, m, tolerance=0, split=5 + case % 2)
        lin = tetvol.from_grid(values, m, split=5 + case % 2)
        camera = tetvol.Camera.from_json(camera_towards(rng, lin.points))
        a_img = tetvol.render(tri, camera, 32, 32, tf=tf, mode="exact").rgba
        b_img = tetvol.render(lin, camera, 32, 32, tf=tf, mode="exact").rgba
        assert np.abs(a_img - b_img).max() < 2e-6


def test03_the_mesh_is_the_full_split_numbered_by_parity():
    """Same tets as the full split (as sets of grid nodes), every vertex index & 7 its node's parity,
    unused indices only as fill, and the coefficients' bytes counted."""
    rng = np.random.default_rng(9300)
    for case in range(4):
        shape, values, m = random_case(rng, 3, 9)
        tf = random_tf(rng, float(values.min()), float(values.max()))
        for split in (5, 6):
            active = (tf, [0.5 * (values.min() + values.max())]) if case % 2 else None
            tri = tetvol.from_grid(values, m, split=split, active=active, tolerance=0)
            lin = tetvol.from_grid(values, m, split=split, active=active)
            used = np.unique(tri.tets)
            ijk = node_coordinates(tri, m)
            parity = (ijk[:, 0] & 1) << 2 | (ijk[:, 1] & 1) << 1 | (ijk[:, 2] & 1)
            assert np.array_equal(parity[used], used & 7)
            assert tri.report.used_points == len(used) == lin.num_points
            assert tri.num_points == 8 * np.bincount(used & 7, minlength=8).max()

            def node_sets(mesh):
                idx = node_coordinates(mesh, m)
                keys = np.ravel_multi_index(idx[mesh.tets].reshape(-1, 3).T, shape).reshape(-1, 4)
                return sorted(map(tuple, np.sort(keys, axis=1)))

            assert node_sets(tri) == node_sets(lin)
            assert tri.bytes_per_tet > lin.bytes_per_tet


def test04_isosurface_depths_are_the_trilinear_roots():
    """The first crossing of each isovalue along a ray, against an independent float64 root search of
    the trilinear interpolant (dense samples, then bisection), on random fields, maps and isovalues;
    a ray whose samples miss a crossing (a near-tangent one) may disagree, a handful at most."""
    rng = np.random.default_rng(9400)
    for case in range(5):
        shape, values, m = random_case(rng, 5, 10, case % 2 == 1)
        c = float(np.quantile(values, rng.uniform(0.3, 0.7)))
        mesh = tetvol.from_grid(values, m, split=6 if case % 2 else 5, active=(None, [c]), tolerance=0)
        size = 24
        camera = camera_towards(rng, mesh.points[np.unique(mesh.tets)], distance=1.4)
        result = tetvol.render(mesh, tetvol.Camera.from_json(camera), size, size,
                               isosurfaces=[tetvol.Isosurface(c, color=(1, 1, 1), opacity=1.0)])
        depth = trilinear_first_crossing(values, m, camera, size, c, samples_per_cell=200)
        hit, expected = np.isfinite(result.depth), np.isfinite(depth)
        assert np.count_nonzero(hit != expected) <= 1
        both = hit & expected
        assert both.sum() > 20
        scale = np.linalg.norm(np.ptp(mesh.points, axis=0))
        assert np.abs(result.depth[both] - depth[both]).max() < 5e-6 * scale


def trilinear_first_crossing(values, m, camera_json, size, c, samples_per_cell=16):
    """Per pixel, the ray distance where the trilinear interpolant first meets c (inf if never): the
    field sampled densely in float64 along each ray, the first sign change refined by bisection."""
    o, d, cam = reference.camera_rays(camera_json, size, size)
    inv = np.linalg.inv(m)
    oi, di = o @ inv[:3, :3].T + inv[:3, 3], d @ inv[:3, :3].T
    upper = np.array(values.shape, float) - 1
    with np.errstate(divide="ignore", invalid="ignore"):
        a, b = (0 - oi) / di, (upper - oi) / di
    t0 = np.maximum(np.nanmax(np.minimum(a, b), axis=1), 0.0)
    t1 = np.nanmin(np.maximum(a, b), axis=1)
    out = np.full(len(o), np.inf)

    def field(points):
        p = np.clip(points, 0, upper)
        cell = np.minimum(np.floor(p).astype(int), (upper - 1).astype(int))
        u = p - cell
        f = 0.0
        for corner in range(8):
            dx, dy, dz = corner >> 2, (corner >> 1) & 1, corner & 1
            w = (u[:, 0] if dx else 1 - u[:, 0]) * (u[:, 1] if dy else 1 - u[:, 1]) * (u[:, 2] if dz else 1 - u[:, 2])
            f = f + w * values[cell[:, 0] + dx, cell[:, 1] + dy, cell[:, 2] + dz]
        return f

    speed = np.linalg.norm(di, axis=1)
    for r in np.nonzero(t1 > t0)[0]:
        n = int(np.ceil((t1[r] - t0[r]) * speed[r] * samples_per_cell)) + 2
        t = np.linspace(t0[r], t1[r], n)
        g = field(oi[r] + t[:, None] * di[r]) - c
        sign = g >= 0
        change = np.nonzero(sign[1:] != sign[:-1])[0]
        if len(change) == 0:
            continue
        lo, hi = t[change[0]], t[change[0] + 1]
        glo = g[change[0]]
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            gm = field((oi[r] + mid * di[r])[None])[0] - c
            if (gm >= 0) == (glo >= 0):
                lo, glo = mid, gm
            else:
                hi = mid
        out[r] = 0.5 * (lo + hi)
    return out.reshape(size, size)


def test05_clip_planes_compose():
    """A near and a far clip plane through the volume at the same distance split every ray's
    integral in two, which composite to the unclipped image; the unclipped one is the truth's."""
    rng = np.random.default_rng(9500)
    for case in range(3):
        shape, values, m = random_case(rng, 5, 9)
        tf = random_tf(rng, float(values.min()), float(values.max()))
        mesh = tetvol.from_grid(values, m, tolerance=0)
        camera_json = camera_towards(rng, mesh.points, distance=1.5)
        cut = float(np.linalg.norm(np.asarray(camera_json["eye"]) - np.asarray(camera_json["target"])))
        whole = tetvol.render(mesh, tetvol.Camera.from_json(camera_json), 24, 24, tf=tf, early_termination=None).rgba
        front = tetvol.render(mesh, tetvol.Camera.from_json({**camera_json, "far": cut}), 24, 24, tf=tf,
                              early_termination=None).rgba
        back = tetvol.render(mesh, tetvol.Camera.from_json({**camera_json, "near": cut}), 24, 24, tf=tf,
                             early_termination=None).rgba
        composed = front + (1 - front[..., 3:]) * back
        assert np.abs(composed - whole).max() < 3e-6
        assert front[..., 3].max() > 0.05 and back[..., 3].max() > 0.05
        assert rmse(whole, reference_image(values, m, camera_json, 24, tf)) < 5e-7


def test06_eye_inside_the_volume():
    """A perspective eye inside the grid: rays start in the eye's tet; against the truth."""
    rng = np.random.default_rng(9600)
    for case in range(3):
        shape, values, m = random_case(rng, 6, 10)
        tf = random_tf(rng, float(values.min()), float(values.max()))
        mesh = tetvol.from_grid(values, m, tolerance=0, split=5 + case % 2)
        lo, hi = mesh.points.min(axis=0), mesh.points.max(axis=0)
        inv = np.linalg.inv(m)
        eye = m[:3, :3] @ (0.5 * (np.array(shape) - 1) + rng.uniform(-0.3, 0.3, 3)) + m[:3, 3]
        camera_json = {"projection": "perspective", "eye": eye.tolist(), "target": (eye + rng.normal(size=3)).tolist(),
                       "up": rng.normal(size=3).tolist(), "fov_y": 70.0}
        result = tetvol.render(mesh, tetvol.Camera.from_json(camera_json), 24, 24, tf=tf, early_termination=None)
        assert result.stats["eye_inside"]
        assert rmse(result.rgba, reference_image(values, m, camera_json, 24, tf)) < 5e-7
        del inv, lo, hi


@pytest.mark.parametrize("mode", ["exact", "preint"])
def test07_watertight_constant_extinction_chords(mode):
    """Trilinear meshes of curved fields, both splits, under constant extinction: each ray's opacity
    that of its exact chord through the box (test_grid_adaptive.check_watertight_chords: rays along
    grid lines, through vertices and in face planes)."""
    rng = np.random.default_rng(9700 if mode == "exact" else 9701)
    check_watertight_chords(rng, 16, lambda values, m, case: tetvol.from_grid(values, m, tolerance=0, split=5 + case % 2),
                            mode, 2e-6)


def test08_packets_render_the_scalar_tracers_bits():
    """The eight-wide step on trilinear cells (thin steps in lanes, thick ones and every crossing
    through the scalar rule) gives the scalar tracer's image bit for bit, with and without
    isosurfaces, on random grids, maps, splits and transfer functions, smoke.vdb-like thin media and
    optically thick ones."""
    rng = np.random.default_rng(9800)
    for case in range(6):
        shape, values, m = random_case(rng, 6, 16, case % 2 == 1)
        tf = random_tf(rng, float(values.min()), float(values.max()), jump=case % 3 == 0)
        if case >= 3:  # optically thick: many steps above the thin bound
            tf = tetvol.TransferFunction(tf.points * np.array([1, 1, 1, 1, 40.0]))
        isos = [tetvol.Isosurface(float(np.quantile(values, 0.6)), color=(0.9, 0.5, 0.2), opacity=0.5)] if case % 2 else []
        mesh = tetvol.from_grid(values, m, split=5 + case % 2, active=(tf, isos), tolerance=0)
        camera = tetvol.Camera.from_json(camera_towards(rng, mesh.points, distance=1.8))
        for mode in ("preint", "exact"):
            scalar = tetvol.render(mesh, camera, 48, 40, tf=tf, isosurfaces=isos, mode=mode, simd=False)
            packets = tetvol.render(mesh, camera, 48, 40, tf=tf, isosurfaces=isos, mode=mode, simd=True)
            if not packets.stats["simd"]:
                pytest.skip("no AVX2 packets on this processor")
            assert np.array_equal(scalar.rgba, packets.rgba)
            assert np.array_equal(scalar.depth, packets.depth)
            assert scalar.rgba[..., 3].max() > 0.1


@pytest.mark.parametrize("seed", range(6))
def test09_isosurfaces_in_fog_against_the_trilinear_reference(seed):
    """Isosurfaces (one to three, random opacities) inside a random transfer function's fog, shaded
    with smooth normals (the split's Green–Gauss gradients blended in the tet holding the hit) under
    random lights: colour and depth within float of the float64 trilinear reference."""
    rng = np.random.default_rng(9900 + seed)
    shape, values, m = random_case(rng, 5, 11, seed % 2 == 1)
    split = 6 if seed % 3 else 5
    lo, hi = float(values.min()), float(values.max())
    tf = random_tf(rng, lo, hi)
    isos = [tetvol.Isosurface(float(c), color=tuple(rng.uniform(0.2, 1.0, 3)), opacity=float(rng.uniform(0.3, 0.9)))
            for c in np.sort(rng.uniform(lo + 0.2 * (hi - lo), hi - 0.2 * (hi - lo), int(rng.integers(1, 4))))]
    lights = [tetvol.DirectionalLight(direction=tuple(rng.normal(size=3)), color=tuple(rng.uniform(0.3, 1.0, 3)))
              for _ in range(int(rng.integers(0, 3)))]
    shading = tetvol.Shading(lights=tuple(lights))
    mesh = tetvol.from_grid(values, m, split=split, active=(tf, isos), tolerance=0)
    camera = camera_towards(rng, mesh.points[np.unique(mesh.tets)], distance=1.6)
    size = 32
    want, want_depth = reference.render_trilinear(values, m, camera, size, size, tf.points, isosurfaces=isos,
                                                  shading=shading_tuple(shading), split=split, return_depth=True)
    got = tetvol.render(mesh, tetvol.Camera.from_json(camera), size, size, tf=tf, isosurfaces=isos, shading=shading,
                        early_termination=None)
    hit = np.isfinite(want_depth)
    assert hit.sum() > 30
    # A ray that only grazes a surface may meet it on one side of rounding and not the other: a few.
    off = np.abs(got.rgba - want).max(axis=-1) > 1e-4
    assert off.sum() <= 2
    assert np.abs(got.rgba - want)[~off].max() < 2e-5
    same = hit & np.isfinite(got.depth) & ~off
    assert np.abs(got.depth[same] - want_depth[same]).max() < 1e-5 * np.linalg.norm(np.ptp(mesh.points, axis=0))


def shading_tuple(shading):
    """A tetvol.Shading in the float64 references' form (ambient, diffuse, specular, shininess, lights)."""
    lights = [(np.asarray(l.direction, float), np.asarray(l.color, float)) for l in shading.lights]
    return (shading.ambient, shading.diffuse, shading.specular, shading.shininess, lights)


@pytest.mark.parametrize("seed", range(4))
def test10_fire_against_the_trilinear_reference(seed):
    """A density grid that absorbs and a heat grid that emits (a ramp with a step), both rendered by
    their own trilinear interpolants: within float of the float64 reference, both modes."""
    rng = np.random.default_rng(9950 + seed)
    shape, density, m = random_case(rng, 5, 11, seed % 2 == 0)
    heat = random_field(rng, shape)
    tf = random_tf(rng, float(density.min()), float(density.max()))
    g_lo, g_hi = float(heat.min()), float(heat.max())
    mid = 0.5 * (g_lo + g_hi)
    emission = tetvol.Emission("heat", [(g_lo, 0.0, 0.0, 0.0), (mid, 0.4, 0.1, 0.0), (mid, 1.5, 0.6, 0.1),
                                        (g_hi, 2.5, 1.6, 0.4)], scale=float(rng.uniform(0.5, 2.0)))
    mesh = tetvol.from_grid(density, m, field="density", fields={"heat": heat}, emission=emission,
                            active=(tf, []), tolerance=0, split=5 + seed % 2)
    camera = camera_towards(rng, mesh.points[np.unique(mesh.tets)], distance=1.8)
    want = reference.render_trilinear(density, m, camera, 28, 28, tf.points,
                                      emission=(heat, emission.native_points()[:, :4]))
    without = reference_image(density, m, camera, 28, tf)
    assert np.abs(want - without).max() > 0.05
    for mode in ("exact", "preint"):
        got = tetvol.render(mesh, tetvol.Camera.from_json(camera), 28, 28, tf=tf, field="density", emission=emission,
                            mode=mode, early_termination=None).rgba
        assert rmse(got, want) < 1e-6 * max(1.0, want.max()), mode
        assert np.abs(got - want).max() < 2e-5 * max(1.0, want.max()), mode
