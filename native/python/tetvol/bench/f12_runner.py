# SPDX-License-Identifier: GPL-3.0-or-later
"""F12 in headless Blender, timed: a standalone script run with the Python that has ``bpy``.

``python f12_runner.py JOB.json`` installs the extension zip the job names into a fresh user
resources folder (as a user would, nothing in ~/.config touched), imports the job's VDB as a Volume
object, aims a camera at it, and for each Quality > Voxels choice clears the add-on's conversion cache
and times F12 (``bpy.ops.render.render``) once from nothing (the file read, the conversion, the first
frame) and then ``repeats`` times more (the conversion cached); then the same file as a sequence of
``sequence`` frames (copies under frame-numbered names, so each frame converts anew, as each frame of
a simulation's cache does), one F12 per frame. It writes JOB's ``out`` JSON. It imports nothing from
tetvol: the benchmark runs it in a separate process.
"""
import glob
import importlib
import json
import os
import shutil
import sys
import tempfile
import time


def main(job_path):
    job = json.loads(open(job_path).read())
    os.environ["BLENDER_USER_RESOURCES"] = tempfile.mkdtemp(prefix="tetvol-f12-")  # before bpy
    import bpy
    import mathutils
    bpy.ops.extensions.package_install_files(filepath=job["zip"], repo="user_default", enable_on_install=True)
    addon = importlib.import_module("bl_ext.user_default.tetvol.addon")
    scene = bpy.context.scene
    render = scene.render
    render.engine = "TETVOL"
    render.resolution_x, render.resolution_y, render.resolution_percentage = job["size"], job["size"], 100
    render.film_transparent = True

    def place(path, sequence=False):
        for obj in list(bpy.data.objects):
            bpy.data.objects.remove(obj)
        if sequence:
            bpy.ops.object.volume_import(filepath=path, files=[{"name": os.path.basename(p)} for p in sequence],
                                         directory=os.path.dirname(path), align="WORLD")
        else:
            bpy.ops.object.volume_import(filepath=path, align="WORLD")
        obj = bpy.context.active_object
        obj.data.grids.load()
        data = bpy.data.cameras.new("Camera")
        data.clip_start, data.clip_end = 0.01, 10000.0
        cam = bpy.data.objects.new("Camera", data)
        scene.collection.objects.link(cam)
        centre = sum((obj.matrix_world @ mathutils.Vector(c) for c in obj.bound_box), mathutils.Vector()) / 8
        size = max((obj.matrix_world @ mathutils.Vector(c) - centre).length for c in obj.bound_box)
        cam.location = centre + mathutils.Vector(job["view"]) * size
        cam.rotation_euler = (centre - cam.location).to_track_quat("-Z", "Y").to_euler()
        scene.camera = cam
        return obj

    def f12():
        start = time.perf_counter()
        assert bpy.ops.render.render(write_still=False) == {"FINISHED"}
        return time.perf_counter() - start

    out = {"blender": bpy.app.version_string, "size": job["size"], "qualities": {}}
    place(job["vdb"])
    for quality in job["qualities"]:
        scene.tetvol.voxel_quality = quality
        addon.logic.conversion.CACHE.clear()
        first = f12()
        out["qualities"][quality] = {"first_seconds": first, "again_seconds": [f12() for _ in range(job["repeats"])]}
    folder = tempfile.mkdtemp(prefix="tetvol-f12-sequence-")
    names = []
    for frame in range(1, job["sequence"] + 1):
        name = os.path.join(folder, f"smoke_{frame:04d}.vdb")
        shutil.copyfile(job["vdb"], name)
        names.append(name)
    obj = place(names[0], sequence=names)
    obj.data.frame_duration = len(names)
    obj.data.is_sequence = True
    for quality in job["qualities"]:
        scene.tetvol.voxel_quality = quality
        addon.logic.conversion.CACHE.clear()
        times = []
        for frame in range(1, len(names) + 1):
            scene.frame_set(frame)
            times.append(f12())
        out["qualities"][quality]["sequence_seconds"] = times
    shutil.rmtree(folder, ignore_errors=True)
    open(job["out"], "w").write(json.dumps(out, indent=1))


if __name__ == "__main__":
    main(sys.argv[1])
