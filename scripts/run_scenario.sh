#!/usr/bin/env bash
# Runs thesis scenarios closed-loop, scores them as SCENARIOS.md defines and
# plots them.   scripts/run_scenario.sh ID|all [--plant perfect|mobilesim]
# Output: runs/ID/{ticks.csv,summary.json,run.png,result.md}; for `all` also
# runs/summary.md and runs/thumbnails.png.
set -euo pipefail
cd "$(dirname "$0")/.."
[ $# -ge 1 ] || { echo "usage: $0 ID|all [--plant perfect|mobilesim]" >&2; exit 2; }
id=$1; shift
[ -x build/nmpc-scenario ] || bash scripts/setup.sh
ids=("$id")
[ "$id" = all ] && ids=(ps-map ps-mocap ps-dgps ps-obst tt-map tt-mocap tt-dgps tt-obst)
for s in "${ids[@]}"; do
  cfg=config/scenarios/$s.json
  [ -f "$cfg" ] || { echo "no scenario $s (looked for $cfg)" >&2; exit 2; }
  build/nmpc-scenario "$cfg" --out "runs/$s" "$@"
  /usr/bin/python3 scripts/plot_run.py "runs/$s" "$cfg"
done
if [ "$id" = all ]; then
  /usr/bin/python3 scripts/summarize.py runs "${ids[@]}"
fi
