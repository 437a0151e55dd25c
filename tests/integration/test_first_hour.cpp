// What a new user hits in the first hour beside a robot, and the reload races
// of issue 31: the real nmpcd against a scripted bridge over loopback TCP.
#include <catch2/catch.hpp>

#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <string>
#include <thread>

#include "protocol/robot_link.hpp"
#include "tests/integration/scripted.hpp"

using namespace nmpc;
using namespace nmpc::it;
using namespace std::chrono_literals;

namespace {

std::size_t count(const std::string& text, const std::string& what) {
  std::size_t n = 0;
  for (std::size_t at = text.find(what); at != std::string::npos; at = text.find(what, at + what.size())) ++n;
  return n;
}

// Polls until pred holds (at most 20 s; 120 s under a sanitizer, where a long solve takes ~10 x).
#ifdef NMPC_SANITIZED
constexpr int kPolls = 4800;
#else
constexpr int kPolls = 800;
#endif
template <class Pred>
bool eventually(Pred pred) {
  for (int i = 0; i < kPolls; ++i) {
    if (pred()) return true;
    std::this_thread::sleep_for(25ms);
  }
  return pred();
}

}  // namespace

TEST_CASE("Goal inside an obstacle: one warning per change of verdict, not one per set_obstacles") {
  // ps-mocap: a point goal at (1, 3); a sensor streams the obstacle over it, with jitter.
  Scripted s(json::object(), "ps-mocap");
  Conn api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  const json st0 = api_state(api);
  const double gx = st0["task"]["goal"][0], gy = st0["task"]["goal"][1];
  auto set = [&](double x, double y, int id) {
    json o = {{"x", x}, {"y", y}, {"r", 0.5}};
    if (id >= 0) o["id"] = id;
    const json reply = ask(api, json({{"cmd", "set_obstacles"}, {"obstacles", {o}}}).dump());
    REQUIRE(reply["ok"] == true);
  };
  const std::string warning = "lies inside the obstacle";
  for (int k = 0; k < 10; ++k) set(gx + 0.01 * (k % 3), gy - 0.01 * (k % 2), -1);  // ten ticks of one obstacle
  CHECK(count(s.log(), warning) == 1);
  for (int k = 0; k < 5; ++k) set(gx + 3.0, gy, -1);  // moved away: the goal is clear
  CHECK(count(s.log(), "is no longer inside an obstacle") == 1);
  CHECK(count(s.log(), warning) == 1);
  for (int k = 0; k < 5; ++k) set(gx, gy + 0.01 * k, 7);  // another obstacle (a track) over the goal
  for (int k = 0; k < 5; ++k) set(gx, gy + 0.01 * k, 8);  // and another track
  CHECK(count(s.log(), warning) == 3);
  CHECK(count(s.log(), "(id 7)") == 1);
  CHECK(count(s.log(), "(id 8)") == 1);
}

