# SPDX-License-Identifier: GPL-3.0-or-later
"""The core builds and runs as a C++ library without Python, and the extension links no
image, volume or threading library that Blender also loads."""
import shutil
import subprocess
from pathlib import Path

import pytest

import tetvol

NATIVE = Path(__file__).resolve().parents[1] / "native"


@pytest.mark.skipif(shutil.which("cmake") is None, reason="cmake not installed")
def test01_core_library_builds_and_passes_without_python(tmp_path):
    build = tmp_path / "build"
    configure = subprocess.run(["cmake", "-S", str(NATIVE), "-B", str(build), "-DCMAKE_BUILD_TYPE=Release",
                                "-DTETVOL_BUILD_PYTHON=OFF", "-DTETVOL_BUILD_TESTS=ON"],
                               capture_output=True, text=True)
    assert configure.returncode == 0, configure.stdout + configure.stderr
    compiled = subprocess.run(["cmake", "--build", str(build), "--parallel", "2"], capture_output=True, text=True)
    assert compiled.returncode == 0, compiled.stdout[-3000:] + compiled.stderr[-3000:]
    cache = (build / "CMakeCache.txt").read_text()
    assert "Python" not in "".join(l for l in cache.splitlines() if l.startswith("TETVOL_BUILD_PYTHON"))
    run = subprocess.run([str(build / "tetvol_core_test")], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "OK (0 failures)" in run.stdout


@pytest.mark.skipif(shutil.which("ldd") is None, reason="ldd not available")
def test02_extension_links_no_oiio_openvdb_or_tbb():
    linked = subprocess.run(["ldd", tetvol._core.__file__], capture_output=True, text=True).stdout.lower()
    for name in ("openimageio", "openvdb", "tbb", "libpython"):
        assert name not in linked, f"_core links {name}:\n{linked}"
