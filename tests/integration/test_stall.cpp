// The stall signal on the wire: the real nmpcd against the real fake robot
// (lockstep), read back from the control API's `state` once the run is over.
#include <catch2/catch.hpp>

#include <signal.h>

#include <string>

#include "tests/integration/scripted.hpp"

using namespace nmpc;
using namespace nmpc::it;
using namespace std::chrono_literals;

namespace {

// The `state` of the nmpcd of `run` after the fake robot ran its course.
json final_state(FakeRobotRun& run, int control_port) {
  REQUIRE(run.robot.wait(180s) == std::optional<int>(0));
  Conn api = Conn::connect(control_port, 5s);
  REQUIRE(api.ok());
  return api_state(api);
}

constexpr double kWindow = 4.0;  // solver.stall_window_s of both runs

}  // namespace

TEST_CASE("Stall on the wire: a robot trapped by a wall of discs shows stalled in state, a normal run does not",
          "[stall]") {
  SECTION("trapped") {
    // tests/test_lag.cpp's random field 25 on the lagged plant, the
    // controller matched to it, no noise: the robot drives into a notch of
    // the wall and stays there (a local optimum).
    TempDir dir;
    const int rp = free_port(), cp = free_port();
    const json patch = {
        {"obstacles", {{{"x", 2.6615}, {"y", -0.7090}, {"r", 0.3296}}, {{"x", 1.5192}, {"y", 0.2113}, {"r", 0.3778}},
                       {{"x", 2.2892}, {"y", -0.7341}, {"r", 0.3815}}, {{"x", 3.2589}, {"y", -0.4744}, {"r", 0.3056}}}},
        {"sim", {{"plant", "lagged"}, {"noise_xy_m", 0.0}, {"noise_theta_rad", 0.0}, {"duration_s", 30.0}, {"seed", 25}}},
        {"robot", {{"dead_time_s", 0.2}}},
        {"limits", {{"accel_v_mps2", 0.3}, {"accel_omega_radps2", 100.0 * 3.14159265358979323846 / 180.0}}},
        {"model", {{"type", "actuated"}, {"tau_v_s", 0.3}, {"tau_omega_s", 0.2}}},
        {"estimator", {{"type", "ekf"}, {"pose_sigma_m", 1e-3}, {"heading_sigma_rad", 1e-3}, {"velocity_sigma", {0.01, 0.01}}}},
        {"clearance", {{"margin_m", 0.04}}},
        {"task", {{"tolerance", {0.005, 0.01}}}},
        {"solver", {{"stall_window_s", kWindow}}}};
    const std::string cfg = write_config(dir.path, "config.json", "ps-obst", rp, cp, patch);
    FakeRobotRun run(dir.path, cfg, {"--summary-json", dir.path + "/summary.json"});
    const json st = final_state(run, cp);
    const json s = json::parse(slurp(dir.path + "/summary.json"));
    INFO(st.dump() << "\n" << s.dump());
    CHECK(s["min_clearance_m"].get<double>() >= 0.0);
    CHECK(st["stalled"] == true);
    CHECK(st["stalled_s"].get<double>() > kWindow);
    CHECK(st["status"] != "holding");
    // Stalled, but driving as it is commanded: no drive fault.
    CHECK(st["drive_faults"] == 0);
    // One warning when it set (and it never cleared: no info line).
    const std::string log = slurp(dir.path + "/nmpcd.log");
    INFO(log.substr(log.size() > 4000 ? log.size() - 4000 : 0));
    std::size_t warnings = 0;
    for (std::size_t at = log.find("stalled: at"); at != std::string::npos; at = log.find("stalled: at", at + 1))
      ++warnings;
    CHECK(warnings == 1);
    CHECK(log.find("no longer stalled") == std::string::npos);
    run.nmpcd.signal(SIGTERM);
    CHECK(run.nmpcd.wait(5s) == std::optional<int>(0));
  }
  SECTION("normal") {
    TempDir dir;
    const int rp = free_port(), cp = free_port();
    const std::string cfg =
        write_config(dir.path, "config.json", "ps-obst", rp, cp, {{"solver", {{"stall_window_s", kWindow}}}});
    FakeRobotRun run(dir.path, cfg, {"--summary-json", dir.path + "/summary.json"});
    const json st = final_state(run, cp);
    INFO(st.dump());
    CHECK(st["stalled"] == false);
    CHECK(st["stalled_s"].get<double>() < kWindow);
    const std::string log = slurp(dir.path + "/nmpcd.log");
    INFO(log.substr(0, 3000));
    CHECK(log.find("stalled: at") == std::string::npos);
    run.nmpcd.signal(SIGTERM);
    CHECK(run.nmpcd.wait(5s) == std::optional<int>(0));
  }
}
