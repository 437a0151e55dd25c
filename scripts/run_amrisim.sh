#!/usr/bin/env bash
# Runs thesis scenarios on AMRISim (MobileSim's successor, a real ARIA robot simulator) in real
# time: AMRISim headless on a virtual display, nmpc-aria-bridge (ARIA client of the simulator,
# protocol-v1 server) and nmpcd; then scores each run on the simulator's true pose and on the
# odometry the controller saw, as docs/scenarios.md defines, and plots both.
#
#   scripts/run_amrisim.sh ID...|all [--pose-source odometry|simulator] [--no-drive] [--accel AV AW]
#                          [--dead-time S] [--margin M] [--template FILE]
#                          [--map FILE] [--unknown-obstacles] [--duration S] [--perception FILE]
#                          [--crosser FILE]
#
# nmpcd is told the drive config/seekur-jr.json describes (AMRISim's Seekur Jr., identified with
# nmpc-identify, see the template's description): robot.dead_time_s, limits.accel_v_mps2,
# limits.accel_omega_radps2 and model, read from the template (its one copy), over the
# scenario file's values. The flags below change that, in this order:
# --no-drive: none of it: the scenario file's controller as it is (no dead time, no
#   acceleration limits; how the AMRISim table of docs/results.md was made).
# --accel AV AW: limits.accel_v_mps2 = AV, limits.accel_omega_radps2 = AW (e.g. 0.5 2.0, the
#   values AMRISim's model file names and the simulator does not reach).
# --dead-time S: robot.dead_time_s = S (0: none).
# --margin M: clearance.margin_m = M (room for what the controller's model does not know).
# --pose-source simulator: nmpcd is given the simulator's true pose (a perfect localization,
#   1 mm / 1 degree) instead of the drifting odometry.
# --template FILE: nmpcd runs FILE (e.g. config/seekur-jr.json) as shipped, its own drive
#   included, only its ports, its telemetry and state file (into the run's folder) replaced, and
#   the scenario's task (a point goal keeps FILE's tolerance), obstacles and start added, as an
#   operator would set them.
# --map FILE: AMRISim loads the map FILE (e.g. config/amrisim/ps-obst-boxes.map: ps-obst's three
#   obstacles as 0.5 m boxes) instead of an empty one; the run's folder is ID+NAME (NAME: FILE's
#   name without .map).
# --unknown-obstacles: nmpcd is given no obstacles (only the simulator's map has them).
# --duration S: the run lasts S s instead of the scenario's duration.
# --perception FILE: nmpcd runs FILE's `perception` section (e.g. config/amrisim/perception.json)
#   and the bridge sends it the laser's scans (--laser).
# --crosser FILE: a second robot in AMRISim (on the next port) driven across the route by
#   nmpc-aria-crosser as FILE says (e.g. config/amrisim/crosser.json: model, from, to, speed,
#   go_after_s after nmpcd's control port opens); its true pose in the run's crosser.csv.
# Output: runs/amrisim/ID/{config.json,truth.csv,odom.csv,telemetry.csv,robot.json,*.log,
#   run.png,summary.json} and ID/odom/ (the same scored on odometry); for several IDs also
#   runs/amrisim/summary.md. Builds AriaCoda + AMRISim from the tarballs first (cached, see
#   scripts/build_third_party.sh). Ports: NMPC_ROBOT_PORT (27272), NMPC_CONTROL_PORT (27373),
#   NMPC_SIM_PORT (28101).
{  # parsed whole before it runs, so editing this file cannot change a run in progress
set -euo pipefail
cd "$(dirname "$0")/.."
usage() { echo "usage: $0 ID...|all [--pose-source odometry|simulator] [--no-drive] [--accel AV AW] [--dead-time S] [--margin M] [--template FILE] [--map FILE] [--unknown-obstacles] [--duration S] [--perception FILE] [--crosser FILE]" >&2; exit 2; }
[ $# -ge 1 ] || usage
ids=(); pose=odometry; drive=config/seekur-jr.json; accel=""; margin=""; template=""; deadtime=""; map=""; unknown=""; dur=""; perception=""; crosser=""
number() { [[ $2 =~ ^[0-9]*\.?[0-9]+$ ]] || { echo "$1: '$2' is not a number >= 0" >&2; exit 2; }; }
while [ $# -gt 0 ]; do
  case "$1" in
    --pose-source) [ $# -ge 2 ] || usage; pose=$2; shift ;;
    --no-drive) drive="" ;;
    --accel) [ $# -ge 3 ] || usage; number --accel "$2"; number --accel "$3"; accel="$2 $3"; shift 2 ;;
    --lag-model) echo "--lag-model is gone: the template's drive (dead time, limits, model) is told by default;" \
                      "--no-drive for none, --accel 0.5 2.0 for what it told (AMRISim's model-file limits)" >&2; exit 2 ;;
    --margin) [ $# -ge 2 ] || usage; margin=$2; shift ;;
    --dead-time) [ $# -ge 2 ] || usage; deadtime=$2; shift
      [[ $deadtime =~ ^[0-9]*\.?[0-9]+$ ]] || { echo "--dead-time: '$deadtime' is not a number of seconds >= 0" >&2; exit 2; } ;;
    --template) [ $# -ge 2 ] || usage; template=$2; shift; [ -f "$template" ] || { echo "no template $template" >&2; exit 2; } ;;
    --map) [ $# -ge 2 ] || usage; map=$(realpath "$2"); shift; [ -f "$map" ] || { echo "no map $map" >&2; exit 2; } ;;
    --unknown-obstacles) unknown=1 ;;
    --duration) [ $# -ge 2 ] || usage; number --duration "$2"; dur=$2; shift ;;
    --perception) [ $# -ge 2 ] || usage; perception=$2; shift; [ -f "$perception" ] || { echo "no perception file $perception" >&2; exit 2; } ;;
    --crosser) [ $# -ge 2 ] || usage; crosser=$2; shift; [ -f "$crosser" ] || { echo "no crosser file $crosser" >&2; exit 2; } ;;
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
build_with_aria nmpcd nmpc-aria-bridge nmpc-score ${crosser:+nmpc-aria-crosser}

outs=()
for s in "${ids[@]}"; do
  src=config/scenarios/$s.json
  [ -f "$src" ] || { echo "no scenario '$s' (looked for $src)" >&2; exit 2; }
  out=runs/amrisim/$s${map:++$(basename "$map" .map)}; rm -rf "$out"; mkdir -p "$out"
  duration=$($py scripts/amrisim_config.py "$src" "$out/config.json" "$rport" "$cport" "$drive" "$accel" "$margin" "$template" "$deadtime" "$unknown" "$dur" "$perception")
  echo "== $s on AMRISim (real time, ${duration%.*} s, pose from $pose, drive ${template:-${drive:-none}}${accel:+, accel $accel}${deadtime:+, dead time $deadtime s}${map:+, map $map}${unknown:+, obstacles not told}${perception:+, laser}${crosser:+, a second robot crossing})"
  launch_amrisim "$out" "$sim_dir" "$sport" "$map" "${crosser:+$($py -c 'import json,sys; print(json.load(open(sys.argv[1]))["model"])' "$crosser")}"
  if [ -n "$crosser" ]; then launch_crosser "$out" "$crosser" $(( sport + 1 )) "$cport"; fi
  run_bridge_and_nmpcd "$out" "$rport" ${perception:+--laser} --sim-start --sim-truth --pose-source "$pose" \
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
  $py scripts/amrisim_summary.py runs/amrisim "$(basename "$out")"
  outs+=("$(basename "$out")")
done
[ ${#ids[@]} -gt 1 ] && $py scripts/amrisim_summary.py runs/amrisim "${outs[@]}" > runs/amrisim/summary.md
[ ${#ids[@]} -gt 1 ] && cat runs/amrisim/summary.md
exit 0
}
