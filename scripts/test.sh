#!/usr/bin/env bash
# Runs every test (sets everything up first): the core and add-on logic in .venv, then the Blender
# extension in headless Blender (.venv-blender, the extension installed from its zip), then the
# tests of the native code against an ASan/UBSan build of it (scripts/sanitize.sh).
# Arguments go to pytest: paths under tests/blender run in Blender, any others in .venv.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
if [ $# -gt 0 ]; then
  case "$1" in
    tests/blender*) exec .venv-blender/bin/python -m pytest "$@" ;;
    *) exec .venv/bin/python -m pytest "$@" ;;
  esac
fi
status=0
.venv/bin/python -m pytest || status=$?
.venv-blender/bin/python -m pytest tests/blender || status=$?
./scripts/sanitize.sh || status=$?
exit $status
