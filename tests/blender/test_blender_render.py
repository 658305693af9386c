# SPDX-License-Identifier: GPL-3.0-or-later
"""Rendering through Blender: F12's pipeline and the render-to-image operator against tetvol.render
on the same data and camera built independently here, closed forms for a constant box, the camera
model against Blender's own projection, the depth along the camera axis, and VDB sequences."""
import math

import numpy as np
import pytest
import bpy
from blender_helpers import (add_camera, camera_arguments, import_volume, read_image, reference_module, render_exr,
                             write_fire_vdb, write_vdb)


def set_linear_ramp(scene, c0, c1, opacity=((0.0, 0.0), (1.0, 1.0)), interpolation="LINEAR"):
    s = scene.tetvol
    tree = s.tf_tree
    cr = tree.nodes["Colour"].color_ramp
    cr.interpolation = interpolation
    cr.elements[0].position, cr.elements[0].color = 0.0, (*c0, 1.0)
    cr.elements[1].position, cr.elements[1].color = 1.0, (*c1, 1.0)
    curve = tree.nodes["Opacity"].mapping
    points = curve.curves[0].points
    for point, (x, y) in zip(points, opacity):
        point.location = (x, y)
        point.handle_type = "VECTOR"
    curve.update()


def grid_from_vdb(vdb, path, matrix_world):
    """The grid read straight with OpenVDB, padded by one background voxel (the add-on's documented
    convention): (values, index_to_world)."""
    grid = vdb.read(str(path), "density")
    (i0, j0, k0), (i1, j1, k1) = grid.evalActiveVoxelBoundingBox()
    dense = np.zeros((i1 - i0 + 1, j1 - j0 + 1, k1 - k0 + 1), np.float32)
    grid.copyToArray(dense, ijk=(i0, j0, k0))
    padded = np.pad(dense, 1, constant_values=grid.background)
    voxel = np.array(grid.transform.voxelSize())
    origin = np.array(grid.transform.indexToWorld((float(i0 - 1), float(j0 - 1), float(k0 - 1))))
    index_to_grid = np.eye(4)
    index_to_grid[:3, :3] = np.diag(voxel)
    index_to_grid[:3, 3] = origin
    return padded, np.asarray(matrix_world) @ index_to_grid


def reference_from_vdb(tetvol, vdb, path, matrix_world, tf, isovalues=(), tolerance=None):
    """grid_from_vdb's grid converted by tetvol.from_grid (``tolerance`` as the add-on's
    conversion.quality_tolerance gives it: None the tets' linear blend, 0 the trilinear
    interpolation, > 0 the adaptive mesh, a fraction of the padded grid's value range)."""
    padded, index_to_world = grid_from_vdb(vdb, path, matrix_world)
    span = float(padded.max()) - float(padded.min())
    mesh = tetvol.from_grid(padded, index_to_world, active=(tf, list(isovalues)),
                            tolerance=tolerance * span if tolerance else tolerance)
    return mesh, float(padded.min()), float(padded.max())


def test_f12_and_operator_match_tetvol_render_on_smoke(scene, tetvol, vdb, smoke_vdb, tmp_path, addon):
    obj = import_volume(smoke_vdb)
    obj.rotation_euler = (math.pi / 2, 0.0, 0.3)
    bpy.context.view_layer.update()
    centre = np.mean([obj.matrix_world @ __import__("mathutils").Vector(c) for c in obj.bound_box], axis=0)
    cam = add_camera(scene, tuple(centre + np.array([30.0, -170.0, 25.0])), tuple(centre), lens=45.0)
    c0, c1 = (0.2, 0.3, 0.9), (1.0, 0.8, 0.5)
    set_linear_ramp(scene, c0, c1)
    scene.tetvol.density = 0.4
    image = render_exr(scene, tmp_path / "smoke.exr")

    probe, low, high = reference_from_vdb(tetvol, vdb, smoke_vdb, obj.matrix_world,
                                          tetvol.TransferFunction([(0, 1, 1, 1, 0), (1, 1, 1, 1, 1)]))
    tf = tetvol.TransferFunction([(low, *c0, 0.0), (high, *c1, 0.4)])
    assert scene.tetvol.voxel_quality == "FINAL"  # the default renders the voxels' trilinear interpolation
    mesh, _, _ = reference_from_vdb(tetvol, vdb, smoke_vdb, obj.matrix_world, tf, tolerance=0.0)
    assert mesh.trilinear_cells > 0
    camera = tetvol.Camera(**camera_arguments(cam, 64, 48))
    expected = tetvol.render(mesh, camera, 64, 48, tf=tf, field="value").rgba
    assert expected[..., 3].max() > 0.5 and (expected[..., 3] > 0.01).mean() > 0.1  # the smoke fills the view
    assert image.shape == (48, 64, 4)
    assert np.abs(image - expected).max() < 1e-5

    assert bpy.ops.tetvol.render_image(filepath=str(tmp_path / "op.exr")) == {"FINISHED"}
    pixels = np.empty(64 * 48 * 4, np.float32)
    bpy.data.images["TetVol Render"].pixels.foreach_get(pixels)
    assert np.abs(pixels.reshape(48, 64, 4)[::-1] - image).max() < 1e-6   # image datablocks are bottom-up
    written = read_image(tmp_path / "op.exr")
    assert np.abs(written - image).max() < 2e-3  # half-float EXR


def test_voxel_qualities_convert_once_each(scene, tetvol, vdb, smoke_vdb, tmp_path, addon):
    """Quality > Voxels: Draft renders the full split's linear picture, Final the same tets with the
    voxels' trilinear interpolation, Coarse (at a tolerance) fewer tets within that tolerance; each
    converts once (the cache keys on it) and renders what tetvol.from_grid makes of the grid."""
    conversion = addon.logic.conversion
    obj = import_volume(smoke_vdb)
    bpy.context.view_layer.update()
    centre = np.mean([obj.matrix_world @ __import__("mathutils").Vector(c) for c in obj.bound_box], axis=0)
    cam = add_camera(scene, tuple(centre + np.array([0.0, -190.0, 20.0])), tuple(centre), lens=45.0)
    set_linear_ramp(scene, (0.2, 0.3, 0.9), (1.0, 0.8, 0.5))
    scene.tetvol.density = 0.4
    scene.tetvol.conversion_tolerance = 0.003
    images, tets = {}, {}
    for quality in ("DRAFT", "FINAL", "COARSE", "DRAFT", "FINAL"):
        scene.tetvol.voxel_quality = quality
        images.setdefault(quality, []).append(render_exr(scene, tmp_path / f"{quality}.exr"))
        wanted = conversion.quality_tolerance(quality, scene.tetvol.conversion_tolerance)
        # The meshes the cache holds for this quality.
        tets[quality] = sum(entry.mesh.num_tets for entries in conversion.CACHE._meshes.values()
                            for entry in entries if entry.coverage.tolerance == wanted)
    probe, low, high = reference_from_vdb(tetvol, vdb, smoke_vdb, obj.matrix_world,
                                          tetvol.TransferFunction([(0, 1, 1, 1, 0), (1, 1, 1, 1, 1)]))
    tf = tetvol.TransferFunction([(low, 0.2, 0.3, 0.9, 0.0), (high, 1.0, 0.8, 0.5, 0.4)])
    camera = tetvol.Camera(**camera_arguments(cam, 64, 48))
    for quality, tolerance in (("DRAFT", None), ("FINAL", 0.0), ("COARSE", 0.003)):
        mesh, _, _ = reference_from_vdb(tetvol, vdb, smoke_vdb, obj.matrix_world, tf, tolerance=tolerance)
        expected = tetvol.render(mesh, camera, 64, 48, tf=tf, field="value").rgba
        assert np.abs(images[quality][0] - expected).max() < 1e-5, quality
        assert tets[quality] == mesh.num_tets, quality
    for quality in ("DRAFT", "FINAL"):
        assert np.array_equal(images[quality][0], images[quality][1])
    assert tets["FINAL"] == tets["DRAFT"] and 0 < tets["COARSE"] < 0.7 * tets["DRAFT"]
    assert 0 < np.abs(images["FINAL"][0] - images["DRAFT"][0]).max() < 0.05
    # What an artist gets, against the data's own truth: the float64 trilinear reference of the grid.
    values, index_to_world = grid_from_vdb(vdb, smoke_vdb, obj.matrix_world)
    reference = reference_module()
    truth = reference.render_trilinear(values, index_to_world, camera.to_json(), 64, 48, tf.points)
    rmse = {q: float(np.sqrt(np.mean((images[q][0] - truth) ** 2))) for q in ("DRAFT", "FINAL", "COARSE")}
    print("F12 RMSE against the trilinear truth:", rmse)
    assert rmse["FINAL"] < 1e-5 and rmse["DRAFT"] > 10 * rmse["FINAL"], rmse


