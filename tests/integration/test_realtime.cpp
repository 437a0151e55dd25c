// The real-time core over real sockets: replies by the deadline whatever the
// solver does, an operator stop and SIGTERM that never wait for a solve, a
// watchdog and a control API that answer while Ipopt runs, a fallback that
// cannot drive into a new obstacle, and task time that survives a bridge
// restarting its clock. Each timing assertion has the slack of a loaded
// machine; none depends on how fast the solver is.
#include <catch2/catch.hpp>

#include <signal.h>

#include <cmath>
#include <thread>

#include "protocol/robot_link.hpp"
#include "sim/plant.hpp"
#include "solver/reference.hpp"
#include "tests/integration/scripted.hpp"

using namespace nmpc;
using namespace nmpc::it;

namespace {

// N = 160 with 30 obstacles off the route: a cold solve takes seconds on any
// machine (first_budget_s 30 s lets it run on in the background).
json heavy(double deadline_s = 0.2) {
  json obs = json::array();
  for (int j = 0; j < 30; ++j) obs.push_back({{"x", 5.0 + 0.5 * (j % 6)}, {"y", 2.0 + 0.5 * (j / 6)}, {"r", 0.1}});
  return {{"robot", {{"clock", "realtime"}, {"reply_deadline_s", deadline_s}, {"status_timeout_s", 30.0}}},
          {"horizon", {{"steps", 160}}},
          {"solver", {{"max_iter", 3000}, {"first_budget_s", 30.0}}},
          {"obstacles", obs}};
}

std::string status_line(double t, const sim::PlantState& m) {
  char line[160];
  std::snprintf(line, sizeof line, "STATUS %.3f %.9f %.9f %.9f %.6f %.6f\n", t, m.x, m.y, m.theta, m.v, m.omega);
  return line;
}

const protocol::Cmd* as_cmd(const protocol::NmpcdMessage& m) { return std::get_if<protocol::Cmd>(&m); }

json ask(Conn& api, const std::string& request) {
  api.send(request + "\n");
  const auto l = api.line(10s);
  REQUIRE(l);
  return json::parse(*l);
}

}  // namespace

TEST_CASE("Real time: operator stop goes out at once while a long solve runs, and with no STATUS waiting") {
  Scripted s(heavy());
  Conn api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  s.link.send("STATUS 1 1.15 1.55 0.02 0 0\n");  // starts a cold N = 160 solve (seconds)
  std::this_thread::sleep_for(50ms);
  // state answers while the solve runs
  auto t0 = Clock::now();
  const json st = ask(api, R"({"cmd": "state"})");
  INFO("state answered in " << ms_since(t0) << " ms");
  CHECK(st["solving"] == true);
  CHECK(ms_since(t0) < 100);
  // stop before the reply deadline: STOP operator is the answer to STATUS 1
  t0 = Clock::now();
  api.send(R"({"cmd": "stop"})" "\n");
  const auto stop = s.link.line(5s);
  const double stop_ms = ms_since(t0);
  INFO("request to STOP operator: " << stop_ms << " ms");
  CHECK(stop == std::optional<std::string>("STOP operator 1"));
  CHECK(stop_ms <= 20.0);
  CHECK(json::parse(*api.line(5s))["ok"] == true);
  CHECK(!s.link.line(400ms));  // exactly one reply for STATUS 1
  // resume, and stop again with no STATUS outstanding: STOP unasked (no t), at once
  CHECK(ask(api, R"({"cmd": "resume"})")["ok"] == true);
  t0 = Clock::now();
  api.send(R"({"cmd": "stop"})" "\n");
  CHECK(s.link.line(5s) == std::optional<std::string>("STOP operator"));
  const double idle_ms = ms_since(t0);
  INFO("idle request to STOP operator: " << idle_ms << " ms");
  CHECK(idle_ms <= 20.0);
}

