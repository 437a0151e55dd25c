#!/usr/bin/python3
"""amrisim_spin_report.py RUN_DIR: the table of scripts/amrisim_spin.sh's run (RUN_DIR/spin.csv).

For each true box seen (a track within 0.5 m of its centre), while the robot turns (|omega| >
0.2 rad/s) and while it stands (|omega| < 0.02): the disc's radius less inflate_m (median / max),
its speed |(vx, vy)| (median / max) and its centre's distance from the box's centre (median /
max); and the tracks further than 0.5 m from every box (phantoms). Prints a markdown table and
writes RUN_DIR/spin.json."""
import csv, json, statistics, sys

run = sys.argv[1]
inflate = json.load(open(f"{run}/config.json"))["perception"]["inflate_m"]
rows = list(csv.DictReader(open(f"{run}/spin.csv")))
names = "ABC"
out = {}
print("| box | robot | samples | disc r − inflate median / max m | speed median / max m/s | centre off median / max m |")
print("|---|---|---|---|---|---|")
for phase, test in (("turning", lambda w: abs(w) > 0.2), ("standing", lambda w: abs(w) < 0.02)):
    for b in range(3):
        sel = [r for r in rows if int(r["box"]) == b and float(r["box_d"]) < 0.5 and test(float(r["omega"]))]
        if not sel:
            continue
        rr = [float(r["r"]) - inflate for r in sel]
        sp = [(float(r["vx"]) ** 2 + float(r["vy"]) ** 2) ** 0.5 for r in sel]
        dd = [float(r["box_d"]) for r in sel]
        m = lambda a: (round(statistics.median(a), 3), round(max(a), 3))
        out[f"{names[b]}-{phase}"] = {"samples": len(sel), "r": m(rr), "speed": m(sp), "off": m(dd)}
        print(f"| {names[b]} | {phase} | {len(sel)} | {m(rr)[0]} / {m(rr)[1]} | {m(sp)[0]} / {m(sp)[1]} | {m(dd)[0]} / {m(dd)[1]} |")
phantom = [r for r in rows if float(r["box_d"]) >= 0.5]
out["phantom_samples"] = len(phantom)
out["turning_samples"] = sum(abs(float(r["omega"])) > 0.2 for r in rows)
print(f"tracks further than 0.5 m from every box: {len(phantom)} samples; state samples while turning: {out['turning_samples']}")
json.dump(out, open(f"{run}/spin.json", "w"), indent=2)
