#!/usr/bin/python3
"""summarize.py RUNS_DIR ID... -> RUNS_DIR/summary.md (one table) and RUNS_DIR/thumbnails.png."""
import datetime
import json
import os
import platform
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.image as mpimg  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from plot_run import HEADER, THESIS, fmt, result_row  # noqa: E402


def main():
    runs, ids = sys.argv[1], sys.argv[2:]
    lines = ["Generated {} on {} ({} cores).".format(
        datetime.datetime.now().strftime("%Y-%m-%d %H:%M"), platform.node() or "?", os.cpu_count()), "", HEADER]
    for i in ids:
        lines.append(result_row(i, json.load(open(os.path.join(runs, i, "summary.json")))))
    lines += ["", "| scenario | thesis ACADO simulation | thesis real robot |", "|---|---|---|"]
    for i in ids:
        lines.append("| {} | {} | {} |".format(i, fmt(THESIS.get(i, {}).get("ACADO simulation", "—")),
                                               fmt(THESIS.get(i, {}).get("real robot", "—"))))
    open(os.path.join(runs, "summary.md"), "w").write("\n".join(lines) + "\n")

    fig, axes = plt.subplots(2, 4, figsize=(20, 8), constrained_layout=True)
    for ax, i in zip(axes.flat, ids):
        ax.imshow(mpimg.imread(os.path.join(runs, i, "run.png")))
        ax.set_title(i)
        ax.axis("off")
    fig.savefig(os.path.join(runs, "thumbnails.png"), dpi=110)
    print("\n".join(lines))
    print("summarize: {}/summary.md, {}/thumbnails.png".format(runs, runs))


if __name__ == "__main__":
    main()