TEST_CASE("Real time: SIGTERM during a long solve sends STOP shutdown at once and exits 0") {
  Scripted s(heavy());
  s.link.send("STATUS 1 1.15 1.55 0.02 0 0\n");
  std::this_thread::sleep_for(50ms);
  const auto t0 = Clock::now();
  s.nmpcd->signal(SIGTERM);
  CHECK(s.link.line(5s) == std::optional<std::string>("STOP shutdown"));
  const double ms = ms_since(t0);
  INFO("SIGTERM to STOP shutdown: " << ms << " ms");
  CHECK(ms <= 50.0);
  CHECK(s.nmpcd->wait(10s) == std::optional<int>(0));  // the solve was ended at its next iteration
}

TEST_CASE("Real time: the watchdog fires on time while a solve runs") {
  json cfg = heavy();
  cfg["robot"]["status_timeout_s"] = 0.6;
  Scripted s(cfg);
  const auto t0 = Clock::now();
  s.link.send("STATUS 1 1.15 1.55 0.02 0 0\n");
  // The deadline answers STATUS 1 (the cold solve is far from done): braking.
  const auto first = s.link.line(5s);
  REQUIRE(first);
  const double reply_ms = ms_since(t0);
  const auto m = protocol::parse_nmpcd_line(*first);
  REQUIRE(as_cmd(m));
  CHECK(as_cmd(m)->v == 0.0);
  CHECK(as_cmd(m)->omega == 0.0);
  // Then no STATUS comes: STOP stale 0.6 s after STATUS 1, solve or no solve.
  CHECK(s.link.line(5s) == std::optional<std::string>("STOP stale"));
  const double stale_ms = ms_since(t0);
  INFO("reply after " << reply_ms << " ms (deadline 200), STOP stale after " << stale_ms << " ms (timeout 600)");
  CHECK(reply_ms >= 190);
  CHECK(reply_ms <= 260);
  CHECK(stale_ms >= 590);
  CHECK(stale_ms <= 700);
}

TEST_CASE("Real time: N=160 with 30 obstacles and a task set mid-run, every STATUS answered once within the deadline") {
  Scripted s(heavy());
  Conn api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  sim::Plant plant({}, 1.1508, 1.5571, 0.0195);
  const double dt = 0.25, deadline_ms = 200;
  double worst_ms = 0;
  int late = 0, cmds = 0;
  const auto start = Clock::now();
  for (int k = 0; k < 28; ++k) {
    if (k == 14) REQUIRE(ask(api, R"({"cmd": "set_task", "task": {"type": "point", "goal": [2.0, 0.0, 1.0]}})")["ok"] == true);
    // a STATUS every dt of wall time, as a robot sends them
    std::this_thread::sleep_until(start + std::chrono::milliseconds(static_cast<int>(1000 * dt * k)));
    const auto t0 = Clock::now();
    s.link.send(status_line(1 + k * dt, plant.truth()));
    const auto reply = s.link.line(5s);
    const double ms = ms_since(t0);
    REQUIRE(reply);
    worst_ms = std::max(worst_ms, ms);
    if (ms > deadline_ms + 30) ++late;
    const auto msg = protocol::parse_nmpcd_line(*reply);
    const protocol::Cmd* c = as_cmd(msg);
    REQUIRE(c);
    char head[32];
    std::snprintf(head, sizeof head, "CMD %.3f ", 1 + k * dt);
    CHECK(reply->rfind(head, 0) == 0);
    CHECK((c->v >= -0.3 && c->v <= 0.6 && std::fabs(c->omega) <= 0.7));
    ++cmds;
    plant.command(c->v, c->omega);
    plant.advance(dt);
  }
  CHECK(!s.link.line(300ms));  // nothing extra: one reply per STATUS
  const json st = ask(api, R"({"cmd": "state"})");
  INFO("worst STATUS-to-reply " << worst_ms << " ms; late replies (deadline) " << st["late_replies"]);
  CHECK(cmds == 28);
  CHECK(late == 0);
  CHECK(worst_ms < 1000 * dt);
  CHECK(st["ticks"] == 28);
  CHECK(st["late_replies"].get<int>() >= 1);  // the cold solves did run past the deadline
}

