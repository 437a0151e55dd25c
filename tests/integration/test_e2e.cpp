// nmpcd against the fake robot and against a scripted bridge, over real TCP
// on loopback, as separate processes.
#include <catch2/catch.hpp>

#include <signal.h>

#include <array>
#include <cmath>
#include <fstream>
#include <sstream>
#include <thread>

#include "daemon/control_api.hpp"
#include "protocol/robot_link.hpp"
#include "config/config.hpp"
#include "sim/crowd.hpp"
#include "sim/plant.hpp"
#include "solver/reference.hpp"
#include "tests/integration/scripted.hpp"

using namespace nmpc;
using namespace nmpc::it;
using namespace std::chrono_literals;


TEST_CASE("End to end, lockstep: ps-obst reaches the goal and stays clear") {
  TempDir dir;
  const int rp = free_port(), cp = free_port();
  const std::string cfg = write_config(dir.path, "ps-obst.json", "ps-obst", rp, cp);
  FakeRobotRun run(dir.path, cfg, {"--trajectory-csv", dir.path + "/truth.csv", "--summary-json", dir.path + "/summary.json"});
  REQUIRE(run.robot.wait(120s) == std::optional<int>(0));
  const json s = json::parse(slurp(dir.path + "/summary.json"));
  INFO(s.dump());
  CHECK(s["ticks"] == 480);
  CHECK(std::hypot(s["x"].get<double>() - 3.8061, s["y"].get<double>() + 2.0550) <= 0.005);
  CHECK(std::fabs(wrap_angle(s["theta"].get<double>() + 1.5378)) <= 0.01);
  CHECK(s["min_clearance_m"].get<double>() >= 0.0);
  CHECK(s["out_of_bounds"] == 0);
  CHECK(s["stops"] == 0);
  CHECK(read_csv(dir.path + "/truth.csv").size() == 480);
  run.nmpcd.signal(SIGTERM);
  CHECK(run.nmpcd.wait(5s) == std::optional<int>(0));
}

TEST_CASE("End to end, lockstep: tt-mocap tracks the circle to 1e-5 m, scored by nmpc-score") {
  TempDir dir;
  const int rp = free_port(), cp = free_port();
  const std::string cfg = write_config(dir.path, "config.json", "tt-mocap", rp, cp,
                                       {{"telemetry", {{"csv", "telemetry.csv"}}}});
  FakeRobotRun run(dir.path, cfg, {"--trajectory-csv", dir.path + "/truth.csv", "--summary-json", dir.path + "/robot.json"});
  REQUIRE(run.robot.wait(120s) == std::optional<int>(0));
  run.nmpcd.signal(SIGTERM);
  REQUIRE(run.nmpcd.wait(5s) == std::optional<int>(0));
  // nmpcd wrote one telemetry row per tick.
  CHECK(read_csv(dir.path + "/telemetry.csv").size() == read_csv(dir.path + "/truth.csv").size());

  // The one scorer, as scripts/run_scenario.sh runs it.
  Process score({binary("nmpc-score"), dir.path}, dir.path + "/score.log");
  REQUIRE(score.wait(30s) == std::optional<int>(0));
  const json s = json::parse(slurp(dir.path + "/summary.json"));
  INFO(s.dump());
  CHECK(s["kind"] == "tracking");
  CHECK(s["samples"].get<int>() > 100);  // the second lap only: 2 laps of 2 pi / 0.15 s at 0.2 s
  CHECK(s["samples"].get<int>() < 220);
  CHECK(std::hypot(s["rms_x"].get<double>(), s["rms_y"].get<double>()) <= 1e-5);
  CHECK(s["commands_in_bounds"] == true);
  CHECK(s["fallbacks"] == 0);
  // reference.csv: the circle at every true-path time (for the plots).
  const auto ref = read_csv(dir.path + "/reference.csv");
  REQUIRE(ref.size() == read_csv(dir.path + "/truth.csv").size());
  CHECK(std::hypot(std::stod(ref[10][1]) - 0.3301, std::stod(ref[10][2]) + 0.4489) == Approx(1.5).epsilon(1e-6));
}

