#!/usr/bin/python3
"""Score and plot one end-to-end run -> RUN_DIR/summary.json, run.png, result.md.

    plot_run.py RUN_DIR SCENARIO.json

Reads the fake robot's true trajectory (truth.csv, robot.json) and nmpcd's
telemetry (telemetry.csv). Scores exactly as ../shared/SCENARIOS.md defines:
point stabilization |final pose - goal| (theta wrapped); tracking RMS over the
second lap of the robot-frame error and of v - v_r, omega - omega_r; minimum
clearance over the fine simulated path; commands in bounds; compute time.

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


def wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


def percentile(xs, p):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(p * len(xs)))] if xs else float("nan")


def score(run_dir, cfg):
    truth = list(csv.DictReader(open(os.path.join(run_dir, "truth.csv"))))
    tel = list(csv.DictReader(open(os.path.join(run_dir, "telemetry.csv"))))
    robot = json.load(open(os.path.join(run_dir, "robot.json")))
    task = cfg["task"]
    s = {"plant": os.environ.get("NMPC_PLANT_LABEL") or cfg.get("sim", {}).get("plant", "perfect"), "ticks": len(tel),
         "min_clearance_m": robot["min_clearance_m"]}
    if task["type"] == "point":
        gx, gy, gth = task["goal"]
        s.update(kind="point", err_x=abs(robot["x"] - gx), err_y=abs(robot["y"] - gy),
                 err_theta=abs(wrap(robot["theta"] - gth)))
    else:
        cx, cy = task["center"]
        r, w0 = task.get("radius", 1.5), task.get("w0", 0.15)
        lap = 2 * math.pi / abs(w0)
        acc = [0.0] * 5
        n = 0
        for row in truth:
            t = float(row["t"])
            if t < lap - 1e-9:
                continue
            x, y, th, v, om = (float(row[k]) for k in ("x", "y", "theta", "v", "omega"))
            xr, yr, thr = cx + r * math.sin(w0 * t), cy + r * math.cos(w0 * t), -w0 * t
            dx, dy = xr - x, yr - y
            e = (math.cos(th) * dx + math.sin(th) * dy, -math.sin(th) * dx + math.cos(th) * dy,
                 wrap(thr - th), v - r * w0, om + w0)
            acc = [a + b * b for a, b in zip(acc, e)]
            n += 1
        rms = [math.sqrt(a / n) if n else float("nan") for a in acc]
        s.update(kind="tracking", rms_x=rms[0], rms_y=rms[1], rms_theta=rms[2], rms_v=rms[3], rms_omega=rms[4])
    vlo, vhi = cfg["limits"]["v_mps"]
    wlo, whi = cfg["limits"]["omega_radps"]
    s["commands_in_bounds"] = robot["out_of_bounds"] == 0 and all(
        vlo <= float(r["cmd_v"]) <= vhi and wlo <= float(r["cmd_omega"]) <= whi for r in tel)
    s["fallbacks"] = sum(r["status"] in ("fallback", "failed") for r in tel)
    solved = [r for r in tel[1:] if r["status"] != "holding"] or tel[1:]  # holding ticks do not solve
    ms = [float(r["solve_ms"]) for r in solved]
    it = [int(r["iterations"]) for r in solved]
    s["holding_ticks"] = sum(r["status"] == "holding" for r in tel)
    s.update(median_ms=percentile(ms, 0.5), p99_ms=percentile(ms, 0.99), max_ms=max(ms),
             iters_median=percentile(it, 0.5), iters_max=max(it))
    return s


def ours(summary):
    if summary["kind"] == "point":
        return "{:.2g} / {:.2g} / {:.2g}".format(summary["err_x"], summary["err_y"], summary["err_theta"])
    return "{:.2g} / {:.2g} / {:.2g} ({:.2g} / {:.2g})".format(
        summary["rms_x"], summary["rms_y"], summary["rms_theta"], summary["rms_v"], summary["rms_omega"])


def result_row(scenario, summary):
    clear = summary["min_clearance_m"]
    return "| {} | {} | {} | {} | {} | {} | {:.2f} / {:.2f} / {:.2f} ms, {} / {} |".format(
        scenario, summary["plant"], ours(summary), "—" if clear is None else "{:.4f}".format(clear),
        "yes" if summary["commands_in_bounds"] else "**no**", summary["fallbacks"],
        summary["median_ms"], summary["p99_ms"], summary["max_ms"], summary["iters_median"], summary["iters_max"])


HEADER = ("| scenario | plant | ours: x / y / θ (v / ω) | min clearance m | in bounds | fallbacks | solve median / p99 / max, Ipopt iterations median / max |\n"
          "|---|---|---|---|---|---|---|")


def main():
    run_dir, cfg_path = sys.argv[1], sys.argv[2]
    scenario = os.path.splitext(os.path.basename(cfg_path))[0]
    cfg = json.load(open(os.path.join(run_dir, "config.json")))
    summary = score(run_dir, cfg)
    json.dump(summary, open(os.path.join(run_dir, "summary.json"), "w"), indent=2)
    truth = list(csv.DictReader(open(os.path.join(run_dir, "truth.csv"))))
    tel = list(csv.DictReader(open(os.path.join(run_dir, "telemetry.csv"))))
    col = lambda k: [float(r[k]) for r in tel]  # noqa: E731
    tcol = lambda k: [float(r[k]) for r in truth]  # noqa: E731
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
    ax.plot(tcol("x"), tcol("y"), color="tab:blue", label="robot (true)")
    ax.plot(tcol("x")[0], tcol("y")[0], "o", color="tab:blue", label="start")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title("(a) trajectory — {} ({} plant)".format(scenario, summary["plant"]))
    ax.legend(loc="best", fontsize=8)
    ax.grid(alpha=0.3)

    ax = fig.add_subplot(gs[0, 1:])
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
        for src, val in THESIS.get(scenario, {}).items():
            f.write("| {} | {} |\n".format(src, val))
    print("plot_run: {}/run.png, {}/result.md".format(run_dir, run_dir))


if __name__ == "__main__":
    main()
