# SPDX-License-Identifier: GPL-3.0-or-later
"""The extension manifest follows Blender's rules and names exactly the wheels the build makes.
(Blender's own validator also runs on it: scripts/build_extension.sh and tests/blender.)"""
import re
import tomllib

from conftest import REPO


def manifest() -> dict:
    return tomllib.loads((REPO / "blender_manifest.toml").read_text(encoding="utf-8"))


def native_version() -> str:
    return tomllib.loads((REPO / "native" / "pyproject.toml").read_text(encoding="utf-8"))["project"]["version"]


def test_required_fields_and_rules():
    m = manifest()
    assert m["schema_version"] == "1.0.0"
    assert m["id"] == "tetvol" and m["type"] == "add-on"
    assert m["version"] == native_version()
    assert re.fullmatch(r"\d+\.\d+\.\d+", m["blender_version_min"]) and m["blender_version_min"] == "4.2.0"
    assert m["license"] == ["SPDX:GPL-3.0-or-later"]
    assert len(m["tagline"]) <= 64 and m["tagline"][-1] not in ".,;:!?"
    assert m["platforms"] == ["linux-x64"]
    assert set(m["permissions"]) == {"files"} and len(m["permissions"]["files"]) <= 64
    assert (REPO / "__init__.py").is_file() and (REPO / "LICENSE").is_file()


def test_wheels_are_the_native_build_and_the_pinned_requirements():
    m = manifest()
    version = native_version()
    expected = [f"./wheels/tetvol-{version}-{tag}-{tag}-manylinux_2_34_x86_64.whl" for tag in ("cp311", "cp313")]
    for line in (REPO / "requirements-extension.txt").read_text().splitlines():
        line = line.split("#")[0].strip()
        if line:
            name, pinned = line.split("==")
            expected.append(f"./wheels/{name.replace('-', '_')}-{pinned}-py3-none-any.whl")
    assert m["wheels"] == expected
    assert not any("abi3" in w for w in m["wheels"])


def test_zip_excludes_everything_blender_does_not_need():
    patterns = manifest()["build"]["paths_exclude_pattern"]
    for needed in ("/native/", "/tests/", "/docs/", "/scripts/", "/tools/", "/build/", ".*", "__pycache__/"):
        assert needed in patterns
