#!/usr/bin/env bash
# Sets everything up, then renders the demo scene (made from scratch, no data
# files needed) through the command line into demo.png.
set -euo pipefail
cd "$(dirname "$0")/.."
./scripts/setup.sh
.venv/bin/python -m tetvol demo --out demo.png "$@"
