# SPDX-License-Identifier: GPL-3.0-or-later
"""Volume Light = Scene Lights: Blender's lights and world light the volumes, with the shadows the
volumes cast (tetvol.single_scattering), against Cycles' Principled Volume lit the same way (single
scattering: no volume bounces), and as a lit medium must behave (linear in the light, dark below,
black without light)."""
import math

import bpy
import numpy as np
from blender_helpers import add_camera, import_volume, render_exr, write_vdb

N, VOXEL, K = 12, 0.1, 2.0


def set_constant_opacity(scene):
    curve = scene.tetvol.tf_tree.nodes["Opacity"].mapping
    for point, (x, y) in zip(curve.curves[0].points, ((0.0, 1.0), (1.0, 1.0))):
        point.location, point.handle_type = (x, y), "VECTOR"
    curve.update()


def lit_box(scene, vdb, tmp_path, albedo=(0.8, 0.6, 0.4)):
    """A box of constant extinction K seen from the side (orthographic, along +y), lit by the scene."""
    obj = import_volume(write_vdb(vdb, tmp_path / "box.vdb", np.full((N, N, N), 0.7, np.float32), voxel_size=VOXEL))
    centre = (N - 1) * VOXEL / 2
    add_camera(scene, (centre, centre - 5.0, centre), (centre, centre, centre), kind="ORTHO", ortho_scale=1.6)
    set_constant_opacity(scene)
    s = scene.tetvol
    s.density, s.volume_light, s.scatter_color = K, "LIT", albedo
    scene.world = bpy.data.worlds.new("Black")
    scene.world.node_tree.nodes["Background"].inputs["Strength"].default_value = 0.0
    return obj


def add_sun(scene, strength, rotation=(0.0, 0.0, 0.0)):
    sun = bpy.data.objects.new("Sun", bpy.data.lights.new("Sun", "SUN"))
    sun.data.energy = strength
    sun.rotation_euler = rotation   # (0, 0, 0): straight down
    scene.collection.objects.link(sun)
    bpy.context.view_layer.update()
    return sun


