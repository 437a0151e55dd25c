"""Shapes for scoring AMRISim runs on the simulator's true poses (imported by
scripts/amrisim_drive_fault.py and scripts/amrisim_unknown.py).

map_boxes(MAP): the boxes of an AMRISim map file, one axis-aligned rectangle (x0, y0, x1, y1) in
m per group of four LINES. body(x, y, th, size): a robot's rectangle (AMRISim collides a robot
model by its `size`: the Seekur Jr.'s 1.2 x 0.8 m, a Pioneer 3-DX's 0.511 x 0.4 m) at a pose.
distance(a, b): the least distance between two convex polygons, 0 when they overlap."""
import math

SEEKURJR = (1.2, 0.8)   # AMRISim's seekurjr `size` (PioneerRobotModels.world.inc)
P3DX = (0.511, 0.4)     # AMRISim's p3dx `size`


def map_boxes(mapfile):
    lines, section = [], None
    for raw in open(mapfile):
        w = raw.split()
        if w in (["LINES"], ["DATA"]):
            section = w[0]
        elif section == "LINES" and len(w) == 4:
            lines.append([float(v) / 1000.0 for v in w])
    if not lines or len(lines) % 4:
        raise SystemExit(f"{mapfile}: expected boxes, four LINES each; found {len(lines)} lines")
    boxes = []
    for i in range(0, len(lines), 4):
        xs = [v for ln in lines[i:i + 4] for v in (ln[0], ln[2])]
        ys = [v for ln in lines[i:i + 4] for v in (ln[1], ln[3])]
        boxes.append((min(xs), min(ys), max(xs), max(ys)))
    return boxes


def rect(box):
    x0, y0, x1, y1 = box
    return [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]


def body(x, y, th, size):
    c, s, hl, hw = math.cos(th), math.sin(th), size[0] / 2, size[1] / 2
    return [(x + c * bx - s * by, y + s * bx + c * by) for bx, by in ((-hl, hw), (hl, hw), (hl, -hw), (-hl, -hw))]


def _seg_dist(p, a, b):
    dx, dy = b[0] - a[0], b[1] - a[1]
    t = max(0.0, min(1.0, ((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / (dx * dx + dy * dy)))
    return math.hypot(p[0] - a[0] - t * dx, p[1] - a[1] - t * dy)


def _inside(p, poly):
    c = False
    for (ax, ay), (bx, by) in zip(poly, poly[1:] + poly[:1]):
        if (ay > p[1]) != (by > p[1]) and p[0] < ax + (p[1] - ay) * (bx - ax) / (by - ay):
            c = not c
    return c


def distance(a, b):
    if any(_inside(p, b) for p in a) or any(_inside(p, a) for p in b):
        return 0.0
    d = min(_seg_dist(p, u, v) for p in a for u, v in zip(b, b[1:] + b[:1]))
    return min(d, min(_seg_dist(p, u, v) for p in b for u, v in zip(a, a[1:] + a[:1])))
