#!/usr/bin/env bash
# Installs what is missing, builds, and runs the whole test suite:
#   1. libFuzzer targets, 25 s each (scripts/fuzz.sh)
#   2. every test under AddressSanitizer + UndefinedBehaviorSanitizer (build-asan/)
#   3. the threaded parts under ThreadSanitizer (build-tsan/): the solve worker, the unit tests
#      (the periodic pool, solves across threads), the bridge link, and the integration tests
#      (the real nmpcd and fake robot over TCP). The closed-loop scenario, lag and KKT tests are
#      single-threaded numerics already run under ASan and in Release: not built here.
#   4. a one-hour (robot time) soak of the real nmpcd, 20 000 ticks (bench/nmpc_soak.cpp)
#   5. every test on the Release build (build/)
#   6. nmpcd on AMRISim through nmpc-aria-bridge: builds AriaCoda + AMRISim from the
#      tarballs in $NMPC_THIRD_PARTY (cached; skipped, said so, when it is unset), runs tt-map and ps-obst in real time
#      and asserts their scores on the simulator's true pose; then the drive-fault run
#      (scripts/amrisim_test.sh; its unknown-obstacle run only with NMPC_AMRISIM_UNKNOWN=1)
# The JS tests (tests/js: the MCAP recording read by @mcap/core, the live view in headless
# Chromium) are integration tests of every build's suite; their npm packages go into each build
# tree (js/node_modules, from tests/js/package-lock.json); without node they say SKIPPED.
#   scripts/test.sh [--quick]     --quick: step 5 only
set -euo pipefail
cd "$(dirname "$0")/.."
# Each stage's wall time goes to the log (CI's budget is kept by these lines).
stage_start=$SECONDS
stage_done() {
  echo "== stage: $1: $(( (SECONDS - stage_start) / 60 )) min $(( (SECONDS - stage_start) % 60 )) s"
  stage_start=$SECONDS
}
# The sanitizer builds keep line tables only (-g1): enough for the reports' stack traces,
# and their compile ~20 % faster than full debug information.
sanitizer_flags=(-DCMAKE_BUILD_TYPE=RelWithDebInfo "-DCMAKE_CXX_FLAGS_RELWITHDEBINFO=-O2 -g1 -DNDEBUG" -DNMPC_BUILD_BENCH=OFF)
bash scripts/setup.sh
stage_done "setup and the Release build"
if [ "${1:-}" != "--quick" ]; then
  bash scripts/fuzz.sh 25
  stage_done "fuzzing (with its build)"
  cmake -S . -B build-asan "${sanitizer_flags[@]}" -DNMPC_SANITIZE=ON > /dev/null
  cmake --build build-asan -j2
  stage_done "ASan + UBSan build"
  ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
    ctest --test-dir build-asan --output-on-failure -j2
  stage_done "ASan + UBSan suite"
  cmake -S . -B build-tsan "${sanitizer_flags[@]}" -DNMPC_SANITIZE_THREAD=ON > /dev/null
  cmake --build build-tsan -j2 --target nmpc_worker_tests nmpc_unit_tests nmpc_bridge_tests nmpc_integration_tests
  stage_done "ThreadSanitizer build"
  # Reports go to files, so that one from a child (nmpcd, the fake robot) fails the stage too.
  rm -f build-tsan/tsan-report.*
  TSAN_OPTIONS="halt_on_error=1 second_deadlock_stack=1 suppressions=$PWD/scripts/tsan.supp log_path=$PWD/build-tsan/tsan-report" \
    ctest --test-dir build-tsan --output-on-failure -j2 -R '^(worker|unit|bridge|integration):'
  if compgen -G 'build-tsan/tsan-report.*' > /dev/null; then
    cat build-tsan/tsan-report.*
    echo "ThreadSanitizer reported the above" >&2
    exit 1
  fi
  stage_done "ThreadSanitizer suite"
  build/bench/nmpc-soak --ticks 20000
  stage_done "soak"
fi
ctest --test-dir build --output-on-failure -j2
stage_done "Release suite"
if [ "${1:-}" != "--quick" ]; then
  if [ -n "${NMPC_THIRD_PARTY:-}" ]; then
    bash scripts/amrisim_test.sh
    stage_done "AMRISim"
  else
    echo "AMRISim stage SKIPPED: NMPC_THIRD_PARTY is not set (the folder with the AriaCoda and AMRISim" \
         "tarballs; see the README, \"AriaCoda and AMRISim\"). CI sets it."
  fi
fi
