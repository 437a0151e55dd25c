#!/usr/bin/env bash
# Installs what is missing, builds, and runs the whole test suite:
#   1. libFuzzer targets, 25 s each (scripts/fuzz.sh)
#   2. every test under AddressSanitizer + UndefinedBehaviorSanitizer (build-asan/)
#   3. a one-hour (robot time) soak of the real nmpcd, 20 000 ticks (bench/nmpc_soak.cpp)
#   4. every test on the Release build (build/)
#   5. nmpcd on AMRISim through nmpc-aria-bridge: builds AriaCoda + AMRISim from the
#      tarballs in $NMPC_THIRD_PARTY (cached), runs tt-map and ps-obst in real time
#      and asserts their scores on the simulator's true pose (scripts/amrisim_test.sh)
#   scripts/test.sh [--quick]     --quick: step 4 only
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
if [ "${1:-}" != "--quick" ]; then
  bash scripts/fuzz.sh 25
  cmake -S . -B build-asan -DCMAKE_BUILD_TYPE=RelWithDebInfo -DNMPC_SANITIZE=ON -DNMPC_BUILD_BENCH=OFF > /dev/null
  cmake --build build-asan -j2
  ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
    ctest --test-dir build-asan --output-on-failure -j2
  build/bench/nmpc-soak --ticks 20000
fi
ctest --test-dir build --output-on-failure -j2
if [ "${1:-}" != "--quick" ]; then
  bash scripts/amrisim_test.sh
fi