TEST_CASE("nmpcd --check-config fails wherever a start would: folders written, the control port") {
  TempDir dir;
  auto config = [&](const std::string& name, const json& patch, int control_port) {
    return write_config(dir.path, name, "ps-mocap", free_port(), control_port, patch);
  };
  auto run = [&](const std::string& mode, const std::string& cfg, const std::string& log) {
    Process p({binary("nmpcd"), mode, cfg}, dir.path + "/" + log);
    const auto rc = p.wait(30s);
    REQUIRE(rc);
    return std::make_pair(*rc, slurp(dir.path + "/" + log));
  };
  SECTION("a folder that cannot be created (its parent is missing): both say so, naming key and command") {
    const std::string csv = dir.path + "/no/such/telemetry.csv";
    const std::string cfg = config("c.json", {{"telemetry", {{"csv", csv}}}}, free_port());
    for (const char* mode : {"--check-config", "--config"}) {
      const auto [rc, log] = run(mode, cfg, std::string(mode + 2) + ".log");
      INFO(mode << ": " << log);
      CHECK(rc == 1);
      CHECK(log.find("telemetry.csv " + csv + ": folder " + dir.path + "/no/such does not exist") != std::string::npos);
      CHECK(log.find("sudo install -d -o ") != std::string::npos);
    }
  }
  SECTION("a folder whose parent exists: --check-config passes without creating it, a start creates it and runs") {
    const std::string folder = dir.path + "/state";
    const int robot_port = free_port(), control_port = free_port();
    const std::string cfg = write_config(dir.path, "c.json", "ps-mocap", robot_port, control_port,
                                         {{"telemetry", {{"csv", folder + "/telemetry.csv"}}},
                                          {"state_file", folder + "/state.json"}});
    const auto [rc, log] = run("--check-config", cfg, "check.log");
    INFO(log);
    CHECK(rc == 0);
    CHECK(log.find("folder " + folder + " (for telemetry.csv) is created at start") != std::string::npos);
    CHECK(::access(folder.c_str(), F_OK) != 0);
    Listener bridge(robot_port);
    Process nmpcd({binary("nmpcd"), "--config", cfg}, dir.path + "/start.log");
    Conn link = bridge.accept(10s);
    INFO(slurp(dir.path + "/start.log"));
    REQUIRE(link.ok());
    CHECK(link.line(5s) == std::optional<std::string>("HELLO nmpcd 1"));
    CHECK(::access((folder + "/telemetry.csv").c_str(), F_OK) == 0);
    CHECK(nmpcd.running());
  }
  SECTION("a written path that is a folder, and a control port in use") {
    const int busy = free_port();
    Listener other(busy);  // someone else listens on the control port
    const std::string cfg =
        config("c.json", {{"telemetry", {{"csv", dir.path}}}, {"state_file", dir.path + "/state.json"}}, busy);
    for (const char* mode : {"--check-config", "--config"}) {
      const auto [rc, log] = run(mode, cfg, std::string(mode + 2) + ".log");
      INFO(mode << ": " << log);
      CHECK(rc == 1);
      CHECK(log.find("telemetry.csv " + dir.path + ": is a folder, not a file") != std::string::npos);
      CHECK(log.find("control.host:control.port 127.0.0.1:" + std::to_string(busy) + ": cannot be bound") !=
            std::string::npos);
    }
  }
}

namespace {

// A cold solve of N = 160 with 30 obstacles on MUMPS: about 0.5 s here, run on
// past the 0.2 s reply deadline (first_budget_s 30): a window in which the
// I/O thread serves the control API, signals and the link while the worker is busy.
json long_first_solve() {
  json obs = json::array();
  for (int j = 0; j < 30; ++j) obs.push_back({{"x", 5.0 + 0.5 * (j % 6)}, {"y", 2.0 + 0.5 * (j / 6)}, {"r", 0.1}});
  return {{"robot", {{"clock", "realtime"}, {"reply_deadline_s", 0.2}, {"status_timeout_s", 30.0}}},
          {"horizon", {{"steps", 160}}},
          {"solver", {{"max_iter", 3000}, {"first_budget_s", 30.0}, {"linear_solver", "mumps"}}},
          {"obstacles", obs}};
}

// SIGHUP, and waits until nmpcd's log says it read the file (reload() ran: the
// worker takes the new controller over between two solves).
void sighup_and_wait_read(Scripted& s, std::size_t reads_before) {
  s.nmpcd->signal(SIGHUP);
  REQUIRE(eventually([&] { return count(s.log(), "reload: " + s.cfg + " read") > reads_before; }));
}

}  // namespace

