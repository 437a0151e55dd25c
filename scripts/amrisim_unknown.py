#!/usr/bin/python3
"""amrisim_unknown.py RUN_DIR MAP -> exit 1 unless the robot reached its goal clear of every box
and of the crossing robot, scored on the simulator's true poses.

RUN_DIR: a scripts/run_amrisim.sh run with --map MAP --perception ... --crosser ...: MAP's boxes
include some that nmpcd's config does not name (only the laser sees them), and a second AMRISim
robot (a Pioneer 3-DX) was driven across the route (RUN_DIR/crosser.csv: its true pose by wall
clock). The Seekur Jr. is scored as AMRISim collides it, its 1.2 x 0.8 m rectangle at its true
pose (RUN_DIR/truth.csv, one row per SIP), the other robot as its 0.511 x 0.4 m rectangle at its
true pose interpolated to the same wall-clock time. Asserted:
  - clearance (least distance between the rectangles) >= 0 to every box and to the other robot;
  - the goal reached: the last true pose within 5 cm and 0.05 rad of the task's goal;
  - every command in bounds (nmpc-score's summary and the bridge's count); the laser's scans
    went to nmpcd; no missed reply, no expired command, no disconnect, the run ran to its end;
  - the crossing happened: the other robot drove (>= 2 m, and arrived) and came within 1.5 m of
    the Seekur Jr.'s body (else the run tests nothing).
Prints the numbers; writes RUN_DIR/unknown.json."""
import bisect
import csv
import json
import math
import sys

from amrisim_geometry import P3DX, SEEKURJR, body, distance, map_boxes, rect

run, mapfile = sys.argv[1:3]
boxes = [rect(b) for b in map_boxes(mapfile)]
truth = list(csv.DictReader(open(f"{run}/truth.csv")))
other = list(csv.DictReader(open(f"{run}/crosser.csv")))
config = json.load(open(f"{run}/config.json"))
summary = json.load(open(f"{run}/summary.json"))
robot = json.load(open(f"{run}/robot.json"))
fails = []
if not truth or "wall" not in truth[0]:
    sys.exit(f"{run}/truth.csv: no rows with a wall column (the bridge's --truth-csv)")
if len(other) < 10:
    sys.exit(f"{run}/crosser.csv: {len(other)} rows: the crossing robot did not run (see {run}/crosser.log)")

ow = [float(r["wall"]) for r in other]


def other_pose(wall):
    """The other robot's true pose at wall-clock time wall (linear between its SIPs)."""
    i = bisect.bisect_left(ow, wall)
    if i <= 0 or i >= len(ow):
        return None
    a, b = other[i - 1], other[i]
    f = (wall - ow[i - 1]) / (ow[i] - ow[i - 1])
    dth = math.remainder(float(b["theta"]) - float(a["theta"]), 2 * math.pi)
    return (float(a["x"]) + f * (float(b["x"]) - float(a["x"])), float(a["y"]) + f * (float(b["y"]) - float(a["y"])),
            float(a["theta"]) + f * dth)


box_min = [math.inf] * len(boxes)
box_at = [None] * len(boxes)
robot_min, robot_at, uncovered = math.inf, None, 0
for r in truth:
    t, x, y, th = float(r["t"]), float(r["x"]), float(r["y"]), float(r["theta"])
    me = body(x, y, th, SEEKURJR)
    for i, b in enumerate(boxes):
        d = distance(me, b)
        if d < box_min[i]:
            box_min[i], box_at[i] = d, t
    p = other_pose(float(r["wall"]))
    if p is None:
        uncovered += 1
        continue
    d = distance(me, body(*p, P3DX))
    if d < robot_min:
        robot_min, robot_at = d, (t, round(x, 3), round(y, 3), tuple(round(v, 3) for v in p))

goal = config["task"]["goal"]
last = truth[-1]
err_xy = math.hypot(float(last["x"]) - goal[0], float(last["y"]) - goal[1])
err_th = abs(math.remainder(float(last["theta"]) - goal[2], 2 * math.pi))
first_at = next((float(r["t"]) for r in truth if math.hypot(float(r["x"]) - goal[0], float(r["y"]) - goal[1]) <= 0.05),
                None)
driven = math.hypot(float(other[-1]["x"]) - float(other[0]["x"]), float(other[-1]["y"]) - float(other[0]["y"]))
arrived = any(r["state"] == "arrived" for r in other)

for i, (d, at) in enumerate(zip(box_min, box_at)):
    print(f"box {i} ({', '.join(f'{v:.2f}' for v in map_boxes(mapfile)[i])}): true-pose clearance {d:.3f} m (at {at:.1f} s)")
print(f"other robot: true-pose clearance {robot_min:.3f} m at t, robot x, y, other x, y, θ = {robot_at}; "
      f"it drove {driven:.2f} m ({'arrived' if arrived else 'did not arrive'}); {uncovered} SIPs outside its log")
print(f"goal: last true pose {err_xy:.4f} m / {err_th:.4f} rad off; within 5 cm first at "
      f"{'never' if first_at is None else f'{first_at:.1f} s'}")
if min(box_min) < 0 or min(box_min) == 0.0:
    fails.append(f"touched box {box_min.index(min(box_min))} (clearance {min(box_min):.3f} m at {box_at[box_min.index(min(box_min))]:.1f} s)")
if not robot_min > 0.0:
    fails.append(f"touched the other robot (at t, robot x, y, other x, y, θ = {robot_at})")
if err_xy > 0.05 or err_th > 0.05:
    fails.append(f"the goal not reached: last true pose {err_xy:.3f} m / {err_th:.3f} rad off (allowed 0.05 / 0.05)")
if not summary.get("commands_in_bounds", False) or robot.get("out_of_bounds"):
    fails.append(f"a command out of bounds (summary commands_in_bounds {summary.get('commands_in_bounds')}, "
                 f"bridge out_of_bounds {robot.get('out_of_bounds')})")
for k in ("missed_replies", "hold_expired", "disconnects"):
    if robot.get(k):
        fails.append(f"{k} = {robot[k]} (last STOP reason '{robot.get('last_stop_reason')}')")
if robot.get("end") != "duration":
    fails.append(f"the bridge ended by '{robot.get('end')}', not at the end of the run")
if not robot.get("scans"):
    fails.append("no scan went to nmpcd (the bridge's --laser, nmpcd's perception section)")
print(f"link: {robot.get('scans')} scans, {robot.get('stops')} STOPs (last '{robot.get('last_stop_reason')}'), "
      f"scan stamps {robot.get('scan_stamps')}")
if driven < 2.0 or not arrived:
    fails.append(f"the other robot drove {driven:.2f} m and {'arrived' if arrived else 'did not arrive'}: no crossing")
if robot_min > 1.5:
    fails.append(f"the other robot never came within 1.5 m of the robot ({robot_min:.2f} m): the crossing tests nothing")
if uncovered > len(truth) // 2:
    fails.append(f"{uncovered} of {len(truth)} SIPs outside the other robot's log")
json.dump({"box_clearance_m": box_min, "robot_clearance_m": robot_min, "robot_closest": robot_at,
           "goal_error_m": err_xy, "goal_error_rad": err_th, "within_5cm_at_s": first_at, "other_driven_m": driven,
           "fails": fails}, open(f"{run}/unknown.json", "w"), indent=2)
if fails:
    print("amrisim_unknown: FAILED\n  " + "\n  ".join(fails))
    sys.exit(1)
print("amrisim_unknown: all checks passed")
