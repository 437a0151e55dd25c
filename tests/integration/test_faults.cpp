// Fault cases over real sockets: what the robot receives when the bridge, the
// operator or the environment misbehave. Every command must be finite and in
// bounds, and nmpcd must still answer afterwards.
#include <catch2/catch.hpp>

#include <signal.h>

#include <cmath>
#include <random>
#include <unistd.h>
#include <thread>

#include "protocol/robot_link.hpp"
#include "sim/plant.hpp"
#include "tests/integration/scripted.hpp"

using namespace nmpc;
using namespace nmpc::it;

namespace {

// ps-mocap bounds: v in [-0.3, 0.6], omega in [-0.7, 0.7].
bool safe_cmd(const protocol::Cmd& c) {
  return std::isfinite(c.v) && std::isfinite(c.omega) && c.v >= -0.3 && c.v <= 0.6 && std::fabs(c.omega) <= 0.7;
}
bool safe_cmd(const std::string& line) {
  const auto m = protocol::parse_nmpcd_line(line);
  const auto* c = std::get_if<protocol::Cmd>(&m);
  return c && safe_cmd(*c);
}

// Valid STATUS at time t; answered by a safe CMD echoing t?
void expect_served(Conn& link, double t, double x = 1.15, double y = 1.55, double th = 0.02) {
  char line[128];
  std::snprintf(line, sizeof line, "STATUS %g %.6f %.6f %.6f 0 0\n", t, x, y, th);
  link.send(line);
  const auto r = link.line(30s);  // a cold solve on a slow (sanitizer, loaded) machine
  REQUIRE(r);
  INFO("reply: " << *r);
  char head[32];
  std::snprintf(head, sizeof head, "CMD %g ", t);
  CHECK(r->rfind(head, 0) == 0);
  CHECK(safe_cmd(*r));
}

// The next two replies: "ERR <reason> ..." (reason "" for any) and STOP bad_status.
void expect_refused(Conn& link, const std::string& reason) {
  const auto e = link.line(5s);
  REQUIRE(e);
  INFO("reply: " << *e);
  CHECK(e->rfind(reason.empty() ? "ERR " : "ERR " + reason + " ", 0) == 0);
  CHECK(link.line(5s) == std::optional<std::string>("STOP bad_status"));
}

}  // namespace

TEST_CASE("Fault: 64 KiB of random bytes get only ERR/STOP replies, then service resumes") {
  // A long status timeout: on a slow machine answering 261 bad lines may take
  // longer than 3 dt, and STOP stale would then be right, but not the point here.
  Scripted s(json{{"robot", {{"status_timeout_s", 30.0}}}});
  expect_served(s.link, 1);
  std::mt19937 rng(7);
  std::string junk(65536, '\0');
  for (char& c : junk) c = static_cast<char>(rng() % 256);
  s.link.send(junk + "\n");
  int errs = 0, stops = 0, other = 0;
  while (auto l = s.link.line(500ms)) {
    if (l->rfind("ERR ", 0) == 0) ++errs;
    else if (*l == "STOP bad_status") ++stops;
    else ++other;
  }
  INFO(errs << " ERR, " << stops << " STOP, " << other << " other");
  CHECK(errs > 0);
  CHECK(errs == stops);
  CHECK(other == 0);
  expect_served(s.link, 2);
}

TEST_CASE("Fault: a 1 MB line is one too_long error, then service resumes") {
  Scripted s;
  expect_served(s.link, 1);
  s.link.send("STATUS " + std::string(1 << 20, '7') + "\n");
  expect_refused(s.link, "too_long");
  CHECK(!s.link.line(300ms));
  expect_served(s.link, 2);
}

TEST_CASE("Fault: a STATUS split across one-byte TCP writes is served once") {
  Scripted s;
  const std::string line = "STATUS 1 1.15 1.55 0.02 0 0\n";
  for (char c : line) {
    s.link.send(std::string(1, c));
    std::this_thread::sleep_for(2ms);
  }
  const auto r = s.link.line(5s);
  REQUIRE(r);
  CHECK(r->rfind("CMD 1 ", 0) == 0);
  CHECK(!s.link.line(300ms));
}

