# SPDX-License-Identifier: GPL-3.0-or-later
"""The extension as a user meets it: installed from the zip, panels, presets (user and built-in),
.blend persistence of the transfer function and isosurfaces, and the manifest checked by Blender's
own validator."""
import glob
import os

import bpy
import numpy as np
import pytest
from blender_helpers import add_camera, import_volume, render_exr, write_fire_vdb, write_vdb
from conftest import MODULE, REPO, extension_zip


def test_extension_installed_from_zip_registers_engine_and_operators(addon, tetvol):
    assert MODULE in [a.module for a in bpy.context.preferences.addons]
    bpy.context.scene.render.engine = "TETVOL"   # TypeError if the engine were not registered
    for name in ("render_image", "convert", "import_mesh", "preset_add", "isosurface_add", "tf_init"):
        assert hasattr(bpy.ops.tetvol, name)
    assert addon.native.status()[0]
    assert "TETVOL" in bpy.types.RENDER_PT_format.COMPAT_ENGINES
    assert "TETVOL" in bpy.types.RENDER_PT_color_management.COMPAT_ENGINES


def test_blender_validates_manifest_and_zip(addon):
    import bl_pkg
    assert bl_pkg.cli_extension(["validate", str(REPO)]) == 0
    assert bl_pkg.cli_extension(["validate", str(extension_zip())]) == 0
    import zipfile
    names = zipfile.ZipFile(extension_zip()).namelist()
    assert "__init__.py" in names and "blender_manifest.toml" in names
    assert not [n for n in names if n.startswith(("native/", "tests/", "docs/", "scripts/", ".")) or "__pycache__" in n]
    assert any(n.startswith("wheels/tetvol-") and "cp311" in n for n in names)


def test_extension_ships_the_api_and_addon_without_the_benchmark(addon):
    """The wheels in the zip hold tetvol's API but neither tetvol.bench nor the float64 reference (what an
    artist installs runs no benchmark and needs no oracle; pip install ./native keeps both)."""
    import io
    import zipfile
    archive = zipfile.ZipFile(extension_zip())
    wheels = [n for n in archive.namelist() if n.startswith("wheels/tetvol-")]
    assert len(wheels) == 2
    for wheel in wheels:
        inner = zipfile.ZipFile(io.BytesIO(archive.read(wheel))).namelist()
        assert not [n for n in inner if n.startswith(("tetvol/bench", "tetvol/reference"))], wheel
        for module in ("render", "scene", "io", "plot3d", "grid", "emission"):
            assert f"tetvol/{module}.py" in inner, (wheel, module)
    for source in (REPO / "addon").rglob("*.py"):
        assert "tetvol.bench" not in source.read_text(encoding="utf-8"), source


class MockLayout:
    """Records UILayout calls, checking each name and property against Blender's RNA, as draw() would fail on a wrong name."""

    def __init__(self, calls):
        self.calls = calls
        self.enabled = True
        self.active = True

    def __getattr__(self, name):
        function = bpy.types.UILayout.bl_rna.functions.get(name)
        if function is None:
            raise AttributeError(f"UILayout has no function {name!r}")

        def call(*args, **kwargs):
            self.calls.append(name)
            if name in ("prop", "prop_enum", "prop_search", "template_color_ramp", "template_curve_mapping",
                        "template_list"):
                data, prop = (args[0], args[1]) if name != "template_list" else (args[2], args[3])
                assert prop in data.bl_rna.properties, f"{name}: {type(data).__name__} has no property {prop!r}"
            if name == "operator":
                idname = args[0]
                module, _, op = idname.partition(".")
                assert hasattr(getattr(bpy.ops, module), op), f"no operator {idname}"
            parameters = {p.identifier for p in function.parameters}
            unknown = set(kwargs) - parameters
            assert not unknown, f"{name}: unknown keyword(s) {unknown}"
            if name in ("row", "column", "box", "split", "column_flow", "grid_flow"):
                return MockLayout(self.calls)
            return None
        return call


def draw_panels(addon, context):
    calls = []
    for panel_class in addon.ui.classes:
        if not issubclass(panel_class, bpy.types.Panel) or not panel_class.poll(context):
            continue
        fake = type("FakePanel", (), {"layout": MockLayout(calls)})()
        panel_class.draw(fake, context)
    return calls


def test_panels_draw_with_valid_rna_names(scene, addon):
    context = bpy.context
    item = scene.tetvol.isosurfaces.add()
    item.value = 0.3
    calls = draw_panels(addon, context)
    assert "template_color_ramp" in calls and "template_curve_mapping" in calls and "template_list" in calls


def test_panel_offers_creation_before_the_tree_exists(addon):
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.context.scene.render.engine = "TETVOL"
    calls = []
    fake = type("FakePanel", (), {"layout": MockLayout(calls)})()
    addon.ui.TETVOL_PT_transfer_function.draw(fake, bpy.context)
    assert calls == ["operator"]


