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
import math
import sys

run, mapfile = sys.argv[1:3]

# The boxes: axis-aligned rectangles, one per four lines (m).
lines, section = [], None
for raw in open(mapfile):
    w = raw.split()
    if w in (["LINES"], ["DATA"]):
        section = w[0]
    elif section == "LINES" and len(w) == 4:
        lines.append([float(v) / 1000.0 for v in w])
boxes = []
for i in range(0, len(lines) - 3, 4):
    xs = [v for ln in lines[i:i + 4] for v in (ln[0], ln[2])]
    ys = [v for ln in lines[i:i + 4] for v in (ln[1], ln[3])]
    boxes.append((min(xs), min(ys), max(xs), max(ys)))

# The robot's body in its own frame: AMRISim's seekurjr is `size [1.2 0.8]`, and its collisions
# are those of that rectangle (its octagon's corners do not keep it off a box: a run stopped
# dead with the rectangle touching and the octagon 3.8 cm away).
BODY = [(-0.6, 0.4), (0.6, 0.4), (0.6, -0.4), (-0.6, -0.4)]


def seg_dist(p, a, b):
    ax, ay, bx, by = a[0], a[1], b[0], b[1]
    dx, dy = bx - ax, by - ay
    t = max(0.0, min(1.0, ((p[0] - ax) * dx + (p[1] - ay) * dy) / (dx * dx + dy * dy)))
    return math.hypot(p[0] - ax - t * dx, p[1] - ay - t * dy)


def inside(p, poly):
    c = False
    for (ax, ay), (bx, by) in zip(poly, poly[1:] + poly[:1]):
        if (ay > p[1]) != (by > p[1]) and p[0] < ax + (p[1] - ay) * (bx - ax) / (by - ay):
            c = not c
    return c


def distance(x, y, th, box):
    """Least distance between the body at (x, y, th) and the box (0 when they overlap)."""
    c, s = math.cos(th), math.sin(th)
    body = [(x + c * bx - s * by, y + s * bx + c * by) for bx, by in BODY]
    x0, y0, x1, y1 = box
    rect = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
    if any(inside(p, rect) for p in body) or any(inside(p, body) for p in rect):
        return 0.0
    d = min(seg_dist(p, a, b) for p in body for a, b in zip(rect, rect[1:] + rect[:1]))
    return min(d, min(seg_dist(p, a, b) for p in rect for a, b in zip(body, body[1:] + body[:1])))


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
