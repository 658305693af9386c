# SPDX-License-Identifier: GPL-3.0-or-later
"""The add-on's pure logic, without Blender: the camera model, ramp-to-TF fitting, grid choice and
dense reading (with a stand-in OpenVDB module), the conversion cache and the preset format.
The same code runs inside Blender in tests/blender, against Blender's own camera and data."""
import math

import numpy as np
import pytest

import tetvol
from addon.logic import camera as cam
from addon.logic import conversion, grids, presets, sequence, transfer


def look_at(eye, target, up=(0, 0, 1)):
    """A Blender-style camera matrix: -Z towards the target, +Y up."""
    eye, target, up = (np.asarray(v, float) for v in (eye, target, up))
    back = eye - target
    back /= np.linalg.norm(back)
    x = np.cross(up, back)
    x /= np.linalg.norm(x)
    y = np.cross(back, x)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = x, y, back, eye
    return tuple(map(tuple, m))


class TestCamera:
    def test_auto_fit_uses_sensor_width_on_the_larger_side(self):
        c = cam.BlenderCamera(matrix_world=look_at((0, -5, 0), (0, 0, 0)), lens=50, sensor_width=36)
        x0, x1, y0, y1 = cam.view_window(c, 200, 100)
        assert (x0, x1) == pytest.approx((-0.36, 0.36)) and (y0, y1) == pytest.approx((-0.18, 0.18))
        x0, x1, y0, y1 = cam.view_window(c, 100, 200)   # portrait: the sensor width spans the height
        assert (y0, y1) == pytest.approx((-0.36, 0.36)) and (x0, x1) == pytest.approx((-0.18, 0.18))

    def test_vertical_fit_and_shift_in_units_of_the_fitted_side(self):
        c = cam.BlenderCamera(matrix_world=look_at((0, -5, 0), (0, 0, 0)), lens=20, sensor_height=10,
                              sensor_fit="VERTICAL", shift_x=0.25, shift_y=-0.1)
        x0, x1, y0, y1 = cam.view_window(c, 300, 100)
        assert (y1 - y0) == pytest.approx(0.5)                       # sensor height / lens
        assert (x0 + x1) / 2 == pytest.approx(0.25 * 0.5)            # shift times the fitted side
        assert (y0 + y1) / 2 == pytest.approx(-0.1 * 0.5)

    def test_orthographic_scale_spans_the_fitted_side(self):
        c = cam.BlenderCamera(matrix_world=look_at((0, -5, 0), (0, 0, 0)), type="ORTHO", ortho_scale=4.0)
        assert cam.view_window(c, 400, 300) == pytest.approx((-2.0, 2.0, -1.5, 1.5))

    @pytest.mark.parametrize("kind", ["PERSP", "ORTHO"])
    def test_tetvol_rays_pass_through_projected_points(self, kind):
        c = cam.BlenderCamera(matrix_world=look_at((2, -6, 1.5), (0.2, 0.1, 0.0)), type=kind, lens=35,
                              ortho_scale=3.0, sensor_fit="HORIZONTAL", shift_x=0.1, shift_y=0.2)
        width, height = 120, 90
        camera = tetvol.Camera(**cam.tetvol_camera_arguments(c, width, height))
        origins, directions = camera.rays(width, height)
        rng = np.random.default_rng(7)
        for point in rng.uniform(-1, 1, (10, 3)):
            px, py = cam.project(c, width, height, point)
            # the pixel whose centre is nearest: its ray passes within half a pixel of the point
            i, j = int(py), int(px)
            if not (0 <= i < height and 0 <= j < width):
                continue
            o, d = origins[i, j], directions[i, j]
            miss = np.linalg.norm(np.cross(d, point - o))
            pixel = (camera.window(width, height)[1] - camera.window(width, height)[0]) / width
            distance = np.linalg.norm(point - o) if kind == "PERSP" else 1.0
            assert miss <= pixel * distance * 0.75

    def test_bad_cameras_say_why(self):
        with pytest.raises(cam.CameraError, match="panoramic|not supported"):
            cam.view_window(cam.BlenderCamera(matrix_world=look_at((0, -5, 0), (0, 0, 0)), type="PANO"), 10, 10)
        zero = np.eye(4)
        zero[:3, :3] = 0
        with pytest.raises(cam.CameraError, match="zero"):
            cam.tetvol_camera_arguments(cam.BlenderCamera(matrix_world=tuple(map(tuple, zero))), 10, 10)
        with pytest.raises(cam.CameraError, match="empty"):
            cam.render_size(1920, 1080, 0)
        assert cam.render_size(1920, 1080, 50) == (960, 540)


