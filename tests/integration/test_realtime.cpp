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

// N = 160 with 30 obstacles (first_budget_s 30 s lets a cold solve run on in
// the background). A cold solve that runs past the deadline, or is surely
// still running 50 ms after its STATUS, needs MUMPS (~35 ms an iteration here,
// about 0.5 s cold): the default nmpc solves it cold in 40-55 ms from the
// rollout guess, so a test that waited 50 ms for "during the solve" raced it.
json heavy(double deadline_s = 0.2, const char* linear_solver = "nmpc") {
  json obs = json::array();
  for (int j = 0; j < 30; ++j) obs.push_back({{"x", 5.0 + 0.5 * (j % 6)}, {"y", 2.0 + 0.5 * (j / 6)}, {"r", 0.1}});
  return {{"robot", {{"clock", "realtime"}, {"reply_deadline_s", deadline_s}, {"status_timeout_s", 30.0}}},
          {"horizon", {{"steps", 160}}},
          {"solver", {{"max_iter", 3000}, {"first_budget_s", 30.0}, {"linear_solver", linear_solver}}},
          {"obstacles", obs}};
}

const protocol::Cmd* as_cmd(const protocol::NmpcdMessage& m) { return std::get_if<protocol::Cmd>(&m); }

}  // namespace

TEST_CASE("Real time: operator stop goes out at once while a long solve runs, and with no STATUS waiting") {
  Scripted s(heavy(0.2, "mumps"));
  Conn api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  s.link.send("STATUS 1 1.15 1.55 0.02 0 0\n");  // starts a cold N = 160 solve (about 0.5 s)
  std::this_thread::sleep_for(50ms);
  // state answers while the solve runs
  auto t0 = Clock::now();
  const json st = api_state(api);
  INFO("state answered in " << ms_since(t0) << " ms");
  CHECK(st["solving"] == true);
  // solving == true already shows the answer came while the solve ran; the bound
  // catches an API that waits for it (the solve takes about 0.5 s), with room for a loaded machine.
  CHECK(ms_since(t0) < 1000);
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
  Scripted s(heavy(0.2, "mumps"));
  Conn api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  s.link.send("STATUS 1 1.15 1.55 0.02 0 0\n");
  std::this_thread::sleep_for(50ms);
  REQUIRE(api_state(api)["solving"] == true);  // the signal comes during the solve
  const auto t0 = Clock::now();
  s.nmpcd->signal(SIGTERM);
  CHECK(s.link.line(5s) == std::optional<std::string>("STOP shutdown"));
  const double ms = ms_since(t0);
  INFO("SIGTERM to STOP shutdown: " << ms << " ms");
  CHECK(ms <= 50.0);
  CHECK(s.nmpcd->wait(10s) == std::optional<int>(0));  // the solve was ended at its next iteration
}

