// A drive that does not move as commanded, on the wire: the real nmpcd against
// the real fake robot (lockstep), whose plant stops dead against a block that
// nobody told nmpcd about (sim.blocks: ps-obst's three obstacles, gone from
// the config), read back from the control API's `state`, the telemetry and
// the fake robot's own record of the commands it was given.
#include <catch2/catch.hpp>

#include <signal.h>

#include <cmath>
#include <fstream>
#include <functional>
#include <map>
#include <sstream>
#include <string>
#include <thread>

#include "tests/integration/scripted.hpp"

using namespace nmpc;
using namespace nmpc::it;
using namespace std::chrono_literals;

namespace {

// ps-obst on the lagged plant with pose noise, the controller told the drive
// (as tests/test_lag.cpp matches it).
json lagged_patch(const std::string& dir) {
  return {{"sim", {{"plant", "lagged"}, {"seed", 3}}},
          {"robot", {{"dead_time_s", 0.2}}},
          {"limits", {{"accel_v_mps2", 0.3}, {"accel_omega_radps2", 100.0 * 3.14159265358979323846 / 180.0}}},
          {"model", {{"type", "actuated"}, {"tau_v_s", 0.3}, {"tau_omega_s", 0.2}}},
          {"estimator", {{"type", "ekf"}, {"pose_sigma_m", 0.005}, {"heading_sigma_rad", 0.005}, {"velocity_sigma", {0.01, 0.01}}}},
          {"clearance", {{"margin_m", 0.04}}},
          {"task", {{"tolerance", {0.005, 0.01}}}},
          {"telemetry", {{"csv", dir + "/telemetry.csv"}}}};
}

std::size_t count(const std::string& s, const std::string& what) {
  std::size_t n = 0;
  for (std::size_t at = s.find(what); at != std::string::npos; at = s.find(what, at + 1)) ++n;
  return n;
}

// Telemetry's columns by name.
struct Telemetry {
  explicit Telemetry(const std::string& path) : rows(read_csv(path)) {
    std::ifstream in(path);
    std::string header;
    std::getline(in, header);
    std::stringstream ss(header);
    std::string c;
    for (int i = 0; std::getline(ss, c, ','); ++i) col[c] = i;
  }
  double at(std::size_t row, const std::string& name) const { return std::stod(rows[row][col.at(name)]); }
  std::vector<std::vector<std::string>> rows;
  std::map<std::string, int> col;
};

// ps-obst with its three obstacles gone from the config and put in the plant as blocks.
std::string blocked_config(const std::string& dir, int rp, int cp) {
  json patch = lagged_patch(dir);
  patch["obstacles"] = json::array();
  patch["sim"]["blocks"] = {{{"x", 2.763}, {"y", 0.863}, {"r", 0.5}},
                            {{"x", 4.27}, {"y", -0.862}, {"r", 0.5}},
                            {{"x", 2.744}, {"y", -0.964}, {"r", 0.5}}};
  return write_config(dir, "config.json", "ps-obst", rp, cp, patch);
}

// Polls `state` until pred(state) or the robot's run ended; the last state.
json wait_state(Conn& api, FakeRobotRun& run, const std::function<bool(const json&)>& pred) {
  json st;
  for (auto t0 = Clock::now(); ms_since(t0) < 60e3 && run.robot.running(); std::this_thread::sleep_for(10ms)) {
    st = api_state(api);
    if (pred(st)) break;
  }
  return st;
}

}  // namespace