def test_constant_box_closed_form(scene, tetvol, vdb, tmp_path):
    """A constant grid seen by an orthographic camera: alpha = 1 - exp(-k L) with L the box depth
    from padded voxel centre to padded voxel centre, (n + 1) voxels."""
    n, voxel, k = 10, 0.1, 2.0
    path = write_vdb(vdb, tmp_path / "box.vdb", np.full((n, n, n), 0.7, np.float32), voxel_size=voxel)
    import_volume(path)
    centre = (n - 1) * voxel / 2
    add_camera(scene, (centre, centre, 5.0), (centre, centre, 0.0), kind="ORTHO", ortho_scale=0.5)
    set_linear_ramp(scene, (0.5, 0.5, 0.5), (0.5, 0.5, 0.5), opacity=((0.0, 1.0), (1.0, 1.0)))
    scene.tetvol.density = k
    image = render_exr(scene, tmp_path / "box.exr")
    expected_alpha = 1 - math.exp(-k * (n + 1) * voxel)
    assert np.abs(image[..., 3] - expected_alpha).max() < 1e-5
    assert np.abs(image[..., :3] - 0.5 * expected_alpha).max() < 1e-5   # premultiplied colour
    # an opaque film shows the world colour through what the volume lets pass
    scene.render.film_transparent = False
    scene.world = bpy.data.worlds.new("World")
    scene.world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.2, 0.4, 0.6, 1.0)
    scene.world.node_tree.nodes["Background"].inputs["Strength"].default_value = 0.5   # what Cycles would show
    opaque = render_exr(scene, tmp_path / "box_opaque.exr")
    behind = (1 - expected_alpha) * np.array([0.1, 0.2, 0.3])
    assert np.abs(opaque[..., :3] - (0.5 * expected_alpha + behind)).max() < 1e-5
    assert np.all(opaque[..., 3] == 1.0)


def test_curve_points_moved_without_update_render_the_new_curve(scene, vdb, tmp_path):
    """A script that moves the opacity curve's points and renders without mapping.update() gets the
    new curve, also after a render of the old one (the fitted function is cached on the points)."""
    n, voxel, k = 10, 0.1, 2.0
    import_volume(write_vdb(vdb, tmp_path / "box.vdb", np.full((n, n, n), 0.7, np.float32), voxel_size=voxel))
    centre = (n - 1) * voxel / 2
    add_camera(scene, (centre, centre, 5.0), (centre, centre, 0.0), kind="ORTHO", ortho_scale=0.5)
    set_linear_ramp(scene, (0.5, 0.5, 0.5), (0.5, 0.5, 0.5), opacity=((0.0, 1.0), (1.0, 1.0)))
    scene.tetvol.density = k
    scene.tetvol.range_mode = "MANUAL"
    scene.tetvol.range_low, scene.tetvol.range_high = 0.0, 1.0
    full = render_exr(scene, tmp_path / "full.exr")[..., 3].mean()
    for point in scene.tetvol.tf_tree.nodes["Opacity"].mapping.curves[0].points:
        point.location = (point.location[0], 0.5)  # half the opacity everywhere, no update()
    half = render_exr(scene, tmp_path / "half.exr")[..., 3].mean()
    depth = (n + 1) * voxel
    assert abs(full - (1 - math.exp(-k * depth))) < 1e-4
    assert abs(half - (1 - math.exp(-0.5 * k * depth))) < 1e-3, (full, half)


@pytest.mark.parametrize("kind,fit,shift,size", [
    ("PERSP", "AUTO", (0.0, 0.0), (64, 48)), ("PERSP", "AUTO", (0.15, -0.1), (48, 64)),
    ("PERSP", "VERTICAL", (0.1, 0.2), (64, 48)), ("PERSP", "HORIZONTAL", (-0.2, 0.05), (40, 60)),
    ("ORTHO", "AUTO", (0.1, 0.1), (64, 48)), ("ORTHO", "VERTICAL", (0.0, -0.2), (50, 70))])
def test_camera_rays_hit_where_blender_projects(scene, addon, tetvol, kind, fit, shift, size):
    """A point projected by Blender (bpy_extras.object_utils.world_to_camera_view) lies on the tetvol
    ray through that image position, for sensor fits, lens shift and both projections."""
    from bpy_extras.object_utils import world_to_camera_view
    import mathutils
    width, height = size
    scene.render.resolution_x, scene.render.resolution_y = width, height
    cam = add_camera(scene, (1.0, -6.0, 2.0), (0.2, 0.3, 0.1), lens=35.0, kind=kind, ortho_scale=4.0,
                     sensor_fit=fit, shift=shift)
    cam.data.sensor_height = 20.0
    bpy.context.view_layer.update()
    blender_cam = addon.scene_volumes.blender_camera(scene)
    camera = tetvol.Camera(**addon.logic.camera.tetvol_camera_arguments(blender_cam, width, height))
    x0, x1, y0, y1 = camera.window(width, height)
    rng = np.random.default_rng(3)
    for point in rng.uniform(-1.5, 1.5, (20, 3)):
        ndc = world_to_camera_view(scene, cam, mathutils.Vector(point))
        sx = x0 + ndc.x * (x1 - x0)
        sy = y0 + ndc.y * (y1 - y0)
        offset = sx * camera.right + sy * camera.true_up
        if kind == "PERSP":
            direction = camera.forward + offset
            to_point = point - camera.eye
            miss = np.linalg.norm(np.cross(direction / np.linalg.norm(direction), to_point))
        else:
            origin = camera.eye + offset
            to_point = point - origin
            miss = np.linalg.norm(np.cross(camera.forward, to_point))
        assert miss < 1e-5 * max(1.0, np.linalg.norm(to_point)), (point, miss)