TEST_CASE("SIGHUP reload: a set_task while the reload waits for the worker is not undone by it, nor by the next") {
  Scripted s(long_first_solve());
  Conn api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  const json goal_a = api_state(api)["task"]["goal"];  // the file's task: (3.8, -2.1)
  s.link.send("STATUS 1 0 0 0 0 0\n");                  // a long cold solve starts
  REQUIRE(s.link.line(5s));                             // answered at the deadline; the solve runs on
  sighup_and_wait_read(s, 0);                           // the file (unchanged) read; waiting for the worker
  const json set = ask(api, R"({"cmd": "set_task", "task": {"type": "point", "goal": [-3.0, 2.0, 0.0]}})");
  REQUIRE(set["ok"] == true);
  json st = api_state(api);
  INFO("the set_task came while the reload waited: " << st["reloads"]);
  REQUIRE(st["reloads"] == 0);
  REQUIRE(eventually([&] { return api_state(api)["reloads"] == 1; }));
  sighup_and_wait_read(s, 1);  // a second reload, the task still unchanged in the file
  REQUIRE(eventually([&] { return api_state(api)["reloads"] == 2; }));
  // The controller plans for the task state shows: the plan ends at C, not at the file's A.
  s.link.send("STATUS 1.25 0 0 0 0 0\n");
  REQUIRE(s.link.line(5s));
  REQUIRE(eventually([&] {
    const json j = api_state(api);
    return j["solving"] == false && !j["plan"].empty() && j["plan_t"] > 1.0;
  }));
  st = api_state(api);
  INFO(st["plan"].back().dump());
  CHECK(st["task"]["goal"][0] == -3.0);
  const double ex = st["plan"].back()[0], ey = st["plan"].back()[1];
  CHECK(std::hypot(ex + 3.0, ey - 2.0) < 0.5);
  CHECK(std::hypot(ex - goal_a[0].get<double>(), ey - goal_a[1].get<double>()) > 3.0);
}

TEST_CASE("SIGHUP reload: the file's obstacles are applied though the set was stamped meanwhile, under a generation of their own") {
  Scripted s(long_first_solve());
  Conn api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  s.link.send("STATUS 1 0 0 0 0 0\n");  // a long cold solve starts
  REQUIRE(s.link.line(5s));             // answered at the deadline; the solve runs on
  // A sensor's moving obstacle without t: stamped by the next STATUS.
  const json set = ask(api, R"({"cmd": "set_obstacles", "obstacles": [{"x": -5, "y": -5, "r": 0.3, "vx": 0.1, "vy": 0}]})");
  REQUIRE(set["ok"] == true);
  // The file gets two other obstacles and is reloaded.
  json patch = long_first_solve();
  patch["obstacles"] = {{{"x", 6.0}, {"y", -3.0}, {"r", 0.2}}, {{"x", 7.0}, {"y", -3.0}, {"r", 0.2}}};
  write_config(s.dir.path, "nmpcd.json", "ps-mocap", s.robot_port, s.control_port, patch);
  sighup_and_wait_read(s, 0);
  s.link.send("STATUS 1.25 0 0 0 0 0\n");  // stamps the sensor's set (the world re-published)
  REQUIRE(s.link.line(5s));
  REQUIRE(api_state(api)["reloads"] == 0);  // all of it while the reload waited for the worker
  REQUIRE(eventually([&] { return api_state(api)["reloads"] == 1; }));
  const json st = api_state(api);
  INFO(st["obstacles"].dump() << "\n" << s.log());
  REQUIRE(st["obstacles"].size() == 2);
  CHECK(st["obstacles"][0]["x"] == 6.0);
  CHECK(st["world_generation"] > set["world_generation"]);
}

TEST_CASE("SIGHUP reload: a set_obstacles while the reload waits is newer than the file's, and never shares its generation") {
  Scripted s(long_first_solve());
  Conn api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  s.link.send("STATUS 1 0 0 0 0 0\n");
  REQUIRE(s.link.line(5s));
  json patch = long_first_solve();
  patch["obstacles"] = {{{"x", 6.0}, {"y", -3.0}, {"r", 0.2}}};
  write_config(s.dir.path, "nmpcd.json", "ps-mocap", s.robot_port, s.control_port, patch);
  sighup_and_wait_read(s, 0);
  const json set = ask(api, R"({"cmd": "set_obstacles", "obstacles": [{"x": -5, "y": -5, "r": 0.3}]})");
  REQUIRE(set["ok"] == true);
  REQUIRE(api_state(api)["reloads"] == 0);
  REQUIRE(eventually([&] { return api_state(api)["reloads"] == 1; }));
  const json st = api_state(api);
  INFO(s.log());
  REQUIRE(st["obstacles"].size() == 1);
  CHECK(st["obstacles"][0]["x"] == -5.0);  // the API's set, the newer
  CHECK(st["world_generation"] == set["world_generation"]);
  // The generation the reload's world was built with (its log line) is not the API set's.
  const std::string log = s.log();
  const auto at = log.find("(its obstacles: world ");
  REQUIRE(at != std::string::npos);
  const long reload_generation = std::stol(log.substr(at + std::strlen("(its obstacles: world ")));
  CHECK(reload_generation != set["world_generation"].get<long>());
  CHECK(log.find("a set_obstacles during the reload is newer than the file's") != std::string::npos);
}

