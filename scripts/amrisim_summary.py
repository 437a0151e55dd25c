#!/usr/bin/python3
"""amrisim_summary.py RUNS_DIR ID... [--png FILE] -> a markdown table of AMRISim runs on stdout.

--png FILE: also the runs' true-pose plots (run.png) side by side, small, in one image.

Reads RUNS_DIR/ID/summary.json (scored on the simulator's true pose), RUNS_DIR/ID/odom/summary.json
(scored on the odometry nmpcd saw) and RUNS_DIR/ID/robot.json (the bridge's counts), all written by
scripts/run_amrisim.sh through nmpc-score, and sets them beside the thesis's MobileSim figures."""
import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from plot_run import THESIS, fmt, ours  # noqa: E402


def row(runs, i):
    true = json.load(open(os.path.join(runs, i, "summary.json")))
    odom = json.load(open(os.path.join(runs, i, "odom", "summary.json")))
    robot = json.load(open(os.path.join(runs, i, "robot.json")))
    clear = lambda s: "—" if s["min_clearance_m"] is None else "{:.3f}".format(s["min_clearance_m"])  # noqa: E731
    return "| {} | {} | {} | {} / {} | {} | {} / {} / {} | {} | {} |".format(
        i, ours(true), ours(odom), clear(true), clear(odom),
        "yes" if true["commands_in_bounds"] else "**no**",
        robot["stops"], robot["missed_replies"], robot["hold_expired"], true["fallbacks"],
        fmt(THESIS.get(i, {}).get("MobileSim", "—")))


def thumbnails(runs, ids, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.image as mpimg
    import matplotlib.pyplot as plt
    cols = min(4, len(ids))
    rows = (len(ids) + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4 * cols, 2.5 * rows), constrained_layout=True, squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    for ax, i in zip(axes.flat, ids):
        ax.imshow(mpimg.imread(os.path.join(runs, i, "run.png")))
        ax.set_title(i + " (AMRISim, true pose)", fontsize=8)
    fig.savefig(path, dpi=80)


def main():
    args = sys.argv[1:]
    png = None
    if "--png" in args:
        k = args.index("--png")
        png = args[k + 1]
        del args[k:k + 2]
    runs, ids = args[0], args[1:]
    if png:
        thumbnails(runs, ids, png)
    print("| scenario | true pose: x / y / θ (v / ω) | odometry: x / y / θ (v / ω) | min clearance m true / odom "
          "| in bounds | STOPs / missed replies / expired | fallbacks | thesis MobileSim |")
    print("|---|---|---|---|---|---|---|---|")
    for i in ids:
        print(row(runs, i))


if __name__ == "__main__":
    main()
