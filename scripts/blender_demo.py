# SPDX-License-Identifier: GPL-3.0-or-later
"""Render a volume with TetVol from a background Blender script.

It writes its own OpenVDB file (three smoky blobs, the smallest burning: a 'density' and a 'flame'
grid, with Blender's bundled OpenVDB module), imports it as a Volume object, sets a camera,
picks a built-in render preset (Dense Cloud: grey smoke; Fire: dark smoke whose flame glows), lights
the flame grid as a blackbody where the preset did not, adds an isosurface, renders through the
TETVOL engine (the F12 pipeline) and writes a PNG.

    blender -b --python scripts/blender_demo.py -- --out demo.png           # extension installed
    python scripts/blender_demo.py --install tetvol-0.1.0-linux_x64.zip --out demo.png   # bpy module
"""
import argparse
import math
import os
import sys
import tempfile

import bpy  # first: the bpy module puts Blender's own modules (addon_utils, mathutils) on the path
import addon_utils
import mathutils
import numpy as np


def arguments():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="demo.png", help="image to write (.png or .exr)")
    parser.add_argument("--size", default="800x600", help="width x height in pixels")
    parser.add_argument("--preset", default="Fire", help="built-in or user preset name")
    parser.add_argument("--install", help="install and enable this extension zip first")
    return parser.parse_args(argv)


def enable_extension(zip_path):
    if zip_path:
        result = bpy.ops.extensions.package_install_files(filepath=os.path.abspath(zip_path), repo="user_default",
                                                          enable_on_install=True)
        if result != {"FINISHED"}:
            sys.exit(f"could not install {zip_path}")
    modules = [m.__name__ for m in addon_utils.modules() if m.__name__.endswith(".tetvol")]
    if not modules:
        sys.exit("the TetVol extension is not installed (pass --install tetvol-...zip)")
    addon_utils.enable(modules[0], default_set=True)


def write_blobs(path, n=64):
    """Three Gaussian blobs on a faint wave, as a FloatGrid 'density' of n^3 voxels of 1/32, and a
    FloatGrid 'flame' (0 to 1, as Blender's own flame grid: 3000 K at its peak, 3000 K per unit) around
    the smallest."""
    if hasattr(bpy.utils, "expose_bundled_modules"):
        bpy.utils.expose_bundled_modules()
    try:
        import openvdb as vdb
    except ImportError:
        import pyopenvdb as vdb
    axis = np.linspace(-1.0, 1.0, n)
    x, y, z = np.meshgrid(axis, axis, axis, indexing="ij")
    density = (np.exp(-((x - 0.35) ** 2 + (y + 0.2) ** 2 + (z - 0.1) ** 2) / 0.08)
               + 0.8 * np.exp(-((x + 0.4) ** 2 + (y - 0.3) ** 2 + (z + 0.25) ** 2) / 0.05)
               + 0.6 * np.exp(-((x + 0.1) ** 2 + (y + 0.45) ** 2 + (z + 0.45) ** 2) / 0.03))
    density += 0.12 * (1 + np.sin(5 * x) * np.sin(4 * y) * np.cos(3 * z)) * np.exp(-2.5 * (x * x + y * y + z * z))
    flame = np.exp(-((x + 0.1) ** 2 + (y + 0.45) ** 2 + (z + 0.45) ** 2) / 0.05)
    grids = []
    for name, values in (("density", density), ("flame", flame)):
        grid = vdb.FloatGrid()
        grid.copyFromArray(values.astype(np.float32), ijk=(-n // 2, -n // 2, -n // 2), tolerance=1e-3)
        grid.transform = vdb.createLinearTransform(voxelSize=2.0 / (n - 1))
        grid.name = name
        grids.append(grid)
    vdb.write(path, grids=grids)


def main():
    args = arguments()
    enable_extension(args.install)
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    width, height = (int(v) for v in args.size.lower().split("x"))
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = width, height, 100
    scene.render.engine = "TETVOL"
    scene.view_settings.view_transform = "Standard"   # transfer-function colours as they are
    scene.world = bpy.data.worlds.new("World")         # its colour shows behind the volume
    scene.world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.16, 0.19, 0.25, 1.0)

    vdb_path = os.path.join(tempfile.mkdtemp(prefix="tetvol-demo-"), "blobs.vdb")
    write_blobs(vdb_path)
    bpy.ops.object.volume_import(filepath=vdb_path, align="WORLD")
    volume = bpy.context.active_object.data

    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(camera)
    scene.camera = camera
    camera.location = (2.6, -3.2, 1.9)
    camera.rotation_euler = (-camera.location).to_track_quat("-Z", "Y").to_euler()
    camera.data.lens = 50

    preset = bpy.utils.preset_find(args.preset, "tetvol/render", display_name=True)  # "Thin Smoke" -> Thin_Smoke.py
    if preset is None:
        sys.exit(f"no TetVol preset named {args.preset!r}")
    bpy.ops.script.execute_preset(filepath=preset, menu_idname="TETVOL_PT_presets")
    light = volume.tetvol   # the Volume's own settings: which grid glows, and how
    if not light.emission_grid:
        light.emission_grid, light.emission_mode, light.temperature_units = "flame", "BLACKBODY", "SCALED"
        light.temperature = 3000.0
    settings = scene.tetvol
    settings.density = 8.0
    settings.samples = "4"
    iso = settings.isosurfaces.add()
    iso.value, iso.color, iso.opacity = 0.78, (0.95, 0.85, 0.55), 1.0

    scene.render.filepath = os.path.abspath(args.out)
    scene.render.image_settings.file_format = "OPEN_EXR" if args.out.endswith(".exr") else "PNG"
    bpy.ops.render.render(write_still=True)   # raises RuntimeError with TetVol's message on bad input
    print(f"wrote {scene.render.filepath}")


main()
