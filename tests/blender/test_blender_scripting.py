# SPDX-License-Identifier: GPL-3.0-or-later
"""docs/scripting.md's complete script is scripts/blender_demo.py, and it runs: in a fresh Blender
process with its own user resources, installing the extension zip, it writes a PNG of the volume."""
import os
import subprocess
import sys
import tempfile

from conftest import REPO, extension_zip


def test_scripting_page_shows_the_script_as_it_is():
    page = (REPO / "docs" / "scripting.md").read_text(encoding="utf-8")
    script = (REPO / "scripts" / "blender_demo.py").read_text(encoding="utf-8")
    block = page.split("```python\n", 1)[1].split("```", 1)[0]
    assert block == script


def test_script_renders_in_background_blender(tmp_path):
    out = tmp_path / "demo.png"
    env = dict(os.environ, BLENDER_USER_RESOURCES=tempfile.mkdtemp(prefix="tetvol-script-"))
    run = subprocess.run([sys.executable, str(REPO / "scripts" / "blender_demo.py"), "--install", str(extension_zip()),
                          "--out", str(out), "--size", "160x120"], env=env, capture_output=True, text=True,
                         timeout=600)
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    assert out.is_file()
    import bpy
    bpy.utils.expose_bundled_modules()
    import OpenImageIO as oiio
    import numpy as np
    pixels = np.asarray(oiio.ImageBuf(str(out)).get_pixels(oiio.FLOAT))
    assert pixels.shape == (120, 160, 4)
    # The Fire preset: dark smoke (the world behind the blobs darkened), a lit isosurface, and the flame
    # grid glowing around the lower-left blob: red over blue there (the demo showed plain smoke when its
    # file had no flame grid; the smoke's own glow once drowned the flame).
    grey = pixels[..., :3].mean(-1)
    corner, middle = grey[:10, :10].mean(), grey[40:80, 60:100]
    assert middle.min() < corner - 0.2 and middle.max() > corner
    glow = pixels[78:96, 50:72, :3].mean(axis=(0, 1))
    assert glow[0] > glow[2] + 0.05