def test_depth_is_along_the_camera_axis(scene, addon, tetvol, vdb, tmp_path):
    """An isosurface that is a plane z = const facing the camera: the depth of every pixel is the
    plane's distance along the camera axis, not along the ray."""
    n, voxel = 12, 0.1
    z = np.arange(n) * voxel
    # Falls with height, so that the drop to the zero background above the top face crosses no isovalue.
    values = (2.1 - np.broadcast_to(z[None, None, :], (n, n, n))).astype(np.float32)
    path = write_vdb(vdb, tmp_path / "ramp.vdb", values, voxel_size=voxel)
    import_volume(path)
    centre = (n - 1) * voxel / 2
    add_camera(scene, (centre, centre, 4.0), (centre, centre, 0.0), lens=200.0)
    item = scene.tetvol.isosurfaces.add()
    item.value = 2.1 - 0.55
    scene.tetvol.density = 0.0
    width, height = 64, 48
    prepared = addon.frame.prepare(bpy.context.evaluated_depsgraph_get(), scene, width, height)
    rgba, depth, _, _ = addon.frame.render(prepared)
    hit = np.isfinite(depth)
    assert hit.mean() > 0.5
    assert np.abs(depth[hit] - (4.0 - 0.55)).max() < 1e-4
    assert np.all(rgba[hit][:, 3] > 0.99)