class TestTransfer:
    def test_linear_ramp_is_two_exact_points(self):
        tf = transfer.fit_transfer_function(lambda u: (u, 0.5, 1 - u), lambda u: u,
                                            transfer.RampDescription([0.0, 1.0], False, [0.0, 1.0]),
                                            2.0, 6.0, 3.0)
        assert np.allclose(tf.points, [[2.0, 0, 0.5, 1, 0], [6.0, 1, 0.5, 0, 3.0]])

    def test_smooth_curve_within_the_stated_tolerance(self):
        color = lambda u: (0.5 + 0.5 * math.sin(6 * u), u * u, 0.3)
        opacity = lambda u: 1 / (1 + math.exp(-12 * (u - 0.5)))
        tf = transfer.fit_transfer_function(color, opacity, transfer.RampDescription([0, 0.5, 1], False, [0, 1]),
                                            -1.0, 1.0, 5.0)
        x = np.linspace(-1, 1, 20001)
        u = (x + 1) / 2
        want = np.array([[*color(v), 5 * opacity(v)] for v in u])
        got = tf.evaluate(x)
        assert np.abs(got[:, :3] - want[:, :3]).max() <= transfer.TOLERANCE * 1.05   # see TOLERANCE
        assert np.abs(got[:, 3] - want[:, 3]).max() <= transfer.TOLERANCE * 1.05 * 5.0
        assert len(tf) < 64

    def test_constant_ramp_becomes_steps(self):
        color = lambda u: (1.0, 0.0, 0.0) if u < 0.5 else (0.0, 0.0, 1.0)
        tf = transfer.fit_transfer_function(color, lambda u: 1.0, transfer.RampDescription([0.0, 0.5], True, [0, 1]),
                                            0.0, 10.0, 1.0)
        values = tf.points[:, 0]
        assert np.count_nonzero(np.isclose(values, 5.0)) == 2   # two points at the stop: a step
        assert np.allclose(tf.evaluate(np.array([4.99, 5.01]))[:, :3], [[1, 0, 0], [0, 0, 1]], atol=1e-2)

    def test_constant_ramp_stop_at_the_end_is_a_final_step(self):
        color = lambda u: (1.0, 1.0, 1.0) if u >= 1.0 else (0.2, 0.2, 0.2)
        tf = transfer.fit_transfer_function(color, lambda u: 1.0, transfer.RampDescription([0.0, 1.0], True, [0, 1]),
                                            0.0, 4.0, 1.0)
        assert np.allclose(tf.evaluate(np.array([3.999, 4.0, 9.0]))[:, 0], [0.2, 1.0, 1.0])

    def test_an_undeclared_jump_does_not_take_the_whole_budget(self):
        """A discontinuity the caller did not declare is not resolved forever: the smooth rest of the
        range still gets the stated tolerance."""
        color = lambda u: (u * u, 0.0, 1.0 if u > 0.61 else 0.0)
        tf = transfer.fit_transfer_function(color, lambda u: 0.5 + 0.5 * math.sin(5 * u),
                                            transfer.RampDescription([0.0, 1.0], False, [0, 1]), 0.0, 1.0, 1.0)
        x = np.linspace(0, 1, 20001)
        far = np.abs(x - 0.61) > 1e-3
        want = np.array([[v * v, 0.0, 1.0 if v > 0.61 else 0.0, 0.5 + 0.5 * math.sin(5 * v)] for v in x[far]])
        assert np.abs(tf.evaluate(x[far]) - want).max() <= transfer.TOLERANCE * 1.05   # see TOLERANCE
        assert len(tf) < transfer.MAX_POINTS

    @pytest.mark.parametrize("low,high,scale,match", [(1, 1, 1, "empty"), (0, math.inf, 1, "finite"),
                                                      (0, 1, -1, "scale")])
    def test_bad_ranges(self, low, high, scale, match):
        with pytest.raises(transfer.TransferFunctionError, match=match):
            transfer.fit_transfer_function(lambda u: (1, 1, 1), lambda u: 1,
                                           transfer.RampDescription([0, 1], False, [0, 1]), low, high, scale)


    def test_unit_fit_moved_onto_any_range_keeps_the_tolerance(self):
        """The add-on fits over the ramp's [0, 1] once and moves the points onto each data range: within
        the tolerance of the ramp over that range, with its ends exactly on low and high."""
        color = lambda u: (0.5 + 0.5 * math.sin(6 * u), u * u, 0.3)
        opacity = lambda u: 1 / (1 + math.exp(-12 * (u - 0.5)))
        unit = transfer.fit_transfer_function(color, opacity, transfer.RampDescription([0, 0.5, 1], False, [0, 1]),
                                              0.0, 1.0, 2.0)
        rng = np.random.default_rng(11)
        for _ in range(50):
            low = rng.uniform(-1e4, 1e4)
            high = low + 10 ** rng.uniform(-3, 4)
            tf = transfer.to_range(unit, low, high)
            assert tf.points[0, 0] == low and tf.points[-1, 0] == high and len(tf) == len(unit)
            x = np.linspace(low, high, 2001)
            u = np.clip((x - low) / (high - low), 0, 1)
            want = np.array([[*color(v), 2 * opacity(v)] for v in u])
            got = tf.evaluate(x)
            assert np.abs(got[:, :3] - want[:, :3]).max() <= transfer.TOLERANCE * 1.05
            assert np.abs(got[:, 3] - want[:, 3]).max() <= transfer.TOLERANCE * 1.05 * 2.0
        for low, high, match in ((1.0, 1.0, "empty"), (0.0, math.inf, "finite")):
            with pytest.raises(transfer.TransferFunctionError, match=match):
                transfer.to_range(unit, low, high)


class FakeTransform:
    def __init__(self, voxel, origin):
        self.voxel, self.origin = np.asarray(voxel, float), np.asarray(origin, float)

    def indexToWorld(self, ijk):
        return tuple(self.origin + self.voxel * np.asarray(ijk, float))