TEST_CASE("End to end: the fake robot is killed and restarted mid-run on a circle, task time goes on") {
  // tt-mocap: a circle, whose reference depends on task time. The bridge is
  // killed after 100 ticks (20 s) and a new one starts with its clock at 0 and
  // the robot back at the start pose. nmpcd's controller time must go on
  // across the reconnect: the reference continues from where it was (a task
  // time restarted at 0 would put it back at the circle's start point, 3 rad
  // behind), and the robot is driven onto it.
  TempDir dir;
  const int rp = free_port(), cp = free_port();
  const std::string cfg = write_config(dir.path, "tt-mocap.json", "tt-mocap", rp, cp,
                                       {{"telemetry", {{"csv", "telemetry.csv"}}}});
  auto robot = std::make_unique<Process>(
      std::vector<std::string>{binary("nmpc-fake-robot"), "--config", cfg, "--duration", "100000",
                               "--trajectory-csv", dir.path + "/truth1.csv"},
      dir.path + "/robot1.log");
  std::this_thread::sleep_for(100ms);
  Process nmpcd({binary("nmpcd"), "--config", cfg}, dir.path + "/nmpcd.log");
  // Let it drive for 100 ticks (however long this machine takes), then kill the bridge hard.
  const auto w0 = Clock::now();
  while (read_csv(dir.path + "/truth1.csv").size() < 100 && ms_since(w0) < 60000) std::this_thread::sleep_for(10ms);
  INFO("waited " << ms_since(w0) << " ms for 100 rows of the true path");
  REQUIRE(read_csv(dir.path + "/truth1.csv").size() >= 100);
  robot->signal(SIGKILL);
  robot->wait(5s);
  robot.reset();
  std::this_thread::sleep_for(300ms);
  // A new bridge on the same port, 60 s of robot time (300 ticks).
  Process robot2({binary("nmpc-fake-robot"), "--config", cfg, "--duration", "60", "--summary-json",
                  dir.path + "/summary2.json", "--trajectory-csv", dir.path + "/truth2.csv"},
                 dir.path + "/robot2.log");
  REQUIRE(robot2.wait(120s) == std::optional<int>(0));
  const json s = json::parse(slurp(dir.path + "/summary2.json"));
  INFO(s.dump());
  CHECK(s["ticks"] == 300);
  CHECK(s["out_of_bounds"] == 0);
  CHECK(s["stops"] == 0);
  CHECK(nmpcd.running());
  // nmpcd's own account: a second connection, and it is on it.
  Conn api = Conn::connect(cp, 5s);
  REQUIRE(api.ok());
  const json st = api_state(api);
  CHECK(st["connections"] == 2);
  nmpcd.signal(SIGTERM);
  REQUIRE(nmpcd.wait(5s) == std::optional<int>(0));

  // Telemetry rows: robot time t (column 0) goes back to 0 at the restart.
  const auto rows = read_csv(dir.path + "/telemetry.csv");
  std::size_t restart = 0;
  for (std::size_t i = 1; i < rows.size(); ++i)
    if (std::stod(rows[i][0]) < std::stod(rows[i - 1][0])) restart = i;
  REQUIRE(restart >= 100);
  REQUIRE(rows.size() - restart == 300);
  auto ref_of = [&](std::size_t i) { return std::array<double, 2>{std::stod(rows[i][6]), std::stod(rows[i][7])}; };
  const auto before = ref_of(restart - 1), after = ref_of(restart);
  const double ref_jump = std::hypot(after[0] - before[0], after[1] - before[1]);
  // The circle's own reference at the controller time nmpcd should be at:
  // robot 1's clock from 0, then on from its last tick by one dt.
  const CircleReference ref(0.3301, -0.4489, 1.5, 0.15);
  const double dt = 0.2, t_kill = std::stod(rows[restart - 1][0]);
  const std::size_t last = rows.size() - 1;
  const double t_last = t_kill + dt + (std::stod(rows[last][0]) - std::stod(rows[restart][0]));
  const RefPoint want = ref.at(t_last);
  const auto got = ref_of(last);
  // Tracking after the restart: the true pose at the end against the reference.
  const auto truth = read_csv(dir.path + "/truth2.csv");
  REQUIRE(!truth.empty());
  const double x = std::stod(truth.back()[1]), y = std::stod(truth.back()[2]);
  const auto& end_row = rows[last];
  INFO("reference moved " << ref_jump << " m across the restart; at the end, controller t " << t_last
                          << ": reference (" << got[0] << ", " << got[1] << ") vs the circle's (" << want.x << ", "
                          << want.y << "), robot-frame error " << end_row[11] << ", " << end_row[12]);
  CHECK(ref_jump <= 1.5 * 0.15 * dt + 1e-3);  // one dt of the circle: 4.5 cm
  CHECK(std::hypot(got[0] - want.x, got[1] - want.y) <= 1e-6);
  CHECK(std::hypot(std::stod(end_row[11]), std::stod(end_row[12])) <= 1e-3);
  // truth2's last row: the true state at the last STATUS's time.
  CHECK(std::stod(truth.back()[0]) == Approx(std::stod(rows[last][0])).margin(1e-3));
  CHECK(std::hypot(x - want.x, y - want.y) <= 1e-3);
}

