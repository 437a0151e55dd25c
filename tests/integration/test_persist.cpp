// The state file: an operator stop, and a task set over the control API,
// survive a crash (kill -9) and a restart of the real nmpcd.
#include <catch2/catch.hpp>

#include <signal.h>

#include <fstream>
#include <thread>

#include "tests/integration/scripted.hpp"

using namespace nmpc;
using namespace nmpc::it;

namespace {

const json kStateFile = {{"state_file", "state.json"}};  // beside the config

}  // namespace

TEST_CASE("State file: an operator stop survives kill -9 and a restart, until resume") {
  Scripted s(kStateFile);
  Conn api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  s.link.send("STATUS 1 1.1508 1.5571 0.0195 0 0\n");
  REQUIRE(is_cmd_for(s.link.line(30s), "1"));
  CHECK(ask(api, R"({"cmd": "stop"})")["ok"] == true);
  CHECK(s.link.line(5s) == std::optional<std::string>("STOP operator"));
  const json saved = json::parse(slurp(s.dir.path + "/state.json"));
  CHECK(saved["operator_stop"] == true);

  s.crash_and_restart();
  s.link.send("STATUS 2 1.1508 1.5571 0.0195 0 0\n");
  CHECK(s.link.line(30s) == std::optional<std::string>("STOP operator 2"));
  api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  const json st = api_state(api);
  CHECK(st["operator_stop"] == true);
  CHECK(st["state_file"] == s.dir.path + "/state.json");
  CHECK(st["state_file_error"].is_null());
  // ps-mocap tells the controller nothing of the drive: state says so, naming the keys.
  CHECK(st["drive_model_warning"].get<std::string>().find("limits.accel_v_mps2, limits.accel_omega_radps2, "
                                                          "robot.dead_time_s not set") != std::string::npos);
  CHECK(s.log().find("operator stop restored") == std::string::npos);  // the first run had none to restore
  CHECK(slurp(s.dir.path + "/nmpcd-2.log").find("operator stop restored") != std::string::npos);

  // resume clears it, for this run and the next.
  CHECK(ask(api, R"({"cmd": "resume"})")["ok"] == true);
  s.link.send("STATUS 3 1.1508 1.5571 0.0195 0 0\n");
  CHECK(is_cmd_for(s.link.line(30s), "3"));
  s.crash_and_restart();
  s.link.send("STATUS 4 1.1508 1.5571 0.0195 0 0\n");
  CHECK(is_cmd_for(s.link.line(30s), "4"));
}

TEST_CASE("State file: a task set over the control API survives a restart, and the config's new task wins over it") {
  // With the drive told (as config/seekur-jr.json does), no drive-model warning.
  json drive = kStateFile;
  drive["limits"] = {{"accel_v_mps2", 0.5}, {"accel_omega_radps2", 2.0}};
  drive["robot"] = {{"dead_time_s", 0.1}};
  Scripted s(drive);
  Conn api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  REQUIRE(ask(api, R"({"cmd": "set_task", "task": {"type": "point", "goal": [2.0, 0.5, 1.0]}})")["ok"] == true);
  s.crash_and_restart();
  api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  const json st = api_state(api);
  CHECK(st["task"]["goal"] == json::array({2.0, 0.5, 1.0}));
  CHECK(st["drive_model_warning"].is_null());

  // The config file's task changed while nmpcd was down: the file's task runs.
  json patch = drive;
  patch["task"] = {{"type", "point"}, {"goal", {3.0, 1.0, 0.0}}};
  write_config(s.dir.path, "nmpcd.json", "ps-mocap", s.robot_port, s.control_port, patch);
  s.crash_and_restart();
  api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  CHECK(api_state(api)["task"]["goal"] == json::array({3.0, 1.0, 0.0}));
}

TEST_CASE("State file: a corrupt one is a clear error naming the file, at start and in --check-config") {
  TempDir dir;
  const int rp = free_port(), cp = free_port();
  const std::string cfg = write_config(dir.path, "nmpcd.json", "ps-mocap", rp, cp, kStateFile);
  const std::string state = dir.path + "/state.json";
  for (const char* bad : {"{\"version\": 1, \"operator_st", "[1, 2]",
                          R"({"version": 1, "operator_stop": true, "task": {"type": "point", "goal": [1, 2]}})"}) {
    INFO(bad);
    std::ofstream(state) << bad;
    for (const char* mode : {"--config", "--check-config"}) {
      INFO(mode);
      const std::string log = dir.path + "/nmpcd.log";
      Process p({binary("nmpcd"), mode, cfg}, log);
      CHECK(p.wait(30s) == std::optional<int>(1));
      const std::string out = slurp(log);
      CHECK(out.find("state file " + state) != std::string::npos);
      CHECK(out.find("remove it") != std::string::npos);
    }
  }
}
