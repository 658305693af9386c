# SPDX-License-Identifier: GPL-3.0-or-later
"""Bad input gives a clear report in Blender and no crash; cancellation returns promptly; a missing
native module leaves the add-on registered and says why."""
import sys
import time

import bpy
import numpy as np
import pytest
from blender_helpers import add_camera, import_volume, write_vdb


@pytest.fixture
def box(scene, vdb, tmp_path):
    path = write_vdb(vdb, tmp_path / "box.vdb", np.full((6, 6, 6), 0.5, np.float32))
    obj = import_volume(path)
    return obj


def render_error(scene) -> str:
    scene.render.filepath = "/tmp/tetvol-should-not-exist.png"
    with pytest.raises(RuntimeError) as info:
        bpy.ops.render.render(write_still=True)
    return str(info.value)


def test_no_camera(scene, box):
    assert "no camera" in render_error(scene)


def test_nothing_to_render(scene):
    add_camera(scene, (0, -5, 0), (0, 0, 0))
    message = render_error(scene)
    assert message.count("nothing to render") == 1, message  # once in the error a script gets


def test_stats_count_active_voxels_and_say_what_happened(scene, box, addon):
    """The 6^3 box: 216 active voxels (not the padded 8^3 box that is read); a scene of imported meshes
    only has no conversion to call cached."""
    add_camera(scene, (0.25, -5, 0.25), (0.25, 0.25, 0.25))
    prepared = addon.frame.prepare(bpy.context.evaluated_depsgraph_get(), scene, 32, 24)
    assert prepared.stats["voxels"] == 216 and "216 active voxels" in addon.frame.summary(prepared.stats)
    mesh_only = dict(prepared.stats, objects=[], voxels=0, converted=False)
    assert "cached" not in addon.frame.summary(mesh_only) and "voxels" not in addon.frame.summary(mesh_only)




def test_missing_vdb_file(scene, box, tmp_path):
    add_camera(scene, (0.25, -5, 0.25), (0.25, 0.25, 0.25))
    box.data.filepath = str(tmp_path / "gone.vdb")
    message = render_error(scene)
    assert "'box'" in message and "gone.vdb" in message


def test_empty_grid(scene, vdb, tmp_path):
    grid = vdb.FloatGrid()
    grid.name = "density"
    vdb.write(str(tmp_path / "empty.vdb"), grids=[grid])
    import_volume(tmp_path / "empty.vdb")
    add_camera(scene, (0, -5, 0), (0, 0, 0))
    message = render_error(scene)
    assert "empty" in message and "density" in message


def test_non_float_grid(scene, vdb, tmp_path):
    grid = vdb.BoolGrid()
    grid.name = "mask"
    grid.copyFromArray(np.ones((4, 4, 4), bool))
    vdb.write(str(tmp_path / "mask.vdb"), grids=[grid])
    obj = import_volume(tmp_path / "mask.vdb")
    add_camera(scene, (0, -5, 0), (0, 0, 0))
    assert "no float or vector grid" in render_error(scene)
    obj.data.tetvol.grid = "mask"
    assert "float grids" in render_error(scene)


def test_panoramic_camera_says_it_is_not_supported(scene, box):
    cam = add_camera(scene, (0.25, -5, 0.25), (0.25, 0.25, 0.25))
    cam.data.type = "PANO"
    message = render_error(scene)
    assert "camera 'Camera': panoramic cameras are not supported" in message and "attribute" not in message


def test_ordinary_mesh_objects_are_named_in_a_warning(scene, box, addon):
    add_camera(scene, (0.25, -5, 0.25), (0.25, 0.25, 0.25))
    bpy.ops.mesh.primitive_cube_add(size=0.2, location=(2.0, 0.0, 0.0))
    prepared = addon.frame.prepare(bpy.context.evaluated_depsgraph_get(), scene, 32, 24)
    assert any("1 object not rendered ('Cube')" in w and "Volume objects" in w for w in prepared.stats["warnings"])
    bpy.context.active_object.hide_render = True
    prepared = addon.frame.prepare(bpy.context.evaluated_depsgraph_get(), scene, 32, 24)
    assert not prepared.stats["warnings"]


def test_operator_reports_and_keeps_the_scene(scene, box):
    objects = set(bpy.data.objects.keys())
    with pytest.raises(RuntimeError, match="no camera"):
        bpy.ops.tetvol.render_image()
    assert set(bpy.data.objects.keys()) == objects


def test_bad_mesh_file_import(scene, tmp_path):
    bad = tmp_path / "bad.vtu"
    bad.write_text("not a mesh")
    with pytest.raises(RuntimeError, match="bad.vtu"):
        bpy.ops.tetvol.import_mesh(filepath=str(bad))


def test_cancel_returns_promptly(scene, box, addon, monkeypatch):
    add_camera(scene, (0.25, -5, 0.25), (0.25, 0.25, 0.25))
    scene.tetvol.samples = "16"   # 2560 x 1920 rays: many tiles, so the frame cannot finish before a poll
    prepared = addon.frame.prepare(bpy.context.evaluated_depsgraph_get(), scene, 640, 480)
    calls = []
    start = time.perf_counter()
    _, _, _, cancelled = addon.frame.render(prepared, cancel=lambda: calls.append(1) or True)
    assert cancelled and calls and time.perf_counter() - start < 2.0
    # and through the engine: test_break answering True ends render() without an error or a crash
    monkeypatch.setattr(addon.engine.TETVOL_RenderEngine, "test_break", lambda self: True, raising=False)
    scene.render.filepath = "/tmp/tetvol-cancel.png"
    assert bpy.ops.render.render(write_still=False) == {"FINISHED"}


def test_missing_native_module_keeps_addon_registered(scene, box, addon, monkeypatch):
    add_camera(scene, (0.25, -5, 0.25), (0.25, 0.25, 0.25))
    monkeypatch.setitem(sys.modules, "tetvol", None)   # import tetvol now raises ImportError
    ok, message = addon.native.status()
    assert not ok and "not available" in message
    import addon_utils
    from conftest import MODULE
    addon_utils.disable(MODULE, default_set=True)
    assert addon_utils.enable(MODULE, default_set=True) is not None   # registers without the native module
    bpy.context.scene.render.engine = "TETVOL"
    assert "not available" in render_error(bpy.context.scene)
