#!/usr/bin/env bash
# Builds the native core with AddressSanitizer and UndefinedBehaviorSanitizer (host code, CUDA off;
# CMake option TETVOL_SANITIZE) in native/build/sanitize, then runs the C++ core test and the tests
# of the native code (mesh validation, preprocessing, psi, grids, readers, scalar and packet
# rendering, shadow maps) against that build, with the ASan runtime preloaded into .venv's Python. Any sanitizer
# report fails the run (exit status 1; the reports are repeated at the end).
#   ./scripts/sanitize.sh                  the default subset below
#   ./scripts/sanitize.sh tests/test_psi.py -k lookup   other pytest arguments instead
# Skips (exit 0, with a message) only when the compiler has no ASan or UBSan runtime.
# Environment: TETVOL_SANITIZE_CXX (a GCC, default g++, whose runtime is preloaded),
# TETVOL_SANITIZE_PYTHON (default .venv/bin/python, which scripts/setup.sh makes),
# TETVOL_TEST_TIME_SCALE (default 4: the tests' time bounds, for instrumented code).
set -euo pipefail
cd "$(dirname "$0")/.."
start=$SECONDS
CXX=${TETVOL_SANITIZE_CXX:-g++}
PY=${TETVOL_SANITIZE_PYTHON:-.venv/bin/python}
BUILD=native/build/sanitize

skip() {
  echo "sanitize: SKIPPED, $*" >&2
  exit 0
}
command -v "$CXX" >/dev/null 2>&1 || skip "no C++ compiler '$CXX' (set TETVOL_SANITIZE_CXX)"
# -print-file-name prints the bare name when the library is not installed.
ASAN_LIB=$("$CXX" -print-file-name=libasan.so)
UBSAN_LIB=$("$CXX" -print-file-name=libubsan.so)
[ -f "$ASAN_LIB" ] || skip "$CXX has no AddressSanitizer runtime (libasan.so; Debian: the libasan package of its version)"
[ -f "$UBSAN_LIB" ] || skip "$CXX has no UndefinedBehaviorSanitizer runtime (libubsan.so)"
if [ ! -x "$PY" ]; then
  echo "sanitize: $PY not found; run ./scripts/setup.sh first" >&2
  exit 2
fi

tests=("$@")
if [ ${#tests[@]} -eq 0 ]; then
  tests=(tests/test_mesh_validation.py tests/test_hostile_input.py tests/test_preprocessing.py tests/test_psi.py
         tests/test_grid.py tests/test_io.py tests/test_simd.py tests/test_render_api.py
         tests/test_render_analytic.py tests/test_transfer_fit.py tests/test_cell_data.py tests/test_emission.py
         tests/test_grid_adaptive.py tests/test_grid_trilinear.py tests/test_scene.py tests/test_colormaps.py
         tests/test_lighting.py tests/test_shadow_maps.py tests/test_affine_rule.py)
fi

echo "sanitize: building with -fsanitize=address,undefined in $BUILD"
mkdir -p "$BUILD"
generator=()
if [ ! -f "$BUILD/CMakeCache.txt" ] && command -v ninja >/dev/null 2>&1; then generator=(-G Ninja); fi
# -O1 -g1 (line tables for the reports' stacks): a fifth of -O2 -g's compile time for the packet
# tracer, and what the sanitizers' documentation recommends; no NDEBUG, so any assert() runs.
cmake -S native -B "$BUILD" "${generator[@]}" -DCMAKE_BUILD_TYPE=Sanitize -DCMAKE_CXX_FLAGS_SANITIZE="-O1 -g1" \
  -DCMAKE_CXX_COMPILER="$CXX" \
  -DTETVOL_SANITIZE=ON -DTETVOL_CUDA=OFF -DTETVOL_BUILD_PYTHON=ON -DTETVOL_BUILD_TESTS=ON \
  -DPython_EXECUTABLE="$(cd "$(dirname "$PY")" && pwd)/$(basename "$PY")" \
  -Dpybind11_DIR="$("$PY" -m pybind11 --cmakedir)" >"$BUILD/configure.log" 2>&1 || {
  cat "$BUILD/configure.log" >&2
  exit 1
}
cmake --build "$BUILD" --parallel "$(nproc)"

# The package as the wheel lays it out: the Python sources and the sanitized module.
site="$BUILD/site"
rm -rf "$site"
mkdir -p "$site"
cp -r native/python/tetvol "$site/"
find "$site" -name __pycache__ -prune -exec rm -rf {} +
cp "$BUILD"/_core*.so "$site/tetvol/"

# Reports go to stderr (GCC's UBSan ignores log_path when ASan is linked too), so pytest runs with
# --capture=sys: the file descriptors stay the terminal's, and a report printed by a process that
# halts on it is not lost with pytest's captured output. The log is searched for reports after.
log="$BUILD/sanitize.log"
: >"$log"
# detect_leaks=0: CPython does not free everything at exit, so leak reports would be noise.
export ASAN_OPTIONS="detect_leaks=0:halt_on_error=1:abort_on_error=0"
# UBSan checks stay recoverable (CMake's TETVOL_SANITIZE) so that the suppressions of known reports in
# code being replaced (scripts/sanitize.supp) apply; any other report halts the process.
export UBSAN_OPTIONS="halt_on_error=1:print_stacktrace=1:suppressions=$PWD/scripts/sanitize.supp"
export PYTHONPATH="$PWD/$site${PYTHONPATH:+:$PYTHONPATH}"
export PYTHONMALLOC=malloc  # Python objects through malloc, so ASan sees overruns into them too
export TETVOL_TEST_TIME_SCALE=${TETVOL_TEST_TIME_SCALE:-4}

# The ASan runtime first; libstdc++ with it, since Python does not load it and ASan must find the
# real __cxa_throw when it starts (else its interceptor aborts at the first C++ exception).
PRELOAD="$ASAN_LIB"
STDCXX_LIB=$("$CXX" -print-file-name=libstdc++.so)
if [ -f "$STDCXX_LIB" ]; then PRELOAD="$PRELOAD $STDCXX_LIB"; fi

status=0
echo "sanitize: C++ core test"
"$BUILD/tetvol_core_test" 2>&1 | tee -a "$log" || status=1
echo "sanitize: pytest ${tests[*]}"
if LD_PRELOAD="$PRELOAD" "$PY" -c "import sys, tetvol._core as c; sys.exit(0 if '$BUILD/site' in c.__file__ else
    'sanitize: imported ' + c.__file__ + ' instead of the sanitized build')"; then
  LD_PRELOAD="$PRELOAD" "$PY" -m pytest -q -p no:cacheprovider --capture=sys "${tests[@]}" 2>&1 | tee -a "$log" ||
    status=1
else
  status=1
fi
if grep -qE "runtime error:|ERROR: AddressSanitizer|ERROR: LeakSanitizer|SUMMARY: [A-Za-z]+Sanitizer" "$log"; then
  echo "sanitize: sanitizer reports (above; the whole log is $log):" >&2
  grep -E -A3 "runtime error:|ERROR: AddressSanitizer|ERROR: LeakSanitizer|SUMMARY: [A-Za-z]+Sanitizer" "$log" >&2
  status=1
fi
echo "sanitize: $([ $status -eq 0 ] && echo passed || echo FAILED) in $((SECONDS - start)) s"
exit $status
