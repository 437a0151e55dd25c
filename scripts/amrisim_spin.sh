#!/usr/bin/env bash
# Measures how the laser's discs and tracks of a standing box behave while the robot turns on
# the spot (docs/perception.md, "Scans on AMRISim"): AMRISim with config/amrisim/ps-obst-boxes.map,
# the Seekur Jr. at (1.5, 0), two boxes 1.5 m off at ±35°; nmpcd (the shipped template, no
# obstacles told, config/amrisim/perception.json) is set a point task at the same place with
# heading -0.6 rad, then +0.6 rad, every 5 s; scripts/amrisim_spin.py reads `state` 10 times a second.
#   scripts/amrisim_spin.sh [OUT] [DURATION]     (default runs/amrisim/spin, 30 s)
# Environment: NMPC_BRIDGE (default build/bridge/nmpc-aria-bridge: another bridge binary to
# compare), NMPC_ROBOT_PORT, NMPC_CONTROL_PORT, NMPC_SIM_PORT as scripts/run_amrisim.sh.
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-runs/amrisim/spin}; dur=${2:-30}
py=/usr/bin/python3
rport=${NMPC_ROBOT_PORT:-27272}; cport=${NMPC_CONTROL_PORT:-27373}; sport=${NMPC_SIM_PORT:-28101}
source scripts/amrisim_launch.sh
build_with_aria nmpcd nmpc-aria-bridge
rm -rf "$out"; mkdir -p "$out"
# The scenario: the template's, at (1.5, 0, 0), no obstacles told, the perception section.
$py - "$out/scenario.json" <<'PY'
import json, sys
c = json.load(open("config/scenarios/ps-obst.json"))
c["task"] = {"type": "point", "goal": [1.5, 0.0, -0.6]}
c["sim"]["start"] = [1.5, 0.0, 0.0]
json.dump(c, open(sys.argv[1], "w"), indent=2)
PY
$py scripts/amrisim_config.py "$out/scenario.json" "$out/config.json" "$rport" "$cport" config/seekur-jr.json \
    "" "" config/seekur-jr.json "" 1 "$dur" > /dev/null
$py -c 'import json,sys; c=json.load(open(sys.argv[1])); c["perception"]=json.load(open(sys.argv[2]))["perception"]; json.dump(c, open(sys.argv[1], "w"), indent=2)' \
    "$out/config.json" config/amrisim/perception.json
launch_amrisim "$out" "$sim_dir" "$sport" "$(realpath config/amrisim/ps-obst-boxes.map)"
# The boxes (centre, half-diagonal) for the poller: A (2.763, 0.863), B (4.27, -0.862), C (2.744, -0.964).
$py scripts/amrisim_spin.py "$cport" "$out/spin.csv" "$dur" '[[2.763,0.863,0.354],[4.27,-0.862,0.354],[2.744,-0.964,0.354]]' \
    1.5 0.0 -0.6 0.6 5 > "$out/spin.log" 2>&1 &
poller=$!

run_bridge_and_nmpcd "$out" "$rport" --laser --sim-start --sim-truth --duration "$dur" \
    --truth-csv "$out/truth.csv" --summary-json "$out/robot.json" -remoteHost 127.0.0.1 -remoteRobotTcpPort "$sport"
wait "$poller" 2>/dev/null || true  # (run_bridge_and_nmpcd's last wait may have reaped it)
[ ! -s "$out/spin.log" ] || { echo "amrisim_spin: the poller failed: $(cat "$out/spin.log")" >&2; exit 1; }
[ "$bridge_status" -eq 0 ] || { echo "nmpc-aria-bridge failed ($bridge_status); see $out/bridge.log" >&2; exit 1; }
$py scripts/amrisim_spin_report.py "$out"
