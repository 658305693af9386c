#!/usr/bin/env bash
# Sets everything up, then renders the demo through the Blender extension in headless Blender:
# scripts/blender_demo.py writes its own OpenVDB file, imports it as a Volume object and renders
# it with the TETVOL engine into demo.png (extra arguments go to the script, e.g. --size 1280x960).
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
export BLENDER_USER_RESOURCES
BLENDER_USER_RESOURCES=$(mktemp -d)   # a throw-away Blender user folder: nothing lands in ~/.config
trap 'rm -rf "$BLENDER_USER_RESOURCES"' EXIT
.venv-blender/bin/python scripts/blender_demo.py --install build/extension/tetvol-*.zip --out demo.png "$@"
