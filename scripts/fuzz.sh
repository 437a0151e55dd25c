#!/usr/bin/env bash
# Builds the libFuzzer targets with clang and runs each for SECONDS (default 60).
#   scripts/fuzz.sh [SECONDS]
# New inputs go to build-fuzz/corpus/<target>, seeded from tests/fuzz/corpus/<target>
# (the repository corpus stays small). Exits non-zero on any crash; prints
# executions and coverage per target.
set -euo pipefail
cd "$(dirname "$0")/.."
secs=${1:-60}
for p in clang libclang-rt-14-dev; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing="${missing:-} $p"
done
if [ -n "${missing:-}" ]; then
  sudo=""; [ "$(id -u)" -ne 0 ] && sudo=sudo
  $sudo apt-get update -qq && DEBIAN_FRONTEND=noninteractive $sudo apt-get install -y -qq --no-install-recommends $missing
fi
CXX=clang++ cmake -S . -B build-fuzz -DCMAKE_BUILD_TYPE=RelWithDebInfo -DNMPC_FUZZ=ON \
  -DNMPC_BUILD_TESTS=OFF -DNMPC_BUILD_BENCH=OFF > /dev/null
cmake --build build-fuzz -j2 --target fuzz_robot_link fuzz_config fuzz_control
for t in robot_link config control; do
  mkdir -p "build-fuzz/corpus/$t"
  log=build-fuzz/fuzz_$t.log
  if ! build-fuzz/tests/fuzz/fuzz_$t -max_total_time="$secs" -max_len=4096 -print_final_stats=1 \
      "build-fuzz/corpus/$t" "tests/fuzz/corpus/$t" > "$log" 2>&1; then
    tail -40 "$log"
    echo "fuzz: $t FAILED (log: $log)" >&2
    exit 1
  fi
  execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$')
  cov=$(grep -o 'cov: [0-9]*' "$log" | tail -1 | grep -o '[0-9]*')
  echo "fuzz: $t ok: $execs executions in ${secs} s, coverage $cov edges"
done
