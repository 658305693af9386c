#!/usr/bin/env bash
# Sets up everything the tests, the demo and the benchmark need. Safe to run again: it only
# installs what changed and rebuilds the native module incrementally.
#   .venv           the tetvol package (built from native/) with the test and benchmark tools
#   .venv-blender   headless Blender 5.0 (the bpy module) for the add-on's tests and the demo
#   build/extension/tetvol-<version>-linux_x64.zip   the Blender extension (scripts/build_extension.sh)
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

# The bpy module of Blender 5.0 needs Python 3.11 (Blender 4.2 to 5.0 all use 3.11).
find_python311() {
  if [ -n "${PYTHON311:-}" ]; then echo "$PYTHON311"; return; fi
  for candidate in "$PYTHON" python3.11; do
    if "$candidate" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' 2>/dev/null; then
      command -v "$candidate"; return
    fi
  done
  ls -d "${PYENV_ROOT:-$HOME/.pyenv}"/versions/3.11*/bin/python3.11 2>/dev/null | tail -n 1
}
if [ ! -x .venv-blender/bin/python ]; then
  PY311=$(find_python311)
  if [ -z "$PY311" ]; then
    echo "setup: the Blender tests need Python 3.11 for the bpy module (set PYTHON311)" >&2
    exit 1
  fi
  "$PY311" -m venv .venv-blender
fi
.venv-blender/bin/python -m pip install --quiet --disable-pip-version-check -r requirements-blender.txt
# bpy imports X11 client libraries even in the background; install them where they are missing.
if ! .venv-blender/bin/python -c "import bpy" >/dev/null 2>&1; then
  if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
    apt-get update -qq >/dev/null || true
    apt-get install -y -qq libx11-6 libxrender1 libxfixes3 libxi6 libxkbcommon0 libxxf86vm1 libsm6 libgl1 \
      libegl1 >/dev/null || true
  fi
  .venv-blender/bin/python -c "import bpy" || {
    echo "setup: 'import bpy' fails; install the X11 client libraries it names (libx11-6, libxrender1, ...)" >&2
    exit 1
  }
fi
./scripts/build_extension.sh
