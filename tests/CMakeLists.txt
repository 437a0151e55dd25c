# Test names are sentences (spaces, colons, commas): add_test takes them as they are.
if(POLICY CMP0110)
  cmake_policy(SET CMP0110 NEW)
endif()
find_package(Catch2 2 REQUIRED)
include(Catch)

add_library(nmpc_test_main OBJECT test_main.cpp)
target_link_libraries(nmpc_test_main PUBLIC Catch2::Catch2)
if(NMPC_SANITIZE OR NMPC_SANITIZE_THREAD)
  # Catch2's runner (all of Catch2 in this one file, nothing of ours) compiles in ~27 s of CPU
  # unoptimised against minutes at -O2 under a sanitizer; it stays instrumented.
  set_source_files_properties(test_main.cpp PROPERTIES COMPILE_OPTIONS "-O0")
endif()

# Fast unit tests: mathematics of each piece.
add_executable(nmpc_unit_tests
  test_jet.cpp
  test_model.cpp
  test_ocp.cpp
  test_mpc.cpp
  test_config.cpp
  test_command_check.cpp
  test_protocol.cpp
  test_score.cpp
  test_periodic_pool.cpp
  test_template.cpp
  test_path.cpp
  test_walkers.cpp
  test_drive_fault.cpp
  test_mcap.cpp
  test_perception.cpp)
