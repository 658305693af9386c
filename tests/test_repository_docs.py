# SPDX-License-Identifier: GPL-3.0-or-later
"""The repository explains itself: what its code and docs cite (docs/ files, sections of
docs/method.md) exists inside it."""
import re
import subprocess

import pytest
from conftest import REPO

# Files the benchmarks write where they run (scripts/gpu_check.sh on a GPU machine).
WRITTEN_ELSEWHERE = {"docs/performance_gpu.md"}


def tracked_text_files():
    names = subprocess.run(["git", "ls-files"], cwd=REPO, capture_output=True, text=True, check=False).stdout.split()
    if not names:
        pytest.skip("not a git checkout")
    for name in names:
        path = REPO / name
        if path.suffix in {".py", ".h", ".cpp", ".cu", ".md", ".sh", ".toml", ".txt", ".json"} and path.is_file():
            yield name, path.read_text(encoding="utf-8", errors="replace")


def test_cited_docs_exist():
    missing = []
    for name, text in tracked_text_files():
        for cited in set(re.findall(r"docs/[A-Za-z0-9_-]+\.[a-z]+", text)):
            if not (REPO / cited).is_file() and cited not in WRITTEN_ELSEWHERE:
                missing.append((name, cited))
    assert not missing


def test_cited_method_sections_exist():
    headings = {line.lstrip("#").strip() for line in (REPO / "docs" / "method.md").read_text().splitlines()
                if line.startswith("#")}
    wrong = []
    for name, text in tracked_text_files():
        flat = re.sub(r"\s*(//|#)\s*", " ", text)   # a citation may wrap across comment lines
        for section in re.findall(r'docs/method\.md,\s+"([^"]+)"', flat):
            if section not in headings:
                wrong.append((name, section))
        if name != "LICENSE" and re.search(r"§\s*\d|method section \d", text):
            wrong.append((name, "numbered section"))
    assert not wrong
