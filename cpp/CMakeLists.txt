# One translation unit per header keeps peak compile memory low on 2 cores.
add_library(dcdc_core STATIC
  src/bspline.cpp
  src/path.cpp
  src/team.cpp
  src/reference_weights.cpp
  src/deformation.cpp
  src/deformation_jacobian.cpp
  src/simplex.cpp
  src/fit_support.cpp
  src/fit_coordinates.cpp
  src/fit_costs.cpp
  src/fit.cpp
  src/fit_lowrank.cpp
  src/fit_baseline.cpp
  src/safety.cpp
  src/obstacles.cpp
  src/obstacle_sweep.cpp
  src/broad_phase.cpp
  src/segments.cpp
  src/bounds_certificate.cpp
  src/bounds_search.cpp
  src/bounds_pair.cpp
  src/bounds_root.cpp
  src/alpha_min.cpp
  src/quadcopter.cpp
  src/se3.cpp
  src/iofl.cpp
  src/autopilot.cpp
  src/simulate.cpp
  src/vehicle_bank.cpp
  src/threads.cpp
)
add_library(dcdc::core ALIAS dcdc_core)
target_include_directories(dcdc_core PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
# Threads: OpenMP's pool (dcdc/threads.hpp). Eigen's own OpenMP products are
# off: the core decides what runs in parallel, in an order that does not
# change its results.
target_link_libraries(dcdc_core PUBLIC Eigen3::Eigen Ceres::ceres OpenMP::OpenMP_CXX)
target_compile_definitions(dcdc_core PUBLIC EIGEN_DONT_PARALLELIZE)
target_compile_options(dcdc_core PRIVATE -Wall -Wextra -Wpedantic)

if(DCDC_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  include(GoogleTest)
  # dcdc_test(name): cpp/tests/<name>_test.cpp, one per public header.
  function(dcdc_test name)
    add_executable(${name}_test tests/${name}_test.cpp)
    target_link_libraries(${name}_test PRIVATE dcdc::core GTest::gtest GTest::gtest_main)
    gtest_discover_tests(${name}_test DISCOVERY_TIMEOUT 60)
  endfunction()
  dcdc_test(bspline)
  dcdc_test(path)
  dcdc_test(team)
  dcdc_test(deformation)
  dcdc_test(simplex)
  dcdc_test(fit)
  dcdc_test(safety)
  dcdc_test(broad_phase)
  dcdc_test(segments)
  dcdc_test(safety_bounds)
  dcdc_test(quadcopter)
  dcdc_test(control)
  dcdc_test(autopilot)
  dcdc_test(simulate)
endif()

if(DCDC_BUILD_PYTHON)
  find_package(Python 3.9 REQUIRED COMPONENTS Interpreter Development.Module)
  find_package(pybind11 CONFIG REQUIRED)
  pybind11_add_module(_core
    bindings/module.cpp
    bindings/team.cpp
    bindings/deformation.cpp
    bindings/fit.cpp
    bindings/safety.cpp
    bindings/obstacles.cpp
    bindings/autopilot.cpp
    bindings/simulate.cpp
    bindings/threads.cpp
  )
  target_link_libraries(_core PRIVATE dcdc::core)
  install(TARGETS _core LIBRARY DESTINATION dcdc)
endif()
