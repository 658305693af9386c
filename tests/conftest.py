# SPDX-License-Identifier: GPL-3.0-or-later
import importlib.util
import os
import sys
from pathlib import Path

import numpy as np
import pytest

TESTS = Path(__file__).resolve().parent
sys.path.insert(0, str(TESTS))

REPO = TESTS.parent
sys.path.insert(1, str(REPO))  # the add-on's pure logic (addon.logic) imports without Blender

# tests/blender needs the bpy module: scripts/test.sh runs it with .venv-blender's Python.
if importlib.util.find_spec("bpy") is None:
    collect_ignore = ["blender"]


def shared_data_dir() -> Path:
    """The shared data sets: $TETVOL_DATA, else ../shared/data beside the repository."""
    env = os.environ.get("TETVOL_DATA")
    return Path(env) if env else REPO.parent / "shared" / "data"


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def data_dir() -> Path:
    path = shared_data_dir()
    if not path.is_dir():
        pytest.skip(f"shared data not found at {path} (set TETVOL_DATA)")
    return path