def _edit_settings(scene):
    s = scene.tetvol
    cr = s.tf_tree.nodes["Colour"].color_ramp
    cr.elements[0].color = (0.1, 0.2, 0.3, 1.0)
    cr.elements.new(0.4).color = (0.9, 0.1, 0.1, 1.0)
    cr.interpolation = "EASE"
    points = s.tf_tree.nodes["Opacity"].mapping.curves[0].points
    points.new(0.6, 0.2)
    s.tf_tree.nodes["Opacity"].mapping.update()
    s.density, s.mode, s.samples, s.early_termination = 3.5, "EXACT", "4", 0.95
    for value in (0.25, 0.75):
        item = s.isosurfaces.add()
        item.value, item.color, item.opacity = value, (value, 0.5, 0.2), 0.6


def _snapshot(scene, addon, quality=True):
    s = scene.tetvol
    look = (addon.tf_nodes.state(s), s.density, s.ambient, s.light_mode,
            [(round(i.value, 6), tuple(round(c, 6) for c in i.color), round(i.opacity, 6)) for i in s.isosurfaces])
    return look + ((s.mode, s.samples, round(s.early_termination, 6)) if quality else ())


def _quality(scene):
    s = scene.tetvol
    return s.mode, s.samples, s.split, s.use_early_termination, round(s.early_termination, 6)


def _set_quality(scene):
    s = scene.tetvol
    s.mode, s.samples, s.split, s.use_early_termination, s.early_termination = "EXACT", "16", "5", False, 0.9


def test_user_preset_round_trip(scene, addon):
    _edit_settings(scene)
    before = _snapshot(scene, addon)
    assert bpy.ops.tetvol.preset_add(name="Round Trip") == {"FINISHED"}
    files = glob.glob(os.path.join(bpy.utils.user_resource("SCRIPTS"), "presets", "tetvol", "render", "*.py"))
    assert [os.path.basename(f) for f in files] == ["Round_Trip.py"]
    bpy.ops.wm.read_homefile(use_empty=True)
    scene = bpy.context.scene
    scene.render.engine = "TETVOL"
    assert _snapshot(scene, addon, quality=False) != before[:5]
    _set_quality(scene)
    assert bpy.ops.script.execute_preset(filepath=files[0], menu_idname="TETVOL_PT_presets") == {"FINISHED"}
    assert _snapshot(scene, addon, quality=False) == before[:5]
    assert _quality(scene) == ("EXACT", "16", "5", False, 0.9)   # a preset is a look: quality stays
    # the menu's minus button: removes the preset applied last
    assert bpy.ops.tetvol.preset_add(name="Round Trip", remove_active=True) == {"FINISHED"}
    assert not os.path.exists(files[0])


def test_builtin_presets_are_found_and_apply(scene, addon):
    names = sorted(os.path.basename(p) for p in glob.glob(os.path.join(addon.presets.PRESET_ROOT, "presets",
                                                                       "tetvol", "render", "*.py")))
    assert len(names) >= 4, names
    for name in names:
        path = bpy.utils.preset_find(name[:-3], "tetvol/render")
        assert path, name
        assert bpy.ops.script.execute_preset(filepath=path, menu_idname="TETVOL_PT_presets") == {"FINISHED"}
        assert bpy.context.scene.tetvol.tf_tree is not None


def test_every_setting_says_what_it_does(scene):
    """Each TetVol setting an artist sees has a tooltip, and no jargon of the method in its name."""
    for owner in (scene.tetvol, scene.tetvol.isosurfaces.add()):
        for prop in owner.bl_rna.properties:
            if prop.identifier in ("rna_type", "name", "isosurfaces", "isosurface_index"):
                continue
            assert prop.description, f"{owner.bl_rna.identifier}.{prop.identifier} has no description"
            text = prop.name + prop.description + "".join(
                item.name + item.description for item in getattr(prop, "enum_items", ()))
            assert "psi" not in text.lower() and "Kuhn" not in text, (prop.identifier, text)


def test_operator_tooltips_are_one_line():
    for name in ("render_image", "import_mesh", "convert", "tf_init", "isosurface_add", "preset_add"):
        description = getattr(bpy.ops.tetvol, name).get_rna_type().description
        assert description and "\n" not in description and "    " not in description, (name, description)


BUILTIN_PRESETS = ("Dense Cloud", "Explosion", "Fire", "Isosurface in Haze", "Lit Smoke", "Scientific Viridis",
                   "Thin Smoke")


