#!/usr/bin/python3
"""Plot one end-to-end run that nmpc-score has scored -> RUN_DIR/run.png, result.md.

    plot_run.py RUN_DIR SCENARIO_ID

Draws only: the scores come from RUN_DIR/summary.json and the reference from
RUN_DIR/reference.csv, both written by build/nmpc-score (sim/score.cpp, the one
scorer); the true path from truth.csv (the bridge), the ticks from telemetry.csv
(nmpcd); the thesis's figures from config/thesis_results.json.

Panels follow the thesis's figures: (a) trajectory with reference and obstacles to
scale, (b) error state, (c) linear and (d) angular velocity commanded / actual /
reference, (e) compute time per tick.
"""
import csv
import json
import math
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
THESIS = json.load(open(os.path.join(ROOT, "config", "thesis_results.json")))["scenarios"]


def fmt(vals):
    """x / y / theta (v / omega), as the thesis's tables print them."""
    if isinstance(vals, str):
        return vals
    s = " / ".join("{:.2g}".format(v) for v in vals[:3])
    return s + (" ({})".format(" / ".join("{:.2g}".format(v) for v in vals[3:])) if len(vals) > 3 else "")


def ours(summary):
    if summary["kind"] == "point":
        return fmt([summary["err_x"], summary["err_y"], summary["err_theta"]])
    if summary["kind"] == "path":
        return "contouring RMS {:.2g} / max {:.2g} m, end {:.2g} m / {:.2g} rad".format(
            summary["rms_contour"], summary["max_contour"], summary["end_err"], summary["end_err_theta"])
    return fmt([summary[k] for k in ("rms_x", "rms_y", "rms_theta", "rms_v", "rms_omega")])


def result_row(scenario, summary):
    clear = summary["min_clearance_m"]
    return "| {} | {} | {} | {} | {} | {} | {:.2f} / {:.2f} / {:.2f} ms, {} / {} |".format(
        scenario, summary["plant"], ours(summary), "—" if clear is None else "{:.4f}".format(clear),
        "yes" if summary["commands_in_bounds"] else "**no**", summary["fallbacks"],
        summary["median_ms"], summary["p99_ms"], summary["max_ms"], summary["iters_median"], summary["iters_max"])


HEADER = ("| scenario | plant | ours: x / y / θ (v / ω) | min clearance m | in bounds | fallbacks | solve median / p99 / max, Ipopt iterations median / max |\n"
          "|---|---|---|---|---|---|---|")


def draw_walkers(ax, run_dir, cfg, truth):
    """The walkers' true tracks (RUN_DIR/walkers.csv, written by the fake robot), each with its
    disc (walker + robot radius) every 2 s and where the robot was then, and where it ended."""
    path = os.path.join(run_dir, "walkers.csv")
    if not os.path.exists(path):
        return
    rows = list(csv.DictReader(open(path)))
    robot_r = cfg.get("sim", {}).get("tracker", {}).get("robot_radius_m", 0.55)
    at = {round(float(r["t"]), 4): r for r in truth}
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for k, wid in enumerate(sorted({r["id"] for r in rows}, key=int)):
        w = [r for r in rows if r["id"] == wid]
        c = colors[(k + 3) % len(colors)]
        xs, ys = [float(r["x"]) for r in w], [float(r["y"]) for r in w]
        ax.plot(xs, ys, ":", color=c, lw=1.2, label="walker {} (true)".format(wid) if k < 6 else None)
        ax.plot(xs[0], ys[0], "s", color=c, ms=4)
        last = -1e9
        for r in w:
            t = float(r["t"])
            if t - last < 2.0 and r is not w[-1]:
                continue
            last = t
            x, y = float(r["x"]), float(r["y"])
            ax.add_patch(plt.Circle((x, y), float(r["r"]) + robot_r, fill=False, color=c, alpha=0.35, lw=0.8))
            ax.annotate("{:.0f}".format(t), (x, y), fontsize=6, color=c)
            p = at.get(round(t, 4))
            if p is not None:  # the robot at the same time
                ax.plot(float(p["x"]), float(p["y"]), ".", color="tab:blue", ms=4)
                ax.annotate("{:.0f}".format(t), (float(p["x"]), float(p["y"])), fontsize=6, color="tab:blue")