TEST_CASE("Fault: 1000 STATUS lines in one write: one reply each, in order, only the newest solved") {
  Scripted s;
  std::string burst;
  for (int i = 1; i <= 1000; ++i) burst += "STATUS " + std::to_string(i) + " 1.15 1.55 0.02 0 0\n";
  const auto t0 = Clock::now();
  s.link.send(burst);
  int n = 0, cmds = 0, skips = 0, wrong = 0;
  std::string last;
  for (int i = 1; i <= 1000; ++i) {
    const auto r = s.link.line(10s);
    if (!r) break;
    ++n;
    last = *r;
    if (*r == "SKIP " + std::to_string(i)) ++skips;  // overtaken: answered, not a stop
    else if (r->rfind("CMD " + std::to_string(i) + " ", 0) == 0 && safe_cmd(*r)) ++cmds;
    else {
      ++wrong;
      if (wrong < 4) WARN("reply " << i << ": " << *r);
    }
  }
  // How many of the 1000 arrive in one read, and so are overtaken, depends on
  // TCP segmentation and the machine's speed: neither the count of CMD
  // replies nor the time is asserted, only one reply each, in order.
  INFO("1000 replies in " << ms_since(t0) << " ms: " << cmds << " CMD, " << skips << " SKIP");
  CHECK(n == 1000);
  CHECK(wrong == 0);
  CHECK(cmds + skips == 1000);
  CHECK(last.rfind("CMD 1000 ", 0) == 0);  // the newest STATUS is always solved
  CHECK(!s.link.line(300ms));
  expect_served(s.link, 1001);
}

TEST_CASE("Fault: a bridge that connects and never speaks gets STOP stale once") {
  Scripted s(json{{"robot", {{"status_timeout_s", 0.3}}}});
  CHECK(s.link.line(2s) == std::optional<std::string>("STOP stale"));
  CHECK(!s.link.line(800ms));
  expect_served(s.link, 1);
}

TEST_CASE("Fault: a bridge that closes mid-line, the fragment does not leak into the next connection") {
  Scripted s;
  expect_served(s.link, 1);
  s.link.send("STATUS 2 1.15 1.");
  s.link.close();
  Conn c = s.bridge.accept(10s);
  REQUIRE(c.ok());
  CHECK(c.line(5s) == std::optional<std::string>("HELLO nmpcd 1"));
  c.send("55 0.02 0 0\n");  // would complete the old fragment if it were kept
  expect_refused(c, "");
  expect_served(c, 3);
}

TEST_CASE("Fault: nmpcd SIGKILLed and restarted sends nothing before a fresh STATUS") {
  Scripted s;
  expect_served(s.link, 1);
  s.nmpcd->signal(SIGKILL);
  s.nmpcd->wait(5s);
  CHECK(s.link.closed(5s));
  Process again({binary("nmpcd"), "--config", s.cfg}, s.dir.path + "/nmpcd2.log");
  Conn c = s.bridge.accept(10s);
  REQUIRE(c.ok());
  CHECK(c.line(5s) == std::optional<std::string>("HELLO nmpcd 1"));
  CHECK(!c.line(500ms));  // no stale command from before the crash
  expect_served(c, 2);
}

TEST_CASE("Fault: robot inside an obstacle gets a safe command, recovers when it is removed") {
  Scripted s(json{{"obstacles", json::array({{{"x", 1.2}, {"y", 1.5}, {"r", 0.5}}})}});
  for (int k = 1; k <= 5; ++k) expect_served(s.link, k);
  Conn api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  const json st = api_state(api);
  CHECK(st["min_clearance_m"].get<double>() < 0.0);
  // Deep inside (7 cm from the centre of a 0.5 m obstacle) the soft-row solve
  // may fail, and then the command is the checked fallback's brake; if it is
  // solved, the plan leaves the obstacle (each node farther from its centre).
  if (st["status"] == "solved") {
    const json& plan = st["plan"];
    REQUIRE(plan.size() > 2);
    double last = std::hypot(1.15 - 1.2, 1.55 - 1.5);
    for (std::size_t k = 1; k < plan.size(); ++k) {
      const double d = std::hypot(plan[k][0].get<double>() - 1.2, plan[k][1].get<double>() - 1.5);
      CHECK(d >= last - 1e-6);
      last = d;
    }
    CHECK(last > 0.5);
  } else {
    CHECK(st["status"] == "braking");
    CHECK(st["last_sent"].get<std::string>().find(" 0 0") != std::string::npos);  // CMD t 0 0: braked
  }
  api.send(R"({"cmd": "set_obstacles", "obstacles": []})" "\n");
  CHECK(json::parse(*api.line(5s))["ok"] == true);
  // Solved again at the first tick after the removal (lockstep: no budget, the
  // same on any machine).
  expect_served(s.link, 6);
  const json clear = api_state(api);
  CHECK(clear["status"] == "solved");
  CHECK(clear["min_clearance_m"].is_null());  // no obstacles: clear
}

