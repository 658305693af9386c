# SPDX-License-Identifier: GPL-3.0-or-later
"""Saved files survive the add-on's versions: settings saved by this version read back as saved and
stamped with its data version, and a property renamed by a versioning step keeps its saved value."""
import bpy

from conftest import use_default_look


def _volume_object(name):
    volume = bpy.data.volumes.new(name)
    obj = bpy.data.objects.new(name, volume)
    bpy.context.scene.collection.objects.link(obj)
    return volume


def _save_and_open(path):
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.open_mainfile(filepath=str(path))
    return bpy.context.scene


def test_settings_saved_by_this_version_read_back_as_saved(scene, addon, tmp_path):
    s = scene.tetvol
    s.density, s.voxel_quality, s.range_mode, s.range_high, s.ambient = 7.25, "COARSE", "MANUAL", 3.5, 0.4
    item = s.isosurfaces.add()
    item.value, item.color = 0.75, (0.1, 0.2, 0.3)
    volume = _volume_object("plume")
    volume.tetvol.emission_grid, volume.tetvol.temperature_units, volume.tetvol.temperature = "flame", "KELVIN", 2500
    mesh_object = bpy.data.objects.new("imported", None)
    scene.collection.objects.link(mesh_object)
    mesh_object.tetvol.mesh_path, mesh_object.tetvol.cell_data = "/data/mesh.vtu", "POINTS"

    loaded = _save_and_open(tmp_path / "saved.blend")
    s = loaded.tetvol
    assert (s.density, s.voxel_quality, s.range_mode, s.range_high) == (7.25, "COARSE", "MANUAL", 3.5)
    assert abs(s.ambient - 0.4) < 1e-6 and len(s.isosurfaces) == 1 and abs(s.isosurfaces[0].value - 0.75) < 1e-6
    v = bpy.data.volumes["plume"].tetvol
    assert (v.emission_grid, v.temperature_units, v.temperature) == ("flame", "KELVIN", 2500)
    o = bpy.data.objects["imported"].tetvol
    assert (o.mesh_path, o.cell_data) == ("/data/mesh.vtu", "POINTS")
    version = addon.logic.versioning.VERSION
    assert s.data_version == v.data_version == o.data_version == version
    assert s.tf_tree is not None   # the transfer function's node group came back with the file


def test_a_renamed_property_keeps_the_value_saved_under_its_old_name(scene, addon, tmp_path, monkeypatch, capsys):
    logic = addon.logic.versioning
    assert "density" not in scene.bl_system_properties_get()["tetvol"].keys()   # never set: the default
    # What an older add-on would have stored (Blender 5.0 keeps bpy.props values in the system properties).
    scene.bl_system_properties_get()["tetvol"]["density_of_an_older_version"] = 6.5
    volume = _volume_object("smoke")
    volume.tetvol.grid = "density"
    volume.bl_system_properties_get()["tetvol"]["glow_of_an_older_version"] = "heat"
    path = tmp_path / "older.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))   # stamped with this version
    # The next version renames both (as a real rename would add a step and raise VERSION).
    newer = logic.VERSION + 1
    monkeypatch.setattr(logic, "VERSION", newer)
    monkeypatch.setattr(logic, "STEPS", logic.STEPS + [
        logic.Step(newer, "scene", {"density_of_an_older_version": "density"}),
        logic.Step(newer, "volume", {"glow_of_an_older_version": "emission_grid"})])
    bpy.ops.wm.open_mainfile(filepath=str(path))
    loaded = bpy.context.scene
    assert loaded.tetvol.density == 6.5
    assert "density_of_an_older_version" not in loaded.bl_system_properties_get()["tetvol"].keys()
    assert bpy.data.volumes["smoke"].tetvol.emission_grid == "heat"
    assert bpy.data.volumes["smoke"].tetvol.grid == "density"
    assert "is now 'density'" in capsys.readouterr().out
    # Saved again, the file carries the newer version, and opening it changes nothing more.
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.open_mainfile(filepath=str(path))
    assert bpy.context.scene.tetvol.data_version == newer and bpy.context.scene.tetvol.density == 6.5


def test_density_saved_as_extinction_scale_by_data_version_1_comes_back(scene, addon, tmp_path, monkeypatch):
    """Version 2 renamed the scene's extinction_scale (the panel's Density) to density: a file saved by
    version 1 holds the value under the old name, and scripts and presets of then set the old name."""
    logic = addon.logic.versioning
    scene.bl_system_properties_get()["tetvol"]["extinction_scale"] = 4.25   # what version 1 stored
    path = tmp_path / "version1.blend"
    monkeypatch.setattr(logic, "VERSION", 1)   # saved by version 1
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    monkeypatch.undo()
    bpy.ops.wm.open_mainfile(filepath=str(path))
    s = bpy.context.scene.tetvol
    assert s.density == 4.25 and "extinction_scale" not in bpy.context.scene.bl_system_properties_get()["tetvol"]
    s.extinction_scale = 0.5   # a preset of version 1
    assert s.density == 0.5 and s.extinction_scale == 0.5


def test_a_scene_saved_before_lit_smoke_was_the_default_keeps_its_glow(scene, addon, tmp_path, monkeypatch):
    """Version 3 made Scene Lights the default Volume Light (grey lit smoke): a scene saved by version 2
    that used TetVol but never set Volume Light opens with its own glow, as it looked when saved; one
    that chose Scene Lights keeps it; a new scene is lit."""
    logic = addon.logic.versioning
    use_default_look(scene)
    assert scene.tetvol.volume_light == "LIT"                        # a new scene's default
    scene.tetvol.density = 3.0                                       # used, Volume Light left unset
    other = bpy.data.scenes.new("chose lit")
    other.tetvol.density, other.tetvol.volume_light = 2.0, "LIT"
    path, name = tmp_path / "version2.blend", scene.name
    monkeypatch.setattr(logic, "VERSION", 2)
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    monkeypatch.undo()
    bpy.ops.wm.open_mainfile(filepath=str(path))
    kept = bpy.data.scenes[name].tetvol
    assert kept.volume_light == "EMISSION" and kept.density == 3.0
    assert bpy.data.scenes["chose lit"].tetvol.volume_light == "LIT"
