# SPDX-License-Identifier: GPL-3.0-or-later
"""Headless Blender (the bpy module in .venv-blender) with the extension installed from the built zip.

Run with ``.venv-blender/bin/python -m pytest tests/blender`` (``scripts/test.sh`` does). Each run gets
its own user resources folder, so nothing touches ~/.config/blender; the zip is installed and enabled
once per session, as a user would, and its wheel supplies the tetvol package.
"""
import glob
import os
import sys
import tempfile
from pathlib import Path

import pytest

USER_RESOURCES = tempfile.mkdtemp(prefix="tetvol-blender-")
os.environ["BLENDER_USER_RESOURCES"] = USER_RESOURCES  # before bpy is imported

bpy = pytest.importorskip("bpy", reason="the Blender tests run in .venv-blender (scripts/test.sh)")
import numpy as np  # noqa: E402  (Blender's numpy, after bpy)

TESTS = Path(__file__).resolve().parent.parent
REPO = TESTS.parent
sys.path.insert(0, str(TESTS))
MODULE = "bl_ext.user_default.tetvol"


def extension_zip() -> Path:
    zips = sorted(glob.glob(str(REPO / "build" / "extension" / "tetvol-*.zip")))
    if not zips:
        pytest.exit("no extension zip in build/extension: run ./scripts/setup.sh", returncode=2)
    return Path(zips[-1])


def shared_data_dir() -> Path:
    env = os.environ.get("TETVOL_DATA")
    return Path(env) if env else REPO.parent / "shared" / "data"


@pytest.fixture(scope="session")
def addon():
    """The enabled extension's ``addon`` package (installed from the zip, wheels extracted)."""
    result = bpy.ops.extensions.package_install_files(filepath=str(extension_zip()), repo="user_default",
                                                      enable_on_install=True)
    assert result == {"FINISHED"}
    import importlib
    return importlib.import_module(MODULE + ".addon")


@pytest.fixture(scope="session")
def tetvol(addon):
    """The native package, from the wheel the extension installed (not from any other environment)."""
    import tetvol as module
    assert "extensions" in module.__file__, module.__file__
    return module


@pytest.fixture(scope="session")
def vdb():
    bpy.utils.expose_bundled_modules()
    import openvdb
    return openvdb


@pytest.fixture
def scene(addon):
    """An empty scene with the TetVol engine, a 64x48 image and the transfer function created."""
    bpy.ops.wm.read_homefile(use_empty=True)
    addon.logic.conversion.CACHE.clear()
    sc = bpy.context.scene
    sc.render.engine = "TETVOL"
    sc.render.resolution_x, sc.render.resolution_y, sc.render.resolution_percentage = 64, 48, 100
    sc.view_settings.view_transform = "Standard"
    sc.render.film_transparent = True   # compare premultiplied RGBA, no world colour behind
    bpy.ops.tetvol.tf_init()
    # Most tests compare with tetvol.render's emission and absorption: Own Glow. The default look (grey
    # smoke lit by the scene's lights) has its own tests (test_blender_lit.py, test_blender_versioning.py),
    # which unset this (use_default_look).
    sc.tetvol.volume_light = "EMISSION"
    return sc


def use_default_look(scene):
    """Unsets what the scene fixture set, so that the scene's Volume Light is the add-on's default."""
    stored = scene.bl_system_properties_get()["tetvol"]
    if "volume_light" in stored.keys():
        del stored["volume_light"]


@pytest.fixture(scope="session")
def smoke_vdb() -> Path:
    path = shared_data_dir() / "smoke.vdb"
    if not path.is_file():
        pytest.skip(f"shared data not found at {path} (set TETVOL_DATA)")
    return path


