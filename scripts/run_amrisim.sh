#!/usr/bin/env bash
# Runs thesis scenarios on AMRISim (MobileSim's successor, a real ARIA robot simulator) in real
# time: AMRISim headless on a virtual display, nmpc-aria-bridge (ARIA client of the simulator,
# protocol-v1 server) and nmpcd; then scores each run on the simulator's true pose and on the
# odometry the controller saw, as docs/scenarios.md defines, and plots both.
#
#   scripts/run_amrisim.sh ID...|all [--pose-source odometry|simulator] [--lag-model] [--margin M]
#                          [--template FILE] [--dead-time S]
#
# --pose-source simulator: nmpcd is given the simulator's true pose (a perfect localization,
#   1 mm / 1 degree) instead of the drifting odometry.
# --lag-model: nmpcd is told AMRISim's Seekur Jr. acceleration limits (0.5 m/s², 2 rad/s²).
# --dead-time S: nmpcd is told the drive's dead time, robot.dead_time_s = S (AMRISim's Seekur
#   Jr.: about 0.25 s from command to first effect).
# --margin M: clearance.margin_m = M (room for what the controller's model does not know).
# --template FILE: nmpcd runs FILE (e.g. config/seekur-jr.json) as shipped, only its ports, its
#   telemetry and state file (into the run's folder) replaced, and the scenario's task (a point
#   goal keeps FILE's tolerance), obstacles and start added, as an operator would set them.
# Output: runs/amrisim/ID/{config.json,truth.csv,odom.csv,telemetry.csv,robot.json,*.log,
#   run.png,summary.json} and ID/odom/ (the same scored on odometry); for several IDs also
#   runs/amrisim/summary.md. Builds AriaCoda + AMRISim from the tarballs first (cached, see
#   scripts/build_third_party.sh). Ports: NMPC_ROBOT_PORT (27272), NMPC_CONTROL_PORT (27373),
#   NMPC_SIM_PORT (28101).
{  # parsed whole before it runs, so editing this file cannot change a run in progress
set -euo pipefail
cd "$(dirname "$0")/.."
usage() { echo "usage: $0 ID...|all [--pose-source odometry|simulator] [--lag-model] [--margin M] [--template FILE] [--dead-time S]" >&2; exit 2; }
[ $# -ge 1 ] || usage
ids=(); pose=odometry; lagmodel=0; margin=""; template=""; deadtime=""
while [ $# -gt 0 ]; do
  case "$1" in
    --pose-source) [ $# -ge 2 ] || usage; pose=$2; shift ;;
    --lag-model) lagmodel=1 ;;
    --margin) [ $# -ge 2 ] || usage; margin=$2; shift ;;
    --dead-time) [ $# -ge 2 ] || usage; deadtime=$2; shift
      [[ $deadtime =~ ^[0-9]*\.?[0-9]+$ ]] || { echo "--dead-time: '$deadtime' is not a number of seconds >= 0" >&2; exit 2; } ;;
    --template) [ $# -ge 2 ] || usage; template=$2; shift; [ -f "$template" ] || { echo "no template $template" >&2; exit 2; } ;;
    all) ids+=(ps-map ps-mocap ps-dgps ps-obst tt-map tt-mocap tt-dgps tt-obst) ;;
    -*) usage ;;
    *) ids+=("$1") ;;
  esac
  shift