TEST_CASE("Telemetry and state count only what went out: a reply due after its connection closed is not_sent") {
  TempDir csv_dir;
  json patch = long_first_solve();
  patch["telemetry"] = {{"csv", csv_dir.path + "/t.csv"}};
  Scripted s(patch);
  Conn api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  s.link.send("STATUS 1 0 0 0 0 0\n");  // its answer is due at the 0.2 s deadline
  s.link.close();                       // the bridge goes away before it
  REQUIRE(eventually([&] { return read_csv(csv_dir.path + "/t.csv").size() >= 1; }));
  const auto rows = read_csv(csv_dir.path + "/t.csv");
  REQUIRE(rows[0].size() > 16);
  CHECK(rows[0][16] == "not_sent");  // the `sent` column
  const json st = api_state(api);
  INFO(st.dump());
  CHECK(st["last_sent"] == "none");
  CHECK(st["ticks"] == 0);
  CHECK(st["late_replies"] == 0);
  CHECK(st["brakes"] == 0);
  CHECK(st["fallbacks"] == 0);
}

TEST_CASE("SIGHUP reload: the file's obstacles are applied though a link outage re-stamped the moving set meanwhile") {
  // A longer cold solve (N = 320): the window holds the reply deadline, a reconnect (0.2 s backoff)
  // and the new connection's first STATUS.
  json cfg = long_first_solve();
  cfg["horizon"]["steps"] = 320;
  Scripted s(cfg);
  Conn api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  s.link.send("STATUS 1 0 0 0 0 0\n");  // a long cold solve starts
  REQUIRE(s.link.line(5s));             // answered at the deadline; the solve runs on
  const json set = ask(api, R"({"cmd": "set_obstacles", "obstacles": [{"x": -5, "y": -5, "r": 0.3, "vx": 0.1, "vy": 0}]})");
  REQUIRE(set["ok"] == true);
  json patch = cfg;
  patch["obstacles"] = {{{"x", 6.0}, {"y", -3.0}, {"r", 0.2}}, {{"x", 7.0}, {"y", -3.0}, {"r", 0.2}}};
  write_config(s.dir.path, "nmpcd.json", "ps-mocap", s.robot_port, s.control_port, patch);
  sighup_and_wait_read(s, 0);
  // The link drops and comes back: the moving set is re-stamped by the outage (a new world).
  s.link.close();
  s.link = s.bridge.accept(10s);
  REQUIRE(s.link.ok());
  REQUIRE(s.link.line(5s) == std::optional<std::string>("HELLO nmpcd 1"));
  s.link.send("STATUS 1.25 0 0 0 0 0\n");
  REQUIRE(eventually([&] { return count(s.log(), "moving obstacles advanced by") == 1; }));
  REQUIRE(api_state(api)["reloads"] == 0);  // all of it while the reload waited for the worker
  REQUIRE(eventually([&] { return api_state(api)["reloads"] == 1; }));
  const json st = api_state(api);
  INFO(st["obstacles"].dump() << "\n" << s.log());
  REQUIRE(st["obstacles"].size() == 2);
  CHECK(st["obstacles"][0]["x"] == 6.0);
  CHECK(st["world_generation"] > set["world_generation"].get<long>() + 1);  // newer than the re-stamped set
}

