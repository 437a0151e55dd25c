// The laser on the robot link: the real nmpcd against the real fake robot,
// whose obstacles nmpcd is not told and sees only through the simulated laser
// (SCAN lines, perception/), and against a bridge the test scripts (bad SCAN
// lines, a laser that goes quiet).
#include <catch2/catch.hpp>

#include <cmath>

#include "sim/score.hpp"
#include "tests/integration/scripted.hpp"

using namespace nmpc;
using namespace nmpc::it;

namespace {

// The scenario's obstacles moved from the config into the fake robot's world
// only (sim.hidden_obstacles), the laser on, perception on.
json laser_only(const std::string& scenario, double inflate_m) {
  std::ifstream in(source_dir() + "/config/scenarios/" + scenario + ".json");
  const json j = json::parse(in);
  json hidden = json::array();
  for (const json& o : j.value("obstacles", json::array())) hidden.push_back({{"x", o["x"]}, {"y", o["y"]}, {"r", o["r"]}});
  return {{"obstacles", json::array()},
          // reverse_mps 0.3: the scenario's own reverse limit, so that laser and told runs drive
          // under the same limits (perception's default, 0, would forbid backing up).
          {"perception", {{"inflate_m", inflate_m}, {"reverse_mps", 0.3}}},
          {"sim", {{"hidden_obstacles", hidden}, {"laser", json::object()}}}};
}

struct Run {
  json robot, score;
};

// One lockstep run over TCP, scored by nmpc-score (the clearance is the fake
// robot's: true poses against every disc of its world, hidden ones too).
Run run(const std::string& scenario, const json& patch) {
  TempDir dir;
  const int rp = free_port(), cp = free_port();
  json p = patch;
  p.merge_patch({{"telemetry", {{"csv", "telemetry.csv"}}}});
  const std::string cfg = write_config(dir.path, "config.json", scenario, rp, cp, p);
  FakeRobotRun r(dir.path, cfg, {"--trajectory-csv", dir.path + "/truth.csv", "--summary-json", dir.path + "/robot.json"});
  REQUIRE(r.robot.wait(180s) == std::optional<int>(0));
  r.nmpcd.signal(SIGTERM);
  REQUIRE(r.nmpcd.wait(10s) == std::optional<int>(0));
  Run out;
  out.robot = json::parse(slurp(dir.path + "/robot.json"));
  out.score = sim::to_json(sim::score_run_dir(dir.path));
  return out;
}

double first_within(const std::string& truth_csv, double gx, double gy, double d) {
  for (const auto& row : read_csv(truth_csv))
    if (std::hypot(std::stod(row[1]) - gx, std::stod(row[2]) - gy) < d) return std::stod(row[0]);
  return INFINITY;
}

}  // namespace

// The margin the template keeps (3 cm), in both runs: the laser-only run's
// score is measured against the told run of the same config.
TEST_CASE("Laser only, lockstep: tt-obst's obstacle, seen only by the simulated laser, is passed clear, score within 1.5x of the told run") {
  const json margin = {{"clearance", {{"margin_m", 0.03}}}};
  const Run told = run("tt-obst", margin);
  json p = laser_only("tt-obst", 0.0);
  p.merge_patch(margin);
  const Run seen = run("tt-obst", p);
  INFO("told " << told.robot.dump() << " " << told.score.dump());
  INFO("laser " << seen.robot.dump() << " " << seen.score.dump());
  CHECK(seen.robot["scans"].get<long>() >= seen.robot["ticks"].get<long>() - 1);  // one before every STATUS
  CHECK(seen.robot["stops"] == 0);
  CHECK(seen.robot["min_clearance_m"].get<double>() >= 0.0);
  CHECK(told.robot["min_clearance_m"].get<double>() >= 0.0);
  const double told_xy = std::hypot(told.score["rms_x"].get<double>(), told.score["rms_y"].get<double>());
  const double seen_xy = std::hypot(seen.score["rms_x"].get<double>(), seen.score["rms_y"].get<double>());
  CHECK(seen_xy <= 1.5 * told_xy);
  CHECK(seen.score["rms_theta"].get<double>() <= 1.5 * told.score["rms_theta"].get<double>());
  // Without the laser's obstacles the same run would drive through the obstacle:
  // the told run keeps clear only because it is told (the property above is the laser's).
  json blind = laser_only("tt-obst", 0.0);
  blind.merge_patch(margin);
  blind["sim"]["laser"] = {{"enabled", false}};
  blind["perception"] = {{"enabled", false}};
  const Run none = run("tt-obst", blind);
  INFO("blind " << none.robot.dump());
  CHECK(none.robot["min_clearance_m"].get<double>() < 0.0);
}

