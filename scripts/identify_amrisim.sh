#!/usr/bin/env bash
# Records the excitation task (config/identify-excitation.json) on AMRISim's Seekur Jr. in real
# time, as on a robot: AMRISim headless on a virtual display, nmpc-aria-bridge and nmpcd with
# telemetry on; then identifies the drive from nmpcd's telemetry and from the bridge's log
# (docs/identify.md). Steps as scripts/run_amrisim.sh.
#
#   scripts/identify_amrisim.sh        -> runs/identify-amrisim/{telemetry.csv,odom.csv,identify*.txt,...}
#
# Ports: NMPC_ROBOT_PORT (27282), NMPC_CONTROL_PORT (27383), NMPC_SIM_PORT (28111).
{  # parsed whole before it runs
set -euo pipefail
cd "$(dirname "$0")/.."
py=/usr/bin/python3
rport=${NMPC_ROBOT_PORT:-27282}; cport=${NMPC_CONTROL_PORT:-27383}; sport=${NMPC_SIM_PORT:-28111}
source scripts/amrisim_launch.sh
build_with_aria nmpcd nmpc-aria-bridge nmpc-identify

out=runs/identify-amrisim; rm -rf "$out"; mkdir -p "$out"
duration=$($py - config/identify-excitation.json "$out/config.json" "$rport" "$cport" <<'PY'
import json, os, sys
src, dst, rport, cport = sys.argv[1:5]
c = json.load(open(src))
c["robot"]["port"] = int(rport)  # only the ports and the files differ from the shipped task
c["control"]["port"] = int(cport)
c["task"]["file"] = os.path.abspath(os.path.join(os.path.dirname(src), c["task"]["file"]))
c["telemetry"] = {"csv": "telemetry.csv"}
json.dump(c, open(dst, "w"), indent=2)
last = open(c["task"]["file"]).read().strip().splitlines()[-1]
print(float(last.split(",")[0]) + 2.0)  # the task, and 2 s of stop
PY
)
echo "== excitation task on AMRISim (real time, ${duration%.*} s)"
launch_amrisim "$out" "$sim_dir" "$sport"
# nmpcd sees the odometry, as on a robot; the bridge logs the odometry and the true pose.
run_bridge_and_nmpcd "$out" "$rport" --sim-start --sim-truth --duration "$duration" \
    --truth-csv "$out/truth.csv" --odom-csv "$out/odom.csv" --summary-json "$out/robot.json" \
    -remoteHost 127.0.0.1 -remoteRobotTcpPort "$sport"
[ "$bridge_status" -eq 0 ] || { echo "nmpc-aria-bridge failed ($bridge_status); see $out/*.log" >&2; exit 1; }
echo "== nmpcd's telemetry"
build/nmpc-identify "$out/telemetry.csv" | tee "$out/identify.txt"
echo "== the bridge's log (odometry velocities, every SIP)"
build/nmpc-identify "$out/odom.csv" | tee "$out/identify-bridge.txt"
exit 0
}