class FakeGrid:
    """The part of an OpenVDB grid the reader uses, over a dense array placed at index ``start``."""

    def __init__(self, values, start, background=0.0, value_type="float", grid_class="fog volume",
                 voxel=(0.5, 0.5, 0.5), origin=(1.0, 2.0, 3.0)):
        self.values, self.start = np.asarray(values), np.asarray(start)
        self.background, self.valueTypeName, self.gridClass = background, value_type, grid_class
        self.transform = FakeTransform(voxel, origin)

    def activeVoxelCount(self):
        return int(self.values[..., 0].size if self.values.ndim == 4 else self.values.size)

    def evalActiveVoxelBoundingBox(self):
        shape = np.array(self.values.shape[:3])
        return tuple(self.start), tuple(self.start + shape - 1)

    def copyToArray(self, array, ijk):
        assert tuple(ijk) == tuple(self.start) and array.shape == self.values.shape
        array[...] = self.values


class FakeVdb:
    def __init__(self, grid):
        self.grid = grid

    def read(self, path, name):
        if name != "density":
            raise KeyError(name)
        return self.grid


class TestGrids:
    def test_choice_rules(self):
        assert grids.choose_grid([("temperature", "FLOAT"), ("density", "FLOAT")]) == "density"
        assert grids.choose_grid([("mask", "BOOLEAN"), ("heat", "DOUBLE")]) == "heat"
        assert grids.choose_grid([("vel", "VECTOR_FLOAT")]) == "vel"
        assert grids.choose_grid([("density", "FLOAT"), ("heat", "FLOAT")], "heat") == "heat"
        with pytest.raises(grids.GridError, match="no grid named 'x'.*density"):
            grids.choose_grid([("density", "FLOAT")], "x")
        with pytest.raises(grids.GridError, match="no float or vector grid.*mask"):
            grids.choose_grid([("mask", "BOOLEAN")])
        with pytest.raises(grids.GridError, match="int"):
            grids.choose_grid([("id", "INT")], "id")

    def test_dense_read_pads_and_places(self, tmp_path):
        path = tmp_path / "g.vdb"
        path.write_bytes(b"")
        values = np.arange(24, dtype=np.float32).reshape(2, 3, 4) + 1
        dense = grids.read_dense(FakeVdb(FakeGrid(values, (5, -2, 0), background=0.25)), str(path), "density")
        assert dense.values.shape == (4, 5, 6)
        assert np.all(dense.values[1:-1, 1:-1, 1:-1] == values) and dense.values[0, 0, 0] == 0.25
        # element [0, 0, 0] of the padded array is index (4, -3, -1)
        assert np.allclose(dense.index_to_grid @ [0, 0, 0, 1], [1 + 0.5 * 4, 2 - 0.5 * 3, 3 - 0.5, 1])
        assert np.allclose(np.diag(dense.index_to_grid)[:3], 0.5)

    def test_vector_grid_by_magnitude_and_level_set_flag(self, tmp_path):
        path = tmp_path / "g.vdb"
        path.write_bytes(b"")
        vectors = np.zeros((2, 2, 2, 3), np.float32)
        vectors[..., 0], vectors[..., 1] = 3.0, 4.0
        dense = grids.read_dense(FakeVdb(FakeGrid(vectors, (0, 0, 0), background=(0.0, 0.0, 0.0),
                                                  value_type="vec3s")), str(path), "density")
        assert np.allclose(dense.values[1:-1, 1:-1, 1:-1], 5.0)
        level = grids.read_dense(FakeVdb(FakeGrid(np.ones((2, 2, 2)), (0, 0, 0), background=0.3,
                                                  grid_class="level set")), str(path), "density")
        assert level.is_level_set and level.background == pytest.approx(0.3)

    def test_errors_name_file_and_grid(self, tmp_path):
        with pytest.raises(grids.GridError, match="not found.*missing.vdb"):
            grids.read_dense(FakeVdb(None), str(tmp_path / "missing.vdb"), "density")
        path = tmp_path / "g.vdb"
        path.write_bytes(b"")
        with pytest.raises(grids.GridError, match="cannot read grid 'heat'"):
            grids.read_dense(FakeVdb(None), str(path), "heat")
        empty = FakeGrid(np.zeros((0, 0, 0)), (0, 0, 0))
        with pytest.raises(grids.GridError, match="empty"):
            grids.read_dense(FakeVdb(empty), str(path), "density")


