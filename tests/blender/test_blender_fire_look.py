# SPDX-License-Identifier: GPL-3.0-or-later
"""Fire that reads as fire: the Fire and Explosion presets on a generated fire, with a flame grid of 0
to 1 and with a temperature grid in kelvin, measured by the share of covered pixels that are
fire-coloured; and presets that give a volume its emission whatever the order of import and preset."""
import bpy
import pytest
from blender_helpers import add_camera, fire_coloured_share, import_volume, render_exr, write_plume_vdb


def apply_preset(name):
    path = bpy.utils.preset_find(name, "tetvol/render", display_name=True)
    assert bpy.ops.script.execute_preset(filepath=path, menu_idname="TETVOL_PT_presets") == {"FINISHED"}


def frame_plume(scene):
    scene.render.resolution_x, scene.render.resolution_y = 64, 80
    add_camera(scene, (4.6, -2.6, 1.6), (1.0, 1.0, 1.0), lens=50.0)   # the grid spans [0, 2]^3


@pytest.mark.parametrize("kelvin", [False, True], ids=["flame 0-1", "temperature in kelvin"])
@pytest.mark.parametrize("preset", ["Fire", "Explosion"])
def test_fire_presets_read_as_fire(scene, addon, vdb, tmp_path, preset, kelvin):
    """At least a tenth of the covered pixels fire-coloured (hue 0-50 degrees, saturation >= 0.5; the
    presets' smoke ramp once glowed grey over a blackbody too cold for a 0..1 flame grid: 0 %), and
    the smoke around the flame dark rather than a glow of its own."""
    obj = import_volume(write_plume_vdb(vdb, tmp_path / "plume.vdb", kelvin=kelvin))
    obj.location = (0.0, 0.0, 0.0)
    frame_plume(scene)
    apply_preset(preset)
    assert obj.data.tetvol.emission_grid == ("temperature" if kelvin else "flame")
    rgba = render_exr(scene, tmp_path / "fire.exr")
    share = fire_coloured_share(rgba)
    print(f"{preset} {'kelvin' if kelvin else 'flame'}: {share:.3f} of covered pixels fire-coloured")
    assert share >= 0.1, share
    # The brightest pixels are the flame's, not the smoke's: saturated, not grey.
    luminance = rgba[..., :3].sum(-1)
    top = rgba[luminance >= 0.9 * luminance.max()]
    assert (top[:, 0] > 1.5 * top[:, 2]).all()


def test_a_preset_reaches_volumes_imported_after_it(scene, addon, vdb, tmp_path):
    """Fire applied before the VDB is imported gives the new volume its flame's glow, once: the artist's
    edits after it stay; a preset without emission turns it off and volumes imported later stay dark."""
    apply_preset("Fire")
    assert scene.tetvol.look_emission
    fire = import_volume(write_plume_vdb(vdb, tmp_path / "a.vdb"))
    bpy.context.view_layer.update()
    f = fire.data.tetvol
    assert (f.emission_grid, f.emission_mode, f.temperature_units) == ("flame", "BLACKBODY", "AUTO")
    f.temperature = 1234.0
    bpy.context.view_layer.update()
    assert f.temperature == 1234.0                                    # given once, not on every update
    hot = import_volume(write_plume_vdb(vdb, tmp_path / "b.vdb", kelvin=True))
    bpy.context.view_layer.update()
    assert hot.data.tetvol.emission_grid == "temperature"
    apply_preset("Thin Smoke")
    assert scene.tetvol.look_emission == "" and f.emission_grid == "" and hot.data.tetvol.emission_grid == ""
    late = import_volume(write_plume_vdb(vdb, tmp_path / "c.vdb"))
    bpy.context.view_layer.update()
    assert late.data.tetvol.emission_grid == ""
