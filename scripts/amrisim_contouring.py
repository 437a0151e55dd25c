#!/usr/bin/env python3
"""Contouring of a run's true pose against a curve, over a time window.

    scripts/amrisim_contouring.py RUN_DIR T0 T1 [CURVE_CSV]

RUN_DIR/truth.csv (t,x,y,theta,v,...: the bridge's --truth-csv, or a fake-robot run's);
CURVE_CSV has columns x,y and, optionally, v and omega (default: config/scenarios/figure8.csv,
tt-figure8's trajectory, a closed curve whose last sample repeats the first). The curve is the
samples joined by straight segments. Prints one JSON line over the rows with T0 <= t < T1:
RMS and max of the distance to the curve (mm), the mean signed distance (left of the direction
of travel > 0), how many rows the robot moved in (|v| > 0.01 m/s), and, when the curve has v and
omega, the least-squares slope of the signed distance against the curvature omega / v at the
nearest point (mm per 1/m) with its R^2: a negative slope is a robot outside its bends.

Used by docs/path-following.md ("On AMRISim") on runs/amrisim/{tt-figure8,pf-tt-figure8}:
tt-figure8's trajectory is one 60 s lap, so over [60, 120) its robot stands at the end.
"""
import csv
import json
import math
import os
import sys


def main():
    if len(sys.argv) not in (4, 5):
        sys.exit(__doc__)
    run, t0, t1 = sys.argv[1], float(sys.argv[2]), float(sys.argv[3])
    here = os.path.dirname(os.path.abspath(__file__))
    curve = sys.argv[4] if len(sys.argv) == 5 else os.path.join(here, "..", "config", "scenarios", "figure8.csv")
    rows = list(csv.DictReader(open(curve)))
    pts = [(float(r["x"]), float(r["y"])) for r in rows]
    kap = [float(r["omega"]) / float(r["v"]) if "v" in r and "omega" in r and abs(float(r["v"])) > 1e-9 else None
           for r in rows]
    truth = [r for r in csv.DictReader(open(os.path.join(run, "truth.csv"))) if t0 <= float(r["t"]) < t1]
    if not truth:
        sys.exit(f"{run}/truth.csv: no rows with {t0} <= t < {t1}")
    dist, signed, curv, moving = [], [], [], 0
    for r in truth:
        x, y = float(r["x"]), float(r["y"])
        best = None
        for i in range(len(pts) - 1):
            (ax, ay), (bx, by) = pts[i], pts[i + 1]
            dx, dy = bx - ax, by - ay
            l2 = dx * dx + dy * dy
            if l2 == 0.0:
                continue
            u = min(1.0, max(0.0, ((x - ax) * dx + (y - ay) * dy) / l2))
            d = math.hypot(x - ax - u * dx, y - ay - u * dy)
            if best is None or d < best[0]:
                side = math.copysign(d, dx * (y - ay) - dy * (x - ax))
                k = None if kap[i] is None or kap[i + 1] is None else kap[i] + u * (kap[i + 1] - kap[i])
                best = (d, side, k)
        dist.append(best[0])
        signed.append(best[1])
        curv.append(best[2])
        moving += abs(float(r["v"])) > 0.01
    n = len(dist)
    out = {"run": run, "t0": t0, "t1": t1, "rows": n, "moving_rows": moving,
           "rms_mm": round(1e3 * math.sqrt(sum(d * d for d in dist) / n), 2),
           "max_mm": round(1e3 * max(dist), 2),
           "mean_signed_mm": round(1e3 * sum(signed) / n, 2)}
    if all(k is not None for k in curv):
        mk, ms = sum(curv) / n, sum(signed) / n
        sxx = sum((k - mk) ** 2 for k in curv)
        sxy = sum((k - mk) * (s - ms) for k, s in zip(curv, signed))
        syy = sum((s - ms) ** 2 for s in signed)
        if sxx > 0 and syy > 0:
            out["slope_mm_per_curvature"] = round(1e3 * sxy / sxx, 2)
            out["r2"] = round(sxy * sxy / (sxx * syy), 2)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