class TestConversionCache:
    TF = tetvol.TransferFunction([(0, 1, 1, 1, 0), (0.3, 1, 1, 1, 0), (1, 1, 1, 1, 4)])

    @staticmethod
    def grid(scale=1.0):
        x = np.linspace(0, 1, 8)
        values = scale * np.exp(-((x[:, None, None] - 0.5) ** 2 + (x[None, :, None] - 0.5) ** 2
                                  + (x[None, None, :] - 0.5) ** 2) / 0.05)
        m = np.eye(4)
        m[:3, :3] *= 0.1
        return conversion.Grid(values, m)

    def source(self, label="object 'A', grid 'density'", scale=1.0, shift=0.0):
        world = np.eye(4)
        world[0, 3] = shift
        return conversion.VolumeSource.from_grid(label, self.grid(scale), world)

    def test01_second_conversion_is_cached_wherever_the_object_is(self):
        cache = conversion.ConversionCache()
        first = cache.convert(self.source(), self.TF, [])
        again = cache.convert(self.source(shift=5.0), self.TF, [])  # moved: the same mesh
        duplicate = cache.convert(self.source("object 'B', grid 'density'"), self.TF, [])
        assert not first.cached and again.cached and duplicate.cached
        assert again.mesh is first.mesh and duplicate.mesh is first.mesh and len(cache) == 1
        assert not cache.convert(self.source(scale=2.0), self.TF, []).cached  # other values

    def test02_transfer_function_edits_convert_only_when_the_visible_range_grows(self):
        cache = conversion.ConversionCache()
        first = cache.convert(self.source(), self.TF, [])
        narrower = tetvol.TransferFunction([(0, 1, 1, 1, 0), (0.5, 1, 1, 1, 0), (1, 0.2, 0.4, 1, 9)])
        assert cache.convert(self.source(), narrower, []).cached
        assert cache.convert(self.source(), self.TF, [0.6]).cached   # an isovalue inside what is kept
        wider = tetvol.TransferFunction([(0, 1, 1, 1, 0), (0.1, 1, 1, 1, 0), (1, 1, 1, 1, 4)])
        widened = cache.convert(self.source(), wider, [])
        assert not widened.cached and widened.mesh.num_tets > first.mesh.num_tets
        assert not cache.convert(self.source(), self.TF, [0.05]).cached  # an isovalue outside it
        # The wider conversion replaced the narrower one it covers.
        assert cache.convert(self.source(), self.TF, []).mesh is not first.mesh

    @pytest.mark.parametrize("kept, needed, expected", [
        (((0.3, 1.0),), ((0.5, 1.0),), True),
        (((0.3, 1.0),), ((0.2, 1.0),), False),
        (((0.3, math.inf),), ((0.5, 7.0),), True),
        (((-math.inf, 0.0), (0.5, 1.0)), ((-3.0, -1.0), (0.6, 0.7)), True),
        (((-math.inf, 0.0), (0.5, 1.0)), ((-1.0, 0.6),), False),
        ((), (), True),
        ((), ((0.0, 1.0),), False),
    ])
    def test03_coverage_of_support_intervals(self, kept, needed, expected):
        a = conversion.Coverage(6, kept, ())
        b = conversion.Coverage(6, needed, ())
        assert conversion.covers(a, b) is expected
        assert not conversion.covers(a, conversion.Coverage(5, needed, ()))
        assert conversion.covers(conversion.Coverage(6, None, ()), b)  # everything kept

    def test04_coverage_of_isovalues(self):
        kept = conversion.Coverage(6, ((0.3, 1.0),), (0.1,))
        assert conversion.covers(kept, conversion.Coverage(6, (), (0.1, 0.5)))
        assert not conversion.covers(kept, conversion.Coverage(6, (), (0.3,)))  # on the open end
        assert not conversion.covers(kept, conversion.Coverage(6, (), (0.2,)))

    def test04b_adaptive_coverage_of_isovalues(self):
        """An adaptive mesh makes the tets around an isosurface trilinear only for the isovalues it was
        converted with: another isovalue, even inside the kept support or with everything kept, needs
        a conversion of its own; the kept isovalues and none are covered as for the splits."""
        rng = np.random.default_rng(404)
        for _ in range(50):
            tolerance = float(rng.uniform(1e-4, 0.1))
            lo, hi = sorted(rng.uniform(-1, 1, 2))
            isos = tuple(sorted(float(c) for c in rng.uniform(lo, hi, int(rng.integers(1, 3)))))
            other = float(rng.uniform(lo, hi))
            for support in (((lo, hi),), None):
                kept = conversion.Coverage(6, support, isos, (), tolerance)
                assert conversion.covers(kept, conversion.Coverage(6, ((lo, hi),), isos, (), tolerance))
                assert conversion.covers(kept, conversion.Coverage(6, ((lo, hi),), (), (), tolerance))
                assert conversion.covers(kept, conversion.Coverage(6, ((lo, hi),), isos[:1], (), tolerance))
                assert not conversion.covers(kept, conversion.Coverage(6, ((lo, hi),), isos + (other,), (), tolerance))
                # The splits (no tolerance, or 0) keep the support rule: an isovalue inside a kept interval is covered.
                for split_tolerance in (None, 0.0):
                    split_kept = conversion.Coverage(6, support, isos, (), split_tolerance)
                    assert conversion.covers(split_kept, conversion.Coverage(6, (), (other,), (), split_tolerance))

    def test05_cache_is_bounded_least_recently_used_first(self):
        probe = conversion.ConversionCache()
        size = probe.convert(self.source(), self.TF, []).mesh.memory_bytes
        cache = conversion.ConversionCache(limit_bytes=int(2.5 * size))
        a = cache.convert(self.source(scale=1.0), self.TF, [])
        cache.convert(self.source(scale=2.0), self.TF, [])
        assert cache.convert(self.source(scale=1.0), self.TF, []).cached  # a is now the most recent
        cache.convert(self.source(scale=3.0), self.TF, [])               # evicts scale 2
        assert len(cache) == 2 and cache.bytes <= cache.limit_bytes
        assert cache.convert(self.source(scale=1.0), self.TF, []).mesh is a.mesh
        assert not cache.convert(self.source(scale=2.0), self.TF, []).cached
        tiny = conversion.ConversionCache(limit_bytes=1)   # the mesh in use stays, whatever its size
        assert tiny.convert(self.source(), self.TF, []).mesh.num_tets > 0 and len(tiny) == 1

    def test07_tolerance_is_a_conversion_setting(self):
        """A tolerance (a fraction of the grid's range) converts adaptively, once per tolerance; the
        transfer function's coverage rule holds for it too; the split does not matter above 0."""
        cache = conversion.ConversionCache()
        big = conversion.VolumeSource.from_grid("object 'S'", conversion.Grid(*self.smooth_grid()), np.eye(4))
        full = cache.convert(big, self.TF, [])
        coarse = cache.convert(big, self.TF, [], tolerance=0.01)
        assert not coarse.cached and coarse.mesh.num_tets < full.mesh.num_tets / 2
        assert coarse.mesh.report.grid_error > 0 and any("adaptive" in n for n in coarse.mesh.report.notes)
        assert cache.convert(big, self.TF, [], tolerance=0.01).mesh is coarse.mesh
        assert cache.convert(big, self.TF, [], tolerance=0.01, split=5).mesh is coarse.mesh
        narrower = tetvol.TransferFunction([(0, 1, 1, 1, 0), (0.5, 1, 1, 1, 0), (1, 0.2, 0.4, 1, 9)])
        assert cache.convert(big, narrower, [], tolerance=0.01).cached
        finer = cache.convert(big, self.TF, [], tolerance=0.001)
        assert not finer.cached and coarse.mesh.num_tets < finer.mesh.num_tets
        assert cache.convert(big, self.TF, []).mesh is full.mesh
        assert not conversion.covers(conversion.coverage(6, self.TF, [], tolerance=0.01),
                                     conversion.coverage(6, self.TF, []))

    def test07b_voxel_quality_picks_the_representation(self):
        """Quality > Voxels: Draft the linear split, Final the same tets with the trilinear
        interpolation (converted once, not covered by Draft's mesh), Coarse the adaptive mesh at
        Tolerance; a bad choice or a Coarse tolerance of 0 is refused."""
        assert conversion.quality_tolerance("DRAFT") is None
        assert conversion.quality_tolerance("FINAL", 0.02) == 0.0
        assert conversion.quality_tolerance("COARSE", 0.02) == 0.02
        for bad in (("BEST", 0.001), ("COARSE", 0.0)):
            with pytest.raises(ValueError):
                conversion.quality_tolerance(*bad)
        cache = conversion.ConversionCache()
        big = conversion.VolumeSource.from_grid("object 'S'", conversion.Grid(*self.smooth_grid()), np.eye(4))
        draft = cache.convert(big, self.TF, [], tolerance=None)
        final = cache.convert(big, self.TF, [], tolerance=0.0)
        assert not final.cached and final.mesh.num_tets == draft.mesh.num_tets
        assert final.mesh.trilinear_cells > 0 and draft.mesh.trilinear_cells == 0
        assert cache.convert(big, self.TF, [], tolerance=0.0).mesh is final.mesh
        assert cache.convert(big, self.TF, [], tolerance=None).mesh is draft.mesh
        assert cache.convert(big, self.TF, [], tolerance=0.0, split=5).mesh.num_tets < final.mesh.num_tets
        assert conversion.DEFAULT_QUALITY == "FINAL"

    def test08_the_benchmark_measures_the_default_tolerance(self):
        from tetvol.bench.adaptive import DEFAULT_FRACTION
        assert conversion.DEFAULT_TOLERANCE == DEFAULT_FRACTION

    @staticmethod
    def smooth_grid():
        x = np.linspace(0, 1, 33)
        values = np.sin(3 * x[:, None, None]) * np.cos(2 * x[None, :, None]) + 0.3 * x[None, None, :] + 0.5
        return values, np.eye(4)

    def test06_values_are_read_once_per_data_key(self):
        reads = []
        grid = self.grid()

        def read():
            reads.append(1)
            return grid
        cache = conversion.ConversionCache()
        for _ in range(3):
            source = conversion.VolumeSource("object 'F'", ("file", "/f.vdb", 1, 2, "density"), np.eye(4), read)
            assert cache.value_range(source) == (float(grid.values.min()), float(grid.values.max()))
            cache.convert(source, self.TF, [])
        assert len(reads) == 1   # the range and the conversion of the first frame; nothing after
        assert conversion.value_range([(1.0, 1.0)]) == (1.0, 2.0)
        assert conversion.value_range([(0.0, 1.0), (-2.0, 0.5)]) == (-2.0, 1.0)