TEST_CASE("End to end, real-time clock: a STATUS every dt of wall time, each answered") {
  TempDir dir;
  const int rp = free_port(), cp = free_port();
  const std::string cfg = write_config(dir.path, "tt-mocap.json", "tt-mocap", rp, cp, {{"robot", {{"clock", "realtime"}}}});
  Process robot({binary("nmpc-fake-robot"), "--config", cfg, "--duration", "3",
                 "--trajectory-csv", dir.path + "/truth.csv", "--summary-json", dir.path + "/summary.json"},
                dir.path + "/robot.log");
  std::this_thread::sleep_for(100ms);
  const auto t0 = Clock::now();
  Process nmpcd({binary("nmpcd"), "--config", cfg}, dir.path + "/nmpcd.log");
  REQUIRE(robot.wait(20s) == std::optional<int>(0));
  const double wall_ms = ms_since(t0);
  const json s = json::parse(slurp(dir.path + "/summary.json"));
  INFO(s.dump() << " in " << wall_ms << " ms");
  CHECK(s["ticks"] == 15);  // 3 s at dt = 0.2 s
  CHECK(wall_ms > 2500);     // it really ran against the wall clock (no upper bound: that is the machine's speed)
  CHECK(s["out_of_bounds"] == 0);
  CHECK(s["stops"] == 0);
  // Every STATUS got exactly one reply, counted at both ends: the robot's
  // replies (CMD + STOP) equal its STATUS lines, and nmpcd ticked once for each.
  // (How many were sent depends on when nmpcd connected: at most 14.)
  CHECK(s["statuses"].get<int>() >= 1);
  CHECK(s["cmds"].get<int>() + s["stops"].get<int>() == s["statuses"].get<int>());
  Conn api = Conn::connect(cp, 5s);
  REQUIRE(api.ok());
  const json st = api_state(api);
  CHECK(st["ticks"] == s["statuses"]);
  // (Whether the robot got far in 3 s depends on how fast this machine solves:
  // a sanitizer build under load answers most ticks by the deadline.)
}

TEST_CASE("End to end, real-time clock, scripted bridge: every STATUS gets exactly one reply, its own, in order") {
  // A STATUS every dt of wall time, as a robot sends them; every line nmpcd
  // sends is read and matched to the STATUS it answers (the echoed t). The
  // reply deadline (0.12 s) is well inside dt, so no STATUS is overtaken.
  Scripted s(json{{"robot", {{"clock", "realtime"}, {"reply_deadline_s", 0.12}, {"status_timeout_s", 30.0}}},
                  {"solver", {{"budget_s", 0.05}}}},
             "tt-mocap");
  sim::Plant plant({}, 0.3301, -0.4489, 0.0);
  const double dt = 0.2;
  const int n = 15;
  std::vector<std::string> replies;
  auto take = [&](const std::optional<std::string>& l) {
    if (!l) return;
    replies.push_back(*l);
    const auto m = protocol::parse_nmpcd_line(*l);
    if (const auto* c = std::get_if<protocol::Cmd>(&m)) plant.command(c->v, c->omega);
  };
  const auto start = Clock::now();
  for (int k = 0; k < n; ++k) {
    const auto send_at = start + std::chrono::milliseconds(static_cast<int>(1000 * dt * k));
    while (Clock::now() < send_at)
      take(s.link.line(std::chrono::duration_cast<std::chrono::milliseconds>(send_at - Clock::now()) + 1ms));
    if (k > 0) plant.advance(dt);
    const sim::PlantState m = plant.truth();
    char line[160];
    std::snprintf(line, sizeof line, "STATUS %.1f %.9f %.9f %.9f %.6f %.6f\n", 1 + k * dt, m.x, m.y, m.theta, m.v,
                  m.omega);
    s.link.send(line);
  }
  while (auto l = s.link.line(1s)) take(l);  // the last reply, and anything extra
  INFO(replies.size() << " lines from nmpcd for " << n << " STATUS lines");
  CHECK(replies.size() == static_cast<std::size_t>(n));
  for (std::size_t k = 0; k < replies.size(); ++k) {
    char head[32];
    std::snprintf(head, sizeof head, "CMD %.1f ", 1 + k * dt);
    INFO("reply " << k << ": " << replies[k]);
    CHECK(replies[k].rfind(head, 0) == 0);
  }
  Conn api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  const json st = api_state(api);
  CHECK(st["ticks"] == n);
}