TEST_CASE("Goal tolerance over the control API: at the goal the bridge gets CMD 0 0 and state says holding") {
  Scripted s(json::object());
  expect_served(s.link, 1);
  Conn api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  // The goal 4 mm ahead of where the scripted robot stands, within 1 cm / 0.02 rad.
  api.send(R"({"cmd": "set_task", "task": {"type": "point", "goal": [1.154, 1.55, 0.02], "tolerance": [0.01, 0.02]}})"
           "\n");
  const json set = json::parse(*api.line(5s));
  REQUIRE(set["ok"] == true);
  CHECK(set["task"]["tolerance"] == json::array({0.01, 0.02}));
  for (int k = 2; k <= 4; ++k) {
    s.link.send("STATUS " + std::to_string(k) + " 1.15 1.55 0.02 0 0\n");
    const auto r = s.link.line(30s);
    REQUIRE(r);
    INFO("reply: " << *r);
    CHECK(*r == "CMD " + std::to_string(k) + " 0 0");
  }
  const json st = api_state(api);
  CHECK(st["status"] == "holding");
  CHECK(st["solver_status"] == "not_run");
}

TEST_CASE("Fault: a goal inside an obstacle: the robot stops short, stays clear, and no command is unsafe") {
  Scripted s(json{{"task", {{"type", "point"}, {"goal", {2.0, 0.0, 0.0}}}},
                  {"obstacles", json::array({{{"x", 2.0}, {"y", 0.0}, {"r", 0.4}}})}});
  sim::Plant plant({}, 1.1508, 1.5571, 0.0195);
  double min_clear = 1e9;
  for (int k = 0; k < 200; ++k) {
    const protocol::Cmd c = exchange(s.link, plant.truth(), k + 1, 5s, "%.0f");
    REQUIRE(safe_cmd(c));
    plant.command(c.v, c.omega);
    plant.advance(0.25, [&](const sim::PlantState& p) { min_clear = std::min(min_clear, std::hypot(p.x - 2.0, p.y) - 0.4); });
  }
  INFO("closest approach to the obstacle " << min_clear << " m");
  CHECK(min_clear >= 0.0);
  CHECK(min_clear < 0.1);  // it did drive up to it
  // (The warning that the goal lies inside the obstacle is only in the log:
  // not asserted here; the control API does not report it.)
}

TEST_CASE("Fault: task and obstacles changed through the control API every tick") {
  Scripted s;
  Conn api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  for (int k = 1; k <= 60; ++k) {
    char req[256];
    if (k % 2)
      std::snprintf(req, sizeof req, R"({"cmd": "set_task", "task": {"type": "point", "goal": [%d, %d, %d]}})" "\n",
                    k % 5, -(k % 3), k % 4);
    else
      std::snprintf(req, sizeof req, R"({"cmd": "set_obstacles", "obstacles": [{"x": %d.5, "y": 0, "r": 0.3}%s]})" "\n",
                    k % 4, k % 4 ? R"(, {"x": -3, "y": -3, "r": 0.2})" : "");
    api.send(req);
    REQUIRE(json::parse(*api.line(5s))["ok"] == true);
    expect_served(s.link, k);
  }
}

TEST_CASE("Fault: 50 control clients at once, some sending garbage, all answered, loop unaffected") {
  Scripted s;
  std::vector<Conn> clients;
  for (int i = 0; i < 50; ++i) {
    clients.push_back(Conn::connect(s.control_port, 5s));
    REQUIRE(clients.back().ok());
  }
  for (int i = 0; i < 50; ++i)
    clients[i].send(i % 3 == 0 ? std::string("\x01\x02garbage{{{\n") : std::string(R"({"cmd": "state"})" "\n"));
  expect_served(s.link, 1);
  int ok = 0, err = 0;
  for (int i = 0; i < 50; ++i) {
    const auto r = clients[i].line(5s);
    REQUIRE(r);
    (json::parse(*r)["ok"] == true ? ok : err)++;
  }
  CHECK(ok == 33);
  CHECK(err == 17);
  expect_served(s.link, 2);
}