done
[ ${#ids[@]} -ge 1 ] || usage
py=/usr/bin/python3
rport=${NMPC_ROBOT_PORT:-27272}; cport=${NMPC_CONTROL_PORT:-27373}; sport=${NMPC_SIM_PORT:-28101}

source scripts/amrisim_launch.sh
build_with_aria nmpcd nmpc-aria-bridge nmpc-score

for s in "${ids[@]}"; do
  src=config/scenarios/$s.json
  [ -f "$src" ] || { echo "no scenario '$s' (looked for $src)" >&2; exit 2; }
  out=runs/amrisim/$s; rm -rf "$out"; mkdir -p "$out"
  duration=$($py - "$src" "$out/config.json" "$rport" "$cport" "$lagmodel" "$margin" "$template" "$deadtime" <<'PY'
import csv, json, math, os, sys
src, dst, rport, cport, lagmodel, margin, template, deadtime = sys.argv[1:9]
c = json.load(open(src))
if template:  # the template as shipped; the scenario gives only what an operator sets
    s, c = c, json.load(open(template))
    tolerance = c.get("task", {}).get("tolerance")
    c["task"] = s["task"]
    if tolerance and c["task"]["type"] == "point":
        c["task"]["tolerance"] = tolerance
    c["obstacles"] = s.get("obstacles", [])
    c["sim"] = s["sim"]
    c["state_file"] = "state.json"
c["robot"].update(port=int(rport), clock="realtime")  # a real simulator: the wall clock
c["control"]["port"] = int(cport)
c["telemetry"] = {"csv": "telemetry.csv"}
if lagmodel == "1":  # AMRISim's Seekur Jr. model file: 0.5 m/s², 2.0 rad/s²
    c.setdefault("limits", {}).update({"accel_v_mps2": 0.5, "accel_omega_radps2": 2.0})
if deadtime:
    c["robot"]["dead_time_s"] = float(deadtime)
if margin:
    c.setdefault("clearance", {})["margin_m"] = float(margin)
t = c["task"]  # docs/scenarios.md: point 120 s, a circle two laps; a trajectory file its length and 10 s; an open path its length and 10 s
if "file" in t:  # the run's config lives in the run's folder: the task's file stays the scenario's
    t["file"] = os.path.join(os.path.dirname(os.path.abspath(src)), t["file"])
json.dump(c, open(dst, "w"), indent=2)
rows = list(csv.DictReader(open(t["file"]))) if "file" in t else []
if t["type"] == "point":
    print(120.0)
elif t["type"] == "trajectory":  # as nmpc-score: the file's last time and 10 s to stop
    print(float(rows[-1]["t"]) + 10.0)
elif t["type"] == "path":
    pts = [(float(r["x"]), float(r["y"])) for r in rows] if rows else t["points"]
    if t.get("closed"):
        pts = pts + pts[:1]
    length = sum(math.dist(a, b) for a, b in zip(pts, pts[1:]))
    print(2 * length / t["speed"] if t.get("closed") else length / t["speed"] + 10.0)
else:
    print(2 * 2 * math.pi / abs(t.get("w0", 0.15)))
PY
)
  echo "== $s on AMRISim (real time, ${duration%.*} s, pose from $pose)"
  launch_amrisim "$out" "$sim_dir" "$sport"
  run_bridge_and_nmpcd "$out" "$rport" --sim-start --sim-truth --pose-source "$pose" \
      --duration "$duration" --truth-csv "$out/truth.csv" --odom-csv "$out/odom.csv" \
      --summary-json "$out/robot.json" -remoteHost 127.0.0.1 -remoteRobotTcpPort "$sport"
  if [ "$bridge_status" -ne 0 ]; then
    echo "nmpc-aria-bridge failed ($bridge_status); see $out/bridge.log, $out/nmpcd.log, $out/amrisim.log" >&2
    exit 1
  fi
  # Scored twice by nmpc-score: on the true pose, and on the odometry.
  mkdir -p "$out/odom"
  cp "$out/config.json" "$out/telemetry.csv" "$out/odom/"
  cp "$out/odom.csv" "$out/odom/truth.csv"
  $py -c 'import json,sys; r=json.load(open(sys.argv[1])); r.update(r.pop("odom")); json.dump(r, open(sys.argv[2], "w"), indent=2)' \
      "$out/robot.json" "$out/odom/robot.json"
  build/nmpc-score "$out" > /dev/null        # the one scorer (sim/score.cpp), on the true pose
  build/nmpc-score "$out/odom" > /dev/null   # ... and on the odometry
  NMPC_PLANT_LABEL="AMRISim, true pose" $py scripts/plot_run.py "$out" "$s" > /dev/null
  NMPC_PLANT_LABEL="AMRISim, odometry" $py scripts/plot_run.py "$out/odom" "$s" > /dev/null
  $py scripts/amrisim_summary.py runs/amrisim "$s"
done
[ ${#ids[@]} -gt 1 ] && $py scripts/amrisim_summary.py runs/amrisim "${ids[@]}" > runs/amrisim/summary.md
[ ${#ids[@]} -gt 1 ] && cat runs/amrisim/summary.md
exit 0
}
