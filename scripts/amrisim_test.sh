#!/usr/bin/env bash
# CI stage: nmpcd on AMRISim through nmpc-aria-bridge, end to end, in real time.
# Builds AriaCoda + AMRISim from the tarballs (cached per tarball hash, see
# scripts/build_third_party.sh), the bridge, the bridge's protocol tests (no ARIA needed), and
# runs tt-map and ps-obst with the SHIPPED config/seekur-jr.json (only its ports, telemetry and
# state file replaced; the scenario's task, obstacles and start added), asserting on the simulator's TRUE pose:
#   tt-map second-lap RMS x / y / θ ≤ 0.010 / 0.012 / 0.020; ps-obst clearance ≥ 0;
#   every command in bounds; no STOP, no missed reply and no expired command before the end; no
#   drive fault.
# Then issue 33's run: ps-obst with its three obstacles as 0.5 m boxes in AMRISim's map
# (config/amrisim/ps-obst-boxes.map) and not in nmpcd's config, 15 s: the robot drives into a
# box; nmpcd must raise a drive fault within 2 s of the touch (true pose) and command no v above
# 0.05 m/s from 2 s after it (scripts/amrisim_drive_fault.py).
# With NMPC_AMRISIM_UNKNOWN=1 (not in CI: its final form passed 12 of 17 runs, docs/perception.md
# has every run and why), then issue 33's stage with unknown obstacles, 60 s (70-90 s of wall
# time): ps-obst's route and told obstacles, AMRISim's map
# (config/amrisim/ps-obst-unknown.map) holding ps-obst's three as boxes and two 0.5 m boxes no
# config names, seen only by the laser (the bridge's --laser, config/amrisim/perception.json),
# and a second AMRISim robot (a Pioneer 3-DX, config/amrisim/crosser.json) driven across the
# route by nmpc-aria-crosser (which yields to the Seekur Jr.'s true pose, a test prop's
# shortcut): the robot reaches the goal (5 cm, 0.05 rad), its body's true-pose clearance to
# every box and to the other robot >= 0, every command in bounds (scripts/amrisim_unknown.py).
#   scripts/amrisim_test.sh [extra run_amrisim.sh flags]
set -euo pipefail
cd "$(dirname "$0")/.."
start=$(date +%s)
bash scripts/setup.sh --amrisim --no-build
# The template carries the drive (accel limits, dead time, margin, EKF, goal tolerance): no
# extra flags. (The scenario files' controller without them: ps-obst's true-pose clearance was
# 0.011-0.053 m over four runs, too thin a gap for a CI check.)
bash scripts/run_amrisim.sh tt-map ps-obst --template config/seekur-jr.json "$@"
bash scripts/run_amrisim.sh ps-obst --template config/seekur-jr.json --map config/amrisim/ps-obst-boxes.map \
    --unknown-obstacles --duration 15 "$@"
cmake --build build -j2 --target nmpc_bridge_tests > /dev/null
build/tests/nmpc_bridge_tests
/usr/bin/python3 - runs/amrisim <<'PY'
import json, os, sys
runs = sys.argv[1]
fails = []
def load(i, *p): return json.load(open(os.path.join(runs, i, *p)))
for i in ("tt-map", "ps-obst"):
    s, r = load(i, "summary.json"), load(i, "robot.json")
    if not s["commands_in_bounds"] or r["out_of_bounds"]:
        fails.append(f"{i}: a command out of bounds")
    for k in ("stops", "missed_replies", "hold_expired", "disconnects"):
        if r[k]:
            fails.append(f"{i}: {k} = {r[k]} (last STOP reason '{r['last_stop_reason']}')")
    if r["end"] != "duration":
        fails.append(f"{i}: the bridge ended by '{r['end']}', not at the end of the run")
    import csv
    faulted = sum(row["drive_fault"] == "1" for row in csv.DictReader(open(os.path.join(runs, i, "telemetry.csv"))))
    if faulted:
        fails.append(f"{i}: a drive fault on {faulted} ticks (the drive does what it is told: none expected)")
t = load("tt-map", "summary.json")
for k, lim in (("rms_x", 0.010), ("rms_y", 0.012), ("rms_theta", 0.020)):
    print(f"tt-map true-pose {k} = {t[k]:.4f} (limit {lim})")
    if not t[k] <= lim:
        fails.append(f"tt-map: second-lap {k} {t[k]:.4f} > {lim}")
c = load("ps-obst", "summary.json")["min_clearance_m"]
print(f"ps-obst true-pose min clearance = {c:.4f} m (limit 0)")
if c is None or not c >= 0:
    fails.append(f"ps-obst: clearance {c} < 0")
if fails:
    print("amrisim_test: FAILED\n  " + "\n  ".join(fails))
    sys.exit(1)
print("amrisim_test: all checks passed")
PY
/usr/bin/python3 scripts/amrisim_drive_fault.py runs/amrisim/ps-obst+ps-obst-boxes config/amrisim/ps-obst-boxes.map
if [ "${NMPC_AMRISIM_UNKNOWN:-0}" = 1 ]; then
  unknown_start=$(date +%s)
  bash scripts/run_amrisim.sh ps-obst --template config/seekur-jr.json --map config/amrisim/ps-obst-unknown.map \
      --perception config/amrisim/perception.json --crosser config/amrisim/crosser.json --duration 60 "$@"
  /usr/bin/python3 scripts/amrisim_unknown.py runs/amrisim/ps-obst+ps-obst-unknown config/amrisim/ps-obst-unknown.map
  echo "amrisim_test: the unknown-obstacle stage took $(( $(date +%s) - unknown_start )) s"
else
  echo "amrisim_test: the unknown-obstacle stage is not run (NMPC_AMRISIM_UNKNOWN=1 runs it; not in CI, see docs/perception.md)"
fi
echo "amrisim_test: $(( $(date +%s) - start )) s"