TEST_CASE("Laser only, lockstep: ps-obst's three obstacles seen only by the laser: clear, at the goal, within 1.5x of the told run's time") {
  const json margin = {{"clearance", {{"margin_m", 0.03}}}};
  TempDir dir;
  auto timed = [&](const std::string& name, const json& patch) {
    const int rp = free_port(), cp = free_port();
    const std::string cfg = write_config(dir.path, name + ".json", "ps-obst", rp, cp, patch);
    FakeRobotRun r(dir.path, cfg, {"--trajectory-csv", dir.path + "/" + name + ".csv", "--summary-json", dir.path + "/" + name + "-robot.json"});
    REQUIRE(r.robot.wait(180s) == std::optional<int>(0));
    r.nmpcd.signal(SIGTERM);
    REQUIRE(r.nmpcd.wait(10s) == std::optional<int>(0));
    return std::make_pair(json::parse(slurp(dir.path + "/" + name + "-robot.json")),
                          first_within(dir.path + "/" + name + ".csv", 3.8061, -2.055, 0.05));
  };
  const auto [told, told_t] = timed("told", margin);
  json p = laser_only("ps-obst", 0.0);
  p.merge_patch(margin);
  const auto [seen, seen_t] = timed("laser", p);
  INFO("told " << told.dump() << " within 5 cm at " << told_t);
  INFO("laser " << seen.dump() << " within 5 cm at " << seen_t);
  CHECK(seen["min_clearance_m"].get<double>() >= 0.0);
  CHECK(std::hypot(seen["x"].get<double>() - 3.8061, seen["y"].get<double>() + 2.055) <= 0.005);
  CHECK(seen_t <= 1.5 * told_t);
  CHECK(seen["stops"] == 0);
}

TEST_CASE("Laser only, lockstep: a walker crossing, seen only by the laser (no tracker feed): no contact while the robot moves") {
  // crowd-walker: a person crossing the robot's way, turning without telling,
  // half the turns aimed at the robot. Its disc's clearance counts the robot's
  // 0.55 m radius, so perception inflates by that.
  json p = {{"perception", {{"inflate_m", 0.55}}}, {"sim", {{"laser", json::object()}, {"feed", {{"enabled", false}}}}}};
  const Run seen = run("crowd-walker", p);
  INFO(seen.robot.dump());
  CHECK(seen.robot["obstacle_sets"] == 0);  // nothing fed over the control API
  CHECK(seen.robot["scans"].get<long>() > 100);
  CHECK(seen.robot["walker_moving_contacts"] == 0);
  CHECK(std::hypot(seen.robot["x"].get<double>() - 6.0, seen.robot["y"].get<double>()) <= 0.05);
}

