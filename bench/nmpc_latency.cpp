// nmpc-latency: STATUS-to-reply latency of the real nmpcd (realtime clock)
// against this program as the robot bridge, sending a STATUS every dt of wall
// time to a perfect plant, for a light and a heavy problem, each without and
// with a CPU hog (one busy process per core, same priority). One JSON line per
// case: median / p99 / max ms, replies past the deadline (measured here, with
// 5 ms for the loopback and the scheduler), and nmpcd's own count of replies
// that the deadline answered (the solve was late).
//
// The live view (daemon/viewer.*): the light case again with viewer.port set
// and a client that completes the WebSocket handshake and never reads, and
// once more with the page open in headless Chromium beside it
// (/usr/bin/chromium; without it that case is skipped, said so); the JSON
// line adds the viewer's clients, frames sent and frames dropped (the
// never-reading one's).
//
//   nmpc-latency [--ticks N] [--viewer]   (default 120 ticks = 30 s per case;
//                                          --viewer: only the light case without and with the viewer)
#include <arpa/inet.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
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
  int viewer = 0;  // 0: off; 1: on, a client that never reads; 2: and the page open in headless Chromium
};

// A WebSocket client that completes the handshake and then never reads. Its
// receive buffer is small (4 KiB), so that the kernel's buffers fill within
// seconds rather than after minutes of frames, and nmpcd's queue for it next.
it::Conn stalled_viewer(int port) {
  const int fd = ::socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
  const int small = 4096;
  ::setsockopt(fd, SOL_SOCKET, SO_RCVBUF, &small, sizeof small);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  a.sin_port = htons(static_cast<uint16_t>(port));
  if (::connect(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) != 0) std::fprintf(stderr, "nmpc-latency: no viewer\n");
  it::Conn c(fd);
  c.send("GET /ws HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
         "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n");
  const auto status = c.line(5s);
  if (!status || status->rfind("HTTP/1.1 101", 0) != 0) std::fprintf(stderr, "nmpc-latency: the viewer did not upgrade\n");
  return c;  // the rest of the response and every frame stay unread
}

json obstacles(int n) {
  // A field across and beside the route from (1.15, 1.55) to (3.8, -2.0).
  json a = json::array();
  for (int j = 0; j < n; ++j) a.push_back({{"x", 1.0 + 0.8 * (j % 6)}, {"y", -3.0 + 1.1 * (j / 6)}, {"r", 0.15}});
  return a;
}

int run(const Case& c, long ticks) {
  it::TempDir dir;
  const int rport = it::free_port(), cport = it::free_port();
  const int vport = c.viewer ? it::free_port() : 0;
  json patch = {{"log", {{"level", "warn"}}},
                      {"robot", {{"clock", "realtime"}, {"status_timeout_s", 5.0}}},
                      {"horizon", {{"steps", c.steps}}},
                      {"obstacles", obstacles(c.obstacles)}};
  if (c.viewer) patch["viewer"] = {{"port", vport}};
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
  std::unique_ptr<it::Process> page;
  it::Conn stalled;
  if (c.viewer == 2)
    page = std::make_unique<it::Process>(
        std::vector<std::string>{"/usr/bin/chromium", "--headless=new", "--no-sandbox", "--disable-gpu",
                                 "--remote-debugging-port=0", "--user-data-dir=" + dir.path + "/chromium",
                                 "http://127.0.0.1:" + std::to_string(vport) + "/"},
        dir.path + "/chromium.log");
  if (c.viewer) {
    stalled = stalled_viewer(vport);
    std::this_thread::sleep_for(3s);  // the page loads and connects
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
  page.reset();
  const json v = st.value("viewer", json(nullptr));
  std::sort(ms.begin(), ms.end());
  auto q = [&](double p) { return ms.empty() ? 0.0 : ms[std::min(ms.size() - 1, static_cast<std::size_t>(p * ms.size()))]; };
  std::printf(
      "{\"case\": \"%s\", \"N\": %d, \"obstacles\": %d, \"cpu_hog\": %s, \"ticks\": %ld, \"deadline_ms\": %.0f, "
      "\"median_ms\": %.2f, \"p99_ms\": %.2f, \"max_ms\": %.2f, \"past_deadline\": %ld, \"missing\": %ld, "
      "\"answered_by_deadline\": %ld, \"fallbacks\": %ld, \"brakes\": %ld, \"viewer\": %s}\n",
      c.name, c.steps, c.obstacles, c.hog ? "true" : "false", ticks, deadline_ms, q(0.5), q(0.99),
      ms.empty() ? 0.0 : ms.back(), past, missing, st.value("late_replies", -1L), st.value("fallbacks", -1L),
      st.value("brakes", -1L),
      v.is_null() ? "null"
                  : (json{{"clients", v["clients"]}, {"frames", v["frames"]}, {"dropped_frames", v["dropped_frames"]},
                          {"with", c.viewer == 2 ? "the page in headless Chromium + a client that never reads"
                                                 : "a client that never reads"}}).dump().c_str());
  std::fflush(stdout);
  return past == 0 && missing == 0 ? 0 : 1;
}

}  // namespace

int main(int argc, char** argv) {
  long ticks = 120;
  bool viewer_only = false;
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--ticks") && i + 1 < argc) ticks = std::atol(argv[++i]);
    else if (!std::strcmp(argv[i], "--viewer")) viewer_only = true;
  }
  const bool chromium = ::access("/usr/bin/chromium", X_OK) == 0;
  if (!chromium) std::fprintf(stderr, "nmpc-latency: /usr/bin/chromium not found: the viewer case is SKIPPED\n");
  std::vector<Case> cases = {{"light", 20, 3, false}};
  cases.push_back({"light+viewer", 20, 3, false, 1});
  if (chromium) cases.push_back({"light+viewer+page", 20, 3, false, 2});
  if (!viewer_only)
    for (const Case& c : {Case{"heavy", 160, 30, false}, Case{"light", 20, 3, true}, Case{"heavy", 160, 30, true}})
      cases.push_back(c);
  int rc = 0;
  for (const Case& c : cases) rc |= run(c, ticks);
  return rc;
}