def test_builtin_presets_by_their_names_as_the_docs_call_them(scene, addon):
    """docs/scripting.md's call, with the names the panel shows (several words, spaces); none of them
    touches the quality settings."""
    _set_quality(scene)
    for name in BUILTIN_PRESETS:
        path = bpy.utils.preset_find(name, "tetvol/render", display_name=True)
        assert path, name
        assert bpy.ops.script.execute_preset(filepath=path, menu_idname="TETVOL_PT_presets") == {"FINISHED"}
        assert _quality(scene) == ("EXACT", "16", "5", False, 0.9), name


@pytest.mark.parametrize("peak", [5.7, 57.0, 5700.0])
def test_preset_isosurface_lands_in_this_data_range(scene, addon, vdb, tmp_path, peak):
    """"Isosurface in Haze" places its surface at the same fraction of any data's range, so a blob
    peaking at 5.7, 57 or 5700 shows the same surface over the haze."""
    n = 24
    x = np.linspace(-1.0, 1.0, n)
    blob = peak * np.exp(-4.0 * (x[:, None, None] ** 2 + x[None, :, None] ** 2 + x[None, None, :] ** 2))
    import_volume(write_vdb(vdb, tmp_path / "blob.vdb", blob.astype(np.float32), voxel_size=0.1))
    centre = (n - 1) * 0.1 / 2
    add_camera(scene, (centre, centre, centre + 6.0), (centre, centre, centre), kind="ORTHO", ortho_scale=3.0)
    path = bpy.utils.preset_find("Isosurface in Haze", "tetvol/render", display_name=True)
    assert bpy.ops.script.execute_preset(filepath=path, menu_idname="TETVOL_PT_presets") == {"FINISHED"}
    low, high = addon.frame.data_range(scene, bpy.context.evaluated_depsgraph_get())
    assert (low, high) == pytest.approx((0.0, float(np.float32(blob.max()))))
    value = scene.tetvol.isosurfaces[0].value
    assert value == pytest.approx(0.21 * high, rel=1e-5)
    image = render_exr(scene, tmp_path / "haze.exr")
    h, w = image.shape[:2]
    yy, xx = np.mgrid[0:h, 0:w]
    radius = np.hypot((xx + 0.5 - w / 2) * 3.0 / w, (yy + 0.5 - h / 2) * 3.0 / w)
    surface = np.sqrt(np.log(peak / value) / 4.0)   # where the blob equals the isovalue
    assert np.all(image[..., 3][radius < surface - 0.1] > 0.99)
    assert np.all(image[..., 3][(radius > surface + 0.1) & (radius < 1.0)] < 0.9)   # haze, not a cube