TEST_CASE("Scans: nmpcd with perception asks for them, bad SCAN lines get ERR naming the fault, counted, no STOP, a quiet laser: STOP laser") {
  Scripted s(json{{"perception", {{"scan_timeout_s", 1.0}}}});
  REQUIRE(s.link.line(5s) == std::optional<std::string>("SUBSCRIBE scan"));
  // A scan before any STATUS cannot be placed in time: dropped (said in state).
  s.link.send("STATUS 1 1.15 1.55 0.02 0 0\n");
  CHECK(is_cmd_for(s.link.line(5s), "1"));
  std::string ranges;
  for (int i = 0; i < 181; ++i) ranges += i == 90 ? " 2.000" : (i == 91 ? " 2.001" : " -");
  const std::string good = "SCAN 1.1 1.15 1.55 0.02 0.2 0 0 -1.5707963 0.017453293 181" + ranges + "\n";
  s.link.send(good);
  const std::vector<std::pair<std::string, std::string>> bad = {
      {"SCAN 1.2 1 1 0 0 0 0 -1.57 0.0175 3 1.0 nan 2.0\n", "scan_range"},
      {"SCAN 1.2 1 1 0 0 0 0 -1.57 0.0175 3 1.0 -2 2.0\n", "scan_range"},
      {"SCAN 1.2 1 1 0 0 0 0 -1.57 0.0175 3 1.0 2.0\n", "scan_fields"},
      {"SCAN 1.2 1 1 0 0 0 0 -1.57 0.0175 2.5 1.0 2.0\n", "scan_fields"},
      {"SCAN 1.2 1 1 0 0 0 0 -1.57 0 2 1.0 2.0\n", "scan_fields"},
      {"SCAN 1.2 1 inf 0 0 0 0 -1.57 0.0175 2 1.0 2.0\n", "scan_number"},
      {"SCAN 1.2 1\n", "scan_fields"},
      {"SCAN 1e300 1 1 0 0 0 0 -1.57 0.0175 2 1.0 2.0\n", "scan_t"},
      {"SCAN 1.2 1e9 1 0 0 0 0 -1.57 0.0175 2 1.0 2.0\n", "scan_pose"},
  };
  for (const auto& [line, reason] : bad) {
    INFO("sent " << line.substr(0, 60) << " expecting " << reason);
    s.link.send(line);
    const auto err = s.link.line(5s);
    REQUIRE(err);
    CHECK(err->rfind("ERR " + reason + " ", 0) == 0);
  }
  CHECK(!s.link.line(200ms));  // no STOP bad_status: the STATUS stream is not at fault
  s.link.send("STATUS 1.25 1.15 1.55 0.02 0 0\n");
  CHECK(is_cmd_for(s.link.line(5s), "1.25"));
  Conn api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  json st = api_state(api);
  INFO(st.dump());
  CHECK(st["perception"]["scans"] == 1);
  CHECK(st["perception"]["scans_refused"] == bad.size());
  CHECK(st["perception"]["last_scan_error"].get<std::string>().rfind("scan_pose: ", 0) == 0);
  // The good scan's two returns, 2 m ahead of the laser 0.2 m ahead of the robot: one obstacle beside the told ones.
  CHECK(st["perception"]["seen"] == 1);
  // No scan for more than 1 s of robot time: every STATUS is answered STOP laser, until one comes.
  s.link.send("STATUS 2.25 1.15 1.55 0.02 0 0\n");
  CHECK(s.link.line(5s) == std::optional<std::string>("STOP laser 2.25"));
  s.link.send("SCAN 2.4 1.15 1.55 0.02 0.2 0 0 -1.5707963 0.017453293 181" + ranges + "\n");
  s.link.send("STATUS 2.5 1.15 1.55 0.02 0 0\n");
  CHECK(is_cmd_for(s.link.line(5s), "2.5"));
  CHECK(s.nmpcd->running());
}

TEST_CASE("Scans: an nmpcd without perception asks for none and refuses a SCAN sent unasked with ERR, never a STOP") {
  Scripted s;
  s.link.send("SCAN 0.5 1 1 0 0 0 0 -1.57 0.0175 2 1.0 2.0\n");
  const auto err = s.link.line(5s);
  REQUIRE(err);
  CHECK(err->rfind("ERR scan_unasked ", 0) == 0);
  s.link.send("STATUS 1 1.15 1.55 0.02 0 0\n");
  CHECK(is_cmd_for(s.link.line(5s), "1"));  // not SUBSCRIBE, not STOP
}
