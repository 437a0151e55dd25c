#!/bin/sh
# Installs the JS tests' packages (package.json, package-lock.json: exact
# versions) into BUILD_JS_DIR/node_modules, never into the source tree; again
# only when the lock file changed.   npm_ci.sh BUILD_JS_DIR
set -e
js=$1; src=$(dirname "$0")
if ! command -v npm > /dev/null 2>&1; then
  echo "SKIPPED: npm not found (scripts/setup.sh installs it)"; exit 77
fi
mkdir -p "$js"
if [ -d "$js/node_modules" ] && cmp -s "$src/package-lock.json" "$js/package-lock.json"; then
  echo "node_modules up to date"; exit 0
fi
cp "$src/package.json" "$src/package-lock.json" "$js/"
cd "$js" && npm ci --no-audit --no-fund --loglevel=error