TEST_CASE("Fault: out of file descriptors, the robot link is still served and the control API recovers") {
#ifdef NMPC_SANITIZED
  // Under ASan nmpcd needs descriptors of its own while they are exhausted and
  // stops answering the robot link; the Release run covers this case.
  WARN("skipped in the sanitizer build");
  return;
#endif
  TempDir dir;
  const int rp = free_port(), cp = free_port();
  Listener bridge(rp);
  const std::string cfg = write_config(dir.path, "nmpcd.json", "ps-mocap", rp, cp,
                                       json{{"robot", {{"status_timeout_s", 30.0}}}});
  // nmpcd with only 24 descriptors: a few dozen control clients exhaust them.
  Process nmpcd({"/bin/sh", "-c", "ulimit -n 24 && exec " + binary("nmpcd") + " --config " + cfg},
                dir.path + "/nmpcd.log");
  Conn link = bridge.accept(10s);
  REQUIRE(link.ok());
  REQUIRE(link.line(5s) == std::optional<std::string>("HELLO nmpcd 1"));
  expect_served(link, 1);
  std::vector<Conn> clients;
  for (int i = 0; i < 40; ++i) clients.push_back(Conn::connect(cp, 2s));
  std::this_thread::sleep_for(300ms);
  // While accept fails the robot link is still served. (Whether the accept
  // loop backs off or spins is not asserted: the CPU time it takes depends
  // on the machine and its load, and nmpcd reports no count of failed
  // accepts to assert on instead.)
  expect_served(link, 2);
  std::this_thread::sleep_for(1s);
  expect_served(link, 3);
  clients.clear();  // descriptors come back
  std::this_thread::sleep_for(500ms);
  expect_served(link, 4);
  Conn api = Conn::connect(cp, 5s);
  REQUIRE(api.ok());
  CHECK(api_state(api)["ok"] == true);
}

// A cold solve of seconds in Release (N = 160, 30 obstacles beside the route,
// MUMPS, lockstep: no budget), long enough to act while it runs. The
// sanitizers run it 10-40x slower: there half the horizon is still seconds
// long, and they wait for it longer.
#ifdef NMPC_SANITIZED
constexpr auto kSolveWait = 900s;
constexpr int kLongSteps = 80;
#else
constexpr auto kSolveWait = 60s;
constexpr int kLongSteps = 160;
#endif
json long_cold_solve() {
  json obs = json::array();
  for (int j = 0; j < 30; ++j) obs.push_back({{"x", 5.0 + 0.5 * (j % 6)}, {"y", 2.0 + 0.5 * (j / 6)}, {"r", 0.1}});
  return {{"task", {{"type", "point"}, {"goal", {8.0, 0.0, 0.0}}}},
          {"horizon", {{"steps", kLongSteps}}},
          {"solver", {{"max_iter", 3000}, {"linear_solver", "mumps"}}},
          {"obstacles", obs},
          {"robot", {{"status_timeout_s", 3000.0}}}};  // no STOP stale while the test waits for a solve
}