TEST_CASE("Drive fault: an operator's resume clears it, and pushing into the block again raises it again", "[drive_fault]") {
  TempDir dir;
  const int rp = free_port(), cp = free_port();
  const std::string cfg = blocked_config(dir.path, rp, cp);
  FakeRobotRun run(dir.path, cfg, {"--duration", "30"});
  Conn api = Conn::connect(cp, 10s);
  REQUIRE(api.ok());
  const json first = wait_state(api, run, [](const json& st) { return !st["drive_fault"].is_null(); });
  INFO(first.dump());
  REQUIRE(!first["drive_fault"].is_null());
  REQUIRE(ask(api, R"({"cmd": "resume"})")["ok"] == true);
  CHECK(api_state(api)["drive_fault"].is_null());
  // The task is the same and the block is still there: it drives into it again, and is braked again.
  const json again = wait_state(api, run, [](const json& st) { return st["drive_faults"] == 2; });
  INFO(again.dump());
  CHECK(again["drive_faults"] == 2);
  CHECK(!again["drive_fault"].is_null());
  CHECK(again["drive_fault"]["since"].get<double>() >= first["drive_fault"]["since"].get<double>() + 1.0);
  REQUIRE(run.robot.wait(180s) == std::optional<int>(0));
  const std::string log = slurp(dir.path + "/nmpcd.log");
  INFO(log.substr(0, 6000));
  CHECK(count(log, "drive fault cleared by the operator's resume") == 1);
  CHECK(count(log, "drive fault: the robot does not move as commanded") == 2);
  run.nmpcd.signal(SIGTERM);
  CHECK(run.nmpcd.wait(5s) == std::optional<int>(0));
}

TEST_CASE("Drive fault: against a block nobody told nmpcd of, the robot brakes within 2 s, says so, and a new task "
          "resumes it", "[drive_fault]") {
  TempDir dir;
  const int rp = free_port(), cp = free_port();
  const std::string cfg = blocked_config(dir.path, rp, cp);
  FakeRobotRun run(dir.path, cfg,
                   {"--duration", "45", "--summary-json", dir.path + "/summary.json", "--trajectory-csv",
                    dir.path + "/truth.csv"});
  Conn api = Conn::connect(cp, 10s);
  REQUIRE(api.ok());
  // Until the fault stands (the lockstep run goes on meanwhile, braked).
  json fault;
  for (auto t0 = Clock::now(); ms_since(t0) < 60e3 && run.robot.running(); std::this_thread::sleep_for(10ms)) {
    const json st = api_state(api);
    if (!st["drive_fault"].is_null()) {
      fault = st;
      break;
    }
  }
  INFO(slurp(dir.path + "/nmpcd.log").substr(0, 6000));
  REQUIRE(!fault.is_null());
  INFO(fault.dump());
  const json& f = fault["drive_fault"];
  CHECK(fault["drive_faults"] == 1);
  CHECK(!f["reason"].get<std::string>().empty());
  CHECK(f["commanded"]["v"].get<double>() > 0.3);  // it was pushing forward ...
  CHECK(std::fabs(f["measured"]["v"].get<double>()) < 0.05);  // ... and not moving
  CHECK(f["blocked"][0] == 1);
  // Braked against the block for 3 s of robot time more, then the new task.
  const double since = f["since"].get<double>();
  for (auto t0 = Clock::now(); ms_since(t0) < 60e3 && run.robot.running(); std::this_thread::sleep_for(10ms))
    if (api_state(api)["controller_t"].get<double>() >= since + 3.0) break;
  const json still = api_state(api);
  INFO(still.dump());
  CHECK(!still["drive_fault"].is_null());
  CHECK(still["drive_faults"] == 1);
  // A new task: back to where it started. The fault clears at once.
  const json start = json::parse(slurp(cfg))["sim"]["start"];
  const json r = ask(api, R"({"cmd": "set_task", "task": {"type": "point", "goal": )" + start.dump() +
                              R"(, "tolerance": [0.005, 0.01]}})");
  REQUIRE(r["ok"] == true);
  CHECK(api_state(api)["drive_fault"].is_null());

  REQUIRE(run.robot.wait(180s) == std::optional<int>(0));
  const json st = api_state(api);
  const json s = json::parse(slurp(dir.path + "/summary.json"));
  INFO(st.dump() << "\n" << s.dump());
  CHECK(st["drive_fault"].is_null());
  CHECK(st["drive_faults"] == 1);
  REQUIRE(s["first_blocked_t"].is_number());
  const double touched = s["first_blocked_t"].get<double>();
  // The new task is driven: back at the start, away from the block.
  CHECK(std::hypot(s["x"].get<double>() - start[0].get<double>(), s["y"].get<double>() - start[1].get<double>()) < 0.05);

  // Telemetry: the fault raised within 2 s of touching; from 2 s after the
  // touch until the new task, never a command of more than 0.05 m/s.
  const Telemetry tel(dir.path + "/telemetry.csv");
  REQUIRE(tel.rows.size() > 20);
  std::size_t raised = tel.rows.size(), cleared = tel.rows.size();
  for (std::size_t i = 0; i < tel.rows.size(); ++i) {
    if (raised == tel.rows.size() && tel.at(i, "drive_fault") == 1) raised = i;
    if (raised < i && cleared == tel.rows.size() && tel.at(i, "drive_fault") == 0) cleared = i;
  }
  REQUIRE(raised < tel.rows.size());
  REQUIRE(cleared < tel.rows.size());
  const double t_raised = tel.at(raised, "t"), t_cleared = tel.at(cleared, "t");
  std::printf("drive fault (lockstep, lagged plant): touched at %.3f s, raised at %.3f s (%.2f s later), new task at %.3f s\n",
              touched, t_raised, t_raised - touched, t_cleared);
  CHECK(t_raised - touched <= 2.0);
  CHECK(t_raised >= touched);  // nothing before the touch
  CHECK(t_cleared >= touched + 4.0);
  double pushed = 0.0;
  int braked = 0;
  for (std::size_t i = 0; i < tel.rows.size(); ++i)
    if (tel.at(i, "t") >= touched + 2.0 && tel.at(i, "t") < t_cleared) {
      pushed = std::max(pushed, tel.at(i, "cmd_v"));
      ++braked;
      CHECK(tel.rows[i][tel.col.at("sent")] == "drive_fault");
    }
  CHECK(braked >= 8);  // 2 s of ticks at least
  CHECK(pushed <= 0.05);
  // The same from the robot's side: the commands it was given.
  double given = 0.0;
  for (const auto& row : read_csv(dir.path + "/truth.csv"))
    if (std::stod(row[0]) >= touched + 2.0 && std::stod(row[0]) < t_cleared) given = std::max(given, std::stod(row[6]));
  CHECK(given <= 0.05);
  // The log: once when it was raised, once when the new task cleared it.
  const std::string log = slurp(dir.path + "/nmpcd.log");
  CHECK(count(log, "drive fault: the robot does not move as commanded") == 1);
  CHECK(count(log, "drive fault cleared by a new task") == 1);
  run.nmpcd.signal(SIGTERM);
  CHECK(run.nmpcd.wait(5s) == std::optional<int>(0));
}

