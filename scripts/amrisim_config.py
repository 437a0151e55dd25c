#!/usr/bin/python3
"""amrisim_config.py SRC DST ROBOT_PORT CONTROL_PORT DRIVE ACCEL MARGIN TEMPLATE DEAD_TIME [UNKNOWN [DURATION [PERCEPTION]]]

The config nmpcd runs on AMRISim (scripts/run_amrisim.sh, whose flags these arguments are; an
empty string: not given): the scenario file SRC, told the drive that DRIVE (config/seekur-jr.json
unless --no-drive) describes, or TEMPLATE as shipped with SRC's task, obstacles and start; then
ACCEL ("AV AW"), DEAD_TIME and MARGIN over it; the real-time clock, the ports, the telemetry in
the run's folder. UNKNOWN non-empty: no obstacles for nmpcd (the simulator's map has them, nobody
tells nmpcd). PERCEPTION: a JSON file whose `perception` section nmpcd runs (the laser's
obstacles, docs/configuration.md#perception). Written to DST; prints the run's duration in seconds (docs/scenarios.md), or
DURATION when given."""
import csv, json, math, os, sys
src, dst, rport, cport, drive, accel, margin, template, deadtime = sys.argv[1:10]
unknown, duration, perception = (sys.argv[10:] + ["", "", ""])[:3]
c = json.load(open(src))
if drive and not template:  # the drive the template describes, from its one copy
    d = json.load(open(drive))
    c["robot"]["dead_time_s"] = d["robot"]["dead_time_s"]
    for k in ("accel_v_mps2", "accel_omega_radps2"):
        c.setdefault("limits", {})[k] = d["limits"][k]
    c["model"] = d["model"]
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
if accel:
    av, aw = (float(a) for a in accel.split())
    c.setdefault("limits", {}).update({"accel_v_mps2": av, "accel_omega_radps2": aw})
if deadtime:
    c["robot"]["dead_time_s"] = float(deadtime)
if margin:
    c.setdefault("clearance", {})["margin_m"] = float(margin)
if unknown:
    c["obstacles"] = []
if perception:
    p = json.load(open(perception))
    if not isinstance(p.get("perception"), dict):
        sys.exit(f"{perception}: no `perception` section (an object)")
    c["perception"] = p["perception"]
t = c["task"]  # docs/scenarios.md: point 120 s, a circle two laps; a trajectory file its length and 10 s; an open path its length and 10 s
if "file" in t:  # the run's config lives in the run's folder: the task's file stays the scenario's
    t["file"] = os.path.join(os.path.dirname(os.path.abspath(src)), t["file"])
json.dump(c, open(dst, "w"), indent=2)
if duration:
    print(float(duration))
    sys.exit(0)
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