TEST_CASE("Yield on the wire: a person walking at a robot that holds its goal gets an arc away through the check, counted as a yield and not as a brake") {
  // ps-mocap's perfect drive (lockstep), the robot at its goal (3, 0) and
  // holding; a person (r 0.85: 0.3 m + the robot's 0.55) walks at it along -x
  // at 0.5 m/s, reported every tick with its stamp, and on through.
  TempDir csv_dir;
  Scripted s(json{{"task", {{"type", "point"}, {"goal", {3.0, 0.0, 0.0}}, {"tolerance", {0.005, 0.01}}}},
                  {"telemetry", {{"csv", csv_dir.path + "/t.csv"}}}});
  Conn api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  sim::Plant plant({}, 3.0, 0.0, 0.0);
  double t = 10.0, least_moving = 1e9;
  int contacts_begun_moving = 0;
  bool inside = false;
  for (int k = 0; k < 100; ++k, t += 0.25) {
    // Where it was at the newest STATUS (a stamp may not be later than that).
    const double px = 9.0 - 0.5 * (t - 0.25 - 10.0), py = 0.05;
    if (k > 0) {
      char set[256];
      std::snprintf(set, sizeof set,
                    R"({"cmd": "set_obstacles", "obstacles": [{"id": 1, "x": %.4f, "y": %.4f, "r": 0.85, "vx": -0.5, "vy": 0, "t": %.3f, "kind": "person"}]})",
                    px, py, t - 0.25);
      REQUIRE(ask(api, set)["ok"] == true);
    }
    drive_tick(s.link, plant, t, 10s);
    const sim::PlantState& p = plant.truth();
    const double gap = std::hypot(p.x - (9.0 - 0.5 * p.t), p.y - py) - 0.85;  // plant time 0 is t = 10
    const bool now = gap < 0.0;
    if (std::fabs(p.v) > 0.05) least_moving = std::min(least_moving, gap);
    contacts_begun_moving += now && !inside && std::fabs(p.v) > 0.05;
    inside = now;
  }
  REQUIRE(eventually([&] { return read_csv(csv_dir.path + "/t.csv").size() >= 100; }));
  const auto rows = read_csv(csv_dir.path + "/t.csv");
  int yield_rows = 0, moving_yields = 0, brake_rows = 0;
  for (const auto& r : rows) {
    REQUIRE(r.size() > 17);
    if (r[16] == "yield") {
      ++yield_rows;
      moving_yields += std::stod(r[14]) != 0.0 || std::stod(r[15]) != 0.0;
    }
    brake_rows += r[17] == "braking" && r[16] != "yield";
  }
  const json st = api_state(api);
  INFO(st.dump() << "\n" << s.log());
  CHECK(yield_rows > 0);                  // it got out of the way
  CHECK(moving_yields == yield_rows);     // each a motion, not a stop
  CHECK(st["yields"] == yield_rows);      // counted as yields ...
  CHECK(st["brakes"] == brake_rows);      // ... and not as brakes
  CHECK(contacts_begun_moving == 0);      // passive safety on the wire
}

TEST_CASE("Outage: a standing person sent while the link is down is stamped where the controller clock goes on, not ahead of it") {
  // Real time. A set without t is stamped at its arrival on the controller
  // clock (the newest STATUS + the wall time since). During an outage that is
  // ahead of where the clock goes on at the reconnect (one dt after the last
  // STATUS): a standing person's reach (its bounds) would not grow until then,
  // so the robot could drive at it. The stamps move back by the time skipped.
  Scripted s(json{{"robot", {{"clock", "realtime"}, {"status_timeout_s", 30.0}}}});
  Conn api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  s.link.send("STATUS 10 0 0 0 0 0\n");
  REQUIRE(s.link.line(5s));
  s.link.close();  // the bridge goes away
  std::this_thread::sleep_for(1500ms);
  REQUIRE(ask(api, R"({"cmd": "set_obstacles", "obstacles": [{"x": 3.4, "y": 0.9, "r": 0.3, "kind": "person"}]})")["ok"] == true);
  const auto set_at = std::chrono::steady_clock::now();
  std::this_thread::sleep_for(1000ms);
  s.link = s.bridge.accept(10s);
  REQUIRE(s.link.ok());
  REQUIRE(s.link.line(5s) == std::optional<std::string>("HELLO nmpcd 1"));
  s.link.send("STATUS 500 0 0 0 0 0\n");  // the robot's clock restarted meanwhile: a new connection
  REQUIRE(s.link.line(5s));
  const double since_set = std::chrono::duration<double>(std::chrono::steady_clock::now() - set_at).count();
  const json st = api_state(api);
  INFO(st.dump());
  REQUIRE(st["obstacles"].size() == 1);
  const double t = st["obstacles"][0]["t"].get<double>(), now = st["controller_t"].get<double>();
  CHECK(t <= now + 1e-6);                  // not ahead of the clock: its reach grows from now on
  CHECK(t == Approx(now - since_set).margin(0.1));  // seen when it was sent
}