def main():
    run_dir, scenario = sys.argv[1], sys.argv[2]
    cfg = json.load(open(os.path.join(run_dir, "config.json")))
    summary = json.load(open(os.path.join(run_dir, "summary.json")))
    summary["plant"] = os.environ.get("NMPC_PLANT_LABEL") or summary["plant"]  # e.g. "AMRISim, true pose"
    ref = list(csv.DictReader(open(os.path.join(run_dir, "reference.csv"))))
    truth = list(csv.DictReader(open(os.path.join(run_dir, "truth.csv"))))
    tel = list(csv.DictReader(open(os.path.join(run_dir, "telemetry.csv"))))
    col = lambda k: [float(r[k]) for r in tel]  # noqa: E731
    tcol = lambda k: [float(r[k]) for r in truth]  # noqa: E731
    t = col("t")

    fig = plt.figure(figsize=(15, 9), constrained_layout=True)
    gs = fig.add_gridspec(3, 3)
    ax = fig.add_subplot(gs[:, 0])
    task = cfg["task"]
    if task["type"] != "point":
        ax.plot([float(r["x"]) for r in ref], [float(r["y"]) for r in ref], "--", color="0.5", label="reference")
    else:
        gx, gy, gth = task["goal"]
        ax.plot(gx, gy, "*", ms=14, color="tab:green", label="goal")
        ax.arrow(gx, gy, 0.3 * math.cos(gth), 0.3 * math.sin(gth), width=0.01, color="tab:green")
    for o in cfg.get("obstacles", []):
        ax.add_patch(plt.Circle((o["x"], o["y"]), o["r"], color="tab:red", alpha=0.3))
        ax.plot(o["x"], o["y"], "x", color="tab:red")
    ax.plot(tcol("x"), tcol("y"), color="tab:blue", label="robot (true)")
    ax.plot(tcol("x")[0], tcol("y")[0], "o", color="tab:blue", label="start")
    draw_walkers(ax, run_dir, cfg, truth)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("(a) trajectory — {} ({} plant)".format(scenario, summary["plant"]))
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)

    ax = fig.add_subplot(gs[0, 1:])
    if task["type"] == "path":  # contouring and lag error, and the progress along the path
        ax.plot(t, col("contouring_m"), label="contouring [m]")
        ax.plot(t, col("lag_m"), label="lag [m]")
        ax.set_title("(b) path errors and progress (s / length, right)")
        ax.legend(fontsize=8, loc="upper left")
        ax2 = ax.twinx()
        ax2.plot(t, col("progress_fraction"), color="0.4", label="progress")
        ax2.set_ylabel("progress")
    else:
        ax.plot(t, col("err_x"), label="x_e [m]")
        ax.plot(t, col("err_y"), label="y_e [m]")
        ax.plot(t, col("err_theta"), label="θ_e [rad]")
        ax.set_title("(b) robot-frame error state (eq. 3.3)")
        ax.legend(fontsize=8)
    ax.grid(alpha=0.3)

    for cell, key, title in ((gs[1, 1], "v", "(c) linear velocity [m/s]"),
                             (gs[1, 2], "omega", "(d) angular velocity [rad/s]")):
        ax = fig.add_subplot(cell)
        ax.step(t, col("cmd_" + key), where="post", label="commanded")
        ax.plot(tcol("t"), tcol(key), label="actual")
        ax.plot(t, col("ref_" + key), "--", label="reference")
        ax.set_title(title)
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)

    ax = fig.add_subplot(gs[2, 1:])
    ax.plot(t, col("solve_ms"), ".", ms=3)
    ax.set_yscale("log")
    ax.set_xlabel("t [s]")
    ax.set_title("(e) compute time per tick [ms] (median {:.2f}, p99 {:.2f})".format(summary["median_ms"], summary["p99_ms"]))
    ax.grid(alpha=0.3, which="both")
    fig.savefig(os.path.join(run_dir, "run.png"), dpi=90)

    with open(os.path.join(run_dir, "result.md"), "w") as f:
        f.write(HEADER + "\n" + result_row(scenario, summary) + "\n\n")
        f.write("Thesis ({}):\n\n| source | x / y / θ (v / ω) |\n|---|---|\n".format(
            "steady-state |final − goal|" if summary["kind"] == "point" else "second-lap RMS"))
        # (the thesis has no path-following runs: pf-* scenarios list none)
        for src, val in THESIS.get(scenario, {}).items():
            f.write("| {} | {} |\n".format(src, fmt(val)))
    print("plot_run: {}/run.png, {}/result.md".format(run_dir, run_dir))


if __name__ == "__main__":
    main()
