// The eight thesis experiments (../shared/SCENARIOS.md) closed-loop on a
// perfect plant integrated every millisecond, scored as SCENARIOS.md defines.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstdio>
#include <string>

#include "config/config.hpp"
#include "daemon/setup.hpp"
#include "sim/closed_loop.hpp"

using namespace nmpc;

namespace {

struct Run {
  config::Config cfg;
  sim::RunLog log;
};

Run run(config::Config c) {
  auto mpc = make_controller(c);
  sim::Plant plant(plant_settings(c.sim), c.sim.start[0], c.sim.start[1], c.sim.start[2]);
  sim::RunLog log = sim::run_closed_loop(*mpc, plant, scoring_duration_s(c));
  return {std::move(c), std::move(log)};
}

// Lockstep (as the scenario files say): no wall-clock budget, so the result
// is the same on a slow (sanitizer, loaded) machine as on a fast one.
config::Config load(const std::string& id) {
  config::Config c = config::load_file(std::string(NMPC_SOURCE_DIR) + "/config/scenarios/" + id + ".json");
  REQUIRE(c.robot.clock == "lockstep");
  return c;
}

sim::PointScore point(const Run& r) {
  const auto& g = r.cfg.task.goal;
  return sim::score_point(r.log, g[0], g[1], g[2]);
}

sim::TrackScore track(const Run& r) {
  const auto ref = make_reference(r.cfg.task);
  return sim::score_tracking(r.log, *ref, 2.0 * kPi / std::fabs(r.cfg.task.w0_radps));
}

void check_point(const std::string& id) {
  const Run r = run(load(id));
  const sim::PointScore s = point(r);
  INFO(id << ": final error x " << s.err_x << " y " << s.err_y << " theta " << s.err_theta
          << ", clearance " << r.log.min_clearance_m);
  CHECK(std::hypot(s.err_x, s.err_y) <= 0.005);
  CHECK(s.err_theta <= 0.01);
  CHECK(r.log.commands_in_bounds);
  CHECK(r.log.min_clearance_m >= 0.0);
  CHECK(sim::score_timing(r.log).fallbacks == 0);
}

void check_track(const std::string& id) {
  const Run r = run(load(id));
  const sim::TrackScore s = track(r);
  INFO(id << ": second-lap RMS x " << s.rms_x << " y " << s.rms_y << " theta " << s.rms_theta
          << " v " << s.rms_v << " omega " << s.rms_omega << " over " << s.samples);
  CHECK(s.samples > 100);
  CHECK(std::hypot(s.rms_x, s.rms_y) <= 1e-5);
  CHECK(s.rms_theta <= 1e-4);
  CHECK(r.log.commands_in_bounds);
  CHECK(sim::score_timing(r.log).fallbacks == 0);
}

// The same scenario moved so that its goal or centre sits at the origin.
config::Config shifted_to_origin(config::Config c) {
  const double ox = c.task.type == config::TaskConfig::Type::Point ? c.task.goal[0] : c.task.center[0];
  const double oy = c.task.type == config::TaskConfig::Type::Point ? c.task.goal[1] : c.task.center[1];
  c.task.goal[0] -= ox;
  c.task.goal[1] -= oy;
  c.task.center[0] -= ox;
  c.task.center[1] -= oy;
  c.sim.start[0] -= ox;
  c.sim.start[1] -= oy;
  for (auto& o : c.obstacles) {
    o.x -= ox;
    o.y -= oy;
  }
  return c;
}

}  // namespace

TEST_CASE("ps-map converges to the goal") { check_point("ps-map"); }
TEST_CASE("ps-mocap converges to the goal") { check_point("ps-mocap"); }
TEST_CASE("ps-dgps converges to the goal") { check_point("ps-dgps"); }
TEST_CASE("ps-obst converges to the goal and stays clear of the obstacles") { check_point("ps-obst"); }
TEST_CASE("tt-map tracks the circle") { check_track("tt-map"); }
TEST_CASE("tt-mocap tracks the circle") { check_track("tt-mocap"); }
TEST_CASE("tt-dgps tracks the circle") { check_track("tt-dgps"); }

TEST_CASE("tt-obst leaves the circle for the obstacle, stays clear and rejoins") {
  const Run r = run(load("tt-obst"));
  INFO("clearance " << r.log.min_clearance_m);
  CHECK(r.log.min_clearance_m >= 0.0);
  CHECK(r.log.commands_in_bounds);
  // The obstacle does block the reference: somewhere the robot is off it by > 0.1 m.
  const auto ref = make_reference(r.cfg.task);
  double max_dev = 0.0, last_dev = 0.0;
  for (const auto& row : r.log.ticks) {
    const RefPoint p = ref->at(row.result.task_time_s);
    last_dev = std::hypot(p.x - row.truth.x, p.y - row.truth.y);
    max_dev = std::max(max_dev, last_dev);
  }
  CHECK(max_dev > 0.1);
  CHECK(last_dev < 1e-3);  // rejoined by the end of the second lap
}

