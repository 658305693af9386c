# SPDX-License-Identifier: GPL-3.0-or-later
"""Renders every built-in preset on smoke.vdb through the installed extension and writes
docs/presets.png (one tile per preset, in name order). Run with the Blender Python after the set-up:

    .venv-blender/bin/python tools/render_preset_montage.py [--data ../shared/data] [--size 320x240]
"""
import argparse
import glob
import math
import os
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
os.environ["BLENDER_USER_RESOURCES"] = tempfile.mkdtemp(prefix="tetvol-montage-")
import bpy  # noqa: E402
import mathutils  # noqa: E402
import numpy as np  # noqa: E402


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--data", default=str(ROOT.parent / "shared" / "data"))
    parser.add_argument("--size", default="320x240")
    parser.add_argument("--out", default=str(ROOT / "docs" / "presets.png"))
    args = parser.parse_args()
    width, height = (int(v) for v in args.size.split("x"))
    zip_path = sorted(glob.glob(str(ROOT / "build" / "extension" / "tetvol-*.zip")))[-1]
    assert bpy.ops.extensions.package_install_files(filepath=zip_path, repo="user_default",
                                                    enable_on_install=True) == {"FINISHED"}
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    scene.render.engine = "TETVOL"
    scene.render.resolution_x, scene.render.resolution_y, scene.render.resolution_percentage = width, height, 100
    bpy.ops.object.volume_import(filepath=str(Path(args.data) / "smoke.vdb"), align="WORLD")
    smoke = bpy.context.active_object
    smoke.rotation_euler = (math.pi / 2, 0.0, 0.0)  # the file is Y-up
    bpy.context.view_layer.update()
    corners = [smoke.matrix_world @ mathutils.Vector(c) for c in smoke.bound_box]
    centre = sum(corners, mathutils.Vector()) / 8
    camera = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(camera)
    scene.camera = camera
    camera.location = centre + mathutils.Vector((-95.0, -150.0, 10.0))
    camera.rotation_euler = (centre - camera.location).to_track_quat("-Z", "Y").to_euler()
    camera.data.lens = 40
    camera.data.shift_x = -0.28  # the plume sits left of its bounding box centre from this side
    # A sun from above and behind the camera's left and a dim blue world: what lit presets are lit by
    # (the others glow with their own light and ignore them).
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    sun.data.energy = 5.0
    sun.rotation_euler = (math.radians(35.0), math.radians(-25.0), math.radians(-30.0))
    scene.collection.objects.link(sun)
    scene.world = bpy.data.worlds.new("Sky")
    background = scene.world.node_tree.nodes["Background"]
    background.inputs["Color"].default_value = (0.25, 0.32, 0.45, 1.0)
    background.inputs["Strength"].default_value = 0.3
    scene.render.film_transparent = True   # the tiles composite over their own dark background below
    bpy.context.view_layer.update()
    bpy.ops.tetvol.tf_init()
    tiles = []
    presets = sorted(glob.glob(str(ROOT / "addon" / "presets" / "tetvol" / "render" / "*.py")))
    for path in presets:
        name = Path(path).stem
        installed = bpy.utils.preset_find(name, "tetvol/render")
        bpy.ops.script.execute_preset(filepath=installed, menu_idname="TETVOL_PT_presets")
        out = Path(tempfile.mkdtemp()) / f"{name}.exr"
        assert bpy.ops.tetvol.render_image(filepath=str(out)) == {"FINISHED"}
        pixels = np.empty(width * height * 4, np.float32)
        bpy.data.images["TetVol Render"].pixels.foreach_get(pixels)
        rgba = pixels.reshape(height, width, 4)[::-1]
        background = np.array([0.02, 0.02, 0.025])
        rgb = rgba[..., :3] + (1 - rgba[..., 3:4]) * background
        tiles.append((name.replace("_", " "), rgb))
    columns = min(3, len(tiles))
    rows = math.ceil(len(tiles) / columns)
    montage = np.zeros((rows * height, columns * width, 3), np.float32)
    for index, (name, rgb) in enumerate(tiles):
        r, c = divmod(index, columns)
        montage[r * height:(r + 1) * height, c * width:(c + 1) * width] = rgb
    print("tiles, left to right and top to bottom:", ", ".join(name for name, _ in tiles))
    bpy.utils.expose_bundled_modules()
    import OpenImageIO as oiio
    srgb = np.where(montage <= 0.0031308, 12.92 * montage, 1.055 * np.power(np.clip(montage, 0, 1), 1 / 2.4) - 0.055)
    out = oiio.ImageBuf(oiio.ImageSpec(montage.shape[1], montage.shape[0], 3, oiio.FLOAT))
    out.set_pixels(oiio.ROI(), np.ascontiguousarray(np.clip(srgb, 0, 1), dtype=np.float32))
    assert out.write(args.out, oiio.UINT8), out.geterror()
    print("wrote", args.out)


if __name__ == "__main__":
    main()
