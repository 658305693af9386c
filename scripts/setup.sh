#!/usr/bin/env bash
# Sets up .venv with the tetvol package (built from native/) and everything the
# tests, the demo and the benchmark need. Safe to run again: it only installs
# what changed, and rebuilds the native module incrementally.
set -euo pipefail
cd "$(dirname "$0")/.."

PYTHON=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  "$PYTHON" -m venv .venv
fi
.venv/bin/python -m pip install --quiet --disable-pip-version-check -r requirements-dev.txt
# --no-build-isolation reuses the build tools just installed and keeps the
# CMake build folder (native/build) between runs.
.venv/bin/python -m pip install --quiet --disable-pip-version-check --no-build-isolation ./native
.venv/bin/python -c "import tetvol; print('tetvol', tetvol.__version__, 'ready in .venv')"