TEST_CASE("Fallback: an obstacle set ahead of a robot driving at full speed is never driven into") {
  // Lockstep: the solve is exact, and it is the checked fallback that decides.
  Scripted s(json{{"task", {{"type", "point"}, {"goal", {8.0, 0.0, 0.0}}}}});
  Conn api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  sim::Plant plant({}, 0.0, 0.0, 0.0);
  auto tick = [&](int k) {
    s.link.send(status_line(1 + 0.25 * k, plant.truth()));
    const auto reply = s.link.line(30s);
    REQUIRE(reply);
    const auto msg = protocol::parse_nmpcd_line(*reply);
    REQUIRE(as_cmd(msg));
    plant.command(as_cmd(msg)->v, as_cmd(msg)->omega);
    plant.advance(0.25);
  };
  for (int k = 0; k < 12; ++k) tick(k);
  REQUIRE(plant.truth().v == Approx(0.6).margin(0.01));  // full speed along +x
  // An obstacle (r = 0.5) appears 0.35 m ahead: the robot is inside it and no
  // solve is feasible; the old plan would drive straight through it.
  const double ox = plant.truth().x + 0.35, oy = plant.truth().y;
  char req[160];
  std::snprintf(req, sizeof req, R"({"cmd": "set_obstacles", "obstacles": [{"x": %.9f, "y": %.9f, "r": 0.5}]})", ox, oy);
  REQUIRE(ask(api, req)["ok"] == true);
  double d = std::hypot(plant.truth().x - ox, plant.truth().y - oy), closest = d;
  for (int k = 12; k < 32; ++k) {
    tick(k);
    const double dk = std::hypot(plant.truth().x - ox, plant.truth().y - oy);
    closest = std::min(closest, dk);
    // Never deeper. (The plant's 1 ms step after a velocity change averages the
    // old and new velocity: 0.3 mm at 0.6 m/s; the old plan went 30 cm deeper.)
    CHECK(dk >= d - 1e-3);
    d = dk;
  }
  INFO("distance to the centre: " << 0.35 << " when it appeared, closest " << closest);
  CHECK(closest >= 0.35 - 1e-3);
  const json st = ask(api, R"({"cmd": "state"})");
  CHECK(st["brakes"].get<int>() >= 1);
}

TEST_CASE("Reconnect: a circle task keeps its phase when the bridge comes back with its clock restarted") {
  // tt-mocap's circle from its start pose, lockstep; the bridge is restarted
  // after 20 s with its clock at 0 and the robot where it was.
  Scripted s(json::object(), "tt-mocap");
  const CircleReference ref(0.3301, -0.4489, 1.5, 0.15);
  const double dt = 0.2;
  sim::Plant plant({}, 0.3301, -0.4489 + 1.5, -0.0);  // on the circle at its t = 0 point
  double task_t = 0.0;  // the task time nmpcd should be at
  auto drive = [&](Conn& link, double robot_t) {
    link.send(status_line(robot_t, plant.truth()));
    const auto reply = link.line(30s);
    REQUIRE(reply);
    const auto msg = protocol::parse_nmpcd_line(*reply);
    REQUIRE(as_cmd(msg));
    plant.command(as_cmd(msg)->v, as_cmd(msg)->omega);
    plant.advance(dt);
    task_t += dt;
    const RefPoint r = ref.at(task_t);
    return std::hypot(r.x - plant.truth().x, r.y - plant.truth().y);
  };
  double before = 0.0;  // worst error over the 10 s before the restart
  for (int k = 0; k < 100; ++k) {
    const double e = drive(s.link, 100.0 + k * dt);
    if (k >= 50) before = std::max(before, e);
  }
  s.link.close();  // the bridge goes away ...
  Conn c = s.bridge.accept(10s);  // ... and comes back with its clock restarted
  REQUIRE(c.ok());
  REQUIRE(c.line(5s) == std::optional<std::string>("HELLO nmpcd 1"));
  double after = 0.0;
  for (int k = 0; k < 60; ++k) after = std::max(after, drive(c, 0.05 + k * dt));
  INFO("worst position error: " << before << " m before the reconnect, " << after << " m after");
  CHECK(after <= before + 0.01);
}