class TestPresets:
    DATA = {"transfer_function": {"interpolation": "LINEAR", "color_mode": "RGB", "hue_interpolation": "NEAR",
                                  "elements": [[0.0, [0, 0, 0, 1]], [1.0, [1, 1, 1, 1]]],
                                  "opacity": [[0.0, 0.0, "AUTO"], [1.0, 1.0, "AUTO"]]},
            "isosurfaces": [{"enabled": True, "value": 0.5, "color": [1, 0, 0], "opacity": 0.5}]}

    def test_preset_file_assigns_settings_and_passes_the_rest_as_json(self):
        scalars = {name: 0.5 for name in presets.SCALAR_SETTINGS}
        text = presets.preset_text(scalars, self.DATA)
        calls = []

        class Settings:
            pass

        namespace = {"bpy": type("bpy", (), {
            "context": type("c", (), {"scene": type("s", (), {"tetvol": Settings()})}),
            "ops": type("o", (), {"tetvol": type("t", (), {
                "preset_apply_data": staticmethod(lambda data: calls.append(data))})})})}
        exec(compile(text.replace("import bpy\n", ""), "preset", "exec"), namespace)
        settings = namespace["settings"]
        assert all(getattr(settings, name) == 0.5 for name in presets.SCALAR_SETTINGS)
        import json
        assert json.loads(calls[0]) == self.DATA

    def test_isovalues_are_stored_in_the_data_range_and_old_absolute_values_still_read(self):
        rng = np.random.default_rng(7)
        for _ in range(100):
            low = rng.uniform(-1e3, 1e3)
            high = low + rng.uniform(1e-3, 1e3)
            value = rng.uniform(low, high)
            fraction = presets.isovalue_fraction(value, low, high)
            assert 0.0 <= fraction <= 1.0
            assert presets.isovalue({"fraction": fraction}, low, high) == pytest.approx(value, rel=1e-12, abs=1e-9)
            # the same fraction lands at the same place in another range
            other = presets.isovalue({"fraction": fraction}, 2 * low, 2 * high)
            assert other == pytest.approx(2 * value, rel=1e-12, abs=1e-9)
            assert presets.isovalue({"value": value}, 2 * low, 2 * high) == value

    @pytest.mark.parametrize("change,match", [({"mode": "GLOW"}, "mode"), ({"grids": []}, "grids"),
                                              ({"temperature": -1.0}, "temperature"), ({"tint": [1, 1]}, "tint"),
                                              ({"strength": float("nan")}, "finite")])
    def test_a_presets_emission_is_checked(self, change, match):
        import copy
        data = copy.deepcopy(self.DATA)
        data["emission"] = {"grids": ["flame"], "mode": "BLACKBODY", "intensity": 1.0, "temperature": 1500.0,
                            "tint": [1, 1, 1], "color": [1, 0.5, 0.1], "strength": 1.0, **change}
        with pytest.raises(ValueError, match=match):
            presets.validate_data(data)

    def test_emission_grid_is_the_first_wanted_float_grid(self):
        available = [("density", "FLOAT"), ("velocity", "VECTOR_FLOAT"), ("temperature", "FLOAT"), ("flame", "FLOAT")]
        assert presets.emission_grid(available, ["flame", "temperature"]) == "flame"
        assert presets.emission_grid(available, ["velocity", "heat"]) is None

    def test_presets_store_a_look_not_the_quality(self):
        for name in ("samples", "mode", "split", "early_termination", "use_early_termination", "backend", "threads"):
            assert name not in presets.SCALAR_SETTINGS

    @pytest.mark.parametrize("entry,match", [({}, "neither"), ({"value": 1.0, "fraction": 0.5}, "both")])
    def test_isosurface_needs_one_of_fraction_and_value(self, entry, match):
        import copy
        data = copy.deepcopy(self.DATA)
        data["isosurfaces"] = [{"enabled": True, "color": [1, 1, 1], "opacity": 1.0, **entry}]
        with pytest.raises(ValueError, match=match):
            presets.validate_data(data)

    @pytest.mark.parametrize("path,value,match", [
        (("transfer_function", "interpolation"), "WOBBLY", "interpolation"),
        (("transfer_function", "elements"), [], "stops"),
        (("transfer_function", "opacity"), [[0, 0, "AUTO"]], "at least 2"),
        (("isosurfaces",), [{"enabled": True, "value": float("nan"), "color": [1, 1, 1], "opacity": 1}], "finite")])
    def test_bad_preset_data_is_named(self, path, value, match):
        import copy
        data = copy.deepcopy(self.DATA)
        target = data
        for key in path[:-1]:
            target = target[key]
        target[path[-1]] = value
        with pytest.raises(ValueError, match=match):
            presets.validate_data(data)