TEST_CASE("Fault: a bad line while a STATUS is solved: the link's STOP goes out first, the CMD after it ramps from the measured speed, the next from that CMD") {
  // Acceleration-limited (0.5 m/s^2: 0.125 m/s a tick), lockstep. The robot
  // drives at 0.6 m/s when its first STATUS comes; that solve is cold and
  // long (long_cold_solve). A bad line while it
  // runs gets ERR and STOP bad_status at once; the STATUS's CMD follows, so
  // the robot runs that CMD. After the STOP the drive brakes by itself from
  // what it does: the CMD ramps from the measured 0.6 m/s (not from zero, as
  // if the robot had stopped at once), and the next one from that CMD (had
  // the STOP been recorded after it, the check would predict braking while
  // the robot runs the CMD).
  json cfg = long_cold_solve();
  cfg["limits"] = {{"accel_v_mps2", 0.5}};
  Scripted s(cfg);
  Conn api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  sim::Plant plant({}, 0.0, 0.0, 0.0);
  plant.command(0.6, 0.0);
  plant.advance(0.25);
  s.link.send(status_line(1.0, plant.truth()));
  bool solving = false;
  for (int i = 0; i < 100 && !solving; ++i) solving = api_state(api).value("solving", false);
  REQUIRE(solving);  // the STATUS is with the solver
  s.link.send("BOGUS LINE\n");
  const auto err = s.link.line(5s), stop = s.link.line(5s), cmd = s.link.line(kSolveWait);
  REQUIRE(err);
  INFO("lines: " << *err << " | " << stop.value_or("-") << " | " << cmd.value_or("-"));
  REQUIRE(err->rfind("ERR unknown ", 0) == 0);  // not the CMD: the solve was still running
  CHECK(stop == std::optional<std::string>("STOP bad_status"));
  REQUIRE(is_cmd_for(cmd, "1.000"));  // after the STOP: what the robot runs
  const auto c1 = std::get<protocol::Cmd>(protocol::parse_nmpcd_line(*cmd));
  CHECK(c1.v >= 0.6 - 0.125 - 1e-6);  // one ramp from the measured speed, the STOP notwithstanding
  plant.command(c1.v, c1.omega);
  plant.advance(0.25);
  const protocol::Cmd c2 = drive_tick(s.link, plant, 1.25, kSolveWait);
  INFO("CMD 1.000 v " << c1.v << ", the next v " << c2.v);
  CHECK(std::fabs(c2.v - c1.v) <= 0.125 + 1e-6);  // one ramp from CMD 1.000, which the robot runs
  CHECK(c2.v > 0.6 - 2 * 0.125);  // on from it (goal ahead), not from the STOP's zero
}

TEST_CASE("Fault: a repeated STATUS at 0.6 m/s gets STOP bad_status, and the next replies continue from the measured speed") {
  // The template's drive (0.3 m/s^2: 0.075 m/s a tick), lockstep. The robot
  // drives at 0.6 m/s towards a goal far ahead; a STATUS line sent twice is
  // refused (t not increasing) with STOP bad_status. The drive brakes by
  // itself: the next STATUS reports 0.525 m/s. Its CMD must continue from
  // that (one ramp of it), not ramp from zero as if the STOP had stopped the
  // robot at once (it was 0.075: CMD ... 0.075 0).
  Scripted s(json{{"limits", {{"accel_v_mps2", 0.3}}}, {"task", {{"type", "point"}, {"goal", {20.0, 0.0, 0.0}}}}});
  sim::PlantState m;
  m.x = 0.0, m.v = 0.6;
  const protocol::Cmd c0 = exchange(s.link, m, 1.0, kSolveWait);
  CHECK(c0.v >= 0.6 - 0.075 - 1e-6);
  s.link.send(status_line(1.0, m));  // the same line again
  const auto err = s.link.line(5s), stop = s.link.line(5s);
  REQUIRE(err);
  CHECK(err->rfind("ERR t_not_increasing ", 0) == 0);
  CHECK(stop == std::optional<std::string>("STOP bad_status"));
  m.x = 0.15, m.v = 0.525;  // braking by itself at 0.3 m/s^2
  const protocol::Cmd c1 = exchange(s.link, m, 1.25, kSolveWait);
  INFO("after the STOP: v " << c1.v);
  CHECK(c1.v >= 0.525 - 0.075 - 1e-6);
  m.x = 0.28, m.v = c1.v;
  const protocol::Cmd c2 = exchange(s.link, m, 1.5, kSolveWait);
  CHECK(std::fabs(c2.v - c1.v) <= 0.075 + 1e-6);
  CHECK(c2.v > 0.4);
}