TEST_CASE("Control API state: the first solve of a task starts cold, the next warm, and says how long a solve was carried") {
  Scripted s;
  Conn api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  s.link.send("STATUS 1 1.15 1.55 0.02 0 0\n");
  REQUIRE(is_cmd_for(s.link.line(5s), "1"));
  json st = api_state(api);
  CHECK(st["cold_start"] == true);
  CHECK(st["continued_ticks"] == 0);
  s.link.send("STATUS 1.25 1.15 1.55 0.02 0 0\n");
  REQUIRE(is_cmd_for(s.link.line(5s), "1.25"));
  st = api_state(api);
  CHECK(st["cold_start"] == false);
  CHECK(st["continued_ticks"] == 0);  // the first solve converged: nothing carried
}

TEST_CASE("Protocol: every malformed line gets ERR + STOP bad_status and never a CMD") {
  Scripted s;
  s.link.send("STATUS 1 1.15 1.55 0.02 0 0\n");
  CHECK(is_cmd_for(s.link.line(5s), "1"));
  const std::vector<std::pair<std::string, std::string>> bad = {
      {"FOO 2 1 1 1 1 1\n", "unknown"},
      {"STATUS 2 1 1 1 1\n", "fields"},
      {"STATUS 2 1 1 1 1 nan\n", "number"},
      {"STATUS 2 1 inf 1 1 1\n", "number"},
      {"STATUS 0x2 1 1 1 1 1\n", "number"},
      {"STATUS 2 1 1 1 1 1.0junk\n", "number"},
      {"STATUS 0.5 1.15 1.55 0.02 0 0\n", "t_not_increasing"},
      {"STATUS 1 1.15 1.55 0.02 0 0\n", "t_not_increasing"},
      {"STATUS " + std::string(300, '1') + "\n", "too_long"},
      {std::string("STATUS 2 \x01\xfe\xff 1 1 1 1\n"), "binary"},
  };
  for (const auto& [line, reason] : bad) {
    INFO("sent " << line.substr(0, 40) << " expecting " << reason);
    s.link.send(line);
    const auto err = s.link.line(5s);
    REQUIRE(err);
    CHECK(err->rfind("ERR " + reason + " ", 0) == 0);
    CHECK(s.link.line(5s) == std::optional<std::string>("STOP bad_status"));
  }
  // Nothing else is pending (no CMD was sent for any of them), and the next
  // valid STATUS is served normally.
  CHECK(!s.link.line(200ms));
  s.link.send("\n\r\n");  // empty lines are ignored
  s.link.send("STATUS 2 1.15 1.55 0.02 0 0\r\n");
  CHECK(is_cmd_for(s.link.line(5s), "2"));
  CHECK(s.nmpcd->running());
}

TEST_CASE("Protocol: in real time a t far ahead of the wall clock is refused and does not block later STATUS lines") {
  Scripted s(json{{"robot", {{"clock", "realtime"}}}});
  s.link.send("STATUS 1 1.15 1.55 0.02 0 0\n");
  REQUIRE(is_cmd_for(s.link.line(5s), "1"));
  s.link.send("STATUS 1e300 1.15 1.55 0.02 0 0\n");
  const auto err = s.link.line(5s);
  REQUIRE(err);
  CHECK(err->rfind("ERR t_jump ", 0) == 0);
  CHECK(s.link.line(5s) == std::optional<std::string>("STOP bad_status"));
  // The corrupt t was not taken as the newest: the robot's next STATUS is served.
  s.link.send("STATUS 1.2 1.15 1.55 0.02 0 0\n");
  CHECK(is_cmd_for(s.link.line(5s), "1.2"));
  // A burst that waited in a buffer (t ahead of the wall time by less than 1 s) is not a jump.
  s.link.send("STATUS 1.5 1.15 1.55 0.02 0 0\nSTATUS 1.8 1.15 1.55 0.02 0 0\n");
  std::optional<std::string> l;
  bool answered_18 = false;
  while ((l = s.link.line(2s))) {
    CHECK(l->rfind("ERR", 0) != 0);
    if (is_cmd_for(l, "1.8")) {
      answered_18 = true;
      break;
    }
  }
  CHECK(answered_18);
  // The robot's clock steps 5 s ahead (a time source that resynced, or a bridge
  // that dropped a stall's lines): refused twice, then taken from the third
  // line that agrees, and served from there.
  for (const char* t : {"6.8", "6.9"}) {
    s.link.send(std::string("STATUS ") + t + " 1.15 1.55 0.02 0 0\n");
    const auto e = s.link.line(5s);
    REQUIRE(e);
    CHECK(e->rfind("ERR t_jump ", 0) == 0);
    CHECK(s.link.line(5s) == std::optional<std::string>("STOP bad_status"));
  }
  s.link.send("STATUS 7.0 1.15 1.55 0.02 0 0\n");
  CHECK(is_cmd_for(s.link.line(5s), "7.0"));
  s.link.send("STATUS 7.1 1.15 1.55 0.02 0 0\n");
  CHECK(is_cmd_for(s.link.line(5s), "7.1"));
}

