# SPDX-License-Identifier: GPL-3.0-or-later
"""Blender Cycles as a benchmark peer: a standalone script run with the Python that has ``bpy``.

``python cycles_runner.py JOB.json`` renders an OpenVDB grid with Cycles on the CPU through an
emission-absorption volume shader that is tetvol's model exactly: the transfer function's colour c
and extinction tau are piecewise linear in the scalar (ColorRamp nodes over the data range, linear
RGB interpolation), the volume absorbs tau per unit length in every channel (Volume Absorption,
black) and emits c * tau (Emission, strength tau); no scattering, no lights, transparent film, so
RGB is premultiplied radiance and alpha is 1 - transmittance, as in tetvol. The pixel filter is
made narrow (0.01 px) so that samples go through pixel centres, as tetvol's rays do; denoising is
off. For each configuration (null scattering, Blender 5.0's default, or ray marching at a step rate)
and sample count it times a first frame apart and then ``repeats`` frames, and writes the images as
float EXR. ``python cycles_runner.py dump VDB GRID OUT.npz`` writes a grid's
dense values and index-to-world matrix (voxel centres, one background voxel of padding, as the
add-on reads grids) for the benchmark's tetvol side.

It imports nothing from tetvol: the benchmark runs it in a separate process (bpy needs numpy < 2).
"""
import json
import math
import os
import statistics
import sys
import time

try:
    import bpy
except ImportError:  # importable anywhere (the package's import test); it runs only with Blender's Python
    bpy = None
import numpy as np


def openvdb():
    bpy.utils.expose_bundled_modules()
    import openvdb as vdb
    return vdb


def dump(vdb_path, grid_name, out):
    vdb = openvdb()
    start = time.perf_counter()
    grid = vdb.read(vdb_path, grid_name)
    (i0, j0, k0), (i1, j1, k1) = grid.evalActiveVoxelBoundingBox()
    dense = np.zeros((i1 - i0 + 1, j1 - j0 + 1, k1 - k0 + 1), np.float32)
    grid.copyToArray(dense, ijk=(i0, j0, k0))
    padded = np.pad(dense, 1, constant_values=float(grid.background))
    origin = (i0 - 1.0, j0 - 1.0, k0 - 1.0)
    o = np.array(grid.transform.indexToWorld(origin))
    matrix = np.eye(4)
    for axis in range(3):
        unit = list(origin)
        unit[axis] += 1.0
        matrix[:3, axis] = np.array(grid.transform.indexToWorld(tuple(unit))) - o
    matrix[:3, 3] = o
    read_seconds = time.perf_counter() - start  # the file to a dense array, as the add-on reads it
    np.savez(out, values=padded, index_to_world=matrix, active_voxels=grid.activeVoxelCount(),
             read_seconds=read_seconds)
    del grid


def write_grid(values, index_to_world, path, extra=None):
    """A FloatGrid 'density' with values[i, j, k] at index (i, j, k) and an affine transform, and a
    grid of the same nodes per entry of ``extra`` (name: values)."""
    vdb = openvdb()
    grids = []
    for name, data in [("density", values)] + list((extra or {}).items()):
        grid = vdb.FloatGrid()
        grid.copyFromArray(np.ascontiguousarray(data, dtype=np.float32), ijk=(0, 0, 0), tolerance=0)
        grid.transform = vdb.createLinearTransform(np.asarray(index_to_world, dtype=np.float64).T.tolist())
        grid.name = name
        grids.append(grid)
    vdb.write(path, grids=grids)
    del grids


def ramp(nodes, points, channel_scale):
    """A ColorRamp over u in [0, 1] holding ``points`` (u, r, g, b) / channel_scale, linear in RGB."""
    node = nodes.new("ShaderNodeValToRGB")
    cr = node.color_ramp
    cr.interpolation, cr.color_mode = "LINEAR", "RGB"
    if len(points) > 32:
        raise ValueError(f"a Cycles ColorRamp holds at most 32 stops, the transfer function has {len(points)}")
    while len(cr.elements) > 1:
        cr.elements.remove(cr.elements[-1])
    first = True
    for u, r, g, b in points:
        element = cr.elements[0] if first else cr.elements.new(u)
        element.position = u
        element.color = (r / channel_scale, g / channel_scale, b / channel_scale, 1.0)
        first = False
    return node


