#!/bin/sh
# Runs one JS test (tests/js/*.mjs) with the build tree's node_modules:
#   node_test.sh BUILD_JS_DIR TEST.mjs
# Exit 77 (ctest: skipped, said so) when node is absent; CI has it (scripts/setup.sh).
set -e
js=$1; test=$2
if ! command -v node > /dev/null 2>&1; then
  echo "SKIPPED: node not found (install Debian's nodejs and npm: scripts/setup.sh)"; exit 77
fi
if [ ! -d "$js/node_modules" ]; then
  echo "no $js/node_modules: the fixture js.npm_ci did not run or failed" >&2; exit 1
fi
NMPC_JS_DIR="$js" exec node "$(dirname "$0")/$test"
