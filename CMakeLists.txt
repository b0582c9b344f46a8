# dcdc: one build for the C++ core (dcdc::core), its GoogleTest suite and the
# Python extension dcdc._core.
#
#   cmake -S . -B build && cmake --build build && ctest --test-dir build
#       core + tests, no Python needed
#   pip install .
#       core + extension (scikit-build-core sets SKBUILD); tests off unless
#       -C cmake.define.DCDC_BUILD_TESTS=ON
cmake_minimum_required(VERSION 3.18)
project(dcdc VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

if(SKBUILD)
  set(_dcdc_tests_default OFF)
  set(_dcdc_python_default ON)
else()
  set(_dcdc_tests_default ON)
  set(_dcdc_python_default OFF)
endif()
option(DCDC_BUILD_TESTS "Build the GoogleTest suite" ${_dcdc_tests_default})
option(DCDC_BUILD_PYTHON "Build the pybind11 extension dcdc._core" ${_dcdc_python_default})

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(Ceres 2.1 REQUIRED)
find_package(OpenMP REQUIRED COMPONENTS CXX)

if(DCDC_BUILD_TESTS)
  enable_testing()
endif()
add_subdirectory(cpp)
