// The one scorer (sim/score.hpp): docs/scenarios.md's definitions on paths whose
// scores are known by construction, and its errors on bad run files.
#include <catch2/catch.hpp>

#include <cmath>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <fstream>

#include "config/config.hpp"
#include "sim/score.hpp"

using namespace nmpc;

namespace {

config::Config circle_config() {
  return config::load_text(R"({"task": {"type": "circle", "center": [1, 2], "radius": 1.5, "w0": 0.15},
                               "horizon": {"dt_s": 0.2, "steps": 20}})",
                           "test", ".");
}

}  // namespace

TEST_CASE("Scorer: a path 1 cm outside the circle scores 1 cm lateral RMS over the second lap only") {
  const config::Config c = circle_config();
  const CircleReference ref(1, 2, 1.5, 0.15);
  const double lap = 2 * kPi / 0.15;
  REQUIRE(sim::tracking_from_s(c) == Approx(lap));
  REQUIRE(sim::scoring_duration_s(c) == Approx(2 * lap));
  std::vector<sim::PathSample> path;
  for (int i = 0; i * 0.2 < 2 * lap; ++i) {
    const double t = 0.2 * i;
    const RefPoint r = ref.at(t);
    // First lap 30 cm off (must not count), second 1 cm outward, v 0.01 fast.
    const double off = t < lap ? 0.3 : 0.01;
    const double ox = (r.x - 1) / 1.5, oy = (r.y - 2) / 1.5;  // outward unit vector
    path.push_back({t, r.x + off * ox, r.y + off * oy, r.theta, r.v + 0.01, r.omega});
  }
  const sim::TrackScore s = sim::score_tracking(path, ref, sim::tracking_from_s(c));
  CHECK(s.samples == static_cast<int>(std::count_if(path.begin(), path.end(),
                                                     [&](const sim::PathSample& p) { return p.t >= lap - 1e-9; })));
  CHECK(s.rms_x == Approx(0).margin(1e-12));
  CHECK(s.rms_y == Approx(0.01).epsilon(1e-9));
  CHECK(s.rms_theta == Approx(0).margin(1e-12));
  CHECK(s.rms_v == Approx(0.01).epsilon(1e-9));
  CHECK(s.rms_omega == Approx(0).margin(1e-12));
}

TEST_CASE("Scorer: a run is point or tracking by its task, commands out of bounds and holding ticks counted") {
  config::Config c = config::load_text(
      R"({"task": {"type": "point", "goal": [1, 2, 3.1]}, "limits": {"v_mps": [-0.3, 0.6], "omega_radps": [-0.7, 0.7]},
          "obstacles": [{"x": 5, "y": 5, "r": 0.5}]})",
      "test", ".");
  std::vector<sim::TickSample> ticks(5);
  for (int i = 0; i < 5; ++i) ticks[i] = {0.2 * i, 0.1, 0.1, "solved", 10.0 + i, 0.0, 0.0, 4 + i};
  ticks[4].status = "holding";
  const sim::PathSample final_state{1, 1.001, 2.002, -3.1, 0, 0};
  sim::RunScore s = sim::score_run(c, {}, final_state, ticks, 0.25);
  REQUIRE(s.point);
  CHECK_FALSE(s.tracking);
  CHECK(s.point->err_x == Approx(0.001));
  CHECK(s.point->err_y == Approx(0.002));
  CHECK(s.point->err_theta == Approx(2 * kPi - 6.2));  // wrapped
  CHECK(s.min_clearance_m == Approx(0.25));
  CHECK(s.commands_in_bounds);
  CHECK(s.timing.holding_ticks == 1);
  CHECK(s.timing.max_ms == Approx(13.0));  // first tick (cold) and holding tick left out
  ticks[2].cmd_omega = 0.71;
  CHECK_FALSE(sim::score_run(c, {}, final_state, ticks, 0.25).commands_in_bounds);
  CHECK_FALSE(sim::score_run(c, {}, final_state, ticks, 0.25, /*out_of_bounds=*/0).commands_in_bounds);
  ticks[2].cmd_omega = 0.1;
  CHECK_FALSE(sim::score_run(c, {}, final_state, ticks, 0.25, /*out_of_bounds=*/1).commands_in_bounds);
  const nlohmann::json j = sim::to_json(s);
  CHECK(j["kind"] == "point");
  CHECK(j["err_y"].get<double>() == Approx(0.002));
}

TEST_CASE("Scorer: a bad run file is refused naming the file, the line and the field") {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / ("nmpc-score-test-" + std::to_string(::getpid()));
  fs::create_directories(dir);
  std::ofstream(dir / "config.json") << R"({"task": {"type": "point", "goal": [1, 2, 0]}})";
  std::ofstream(dir / "truth.csv") << "t,x,y,theta,v,omega\n0,0,0,0,0,0\n0.2,0,zero,0,0,0\n";
  std::ofstream(dir / "telemetry.csv") << "t,cmd_v,cmd_omega,status,solve_ms,iterations\n0,0,0,solved,1,3\n";
  std::ofstream(dir / "robot.json") << R"({"t": 0.2, "x": 0, "y": 0, "theta": 0, "min_clearance_m": null, "out_of_bounds": 0})";
  CHECK_THROWS_WITH(sim::score_run_dir(dir.string()), Catch::Contains("truth.csv: line 3, field 3: not a number"));
  std::ofstream(dir / "truth.csv") << "t,x,y,theta,v\n0,0,0,0,0\n";
  CHECK_THROWS_WITH(sim::score_run_dir(dir.string()), Catch::Contains("truth.csv: no column 'omega'"));
  std::ofstream(dir / "truth.csv") << "t,x,y,theta,v,omega\n0,0,0,0,0,0\n";
  const sim::RunScore s = sim::score_run_dir(dir.string());
  CHECK(s.point->err_x == Approx(1.0));
  std::ofstream(dir / "robot.json") << R"({"t": 0.2})";
  CHECK_THROWS_WITH(sim::score_run_dir(dir.string()), Catch::Contains("robot.json"));
  fs::remove_all(dir);
}

TEST_CASE("Scorer: a trajectory is scored from its start and run to its end plus 10 s") {
  const config::Config c = config::load_file(std::string(NMPC_SOURCE_DIR) + "/config/scenarios/tt-figure8.json");
  CHECK(sim::tracking_from_s(c) == 0.0);
  CHECK(sim::scoring_duration_s(c) == Approx(70.0));
}