TEST_CASE("Protocol: a STATUS stall gives STOP stale once, within the timeout") {
  // Real-time clock: the timeout runs from the STATUS, whatever the solver does.
  Scripted s(json{{"robot", {{"status_timeout_s", 0.3}, {"clock", "realtime"}}}});
  const auto t0 = Clock::now();  // the timeout runs from the last valid STATUS
  s.link.send("STATUS 1 1.15 1.55 0.02 0 0\n");
  REQUIRE(is_cmd_for(s.link.line(5s), "1"));
  CHECK(s.link.line(2s) == std::optional<std::string>("STOP stale"));
  const double delay = ms_since(t0);
  INFO("STATUS-to-STOP stale delay " << delay << " ms for a 300 ms timeout");
  CHECK(delay >= 290);
  CHECK(delay <= 600);
  CHECK(!s.link.line(1s));  // once only
  s.link.send("STATUS 2 1.15 1.55 0.02 0 0\n");
  CHECK(is_cmd_for(s.link.line(5s), "2"));
}

TEST_CASE("Link: nmpcd reconnects after the bridge goes away and sends nothing unasked") {
  Scripted s;
  s.link.send("STATUS 1 1.15 1.55 0.02 0 0\n");
  REQUIRE(is_cmd_for(s.link.line(5s), "1"));
  // The bridge dies: connection and listening socket gone.
  s.link.close();
  s.bridge.close();
  std::this_thread::sleep_for(500ms);
  Listener again(s.robot_port);
  const auto t0 = Clock::now();
  Conn c = again.accept(10s);
  REQUIRE(c.ok());
  const double reconnect_ms = ms_since(t0);
  INFO("reconnect took " << reconnect_ms << " ms after the bridge came back");
  CHECK(reconnect_ms < 5500);
  CHECK(c.line(2s) == std::optional<std::string>("HELLO nmpcd 1"));
  CHECK(!c.line(300ms));  // no command before a fresh STATUS
  c.send("STATUS 0.1 1.15 1.55 0.02 0 0\n");  // a restarted robot clock is accepted
  CHECK(is_cmd_for(c.line(5s), "0.1"));
}

TEST_CASE("Signals: SIGTERM puts STOP shutdown on the wire and exits 0") {
  Scripted s;
  s.link.send("STATUS 1 1.15 1.55 0.02 0 0\n");
  REQUIRE(is_cmd_for(s.link.line(5s), "1"));
  s.nmpcd->signal(SIGTERM);
  CHECK(s.link.line(5s) == std::optional<std::string>("STOP shutdown"));
  CHECK(s.link.closed(5s));
  CHECK(s.nmpcd->wait(5s) == std::optional<int>(0));
}

