// The eight thesis experiments (docs/scenarios.md) closed-loop on a
// perfect plant integrated every millisecond, scored as docs/scenarios.md defines.
#include <catch2/catch.hpp>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <string>

#include "config/config.hpp"
#include "app/setup.hpp"
#include "sim/score.hpp"
#include "sim/sim_setup.hpp"
#include "sim/closed_loop.hpp"

using namespace nmpc;

namespace {

struct Run {
  config::Config cfg;
  sim::RunLog log;
};

Run run(config::Config c) {
  auto mpc = make_controller(c);
  sim::Plant plant(sim::plant_settings(c.sim), c.sim.start[0], c.sim.start[1], c.sim.start[2]);
  sim::RunLog log = sim::run_closed_loop(*mpc, plant, sim::scoring_duration_s(c));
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

// Where the goal (point task) or the centre (circle) of a scenario is.
std::array<double, 2> task_origin(const config::Config& c) {
  if (c.task.type == config::TaskConfig::Type::Point) return {c.task.goal[0], c.task.goal[1]};
  return {c.task.center[0], c.task.center[1]};
}

// The same scenario moved so that its goal or centre sits at the origin.
config::Config shifted_to_origin(config::Config c) {
  const auto [ox, oy] = task_origin(c);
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

// Largest difference over a run between two runs' true paths (b moved by
// (ox, oy)) and their commands, tick by tick.
struct RunDiff {
  double pos = 0, theta = 0, cmd = 0;
  std::size_t ticks = 0;
};
RunDiff compare(const Run& a, const Run& b, double ox, double oy) {
  RunDiff d;
  d.ticks = std::min(a.log.ticks.size(), b.log.ticks.size());
  REQUIRE(a.log.ticks.size() == b.log.ticks.size());
  for (std::size_t i = 0; i < d.ticks; ++i) {
    const auto& ta = a.log.ticks[i];
    const auto& tb = b.log.ticks[i];
    d.pos = std::max(d.pos, std::hypot(ta.truth.x - (tb.truth.x + ox), ta.truth.y - (tb.truth.y + oy)));
    d.theta = std::max(d.theta, std::fabs(wrap_angle(ta.truth.theta - tb.truth.theta)));
    d.cmd = std::max({d.cmd, std::fabs(ta.result.command.v - tb.result.command.v),
                      std::fabs(ta.result.command.omega - tb.result.command.omega)});
  }
  return d;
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
  // Brockett's obstruction with the plain cost (README, "Stabilizing
  // ingredient"): the robot drives most of the way, turns to the goal's
  // heading and stops beside the goal, at a purely lateral offset, where a
  // turn to correct it would cost more than it gains. Measured (lockstep,
  // the same on any machine): 0.3904 m across the goal heading, 1e-9 m
  // along it, heading error 1e-9 rad, at rest (the stall is a local optimum:
  // from the held cold guess, solver.cold_guess "hold", 0.4376 m). A robot that never moved, one
  // still creeping on, one that reached the goal or stopped short of it fails.
  config::Config c = load("ps-obst");
  c.stabilizer = "none";
  const Run r = run(c);
  const auto& g = r.cfg.task.goal;
  const double start_dist = std::hypot(c.sim.start[0] - g[0], c.sim.start[1] - g[1]);
  const sim::PlantState& f = r.log.final_state;
  const double ex = f.x - g[0], ey = f.y - g[1];
  // The offset in the goal's frame: along its heading and across it.
  const double along = std::cos(g[2]) * ex + std::sin(g[2]) * ey;
  const double across = -std::sin(g[2]) * ex + std::cos(g[2]) * ey;
  // Stalled: over the last 20 s of the run the robot did not move.
  REQUIRE(r.log.ticks.size() > 100);
  const double t_end = r.log.ticks.back().truth.t;
  double moved_late = 0.0;
  const sim::PlantState* ref = nullptr;
  for (const auto& row : r.log.ticks) {
    if (row.truth.t < t_end - 20.0) continue;
    if (!ref) ref = &row.truth;
    moved_late = std::max(moved_late, std::hypot(row.truth.x - ref->x, row.truth.y - ref->y));
  }
  INFO("start " << start_dist << " m from the goal, final offset along " << along << " across " << across
                << " theta " << wrap_angle(f.theta - g[2]) << "; moved " << moved_late
                << " m in the last 20 s, final v " << f.v << " omega " << f.omega);
  CHECK(std::hypot(ex, ey) < 0.2 * start_dist);           // it drove most of the way (4.6 m)
  CHECK(std::fabs(across) == Approx(0.3904).margin(0.005)); // and stopped beside the goal, where measured
  CHECK(std::fabs(along) < 1e-3);                          // not short of it, nor past it
  CHECK(std::fabs(wrap_angle(f.theta - g[2])) < 1e-3);     // facing the goal's way
  CHECK(moved_late < 1e-6);                                // at rest: a stall, not a slow approach
  CHECK(std::fabs(f.v) < 1e-6);
  CHECK(std::fabs(f.omega) < 1e-6);
  CHECK(r.log.commands_in_bounds);
}

TEST_CASE("DGPS scenarios give the same result at real coordinates and at the origin") {
  // Translation invariance: moved so that its goal (centre) is at the origin,
  // a scenario must drive the same path, tick by tick, to well below the
  // figures it is scored on (the final error, ~5e-5 m; the second-lap RMS,
  // ~4e-10 m): every tolerance here is below 1 % of the figure it guards.
  // Measured: paths within 1e-11 m (ps-dgps) and 6e-13 m (tt-dgps), RMS
  // within 4e-14.
  {
    const config::Config c = load("ps-dgps");
    const auto [ox, oy] = task_origin(c);
    const Run ra = run(c), rb = run(shifted_to_origin(c));
    const sim::PointScore a = point(ra), b = point(rb);
    const RunDiff d = compare(ra, rb, ox, oy);
    INFO("ps-dgps final error x " << a.err_x << " / " << b.err_x << ", y " << a.err_y << " / " << b.err_y
                                  << ", theta " << a.err_theta << " / " << b.err_theta << "; largest path difference "
                                  << d.pos << " m, " << d.theta << " rad, command " << d.cmd << " over " << d.ticks
                                  << " ticks");
    CHECK(d.ticks > 100);
    CHECK(d.pos <= 1e-9);
    CHECK(d.theta <= 1e-9);
    CHECK(d.cmd <= 1e-9);
    CHECK(std::fabs(a.err_x - b.err_x) <= 1e-9);
    CHECK(std::fabs(a.err_y - b.err_y) <= 1e-9);
    CHECK(std::fabs(a.err_theta - b.err_theta) <= 1e-12);
  }
  {
    const config::Config c = load("tt-dgps");
    const auto [ox, oy] = task_origin(c);
    const Run ra = run(c), rb = run(shifted_to_origin(c));
    const sim::TrackScore a = track(ra), b = track(rb);
    const RunDiff d = compare(ra, rb, ox, oy);
    INFO("tt-dgps RMS x " << a.rms_x << " / " << b.rms_x << ", y " << a.rms_y << " / " << b.rms_y << ", theta "
                          << a.rms_theta << " / " << b.rms_theta << "; largest path difference " << d.pos << " m, "
                          << d.theta << " rad, command " << d.cmd << " over " << d.ticks << " ticks");
    CHECK(d.ticks > 100);
    CHECK(d.pos <= 1e-9);
    CHECK(d.theta <= 1e-9);
    CHECK(d.cmd <= 1e-9);
    CHECK(std::fabs(a.rms_x - b.rms_x) <= 1e-12);
    CHECK(std::fabs(a.rms_y - b.rms_y) <= 1e-12);
    CHECK(std::fabs(a.rms_theta - b.rms_theta) <= 1e-12);
  }
}

// Obstacle pruning and slots: obstacles the horizon cannot reach take
// no row, and so cannot change a single command; a changing obstacle count
// does not rebuild the problem.
TEST_CASE("Pruning: 60 unreachable obstacles beside ps-obst change no command, bit for bit") {
  config::Config plain = load("ps-obst");
  config::Config crowded = plain;
  // A ring of obstacles 20-30 m from every point of the route (which lies
  // within 5 m of the origin): never within max|v| (N + 1) dt = 0.6 x 21 x 0.25 m.
  for (int i = 0; i < 60; ++i) {
    const double a = 2 * kPi * i / 60, rho = 20.0 + 10.0 * (i % 7) / 7.0;
    crowded.obstacles.push_back({rho * std::cos(a), rho * std::sin(a), 0.3 + 0.1 * (i % 3)});
  }
  const Run a = run(plain), b = run(crowded);
  REQUIRE(a.log.ticks.size() == b.log.ticks.size());
  int differ = 0;
  for (std::size_t i = 0; i < a.log.ticks.size(); ++i) {
    const Command& ca = a.log.ticks[i].result.command;
    const Command& cb = b.log.ticks[i].result.command;
    if (ca.v != cb.v || ca.omega != cb.omega || a.log.ticks[i].result.solve.iterations != b.log.ticks[i].result.solve.iterations)
      ++differ;
  }
  CHECK(differ == 0);
  CHECK(b.log.min_clearance_m == a.log.min_clearance_m);  // the ring is far; the route's three decide
}

TEST_CASE("Obstacle slots: changing the count never rebuilds the problem until the slots are exceeded") {
  config::Config c = load("ps-obst");
  c.obstacles_capacity = 8;
  std::unique_ptr<MpcController> mpc = make_controller(c);
  sim::Plant plant(sim::plant_settings(c.sim), c.sim.start[0], c.sim.start[1], c.sim.start[2]);
  auto tick = [&](int k) {
    const sim::PlantState m = plant.measured();
    const double pose[3] = {m.x, m.y, m.theta};
    const TickResult r = mpc->tick(k * c.dt_s, pose);
    plant.command(r.command.v, r.command.omega);
    plant.advance(c.dt_s, [](const sim::PlantState&) {});
    return r;
  };
  REQUIRE(tick(0).status == TickStatus::Solved);
  const long builds = mpc->builds();
  CHECK(mpc->ocp().capacity() == 8);
  // 1, 3, 5, 8, 2, 0 obstacles around the robot's way, a new set every tick.
  int k = 1;
  for (const int n : {1, 3, 5, 8, 2, 0}) {
    std::vector<Obstacle> obs;
    const sim::PlantState p = plant.truth();
    for (int i = 0; i < n; ++i)
      obs.push_back({p.x + 0.8 + 0.25 * i, p.y + (i % 2 ? 1.0 : -1.0) * (0.8 + 0.1 * i), 0.2});  // within reach
    mpc->set_obstacles(obs);
    const TickResult r = tick(k++);
    INFO(n << " obstacles: " << to_string(r.status) << ", " << to_string(r.solve.status));
    CHECK(r.status == TickStatus::Solved);
    CHECK(mpc->builds() == builds);
    CHECK(mpc->ocp().obstacles().size() == static_cast<std::size_t>(n));  // all reachable: all have a slot
  }
  // Nine reachable obstacles do not fit in eight slots: one rebuild, to twice the slots.
  std::vector<Obstacle> nine;
  for (int i = 0; i < 9; ++i) nine.push_back({plant.truth().x + 2.0, plant.truth().y - 2.0 + 0.5 * i, 0.1});
  mpc->set_obstacles(nine);
  CHECK(tick(k++).status != TickStatus::Braking);
  CHECK(mpc->builds() == builds + 1);
  CHECK(mpc->ocp().capacity() == 16);
}

TEST_CASE("Every thesis scenario (4 of the 8 under the sanitizers) gives the same result with nmpcd's LDL' as with MUMPS") {
#ifdef NMPC_SANITIZED  // one of each kind (without and with an obstacle): the rest is the Release build's
  const std::string id = GENERATE(as<std::string>{}, "ps-mocap", "ps-obst", "tt-map", "tt-obst");
#else
  const std::string id =
      GENERATE(as<std::string>{}, "ps-map", "ps-mocap", "ps-dgps", "ps-obst", "tt-map", "tt-mocap", "tt-dgps", "tt-obst");
#endif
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

TEST_CASE("The noisy sweep's last fallback (N = 40, 3 obstacles) is gone: the multipliers' step on warm starts") {
  // nmpc-bench's sweep-N40-obs3 in lockstep: ps-obst at N = 40 under 2 mm /
  // 2 mrad of pose noise for 60 s. With Ipopt's default multipliers' step on
  // every solve (alpha_for_y primal) tick 123 crawls to max_iter (the filter
  // cuts the primal step to 2^-6 ... 2^-11 and the constraint multipliers
  // move by that only) and falls back; with min-dual-infeas on fresh warm
  // starts, nmpcd's default, no tick falls back or reaches max_iter.
  auto sweep = [](bool primal) {
    config::Config c = load("ps-obst");
    c.steps = 40;
    c.sim.noise_xy_m = c.sim.noise_theta_rad = 0.002;
    if (primal) c.ipopt.push_back({"alpha_for_y", std::string("primal")});
    auto mpc = make_controller(c);
    sim::Plant plant(sim::plant_settings(c.sim), c.sim.start[0], c.sim.start[1], c.sim.start[2]);
    const sim::RunLog log = sim::run_closed_loop(*mpc, plant, 60.0);
    int max_iter = 0;
    for (const sim::TickRow& t : log.ticks) max_iter += t.result.solve.status == SolveStatus::MaxIterations;
    CHECK(log.min_clearance_m >= 0.0);
    CHECK(log.commands_in_bounds);
    return std::array<int, 2>{sim::score_timing(log).fallbacks, max_iter};
  };
  const std::array<int, 2> ours = sweep(false), primal = sweep(true);
  INFO("fallbacks / max_iter ticks: nmpcd " << ours[0] << " / " << ours[1] << ", alpha_for_y primal " << primal[0]
                                            << " / " << primal[1]);
  CHECK(ours[0] == 0);
  CHECK(ours[1] == 0);
  CHECK(primal[0] >= 1);
  CHECK(primal[1] >= 1);
}