TEST_CASE("Real time: the watchdog fires on time while a solve runs") {
  json cfg = heavy(0.2, "mumps");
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
  Scripted s(heavy(0.2, "mumps"));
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
  const json st = api_state(api);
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
  auto tick = [&](int k) { drive_tick(s.link, plant, 1 + 0.25 * k, 30s); };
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
  const json st = api_state(api);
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
    drive_tick(link, plant, robot_t, 30s, dt);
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

namespace {

// Closest approach to the centre (cx, cy) when (v, omega) is driven for h
// seconds from pose p (exact unicycle, 100 samples).
double closest_when_driven(const double p[3], double v, double omega, double h, double cx, double cy) {
  double best = std::hypot(p[0] - cx, p[1] - cy);
  for (int i = 1; i <= 100; ++i) {
    const double s = h * i / 100.0, th = p[2] + omega * s;
    const double x = std::fabs(omega) < 1e-9 ? p[0] + v * s * std::cos(p[2]) : p[0] + v / omega * (std::sin(th) - std::sin(p[2]));
    const double y = std::fabs(omega) < 1e-9 ? p[1] + v * s * std::sin(p[2]) : p[1] - v / omega * (std::cos(th) - std::cos(p[2]));
    best = std::min(best, std::hypot(x - cx, y - cy));
  }
  return best;
}

std::string obstacles_request(const std::string& list) {
  return R"({"cmd": "set_obstacles", "obstacles": [)" + list + "]}";
}

}  // namespace

TEST_CASE("World: an obstacle set while a solve runs is respected by the reply that follows") {
  // N = 160 in real time: a warm solve takes tens of ms, the set arrives
  // within a millisecond of the STATUS, so the solve that answers it was
  // started against the old (empty) set. The reply goes out only through the
  // check against the newest set.
  json cfg = heavy();
  cfg["obstacles"] = json::array();
  cfg["task"] = {{"type", "point"}, {"goal", {8.0, 0.0, 0.0}}};
  Scripted s(cfg);
  Conn api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  sim::Plant plant({}, 0.0, 0.0, 0.0);
  const double dt = 0.25, r = 0.3, edge = 0.10;
  double t = 1.0;
  auto drive = [&](const protocol::Cmd& c) {
    plant.command(c.v, c.omega);
    plant.advance(dt);
    t += dt;
  };
  // A trial counts when the set was applied while its STATUS still waited for
  // the reply (the ack names it); on a loaded machine the solve may have
  // answered first, and then the trial tests nothing: up to 8 trials for 3.
  int unsafe = 0, tested = 0;
  for (int trial = 0; trial < 8 && tested < 3; ++trial) {
    REQUIRE(ask(api, obstacles_request(""))["ok"] == true);
    // Up to speed: the first (cold) solve may run past its deadlines.
    for (int k = 0; k < 40 && !(k >= 6 && plant.truth().v > 0.59); ++k) {
      drive(exchange(s.link, plant.truth(), t, 5s));
      if (k < 8) std::this_thread::sleep_for(trial == 0 ? 300ms : 0ms);  // let the cold solve end
    }
    INFO("speed before the test tick " << plant.truth().v);
    REQUIRE(plant.truth().v == Approx(0.6).margin(0.01));
    const sim::PlantState m = plant.truth();
    // The STATUS, then at once an obstacle whose edge is 0.10 m ahead.
    const double cx = m.x + (edge + r) * std::cos(m.theta), cy = m.y + (edge + r) * std::sin(m.theta);
    s.link.send(status_line(t, m));
    char obs[128];
    std::snprintf(obs, sizeof obs, R"({"x": %.9f, "y": %.9f, "r": %.2f})", cx, cy, r);
    const json ack = ask(api, obstacles_request(obs));
    REQUIRE(ack["ok"] == true);
    const auto reply = s.link.line(5s);
    REQUIRE(reply);
    const auto msg = protocol::parse_nmpcd_line(*reply);
    REQUIRE(as_cmd(msg));
    const protocol::Cmd c = *as_cmd(msg);
    const bool pending = ack["pending_status_t"].is_string();
    if (pending) {
      CHECK(std::stod(ack["pending_status_t"].get<std::string>()) == c.t);  // the reply that followed answers it
      ++tested;
    }
    // The robot (a perfect plant: the command acts at once) over the next interval.
    const double p[3] = {m.x, m.y, m.theta};
    const double closest = closest_when_driven(p, c.v, c.omega, dt, cx, cy);
    INFO("trial " << trial << ": reply " << *reply << ", closest approach to the centre " << closest << " (r " << r << ")");
    INFO("the set was applied " << (pending ? "while the STATUS waited" : "after the reply (not counted)"));
    if (pending && closest < r - 1e-6) ++unsafe;
    if (pending) CHECK(closest >= r - 1e-6);
    drive(c);
  }
  INFO("replies that drove into the obstacle: " << unsafe << " of " << tested
                                                  << "; commands the check refused: "
                                                  << api_state(api)["refused"]);
  CHECK(tested >= 1);
  CHECK(unsafe == 0);
}

TEST_CASE("World: a bad obstacle set is refused whole naming key and value, and the old set stays and is driven against") {
  Scripted s(json{{"robot", {{"clock", "realtime"}, {"status_timeout_s", 30.0}}},
                  {"task", {{"type", "point"}, {"goal", {8.0, 0.0, 0.0}}}}});
  Conn api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  // Before any STATUS a stamp has nothing to relate to.
  json e = ask(api, obstacles_request(R"({"x": 5, "y": 0, "r": 0.3, "t": 1.0})"));
  CHECK(e["ok"] == false);
  CHECK_THAT(e["error"].get<std::string>(), Catch::Contains("obstacles[0].t") && Catch::Contains("no STATUS"));
  sim::Plant plant({}, 0.0, 0.0, 0.0);
  double t = 10.0;
  auto tick = [&] {
    drive_tick(s.link, plant, t, 10s);
    t += 0.25;
    std::this_thread::sleep_for(100ms);
  };
  const auto status_10 = std::chrono::steady_clock::now();
  tick();
  // A good set: a static obstacle on the way (stamped, with a track id), a moving one off it.
  const json ok = ask(api, obstacles_request(R"({"id": 4, "x": 2.0, "y": 0.3, "r": 0.4, "t": 10.0}, {"x": 5, "y": 6, "r": 0.5, "vx": -0.1})"));
  REQUIRE(ok["ok"] == true);
  const double set_after = std::chrono::duration<double>(std::chrono::steady_clock::now() - status_10).count();
  const long generation = ok["world_generation"];
  CHECK(generation == 1);
  const json before = api_state(api)["obstacles"];
  REQUIRE(before.size() == 2);
  CHECK(before[0]["id"] == 4);
  CHECK(before[1]["vx"] == -0.1);
  CHECK(before[1].count("id") == 0);
  // Stamps in controller time (the first connection: robot time). The one
  // given without t is taken to be seen when the set arrived: 10.0 plus the
  // wall time since that STATUS arrived (the tick's 100 ms pause and more), and keeps it.
  CHECK(before[0]["t"] == 10.0);
  CHECK(before[1]["t"].get<double>() > 10.0 + 0.09);
  CHECK(before[1]["t"].get<double>() < 10.0 + set_after + 0.01);
  const std::vector<std::pair<std::string, std::vector<std::string>>> bad = {
      {R"({"x": 2, "y": 0, "r": 0.4}, {"x": 1, "y": 1, "r": 0.2, "vx": 11})", {"obstacles[1].vx", "11"}},
      {R"({"x": 2, "y": 0, "r": 0}, {"x": 1, "y": 1, "r": 0.2})", {"obstacles[0].r", "0"}},
      {R"({"id": 2, "x": 2, "y": 0, "r": 0.4}, {"id": 2, "x": 1, "y": 1, "r": 0.2})", {"obstacles[1].id", "2"}},
      {R"({"x": 2, "y": 0, "r": 0.4, "t": 99.0})", {"obstacles[0].t", "99", "later than the newest STATUS"}},
      {R"({"x": 2, "y": 0, "r": 0.4, "t": 1.0})", {"obstacles[0].t", "1", "older than the horizon"}},
      {R"({"x": 2, "y": "0", "r": 0.4})", {"obstacles[0].y", "\"0\""}},
  };
  for (const auto& [list, words] : bad) {
    const json reply = ask(api, obstacles_request(list));
    INFO(list << " -> " << reply.dump());
    CHECK(reply["ok"] == false);
    for (const auto& w : words) CHECK_THAT(reply["error"].get<std::string>(), Catch::Contains(w));
  }
  const json st = api_state(api);
  CHECK(st["world_generation"] == generation);
  CHECK(st["obstacles"] == before);
  tick();  // the STATUS at 10.25 does not re-stamp it: it would then be predicted a period behind
  const json stamped = api_state(api);
  CHECK(stamped["obstacles"][1]["t"] == before[1]["t"]);
  CHECK(stamped["obstacles"][0]["t"] == 10.0);
  CHECK(stamped["world_generation"] == generation);
  // And the robot is still driven against the old set: it goes past the
  // obstacle on its way without entering it.
  double closest = 1e9;
  for (int k = 0; k < 28; ++k) {
    tick();
    closest = std::min(closest, std::hypot(plant.truth().x - 2.0, plant.truth().y - 0.3) - 0.4);
  }
  INFO("closest clearance to the obstacle of the old set: " << closest << ", robot at " << plant.truth().x);
  CHECK(closest >= -1e-3);
  CHECK(plant.truth().x > 2.0);  // it went past
}

TEST_CASE("World: after a 5 s outage with the robot moved 1 m, the plan from before is never replayed") {
  // A reply deadline shorter than any N = 160 solve: every reply after the
  // first is the deadline's replay of the last plan, so the first reply after
  // the reconnect is the replay — unless that plan was made before the outage.
  json cfg = heavy(0.02);
  cfg["solver"]["budget_s"] = 0.01;
  cfg["obstacles"] = json::array();
  cfg["task"] = {{"type", "point"}, {"goal", {10.0, 0.0, 0.0}}};
  cfg["telemetry"] = {{"csv", "telemetry.csv"}};
  Scripted s(cfg);
  Conn api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  sim::Plant plant({}, 0.0, 0.0, 0.0);
  s.link.send(status_line(50.0, plant.truth()));
  REQUIRE(s.link.line(5s));  // the deadline's brake; the cold solve runs on
  for (int i = 0; i < 300 && api_state(api)["solving"] == true; ++i) std::this_thread::sleep_for(100ms);
  // With a plan now: the next reply replays it (the deadline comes first).
  s.link.send(status_line(50.25, plant.truth()));
  const auto replay = s.link.line(5s);
  REQUIRE(replay);
  const auto rm = protocol::parse_nmpcd_line(*replay);
  REQUIRE(as_cmd(rm));
  INFO("reply before the outage: " << *replay);
  REQUIRE(as_cmd(rm)->v > 0.1);  // the plan drives towards the goal
  for (int i = 0; i < 300 && api_state(api)["solving"] == true; ++i) std::this_thread::sleep_for(100ms);
  s.link.close();
  std::this_thread::sleep_for(5s);
  Conn c = s.bridge.accept(10s);
  REQUIRE(c.ok());
  REQUIRE(c.line(5s) == std::optional<std::string>("HELLO nmpcd 1"));
  // The bridge is back with its clock restarted, the robot carried 1 m sideways.
  sim::Plant moved({}, 0.0, 1.0, 0.0);
  c.send(status_line(0.5, moved.truth()));
  const auto first = c.line(5s);
  REQUIRE(first);
  const auto fm = protocol::parse_nmpcd_line(*first);
  REQUIRE(as_cmd(fm));
  INFO("first reply after the reconnect: " << *first);
  c.send(status_line(0.75, moved.truth()));
  REQUIRE(c.line(5s));
  std::this_thread::sleep_for(300ms);
  const auto rows = read_csv(s.dir.path + "/telemetry.csv");
  // The row of the first STATUS after the reconnect (robot time 0.5).
  const std::vector<std::string>* row = nullptr;
  for (const auto& r : rows)
    if (!r.empty() && std::stod(r[0]) == 0.5) row = &r;
  REQUIRE(row);
  INFO("its telemetry: sent " << (*row)[16] << ", status " << (*row)[17]);
  CHECK((*row)[16] != "late_replay");
  CHECK((*row)[16] != "replay");
  CHECK((*row)[17] != "fallback");
  // What went out is the brake, or a fresh solve from where the robot is now.
  CHECK(((as_cmd(fm)->v == 0.0 && as_cmd(fm)->omega == 0.0) || (*row)[16] == "cmd"));
}

TEST_CASE("World: the deadline replay is checked with the actuated model from the measured v, omega (a lagging drive coasts)") {
  // Actuated model (tau 0.3 s) on a plant with the same lag, every reply at
  // the deadline (20 ms: no N = 160 solve is done by then). The robot drives
  // at 0.6 m/s; an obstacle's edge appears 0.40 m ahead. Replaying the plan
  // (0.6 m/s for fallback_intervals = 2 intervals, 0.30 m) and then stopping
  // ends 0.10 m short of it for a drive that stops at once (unicycle arcs),
  // but a drive that lags 0.3 s coasts ~0.18 m further: inside. So the replay
  // must be refused and the robot braked now (coasting 0.18 m: clear).
  // (On main's nmpcd the deadline replays the plan at 0.6 m/s.)
  json cfg = heavy(0.02);
  cfg["solver"]["budget_s"] = 0.01;
  cfg["obstacles"] = json::array();
  cfg["task"] = {{"type", "point"}, {"goal", {10.0, 0.0, 0.0}}};
  cfg["model"] = {{"type", "actuated"}, {"tau_v_s", 0.3}, {"tau_omega_s", 0.3}};
  cfg["telemetry"] = {{"csv", "telemetry.csv"}};
  Scripted s(cfg);
  Conn api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  sim::PlantSettings lag;
  lag.tau_v_s = 0.3;
  lag.tau_omega_s = 0.3;
  sim::Plant plant(lag, -2.0, 0.0, 0.0);
  plant.command(0.6, 0.0);  // driving under an earlier command
  plant.advance(3.0);
  REQUIRE(plant.truth().v == Approx(0.6).margin(0.01));
  double t = 50.0;
  // The setup tick: its reply is not applied (the cold solve runs on; the
  // robot keeps the earlier command meanwhile).
  s.link.send(status_line(t, plant.truth()));
  REQUIRE(s.link.line(5s));
  for (int i = 0; i < 300 && api_state(api)["solving"] == true; ++i) std::this_thread::sleep_for(100ms);
  plant.advance(0.25);
  t += 0.25;
  const double r = 0.3, cx = plant.truth().x + 0.40 + r;
  char obs[128];
  std::snprintf(obs, sizeof obs, R"({"x": %.9f, "y": 0, "r": %.2f})", cx, r);
  // With 40 more off the route, 2.5 m aside: the problem grows (a rebuild)
  // and every solve runs past the 20 ms deadline for a few ticks.
  std::string list = obs;
  for (int j = 0; j < 40; ++j) {
    std::snprintf(obs, sizeof obs, R"(, {"x": %.3f, "y": %.1f, "r": 0.1})", plant.truth().x - 1.0 + 0.5 * (j / 2), j % 2 ? 2.5 : -2.5);
    list += obs;
  }
  REQUIRE(ask(api, obstacles_request(list))["ok"] == true);
  double closest = 1e9;
  std::string first;
  for (int k = 0; k < 10; ++k) {
    s.link.send(status_line(t, plant.truth()));
    const auto reply = s.link.line(5s);
    REQUIRE(reply);
    if (k == 0) first = *reply;
    const auto msg = protocol::parse_nmpcd_line(*reply);
    REQUIRE(as_cmd(msg));
    plant.command(as_cmd(msg)->v, as_cmd(msg)->omega);
    plant.advance(0.25, [&](const sim::PlantState& p) { closest = std::min(closest, std::hypot(p.x - cx, p.y) - r); });
    t += 0.25;
    std::this_thread::sleep_for(50ms);
  }
  std::this_thread::sleep_for(300ms);
  const auto rows = read_csv(s.dir.path + "/telemetry.csv");
  REQUIRE(rows.size() >= 2);
  INFO("reply to the first STATUS with the obstacle: " << first << " (sent " << rows[1][16] << ", status "
                                                         << rows[1][17] << "); true clearance along the lagging plant "
                                                         << closest);
  // Not the replay at full speed (main's unicycle check let it go, 0.6 m/s
  // for another interval): the brake, as the lag-aware check demands. Later
  // replies come from solves that know the obstacle (they may approach it to
  // go round it); none enters it.
  CHECK(rows[1][16] != "late_replay");
  CHECK(rows[1][17] != "fallback");
  CHECK(closest >= 0.0);
}

TEST_CASE("World: after an outage a moving obstacle is predicted where it is now, not where it was when the link dropped") {
  // A set given once (an operator, not a sensor feeding every tick): one
  // obstacle far off the route moving at 0.5 m/s, stamped at the last STATUS
  // before a ~3 s outage. The controller clock goes on one dt after the
  // outage; the obstacle's stamp must move back by the time it skipped.
  json cfg = {{"robot", {{"clock", "realtime"}, {"status_timeout_s", 30.0}}},
              {"obstacles", json::array()},
              {"task", {{"type", "point"}, {"goal", {1.0, 0.0, 0.0}}}}};
  Scripted s(cfg);
  Conn api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  sim::Plant plant({}, 0.0, 0.0, 0.0);
  s.link.send(status_line(50.0, plant.truth()));
  REQUIRE(s.link.line(5s));
  REQUIRE(ask(api, obstacles_request(R"({"id": 1, "x": 20, "y": 20, "r": 0.3, "vy": -0.5, "t": 50.0})"))["ok"] == true);
  s.link.send(status_line(50.25, plant.truth()));
  REQUIRE(s.link.line(5s));
  const auto dropped = std::chrono::steady_clock::now();
  s.link.close();
  std::this_thread::sleep_for(3s);
  Conn c = s.bridge.accept(10s);
  REQUIRE(c.ok());
  REQUIRE(c.line(5s) == std::optional<std::string>("HELLO nmpcd 1"));
  c.send(status_line(0.5, plant.truth()));  // the bridge's clock restarted
  const double outage_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - dropped).count();
  REQUIRE(c.line(5s));
  const json st = api_state(api);
  const double now = st["controller_t"].get<double>();
  REQUIRE(now == Approx(50.5).margin(1e-9));  // one dt after the last STATUS
  const json& o = st["obstacles"][0];
  // Time since the measurement, as the controller now predicts it: the 0.25 s
  // of the first connection after the stamp, plus the outage.
  const double since = now - o["t"].get<double>();
  INFO("outage " << outage_s << " s; the controller predicts from " << since << " s after the stamp");
  CHECK(since == Approx(0.25 + outage_s).margin(0.3));
  CHECK(st["world_generation"].get<long>() >= 2);  // a new world
}
