#!/usr/bin/python3
"""nmpc-crowd's JSON lines (stdin or files) -> the markdown table of docs/crowd.md.

    build/bench/nmpc-crowd --seeds 50 | python3 scripts/crowd_table.py
"""
import fileinput
import json

HEAD = ("| scene | plant | runs | entered a walker's disc (deepest m) | moving (> 0.05 m/s) when a contact began "
        "| any contact sample moving (max m/s) | closing on the centre from inside (max s) | success: no contact "
        "| goal within the limit | time to goal, median s (empty world; ratio) | stood still, median / max s "
        "| yield / evade / refused ticks |\n|---|---|---|---|---|---|---|---|---|---|---|---|")


def f(v, fmt):
    return "—" if v is None else fmt.format(v)


def main():
    print(HEAD)
    for line in fileinput.input():
        line = line.strip()
        if not line.startswith("{"):
            continue
        r = json.loads(line)
        print("| {} | {} | {} | {} ({}) | {} | {} ({}) | {} ({}) | {} ({:.0f} %) | {} | {} ({}; {}) | {} / {} | {} |".format(
            r["scene"], r["plant"], r["runs"], r["contact_runs"], f(r["deepest_m"], "{:.2f}"),
            r["moving_contact_start_runs"], r["moving_contact_any_runs"], f(r["max_contact_speed_mps"], "{:.2f}"),
            r["closing_inside_runs"], f(r["closing_inside_max_s"], "{:.2f}"), r["success_runs"],
            100.0 * r["success_runs"] / r["runs"], r["reached_runs"], f(r["time_to_goal_median_s"], "{:.1f}"),
            f(r["empty_time_to_goal_s"], "{:.1f}"), f(r["time_ratio"], "{:.2f}"), f(r["still_median_s"], "{:.2f}"),
            f(r["still_max_s"], "{:.1f}"),
            "{} / {} / {}".format(r["yield_ticks"], r["evade_ticks"], r["refused_ticks"]) if "yield_ticks" in r else "—"))


if __name__ == "__main__":
    main()
