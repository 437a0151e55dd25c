add_executable(nmpc-bench nmpc_bench.cpp)
target_link_libraries(nmpc-bench PRIVATE nmpc_sim Threads::Threads)
target_compile_definitions(nmpc-bench PRIVATE NMPC_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

# Soak: the real nmpcd for a day of robot time (uses the integration harness).
add_executable(nmpc-soak nmpc_soak.cpp ${PROJECT_SOURCE_DIR}/tests/integration/harness.cpp)
target_link_libraries(nmpc-soak PRIVATE nmpc_sim nmpc_protocol nlohmann_json::nlohmann_json)
target_include_directories(nmpc-soak PRIVATE ${PROJECT_SOURCE_DIR})
target_compile_definitions(nmpc-soak PRIVATE NMPC_SOURCE_DIR="${PROJECT_SOURCE_DIR}" NMPC_BINARY_DIR="${PROJECT_BINARY_DIR}")
add_dependencies(nmpc-soak nmpcd)
# --help prints the usage and a mistyped flag is refused: neither may start a 24 h soak
# (the timeout fails the test if one does).
add_test(NAME soak.help COMMAND nmpc-soak --help)
set_tests_properties(soak.help PROPERTIES PASS_REGULAR_EXPRESSION "usage: nmpc-soak" TIMEOUT 10)
add_test(NAME soak.bad_argument COMMAND nmpc-soak --tick 5)
set_tests_properties(soak.bad_argument PROPERTIES
  PASS_REGULAR_EXPRESSION "unknown or incomplete argument '--tick'" TIMEOUT 10)

# Latency: STATUS-to-reply of the real nmpcd against a wall-clock bridge, with and without a CPU hog.
add_executable(nmpc-latency nmpc_latency.cpp ${PROJECT_SOURCE_DIR}/tests/integration/harness.cpp)
target_link_libraries(nmpc-latency PRIVATE nmpc_sim nmpc_protocol nlohmann_json::nlohmann_json)
target_include_directories(nmpc-latency PRIVATE ${PROJECT_SOURCE_DIR})
target_compile_definitions(nmpc-latency PRIVATE NMPC_SOURCE_DIR="${PROJECT_SOURCE_DIR}" NMPC_BINARY_DIR="${PROJECT_BINARY_DIR}")
add_dependencies(nmpc-latency nmpcd)

# Several controllers ticking at 5 Hz in one process on a pool of worker threads.
add_executable(nmpc-multi nmpc_multi.cpp)
target_link_libraries(nmpc-multi PRIVATE nmpc_sim Threads::Threads)
target_compile_definitions(nmpc-multi PRIVATE NMPC_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

# The crowd benchmark: scenes of walkers who do not avoid the robot, many seeds, lockstep (docs/crowd.md).
add_executable(nmpc-crowd nmpc_crowd.cpp)
target_link_libraries(nmpc-crowd PRIVATE nmpc_sim Threads::Threads)
target_compile_definitions(nmpc-crowd PRIVATE NMPC_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_test(NAME crowd.help COMMAND nmpc-crowd --help)
set_tests_properties(crowd.help PROPERTIES PASS_REGULAR_EXPRESSION "usage: nmpc-crowd" TIMEOUT 10)
add_test(NAME crowd.bad_scene COMMAND nmpc-crowd --scene mall)
set_tests_properties(crowd.bad_scene PROPERTIES PASS_REGULAR_EXPRESSION "unknown scene 'mall'" TIMEOUT 10)
