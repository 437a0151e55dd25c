#!/usr/bin/python3
"""Plot and score one scenario run: RUN_DIR/ticks.csv + summary.json -> RUN_DIR/run.png, result.md.

    plot_run.py RUN_DIR CONFIG.json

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

# Thesis results (SCENARIOS.md): point = |final - goal| x/y/theta; tracking = RMS x/y/theta (v/omega).
THESIS = {
    "ps-map": {"ACADO simulation": "0.0013 / 0.0064 / 0.0002", "MobileSim": "0.0090 / 0.0010 / 0.0", "real robot": "0.0040 / 0.0330 / 0.0175"},
    "ps-mocap": {"ACADO simulation": "0.0401 / 0.0021 / 0.0006", "real robot": "0.0044 / 0.0002 / 0.0040"},
    "ps-dgps": {"ACADO simulation": "0.0002 / 0.0047 / 0.0936", "real robot": "0.0800 / 0.1590 / 0.0698"},
    "ps-obst": {"ACADO simulation": "0.0408 / 0.0021 / 0.0006", "real robot": "0.0332 / 0.0011 / 0.0216"},
    "tt-map": {"ACADO simulation": "0.00020 / 0.00047 / 0.0016 (0.00052 / 0.00054)", "MobileSim": "0.0213 / 0.0254 / 0.0439 (0.0185 / 0.0234)", "real robot": "0.0370 / 0.0454 / 0.0574 (0.0182 / 0.0178)"},
    "tt-mocap": {"ACADO simulation": "6.27e-5 / 6.49e-5 / 5.71e-5 (3.4e-6 / 3.05e-6)", "real robot": "0.0175 / 0.0182 / 0.0240 (0.0129 / 0.0121)"},
    "tt-dgps": {"ACADO simulation": "0.0006 / 0.0007 / 0.0009 (0.0005 / 0.0004)", "real robot": "0.0315 / 0.0377 / 0.0277 (0.0098 / 0.0171)"},
    "tt-obst": {"ACADO simulation": "converges after the obstacle (no figures)", "real robot": "converges after the obstacle (no figures)"},
}


def ours(summary):
    if summary["kind"] == "point":
        return "{:.2g} / {:.2g} / {:.2g}".format(summary["err_x"], summary["err_y"], summary["err_theta"])
    return "{:.2g} / {:.2g} / {:.2g} ({:.2g} / {:.2g})".format(
        summary["rms_x"], summary["rms_y"], summary["rms_theta"], summary["rms_v"], summary["rms_omega"])


def result_row(scenario, summary):
    clear = summary["min_clearance_m"]
    return "| {} | {} | {} | {} | {} | {} | {:.2f} / {:.2f} / {:.2f} ms, {} / {} it |".format(
        scenario, summary["plant"], ours(summary), "—" if clear is None else "{:.4f}".format(clear),
        "yes" if summary["commands_in_bounds"] else "**no**", summary["fallbacks"],
        summary["median_ms"], summary["p99_ms"], summary["max_ms"], summary["iters_median"], summary["iters_max"])


HEADER = ("| scenario | plant | ours: x / y / θ (v / ω) | min clearance m | in bounds | fallbacks | solve median / p99 / max, iters median / max |\n"
          "|---|---|---|---|---|---|---|")


def main():
    run_dir, cfg_path = sys.argv[1], sys.argv[2]
    scenario = os.path.splitext(os.path.basename(cfg_path))[0]
    cfg = json.load(open(cfg_path))
    summary = json.load(open(os.path.join(run_dir, "summary.json")))
    rows = list(csv.DictReader(open(os.path.join(run_dir, "ticks.csv"))))
    col = lambda k: [float(r[k]) for r in rows]  # noqa: E731
    t = col("t")

    fig = plt.figure(figsize=(15, 9), constrained_layout=True)
    gs = fig.add_gridspec(3, 3)
    ax = fig.add_subplot(gs[:, 0])
    task = cfg["task"]
    if task["type"] == "circle":
        cx, cy = task["center"]
        r = task.get("radius", 1.5)
        a = [i * 2 * math.pi / 400 for i in range(401)]
        ax.plot([cx + r * math.sin(x) for x in a], [cy + r * math.cos(x) for x in a], "--", color="0.5", label="reference")
    else:
        gx, gy, gth = task["goal"]
        ax.plot(gx, gy, "*", ms=14, color="tab:green", label="goal")
        ax.arrow(gx, gy, 0.3 * math.cos(gth), 0.3 * math.sin(gth), width=0.01, color="tab:green")
    for o in cfg.get("obstacles", []):
        ax.add_patch(plt.Circle((o["x"], o["y"]), o["r"], color="tab:red", alpha=0.3))
        ax.plot(o["x"], o["y"], "x", color="tab:red")
    ax.plot(col("x"), col("y"), color="tab:blue", label="robot (true)")
    ax.plot(col("x")[0], col("y")[0], "o", color="tab:blue", label="start")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("(a) trajectory — " + scenario)
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)

    ax = fig.add_subplot(gs[0, 1:])
    ax.plot(t, col("err_x"), label="x_e [m]")
    ax.plot(t, col("err_y"), label="y_e [m]")
    ax.plot(t, col("err_theta"), label="θ_e [rad]")
    ax.set_title("(b) robot-frame error state (eq. 3.3)")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)

    ax = fig.add_subplot(gs[1, 1])
    ax.step(t, col("cmd_v"), where="post", label="commanded")
    ax.plot(t, col("v"), label="actual")
    ax.plot(t, col("ref_v"), "--", label="reference")
    ax.set_title("(c) linear velocity [m/s]")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)

    ax = fig.add_subplot(gs[1, 2])
    ax.step(t, col("cmd_omega"), where="post", label="commanded")
    ax.plot(t, col("omega"), label="actual")
    ax.plot(t, col("ref_omega"), "--", label="reference")
    ax.set_title("(d) angular velocity [rad/s]")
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
        for src, val in THESIS.get(scenario, {}).items():
            f.write("| {} | {} |\n".format(src, val))
    print("plot_run: {}/run.png, {}/result.md".format(run_dir, run_dir))


if __name__ == "__main__":
    main()
