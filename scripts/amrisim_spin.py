#!/usr/bin/python3
"""amrisim_spin.py CONTROL_PORT OUT_CSV DURATION BOXES_JSON GOAL_X GOAL_Y TH_A TH_B PERIOD

Beside a running nmpcd (scripts/amrisim_spin.sh): every PERIOD s it sets a point task at
(GOAL_X, GOAL_Y) with heading TH_A, then TH_B, ... (the robot turns on the spot), and 10 times a
second it reads `state` and writes, for every obstacle the laser gave (id >= 1000000), a row:
wall time, controller time, the robot's pose and velocity, the obstacle's id, x, y, r, vx, vy,
and the nearest true box (BOXES_JSON: [[x, y, half-diagonal], ...]) with the distance to it."""
import csv, json, math, socket, sys, time

port, out, duration, boxes = int(sys.argv[1]), sys.argv[2], float(sys.argv[3]), json.loads(sys.argv[4])
gx, gy, tha, thb, period = (float(v) for v in sys.argv[5:10])

deadline = time.time() + 30
while True:
    try:
        s = socket.create_connection(("127.0.0.1", port), timeout=2)
        break
    except OSError:
        if time.time() > deadline:
            sys.exit(f"amrisim_spin: nmpcd's control port {port} did not open within 30 s")
        time.sleep(0.2)
f = s.makefile("rw")


def ask(req):
    f.write(json.dumps(req) + "\n")
    f.flush()
    return json.loads(f.readline())


w = csv.writer(open(out, "w", newline=""))
w.writerow(["wall", "t", "x", "y", "theta", "v", "omega", "id", "ox", "oy", "r", "vx", "vy", "box", "box_d"])
start, k, next_task = time.time(), 0, 0.0
while time.time() - start < duration:
    now = time.time() - start
    if now >= next_task:
        th = tha if k % 2 == 0 else thb
        r = ask({"cmd": "set_task", "task": {"type": "point", "goal": [gx, gy, th], "tolerance": [0.005, 0.01]}})
        if not r.get("ok", False):
            sys.exit(f"amrisim_spin: set_task refused: {r}")
        k += 1
        next_task += period
    st = ask({"cmd": "state"})
    p = st.get("pose") or {}
    pose = [p.get(k, math.nan) for k in ("x", "y", "theta", "v", "omega")]
    for o in st.get("obstacles", []):
        if o.get("id", -1) < 1000000:
            continue
        b = min(range(len(boxes)), key=lambda i: math.hypot(o["x"] - boxes[i][0], o["y"] - boxes[i][1]))
        d = math.hypot(o["x"] - boxes[b][0], o["y"] - boxes[b][1])
        w.writerow([f"{now:.3f}", st.get("controller_t"), *pose, o["id"], o["x"], o["y"], o["r"],
                    o["vx"], o["vy"], b, f"{d:.4f}"])
    time.sleep(0.1)
