find_package(Catch2 2 REQUIRED)
include(Catch)

add_library(nmpc_test_main OBJECT test_main.cpp)
target_link_libraries(nmpc_test_main PUBLIC Catch2::Catch2)

# Fast unit tests: mathematics of each piece.
add_executable(nmpc_unit_tests
  test_jet.cpp
  test_model.cpp
  test_ocp.cpp
  test_mpc.cpp
  test_config.cpp)
target_link_libraries(nmpc_unit_tests PRIVATE nmpc_test_main nmpc_app Eigen3::Eigen)
target_compile_definitions(nmpc_unit_tests PRIVATE NMPC_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
catch_discover_tests(nmpc_unit_tests TEST_PREFIX "unit: ")

# Closed-loop scenario tests: the eight thesis experiments on a perfect plant.
add_executable(nmpc_scenario_tests test_scenarios.cpp)
target_link_libraries(nmpc_scenario_tests PRIVATE nmpc_test_main nmpc_app)
target_compile_definitions(nmpc_scenario_tests PRIVATE NMPC_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
catch_discover_tests(nmpc_scenario_tests TEST_PREFIX "scenario: ")
