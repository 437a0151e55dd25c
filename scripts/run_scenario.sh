#!/usr/bin/env bash
# Runs thesis scenarios end to end: the fake robot and nmpcd as two processes
# talking protocol v1 over TCP on loopback; then scores each run exactly as
# docs/scenarios.md defines and plots it.
#
#   scripts/run_scenario.sh ID|all [--realtime] [--plant perfect|mobilesim|lagged] [--lag-model] [--kinematic] [--ekf] [--hold]
#
# --lag-model: the controller is told the plant's dead time, acceleration limits
#              and (lagged) actuator lag, and keeps a 4 cm margin from obstacles
#              (--kinematic: plan with the kinematic model even on the lagged plant);
# --ekf: it estimates the state with the EKF (pose and reported v, omega);
# --hold: point goals get a tolerance of 5 mm / 0.01 rad (stop and hold there).
# ID: a file config/scenarios/ID.json (the eight thesis scenarios, tt-figure8 a trajectory task;
#     crowd-walker and crowd-circle: walkers who turn without telling, docs/crowd.md; their
#     tracks are drawn from runs/ID/walkers.csv).
# Output: runs/ID/{config.json,truth.csv,telemetry.csv,telemetry.mcap,robot.json,summary.json,reference.csv,*.log,run.png,result.md}
# (and walkers.csv for a scene with sim.walkers);
# for `all` also runs/summary.md and runs/thumbnails.png. Ports: NMPC_ROBOT_PORT
# (default 17272) and NMPC_CONTROL_PORT (default 17373).
set -euo pipefail
cd "$(dirname "$0")/.."
usage() { echo "usage: $0 ID|all [--realtime] [--plant perfect|mobilesim|lagged] [--lag-model] [--kinematic] [--ekf] [--hold]" >&2; exit 2; }
[ $# -ge 1 ] || usage
id=$1; shift
clock=lockstep; plant=""; lagmodel=0; kinematic=0; ekf=0; hold=0
while [ $# -gt 0 ]; do
  case "$1" in
    --realtime) clock=realtime ;;
    --lag-model) lagmodel=1 ;;
    --ekf) ekf=1 ;;
    --hold) hold=1 ;;
    --kinematic) kinematic=1 ;;
    --plant) [ $# -ge 2 ] || usage; plant=$2; shift ;;
    *) usage ;;
  esac
  shift
done
bash scripts/setup.sh --no-build  # idempotent: installs what is missing
# Builds only what a run needs (the test suite and benchmarks are not built).
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release > /dev/null
cmake --build build -j2 --target nmpcd nmpc-fake-robot nmpc-score
py=/usr/bin/python3  # Debian's, which has python3-matplotlib
rport=${NMPC_ROBOT_PORT:-17272}; cport=${NMPC_CONTROL_PORT:-17373}

ids=("$id")
[ "$id" = all ] && ids=(ps-map ps-mocap ps-dgps ps-obst tt-map tt-mocap tt-dgps tt-obst)
for s in "${ids[@]}"; do
  src=config/scenarios/$s.json
  [ -f "$src" ] || { echo "no scenario '$s' (looked for $src)" >&2; exit 2; }
  out=runs/$s; rm -rf "$out"; mkdir -p "$out"
  # The run's own config: the scenario with this run's ports and telemetry file.
  $py - "$src" "$out/config.json" "$rport" "$cport" "${plant}" "$clock" "$lagmodel" "$ekf" "$hold" "$kinematic" <<'PY'
import json, math, os, sys
src, dst, rport, cport, plant, clock, lagmodel, ekf, hold, kinematic = sys.argv[1:11]
c = json.load(open(src))
c["robot"]["port"], c["control"]["port"] = int(rport), int(cport)
c["robot"]["clock"] = clock  # nmpcd and the fake robot read the same clock
c["telemetry"] = {"csv": "telemetry.csv", "mcap": "telemetry.mcap"}  # the MCAP file opens in Foxglove
if c["task"]["type"] in ("trajectory", "path") and "file" in c["task"]:  # the copy lives in runs/ID: keep the file where it is
    c["task"]["file"] = os.path.abspath(os.path.join(os.path.dirname(src), c["task"]["file"]))
if plant: c.setdefault("sim", {})["plant"] = plant
p = c.get("sim", {}).get("plant", "perfect")
# The fake robot's profiles (sim/plant.cpp), told to the controller.
profile = {"mobilesim": (0.25, None), "lagged": (0.2, (0.3, 0.2))}.get(p)
if lagmodel == "1" and profile:
    c["robot"]["dead_time_s"] = profile[0]
    c.setdefault("limits", {}).update({"accel_v_mps2": 0.3, "accel_omega_radps2": 100 * math.pi / 180})
    if profile[1] and kinematic != "1":
        c["model"] = {"type": "actuated", "tau_v_s": profile[1][0], "tau_omega_s": profile[1][1]}
    c.setdefault("clearance", {})["margin_m"] = 0.04
if ekf == "1":
    c["estimator"] = {"type": "ekf", "pose_sigma_m": 0.005, "heading_sigma_rad": 0.005,
                      "velocity_sigma": [0.01, 0.01]}
if hold == "1" and c["task"]["type"] == "point":
    c["task"]["tolerance"] = [0.005, 0.01]
json.dump(c, open(dst, "w"), indent=2)
PY
  echo "== $s ($clock clock, plant ${plant:-from scenario})"
  build/nmpc-fake-robot --config "$out/config.json" \
      --trajectory-csv "$out/truth.csv" --summary-json "$out/robot.json" --walkers-csv "$out/walkers.csv" \
      > "$out/robot.log" 2>&1 &
  robot=$!
  build/nmpcd --config "$out/config.json" > "$out/nmpcd.log" 2>&1 &
  nmpcd=$!
  status=0
  wait "$robot" || status=$?
  kill -TERM "$nmpcd" 2>/dev/null || true
  wait "$nmpcd" 2>/dev/null || true
  if [ "$status" -ne 0 ]; then
    echo "fake robot failed ($status); see $out/robot.log and $out/nmpcd.log" >&2
    exit 1
  fi
  build/nmpc-score "$out" > /dev/null  # the one scorer: runs/ID/summary.json, reference.csv
  $py scripts/plot_run.py "$out" "$s"
done
if [ "$id" = all ]; then
  $py scripts/summarize.py runs "${ids[@]}"
fi
