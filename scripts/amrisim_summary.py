#!/usr/bin/python3
"""amrisim_summary.py RUNS_DIR ID... -> a markdown table of AMRISim runs on stdout.

Reads RUNS_DIR/ID/summary.json (scored on the simulator's true pose), RUNS_DIR/ID/odom/summary.json
(scored on the odometry nmpcd saw) and RUNS_DIR/ID/robot.json (the bridge's counts), all written by
scripts/run_amrisim.sh through plot_run.py, and sets them beside the thesis's MobileSim figures."""
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from plot_run import THESIS, ours  # noqa: E402


def row(runs, i):
    true = json.load(open(os.path.join(runs, i, "summary.json")))
    odom = json.load(open(os.path.join(runs, i, "odom", "summary.json")))
    robot = json.load(open(os.path.join(runs, i, "robot.json")))
    clear = lambda s: "—" if s["min_clearance_m"] is None else "{:.3f}".format(s["min_clearance_m"])  # noqa: E731
    return "| {} | {} | {} | {} / {} | {} | {} / {} / {} | {} | {} |".format(
        i, ours(true), ours(odom), clear(true), clear(odom),
        "yes" if true["commands_in_bounds"] else "**no**",
        robot["stops"], robot["missed_replies"], robot["hold_expired"], true["fallbacks"],
        THESIS.get(i, {}).get("MobileSim", "—"))


def main():
    runs, ids = sys.argv[1], sys.argv[2:]
    print("| scenario | true pose: x / y / θ (v / ω) | odometry: x / y / θ (v / ω) | min clearance m true / odom "
          "| in bounds | STOPs / missed replies / expired | fallbacks | thesis MobileSim |")
    print("|---|---|---|---|---|---|---|---|")
    for i in ids:
        print(row(runs, i))


if __name__ == "__main__":
    main()
