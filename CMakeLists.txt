cmake_minimum_required(VERSION 3.16)
project(nmpcd VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

option(NMPC_BUILD_TESTS "Build the Catch2 test suite" ON)
option(NMPC_BUILD_BENCH "Build the benchmarks" ON)
option(NMPC_SANITIZE "Build with AddressSanitizer + UndefinedBehaviorSanitizer" OFF)
option(NMPC_SANITIZE_THREAD "Build with ThreadSanitizer (not with NMPC_SANITIZE)" OFF)
option(NMPC_FUZZ "Build the libFuzzer targets (needs clang)" OFF)
# nmpc-aria-bridge: AUTO builds it when libAria is found (ARIA_ROOT, or /usr/local/Aria).
set(NMPC_BUILD_ARIA_BRIDGE AUTO CACHE STRING "Build nmpc-aria-bridge: AUTO (if libAria is found), ON, OFF")
set(ARIA_ROOT "$ENV{ARIA_ROOT}" CACHE PATH "AriaCoda / ARIA folder (include/Aria/Aria.h, lib/libAria)")

find_package(PkgConfig REQUIRED)
pkg_check_modules(IPOPT REQUIRED IMPORTED_TARGET ipopt)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(spdlog REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(Boost 1.74 REQUIRED)
find_package(Threads REQUIRED)
# SuiteSparse AMD (libsuitesparse-dev): the fill-reducing order of nmpcd's KKT factorization.
find_path(AMD_INCLUDE_DIR suitesparse/amd.h REQUIRED)
find_library(AMD_LIBRARY amd REQUIRED)

add_compile_options(-Wall -Wextra)
if(NMPC_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()
if(NMPC_SANITIZE_THREAD)
  if(NMPC_SANITIZE)
    message(FATAL_ERROR "NMPC_SANITIZE_THREAD and NMPC_SANITIZE cannot be combined (one sanitizer runtime per build)")
  endif()
  add_compile_options(-fsanitize=thread -fno-omit-frame-pointer)
  add_link_options(-fsanitize=thread)
endif()

# solver: model, OCP transcription, Ipopt adapter, receding-horizon controller.
add_library(nmpc_solver
  solver/reference.cpp
  solver/path.cpp
  solver/ocp.cpp
  solver/kkt_ldl.cpp
  solver/ipopt_solver.cpp
  solver/fallback.cpp
  solver/in_flight.cpp
  solver/command_check.cpp
  solver/drive_fault.cpp
  solver/estimator.cpp
  solver/initial_guess.cpp
  solver/mpc.cpp)
target_include_directories(nmpc_solver PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_include_directories(nmpc_solver PRIVATE ${AMD_INCLUDE_DIR})
target_link_libraries(nmpc_solver PUBLIC spdlog::spdlog Eigen3::Eigen PRIVATE PkgConfig::IPOPT ${AMD_LIBRARY})

# config: JSON loading and validation (depends on nothing else of ours).
add_library(nmpc_config config/config.cpp config/control_request.cpp)
target_include_directories(nmpc_config PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(nmpc_config PUBLIC nlohmann_json::nlohmann_json)

# app: config -> controller (shared by nmpcd, the fake robot, tests, bench).
add_library(nmpc_app app/setup.cpp app/periodic_pool.cpp)
target_link_libraries(nmpc_app PUBLIC nmpc_config nmpc_solver Threads::Threads)

# perception: laser scan -> clusters -> discs -> tracks -> world obstacles (no sockets, no threads).
add_library(nmpc_perception perception/perception.cpp perception/tracker.cpp)
target_include_directories(nmpc_perception PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(nmpc_perception PUBLIC Eigen3::Eigen)

# sim: plant model, lockstep closed loop (no sockets), the one scorer, the simulated laser.
add_library(nmpc_sim sim/plant.cpp sim/sim_setup.cpp sim/closed_loop.cpp sim/score.cpp sim/crowd.cpp sim/crowd_scenes.cpp
  sim/laser.cpp)
target_link_libraries(nmpc_sim PUBLIC nmpc_app nmpc_perception)

# protocol: robot-link line codec (depends on nothing else of ours).
add_library(nmpc_protocol protocol/robot_link.cpp)
target_include_directories(nmpc_protocol PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})

# nmpcd: the daemon.
add_library(nmpc_daemon daemon/service.cpp daemon/solve_worker.cpp daemon/persist.cpp daemon/robot_link.cpp daemon/control_api.cpp daemon/telemetry.cpp daemon/mcap.cpp daemon/foxglove.cpp daemon/viewer.cpp daemon/preflight.cpp)
target_link_libraries(nmpc_daemon PUBLIC nmpc_app nmpc_protocol nmpc_perception Boost::boost Threads::Threads)
# The live view's page, built into nmpcd as a string (daemon/viewer.cpp includes viewer_page.hpp);
# written again only when the page changed, and CMake reruns when it does.
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/daemon/viewer_page.html)
file(READ ${PROJECT_SOURCE_DIR}/daemon/viewer_page.html NMPC_VIEWER_PAGE)
file(WRITE ${PROJECT_BINARY_DIR}/generated/viewer_page.hpp.tmp
     "// Generated from daemon/viewer_page.html by CMakeLists.txt: do not edit.\n#pragma once\n"
     "static const char kViewerPage[] = R\"nmpcd_page(${NMPC_VIEWER_PAGE})nmpcd_page\";\n")
configure_file(${PROJECT_BINARY_DIR}/generated/viewer_page.hpp.tmp ${PROJECT_BINARY_DIR}/generated/viewer_page.hpp COPYONLY)
target_include_directories(nmpc_daemon PRIVATE ${PROJECT_BINARY_DIR}/generated)
target_compile_definitions(nmpc_daemon PUBLIC NMPCD_VERSION="${PROJECT_VERSION}")
# The git revision, refreshed at every build (nmpcd --version).
add_custom_target(nmpc_git_rev
  COMMAND ${CMAKE_COMMAND} -DSRC=${PROJECT_SOURCE_DIR} -DOUT=${PROJECT_BINARY_DIR}/generated/git_rev.hpp
          -P ${PROJECT_SOURCE_DIR}/scripts/git_rev.cmake
  BYPRODUCTS ${PROJECT_BINARY_DIR}/generated/git_rev.hpp)
add_executable(nmpcd daemon/main.cpp)
add_dependencies(nmpcd nmpc_git_rev)
target_include_directories(nmpcd PRIVATE ${PROJECT_BINARY_DIR}/generated)
target_link_libraries(nmpcd PRIVATE nmpc_daemon)

# Fake robot: a protocol-v1 robot bridge around the simulated plant.
add_executable(nmpc-fake-robot sim/fake_robot.cpp)
target_link_libraries(nmpc-fake-robot PRIVATE nmpc_sim nmpc_protocol Boost::boost Threads::Threads)

# nmpc-score: scores a run from the files it left (scripts/run_scenario.sh).
add_executable(nmpc-score sim/score_main.cpp)
target_link_libraries(nmpc-score PRIVATE nmpc_sim)

# nmpc-identify: the drive's dead time, lags and acceleration limits from a log.
add_library(nmpc_identify sim/identify.cpp)
target_include_directories(nmpc_identify PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
add_executable(nmpc-identify sim/identify_main.cpp)
target_link_libraries(nmpc-identify PRIVATE nmpc_identify)

# bridge: the protocol side of a robot bridge (TCP server, STATUS out, CMD/SKIP/STOP in), no ARIA.
add_library(nmpc_bridge bridge/link.cpp)
target_link_libraries(nmpc_bridge PUBLIC nmpc_protocol spdlog::spdlog Boost::boost Threads::Threads)

# The ARIA bridge itself is optional: nothing else depends on it.
if(NOT NMPC_BUILD_ARIA_BRIDGE STREQUAL "OFF")
  find_path(ARIA_INCLUDE_DIR Aria/Aria.h HINTS ${ARIA_ROOT}/include /usr/local/Aria/include NO_DEFAULT_PATH)
  find_library(ARIA_LIBRARY NAMES Aria HINTS ${ARIA_ROOT}/lib /usr/local/Aria/lib NO_DEFAULT_PATH)
  if(ARIA_INCLUDE_DIR AND ARIA_LIBRARY)
    message(STATUS "nmpc-aria-bridge: libAria at ${ARIA_LIBRARY}")
    add_subdirectory(bridge)
  elseif(NMPC_BUILD_ARIA_BRIDGE STREQUAL "ON")
    message(FATAL_ERROR "NMPC_BUILD_ARIA_BRIDGE=ON but no libAria under ARIA_ROOT='${ARIA_ROOT}' (include/Aria/Aria.h, lib/libAria.*)")
  else()
    message(STATUS "nmpc-aria-bridge: libAria not found (set ARIA_ROOT), not built")
  endif()
endif()

if(NMPC_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(NMPC_BUILD_BENCH)
  add_subdirectory(bench)
endif()
if(NMPC_FUZZ)
  # The libraries the targets link are instrumented for coverage too.
  target_compile_options(nmpc_protocol PRIVATE -fsanitize=fuzzer-no-link,address,undefined)
  target_compile_options(nmpc_config PRIVATE -fsanitize=fuzzer-no-link,address,undefined)
  add_subdirectory(tests/fuzz)
endif()