def test_sun_lights_light_the_volume_whatever_their_camera_visibility(scene, vdb, tmp_path):
    """A Sun light as Blender makes it (not visible to the camera) shades isosurfaces in Sun mode: one
    grazing the surface leaves it dark where the headlight (what Sun mode falls back to without
    suns) lights it."""
    n, voxel = 12, 0.1
    x = np.arange(n) * voxel
    values = np.broadcast_to(x[:, None, None], (n, n, n)).astype(np.float32)  # rises along x
    import_volume(write_vdb(vdb, tmp_path / "ramp.vdb", values, voxel_size=voxel))
    centre = (n - 1) * voxel / 2
    add_camera(scene, (centre - 4.0, centre, centre), (centre, centre, centre), lens=120.0)
    item = scene.tetvol.isosurfaces.add()
    item.value = 0.5
    scene.tetvol.density = 0.0
    scene.tetvol.ambient = 0.0
    headlight = render_exr(scene, tmp_path / "head.exr")
    light = bpy.data.lights.new("Sun", "SUN")
    sun = bpy.data.objects.new("Sun", light)
    scene.collection.objects.link(sun)
    sun.rotation_euler = (math.radians(90.0), 0.0, 0.0)  # shining along +y, across the surface x = 0.5
    sun.visible_camera = False
    scene.tetvol.light_mode = "SUN"
    bpy.context.view_layer.update()
    lit = render_exr(scene, tmp_path / "sun.exr")
    # The middle of the image sees the plane face on (the box's sides, where the field falls to the
    # zero background, are surfaces too, and the sun lights those).
    h, w = headlight.shape[:2]
    middle = (slice(h // 2 - 4, h // 2 + 4), slice(w // 2 - 4, w // 2 + 4))
    assert np.all(headlight[middle][..., 3] > 0.99) and headlight[middle][..., :3].mean() > 0.3
    assert lit[middle][..., :3].mean() < 0.1 * headlight[middle][..., :3].mean()
    assert np.abs(lit - headlight).max() > 0.5


def test_vdb_sequence_advances_with_the_frame(scene, vdb, tmp_path):
    values = (0.2, 0.6, 1.0)
    for frame, value in enumerate(values, start=1):
        write_vdb(vdb, tmp_path / f"seq_{frame:04d}.vdb", np.full((8, 8, 8), value, np.float32), voxel_size=0.1)
    bpy.ops.object.volume_import(filepath=str(tmp_path / "seq_0001.vdb"), directory=str(tmp_path),
                                 files=[{"name": f"seq_{f:04d}.vdb"} for f in (1, 2, 3)],
                                 use_sequence_detection=True)
    obj = bpy.context.active_object
    assert obj.data.is_sequence
    add_camera(scene, (0.35, 0.35, 3.0), (0.35, 0.35, 0.0), kind="ORTHO", ortho_scale=0.4)
    s = scene.tetvol
    s.range_mode, s.range_low, s.range_high = "MANUAL", 0.0, 1.0
    s.density = 3.0
    scene.frame_start, scene.frame_end = 1, 3
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.image_settings.color_depth = "32"
    scene.render.filepath = str(tmp_path / "anim_####")
    assert bpy.ops.render.render(animation=True) == {"FINISHED"}
    alphas = [float(read_image(tmp_path / f"anim_{f:04d}.exr")[..., 3].mean()) for f in (1, 2, 3)]
    # The default opacity curve is the diagonal, so extinction = 3 * value; the ray crosses 7 voxel
    # spacings of constant value and, at each end, one spacing where it falls linearly to the zero
    # background of the padding (half the extinction on average): 8 spacings of 0.1 in all.
    expected = [1 - math.exp(-3.0 * v * 0.8) for v in values]
    assert np.allclose(alphas, expected, atol=2e-3), (alphas, expected)


def test_imported_tet_mesh_renders_like_tetvol(scene, tetvol, tmp_path):
    """post.vtk imported as an object (boundary surface in the viewport), moved, and rendered by the
    engine: the same pixels as tetvol.render on the file's mesh with the object's transform applied."""
    from conftest import shared_data_dir
    path = shared_data_dir() / "post.vtk"
    if not path.is_file():
        pytest.skip(f"shared data not found at {path}")
    assert bpy.ops.tetvol.import_mesh(filepath=str(path), field="Pressure") == {"FINISHED"}
    obj = bpy.context.scene.objects["post"]
    assert len(obj.data.polygons) > 0 and obj.tetvol.field == "Pressure"
    obj.location = (1.0, 2.0, -0.5)
    bpy.context.view_layer.update()
    source = tetvol.load(str(path))
    points = np.asarray(source.points) + np.array([1.0, 2.0, -0.5])
    values = np.asarray(source.point_data["Pressure"])
    lo, hi = float(values.min()), float(values.max())
    centre = points.mean(axis=0)
    cam = add_camera(scene, tuple(centre + np.array([0.0, -12.0, 4.0])), tuple(centre), lens=40.0)
    set_linear_ramp(scene, (0.1, 0.4, 0.9), (1.0, 0.5, 0.1))
    scene.tetvol.density = 0.8
    image = render_exr(scene, tmp_path / "post.exr")
    mesh = tetvol.TetMesh(points, source.tets, {"value": values})
    tf = tetvol.TransferFunction([(lo, 0.1, 0.4, 0.9, 0.0), (hi, 1.0, 0.5, 0.1, 0.8)])
    expected = tetvol.render(mesh, tetvol.Camera(**camera_arguments(cam, 64, 48)), 64, 48, tf=tf).rgba
    assert (expected[..., 3] > 0.05).mean() > 0.05
    assert np.abs(image - expected).max() < 1e-5


def test_imported_plot3d_grid_finds_its_solution_and_renders_a_derived_field(scene, tetvol, tmp_path):
    """Blunt Fin's grid imported alone: the solution beside it (bluntfinq.bin for bluntfinxyz.bin) is
    found, a derived field renders, and the pixels match tetvol.render on the same files."""
    from conftest import shared_data_dir
    grid, solution = shared_data_dir() / "bluntfinxyz.bin", shared_data_dir() / "bluntfinq.bin"
    if not grid.is_file():
        pytest.skip(f"shared data not found at {grid}")
    assert bpy.ops.tetvol.import_mesh(filepath=str(grid), field="mach_number") == {"FINISHED"}
    obj = bpy.context.scene.objects["bluntfinxyz"]
    assert obj.tetvol.solution_path == str(solution) and obj.tetvol.field == "mach_number"
    source = tetvol.load(grid, q=solution)
    values = np.asarray(source.point_data["mach_number"])
    centre = 0.5 * (source.points.min(axis=0) + source.points.max(axis=0))
    cam = add_camera(scene, tuple(centre + np.array([0.0, -30.0, 12.0])), tuple(centre), lens=40.0)
    set_linear_ramp(scene, (0.1, 0.4, 0.9), (1.0, 0.5, 0.1))
    scene.tetvol.density = 0.3
    image = render_exr(scene, tmp_path / "fin.exr")
    lo, hi = float(values.min()), float(values.max())
    tf = tetvol.TransferFunction([(lo, 0.1, 0.4, 0.9, 0.0), (hi, 1.0, 0.5, 0.1, 0.3)])
    mesh = tetvol.TetMesh(source.points, source.tets, {"value": values})
    expected = tetvol.render(mesh, tetvol.Camera(**camera_arguments(cam, 64, 48)), 64, 48, tf=tf).rgba
    assert (expected[..., 3] > 0.05).mean() > 0.05
    assert np.abs(image - expected).max() < 1e-5


def test_imported_series_follows_the_frame(scene, tetvol, tmp_path):
    """Numbered mesh files imported as a time series: each frame renders its own step (held past the
    last), and a cell field renders per cell."""
    points = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float)
    tets = np.array([[0, 1, 3, 7], [0, 3, 2, 7], [0, 2, 6, 7], [0, 6, 4, 7], [0, 4, 5, 7], [0, 5, 1, 7]])
    levels = (0.2, 0.6, 1.0)
    for step, level in enumerate(levels, start=1):
        mesh = tetvol.TetMesh(points, tets, cell_data={"c": np.full(6, level)})
        tetvol.save(mesh, tmp_path / f"cube_{step:04d}.npz")
    assert bpy.ops.tetvol.import_mesh(filepath=str(tmp_path / "cube_0001.npz")) == {"FINISHED"}
    obj = bpy.context.scene.objects["cube_0001"]
    assert obj.tetvol.sequence and obj.tetvol.field == "c"
    add_camera(scene, (0.5, -4.0, 0.5), (0.5, 0.5, 0.5), lens=50.0)
    set_linear_ramp(scene, (1.0, 1.0, 1.0), (1.0, 1.0, 1.0))
    scene.tetvol.range_mode = "MANUAL"
    scene.tetvol.range_low, scene.tetvol.range_high = 0.0, 1.0
    scene.tetvol.density = 2.0
    alphas = []
    for frame in (1, 2, 3, 5):
        scene.frame_set(frame)
        image = render_exr(scene, tmp_path / f"f{frame}.exr")
        h, w = image.shape[:2]
        alphas.append(float(image[h // 2 - 1:h // 2 + 1, w // 2 - 1:w // 2 + 1, 3].mean()))  # rays nearly along y
    # One unit of depth through the cube's middle, extinction 2 * level: alpha = 1 - exp(-2 level).
    expected = [1 - np.exp(-2.0 * level) for level in levels + (levels[-1],)]
    assert np.allclose(alphas, expected, atol=2e-3), (alphas, expected)


def test_a_series_of_several_parts_per_step_is_refused_in_one_line(scene, tetvol, tmp_path):
    """A .pvd whose steps have several parts (a parallel run's pieces) loads joined in tetvol, but the
    add-on draws one file per step: the import says so, naming the step and the way around."""
    points = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float)
    for part in (0, 1):
        tetvol.save(tetvol.TetMesh(points + part, np.array([[0, 1, 2, 3]]), {"v": np.arange(4.0)}),
                    tmp_path / f"piece_{part}.npz")
    (tmp_path / "run.pvd").write_text('<VTKFile type="Collection"><Collection>'
                                      '<DataSet timestep="0" part="0" file="piece_0.npz"/>'
                                      '<DataSet timestep="0" part="1" file="piece_1.npz"/></Collection></VTKFile>')
    assert tetvol.load_series(tmp_path / "run.pvd")[0].num_tets == 2
    with pytest.raises(RuntimeError, match="step 0 has 2 parts"):
        bpy.ops.tetvol.import_mesh(filepath=str(tmp_path / "run.pvd"))


def test_engine_result_has_a_depth_pass(scene, addon, vdb, tmp_path, monkeypatch):
    """With the view layer's Z pass on, Blender gives the engine's results a Depth pass, and the
    engine fills it with the camera-axis depth (1e10 where no surface is hit)."""
    n, voxel = 12, 0.1
    values = (2.1 - np.broadcast_to(np.arange(n)[None, None, :] * voxel, (n, n, n))).astype(np.float32)
    import_volume(write_vdb(vdb, tmp_path / "ramp.vdb", values, voxel_size=voxel))
    centre = (n - 1) * voxel / 2
    add_camera(scene, (centre, centre, 4.0), (centre, centre, 0.0), lens=200.0)
    scene.tetvol.isosurfaces.add().value = 2.1 - 0.55
    scene.view_layers[0].use_pass_z = True
    seen = []
    write = addon.engine.TETVOL_RenderEngine._write

    def recording_write(self, x, y, w, h, rgba, depth, layer_name):
        result = self.begin_result(x, y, w, h, layer=layer_name)
        seen.append(([p.name for p in result.layers[0].passes], depth.copy()))
        self.end_result(result, cancel=True)
        return write(self, x, y, w, h, rgba, depth, layer_name)

    monkeypatch.setattr(addon.engine.TETVOL_RenderEngine, "_write", recording_write)
    render_exr(scene, tmp_path / "depth.exr")
    assert seen and all("Depth" in names for names, _ in seen)
    depths = np.concatenate([d.ravel() for _, d in seen])
    assert np.abs(depths - (4.0 - 0.55)).max() < 1e-4


def test_resolution_percentage_and_image_editor(scene, addon, vdb, tmp_path):
    import_volume(write_vdb(vdb, tmp_path / "box.vdb", np.full((6, 6, 6), 0.5, np.float32)))
    add_camera(scene, (0.25, -4.0, 0.25), (0.25, 0.25, 0.25))
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = 200, 100, 25
    area = bpy.context.window.screen.areas[0]
    area.type = "IMAGE_EDITOR"
    assert bpy.ops.tetvol.render_image() == {"FINISHED"}
    image = bpy.data.images["TetVol Render"]
    assert tuple(image.size) == (50, 25) and image.is_float
    assert area.spaces.active.image == image
    assert render_exr(scene, tmp_path / "small.exr").shape == (25, 50, 4)


def test_level_set_renders_its_zero_surface(scene, vdb, tmp_path):
    """A level-set grid with no isosurface set shows its zero isosurface: a sphere's disc, opaque."""
    sphere = vdb.createLevelSetSphere(radius=0.5, center=(0.0, 0.0, 0.0), voxelSize=0.05, halfWidth=3.0)
    sphere.name = "surface"
    vdb.write(str(tmp_path / "sphere.vdb"), grids=[sphere])
    del sphere
    import_volume(tmp_path / "sphere.vdb")
    add_camera(scene, (0.0, 0.0, 5.0), (0.0, 0.0, 0.0), kind="ORTHO", ortho_scale=1.6)
    image = render_exr(scene, tmp_path / "sphere.exr")
    h, w = image.shape[:2]
    y, x = np.mgrid[0:h, 0:w]
    # pixel centres in world units: the view is 1.6 wide
    radius = np.hypot((x + 0.5 - w / 2) * 1.6 / w, (y + 0.5 - h / 2) * 1.6 / w)
    assert np.all(image[..., 3][radius < 0.45] > 0.99)
    assert np.all(image[..., 3][radius > 0.55] == 0.0)


def test_geometry_nodes_volume_is_rendered(scene, tmp_path):
    """A Volume object whose grid exists only in memory (a Geometry Nodes Volume Cube) is rendered
    from the evaluated data; its constant density 1 inside a 1-unit cube gives a closed form."""
    tree = bpy.data.node_groups.new("VolCube", "GeometryNodeTree")
    tree.interface.new_socket("Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    tree.interface.new_socket("Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    cube = tree.nodes.new("GeometryNodeVolumeCube")
    cube.inputs["Density"].default_value = 1.0
    for axis in "XYZ":
        cube.inputs[f"Resolution {axis}"].default_value = 16
    cube.inputs["Min"].default_value = (-0.5, -0.5, -0.5)
    cube.inputs["Max"].default_value = (0.5, 0.5, 0.5)
    tree.links.new(cube.outputs[0], tree.nodes.new("NodeGroupOutput").inputs[0])
    obj = bpy.data.objects.new("GN Volume", bpy.data.volumes.new("GN Volume"))
    scene.collection.objects.link(obj)
    obj.modifiers.new("GN", "NODES").node_group = tree
    add_camera(scene, (0.0, 0.0, 4.0), (0.0, 0.0, 0.0), kind="ORTHO", ortho_scale=0.4)
    s = scene.tetvol
    s.range_mode, s.range_low, s.range_high, s.density = "MANUAL", 0.0, 1.0, 1.0
    image = render_exr(scene, tmp_path / "gn.exr")
    # Over the cube's 16 voxel centres, 15 spacings of 1/15 at density 1, plus one spacing at each end
    # falling linearly to the zero padding: 16 spacings in all, extinction = density (diagonal curve).
    spacing = 1.0 / 15
    expected = 1 - math.exp(-16 * spacing)
    assert np.abs(image[..., 3] - expected).max() < 1e-3, (image[..., 3].min(), image[..., 3].max(), expected)


def smoke_box(vdb, tmp_path, n=10):
    x = np.linspace(-1, 1, n)
    values = np.exp(-(x[:, None, None] ** 2 + x[None, :, None] ** 2 + x[None, None, :] ** 2) * 2).astype(np.float32)
    return import_volume(write_vdb(vdb, tmp_path / "blob.vdb", values, voxel_size=0.1))


def test_render_border_matches_the_same_pixels_of_the_full_frame(scene, vdb, tmp_path):
    smoke_box(vdb, tmp_path)
    add_camera(scene, (0.45, -3.0, 0.6), (0.45, 0.45, 0.45), lens=40.0)
    scene.tetvol.density = 3.0
    full = render_exr(scene, tmp_path / "full.exr")
    scene.render.use_border = True
    scene.render.border_min_x, scene.render.border_max_x = 0.25, 0.755
    scene.render.border_min_y, scene.render.border_max_y = 0.1, 0.5
    for crop in (True, False):
        scene.render.use_crop_to_border = crop
        part = render_exr(scene, tmp_path / f"border_{crop}.exr")
        if crop:   # 64 x 48: columns 16..48, rows from the bottom 4..24, i.e. top-down rows 24..44
            assert part.shape == (20, 32, 4)
            assert np.abs(part - full[24:44, 16:48]).max() < 1e-5
        else:      # the full frame, empty outside the border
            assert part.shape == full.shape
            assert np.abs(part[24:44, 16:48] - full[24:44, 16:48]).max() < 1e-5
            outside = part.copy()
            outside[24:44, 16:48] = 0
            assert outside.max() == 0.0
    assert full[24:44, 16:48, 3].max() > 0.1


def test_animated_camera_renders_from_the_evaluated_position(scene, vdb, tmp_path):
    smoke_box(vdb, tmp_path)
    cam = add_camera(scene, (0.45, -3.0, 0.45), (0.45, 0.45, 0.45), kind="ORTHO", ortho_scale=2.0)
    scene.tetvol.density = 3.0
    for frame, x in ((1, 0.45), (2, 1.05)):
        cam.location.x = x
        cam.keyframe_insert("location", frame=frame)
    scene.frame_start, scene.frame_end = 1, 2
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.image_settings.color_depth = "32"
    scene.render.filepath = str(tmp_path / "cam_####")
    assert bpy.ops.render.render(animation=True) == {"FINISHED"}
    first, second = (read_image(tmp_path / f"cam_{f:04d}.exr")[..., 3] for f in (1, 2))
    columns = lambda a: np.average(np.arange(a.shape[1]), weights=a.sum(axis=0))
    # the camera moved 0.6 to the right over a 2-unit-wide view of 64 columns: the blob moves left ~19 px
    assert columns(first) - columns(second) == pytest.approx(0.6 / 2.0 * 64, abs=1.5)


def test_render_without_a_transfer_function_tree_writes_no_data(addon, vdb, tmp_path):
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    scene.render.engine = "TETVOL"
    scene.render.resolution_x, scene.render.resolution_y = 32, 24
    smoke_box(vdb, tmp_path)
    add_camera(scene, (0.45, -3.0, 0.45), (0.45, 0.45, 0.45))
    groups = len(bpy.data.node_groups)
    image = render_exr(scene, tmp_path / "default.exr")
    assert len(bpy.data.node_groups) == groups and scene.tetvol.tf_tree is None
    assert image[..., 3].max() > 0.01   # the default ramp and diagonal curve


def test_unexpected_error_is_reported_not_an_empty_success(scene, addon, vdb, tmp_path, monkeypatch):
    smoke_box(vdb, tmp_path)
    add_camera(scene, (0.45, -3.0, 0.45), (0.45, 0.45, 0.45))

    def broken(*args, **kwargs):
        raise ZeroDivisionError("simulated bug")

    monkeypatch.setattr(addon.frame, "render", broken)
    scene.render.filepath = str(tmp_path / "never.png")
    with pytest.raises(RuntimeError, match="internal error.*simulated bug"):
        bpy.ops.render.render(write_still=True)
    assert not (tmp_path / "never.png").exists()


def test_instances_share_one_conversion_and_hidden_objects_stay_out(scene, addon, vdb, tmp_path):
    obj = smoke_box(vdb, tmp_path)
    collection = bpy.data.collections.new("Blob")
    collection.objects.link(obj)
    scene.collection.objects.unlink(obj)
    for offset in (0.0, 3.0):
        empty = bpy.data.objects.new(f"Instance {offset}", None)
        empty.instance_type, empty.instance_collection = "COLLECTION", collection
        empty.location.x = offset
        scene.collection.objects.link(empty)
    add_camera(scene, (1.95, -8.0, 0.45), (1.95, 0.45, 0.45), lens=35.0)
    render_exr(scene, tmp_path / "a.exr")
    assert "converted" in addon.frame.LAST_STATS[scene.name]
    assert len(addon.logic.conversion.CACHE) == 1   # both instances show one conversion
    # The stats: one readable row for both, their voxels counted once (as many as one instance shows).
    prepared = addon.frame.prepare(bpy.context.evaluated_depsgraph_get(), scene, 16, 12)
    (label, instances, cached, seconds, tets), = prepared.stats["objects"]
    assert (label, instances, tets) == ("object 'blob'", 2, prepared.stats["tets"])
    summary = addon.frame.summary(prepared.stats)
    assert summary.startswith("'blob': cached (") and "2 instances)" in summary and "(instance" not in summary
    bpy.data.objects["Instance 3.0"].hide_render = True
    one = addon.frame.prepare(bpy.context.evaluated_depsgraph_get(), scene, 16, 12).stats
    assert one["voxels"] == prepared.stats["voxels"] > 0 and one["objects"][0][1] == 1
    bpy.data.objects["Instance 3.0"].hide_render = False
    render_exr(scene, tmp_path / "b.exr")
    assert "conversion cached" in addon.frame.LAST_STATS[scene.name]
    # hidden from renders: the Render to Image operator (viewport depsgraph) leaves it out too
    for name in ("Instance 0.0", "Instance 3.0"):
        bpy.data.objects[name].hide_render = True
    with pytest.raises(RuntimeError, match="nothing to render"):
        bpy.ops.tetvol.render_image()


def test_volume_duplicated_in_place_is_twice_as_dense(scene, addon, vdb, tmp_path):
    """A volume and its duplicate in one place are one medium of doubled extinction (no face-sharing
    error, no seams): the image of the single volume with the extinction scale doubled. A linked
    duplicate and a full copy (its own Volume datablock, the same file) convert nothing new."""
    obj = smoke_box(vdb, tmp_path)
    add_camera(scene, (0.45, -3.0, 0.6), (0.45, 0.45, 0.45), lens=40.0)
    scene.tetvol.density = 2.0
    single = render_exr(scene, tmp_path / "single.exr")
    scene.tetvol.density = 1.0
    for linked in (True, False):
        copy = obj.copy()
        if not linked:
            copy.data = obj.data.copy()
        scene.collection.objects.link(copy)
        bpy.context.view_layer.update()
        double = render_exr(scene, tmp_path / f"double_{linked}.exr")
        assert single[..., 3].max() > 0.3
        assert np.abs(double - single).max() < 1e-5
        assert len(addon.logic.conversion.CACHE) == 1
        stats = addon.frame.LAST_STATS[scene.name]
        # one row for the conversion both show, with their number
        assert stats.count("': cached") == 1 and "2 instances" in stats and "converted in" not in stats
        scene.collection.objects.unlink(copy)


def test_moving_or_animating_a_volume_converts_nothing(scene, addon, vdb, tmp_path):
    obj = smoke_box(vdb, tmp_path)
    add_camera(scene, (0.45, -6.0, 0.6), (0.45, 0.45, 0.45), lens=35.0)
    render_exr(scene, tmp_path / "a.exr")
    assert "converted in" in addon.frame.LAST_STATS[scene.name]
    obj.location = (0.3, 0.2, -0.1)
    obj.rotation_euler = (0.2, 0.0, 0.5)
    obj.scale = (1.5, 1.0, 0.8)
    bpy.context.view_layer.update()
    moved = render_exr(scene, tmp_path / "b.exr")
    assert "converted in" not in addon.frame.LAST_STATS[scene.name]
    assert moved[..., 3].max() > 0.2
    obj.location = (-0.5, 0.0, 0.0)
    obj.keyframe_insert("location", frame=1)
    obj.location = (0.8, 0.0, 0.3)
    obj.keyframe_insert("location", frame=3)
    images = []
    for frame_number in (1, 2, 3):
        scene.frame_set(frame_number)
        images.append(render_exr(scene, tmp_path / f"frame_{frame_number}.exr"))
        assert "converted in" not in addon.frame.LAST_STATS[scene.name]
    assert len(addon.logic.conversion.CACHE) == 1
    assert np.abs(images[0] - images[2]).max() > 0.05   # it did move


def _sphere_level_set(vdb, tmp_path, radius=0.5, voxel=0.05):
    sphere = vdb.createLevelSetSphere(radius=radius, center=(0.0, 0.0, 0.0), voxelSize=voxel, halfWidth=3.0)
    sphere.name = "surface"
    vdb.write(str(tmp_path / "sphere.vdb"), grids=[sphere])
    del sphere
    return tmp_path / "sphere.vdb"


@pytest.mark.parametrize("seed", range(5))
def test_level_set_with_isosurfaces_shows_only_the_surfaces(scene, addon, vdb, tmp_path, seed):
    """A level set's values are distances: with an isosurface set it shows that surface (a disc of
    radius r + isovalue), with no fog over the narrow band and no more tets than its surfaces need;
    random spheres, voxel sizes and isovalues within the band."""
    rng = np.random.default_rng(seed)
    sphere_radius, voxel = rng.uniform(0.35, 0.5), rng.uniform(0.04, 0.06)
    isovalue = 0.0 if seed == 0 else rng.uniform(-1.5, 1.5) * voxel
    import_volume(_sphere_level_set(vdb, tmp_path, sphere_radius, voxel))
    add_camera(scene, (0.0, 0.0, 5.0), (0.0, 0.0, 0.0), kind="ORTHO", ortho_scale=1.6)
    scene.tetvol.voxel_quality = "DRAFT"  # tets counted on the full split, cell by cell
    depsgraph = bpy.context.evaluated_depsgraph_get()
    surface_only = addon.frame.prepare(depsgraph, scene, 64, 48).stats["tets"]
    item = scene.tetvol.isosurfaces.add()
    item.value = isovalue
    prepared = addon.frame.prepare(depsgraph, scene, 64, 48)
    assert prepared.stats["tf_points"] == 0
    assert prepared.stats["tets"] < 2 * surface_only, (prepared.stats["tets"], surface_only)
    image = render_exr(scene, tmp_path / "sphere.exr")
    h, w = image.shape[:2]
    y, x = np.mgrid[0:h, 0:w]
    radius = np.hypot((x + 0.5 - w / 2) * 1.6 / w, (y + 0.5 - h / 2) * 1.6 / w)
    edge, margin = sphere_radius + isovalue, max(0.05, voxel)
    assert np.all(image[..., 3][radius < edge - margin] > 0.99)
    assert np.all(image[..., 3][radius > edge + margin] == 0.0)   # the band reaches 3 voxels out: fog would show


def test_level_set_beside_a_fog_volume(scene, addon, vdb, tmp_path):
    """A fog volume keeps its transfer function (its range alone sets the ramp's) while a level set in
    the same scene shows its zero surface."""
    import_volume(_sphere_level_set(vdb, tmp_path))
    import_volume(write_vdb(vdb, tmp_path / "fog.vdb", np.full((6, 6, 6), 2.0, np.float32), voxel_size=0.1),
                  location=(2.0, 0.0, 0.0))
    add_camera(scene, (1.0, 0.0, 6.0), (1.0, 0.0, 0.0), kind="ORTHO", ortho_scale=4.0)
    prepared = addon.frame.prepare(bpy.context.evaluated_depsgraph_get(), scene, 64, 48)
    assert prepared.stats["range"] == (0.0, 2.0)     # the fog's padding (0) to its density; no distances
    assert prepared.stats["tf_points"] > 0 and len(prepared.scene) == 2


def test_isosurface_added_before_any_render_lands_in_the_middle_of_the_data(scene, vdb, tmp_path):
    rng = np.random.default_rng(3)
    for _ in range(3):
        bpy.ops.wm.read_homefile(use_empty=True)
        scene = bpy.context.scene
        scene.render.engine = "TETVOL"
        low, high = sorted(rng.uniform(-50.0, 50.0, 2))
        values = rng.uniform(low, high, (5, 5, 5)).astype(np.float32)
        values.flat[0], values.flat[1] = low, high    # the padding's background 0 may widen it
        obj = import_volume(write_vdb(vdb, tmp_path / "data.vdb", values))
        assert bpy.ops.tetvol.isosurface_add() == {"FINISHED"}
        lo, hi = min(float(np.float32(low)), 0.0), max(float(np.float32(high)), 0.0)
        assert scene.tetvol.isosurfaces[-1].value == pytest.approx(0.5 * (lo + hi), rel=1e-5, abs=1e-4)
        bpy.data.objects.remove(obj)


def test_world_colour_from_nodes_it_cannot_evaluate_is_named(scene, addon, vdb, tmp_path):
    """A world whose Background colour comes from a texture renders the world's Color behind the
    volume, and the render says so."""
    import_volume(write_vdb(vdb, tmp_path / "box.vdb", np.full((6, 6, 6), 0.5, np.float32)))
    add_camera(scene, (0.25, -4.0, 0.25), (0.25, 0.25, 0.25))
    scene.render.film_transparent = False
    world = bpy.data.worlds.new("Sky World")
    scene.world = world
    world.color = (0.2, 0.3, 0.4)
    tree = world.node_tree
    background = tree.nodes["Background"]
    rng = np.random.default_rng(2)
    for _ in range(4):
        colour, strength = rng.uniform(0.0, 1.0, 3), float(rng.uniform(0.0, 5.0))
        background.inputs["Strength"].default_value = strength
        background.inputs["Color"].default_value = (*colour, 1.0)
        prepared = addon.frame.prepare(bpy.context.evaluated_depsgraph_get(), scene, 32, 24)
        assert prepared.background == pytest.approx(tuple(colour * strength), rel=1e-6)
        assert not prepared.stats["warnings"]
    tree.links.new(tree.nodes.new("ShaderNodeTexNoise").outputs["Color"], background.inputs["Color"])
    prepared = addon.frame.prepare(bpy.context.evaluated_depsgraph_get(), scene, 32, 24)
    assert prepared.background == pytest.approx((0.2, 0.3, 0.4))
    assert any("Sky World" in w and "Color" in w for w in prepared.stats["warnings"]), prepared.stats["warnings"]
    image = render_exr(scene, tmp_path / "sky.exr")
    assert np.abs(image[0, 0, :3] - (0.2, 0.3, 0.4)).max() < 1e-3 and image[0, 0, 3] == 1.0


def test_conversion_progress_runs_to_the_end(scene, addon, vdb, tmp_path):
    """Progress rises to 1 through the whole conversion, render geometry included: no long silence
    after the last report."""
    import time
    n = 96
    x = np.linspace(-1.0, 1.0, n)
    field = np.exp(-3.0 * (x[:, None, None] ** 2 + x[None, :, None] ** 2 + x[None, None, :] ** 2))
    import_volume(write_vdb(vdb, tmp_path / "blob.vdb", field.astype(np.float32), voxel_size=0.05))
    add_camera(scene, (0.0, -8.0, 0.0), (0.0, 0.0, 0.0))
    reports = []
    start = time.perf_counter()
    addon.frame.prepare(bpy.context.evaluated_depsgraph_get(), scene, 32, 24,
                        progress=lambda f: reports.append((time.perf_counter() - start, f)))
    total = time.perf_counter() - start
    fractions = [f for _, f in reports]
    assert fractions == sorted(fractions) and fractions[-1] == pytest.approx(1.0)
    assert sum(f > 0.6 for f in fractions) >= 4    # the render geometry reports its stages too
    assert total - reports[-1][0] < 0.1 * total + 0.05, (total, reports[-3:])


def test_range_from_data_reads_imported_meshes_and_leaves_level_sets_out(scene, tetvol, vdb, tmp_path):
    """Range from Data sets the range an automatic frame maps: an imported mesh's field counts (it
    used to say there was no volume), a level set's distances beside it do not."""
    rng = np.random.default_rng(5)
    points = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float)
    tets = np.array([[0, 1, 3, 7], [0, 3, 2, 7], [0, 2, 6, 7], [0, 6, 4, 7], [0, 4, 5, 7], [0, 5, 1, 7]])
    values = rng.uniform(3.0, 9.0, 8)
    tetvol.save(tetvol.TetMesh(points, tets, {"p": values}), tmp_path / "cube.npz")
    assert bpy.ops.tetvol.import_mesh(filepath=str(tmp_path / "cube.npz")) == {"FINISHED"}
    import_volume(_sphere_level_set(vdb, tmp_path), location=(3.0, 0.0, 0.0))
    assert bpy.ops.tetvol.range_from_data() == {"FINISHED"}
    s = scene.tetvol
    assert s.range_mode == "MANUAL"
    assert (s.range_low, s.range_high) == pytest.approx((values.min(), values.max()), rel=1e-6)


def test_emission_grid_glows_where_the_flame_is(scene, addon, vdb, tmp_path):
    """A density + flame VDB: with flame as the emission grid (colour mode) the half holding flame
    glows red and the other half is as without emission; both grids share one conversion."""
    obj = import_volume(write_fire_vdb(vdb, tmp_path / "fire.vdb"))
    add_camera(scene, (0.35, -5.0, 0.35), (0.35, 0.35, 0.35), kind="ORTHO", ortho_scale=1.2)
    set_linear_ramp(scene, (0.5, 0.5, 0.5), (0.5, 0.5, 0.5))
    s = scene.tetvol
    s.range_mode, s.range_low, s.range_high, s.density = "MANUAL", 0.0, 1.0, 1.0
    plain = render_exr(scene, tmp_path / "plain.exr")
    settings = obj.data.tetvol
    settings.emission_grid, settings.emission_mode = "flame", "COLOR"
    settings.emission_color, settings.emission_strength = (1.0, 0.0, 0.0), 3.0
    fire = render_exr(scene, tmp_path / "fire.exr")
    h, w = fire.shape[:2]
    # Columns through the flame half (x >= 0.4 in the world; the view spans x in [-0.25, 0.95]).
    x = -0.25 + (np.arange(w) + 0.5) * 1.2 / w
    rows = slice(h // 2 - 2, h // 2 + 2)
    lit, dark = (x > 0.5) & (x < 0.68), (x > 0.0) & (x < 0.25)   # the grid spans x in [0, 0.7]
    extra = fire[rows][..., 0] - plain[rows][..., 0]
    assert extra[:, lit].min() > 0.2
    assert np.abs(extra[:, dark]).max() < 1e-3
    assert np.abs(fire[..., 1:] - plain[..., 1:]).max() < 1e-3   # red light only; absorption unchanged
    prepared = addon.frame.prepare(bpy.context.evaluated_depsgraph_get(), scene, 32, 24)
    assert len(prepared.scene.volumes) == 1 and "emission" in prepared.scene.volumes[0].mesh.point_data


def test_emission_settings_survive_save_and_reload(scene, vdb, tmp_path):
    obj = import_volume(write_fire_vdb(vdb, tmp_path / "fire.vdb"))
    s = obj.data.tetvol
    s.emission_grid, s.emission_mode, s.blackbody_intensity, s.temperature = "flame", "BLACKBODY", 0.7, 1800.0
    s.blackbody_tint = (1.0, 0.8, 0.6)
    path = str(tmp_path / "fire.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.wm.open_mainfile(filepath=path)
    name = "fire"   # the imported object is named after its file
    t = bpy.data.objects[name].data.tetvol
    assert (t.emission_grid, t.emission_mode) == ("flame", "BLACKBODY")
    assert t.blackbody_intensity == pytest.approx(0.7) and t.temperature == pytest.approx(1800.0)
    assert tuple(t.blackbody_tint) == pytest.approx((1.0, 0.8, 0.6))


def test_missing_emission_grid_names_the_grids_the_volume_has(scene, vdb, tmp_path):
    obj = import_volume(write_fire_vdb(vdb, tmp_path / "fire.vdb"))
    add_camera(scene, (0.35, -5.0, 0.35), (0.35, 0.35, 0.35))
    obj.data.tetvol.emission_grid = "temperature"
    scene.render.filepath = str(tmp_path / "never.png")
    with pytest.raises(RuntimeError) as info:
        bpy.ops.render.render(write_still=True)
    message = str(info.value)
    assert "emission grid 'temperature'" in message and "density (float)" in message and "flame (float)" in message


def test_emission_ramp_colours_the_flame(scene, addon, vdb, tmp_path):
    """Ramp mode: the flame grid's values through a colour ramp (black to green here, times Strength):
    the lit half glows green, as much as Colour mode with that green at the grid's top value."""
    obj = import_volume(write_fire_vdb(vdb, tmp_path / "fire.vdb"))
    add_camera(scene, (0.35, -5.0, 0.35), (0.35, 0.35, 0.35), kind="ORTHO", ortho_scale=1.2)
    set_linear_ramp(scene, (0.5, 0.5, 0.5), (0.5, 0.5, 0.5))
    s = scene.tetvol
    s.range_mode, s.range_low, s.range_high, s.density = "MANUAL", 0.0, 1.0, 1.0
    v = obj.data.tetvol
    v.emission_grid, v.emission_mode, v.emission_strength = "flame", "RAMP", 2.0
    with pytest.raises(RuntimeError, match="emission ramp was never created"):
        render_exr(scene, tmp_path / "none.exr")
    with bpy.context.temp_override(volume=obj.data):
        assert bpy.ops.tetvol.emission_ramp_init() == {"FINISHED"}
    ramp = v.emission_tree.nodes["Emission"].color_ramp
    ramp.elements[0].color, ramp.elements[1].color = (0, 0, 0, 1), (0, 1, 0, 1)
    green = render_exr(scene, tmp_path / "ramp.exr")
    v.emission_mode, v.emission_color = "COLOR", (0.0, 1.0, 0.0)   # grid 0..1: the same light
    colour = render_exr(scene, tmp_path / "colour.exr")
    assert green[..., 1].max() > 0.5 and np.abs(green - colour).max() < 1e-4


@pytest.mark.parametrize("seed", range(4))
def test_sun_mode_lights_as_tetvol_does_with_the_scenes_suns(scene, tetvol, vdb, tmp_path, seed, addon):
    """Sun mode over random suns (one to three; directions, colours and strengths at random, each as
    Blender makes it, not visible to the camera): the image is tetvol.render's with DirectionalLights
    made here from each sun's -Z axis, colour and strength."""
    rng = np.random.default_rng(seed)
    n, voxel = 14, 0.1
    x = np.arange(n) * voxel
    centre = (n - 1) * voxel / 2
    r = np.sqrt(((x[:, None, None] - centre) ** 2 + (x[None, :, None] - centre) ** 2
                 + (x[None, None, :] - centre) ** 2))
    path = write_vdb(vdb, tmp_path / "ball.vdb", (1.0 - r).astype(np.float32), voxel_size=voxel)
    obj = import_volume(path)
    cam = add_camera(scene, tuple(centre + np.array([2.5, -3.0, 1.5])), (centre, centre, centre), lens=60.0)
    s = scene.tetvol
    s.light_mode, s.ambient, s.diffuse, s.specular, s.shininess = "SUN", 0.1, 0.8, 0.4, 24.0
    s.density = 0.0
    item = s.isosurfaces.add()
    item.value, item.color, item.opacity = 0.6, (0.9, 0.7, 0.5), 1.0
    lights = []
    for k in range(int(rng.integers(1, 4))):
        data = bpy.data.lights.new(f"Sun {k}", "SUN")
        data.color = tuple(rng.uniform(0.3, 1.0, 3))
        data.energy = float(rng.uniform(0.5, 3.0))
        sun = bpy.data.objects.new(f"Sun {k}", data)
        scene.collection.objects.link(sun)
        sun.rotation_euler = tuple(rng.uniform(-math.pi, math.pi, 3))
        sun.visible_camera = False
        lights.append(sun)
    bpy.context.view_layer.update()
    image = render_exr(scene, tmp_path / "suns.exr")

    tf = tetvol.TransferFunction([(0.0, 1, 1, 1, 0.0), (1.0, 1, 1, 1, 0.0)])
    mesh, _, _ = reference_from_vdb(tetvol, vdb, path, obj.matrix_world, tf, isovalues=[0.6],
                                    tolerance=addon.logic.conversion.quality_tolerance(
                                        scene.tetvol.voxel_quality, scene.tetvol.conversion_tolerance))
    suns = [tetvol.DirectionalLight(tuple(-np.array(sun.matrix_world)[:3, 2]), tuple(sun.data.color), sun.data.energy)
            for sun in lights]
    expected = tetvol.render(mesh, tetvol.Camera(**camera_arguments(cam, 64, 48)), 64, 48, tf=tf, field="value",
                             isosurfaces=[tetvol.Isosurface(0.6, (0.9, 0.7, 0.5), 1.0)],
                             shading=tetvol.Shading(0.1, 0.8, 0.4, 24.0, tuple(suns))).rgba
    headlight = tetvol.render(mesh, tetvol.Camera(**camera_arguments(cam, 64, 48)), 64, 48, tf=tf, field="value",
                              isosurfaces=[tetvol.Isosurface(0.6, (0.9, 0.7, 0.5), 1.0)],
                              shading=tetvol.Shading(0.1, 0.8, 0.4, 24.0)).rgba
    assert (expected[..., 3] > 0.99).mean() > 0.1
    assert np.abs(expected - headlight).max() > 0.05     # the suns, not a headlight, light it
    assert np.abs(image - expected).max() < 1e-5


def test_a_saved_cuda_backend_falls_back_to_the_cpu(scene, addon, vdb, tmp_path):
    """A .blend saved with the CUDA backend on a machine without one renders on the CPU, with a
    warning that says so (F12 and the viewport read the same frame)."""
    available, _ = addon.native.cuda_status()
    if available:
        pytest.skip("this machine runs CUDA: nothing to fall back from")
    smoke_box(vdb, tmp_path)
    add_camera(scene, (0.45, -3.0, 0.6), (0.45, 0.45, 0.45), lens=40.0)
    cpu = render_exr(scene, tmp_path / "cpu.exr")
    scene.tetvol.backend = "CUDA"
    prepared = addon.frame.prepare(bpy.context.evaluated_depsgraph_get(), scene, 16, 12)
    assert prepared.render_arguments["backend"] == "cpu"
    assert any("backend CUDA cannot run here" in w and "CPU" in w for w in prepared.stats["warnings"])
    assert np.array_equal(render_exr(scene, tmp_path / "cuda.exr"), cpu)
