// nmpc-soak: the real nmpcd, driven in lockstep by this program acting as the
// robot bridge (perfect plant with 2 mm / 2 mrad noise), for a day of robot
// time; the task changes every 3 minutes through the control API. Prints one
// JSON line: ticks, missed ticks, STOPs, fallbacks, nmpcd's resident memory
// after warm-up and at the end. Exits 1 on a missed tick (no reply, or one
// more than 100 ms past the reply deadline) or memory growth.
//
//   nmpc-soak [--ticks N] [--scenario ID] [--help]    (default 432000 ticks of tt-mocap = 24 h)
#include <signal.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <string>

#include "protocol/robot_link.hpp"
#include "sim/plant.hpp"
#include "tests/integration/harness.hpp"

using namespace nmpc;
using namespace std::chrono_literals;
using json = nlohmann::json;

namespace {
long rss_kb(int pid) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/status");
  std::string line;
  while (std::getline(in, line))
    if (line.rfind("VmRSS:", 0) == 0) return std::atol(line.c_str() + 6);
  return -1;
}
}  // namespace

namespace {
const char* const kUsage =
    "usage: nmpc-soak [--ticks N] [--scenario ID]\n"
    "  Drives the real nmpcd (build/nmpcd, realtime clock) as its robot bridge, with\n"
    "  2 mm / 2 mrad pose noise and a new task every 3 minutes of robot time; prints one\n"
    "  JSON line and exits 1 on a missed tick or resident-memory growth.\n"
    "  --ticks N       ticks to run (default 432000: 24 h of robot time at dt = 0.2 s)\n"
    "  --scenario ID   config/scenarios/ID.json (default tt-mocap)\n"
    "  --help          this text\n";
}  // namespace

int main(int argc, char** argv) {
  long ticks = 432000;
  std::string scenario = "tt-mocap";
  // Every argument is checked: a mistyped flag must not silently start a 24 h soak.
  for (int i = 1; i < argc; ++i) {
    const bool has_value = i + 1 < argc;
    if (!std::strcmp(argv[i], "--help") || !std::strcmp(argv[i], "-h")) {
      std::fputs(kUsage, stdout);
      return 0;
    } else if (!std::strcmp(argv[i], "--ticks") && has_value) {
      char* end = nullptr;
      ticks = std::strtol(argv[++i], &end, 10);
      if (*end != '\0' || ticks < 1) {
        std::fprintf(stderr, "nmpc-soak: --ticks: '%s' is not a positive integer\n%s", argv[i], kUsage);
        return 2;
      }
    } else if (!std::strcmp(argv[i], "--scenario") && has_value) {
      scenario = argv[++i];
    } else {
      std::fprintf(stderr, "nmpc-soak: unknown or incomplete argument '%s'\n%s", argv[i], kUsage);
      return 2;
    }
  }
  it::TempDir dir;
  const int rport = it::free_port(), cport = it::free_port();
  // Real-time clock: every reply is due by its reply deadline, which is what
  // "missed" measures (the bridge itself sends the next STATUS at once).
  const std::string cfg = it::write_config(dir.path, "soak.json", scenario, rport, cport,
                                           {{"log", {{"level", "warn"}}}, {"robot", {{"clock", "realtime"}}}});
  const json c = json::parse(std::ifstream(cfg));
  const double dt = c["horizon"]["dt_s"];
  const double deadline_ms = 1e3 * c["robot"].value("reply_deadline_s", 0.8 * dt);
  it::Listener bridge(rport);
  it::Process nmpcd({it::binary("nmpcd"), "--config", cfg}, dir.path + "/nmpcd.log");
  it::Conn link = bridge.accept(10s);
  if (!link.ok() || link.line(5s) != std::optional<std::string>("HELLO nmpcd 1")) {
    std::fprintf(stderr, "nmpc-soak: nmpcd did not connect\n");
    return 1;
  }
  it::Conn api = it::Conn::connect(cport, 5s);
  sim::PlantSettings ps;
  ps.noise_xy_m = 0.002;
  ps.noise_theta_rad = 0.002;
  const auto& start = c["sim"]["start"];
  sim::Plant plant(ps, start[0], start[1], start[2]);
  const long per_task = std::lround(180.0 / dt);  // a new task every 3 minutes
  long missed = 0, stops = 0, task_changes = 0, rss_start = 0, rss_max = 0;
  double worst_ms = 0;
  const auto wall0 = std::chrono::steady_clock::now();
  for (long k = 0; k < ticks; ++k) {
    if (k > 0 && k % per_task == 0) {
      const long n = k / per_task;
      const sim::PlantState& p = plant.truth();
      char req[256];
      if (n % 2)
        std::snprintf(req, sizeof req, R"({"cmd": "set_task", "task": {"type": "point", "goal": [%.3f, %.3f, %.3f]}})" "\n",
                      p.x + 1.5 * std::cos(0.7 * n), p.y + 1.5 * std::sin(0.7 * n), 0.9 * n);
      else
        std::snprintf(req, sizeof req, R"({"cmd": "set_task", "task": {"type": "circle", "center": [%.3f, %.3f], "radius": 1.5, "w0": 0.15}})" "\n",
                      p.x, p.y - 1.5);
      api.send(req);
      const auto r = api.line(5s);
      if (!r || json::parse(*r)["ok"] != true) ++missed;
      ++task_changes;
    }
    const sim::PlantState m = plant.measured();
    const std::string status = protocol::format_status({m.t, m.x, m.y, m.theta, m.v, m.omega, ""});
    const auto t0 = std::chrono::steady_clock::now();
    link.send(status);
    const auto reply = link.line(5s);
    const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
    worst_ms = std::max(worst_ms, ms);
    if (!reply || ms > deadline_ms + 100.0) {
      ++missed;
      if (!reply) break;
      continue;
    }
    const auto msg = protocol::parse_nmpcd_line(*reply);
    if (const auto* cmd = std::get_if<protocol::Cmd>(&msg)) plant.command(cmd->v, cmd->omega);
    else { ++stops; plant.command(0, 0); }
    plant.advance(dt);
    if (k == 2000) rss_start = rss_kb(nmpcd.pid());
    if (k % 1000 == 0) rss_max = std::max(rss_max, rss_kb(nmpcd.pid()));
  }
  const long rss_end = rss_kb(nmpcd.pid());
  api.send(R"({"cmd": "state"})" "\n");
  const json st = json::parse(api.line(5s).value_or("{}"));
  const double wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0).count();
  nmpcd.signal(SIGTERM);
  const bool exited = nmpcd.wait(5s) == std::optional<int>(0);
  const bool grew = rss_start > 0 && rss_end > rss_start + rss_start / 10 + 1024;
  std::printf(
      "{\"scenario\": \"%s\", \"ticks\": %ld, \"robot_hours\": %.2f, \"wall_s\": %.1f, \"missed\": %ld, "
      "\"stops\": %ld, \"fallbacks\": %ld, \"brakes\": %ld, \"task_changes\": %ld, \"worst_reply_ms\": %.2f, "
      "\"rss_start_kb\": %ld, \"rss_end_kb\": %ld, \"rss_max_kb\": %ld, \"clean_exit\": %s}\n",
      scenario.c_str(), ticks, ticks * dt / 3600.0, wall_s, missed, stops, st.value("fallbacks", -1L),
      st.value("brakes", -1L), task_changes, worst_ms, rss_start, rss_end, rss_max, exited ? "true" : "false");
  return (missed == 0 && !grew && exited) ? 0 : 1;
}
