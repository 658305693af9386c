#!/usr/bin/env bash
# On a machine with an NVIDIA GPU: build tetvol (the CUDA backend compiles
# whenever CMake finds nvcc), run the GPU tests (every image against the CPU
# backend), then time 1024^2 frames of Blunt Fin and of the ~1M- and ~5M-tet
# smooth-field meshes into OUT_DIR/performance_gpu.md and .json.
#
#   ./scripts/gpu_check.sh [OUT_DIR]          (default: docs)
#
# It needs no network: it builds with $PYTHON (default python3) and the
# numpy, pybind11, scikit-build-core, cmake and pytest already there, into a
# temporary folder. Blunt Fin is read from $TETVOL_DATA (default
# ../shared/data); without it that scene is skipped.
# Dry run on a machine without a GPU: GPU_DRY_RUN=1 ./scripts/gpu_check.sh /tmp/x
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-docs}"
PYTHON=${PYTHON:-python3}
site=$(mktemp -d)
trap 'rm -rf "$site"' EXIT
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv || echo "(no nvidia-smi)"
"$PYTHON" -m pip install --quiet --disable-pip-version-check --no-build-isolation --no-deps --target "$site" ./native
export PYTHONPATH="$site${PYTHONPATH:+:$PYTHONPATH}" PYTHONUNBUFFERED=1
"$PYTHON" -c "import tetvol, json; print(json.dumps(tetvol.backends()['cuda']))"
"$PYTHON" -m pytest -q -p no:cacheprovider tests/test_cuda.py
if [ -n "${GPU_DRY_RUN:-}" ]; then
  "$PYTHON" -m tetvol.bench.gpu --out "$out" --dry-run --frames 3 --warmup 1 --size 256
else
  "$PYTHON" -m tetvol.bench.gpu --out "$out"
fi