def test_scene_lights_light_the_volume_with_its_shadow(scene, addon, vdb, tmp_path):
    lit_box(scene, vdb, tmp_path)
    dark = render_exr(scene, tmp_path / "dark.exr")
    assert dark[..., :3].max() < 1e-6 and dark[..., 3].max() > 0.5   # no light: black, as opaque as ever
    sun = add_sun(scene, 3.0)
    once = render_exr(scene, tmp_path / "once.exr")
    sun.data.energy = 6.0
    twice = render_exr(scene, tmp_path / "twice.exr")
    assert once[..., :3].max() > 0.01
    assert np.abs(twice[..., :3] - 2 * once[..., :3]).max() < 1e-4 * twice[..., :3].max() + 1e-7
    # Lit from above: each row of the box darker than the one above it (the box's own shadow).
    h, w = once.shape[:2]
    rows = once[h // 4: 3 * h // 4, w // 2 - 2: w // 2 + 2, 0].mean(axis=1)
    assert np.all(np.diff(rows) < 0), rows
    # Own Glow ignores the lights again, and says so.
    scene.tetvol.volume_light = "EMISSION"
    prepared = addon.frame.prepare(bpy.context.evaluated_depsgraph_get(), scene, 16, 16)
    assert any("do not light the volumes" in note or "does not light the volumes" in note
               for note in prepared.stats["warnings"]), prepared.stats["warnings"]
    glow = render_exr(scene, tmp_path / "glow.exr")
    sun.data.energy = 1.0
    assert np.array_equal(glow, render_exr(scene, tmp_path / "glow2.exr"))


def test_lights_of_different_colours_are_named_as_mixed(scene, addon, vdb, tmp_path):
    """The light cache holds one colour per volume: lights of several colours say that they are
    mixed; lights of one colour (whatever their kinds and strengths) say nothing."""
    lit_box(scene, vdb, tmp_path)
    add_sun(scene, 3.0)
    lamp = bpy.data.objects.new("Lamp", bpy.data.lights.new("Lamp", "POINT"))
    lamp.data.energy, lamp.location = 500.0, (2.0, 0.0, 2.0)
    scene.collection.objects.link(lamp)
    bpy.context.view_layer.update()

    def mixed():
        prepared = addon.frame.prepare(bpy.context.evaluated_depsgraph_get(), scene, 16, 16)
        return [note for note in prepared.stats["warnings"] if "colours light the volumes" in note]

    assert mixed() == []
    lamp.data.color = (1.0, 0.5, 0.2)
    bpy.context.view_layer.update()
    assert mixed() == ["2 lights of 2 colours light the volumes in one colour, their mix; lights of one colour "
                       "light them exactly"]


def test_lit_box_matches_cycles_principled_volume(scene, vdb, tmp_path):
    """The same box in Cycles: Principled Volume of the same extinction, colour and anisotropy, one
    sun from above and at an angle, a black world, no volume bounces (single scattering). The mean
    colour over the box's middle agrees within the Monte Carlo noise and the boundary's voxel."""
    albedo, g = (0.8, 0.6, 0.4), 0.3
    obj = lit_box(scene, vdb, tmp_path, albedo)
    scene.tetvol.anisotropy = g
    add_sun(scene, 4.0, (math.radians(30.0), 0.0, math.radians(20.0)))
    scene.render.resolution_x = scene.render.resolution_y = 32
    tetvol_image = render_exr(scene, tmp_path / "tetvol.exr")
    material = bpy.data.materials.new("Smoke")
    if material.node_tree is None:   # Blender before 5.0 makes node trees on request
        material.use_nodes = True
    nodes = material.node_tree.nodes
    nodes.remove(nodes["Principled BSDF"])
    volume = nodes.new("ShaderNodeVolumePrincipled")
    volume.inputs["Color"].default_value = (*albedo, 1.0)
    volume.inputs["Density"].default_value = K / 0.7      # the grid holds 0.7: extinction K inside
    volume.inputs["Anisotropy"].default_value = g
    material.node_tree.links.new(volume.outputs["Volume"], nodes["Material Output"].inputs["Volume"])
    obj.data.materials.append(material)
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = 256
    scene.cycles.use_denoising = False
    scene.cycles.volume_bounces = 0
    cycles_image = render_exr(scene, tmp_path / "cycles.exr")
    middle = (slice(10, 22), slice(10, 22))
    ours, theirs = tetvol_image[middle][..., :3].mean(axis=(0, 1)), cycles_image[middle][..., :3].mean(axis=(0, 1))
    print("lit box, mean RGB over the middle: tetvol", ours, "Cycles", theirs)
    assert np.all(np.abs(ours - theirs) < 0.08 * theirs.max()), (ours, theirs)


def test_a_camera_move_reuses_the_shadows(scene, addon, vdb, tmp_path):
    lit_box(scene, vdb, tmp_path)
    add_sun(scene, 3.0, (math.radians(20.0), 0.0, 0.0))
    first = render_exr(scene, tmp_path / "first.exr")
    assert "shadow rays in" in addon.frame.LAST_STATS[scene.name], addon.frame.LAST_STATS[scene.name]
    scene.camera.location.x += 0.3
    bpy.context.view_layer.update()
    moved = render_exr(scene, tmp_path / "moved.exr")
    assert "shadows cached" in addon.frame.LAST_STATS[scene.name], addon.frame.LAST_STATS[scene.name]
    assert np.abs(moved - first).max() > 1e-3   # the view changed
    # A light that moves casts its shadows anew.
    scene.objects["Sun"].rotation_euler.x = math.radians(40.0)
    bpy.context.view_layer.update()
    render_exr(scene, tmp_path / "relit.exr")
    assert "shadow rays in" in addon.frame.LAST_STATS[scene.name]


def test_the_default_look_is_grey_smoke_lit_by_the_scene(scene, addon, vdb, tmp_path):
    """A new scene's volumes are lit by its lights (Volume Light's default is Scene Lights) through a
    grey ramp: under a white sun a plume of smoke is grey (its channels equal), brighter on the side
    the sun comes from; with the sun gone only the (black) world lights it."""
    from conftest import use_default_look
    use_default_look(scene)
    assert scene.tetvol.volume_light == "LIT"
    x = np.linspace(-1.0, 1.0, N)
    plume = np.exp(-3.0 * (x[:, None, None] ** 2 + x[None, :, None] ** 2 + x[None, None, :] ** 2)).astype(np.float32)
    import_volume(write_vdb(vdb, tmp_path / "plume.vdb", plume, voxel_size=VOXEL))
    centre = (N - 1) * VOXEL / 2
    add_camera(scene, (centre, centre - 5.0, centre), (centre, centre, centre), kind="ORTHO", ortho_scale=1.6)
    scene.world = bpy.data.worlds.new("Black")
    scene.world.node_tree.nodes["Background"].inputs["Strength"].default_value = 0.0
    sun = add_sun(scene, 4.0)
    image = render_exr(scene, tmp_path / "lit.exr")
    rgb = image[..., :3]
    assert rgb.max() > 0.01
    assert np.abs(rgb[..., 0] - rgb[..., 1]).max() < 1e-5 and np.abs(rgb[..., 1] - rgb[..., 2]).max() < 1e-5
    h = image.shape[0]
    top, bottom = rgb[h // 4: h // 2, :, 0].mean(), rgb[h // 2: 3 * h // 4, :, 0].mean()
    assert top > bottom > 0, (top, bottom)   # the sun is above: the lower half lies in the upper's shadow
    bpy.data.objects.remove(sun)
    dark = render_exr(scene, tmp_path / "dark.exr")
    assert dark[..., :3].max() < 1e-6 and dark[..., 3].max() > 0.05


def test_cell_data_keeps_its_own_glow_under_scene_lights(scene, addon, tmp_path):
    """The light cache is per point: an imported mesh of cell data renders under Scene Lights as under
    Own Glow (it used to fail with an IndexError)."""
    import tetvol
    points = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float)
    tets = np.array([[0, 1, 3, 7], [0, 3, 2, 7], [0, 2, 6, 7], [0, 6, 4, 7], [0, 4, 5, 7], [0, 5, 1, 7]])
    tetvol.save(tetvol.TetMesh(points, tets, cell_data={"c": np.linspace(0.2, 1.0, 6)}), tmp_path / "cells.npz")
    assert bpy.ops.tetvol.import_mesh(filepath=str(tmp_path / "cells.npz")) == {"FINISHED"}
    add_camera(scene, (0.5, -4.0, 0.5), (0.5, 0.5, 0.5), lens=50.0)
    add_sun(scene, 3.0)
    glow = render_exr(scene, tmp_path / "glow.exr")
    scene.tetvol.volume_light = "LIT"
    lit = render_exr(scene, tmp_path / "lit.exr")
    assert glow[..., 3].max() > 0.05 and np.array_equal(glow, lit)