def box_mask(nodes, links, box):
    """1 inside the world-space box (lo, hi), 0 outside: Cycles samples a grid half a voxel beyond its
    outermost voxel centres, where tetvol's mesh (and the analytic field's domain) ends."""
    position = nodes.new("ShaderNodeNewGeometry")
    split = nodes.new("ShaderNodeSeparateXYZ")
    links.new(position.outputs["Position"], split.inputs[0])
    mask = None
    for axis, name in enumerate("XYZ"):
        for bound, operation in ((box[0][axis], "GREATER_THAN"), (box[1][axis], "LESS_THAN")):
            test = nodes.new("ShaderNodeMath")
            test.operation = operation
            links.new(split.outputs[name], test.inputs[0])
            test.inputs[1].default_value = bound
            if mask is None:
                mask = test
            else:
                both = nodes.new("ShaderNodeMath")
                both.operation = "MULTIPLY"
                links.new(mask.outputs[0], both.inputs[0])
                links.new(test.outputs[0], both.inputs[1])
                mask = both
    return mask


def volume_material(tf_points, low, high, box=None, blackbody=None, lit=None):
    """The emission-absorption shader of a piecewise-linear transfer function over [low, high],
    optionally confined to a world-space box; ``blackbody`` ({"attribute", "intensity",
    "temperature"}) adds a Principled Volume of density 0, whose blackbody term alone then runs:
    light from that grid as Cycles computes it, no scattering or absorption of its own. ``lit``
    ({"albedo", "anisotropy"}): instead, a Principled Volume of the transfer function's extinction
    (its Density), that Color and Anisotropy, lit by the scene's lights (tetvol's lit smoke)."""
    tf = np.asarray(tf_points, dtype=np.float64)
    u = (tf[:, 0] - low) / (high - low)
    tau_max = max(float(tf[:, 4].max()), 1e-30)
    mat = bpy.data.materials.new("TetVol TF")
    if hasattr(mat, "use_nodes") and not mat.use_nodes:   # always on from 5.0 (deprecated there)
        mat.use_nodes = True
    nodes, links = mat.node_tree.nodes, mat.node_tree.links
    for node in list(nodes):
        nodes.remove(node)
    out = nodes.new("ShaderNodeOutputMaterial")
    attr = nodes.new("ShaderNodeAttribute")
    attr.attribute_name = "density"
    to_unit = nodes.new("ShaderNodeMapRange")
    to_unit.clamp = True
    to_unit.inputs["From Min"].default_value, to_unit.inputs["From Max"].default_value = low, high
    links.new(attr.outputs["Fac"], to_unit.inputs["Value"])
    colour = ramp(nodes, [(ui, r, g, b) for ui, (_, r, g, b, _) in zip(u, tf)], 1.0)
    extinction = ramp(nodes, [(ui, t, t, t) for ui, t in zip(u, tf[:, 4])], tau_max)
    links.new(to_unit.outputs["Result"], colour.inputs["Fac"])
    links.new(to_unit.outputs["Result"], extinction.inputs["Fac"])
    tau = nodes.new("ShaderNodeMath")
    tau.operation = "MULTIPLY"
    tau.inputs[1].default_value = tau_max
    links.new(extinction.outputs["Color"], tau.inputs[0])   # R of the grey ramp: tau / tau_max
    if box is not None:
        masked = nodes.new("ShaderNodeMath")
        masked.operation = "MULTIPLY"
        links.new(tau.outputs["Value"], masked.inputs[0])
        links.new(box_mask(nodes, links, box).outputs[0], masked.inputs[1])
        tau = masked
    if lit is not None:
        principled = nodes.new("ShaderNodeVolumePrincipled")
        principled.inputs["Color"].default_value = (*lit["albedo"], 1.0)
        principled.inputs["Anisotropy"].default_value = lit["anisotropy"]
        principled.inputs["Density Attribute"].default_value = ""   # the density comes from the link
        links.new(tau.outputs["Value"], principled.inputs["Density"])
        links.new(principled.outputs[0], out.inputs["Volume"])
        return mat
    emission = nodes.new("ShaderNodeEmission")
    links.new(colour.outputs["Color"], emission.inputs["Color"])
    links.new(tau.outputs["Value"], emission.inputs["Strength"])
    absorption = nodes.new("ShaderNodeVolumeAbsorption")
    absorption.inputs["Color"].default_value = (0.0, 0.0, 0.0, 1.0)
    links.new(tau.outputs["Value"], absorption.inputs["Density"])
    add = nodes.new("ShaderNodeAddShader")
    links.new(emission.outputs[0], add.inputs[0])
    links.new(absorption.outputs[0], add.inputs[1])
    if blackbody is not None:
        principled = nodes.new("ShaderNodeVolumePrincipled")
        principled.inputs["Density"].default_value = 0.0
        principled.inputs["Emission Strength"].default_value = 0.0
        principled.inputs["Blackbody Intensity"].default_value = blackbody["intensity"]
        principled.inputs["Temperature"].default_value = blackbody["temperature"]
        principled.inputs["Temperature Attribute"].default_value = blackbody["attribute"]
        principled.inputs["Density Attribute"].default_value = ""   # density 0 anyway: no lookup
        both = nodes.new("ShaderNodeAddShader")
        links.new(add.outputs[0], both.inputs[0])
        links.new(principled.outputs[0], both.inputs[1])
        add = both
    links.new(add.outputs[0], out.inputs["Volume"])
    return mat


