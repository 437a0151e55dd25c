#!/usr/bin/python3
"""The configs scripts/run_amrisim.sh gives nmpcd on AMRISim (scripts/amrisim_config.py): each
thesis scenario is told the drive config/seekur-jr.json describes (dead time, acceleration
limits, model) unless --no-drive; --accel / --dead-time override it; --template runs the
template as shipped. Exit 1 naming what differs."""
import json
import os
import subprocess
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
THESIS = ["ps-map", "ps-mocap", "ps-dgps", "ps-obst", "tt-map", "tt-mocap", "tt-dgps", "tt-obst"]
TEMPLATE = os.path.join(ROOT, "config", "seekur-jr.json")


def make(scenario, drive=TEMPLATE, accel="", margin="", template="", dead_time=""):
    src = os.path.join(ROOT, "config", "scenarios", scenario + ".json")
    with tempfile.TemporaryDirectory() as d:
        dst = os.path.join(d, "config.json")
        out = subprocess.run([sys.executable, os.path.join(ROOT, "scripts", "amrisim_config.py"), src, dst, "27272",
                              "27373", drive, accel, margin, template, dead_time],
                             check=True, capture_output=True, text=True).stdout
        float(out)  # the run's duration
        return json.load(open(dst))


def drive_of(c):
    return (c["robot"].get("dead_time_s", 0.0), c.get("limits", {}).get("accel_v_mps2"),
            c.get("limits", {}).get("accel_omega_radps2"), c.get("model", {"type": "kinematic"}))


def main():
    t = json.load(open(TEMPLATE))
    want = drive_of(t)
    bad = []
    for s in THESIS:
        scenario = json.load(open(os.path.join(ROOT, "config", "scenarios", s + ".json")))
        got = drive_of(make(s))
        if got != want:
            bad.append("{}: told {} by default, the template's drive is {}".format(s, got, want))
        if drive_of(make(s, drive="")) != drive_of(scenario):
            bad.append("{}: --no-drive changed the scenario file's drive".format(s))
        c = make(s, accel="0.5 2.0", dead_time="0.25")
        if drive_of(c)[:3] != (0.25, 0.5, 2.0):
            bad.append("{}: --accel 0.5 2.0 --dead-time 0.25 gave {}".format(s, drive_of(c)[:3]))
        c = make(s, template=TEMPLATE)
        if drive_of(c) != want or c["task"]["type"] != scenario["task"]["type"]:
            bad.append("{}: --template did not run the template's drive with the scenario's task".format(s))
    for b in bad:
        print("test_amrisim_config: " + b)
    print("test_amrisim_config: {} scenario(s), {} problem(s)".format(len(THESIS), len(bad)))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
