#!/usr/bin/env bash
# On a machine with an NVIDIA GPU: build (the CUDA backend compiles whenever
# nvcc is found), run the GPU tests (they compare every image with the CPU
# backend), then time 1024^2 frames of Blunt Fin and of the ~1M and ~5M-tet
# smooth-field meshes into docs/performance_gpu.md and .json.
#   ./scripts/gpu_check.sh [OUT_DIR]      (default docs; data: $TETVOL_DATA or ../shared/data)
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-docs}"
./scripts/setup.sh
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv || true
.venv/bin/python -c "import tetvol, json; print(json.dumps(tetvol.backends()['cuda']))"
.venv/bin/python -m pytest -q tests/test_cuda.py
.venv/bin/python -m tetvol.bench.gpu --out "$out"
