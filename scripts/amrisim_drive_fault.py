#!/usr/bin/python3
"""amrisim_drive_fault.py RUN_DIR MAP -> exit 1 unless nmpcd braked for the box it drove into.

RUN_DIR: a scripts/run_amrisim.sh run with --map MAP --unknown-obstacles (the boxes are in the
simulator's map, not in nmpcd's config). The touch is scored on the simulator's true pose
(RUN_DIR/truth.csv): the first SIP at which the Seekur Jr.'s body (AMRISim's model: 1.2 x 0.8 m)
comes within 2 cm of a box (each group of four LINES of MAP). Asserted, from nmpcd's telemetry (RUN_DIR/telemetry.csv) and log:
  - it touched a box;
  - the drive fault was raised (telemetry's drive_fault 1) within 2 s of the touch, not before;
  - from 2 s after the touch to the end, no command of v > 0.05 m/s, in nmpcd's telemetry and
    in what the bridge drove (truth.csv's cmd_v);
  - the log says `drive fault:` once.
Prints the touch, the fault and the largest command after it."""
import csv
import sys

from amrisim_geometry import SEEKURJR, body, map_boxes, rect
from amrisim_geometry import distance as polygon_distance

run, mapfile = sys.argv[1:3]

# The boxes, and the robot's body: AMRISim's seekurjr is `size [1.2 0.8]`, and its collisions
# are those of that rectangle (its octagon's corners do not keep it off a box: a run stopped
# dead with the rectangle touching and the octagon 3.8 cm away).
boxes = [rect(b) for b in map_boxes(mapfile)]


def distance(x, y, th, box):
    """Least distance between the body at (x, y, th) and the box (0 when they overlap)."""
    return polygon_distance(body(x, y, th, SEEKURJR), box)


truth = list(csv.DictReader(open(f"{run}/truth.csv")))
tel = list(csv.DictReader(open(f"{run}/telemetry.csv")))
log = open(f"{run}/nmpcd.log").read()
fails = []
touched = next((float(r["t"]) for r in truth
                if min(distance(float(r["x"]), float(r["y"]), float(r["theta"]), b) for b in boxes) <= 0.02), None)
raised = next((float(r["t"]) for r in tel if r["drive_fault"] == "1"), None)
if touched is None:
    fails.append("the robot never touched a box (true pose)")
elif raised is None:
    fails.append(f"touched a box at {touched:.2f} s, no drive fault raised")
else:
    late = [r for r in tel if float(r["t"]) >= touched + 2.0]
    pushed = max([float(r["cmd_v"]) for r in late] or [0.0])
    driven = max([float(r["cmd_v"]) for r in truth if float(r["t"]) >= touched + 2.0] or [0.0])
    print(f"amrisim drive fault: touched a box at {touched:.2f} s (true pose), fault raised at {raised:.2f} s "
          f"({raised - touched:.2f} s later); from {touched + 2.0:.2f} s to the end ({len(late)} ticks) the largest "
          f"command v = {pushed:.3f} m/s, the bridge drove at most {driven:.3f} m/s")
    if not 0.0 <= raised - touched <= 2.0:
        fails.append(f"the fault was raised {raised - touched:.2f} s after the touch (allowed: 0 to 2 s)")
    if len(late) < 8:
        fails.append(f"only {len(late)} ticks after touch + 2 s: the run is too short to show the brake")
    if pushed > 0.05 or driven > 0.05:
        fails.append(f"commanded v = {max(pushed, driven):.3f} m/s into the box after touch + 2 s")
n = log.count("drive fault: the robot does not move as commanded")
if n != 1:
    fails.append(f"the log says 'drive fault:' {n} times (once expected)")
if fails:
    print("amrisim_drive_fault: FAILED\n  " + "\n  ".join(fails))
    sys.exit(1)
print("amrisim_drive_fault: all checks passed")