def add_lights(scene, lights):
    """Lights of the job: {"type": "SUN", "direction", "strength"} or {"type": "POINT", "position",
    "power"}, white (tetvol.lighting's units are Blender's)."""
    import mathutils
    for index, spec in enumerate(lights):
        light = bpy.data.lights.new(f"Light {index}", spec["type"])
        obj = bpy.data.objects.new(f"Light {index}", light)
        scene.collection.objects.link(obj)
        if spec["type"] == "SUN":
            light.energy = spec["strength"]
            light.angle = 0.0
            obj.rotation_euler = mathutils.Vector(spec["direction"]).to_track_quat("-Z", "Y").to_euler()
        else:
            light.energy = spec["power"]
            light.shadow_soft_size = 0.0
            obj.location = spec["position"]


def camera(scene, spec, width, height):
    data = bpy.data.cameras.new("Camera")
    obj = bpy.data.objects.new("Camera", data)
    scene.collection.objects.link(obj)
    scene.camera = obj
    eye, target, up = (np.asarray(spec[k], dtype=np.float64) for k in ("eye", "target", "up"))
    back = eye - target
    back /= np.linalg.norm(back)
    x = np.cross(up, back)
    x /= np.linalg.norm(x)
    y = np.cross(back, x)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = x, y, back, eye
    import mathutils
    obj.matrix_world = mathutils.Matrix(m.tolist())
    data.sensor_fit = "VERTICAL"
    data.sensor_height = 24.0
    data.clip_start, data.clip_end = 1e-3, 1e6
    if spec["projection"] == "perspective":
        data.type = "PERSP"
        data.lens = data.sensor_height / 2 / math.tan(math.radians(spec["fov_y"]) / 2)
    else:
        data.type = "ORTHO"
        data.ortho_scale = spec["height"] * max(1.0, width / height)


def read_exr(path):
    bpy.utils.expose_bundled_modules()
    import OpenImageIO as oiio
    return np.asarray(oiio.ImageBuf(path).get_pixels(oiio.FLOAT))