TEST_CASE("Control API: a goal set mid-run is reached, bad requests get errors, stop goes out at once") {
  Scripted s;  // lockstep: the quality below is the same on any machine
  Conn api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  sim::Plant plant({}, 1.1508, 1.5571, 0.0195);
  const double dt = 0.25;
  auto tick = [&](int k) {
    const protocol::Cmd c = drive_tick(s.link, plant, k * dt, 30s, dt, "%.2f");
    CHECK(c.v >= -0.3);
    CHECK(c.v <= 0.6);
    CHECK(std::fabs(c.omega) <= 0.7);
  };
  for (int k = 0; k < 40; ++k) tick(k);

  // Malformed, oversized and unknown requests while the robot is driven.
  CHECK(ask(api, "{not json")["ok"] == false);
  CHECK(ask(api, R"({"cmd": "fly"})")["error"].get<std::string>().find("unknown cmd") != std::string::npos);
  CHECK(ask(api, R"({"cmd": "set_task", "task": {"type": "point", "goal": [1, 2]}})")["error"]
            .get<std::string>()
            .find("task.goal") != std::string::npos);
  CHECK(ask(api, std::string(100000, 'x'))["error"].get<std::string>().find("longer") != std::string::npos);
  for (int k = 40; k < 60; ++k) tick(k);

  // New goal mid-run.
  const json r = ask(api, R"({"cmd": "set_task", "task": {"type": "point", "goal": [2.0, 0.0, 1.0]}})");
  REQUIRE(r["ok"] == true);
  for (int k = 60; k < 540; ++k) tick(k);  // 120 s, the point-stabilization run length
  const sim::PlantState f = plant.truth();
  INFO("final pose " << f.x << ", " << f.y << ", " << f.theta);
  CHECK(std::hypot(f.x - 2.0, f.y) <= 0.005);
  CHECK(std::fabs(wrap_angle(f.theta - 1.0)) <= 0.01);

  const json st = api_state(api);
  CHECK(st["ok"] == true);
  CHECK(st["task"]["goal"][0] == 2.0);
  CHECK(st["plan"].size() == 21);
  CHECK(st["status"] == "solved");

  // Operator stop: STOP operator goes out at once, with no STATUS waiting (so
  // without a t), then every STATUS is answered with STOP operator <its t> until resume.
  CHECK(ask(api, R"({"cmd": "stop"})")["ok"] == true);
  CHECK(s.link.line(5s) == std::optional<std::string>("STOP operator"));
  s.link.send("STATUS 600.250 2 0 1 0 0\n");
  CHECK(s.link.line(5s) == std::optional<std::string>("STOP operator 600.250"));
  // No tick ran for that STATUS: state's tick fields are still the last
  // tick's (tick_t says when), while the controller's clock moved on.
  const json stopped = api_state(api);
  CHECK(stopped["operator_stop"] == true);
  CHECK(stopped["controller_t"].get<double>() == Approx(600.25));
  CHECK(stopped["tick_t"].get<double>() == Approx(539 * dt));
  CHECK(stopped["last_sent"] == "STOP operator 600.250");
  CHECK(ask(api, R"({"cmd": "resume"})")["ok"] == true);
  s.link.send("STATUS 601 2 0 1 0 0\n");
  CHECK(is_cmd_for(s.link.line(5s), "601"));
  CHECK(api_state(api)["tick_t"].get<double>() == Approx(601.0));
}

TEST_CASE("Control API token: requests without it are refused, guesses slowed, the operator not") {
  Scripted s(json{{"control", {{"token", "s3cret"}}}});
  Conn api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  api.send(R"({"cmd": "stop"})" "\n");
  const json no = json::parse(*api.line(5s));
  CHECK(no["ok"] == false);
  CHECK(no["error"].get<std::string>().find("token") != std::string::npos);
  // Wrong, a prefix, longer, or not a string: refused alike, each later than the one before.
  double last_ms = 0;
  int k = 1;
  for (const char* bad : {R"("s3creT")", R"("s3cre")", R"("s3cret!")", R"("")", "7"}) {
    ++k;
    const auto t0 = Clock::now();
    api.send(std::string(R"({"cmd": "stop", "token": )") + bad + "}\n");
    INFO("token " << bad);
    const auto r = api.line(5s);
    REQUIRE(r);
    CHECK(json::parse(*r)["ok"] == false);
    const double ms = ms_since(t0);
    CHECK(ms >= 1e3 * ControlServer::refusal_delay_s(k) * 0.95);  // a lower bound: a slow machine only adds
    last_ms = ms;
  }
  INFO("last refused reply after " << last_ms << " ms");
  // While a guess waits (2 s now), the operator's stop on its own connection acts at once.
  Conn op = Conn::connect(s.control_port, 5s);
  REQUIRE(op.ok());
  api.send(R"({"cmd": "stop", "token": null})" "\n");
  op.send(R"({"cmd": "state", "token": "s3cret"})" "\n");
  const json st = json::parse(op.line(5s).value_or("{}"));
  CHECK(st["ok"] == true);
  CHECK(st["operator_stop"] == false);  // none of the refused stops acted
  CHECK_FALSE(api.line(0ms));            // the guess is still waiting for its answer
  CHECK(api.line(5s));
  // The 8th refusal on one connection closes it.
  api.send(R"({"cmd": "state", "token": "x"})" "\n");
  CHECK(api.line(5s));
  CHECK_FALSE(api.line(3s));  // closed, nothing more
  op.send(R"({"cmd": "stop", "token": "s3cret"})" "\n");
  CHECK(json::parse(op.line(5s).value_or("{}"))["ok"] == true);
}

