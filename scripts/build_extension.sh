#!/usr/bin/env bash
# Builds the Blender extension zip: the native wheels (cp311 for Blender 4.2-5.0 from .venv,
# cp313 for Blender 5.1+ from python3.13 or $PYTHON313), repaired by auditwheel to their honest
# manylinux tag, then packed and validated by Blender's own extension tool (blender_ext.py from
# the bpy module in .venv-blender, run with plain Python). Run by scripts/setup.sh.
set -euo pipefail
cd "$(dirname "$0")/.."

PLATFORM_TAG=manylinux_2_34_x86_64   # what `auditwheel show` reports for a build on Debian 12
rm -rf build/wheelhouse && mkdir -p build/wheelhouse wheels build/extension

# The extension ships the API and the add-on's needs only: the benchmark (tetvol.bench, with its
# Cycles runner and VTK peer) and the float64 reference renderer (tetvol.reference, the tests'
# oracle) stay in the developers' install (pip install ./native).
LEAN=(-C 'wheel.exclude=tetvol/bench/**' -C 'wheel.exclude=tetvol/reference.py')
.venv/bin/python -m pip wheel --quiet --disable-pip-version-check --no-build-isolation --no-deps ./native -w build/wheelhouse "${LEAN[@]}"

find_python313() {
  # python3.13 on PATH (a pyenv shim only counts if it runs), else a pyenv-installed 3.13.
  if [ -n "${PYTHON313:-}" ]; then echo "$PYTHON313"; return; fi
  if python3.13 --version >/dev/null 2>&1; then command -v python3.13; return; fi
  ls -d "${PYENV_ROOT:-$HOME/.pyenv}"/versions/3.13*/bin/python3.13 2>/dev/null | tail -n 1
}
PY313=$(find_python313)
if [ -z "$PY313" ]; then
  echo "build_extension: no python3.13 found (set PYTHON313): it builds the wheel for Blender 5.1+" >&2
  exit 1
fi
if [ ! -x build/venv-cp313/bin/python ]; then
  "$PY313" -m venv build/venv-cp313
fi
build/venv-cp313/bin/python -m pip install --quiet --disable-pip-version-check "scikit-build-core>=0.10" "pybind11>=2.12"
build/venv-cp313/bin/python -m pip wheel --quiet --disable-pip-version-check --no-build-isolation --no-deps ./native -w build/wheelhouse "${LEAN[@]}"

rm -f wheels/*.whl
.venv/bin/python -m pip download --quiet --disable-pip-version-check --only-binary=:all: --no-deps \
  -r requirements-extension.txt -d wheels
for wheel in build/wheelhouse/tetvol-*.whl; do
  PATH="$PWD/.venv/bin:$PATH" .venv/bin/auditwheel repair --plat "$PLATFORM_TAG" -w wheels "$wheel" >build/auditwheel.log 2>&1 || { cat build/auditwheel.log; exit 1; }
done

BPY_DIR=$(.venv-blender/bin/python -c "import importlib.util as u; print(u.find_spec('bpy').submodule_search_locations[0])")
BLENDER_EXT=$(ls "$BPY_DIR"/*/scripts/addons_core/bl_pkg/cli/blender_ext.py | head -n 1)
VALID_TAGS=$(dirname "$BLENDER_EXT")/../../../modules/_bpy_internal/extensions/tags.py
rm -f build/extension/*.zip
.venv-blender/bin/python "$BLENDER_EXT" validate .
.venv-blender/bin/python "$BLENDER_EXT" build --source-dir . --output-dir build/extension \
  --valid-tags "$VALID_TAGS" --split-platforms
for zip in build/extension/*.zip; do
  .venv-blender/bin/python "$BLENDER_EXT" validate "$zip"
done
ls build/extension/*.zip