TEST_CASE("Fault: a corrupt t on a connection's first STATUS never locks the link out") {
  Scripted s(json{{"robot", {{"status_timeout_s", 30.0}}}});
  // Beyond any robot clock: refused; the robot stays braked, and its next STATUS is served.
  s.link.send("STATUS 1e300 1.15 1.55 0.02 0 0\n");
  expect_refused(s.link, "t_range");
  expect_served(s.link, 1);
  expect_served(s.link, 2);
  // A new connection whose first t is wrong but could be a clock (5e8): it is
  // served, and the robot's real times after it are refused as not increasing,
  // twice (each with STOP bad_status: the robot brakes); the third of them in a
  // row that agree is taken as the robot's time, and served from there.
  s.link.close();
  s.link = s.bridge.accept(10s);
  REQUIRE(s.link.ok());
  REQUIRE(s.link.line(5s) == std::optional<std::string>("HELLO nmpcd 1"));
  expect_served(s.link, 5e8);
  for (int t : {3, 4}) {
    s.link.send("STATUS " + std::to_string(t) + " 1.15 1.55 0.02 0 0\n");
    expect_refused(s.link, "t_not_increasing");
  }
  expect_served(s.link, 5);
  expect_served(s.link, 6);
  // The controller clock never ran back: 2 (first connection), 2.25 (the new
  // connection's first STATUS, one dt on), 2.5 (5: one dt on again), 3.5 (6).
  Conn api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  const json st = api_state(api);
  CHECK(st["controller_t"].get<double>() == Approx(3.5).margin(1e-9));
}

TEST_CASE("Fault: a STATUS answered STOP operator while it was solved: after resume the next solve starts from that solve unshifted") {
  // Lockstep, a long cold solve (long_cold_solve). The operator
  // stops while it runs: the STATUS is answered STOP operator, and the solve's
  // command never goes out. After resume the robot is where it was, at rest:
  // the same problem as before. The controller, told its command was not
  // sent, starts from that optimum unshifted, and has nothing left to do; a
  // controller that shifted it would start one interval along a path the
  // robot did not take.
  Scripted s(long_cold_solve());
  Conn api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  s.link.send("STATUS 1 0 0 0 0 0\n");
  bool solving = false;
  for (int i = 0; i < 100 && !solving; ++i) solving = api_state(api).value("solving", false);
  REQUIRE(solving);
  api.send(R"({"cmd": "stop"})" "\n");
  REQUIRE(json::parse(api.line(5s).value_or("{}"))["ok"] == true);
  REQUIRE(s.link.line(5s) == std::optional<std::string>("STOP operator 1"));
  json st;
  const auto until = Clock::now() + kSolveWait;
  while ((st = api_state(api)).value("solving", true) && Clock::now() < until) std::this_thread::sleep_for(100ms);
  REQUIRE(st["solver_status"] == "converged");  // the stopped STATUS's solve, finished
  const int first = st["iterations"].get<int>();
  api.send(R"({"cmd": "resume"})" "\n");
  REQUIRE(json::parse(api.line(5s).value_or("{}"))["ok"] == true);
  s.link.send("STATUS 1.25 0 0 0 0 0\n");
  const auto reply = s.link.line(kSolveWait);
  INFO("reply: " << reply.value_or("none"));
  REQUIRE(is_cmd_for(reply, "1.25"));
  st = api_state(api);
  INFO("cold solve " << first << " iterations; after resume " << st["iterations"] << " (" << st["solver_status"]
                     << ", cold_start " << st["cold_start"] << ")");
  CHECK(st["solver_status"] == "converged");
  CHECK(st["cold_start"] == false);
  // From the optimum of the same problem: measured 1 iteration here, 8 on
  // the build that shifted it (lockstep, no budget: the same on any machine).
  CHECK(st["iterations"].get<int>() <= 2);
}

TEST_CASE("Fault: old STATUS lines re-sent in a burst are never taken as the robot's clock, the robot's own at its pace are") {
  // Real time. A connection's first t was wrong (5e8); the robot's real
  // lines, at t 3 to 3.75, come in one burst (a bridge re-sending a buffer):
  // none is served. Lines at the pace of their clock agree with each other
  // and are taken from the second after the burst.
  Scripted s(json{{"robot", {{"clock", "realtime"}, {"status_timeout_s", 30.0}}}});
  expect_served(s.link, 5e8);
  s.link.send("STATUS 3 1.15 1.55 0.02 0 0\nSTATUS 3.25 1.15 1.55 0.02 0 0\n"
              "STATUS 3.5 1.15 1.55 0.02 0 0\nSTATUS 3.75 1.15 1.55 0.02 0 0\n");
  for (int i = 0; i < 4; ++i) expect_refused(s.link, "t_not_increasing");
  std::this_thread::sleep_for(500ms);
  s.link.send("STATUS 4.25 1.15 1.55 0.02 0 0\n");
  expect_refused(s.link, "t_not_increasing");
  std::this_thread::sleep_for(500ms);
  s.link.send("STATUS 4.75 1.15 1.55 0.02 0 0\n");
  CHECK(is_cmd_for(s.link.line(5s), "4.75"));
}

