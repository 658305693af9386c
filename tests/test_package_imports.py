# SPDX-License-Identifier: GPL-3.0-or-later
"""Every module of the package imports on its own, in a fresh interpreter: no import circle hides
behind an import order that happens to work, and no module needs Blender to be imported (the
benchmark's Blender runners import bpy only where they run)."""
import pkgutil
import subprocess
import sys

import pytest

import tetvol


def _modules():
    names = ["tetvol"]
    for info in pkgutil.walk_packages(tetvol.__path__, "tetvol."):
        if info.name.endswith("__main__"):
            continue  # a command, run with python -m (below), not imported
        names.append(info.name)
    return names


MODULES = _modules()


def test_the_package_has_its_modules():
    for name in ("tetvol._core", "tetvol.render", "tetvol.reference", "tetvol.bench.common",
                 "tetvol.bench.cycles_runner", "tetvol.vtk_files"):
        assert name in MODULES, name


@pytest.mark.parametrize("name", MODULES)
def test_module_imports_alone(name):
    # A module loaded twice (a circle through a __main__) shows as one file under two names.
    code = ("import importlib, sys; importlib.import_module(%r); "
            "files = [getattr(m, '__file__', None) for m in list(sys.modules.values())]; "
            "files = [f for f in files if f and '/tetvol/' in f]; "
            "assert len(files) == len(set(files)), sorted(f for f in files if files.count(f) > 1)" % name)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]


def test_benchmark_command_loads_its_main_once():
    code = ("import runpy, sys; sys.argv = ['tetvol.bench', '--help']\n"
            "try:\n    runpy.run_module('tetvol.bench', run_name='__main__', alter_sys=True)\n"
            "except SystemExit:\n    pass\n"
            "assert 'tetvol.bench.__main__' not in sys.modules, 'the command imported itself again'\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
