# SPDX-License-Identifier: GPL-3.0-or-later
cmake_minimum_required(VERSION 3.18)
project(tetvol VERSION 0.1.0 LANGUAGES CXX)

if(DEFINED SKBUILD)
  set(TETVOL_PYTHON_DEFAULT ON)
else()
  set(TETVOL_PYTHON_DEFAULT OFF)
endif()
option(TETVOL_BUILD_PYTHON "Build the Python extension module (on under scikit-build-core)" ${TETVOL_PYTHON_DEFAULT})
option(TETVOL_BUILD_TESTS "Build the C++ test program of the core library" OFF)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

# Address and undefined-behaviour sanitizers for the host code (scripts/sanitize.sh
# builds with it and runs tests under it with UBSAN_OPTIONS=halt_on_error=1, so
# a test run fails on the first report; the UB checks stay recoverable only so
# that runtime suppressions can apply). Not for shipping: the module then needs
# the ASan runtime preloaded (LD_PRELOAD of `gcc -print-file-name=libasan.so`).
option(TETVOL_SANITIZE "Build with -fsanitize=address,undefined (host code; turn TETVOL_CUDA off)" OFF)
if(TETVOL_SANITIZE)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
    message(FATAL_ERROR "TETVOL_SANITIZE needs GCC or Clang")
  endif()
  set(TETVOL_SANITIZE_FLAGS -fsanitize=address,undefined,float-cast-overflow -fno-omit-frame-pointer)
  add_compile_options("$<$<COMPILE_LANGUAGE:CXX>:${TETVOL_SANITIZE_FLAGS}>")
  add_link_options(${TETVOL_SANITIZE_FLAGS})
  message(STATUS "tetvol: sanitizers on (${TETVOL_SANITIZE_FLAGS})")
endif()

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)

# The core: plain C++17, no Python, no OpenImageIO/OpenVDB/TBB (Blender loads
# its own copies of those into the same process).
add_library(tetvol_core STATIC
  src/common/affine.cpp
  src/mesh/adjacency.cpp
  src/mesh/cell_split.cpp
  src/mesh/gradients.cpp
  src/mesh/grid_bisection.cpp
  src/mesh/grid_hierarchy.cpp
  src/mesh/grid_to_tets.cpp
  src/mesh/point_location.cpp
  src/mesh/tet_mesh.cpp
  src/accel/bvh_build.cpp
  src/render/depth_profiles.cpp
  src/render/frame.cpp
  src/render/mesh_pipelines.cpp
  src/render/prepared_mesh.cpp
  src/render/packet_tracer.cpp
  src/render/psi_table.cpp
  src/render/renderer.cpp
  src/render/shadow_map.cpp
  src/scene/scene.cpp
)
target_include_directories(tetvol_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/src)
find_package(Threads REQUIRED)
target_link_libraries(tetvol_core PUBLIC Threads::Threads)
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  # -ffp-contract=off: the traversal relies on bit-identical rounding of the
  # vertex projection wherever it is inlined (kernels/ray_frame.h).
  target_compile_options(tetvol_core PUBLIC
    $<$<COMPILE_LANGUAGE:CXX>:-ffp-contract=off -fno-math-errno -Wall -Wextra>
    $<$<AND:$<COMPILE_LANGUAGE:CXX>,$<CONFIG:Release>>:-O3>)
endif()

# The packet tracer (2 x 8 rays) is built with AVX2 and chosen at run time
# when the processor has it; the rest of the library keeps the baseline
# instruction set. Its packets live in memory between steps, and GCC's generic
# tuning copies such structs in 16-byte pieces, which then stall the 32-byte
# loads of the next step: -mmove-max/-mstore-max=256 (GCC 12+) make the
# copies 32-byte (1M-tet benchmark frame, one core: 773 -> 750 ms).
include(CheckCXXCompilerFlag)
check_cxx_compiler_flag(-mavx2 TETVOL_COMPILER_HAS_AVX2)
check_cxx_compiler_flag("-mavx2 -mmove-max=256 -mstore-max=256" TETVOL_COMPILER_HAS_MOVE_MAX)
if(TETVOL_COMPILER_HAS_AVX2 AND CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64|amd64")
  set(TETVOL_PACKET_FLAGS -mavx2)
  if(TETVOL_COMPILER_HAS_MOVE_MAX)
    list(APPEND TETVOL_PACKET_FLAGS -mmove-max=256 -mstore-max=256)
  endif()
  set_source_files_properties(src/render/packet_tracer.cpp PROPERTIES COMPILE_OPTIONS "${TETVOL_PACKET_FLAGS}")
endif()

# The CUDA backend (src/cuda/): built whenever CMake finds nvcc, so that CI,
# which has nvcc but no GPU, compiles and links it. Machine code for compute
# capability 8.0 and 9.0 and PTX for newer devices; the runtime is linked
# statically, so the module loads (and reports the backend unavailable) on a
# machine without the CUDA driver.
option(TETVOL_CUDA "Build the CUDA backend when a CUDA compiler is found" ON)
include(CheckLanguage)
if(TETVOL_CUDA)
  check_language(CUDA)
endif()
if(TETVOL_CUDA AND CMAKE_CUDA_COMPILER)
  if(NOT DEFINED CMAKE_CUDA_ARCHITECTURES)
    set(CMAKE_CUDA_ARCHITECTURES 80-real 90-real 90-virtual)
  endif()
  enable_language(CUDA)
  find_package(CUDAToolkit REQUIRED)
  # Part of the core (the frame picks the backend at run time).
  target_sources(tetvol_core PRIVATE src/cuda/cuda_backend.cu)
  # (the target exists before CUDA is enabled, so it takes the architectures here)
  set_target_properties(tetvol_core PROPERTIES CUDA_STANDARD 17 CUDA_STANDARD_REQUIRED ON
                        CUDA_ARCHITECTURES "${CMAKE_CUDA_ARCHITECTURES}")
  target_compile_options(tetvol_core PRIVATE $<$<COMPILE_LANGUAGE:CUDA>:-O3 --Werror=all-warnings>)
  target_link_libraries(tetvol_core PRIVATE CUDA::cudart_static)
  message(STATUS "tetvol: CUDA backend on (${CMAKE_CUDA_COMPILER}, architectures ${CMAKE_CUDA_ARCHITECTURES})")
else()
  target_sources(tetvol_core PRIVATE src/cuda/cuda_stub.cpp)
  message(STATUS "tetvol: CUDA backend off (no CUDA compiler found)")
endif()

if(TETVOL_BUILD_PYTHON)
  find_package(Python 3.9 REQUIRED COMPONENTS Interpreter Development.Module)
  find_package(pybind11 CONFIG REQUIRED)
  # NO_EXTRAS: pybind11 would strip the module in Release; keeping its
  # symbols lets profilers and crash reports name the core's functions. (Its
  # other extra, LTO, would only touch the thin bindings.)
  pybind11_add_module(_core MODULE NO_EXTRAS bindings/module.cpp bindings/convert.cpp bindings/bind_mesh.cpp
                    bindings/bind_scene.cpp bindings/bind_frame.cpp bindings/bind_grid.cpp bindings/bind_numerics.cpp)
  target_link_libraries(_core PRIVATE tetvol_core)
  target_compile_definitions(_core PRIVATE TETVOL_VERSION="${PROJECT_VERSION}")
  install(TARGETS _core LIBRARY DESTINATION tetvol)
endif()

if(TETVOL_BUILD_TESTS)
  add_executable(tetvol_core_test tests/core_test.cpp)
  target_link_libraries(tetvol_core_test PRIVATE tetvol_core)
endif()