namespace {
// Every reply within `wait` of the one before: CMDs and time refusals counted.
void drain(Conn& link, std::chrono::milliseconds wait, int& cmds, int& refused, std::string& seen) {
  while (auto l = link.line(wait)) {
    seen += *l + " | ";
    if (l->rfind("CMD ", 0) == 0) ++cmds;
    else if (l->rfind("ERR t_", 0) == 0) ++refused;
  }
}
void send_status(Conn& link, double t) {
  char line[128];
  std::snprintf(line, sizeof line, "STATUS %.3f 1.15 1.55 0.02 0 0\n", t);
  link.send(line);
}
}  // namespace

TEST_CASE("Fault: after the robot's clock steps back or ahead a moving obstacle is predicted where it is") {
  // Real time. An obstacle 3.65 m ahead of the robot's edge moves away at
  // 1 m/s. The robot's clock steps back (3 lines at its pace) and then 100 s
  // ahead (3 lines that agree): each time the link takes the new clock, and
  // the controller clock goes on by the wall time, so the obstacle's predicted
  // clearance grows with the wall time since its stamp, not with the robot's
  // step (2+ periods behind, or 100 m ahead, before).
  Scripted s(json{{"robot", {{"clock", "realtime"}, {"status_timeout_s", 30.0}}}});
  Conn api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  auto clearance = [&] {
    return api_state(api).value("min_clearance_m", -1.0);
  };
  int cmds = 0, refused = 0;
  std::string seen;
  const auto sent_10 = Clock::now();
  send_status(s.link, 10.0);
  drain(s.link, 1500ms, cmds, refused, seen);
  REQUIRE(cmds == 1);
  api.send(R"({"cmd": "set_obstacles", "obstacles": [{"x": 5.0, "y": 1.55, "r": 0.2, "vx": 1.0, "vy": 0.0}]})" "\n");
  REQUIRE(json::parse(api.line(5s).value_or("{}"))["ok"] == true);
  const auto stamped = Clock::now();
  // Given without t, the obstacle is taken to be seen when the set arrived:
  // 10.0 plus the wall time since that STATUS arrived (1.5 s and more). This
  // robot's clock then says 10.25: the obstacle is predicted that much back.
  const double set_after = std::chrono::duration<double>(stamped - sent_10).count();
  send_status(s.link, 10.25);
  drain(s.link, 250ms, cmds, refused, seen);
  INFO(seen);
  CHECK(clearance() == Approx(5.0 + 0.25 - set_after - 1.15 - 0.2).margin(0.02));
  for (const auto& ts : {std::vector<double>{3.0, 3.25, 3.5}, std::vector<double>{103.75, 104.0, 104.25}}) {
    auto last = Clock::now();
    for (double t : ts) {
      last = Clock::now();
      send_status(s.link, t);
      drain(s.link, 250ms, cmds, refused, seen);
    }
    const double wall = std::chrono::duration<double>(last - stamped).count();
    CHECK(clearance() == Approx(5.0 + 0.25 - set_after + wall - 1.35).margin(0.15));
  }
  CHECK(refused == 4);  // two of each three, then the clock is taken
}