TEST_CASE("nmpcd --check-config names a bad key, --help and --version work") {
  TempDir dir;
  const std::string bad = write_config(dir.path, "bad.json", "ps-obst", 7272, 7373, {{"horizon", {{"stepz", 5}}}});
  {
    Process p({binary("nmpcd"), "--check-config", bad}, dir.path + "/bad.log");
    CHECK(p.wait(10s) == std::optional<int>(1));
    const std::string log = slurp(dir.path + "/bad.log");
    CHECK(log.find("bad.json: horizon.stepz: unknown key") != std::string::npos);
  }
  // (a free control port: --check-config binds it, as a start would)
  const std::string good = write_config(dir.path, "good.json", "ps-obst", 7272, free_port());
  Process ok({binary("nmpcd"), "--check-config", good}, dir.path + "/good.log");
  CHECK(ok.wait(10s) == std::optional<int>(0));
  // Timing keys that cannot run together: both named.
  const std::string slow = write_config(dir.path, "slow.json", "ps-obst", 7272, 7373, {{"solver", {{"budget_s", 5}}}});
  {
    Process p({binary("nmpcd"), "--check-config", slow}, dir.path + "/slow.log");
    CHECK(p.wait(10s) == std::optional<int>(1));
    const std::string log = slurp(dir.path + "/slow.log");
    CHECK(log.find("solver.budget_s (5) must be < robot.reply_deadline_s (0.2)") != std::string::npos);
  }
  // An Ipopt option that makes every solve fail is caught by the test solve
  // (Ipopt's linear_solver can only be chosen beside MUMPS: with nmpc it is ours).
  const std::string ma57 = write_config(
      dir.path, "ma57.json", "ps-obst", 7272, 7373,
      {{"solver", {{"linear_solver", "mumps"}, {"ipopt", {{"linear_solver", "ma57"}}}}}});
  {
    Process p({binary("nmpcd"), "--check-config", ma57}, dir.path + "/ma57.log");
    CHECK(p.wait(30s) == std::optional<int>(1));
    const std::string log = slurp(dir.path + "/ma57.log");
    CHECK(log.find("one test solve failed") != std::string::npos);
    CHECK(log.find("MA57 not available") != std::string::npos);  // Ipopt's own words
  }
  Process v({binary("nmpcd"), "--version"}, dir.path + "/v.log");
  CHECK(v.wait(10s) == std::optional<int>(0));
  // The versions of the build, not a literal: pkg-config's Ipopt version
  // (tests/CMakeLists.txt) is that of the library nmpcd was built against.
  const std::string version = slurp(dir.path + "/v.log");
  INFO("nmpcd --version printed: " << version);
  REQUIRE(std::string(NMPC_TEST_IPOPT_VERSION).size() >= 3);
  CHECK(version.find("Ipopt " NMPC_TEST_IPOPT_VERSION) != std::string::npos);
  CHECK(version.find("nmpcd " NMPC_TEST_PROJECT_VERSION) != std::string::npos);
}

TEST_CASE("Fake robot: moving obstacles are fed to nmpcd as a sensor would, and the clearance it reports is the true one") {
  TempDir dir;
  const int rp = free_port(), cp = free_port();
  // Lockstep ps-mocap with one obstacle crossing ahead at 0.2 m/s and a
  // walker that turns every 2 s (nobody tells nmpcd).
  const json patch = {{"sim", {{"obstacles", {{{"x", 2.5}, {"y", 2.5}, {"r", 0.3}, {"vx", 0.0}, {"vy", -0.2}},
                                              {{"x", 6.0}, {"y", 0.0}, {"r", 0.2}, {"vx", 0.3}, {"walker", {{"turn_every_s", 2.0}}}}}},
                               {"feed", {{"noise_m", 0.002}}}}}};
  const std::string cfg = write_config(dir.path, "ps-mocap.json", "ps-mocap", rp, cp, patch);
  FakeRobotRun run(dir.path, cfg, {"--duration", "10", "--trajectory-csv", dir.path + "/truth.csv", "--summary-json",
                                   dir.path + "/summary.json"});
  REQUIRE(run.robot.wait(120s) == std::optional<int>(0));
  const json s = json::parse(slurp(dir.path + "/summary.json"));
  INFO(s.dump());
  CHECK(s["ticks"] == 40);
  // A set before every STATUS but the first, none refused.
  CHECK(s["obstacle_sets"].get<int>() >= 38);
  CHECK(s["obstacle_sets_refused"] == 0);
  CHECK(s["walker_turns"].get<int>() >= 4);  // at 2, 4, 6, 8 s (and 10)
  // nmpcd has the newest set: the crossing obstacle with its velocity, stamped.
  Conn api = Conn::connect(cp, 5s);
  REQUIRE(api.ok());
  const json st = api_state(api);
  REQUIRE(st["obstacles"].size() == 2);
  CHECK(st["obstacles"][0]["id"] == 0);
  CHECK(st["obstacles"][0]["vy"] == -0.2);
  CHECK(st["world_generation"].get<int>() >= 38);
  // The reported clearance is against the crossing obstacle's TRUE position
  // (and the walker's): at the ticks of truth.csv it is at least that
  // (between ticks it can only be smaller), by at most what robot and
  // obstacles move in one interval.
  double at_ticks = 1e9;
  for (const auto& row : read_csv(dir.path + "/truth.csv")) {
    const double t = std::stod(row[0]), x = std::stod(row[1]), y = std::stod(row[2]);
    at_ticks = std::min(at_ticks, std::hypot(x - 2.5, y - (2.5 - 0.2 * t)) - 0.3);
  }
  const double reported = s["min_clearance_m"];
  INFO("clearance at the ticks against the crossing obstacle " << at_ticks << ", reported " << reported);
  CHECK(reported <= at_ticks + 1e-9);
  CHECK(reported >= std::min(at_ticks, 0.0) - 1.0 * 0.25);
}

