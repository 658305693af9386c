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


def write_grids(vdb, path, named, voxel):
    """FloatGrids from dense arrays ((name, values) pairs), element [0, 0, 0] at index 0, in one file."""
    grids = []
    for name, values in named:
        grid = vdb.FloatGrid()
        grid.copyFromArray(np.ascontiguousarray(values, dtype=np.float32), ijk=(0, 0, 0), tolerance=0)
        grid.transform = vdb.createLinearTransform(voxelSize=voxel)
        grid.name = name
        grids.append(grid)
    vdb.write(str(path), grids=grids)
    del grids
    return path


def write_fire_vdb(vdb, path, n=8, voxel=0.1):
    """A density box, and a flame grid lit only in its half x >= n / 2."""
    return write_grids(vdb, path, (("density", np.full((n, n, n), 0.5, np.float32)),
                                   ("flame", np.where(np.arange(n)[:, None, None] >= n // 2, 1.0, 0.0)
                                    * np.ones((n, n, n), np.float32))), voxel)


def write_plume_vdb(vdb, path, n=32, kelvin=False):
    """The generated fire of the benchmark (tetvol.bench.fire) on n^3 nodes spanning [0, 2]^3: a swaying
    plume of smoke whose density falls off from its axis, and a hot core near its base; grids density,
    and flame (its heat scaled to 0 to 1), or with ``kelvin`` temperature in kelvin (300 to 2000)."""
    h = 2.0 / (n - 1)
    x = np.linspace(-1.0, 1.0, n)
    X, Y, Z = np.meshgrid(x, x, np.linspace(0.0, 2.0, n), indexing="ij")
    r2 = (X - 0.15 * np.sin(3.0 * Z)) ** 2 + Y ** 2
    width = 0.18 + 0.25 * Z
    density = 2.0 * np.exp(-r2 / width ** 2) * (1.0 - np.exp(-4.0 * Z)) * np.exp(-0.4 * Z)
    density = np.maximum(density * (1.0 + 0.25 * np.sin(7 * X + 3 * Z) * np.cos(6 * Y - 2 * Z)), 0.0)
    heat = np.exp(-r2 / (0.6 * width) ** 2) * np.exp(-1.6 * Z) * (1.0 - np.exp(-8.0 * Z))
    flame = heat / heat.max()
    grid = ("temperature", 300.0 + 1700.0 * flame) if kelvin else ("flame", flame)
    return write_grids(vdb, path, (("density", density), grid), h)


def fire_coloured_share(rgba, covered=0.05, visible=0.01):
    """Of the pixels the volume covers (alpha above ``covered``), the share that reads as fire: hue 0 to
    50 degrees, saturation at least 0.5 and a brightest channel of at least ``visible`` (HSV of the
    premultiplied colour, as it shows over black; a glow of 1e-6 has a hue but cannot be seen)."""
    rgb = np.clip(np.asarray(rgba, float)[..., :3], 0.0, 1.0)
    top, low = rgb.max(-1), rgb.min(-1)
    saturation = np.where(top > 0, (top - low) / np.maximum(top, 1e-12), 0.0)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    # Hue of red-dominant colours between red (0) and yellow (60): 60 (g - b) / (max - min).
    hue = np.where((r >= g) & (r >= b) & (top > low), 60.0 * (g - b) / np.maximum(top - low, 1e-12), -1.0)
    fire = (hue >= 0.0) & (hue <= 50.0) & (saturation >= 0.5) & (top >= visible)
    mask = np.asarray(rgba)[..., 3] > covered
    return float(fire[mask].mean()) if mask.any() else 0.0


def reference_module():
    """tetvol's float64 reference renderer, from the source tree: the extension leaves it out (an
    artist's install needs no oracle), and it imports numpy alone."""
    import importlib.util
    from pathlib import Path
    path = Path(__file__).resolve().parents[2] / "native" / "python" / "tetvol" / "reference.py"
    spec = importlib.util.spec_from_file_location("tetvol_reference", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