def test_blend_file_keeps_transfer_function_and_isosurfaces(scene, addon, tmp_path):
    _edit_settings(scene)
    before = _snapshot(scene, addon)
    path = str(tmp_path / "saved.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.read_homefile(use_empty=True)
    bpy.ops.wm.open_mainfile(filepath=path)
    scene = bpy.context.scene
    assert scene.tetvol.tf_tree is not None and scene.tetvol.tf_tree.users >= 1
    assert _snapshot(scene, addon) == before


@pytest.mark.parametrize("interpolation,color_mode", [("LINEAR", "RGB"), ("EASE", "RGB"), ("B_SPLINE", "RGB"),
                                                      ("CARDINAL", "RGB"), ("CONSTANT", "RGB"), ("LINEAR", "HSV")])
def test_ramp_and_curve_become_a_transfer_function_within_tolerance(scene, addon, interpolation, color_mode):
    """Blender's own ColorRamp.evaluate and CurveMapping.evaluate against the fitted TF, densely."""
    s = scene.tetvol
    cr = s.tf_tree.nodes["Colour"].color_ramp
    cr.color_mode, cr.interpolation = color_mode, interpolation
    for position, color in ((0.3, (0.9, 0.1, 0.2, 1)), (0.55, (0.1, 0.8, 0.3, 1)), (0.8, (0.2, 0.3, 1.0, 1))):
        cr.elements.new(position).color = color
    mapping = s.tf_tree.nodes["Opacity"].mapping
    points = mapping.curves[0].points
    points[0].location, points[1].location = (0.0, 0.0), (1.0, 0.6)
    points.new(0.35, 0.9).handle_type = "AUTO"
    points.new(0.7, 0.1).handle_type = "VECTOR"
    mapping.update()
    s.density = 2.5
    low, high = -3.0, 5.0
    tf = addon.tf_nodes.transfer_function(s, low, high)
    mapping.initialize()
    u = np.linspace(0.0, 1.0, 4001)
    if interpolation == "CONSTANT":   # away from the jumps, where the colour is defined either way
        stops = np.array([e.position for e in cr.elements])
        u = u[np.min(np.abs(u[:, None] - stops[None, :]), axis=1) > 1e-3]
    want = np.array([[*cr.evaluate(v)[:3], 2.5 * mapping.evaluate(mapping.curves[0], v)] for v in u])
    got = tf.evaluate(low + u * (high - low))
    tolerance = addon.logic.transfer.TOLERANCE
    assert np.abs(got[:, :3] - want[:, :3]).max() <= tolerance * 1.05
    assert np.abs(got[:, 3] - want[:, 3]).max() <= tolerance * 1.05 * want[:, 3].max()
    assert len(tf) <= addon.logic.transfer.MAX_POINTS


def test_film_and_world_panels_are_offered_for_tetvol(scene, addon):
    """Film > Transparent and the world's background colour, which the render uses, have panels."""
    assert addon.ui.TETVOL_PT_film.poll(bpy.context)
    calls = []
    fake = type("FakePanel", (), {"layout": MockLayout(calls)})()
    addon.ui.TETVOL_PT_film.draw(fake, bpy.context)
    assert calls[0] == "prop"
    scene.world = bpy.data.worlds.new("World")
    scene.render.film_transparent = False
    context = type("Context", (), {"engine": "TETVOL", "world": scene.world, "scene": scene})()
    assert addon.ui.TETVOL_PT_world.poll(context)
    calls.clear()
    addon.ui.TETVOL_PT_world.draw(fake, context)
    assert calls.count("prop") == 2 and "label" not in calls      # Color and Strength of its Background node
    tree = scene.world.node_tree
    tree.links.new(tree.nodes.new("ShaderNodeTexSky").outputs["Color"], tree.nodes["Background"].inputs["Color"])
    calls.clear()
    addon.ui.TETVOL_PT_world.draw(fake, context)
    assert calls.count("prop") == 1 and "label" in calls          # world.color, and why
    assert "TETVOL" in bpy.types.WORLD_PT_context_world.COMPAT_ENGINES


def test_volume_panel_draws_the_emission_settings(scene, addon):
    volume = bpy.data.volumes.new("Fire")
    context = type("Context", (), {"engine": "TETVOL", "volume": volume, "scene": scene})()
    assert addon.ui.TETVOL_PT_volume.poll(context)
    for mode, expected in (("BLACKBODY", 4), ("COLOR", 2), ("RAMP", 1)):
        volume.tetvol.emission_grid, volume.tetvol.emission_mode = "flame", mode
        calls = []
        addon.ui.TETVOL_PT_volume.draw(type("FakePanel", (), {"layout": MockLayout(calls)})(), context)
        assert calls.count("prop_search") == 2 and calls.count("prop") == 1 + expected
    assert "operator" in calls                      # the ramp is created by a button, not by draw()
    addon.tf_nodes.ensure_emission_tree(volume.tetvol)
    calls = []
    addon.ui.TETVOL_PT_volume.draw(type("FakePanel", (), {"layout": MockLayout(calls)})(), context)
    assert "template_color_ramp" in calls and "operator" not in calls
    for prop in volume.tetvol.bl_rna.properties:
        if prop.identifier not in ("rna_type", "name"):
            assert prop.description, prop.identifier


def test_fire_presets_light_the_flame_grid_and_others_leave_it(scene, addon, vdb, tmp_path):
    """Fire sets every scene volume that has a flame (or temperature, heat) grid to glow as a
    blackbody; a volume without one is left alone, and a preset without emission turns the glow off
    (switching from Fire to a smoke preset left the flame glowing), keeping its settings."""
    fire = import_volume(write_fire_vdb(vdb, tmp_path / "fire.vdb"))
    smoke = import_volume(write_vdb(vdb, tmp_path / "smoke.vdb", np.full((4, 4, 4), 0.5, np.float32)))

    def apply(name):
        path = bpy.utils.preset_find(name, "tetvol/render", display_name=True)
        assert bpy.ops.script.execute_preset(filepath=path, menu_idname="TETVOL_PT_presets") == {"FINISHED"}

    apply("Fire")
    f = fire.data.tetvol
    assert (f.emission_grid, f.emission_mode, f.temperature, f.temperature_units) == ("flame", "BLACKBODY", 3000.0, "AUTO")
    assert smoke.data.tetvol.emission_grid == ""
    f.temperature = 1234.0
    apply("Thin Smoke")
    assert (f.emission_grid, f.temperature) == ("", 1234.0)
    apply("Explosion")
    assert f.temperature == 4000.0
    # a user preset saved with the fire volume active keeps its emission
    bpy.context.view_layer.objects.active = fire
    f.blackbody_intensity = 0.4
    assert bpy.ops.tetvol.preset_add(name="My Fire") == {"FINISHED"}
    f.emission_grid, f.blackbody_intensity = "", 1.0
    apply("My Fire")
    assert (f.emission_grid, round(f.blackbody_intensity, 6)) == ("flame", 0.4)