TEST_CASE("Fake robot: walkers move as the lockstep crowd moves them, and the tracker's sets reach nmpcd") {
  TempDir dir;
  const int rp = free_port(), cp = free_port();
  // crowd-walker, its walker made independent of the robot (no aimed turns)
  // so that its walk can be replayed here without the robot's path, and a
  // second one walking to a goal.
  const json patch = {{"sim", {{"duration_s", 10}, {"seed", 4},
                               {"walkers", {{{"start", {3.0, -1.5}}, {"speed", 0.5}, {"heading_deg", 90},
                                             {"turn", {{"every_s", {1.0, 2.0}}, {"deg", {45, 135}}}}},
                                            {{"start", {8.0, 1.0}}, {"speed", 0.7}, {"goal", {4.0, 1.0}}}}}}}};
  const std::string cfg = write_config(dir.path, "crowd.json", "crowd-walker", rp, cp, patch);
  FakeRobotRun run(dir.path, cfg, {"--trajectory-csv", dir.path + "/truth.csv", "--summary-json",
                                   dir.path + "/summary.json", "--walkers-csv", dir.path + "/walkers.csv"});
  REQUIRE(run.robot.wait(120s) == std::optional<int>(0));
  const json s = json::parse(slurp(dir.path + "/summary.json"));
  INFO(s.dump());
  CHECK(s["ticks"] == 40);
  CHECK(s["walkers"] == 2);
  CHECK(s["obstacle_sets"].get<int>() >= 38);
  CHECK(s["obstacle_sets_refused"] == 0);
  CHECK(s["walker_turns"].get<int>() >= 4);
  // nmpcd's newest set: both walkers, ids 0 and 1, r = 0.3 + 0.55, stamped, moving.
  Conn api = Conn::connect(cp, 5s);
  REQUIRE(api.ok());
  const json st = api_state(api);
  INFO(st["obstacles"].dump());
  REQUIRE(st["obstacles"].size() == 2);
  CHECK(st["obstacles"][0]["id"] == 0);
  CHECK(st["obstacles"][1]["id"] == 1);
  CHECK(st["obstacles"][0]["r"].get<double>() == Approx(0.85));
  CHECK(st["obstacles"][0]["kind"] == "person");
  CHECK(std::hypot(st["obstacles"][0]["vx"].get<double>(), st["obstacles"][0]["vy"].get<double>()) ==
        Approx(0.5).margin(0.15));
  // The same walk as the lockstep crowd's from the same seed.
  const config::Config c = config::load_file(cfg);
  sim::Crowd replay(sim::walker_specs(c.sim.walkers), c.sim.seed);
  double worst = 0.0;
  int rows = 0;
  for (const auto& row : read_csv(dir.path + "/walkers.csv")) {
    const double t = std::stod(row[0]);
    replay.advance_to(t, 1e3, 1e3);
    const sim::WalkerState& w = replay.state(static_cast<std::size_t>(std::stol(row[1])));
    worst = std::max(worst, std::hypot(w.x - std::stod(row[2]), w.y - std::stod(row[3])));
    ++rows;
  }
  CHECK(rows == 2 * 40);
  CHECK(worst < 2e-3);  // a turn can fall one 1 ms step apart in rounding
  CHECK(replay.state(1).at_goal);  // 4 m at 0.7 m/s within 10 s
}