def test_render_border_region_keeps_each_pixels_ray():
    c = cam.BlenderCamera(matrix_world=look_at((1, -5, 2), (0, 0, 0)), lens=30, shift_x=0.1, shift_y=-0.05)
    width, height = 100, 80
    # 0.755 as Blender stores it (float32); bpy 5.0.1 allocates a 50 x 32 result for this border
    region = cam.border_region(width, height, True, 0.25, float(np.float32(0.755)), 0.1, 0.5)
    assert region == (25, 8, 75, 40)
    full = tetvol.Camera(**cam.tetvol_camera_arguments(c, width, height))
    part = tetvol.Camera(**cam.tetvol_camera_arguments(c, width, height, region))
    _, d_full = full.rays(width, height)
    _, d_part = part.rays(50, 32)
    # region rows run from y0 = 8 (bottom) up to 40: top-down rows 80 - 40 = 40 .. 72 of the whole image
    assert np.abs(d_part - d_full[40:72, 25:75]).max() < 1e-12
    assert cam.border_region(width, height, False, 0, 1, 0, 1) is None
    with pytest.raises(cam.CameraError, match="empty"):
        cam.border_region(width, height, True, 0.5, 0.5, 0.1, 0.5)


def test_series_step_for_frame_is_held_at_both_ends():
    assert [sequence.step_for_frame(f, 10, 3) for f in (5, 10, 11, 12, 13, 40)] == [0, 0, 1, 2, 2, 2]
    assert sequence.step_for_frame(1, 1, 1) == 0
    with pytest.raises(ValueError, match="at least one step"):
        sequence.step_for_frame(1, 1, 0)


