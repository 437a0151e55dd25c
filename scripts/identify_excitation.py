#!/usr/bin/env python3
"""Writes config/identify-excitation.csv: the reference of the excitation task
(config/identify-excitation.json) that nmpc-identify needs (docs/identify.md).

Steps and ramps in v and omega, within nmpcd's template limits (v in
[-0.3, 0.6] m/s, omega in [-0.7, 0.7] rad/s) and the Seekur Jr.'s (1.2 m/s,
100 deg/s), with room left for the controller to catch up. Two quarter turns
each way bring the heading back; the path stays within about 4 m x 1.5 m.

    python3 scripts/identify_excitation.py > config/identify-excitation.csv
"""
import math

# (kind, duration s, v, omega): "hold" jumps to (v, omega) and keeps it;
# "ramp" goes linearly from the current values to (v, omega).
Q = math.pi / 2
PROFILE = [
    ("hold", 2.0, 0.0, 0.0),
    ("hold", 3.0, 0.3, 0.0),     # steps in v
    ("hold", 3.0, 0.5, 0.0),
    ("hold", 3.0, 0.15, 0.0),
    ("hold", 3.0, 0.0, 0.0),
    ("hold", Q / 0.6, 0.0, 0.6),  # steps in omega: a quarter turn at 0.6 rad/s ...
    ("hold", 2.0, 0.0, 0.0),
    ("hold", Q / 0.3, 0.0, 0.3),  # ... and one at 0.3 rad/s: facing back
    ("hold", 2.0, 0.0, 0.0),
    ("hold", 1.5, 0.0, 0.6),      # omega reversed at once (net turn 0)
    ("hold", 3.0, 0.0, -0.6),
    ("hold", 1.5, 0.0, 0.6),
    ("hold", 2.0, 0.0, 0.0),
    ("ramp", 3.0, 0.5, 0.0),      # ramps in v
    ("ramp", 3.0, 0.0, 0.0),
    ("hold", 2.0, 0.0, 0.0),
    ("hold", 3.0, -0.2, 0.0),     # reverse
    ("hold", 2.0, 0.0, 0.0),
    ("hold", 1.5, 0.0, -0.6),     # omega reversed at once, the other way
    ("hold", 3.0, 0.0, 0.6),
    ("hold", 1.5, 0.0, -0.6),
    ("hold", 2.0, 0.0, 0.0),
    ("ramp", 2.0, 0.0, 0.6),      # ramps in omega (net turn 0)
    ("ramp", 4.0, 0.0, -0.6),
    ("ramp", 2.0, 0.0, 0.0),
    ("hold", 2.0, 0.0, 0.0),
    ("hold", Q / 0.6, 0.0, -0.6),  # two quarter turns back: facing forward
    ("hold", 2.0, 0.0, 0.0),
    ("hold", Q / 0.3, 0.0, -0.3),
    ("hold", 2.0, 0.0, 0.0),
    ("hold", 3.0, 0.3, 0.5),      # arcs: both at once
    ("hold", 3.0, 0.3, -0.5),
    ("hold", 3.0, 0.0, 0.0),
]
SAMPLE = 0.05  # s: a step is a ramp of one sample in the linear interpolation
FINE = 1e-3


def main():
    # Piecewise-linear (v, omega) breakpoints.
    knots = [(0.0, 0.0, 0.0)]
    t = 0.0
    for kind, dur, v, w in PROFILE:
        if kind == "hold":
            knots.append((t + SAMPLE, v, w))
            knots.append((t + dur, v, w))
        else:
            knots.append((t + dur, v, w))
        t += dur
    end = t

    def vel(s):
        for (t0, v0, w0), (t1, v1, w1) in zip(knots, knots[1:]):
            if s <= t1:
                f = 0.0 if t1 <= t0 else (s - t0) / (t1 - t0)
                return v0 + f * (v1 - v0), w0 + f * (w1 - w0)
        return knots[-1][1], knots[-1][2]

    print("t,x,y,theta,v,omega")
    x = y = th = 0.0
    n = int(round(end / SAMPLE))
    sub = int(round(SAMPLE / FINE))
    for k in range(n + 1):
        s = k * SAMPLE
        v, w = vel(s)
        print(f"{s:.2f},{x:.6f},{y:.6f},{th:.6f},{v:.6f},{w:.6f}")
        for i in range(sub):  # midpoint rule on the fine grid
            m = s + (i + 0.5) * FINE
            vm, wm = vel(m)
            thm = th + 0.5 * wm * FINE
            x += vm * math.cos(thm) * FINE
            y += vm * math.sin(thm) * FINE
            th += wm * FINE


if __name__ == "__main__":
    main()