TEST_CASE("Drive fault: a normal run (ps-obst, lagged drive, pose noise) never raises it", "[drive_fault]") {
  TempDir dir;
  const int rp = free_port(), cp = free_port();
  const std::string cfg = write_config(dir.path, "config.json", "ps-obst", rp, cp, lagged_patch(dir.path));
  FakeRobotRun run(dir.path, cfg, {"--summary-json", dir.path + "/summary.json"});
  REQUIRE(run.robot.wait(180s) == std::optional<int>(0));
  Conn api = Conn::connect(cp, 5s);
  REQUIRE(api.ok());
  const json st = api_state(api);
  const json s = json::parse(slurp(dir.path + "/summary.json"));
  INFO(st.dump() << "\n" << s.dump());
  CHECK(s["min_clearance_m"].get<double>() >= 0.0);
  CHECK(st["drive_faults"] == 0);
  CHECK(st["drive_fault"].is_null());
  CHECK(st["drive_short_longest_s"].get<double>() <= 0.5);  // not half way to the 1 s window
  const Telemetry tel(dir.path + "/telemetry.csv");
  REQUIRE(tel.rows.size() > 100);
  int faulted = 0;
  for (std::size_t i = 0; i < tel.rows.size(); ++i) faulted += tel.at(i, "drive_fault") == 1;
  CHECK(faulted == 0);
  CHECK(slurp(dir.path + "/nmpcd.log").find("drive fault") == std::string::npos);
  run.nmpcd.signal(SIGTERM);
  CHECK(run.nmpcd.wait(5s) == std::optional<int>(0));
}