def run(job):
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.use_denoising = False
    scene.cycles.use_adaptive_sampling = False
    scene.cycles.filter_width = 0.01
    scene.cycles.volume_max_steps = 100000
    scene.render.film_transparent = True
    scene.render.threads_mode = "AUTO"
    scene.view_settings.view_transform = "Standard"
    scene.render.image_settings.file_format = "OPEN_EXR"
    scene.render.image_settings.color_depth = "32"
    scene.render.image_settings.color_mode = "RGBA"
    vdb_path = job["vdb"]
    if "values" in job:   # the benchmark's own grid: write it as a VDB first
        data = np.load(job["values"])
        extra = {k: data[k] for k in data.files if k not in ("values", "index_to_world")}
        write_grid(data["values"], data["index_to_world"], vdb_path, extra)
    bpy.ops.object.volume_import(filepath=vdb_path, align="WORLD")
    volume = bpy.context.active_object
    # Blender 5.0 turns some files' Y-up grids to Z-up with the object's rotation (smoke.vdb); the
    # benchmark's scenes live in the grid's own space, as tetvol reads them.
    import mathutils
    volume.matrix_world = mathutils.Matrix.Identity(4)
    volume.data.materials.append(volume_material(job["tf"], job["low"], job["high"], job.get("clip_box"),
                                                 job.get("emission"), job.get("lit")))
    if job.get("lit"):
        add_lights(scene, job["lit"]["lights"])
        scene.cycles.volume_bounces = 0   # single scattering, as tetvol's lit smoke
    results = []
    for size in job["sizes"]:
        scene.render.resolution_x = scene.render.resolution_y = size
        scene.render.resolution_percentage = 100
        if scene.camera is None:
            camera(scene, job["camera"], size, size)
        for config in job["configs"]:
            # Blender 5.0 integrates volumes by null scattering (unbiased; no step size) unless
            # volume_biased selects ray marching, whose step is the voxel size times the step rate.
            biased = bool(config.get("biased", False))
            rate = float(config.get("step_rate", 1.0))
            if hasattr(scene.cycles, "volume_biased"):
                scene.cycles.volume_biased = biased
            elif not biased:
                raise RuntimeError("this Blender has no unbiased volume integration (volume_biased)")
            scene.cycles.volume_step_rate = rate
            for samples in config["samples"]:
                scene.cycles.samples = samples
                tag = f"marching{rate:g}" if biased else "null"
                path = os.path.join(job["out"], f"cycles_{size}_{tag}_{samples}.exr")
                scene.render.filepath = path
                seconds = []
                for repeat in range(1 + job["repeats"]):
                    start = time.perf_counter()
                    bpy.ops.render.render(write_still=True)
                    seconds.append(time.perf_counter() - start)
                results.append({"size": size, "biased": biased, "step_rate": rate, "samples": samples,
                                "image": path, "first_seconds": seconds[0], "seconds": seconds[1:],
                                "median_seconds": statistics.median(seconds[1:]) if seconds[1:] else None})
                print(f"cycles {size}^2 {tag} {samples} spp: {seconds[-1]:.2f} s", flush=True)
    return {"blender": bpy.app.version_string, "threads": scene.render.threads, "runs": results,
            "peak_hwm_mib": peak_resident_mib()}


def peak_resident_mib():
    """This process's own peak resident memory (VmHWM). Not getrusage's ru_maxrss: Linux carries that
    over execve from the parent, so a child started by a big process would report the parent's peak."""
    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    return None


if __name__ == "__main__":
    if bpy is None:
        sys.exit("cycles_runner: run it with a Python that has bpy (Blender's, or the bpy module)")
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else sys.argv[1:]
    if argv and argv[0] == "dump":
        dump(argv[1], argv[2], argv[3])
    else:
        with open(argv[0]) as handle:
            job = json.load(handle)
        result = run(job)
        with open(os.path.join(job["out"], "cycles_result.json"), "w") as handle:
            json.dump(result, handle, indent=2)
