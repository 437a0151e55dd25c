// nmpc-latency: STATUS-to-reply latency of the real nmpcd (realtime clock)
// against this program as the robot bridge, sending a STATUS every dt of wall
// time to a perfect plant, for a light and a heavy problem, each without and
// with a CPU hog (one busy process per core, same priority). One JSON line per
// case: median / p99 / max ms, replies past the deadline (measured here, with
// 5 ms for the loopback and the scheduler), and nmpcd's own count of replies
// that the deadline answered (the solve was late).
//
//   nmpc-latency [--ticks N]     (default 120 ticks = 30 s per case)
#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "protocol/robot_link.hpp"
#include "sim/plant.hpp"
#include "tests/integration/harness.hpp"

using namespace nmpc;
using namespace std::chrono_literals;
using json = nlohmann::json;
using Clock = std::chrono::steady_clock;

namespace {

struct Case {
  const char* name;
  int steps, obstacles;
  bool hog;
};

json obstacles(int n) {
  // A field across and beside the route from (1.15, 1.55) to (3.8, -2.0).
  json a = json::array();
  for (int j = 0; j < n; ++j) a.push_back({{"x", 1.0 + 0.8 * (j % 6)}, {"y", -3.0 + 1.1 * (j / 6)}, {"r", 0.15}});
  return a;
}

int run(const Case& c, long ticks) {
  it::TempDir dir;
  const int rport = it::free_port(), cport = it::free_port();
  const json patch = {{"log", {{"level", "warn"}}},
                      {"robot", {{"clock", "realtime"}, {"status_timeout_s", 5.0}}},
                      {"horizon", {{"steps", c.steps}}},
                      {"obstacles", obstacles(c.obstacles)}};
  const std::string cfg = it::write_config(dir.path, "latency.json", "ps-mocap", rport, cport, patch);
  const json jc = json::parse(std::ifstream(cfg));
  const double dt = jc["horizon"]["dt_s"];
  const double deadline_ms = 1e3 * jc["robot"].value("reply_deadline_s", 0.8 * dt);
  std::vector<std::unique_ptr<it::Process>> hogs;
  if (c.hog)
    for (int i = 0; i < 2; ++i)
      hogs.push_back(std::make_unique<it::Process>(std::vector<std::string>{"/bin/sh", "-c", "while :; do :; done"},
                                                   "/dev/null"));
  it::Listener bridge(rport);
  it::Process nmpcd({it::binary("nmpcd"), "--config", cfg}, dir.path + "/nmpcd.log");
  it::Conn link = bridge.accept(10s);
  if (!link.ok() || link.line(5s) != std::optional<std::string>("HELLO nmpcd 1")) {
    std::fprintf(stderr, "nmpc-latency: nmpcd did not connect\n");
    return 1;
  }
  sim::Plant plant({}, 1.1508, 1.5571, 0.0195);
  std::vector<double> ms;
  long past = 0, missing = 0;
  const auto start = Clock::now();
  for (long k = 0; k < ticks; ++k) {
    std::this_thread::sleep_until(start + std::chrono::microseconds(static_cast<long>(1e6 * dt * k)));
    const sim::PlantState m = plant.truth();
    const auto t0 = Clock::now();
    link.send(protocol::format_status({1.0 + k * dt, m.x, m.y, m.theta, m.v, m.omega, ""}));
    const auto reply = link.line(5s);
    const double t = std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
    if (!reply) {
      ++missing;
      continue;
    }
    ms.push_back(t);
    if (t > deadline_ms + 5.0) ++past;
    const auto msg = protocol::parse_nmpcd_line(*reply);
    if (const auto* cmd = std::get_if<protocol::Cmd>(&msg)) plant.command(cmd->v, cmd->omega);
    else plant.command(0.0, 0.0);
    plant.advance(dt);
  }
  it::Conn api = it::Conn::connect(cport, 5s);
  api.send(R"({"cmd": "state"})" "\n");
  const json st = json::parse(api.line(5s).value_or("{}"));
  nmpcd.signal(SIGTERM);
  nmpcd.wait(10s);
  hogs.clear();
  std::sort(ms.begin(), ms.end());
  auto q = [&](double p) { return ms.empty() ? 0.0 : ms[std::min(ms.size() - 1, static_cast<std::size_t>(p * ms.size()))]; };
  std::printf(
      "{\"case\": \"%s\", \"N\": %d, \"obstacles\": %d, \"cpu_hog\": %s, \"ticks\": %ld, \"deadline_ms\": %.0f, "
      "\"median_ms\": %.2f, \"p99_ms\": %.2f, \"max_ms\": %.2f, \"past_deadline\": %ld, \"missing\": %ld, "
      "\"answered_by_deadline\": %ld, \"fallbacks\": %ld, \"brakes\": %ld}\n",
      c.name, c.steps, c.obstacles, c.hog ? "true" : "false", ticks, deadline_ms, q(0.5), q(0.99),
      ms.empty() ? 0.0 : ms.back(), past, missing, st.value("late_replies", -1L), st.value("fallbacks", -1L),
      st.value("brakes", -1L));
  std::fflush(stdout);
  return past == 0 && missing == 0 ? 0 : 1;
}

}  // namespace

int main(int argc, char** argv) {
  long ticks = 120;
  for (int i = 1; i + 1 < argc; i += 2)
    if (!std::strcmp(argv[i], "--ticks")) ticks = std::atol(argv[i + 1]);
  const Case cases[] = {{"light", 20, 3, false}, {"heavy", 160, 30, false}, {"light", 20, 3, true}, {"heavy", 160, 30, true}};
  int rc = 0;
  for (const Case& c : cases) rc |= run(c, ticks);
  return rc;
}
