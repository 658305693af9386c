# SPDX-License-Identifier: GPL-3.0-or-later
"""Scene-building helpers of the Blender tests (bpy is imported by conftest.py first)."""
import math

import bpy
import numpy as np


def add_camera(scene, location, target, lens=50.0, kind="PERSP", ortho_scale=6.0, sensor_fit="AUTO",
               shift=(0.0, 0.0)):
    import mathutils
    data = bpy.data.cameras.new("Camera")
    data.type, data.lens, data.ortho_scale, data.sensor_fit = kind, lens, ortho_scale, sensor_fit
    data.shift_x, data.shift_y = shift
    data.clip_start, data.clip_end = 0.01, 10000.0
    cam = bpy.data.objects.new("Camera", data)
    scene.collection.objects.link(cam)
    cam.location = location
    direction = mathutils.Vector(target) - mathutils.Vector(location)
    cam.rotation_euler = direction.to_track_quat("-Z", "Y").to_euler()
    scene.camera = cam
    bpy.context.view_layer.update()
    return cam


def import_volume(path, location=(0.0, 0.0, 0.0)):
    bpy.ops.object.volume_import(filepath=str(path), align="WORLD", location=location)
    obj = bpy.context.active_object
    obj.data.grids.load()
    return obj


def write_vdb(vdb, path, values, voxel_size=0.1, name="density", grid_class=None, origin=(0, 0, 0)):
    """A FloatGrid from a dense (nx, ny, nz) array with element [0, 0, 0] at index ``origin``."""
    grid = vdb.FloatGrid()
    grid.copyFromArray(np.ascontiguousarray(values, dtype=np.float32), ijk=origin, tolerance=0)
    grid.transform = vdb.createLinearTransform(voxelSize=voxel_size)
    grid.name = name
    if grid_class is not None:
        grid.gridClass = grid_class
    vdb.write(str(path), grids=[grid])
    del grid
    return path


def render_exr(scene, path):
    """Render the scene through bpy.ops.render.render (F12's pipeline) into a float EXR; its pixels,
    top-down (H, W, 4), as written by Blender."""
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.image_settings.color_depth = "32"
    scene.render.image_settings.color_mode = "RGBA"
    scene.render.filepath = str(path)
    assert bpy.ops.render.render(write_still=True) == {"FINISHED"}
    return read_image(str(path) if str(path).endswith(".exr") else str(path) + ".exr")


def read_image(path):
    bpy.utils.expose_bundled_modules()
    import OpenImageIO as oiio
    buf = oiio.ImageBuf(str(path))
    assert not buf.has_error, buf.geterror()
    return np.asarray(buf.get_pixels(oiio.FLOAT))


def camera_arguments(cam, width, height):
    """tetvol.Camera arguments for a Blender camera, written out here from Blender's lens model for the
    simple case the tests use (AUTO fit, no shift), independently of the add-on's camera module."""
    # The render sees the evaluated camera, whose matrix may differ from the original's in the last bit.
    m = np.array(cam.evaluated_get(bpy.context.evaluated_depsgraph_get()).matrix_world, dtype=np.float64)
    eye, forward, up = m[:3, 3], -m[:3, 2], m[:3, 1]
    forward, up = forward / np.linalg.norm(forward), up / np.linalg.norm(up)
    data = cam.data
    if width >= height:
        half_w = data.sensor_width / (2 * data.lens)
        half_h = half_w * height / width
    else:
        half_h = data.sensor_width / (2 * data.lens)
    return dict(projection="perspective", eye=eye, target=eye + forward, up=up,
                fov_y=math.degrees(2 * math.atan(half_h)))


def write_fire_vdb(vdb, path, n=8, voxel=0.1):
    """A density box, and a flame grid lit only in its half x >= n / 2."""
    grids = []
    for name, values in (("density", np.full((n, n, n), 0.5, np.float32)),
                         ("flame", np.where(np.arange(n)[:, None, None] >= n // 2, 1.0, 0.0)
                          * np.ones((n, n, n), np.float32))):
        grid = vdb.FloatGrid()
        grid.copyFromArray(np.ascontiguousarray(values, dtype=np.float32), ijk=(0, 0, 0), tolerance=0)
        grid.transform = vdb.createLinearTransform(voxelSize=voxel)
        grid.name = name
        grids.append(grid)
    vdb.write(str(path), grids=grids)
    del grids
    return path
