# shellcheck shell=bash
# Sourced by scripts/run_amrisim.sh and scripts/identify_amrisim.sh (from the repository's
# root): AMRISim headless on a virtual display, nmpc-aria-bridge and nmpcd for one run. Every
# process it starts is recorded in pids (Xvfb in xvfb) and stopped by pid, at the end of the
# run and on exit.

# build_with_aria TARGET...: AriaCoda and AMRISim built from the tarballs (cached, see
# scripts/build_third_party.sh), then TARGET... with the bridge; sim_dir: AMRISim's folder.
build_with_aria() {
  local tp
  tp=$(bash scripts/build_third_party.sh)
  sim_dir="$tp/AMRISim"
  cmake -S . -B build -DCMAKE_BUILD_TYPE=Release -DARIA_ROOT="$tp/AriaCoda" -DNMPC_BUILD_ARIA_BRIDGE=ON > /dev/null
  cmake --build build -j2 --target "$@" > /dev/null
}

pids=(); xvfb=""
cleanup() {  # our own children only, by pid: SIGKILL (AMRISim ignores SIGTERM with --no-gui)
  for p in "${pids[@]}"; do kill -KILL "$p" 2>/dev/null && wait "$p" 2>/dev/null || true; done
  [ -n "$xvfb" ] && kill -TERM "$xvfb" 2>/dev/null || true  # TERM: Xvfb removes its lock file
  pids=(); xvfb=""
}
trap cleanup EXIT

listening() { ss -ltn "sport = :$1" | grep -q LISTEN; }
wait_listen() {  # port seconds what
  for _ in $(seq 1 $(( $2 * 10 ))); do listening "$1" && return 0; sleep 0.1; done
  echo "$3 did not listen on port $1 within $2 s" >&2; return 1
}

# launch_amrisim OUT SIM_DIR PORT [MAP [MODEL]]: a fresh Xvfb and AMRISim (a Seekur Jr., no map,
# or the map file MAP: an absolute path) serving the robot on PORT, logs in OUT; with MODEL (e.g.
# p3dx) a second robot of that model on PORT + 1 (AMRISim's -r, one port per robot). A fresh
# simulator per run: after a client leaves, AMRISim offers the robot on the next port.
launch_amrisim() {
  local out=$1 sim_dir=$2 port=$3 map=(--nomap) display robots=(-r seekurjr:robot1)
  [ -n "${4:-}" ] && map=(--map "$4")
  [ -n "${5:-}" ] && robots+=(-r "$5:crosser")
  Xvfb -displayfd 3 -screen 0 640x480x16 -nolisten tcp 3>"$out/display" > "$out/xvfb.log" 2>&1 &
  xvfb=$!
  for _ in $(seq 1 300); do [ -s "$out/display" ] && break; sleep 0.1; done
  [ -s "$out/display" ] || { echo "Xvfb did not start (see $out/xvfb.log)" >&2; exit 1; }
  display=":$(head -1 "$out/display")"
  (cd "$sim_dir" && AMRISIM="$sim_dir" DISPLAY="$display" exec ./AMRISim --no-gui "${map[@]}" \
      "${robots[@]}" -p "$port") > "$out/amrisim.log" 2>&1 &
  pids+=($!)
  wait_listen "$port" 30 AMRISim
  [ -z "${5:-}" ] || wait_listen $(( port + 1 )) 30 "AMRISim's second robot"
}

# launch_crosser OUT FILE PORT CONTROL_PORT: nmpc-aria-crosser on AMRISim's PORT as FILE says
# (JSON: from [x, y], to [x, y], speed m/s, go_after_s), logging OUT/crosser.csv; it is placed at
# once and set going go_after_s after nmpcd's CONTROL_PORT listens (SIGUSR1, from a waiter that
# is recorded in pids like the crosser). It yields to the Seekur Jr.'s true pose in OUT/truth.csv
# (the bridge's --truth-csv, read as it is written: a test prop's shortcut, see aria_crosser.cpp).
launch_crosser() {
  local out=$1 file=$2 port=$3 cport=$4 from="" to speed go_after crosser
  read -r from to speed go_after < <(/usr/bin/python3 -c 'import json, sys
c = json.load(open(sys.argv[1]))
print("%g,%g %g,%g %g %g" % (*c["from"], *c["to"], c["speed"], c["go_after_s"]))' "$file") || true
  [ -n "$from" ] || { echo "launch_crosser: $file: expected JSON with from [x, y], to [x, y], speed, go_after_s" >&2; exit 2; }
  build/bridge/nmpc-aria-crosser --from "$from" --to "$to" --speed "$speed" --truth-csv "$out/crosser.csv" \
      --yield-to-truth "$out/truth.csv" \
      -remoteHost 127.0.0.1 -remoteRobotTcpPort "$port" > "$out/crosser.log" 2>&1 &
  crosser=$!; pids+=("$crosser")
  ( for _ in $(seq 1 600); do listening "$cport" && break; sleep 0.1; done
    sleep "$go_after"; kill -USR1 "$crosser" 2>/dev/null ) &
  pids+=($!)
}

# run_bridge_and_nmpcd OUT ROBOT_PORT BRIDGE_ARGS...: nmpc-aria-bridge (or $NMPC_BRIDGE) on OUT/config.json with
# BRIDGE_ARGS, then nmpcd once the bridge listens on ROBOT_PORT; when the bridge exits, nmpcd
# is stopped and so is everything launched (cleanup). The bridge's exit status: bridge_status.
run_bridge_and_nmpcd() {
  local out=$1 rport=$2 bridge nmpcd
  shift 2
  "${NMPC_BRIDGE:-build/bridge/nmpc-aria-bridge}" --config "$out/config.json" "$@" > "$out/bridge.log" 2>&1 &
  bridge=$!; pids+=("$bridge")
  wait_listen "$rport" 30 nmpc-aria-bridge
  build/nmpcd --config "$out/config.json" > "$out/nmpcd.log" 2>&1 &
  nmpcd=$!; pids+=("$nmpcd")
  bridge_status=0
  wait "$bridge" || bridge_status=$?
  kill -TERM "$nmpcd" 2>/dev/null || true
  wait "$nmpcd" 2>/dev/null || true
  cleanup
  wait 2>/dev/null || true
}
