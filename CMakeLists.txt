cmake_minimum_required(VERSION 3.20)
project(hirad VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(HIRAD_PYTHON "Build the _hirad Python module" ON)
option(HIRAD_TESTS "Build the GoogleTest suite" ON)
option(HIRAD_BENCH "Build the benchmark programs" ON)
option(HIRAD_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)

if(HIRAD_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer
                      -fno-sanitize-recover=undefined)
  add_link_options(-fsanitize=address,undefined)
endif()

# Embree 4 (Debian 13 and most current distributions) or Embree 3 (Debian 12),
# whichever is installed; visibility_embree.cpp is written for both.
find_package(embree 4 QUIET)
if(NOT embree_FOUND)
  find_package(embree 3 REQUIRED)
endif()
message(STATUS "HiRad: Embree ${embree_VERSION}")
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(TBB REQUIRED)
find_package(tinyobjloader REQUIRED)

# --- the C++ library -------------------------------------------------------
add_library(hirad_core STATIC
  native/src/scene.cpp
  native/src/settings.cpp
  native/src/covered.cpp
  native/src/patches.cpp
  native/src/formfactor.cpp
  native/src/cluster.cpp
  native/src/hierarchy.cpp
  native/src/refine.cpp
  native/src/gather.cpp
  native/src/final_gather.cpp
  native/src/sample_points.cpp
  native/src/reconstruct.cpp
  native/src/solver.cpp
  native/src/obj_io.cpp
  native/src/regions.cpp
  native/src/dynamic.cpp
  native/src/visibility_embree.cpp
  native/src/raycast.cpp)
target_include_directories(hirad_core PUBLIC native/include PRIVATE native/src)
target_link_libraries(hirad_core PUBLIC Eigen3::Eigen PRIVATE embree TBB::tbb tinyobjloader::tinyobjloader_double)
target_compile_options(hirad_core PRIVATE -Wall -Wextra)
set_source_files_properties(native/src/visibility_embree.cpp PROPERTIES
  COMPILE_DEFINITIONS HIRAD_EMBREE_MAJOR=${embree_VERSION_MAJOR})

# --- command-line solver ----------------------------------------------------
add_executable(hirad_solve native/cmd/hirad_solve.cpp)
target_link_libraries(hirad_solve PRIVATE hirad_core)

# --- Python module, built for Blender's Python (/usr/bin/python3) -----------
if(HIRAD_PYTHON)
  if(NOT Python_EXECUTABLE)
    set(Python_EXECUTABLE /usr/bin/python3)
  endif()
  find_package(Python 3 REQUIRED COMPONENTS Interpreter Development.Module)
  find_package(pybind11 CONFIG REQUIRED)
  pybind11_add_module(_hirad native/python/module.cpp native/python/raycast_bindings.cpp)
  target_link_libraries(_hirad PRIVATE hirad_core)
  set_target_properties(_hirad PROPERTIES
    LIBRARY_OUTPUT_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/addon)
  # The module looks for shared libraries first in lib/ next to itself, where
  # tools/package-extension.sh puts those the extension's Blender does not bring. A DT_RPATH
  # (--disable-new-dtags), not a DT_RUNPATH: it also serves the bundled libraries' own
  # dependencies. In the checkout addon/lib does not exist and the system's libraries load.
  set_target_properties(_hirad PROPERTIES
    BUILD_RPATH "$ORIGIN/lib"
    INSTALL_RPATH "$ORIGIN/lib")
  target_link_options(_hirad PRIVATE "LINKER:--disable-new-dtags")
endif()

# --- tests ------------------------------------------------------------------
if(HIRAD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  file(GLOB HIRAD_TEST_SOURCES CONFIGURE_DEPENDS native/tests/*_test.cpp)
  add_executable(hirad_tests ${HIRAD_TEST_SOURCES})
  target_include_directories(hirad_tests PRIVATE native/src)
  target_link_libraries(hirad_tests PRIVATE hirad_core GTest::gtest GTest::gtest_main)
  target_compile_definitions(hirad_tests PRIVATE
    HIRAD_SCENES_DIR="${CMAKE_CURRENT_SOURCE_DIR}/scenes")
  include(GoogleTest)
  gtest_discover_tests(hirad_tests DISCOVERY_TIMEOUT 60)
endif()

# --- benchmarks -------------------------------------------------------------
if(HIRAD_BENCH)
  add_executable(bench_solve bench/bench_solve.cpp)
  target_link_libraries(bench_solve PRIVATE hirad_core)
  target_compile_definitions(bench_solve PRIVATE
    HIRAD_SCENES_DIR="${CMAKE_CURRENT_SOURCE_DIR}/scenes")
  add_executable(bench_dynamic bench/bench_dynamic.cpp)
  target_link_libraries(bench_dynamic PRIVATE hirad_core)
  target_compile_definitions(bench_dynamic PRIVATE
    HIRAD_SCENES_DIR="${CMAKE_CURRENT_SOURCE_DIR}/scenes")
  add_executable(bench_scale bench/bench_scale.cpp)
  target_link_libraries(bench_scale PRIVATE hirad_core)
  target_compile_definitions(bench_scale PRIVATE
    HIRAD_SCENES_DIR="${CMAKE_CURRENT_SOURCE_DIR}/scenes")
endif()