TEST_CASE("Plain thesis cost (no stabilizer) stalls on ps-obst, as the thesis's did") {
  config::Config c = load("ps-obst");
  c.stabilizer = "none";
  const sim::PointScore s = point(run(c));
  INFO("plain-cost final error x " << s.err_x << " y " << s.err_y);
  CHECK(std::hypot(s.err_x, s.err_y) > 0.05);
}

TEST_CASE("DGPS scenarios give the same result at real coordinates and at the origin") {
  {
    const config::Config c = load("ps-dgps");
    const sim::PointScore a = point(run(c)), b = point(run(shifted_to_origin(c)));
    CHECK(a.err_x == Approx(b.err_x).margin(2e-4));
    CHECK(a.err_y == Approx(b.err_y).margin(2e-4));
    CHECK(a.err_theta == Approx(b.err_theta).margin(2e-4));
  }
  {
    const config::Config c = load("tt-dgps");
    const sim::TrackScore a = track(run(c)), b = track(run(shifted_to_origin(c)));
    CHECK(std::hypot(a.rms_x, a.rms_y) <= 1e-5);
    CHECK(std::hypot(b.rms_x, b.rms_y) <= 1e-5);
    CHECK(a.rms_theta == Approx(b.rms_theta).margin(1e-5));
  }
}

TEST_CASE("Every thesis scenario gives the same result with nmpcd's LDL' as with MUMPS") {
  const std::string id =
      GENERATE(as<std::string>{}, "ps-map", "ps-mocap", "ps-dgps", "ps-obst", "tt-map", "tt-mocap", "tt-dgps", "tt-obst");
  config::Config cm = load(id), cn = load(id);
  cm.linear_solver = "mumps";
  cn.linear_solver = "nmpc";
  const Run m = run(cm), n = run(cn);
  REQUIRE(m.log.ticks.size() == n.log.ticks.size());
  const std::size_t ticks = m.log.ticks.size();
  std::size_t within_one = 0, same = 0;
  for (std::size_t k = 0; k < ticks; ++k) {
    const int d = std::abs(m.log.ticks[k].result.solve.iterations - n.log.ticks[k].result.solve.iterations);
    within_one += d <= 1;
    same += d == 0;
  }
  const sim::TimingScore tm = sim::score_timing(m.log), tn = sim::score_timing(n.log);
  // 1e-6 relative, with a 1e-9 floor (m, rad): below it an error is zero.
  auto close = [](double a, double b) { return std::fabs(a - b) <= 1e-6 * std::max(std::fabs(a), std::fabs(b)) + 1e-9; };
  auto g = [](double v) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "%.9g", v);
    return std::string(buf);
  };
  bool results_equal = false;
  std::string what;
  if (m.cfg.task.type == config::TaskConfig::Type::Point) {
    const sim::PointScore a = point(m), b = point(n);
    results_equal = close(a.err_x, b.err_x) && close(a.err_y, b.err_y) && close(a.err_theta, b.err_theta);
    what = "final error x, y, theta " + g(a.err_x) + " " + g(a.err_y) + " " + g(a.err_theta) + " (mumps) " +
           g(b.err_x) + " " + g(b.err_y) + " " + g(b.err_theta) + " (nmpc)";
  } else {
    const sim::TrackScore a = track(m), b = track(n);
    results_equal = close(a.rms_x, b.rms_x) && close(a.rms_y, b.rms_y) && close(a.rms_theta, b.rms_theta) &&
                    close(a.rms_v, b.rms_v) && close(a.rms_omega, b.rms_omega);
    what = "RMS x, y, theta " + g(a.rms_x) + " " + g(a.rms_y) + " " + g(a.rms_theta) + " (mumps) " +
           g(b.rms_x) + " " + g(b.rms_y) + " " + g(b.rms_theta) + " (nmpc)";
  }
  INFO(id << ": " << what << "; ticks with the same iterations " << same << ", within +-1 " << within_one << " / "
          << ticks << "; fallbacks " << tm.fallbacks << " / " << tn.fallbacks);
  CHECK(results_equal);
  CHECK(tm.fallbacks == tn.fallbacks);
  CHECK(within_one >= 0.95 * ticks);
  WARN(id << ": " << what << "; iterations equal on " << same << ", within +-1 on " << within_one << " of "
          << ticks << " ticks; iteration median " << tm.iters_median << " / " << tn.iters_median);
}