class TestEmission:
    def test_colour_emission_is_linear_in_the_grid_and_dark_below_zero(self):
        s = conversion.EmissionSettings("flame", "COLOR", color=(1.0, 0.5, 0.0), strength=2.0)
        e = conversion.emission_for(s, -0.5, 1.5)
        got = e.evaluate([-0.5, 0.0, 0.75, 1.5])
        assert np.allclose(got, [[0, 0, 0], [0, 0, 0], [1.5, 0.75, 0], [3.0, 1.5, 0]])
        assert e.field == conversion.EMISSION_FIELD

    def test_blackbody_emission_is_cycles_principled_volume(self):
        s = conversion.EmissionSettings("temperature", "BLACKBODY", intensity=1.0, temperature=1500.0)
        e = conversion.emission_for(s, 0.0, 2.0)
        t = 1500.0 * 1.25
        want = (5.670373e-14 / math.pi) * t ** 4 * tetvol.blackbody(t)
        assert np.abs(e.evaluate(1.25) - want).max() < 1e-3 * e.evaluate(2.0).max()

    @pytest.mark.parametrize("units, high, kelvin", [("SCALED", 2.0, 1500.0), ("SCALED", 1800.0, 1500.0),
                                                      ("KELVIN", 2.0, 1.0), ("KELVIN", 1800.0, 1.0),
                                                      ("AUTO", 2.0, 1500.0), ("AUTO", 100.0, 1500.0),
                                                      ("AUTO", 100.5, 1.0), ("AUTO", 1800.0, 1.0)])
    def test_a_temperature_grid_in_kelvin_is_not_scaled_again(self, units, high, kelvin):
        """Temperature Grid: a normalised grid (Blender's flame, 0 to 1) times Temperature; a grid in kelvin
        as it is; AUTO takes a grid whose largest value exceeds 100 to be in kelvin."""
        s = conversion.EmissionSettings("temperature", "BLACKBODY", temperature=1500.0, units=units)
        assert conversion.kelvin_per_unit(s, high) == kelvin
        e = conversion.emission_for(s, 0.0, high)
        want = conversion.emission_for(conversion.EmissionSettings("t", "BLACKBODY", temperature=kelvin), 0.0, high)
        assert np.array_equal(e.evaluate(0.75 * high), want.evaluate(0.75 * high))

    def test_a_preset_emission_names_its_units(self):
        entry = {"grids": ["flame"], "mode": "BLACKBODY", "intensity": 1.0, "temperature": 3000.0, "strength": 1.0,
                 "tint": [1, 1, 1], "color": [1, 0.5, 0.1]}
        assert presets.validate_emission(dict(entry)) == entry          # written before the setting: SCALED
        assert presets.validate_emission(dict(entry, units="AUTO"))["units"] == "AUTO"
        with pytest.raises(ValueError, match="emission units must be one of AUTO, SCALED, KELVIN"):
            presets.validate_emission(dict(entry, units="CELSIUS"))

    def test_ramp_emission_spans_the_grid_range_times_strength(self):
        s = conversion.EmissionSettings("flame", "RAMP", strength=3.0, ramp=((0.0, 0, 0, 0), (0.5, 1, 0, 0),
                                                                              (1.0, 1, 1, 1)))
        e = conversion.emission_for(s, 2.0, 6.0)
        assert np.allclose(e.evaluate([2.0, 4.0, 5.0, 6.0]), [[0, 0, 0], [3, 0, 0], [3, 1.5, 1.5], [3, 3, 3]])
        with pytest.raises(conversion.ConversionError, match="never created"):
            conversion.emission_for(conversion.EmissionSettings("flame", "RAMP"), 0.0, 1.0)

    def test_a_conversion_kept_for_one_glow_covers_a_narrower_one(self):
        tf = tetvol.TransferFunction([(0.0, 1, 1, 1, 0.0), (1.0, 1, 1, 1, 1.0)])
        wide = tetvol.Emission("emission", [(0.0, 0, 0, 0), (1.0, 1, 1, 1), (2.0, 0, 0, 0)])
        narrow = tetvol.Emission("emission", [(0.5, 0, 0, 0), (1.0, 1, 1, 1), (1.5, 0, 0, 0)])
        kept = conversion.coverage(6, tf, [], wide)
        assert conversion.covers(kept, conversion.coverage(6, tf, [], narrow))
        assert not conversion.covers(conversion.coverage(6, tf, [], narrow), kept)
        assert not conversion.covers(conversion.coverage(6, tf, []), kept)