TEST_CASE("Fault: after the robot's clock steps back a bridge that writes its lines in pairs is taken at its pace") {
  // Real time. A wrong first t (5e8) was taken; the robot's real clock then
  // runs at 8 Hz, two lines to a TCP write. Measured from the previous line
  // the second of each pair never came at its clock's pace, and the link
  // stayed locked out (braked) until a reconnect; measured from the run's
  // first line the pairs agree, and the robot is served after 3 refusals.
  Scripted s(json{{"robot", {{"clock", "realtime"}, {"status_timeout_s", 30.0}}}});
  int cmds = 0, refused = 0;
  std::string seen;
  send_status(s.link, 5e8);
  drain(s.link, 1500ms, cmds, refused, seen);
  REQUIRE(cmds == 1);
  cmds = 0;
  double t = 3.0;
  for (int pair = 0; pair < 12; ++pair) {
    char buf[256];
    std::snprintf(buf, sizeof buf, "STATUS %.3f 1.15 1.55 0.02 0 0\nSTATUS %.3f 1.15 1.55 0.02 0 0\n", t, t + 0.125);
    s.link.send(buf);
    t += 0.25;
    drain(s.link, 250ms, cmds, refused, seen);
  }
  drain(s.link, 1000ms, cmds, refused, seen);
  INFO(seen);
  CHECK(refused == 3);
  int skips = 0;
  for (std::size_t at = seen.find("SKIP "); at != std::string::npos; at = seen.find("SKIP ", at + 1)) ++skips;
  CHECK(cmds + skips == 21);  // every line after them answered: the second of a pair solved, the first overtaken
  CHECK(cmds >= 10);
}

TEST_CASE("Fault: a bridge on Unix-epoch seconds is served") {
  Scripted s(json{{"robot", {{"clock", "realtime"}, {"status_timeout_s", 30.0}}}});
  int cmds = 0, refused = 0;
  std::string seen;
  for (int i = 0; i < 5; ++i) {
    send_status(s.link, 1797570000.0 + 0.25 * i);
    drain(s.link, 250ms, cmds, refused, seen);
  }
  INFO(seen);
  CHECK(cmds == 5);
  CHECK(refused == 0);
}

TEST_CASE("Fault: a bridge on Unix-epoch seconds gets its stamped obstacles accepted, predicted from their stamps") {
  // The link takes a robot clock in Unix-epoch seconds; so does set_obstacles
  // (one range, +-4e9 s, for every time key: it refused any t beyond 1e9).
  Scripted s(json{{"robot", {{"clock", "realtime"}, {"status_timeout_s", 30.0}}}});
  Conn api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  int cmds = 0, refused = 0;
  std::string seen;
  const double t0 = 1797570000.0;
  send_status(s.link, t0);
  drain(s.link, 1500ms, cmds, refused, seen);
  REQUIRE(cmds == 1);
  // Seen 0.25 s before the STATUS, 4 m ahead, moving away at 1 m/s.
  char request[192];
  std::snprintf(request, sizeof request,
                R"({"cmd": "set_obstacles", "obstacles": [{"x": 5.15, "y": 1.55, "r": 0.2, "vx": 1.0, "t": %.3f}]})",
                t0 - 0.25);
  const json reply = ask(api, request);
  INFO(reply.dump());
  REQUIRE(reply["ok"] == true);
  send_status(s.link, t0 + 0.25);
  drain(s.link, 250ms, cmds, refused, seen);
  // At t0 + 0.25 its centre is 0.5 m on from where it was seen: 4.5 m from the robot, less r.
  CHECK(api_state(api).value("min_clearance_m", -1.0) == Approx(4.0 + 0.5 - 0.2).margin(1e-3));
  CHECK(refused == 0);
}

TEST_CASE("Fault: a STATUS with a velocity far beyond the robot's bounds is refused and the brake stays a brake") {
  // Bounds 0.6 m/s, 0.7 rad/s, acceleration-limited 0.5 m/s^2 (0.125 m/s a
  // tick). A first STATUS reporting v = 1e6 (or 2.0) would start the rate
  // limit there: the "brake" went out as CMD 0.6, also toward an obstacle.
  Scripted s(json{{"limits", {{"accel_v_mps2", 0.5}}}, {"robot", {{"status_timeout_s", 30.0}}}});
  for (const char* line : {"STATUS 1 1.15 1.55 0.02 1e6 0\n", "STATUS 2 1.15 1.55 0.02 2.0 0\n",
                           "STATUS 3 1.15 1.55 0.02 0 5.0\n"}) {
    s.link.send(line);
    expect_refused(s.link, "v_range");
  }
  // A robot at rest reporting so: served, and ramping from rest.
  s.link.send("STATUS 4 1.15 1.55 0.02 0 0\n");
  const auto cmd = s.link.line(30s);
  REQUIRE(is_cmd_for(cmd, "4"));
  const auto c = std::get<protocol::Cmd>(protocol::parse_nmpcd_line(*cmd));
  CHECK(std::fabs(c.v) <= 0.125 + 1e-6);
}
