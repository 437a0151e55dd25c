// What a new user hits in the first hour beside a robot, and the reload races
// of issue 31: the real nmpcd against a scripted bridge over loopback TCP.
#include <catch2/catch.hpp>

#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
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

// Polls until pred holds (at most 10 s).
template <class Pred>
bool eventually(Pred pred) {
  for (int i = 0; i < 400; ++i) {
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
    const std::string cfg = config("c.json", {{"telemetry", {{"csv", dir.path}}}}, busy);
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