def test_versioning_renames_what_older_files_saved_and_nothing_else():
    from addon.logic import versioning
    steps = [versioning.Step(2, "scene", {"thickness": "density"}),
             versioning.Step(3, "scene", {"quality": "voxel_quality"}, convert={"voxel_quality": lambda v: v + 10}),
             versioning.Step(3, "volume", {"glow": "emission_grid"})]
    old = {"thickness": 4.0, "quality": 1, "other": "kept"}   # saved before versioning (no data_version)
    done = versioning.upgrade("scene", old, steps, version=3)
    assert old == {"density": 4.0, "voxel_quality": 11, "other": "kept"} and len(done) == 2
    # Steps up to the stored version have run already: a file of version 2 gets step 3 only.
    v2 = {"data_version": 2, "thickness": 1.0, "quality": 0}
    versioning.upgrade("scene", v2, steps, version=3)
    assert v2 == {"data_version": 2, "thickness": 1.0, "voxel_quality": 10}
    # Idempotent, and owners apart: the volume's rename does not touch a scene.
    again = dict(old)
    assert versioning.upgrade("scene", again, steps, version=3) == [] and again == old
    # A value already under the new name wins; the old one is dropped.
    both = {"thickness": 2.0, "density": 5.0}
    assert "dropped" in versioning.upgrade("scene", both, steps, version=3)[0]
    assert both == {"density": 5.0}
    # Settings from a newer add-on are left alone, with a line that says so.
    newer = {"data_version": 9, "thickness": 1.0}
    assert "newer" in versioning.upgrade("scene", newer, steps, version=3)[0] and newer == {"data_version": 9,
                                                                                           "thickness": 1.0}
    # This version's own steps: a file of data version 1 has its Density under the old name.
    saved = {"data_version": 1, "extinction_scale": 2.5}
    versioning.upgrade("scene", saved)
    assert saved == {"data_version": 1, "density": 2.5, "volume_light": 0}   # (and step 3 below)
    versioning.stamp(old)
    assert versioning.stored_version(old) == versioning.VERSION
    with pytest.raises(ValueError, match="owner"):
        versioning.Step(4, "world", {"a": "b"})
    with pytest.raises(ValueError, match="no rename"):
        versioning.Step(4, "scene", {"a": "b"}, convert={"c": abs})


def test_versioning_keeps_an_old_default_where_older_files_left_it_unset():
    """Blender stores no value for a property never set: a scene saved before the default Volume Light
    became Scene Lights (data version 3) opens with its own glow, as it was saved, unless it chose
    one; a scene that stores nothing, or saved at version 3, takes the new default."""
    from addon.logic import versioning
    steps = [versioning.Step(3, "scene", kept={"look": 0}), versioning.Step(4, "scene", kept={"speed": 2.0})]
    v2 = {"data_version": 2, "density": 3.0}
    done = versioning.upgrade("scene", v2, steps, version=4)
    assert v2 == {"data_version": 2, "density": 3.0, "look": 0, "speed": 2.0} and len(done) == 2
    chosen = {"data_version": 2, "look": 1}
    versioning.upgrade("scene", chosen, steps, version=4)
    assert chosen == {"data_version": 2, "look": 1, "speed": 2.0}
    v3 = {"data_version": 3, "density": 1.0}
    versioning.upgrade("scene", v3, steps, version=4)
    assert v3 == {"data_version": 3, "density": 1.0, "speed": 2.0}
    for empty in ({}, {"data_version": 2}):
        assert versioning.upgrade("scene", empty, steps, version=4) == [] and "look" not in empty
    # This version's step: Own Glow (EMISSION, item 0) for scenes saved before version 3.
    saved = {"data_version": 2, "density": 2.0}
    versioning.upgrade("scene", saved)
    assert saved["volume_light"] == 0


def test_versioning_steps_name_properties_the_addon_has():
    """Every step's new names are properties of this version's groups, its old names are not (or only
    as aliases that store nothing: a property with a getter, for scripts and presets written before),
    and the steps' versions rise to VERSION."""
    import ast
    import pathlib
    from addon.logic import versioning
    tree = ast.parse((pathlib.Path(__file__).parents[1] / "addon" / "properties.py").read_text(encoding="utf-8"))
    groups = {"scene": "TETVOL_RenderSettings", "volume": "TETVOL_VolumeSettings", "object": "TETVOL_ObjectSettings"}
    names, aliases = {}, {}
    for node in tree.body:
        if isinstance(node, ast.ClassDef):
            fields = [n for n in node.body if isinstance(n, ast.AnnAssign)]
            names[node.name] = {n.target.id for n in fields}
            aliases[node.name] = {n.target.id for n in fields if isinstance(n.annotation, ast.Call)
                                  and any(k.arg == "get" for k in n.annotation.keywords)}
    for owner, cls in groups.items():
        assert versioning.VERSION_KEY in names[cls], cls
    for step in versioning.STEPS:
        assert step.version <= versioning.VERSION
        for old, new in step.renames.items():
            group = groups[step.owner]
            assert new in names[group] and new not in aliases[group], (step, new)
        for name in step.kept:
            assert name in names[groups[step.owner]], (step, name)
            assert old not in names[group] or old in aliases[group], (step, old)
    assert all(a.version <= b.version for a, b in zip(versioning.STEPS, versioning.STEPS[1:]))