target_link_libraries(nmpc_unit_tests PRIVATE nmpc_test_main nmpc_sim nmpc_protocol nmpc_daemon Eigen3::Eigen)
target_compile_definitions(nmpc_unit_tests PRIVATE NMPC_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
catch_discover_tests(nmpc_unit_tests EXTRA_ARGS --warn NoTests TEST_PREFIX "unit: ")

# nmpcd's KKT factorization: against dense eigenvalues, and under Ipopt against MUMPS.
add_executable(nmpc_kkt_tests test_kkt.cpp)
# Ipopt too: one test registers a checking wrapper with LSL_setMA27.
target_link_libraries(nmpc_kkt_tests PRIVATE nmpc_test_main nmpc_solver Eigen3::Eigen Threads::Threads PkgConfig::IPOPT)
catch_discover_tests(nmpc_kkt_tests EXTRA_ARGS --warn NoTests TEST_PREFIX "kkt: ")

# Closed-loop scenario tests: the eight thesis experiments on a perfect plant.
add_executable(nmpc_converge_tests test_converge.cpp)
target_link_libraries(nmpc_converge_tests PRIVATE nmpc_test_main nmpc_sim)
target_compile_definitions(nmpc_converge_tests PRIVATE NMPC_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
catch_discover_tests(nmpc_converge_tests EXTRA_ARGS --warn NoTests TEST_PREFIX "converge: ")

add_executable(nmpc_scenario_tests test_scenarios.cpp)
target_link_libraries(nmpc_scenario_tests PRIVATE nmpc_test_main nmpc_sim)
target_compile_definitions(nmpc_scenario_tests PRIVATE NMPC_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
catch_discover_tests(nmpc_scenario_tests EXTRA_ARGS --warn NoTests TEST_PREFIX "scenario: ")

# Closed loop on lagging plants: dead time, acceleration limits, actuator lag, noise.
add_executable(nmpc_lag_tests test_lag.cpp test_moving.cpp test_path_loop.cpp)
target_link_libraries(nmpc_lag_tests PRIVATE nmpc_test_main nmpc_sim)
target_compile_definitions(nmpc_lag_tests PRIVATE NMPC_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
catch_discover_tests(nmpc_lag_tests EXTRA_ARGS --warn NoTests TEST_PREFIX "lag: ")

# nmpc-identify on logs of the simulated drive, written by nmpcd's telemetry writer.
# The last case runs the real nmpcd, fake robot and nmpc-identify binaries.
add_executable(nmpc_identify_tests test_identify.cpp integration/harness.cpp)
target_link_libraries(nmpc_identify_tests PRIVATE nmpc_test_main nmpc_identify nmpc_sim nmpc_daemon nlohmann_json::nlohmann_json)
target_include_directories(nmpc_identify_tests PRIVATE ${PROJECT_SOURCE_DIR}/tests)
target_compile_definitions(nmpc_identify_tests PRIVATE NMPC_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
                           NMPC_BINARY_DIR="${PROJECT_BINARY_DIR}")
add_dependencies(nmpc_identify_tests nmpcd nmpc-fake-robot nmpc-identify)
catch_discover_tests(nmpc_identify_tests EXTRA_ARGS --warn NoTests TEST_PREFIX "identify: " PROPERTIES RUN_SERIAL TRUE)

# Integration: the real nmpcd and fake-robot binaries over TCP on loopback.
add_executable(nmpc_integration_tests integration/test_e2e.cpp integration/test_faults.cpp
  integration/test_realtime.cpp integration/test_ops.cpp integration/test_persist.cpp integration/test_priority.cpp integration/harness.cpp
  integration/test_path_api.cpp integration/test_stall.cpp integration/test_first_hour.cpp integration/test_drive_fault.cpp
  integration/test_laser.cpp)
target_link_libraries(nmpc_integration_tests PRIVATE nmpc_test_main nmpc_sim nmpc_protocol nlohmann_json::nlohmann_json)
target_include_directories(nmpc_integration_tests PRIVATE ${PROJECT_SOURCE_DIR})
# The Ipopt version pkg-config reports for the library nmpcd links (ipopt.pc),
# and nmpcd's own version: what `nmpcd --version` must print.
target_compile_definitions(nmpc_integration_tests PRIVATE NMPC_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
                           NMPC_BINARY_DIR="${PROJECT_BINARY_DIR}" NMPC_TEST_IPOPT_VERSION="${IPOPT_VERSION}"
                           NMPC_TEST_PROJECT_VERSION="${PROJECT_VERSION}")
add_dependencies(nmpc_integration_tests nmpcd nmpc-fake-robot nmpc-score)
catch_discover_tests(nmpc_integration_tests EXTRA_ARGS --warn NoTests TEST_PREFIX "integration: " PROPERTIES RUN_SERIAL TRUE)

# The crowd scenes in closed loop, a few seeds (docs/crowd.md; nmpc-crowd runs 50). Release
# only: numerics the ASan build runs elsewhere, ~10x slower there.
if(NOT (NMPC_SANITIZE OR NMPC_SANITIZE_THREAD))
  add_executable(nmpc_crowd_tests test_crowd.cpp)
  target_link_libraries(nmpc_crowd_tests PRIVATE nmpc_test_main nmpc_sim)
  target_compile_definitions(nmpc_crowd_tests PRIVATE NMPC_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
  catch_discover_tests(nmpc_crowd_tests EXTRA_ARGS --warn NoTests TEST_PREFIX "crowd: ")
endif()

# Under a sanitizer (~10x slower) these run fewer seeds, ticks or scenarios: NMPC_SANITIZED.
if(NMPC_SANITIZE OR NMPC_SANITIZE_THREAD)
  foreach(t nmpc_kkt_tests nmpc_scenario_tests nmpc_lag_tests nmpc_integration_tests nmpc_identify_tests)
    target_compile_definitions(${t} PRIVATE NMPC_SANITIZED)
  endforeach()
endif()

# nmpcd's solve worker: stop() against a reload on the worker thread (the TSan stage's target).
add_executable(nmpc_worker_tests test_solve_worker.cpp)
target_link_libraries(nmpc_worker_tests PRIVATE nmpc_test_main nmpc_daemon)
catch_discover_tests(nmpc_worker_tests EXTRA_ARGS --warn NoTests TEST_PREFIX "worker: ")

# Structure: dependencies point one way (app/ <- daemon/, app/ <- sim/), and
# nmpcd contains no simulator code.
add_test(NAME structure.no_daemon_sim_includes
         COMMAND sh -c "! grep -rn '#include \"sim/' daemon/ app/ && ! grep -rn '#include \"daemon/' sim/ app/ solver/"
         WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
add_test(NAME structure.nmpcd_links_no_sim
         COMMAND sh -c "nm -C '$<TARGET_FILE:nmpcd>' | grep -c 'nmpc::sim::' | grep -qx 0")
# The repository stands alone: its documentation links resolve, and nothing names a path
# outside it (CI's tarball folder in .ci/run apart; the patterns are written so as not to match
# themselves).
add_test(NAME structure.docs_links COMMAND python3 scripts/check_links.py WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
# docs/architecture.md names every source file and script (the newcomer's map of the tree).
add_test(NAME structure.architecture_names_every_file COMMAND python3 scripts/check_architecture.py
         WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
# The configs scripts/run_amrisim.sh gives nmpcd on AMRISim tell it the template's drive.
add_test(NAME structure.amrisim_drive COMMAND python3 tests/test_amrisim_config.py WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
add_test(NAME structure.no_outside_paths
         COMMAND sh -c "! grep -rnI -e '/wor[k]/' -e '[.][.]/share[d]' --exclude-dir='build*' --exclude-dir=runs --exclude-dir=.git --exclude=.git . | grep -v '^./.ci/run:.*NMPC_THIRD_PARTY='"
         WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})

# The robot bridge's protocol side against a scripted nmpcd over TCP (no ARIA needed).
add_executable(nmpc_bridge_tests test_bridge_link.cpp integration/harness.cpp)
target_link_libraries(nmpc_bridge_tests PRIVATE nmpc_test_main nmpc_bridge nlohmann_json::nlohmann_json)
target_include_directories(nmpc_bridge_tests PRIVATE ${PROJECT_SOURCE_DIR})
target_compile_definitions(nmpc_bridge_tests PRIVATE NMPC_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
                           NMPC_BINARY_DIR="${PROJECT_BINARY_DIR}")
catch_discover_tests(nmpc_bridge_tests EXTRA_ARGS --warn NoTests TEST_PREFIX "bridge: ")

# JS tests (tests/js): the real nmpcd and fake robot read by an independent MCAP reader (npm's
# @mcap/core) and driven in headless Chromium (puppeteer-core). The npm packages go into the
# build tree (js/node_modules) from the committed lock file; without node the tests say SKIPPED.
set(NMPC_JS_DIR ${PROJECT_BINARY_DIR}/js)
add_test(NAME js.npm_ci COMMAND sh ${PROJECT_SOURCE_DIR}/tests/js/npm_ci.sh ${NMPC_JS_DIR})
set_tests_properties(js.npm_ci PROPERTIES FIXTURES_SETUP js SKIP_RETURN_CODE 77 TIMEOUT 300)
set(NMPC_JS_ENV NMPC_BINARY_DIR=${PROJECT_BINARY_DIR} NMPC_SOURCE_DIR=${PROJECT_SOURCE_DIR})
if(NMPC_SANITIZE OR NMPC_SANITIZE_THREAD)
  list(APPEND NMPC_JS_ENV NMPC_SANITIZED=1)
endif()
function(nmpc_js_test name script)
  add_test(NAME ${name} COMMAND sh ${PROJECT_SOURCE_DIR}/tests/js/node_test.sh ${NMPC_JS_DIR} ${script})
  set_tests_properties(${name} PROPERTIES FIXTURES_REQUIRED js SKIP_RETURN_CODE 77 RUN_SERIAL TRUE TIMEOUT 600
                       ENVIRONMENT "${NMPC_JS_ENV}")
endfunction()
nmpc_js_test("integration: MCAP recording of ps-obst read by @mcap/core, whole and cut by SIGKILL" test_mcap.mjs)
nmpc_js_test("integration: live view of ps-obst in headless Chromium, bad clients, stop and resume from the page" test_viewer.mjs)
