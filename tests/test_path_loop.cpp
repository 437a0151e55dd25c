// Path following in closed loop (lockstep, sim/closed_loop.hpp) on the
// perfect plant and on the lagged one (dead time, actuator lag, acceleration
// limits, pose noise; the controller told the drive, as in test_lag.cpp), and
// side by side with tracking the same curve as a time-stamped trajectory.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstdio>

#include "app/setup.hpp"
#include "config/config.hpp"
#include "sim/closed_loop.hpp"
#include "sim/sim_setup.hpp"
#include "solver/path.hpp"
#include "tests/path_fixtures.hpp"

using namespace nmpc;
using namespace nmpc::test;

namespace {

config::Config path_config(const Pts& pts, bool closed, double speed, const std::string& plant) {
  config::Config c;
  c.robot.clock = "lockstep";
  c.dt_s = 0.2;
  c.steps = 20;
  c.Q = {30, 30, 1};
  c.R = {50, 40};
  c.task.type = config::TaskConfig::Type::Path;
  c.task.points = pts;
  c.task.closed = closed;
  c.task.speed_mps = speed;
  if (!closed) c.task.tolerance = {0.005, 0.01};
  c.sim.plant = plant;
  c.sim.start = {pts[0][0], pts[0][1], 0.0};
  if (plant != "perfect") {  // the controller told the drive (test_lag.cpp's matched())
    const sim::PlantSettings p = sim::plant_settings(c.sim);
    c.robot.dead_time_s = p.dead_time_s;
    c.accel_v_mps2 = p.accel_v_mps2;
    c.accel_omega_radps2 = p.accel_omega_radps2;
    c.estimator.type = "ekf";
    c.estimator.pose_sigma_m = std::max(p.noise_xy_m, 1e-3);
    c.estimator.heading_sigma_rad = std::max(p.noise_theta_rad, 1e-3);
    c.estimator.velocity_sigma = {0.01, 0.01};
    c.model.type = "actuated";
    c.model.tau_v_s = p.tau_v_s;
    c.model.tau_omega_s = p.tau_omega_s;
    c.obstacle_margin_m = 0.04;
  }
  return c;
}

struct Run {
  sim::RunLog log;
  double rms_contour = 0.0, max_contour = 0.0;  // true pose to the path, over the scored ticks
  double final_err = 0.0, final_theta = 0.0;   // open path: true final pose against the end
  double done_s = -1.0;                         // open path: task time when the progress reached the end
  double first_s = 0.0, last_s = 0.0;           // progress at the first and the last tick
  double away_rms = 0.0;                        // contouring RMS, scored ticks > away_m from every obstacle
  double forward_m = 0.0;                       // distance commanded forwards (v > 0)
};

// from_s: the scored ticks start at this task time.
// away_m: also the contouring RMS over the scored ticks at least this far
// beyond every obstacle's radius (after the detour, rejoined).
// trajectory: tracked instead of the path (track = true), its contouring
// error still against the path.
Run run(const config::Config& c, double duration_s, double from_s, bool track = false, double away_m = 0.6,
        const std::vector<TrajectoryReference::Sample>* trajectory = nullptr) {
  const Path path(c.task.points, c.task.closed);
  auto mpc = make_controller(c);
  if (track && trajectory) {
    mpc->set_reference(std::make_shared<TrajectoryReference>(*trajectory));
  } else if (track) {
    const PathTask task{std::make_shared<Path>(path), c.task.speed_mps, c.task.reverse, {}};
    mpc->set_reference(std::make_shared<TrajectoryReference>(path_as_trajectory(task, c.dt_s, 3.0)));
  }
  sim::Plant plant(sim::plant_settings(c.sim), c.sim.start[0], c.sim.start[1], c.sim.start[2]);
  Run r;
  r.log = sim::run_closed_loop(*mpc, plant, duration_s);
  double sum = 0.0, away_sum = 0.0;
  int n = 0, away_n = 0;
  if (!r.log.ticks.empty()) {
    r.first_s = r.log.ticks.front().result.progress_s;
    r.last_s = r.log.ticks.back().result.progress_s;
  }
  for (const sim::TickRow& t : r.log.ticks) {
    if (t.result.command.v > 0.0) r.forward_m += t.result.command.v * c.dt_s;
    if (!track && r.done_s < 0 && !c.task.closed && t.result.progress_s >= path.length() - 0.01)
      r.done_s = t.result.task_time_s;
    if (t.result.task_time_s < from_s) continue;
    const double d = path.distance(t.truth.x, t.truth.y);
    sum += d * d;
    ++n;
    r.max_contour = std::max(r.max_contour, d);
    bool away = true;
    for (const config::ObstacleConfig& o : c.obstacles) away = away && std::hypot(t.truth.x - o.x, t.truth.y - o.y) > o.r + away_m;
    if (away) {
      away_sum += d * d;
      ++away_n;
    }
  }
  r.rms_contour = n > 0 ? std::sqrt(sum / n) : 0.0;
  r.away_rms = away_n > 0 ? std::sqrt(away_sum / away_n) : 0.0;
  const Path::Pose end = path.pose(path.length());
  r.final_err = std::hypot(r.log.final_state.x - end.x, r.log.final_state.y - end.y);
  r.final_theta = std::fabs(wrap_angle(r.log.final_state.theta - end.theta));
  return r;
}



void report(const char* name, const std::string& plant, const Path& path, double speed, const Run& r, const Run& t) {
  std::printf("{\"case\": \"%s\", \"plant\": \"%s\", \"length_m\": %.3f, \"pf_rms_contour_mm\": %.2f, "
              "\"pf_max_contour_mm\": %.2f, \"tt_rms_contour_mm\": %.2f, \"pf_away_rms_mm\": %.2f, \"tt_away_rms_mm\": %.2f, "
              "\"final_mm\": %.2f, \"final_rad\": %.4f, \"done_s\": %.1f, \"length_over_speed_s\": %.1f, "
              "\"clearance_m\": %.3f, \"progress_over_speed_time\": %.3f}\n",
              name, plant.c_str(), path.length(), 1e3 * r.rms_contour, 1e3 * r.max_contour, 1e3 * t.rms_contour,
              1e3 * r.away_rms, 1e3 * t.away_rms, 1e3 * r.final_err, r.final_theta, r.done_s, path.length() / speed,
              r.log.min_clearance_m, (r.last_s - r.first_s) / (speed * r.log.ticks.size() * 0.2));
}

}  // namespace

// Closed paths: the second lap's contouring RMS, the progress made at the
// task speed, and (on the lagged plant) lower contouring RMS than tracking
// the same curve as a trajectory at the same speed. Open paths: the whole
// run's RMS, the end reached within 5 mm (the task tolerance's hold) in
// about length / speed.
TEST_CASE("path following: figure-eight, rounded rectangle (closed and open), a 90 deg corner", "[path]") {
  const std::string plant = GENERATE(as<std::string>{}, "perfect", "lagged");
  const bool lagged = plant == "lagged";
  struct Case {
    const char* name;
    Pts pts;
    bool closed;
    double speed;
    double rms_mm;  // bound on the contouring RMS (perfect, lagged)
    double rms_lagged_mm;
  };
  const Case cases[] = {{"figure-eight", figure8_points(), true, 0.22, 3.0, 6.0},
                        {"rounded rectangle, closed", rounded_rectangle(), true, 0.3, 6.0, 13.0},
                        {"rounded rectangle, open", rounded_rectangle(), false, 0.3, 4.0, 10.0},
                        {"corner route", corner_route(), false, 0.3, 4.0, 10.0}};
  for (const Case& k : cases) {
    const config::Config c = path_config(k.pts, k.closed, k.speed, plant);
    const Path path(k.pts, k.closed);
    const double lap = path.length() / k.speed;
    const double duration = k.closed ? 2.0 * lap : lap + 15.0;
    const Run r = run(c, duration, k.closed ? lap : 0.0);
    const Run t = k.closed ? run(c, duration, lap, true) : Run{};
    report(k.name, plant, path, k.speed, r, t);
    INFO(k.name << " on " << plant << ": contouring RMS " << r.rms_contour << " m (tracking " << t.rms_contour
                << "), max " << r.max_contour << ", final " << r.final_err << " m / " << r.final_theta << " rad, done "
                << r.done_s << " s of " << lap << ", progress " << r.first_s << " -> " << r.last_s);
    CHECK(r.log.commands_in_bounds);
    CHECK(r.rms_contour <= 1e-3 * (lagged ? k.rms_lagged_mm : k.rms_mm));
    CHECK(r.max_contour <= 0.03);
    if (k.closed) {
      // Two laps at about the task speed (it starts from rest and, on the
      // lagged drive, slows in the bends), and still going.
      CHECK(r.last_s - r.first_s >= (lagged ? 0.75 : 0.9) * k.speed * duration);
      CHECK(r.last_s - r.first_s <= 1.02 * k.speed * duration);
      if (lagged) CHECK(r.rms_contour < t.rms_contour);
    } else {
      CHECK(r.done_s > 0.0);
      CHECK(r.done_s <= lap + 12.0);  // from rest, and the stop at the end
      CHECK(r.final_err <= 0.005);
      CHECK(r.final_theta <= (lagged ? 0.04 : 0.02));
    }
  }
}

TEST_CASE("path following: joins at the nearest point, not the first", "[path]") {
  // Beside the bottom side of the closed rectangle, 1 m along it, facing along.
  config::Config c = path_config(rounded_rectangle(), true, 0.3, "perfect");
  c.sim.start = {1.0, -0.1, 0.0};
  const Path path(c.task.points, true);
  const Run r = run(c, 10.0, 5.0);
  INFO("first progress " << r.first_s << ", RMS after 5 s " << r.rms_contour);
  CHECK(std::fabs(r.first_s - 1.0) < 0.02);
  CHECK(r.rms_contour < 0.005);
  CHECK(r.last_s - r.first_s > 0.8 * 0.3 * 10.0);
}

TEST_CASE("path following: a reverse path is driven backwards to its end", "[path]") {
  config::Config c = path_config({{0.0, 0.0}, {0.75, 0.1}, {1.5, 0.0}}, false, 0.2, "perfect");
  c.task.reverse = true;
  c.sim.start = {0.0, 0.0, kPi};  // facing away from the path's direction
  const Path path(c.task.points, false);
  const Run r = run(c, path.length() / 0.2 + 15.0, 0.0);
  INFO("final " << r.final_err << " m / heading " << r.log.final_state.theta << ", RMS " << r.rms_contour);
  CHECK(r.forward_m <= 0.01);  // backwards all the way (the first tick's correction aside)
  CHECK(r.final_err <= 0.005);
  CHECK(std::fabs(wrap_angle(r.log.final_state.theta - (path.pose(path.length()).theta + kPi))) <= 0.02);
  CHECK(r.rms_contour < 0.01);
}

// tt-obst's circle as a closed path with its obstacle across it, with the
// default weights: the path ahead is blocked, so the progress keeps its pull
// and node N is not pinned to the path inside the obstacle (Ocp,
// kBlockedProgressFactor): the robot goes round, rejoins and keeps the task's
// pace. The check: after the obstacle (the ticks more than 0.6 m
// beyond its radius) the contouring RMS is below tracking's on both plants.
// While the path ahead is blocked the progress is held to the task's pace and
// node N, inside the obstacle, pulls at kBlockedTerminalFactor Q: the detour
// is then the tracker's, and the rejoin after it steeper than the tracker's
// (pulled at 1e4 Q to a point inside).
TEST_CASE("path following: the tt-obst circle with its obstacle: around it and back with the default weights and below tracking away from it",
          "[path][path-obstacle]") {
  const std::string plant = GENERATE(as<std::string>{}, "perfect", "lagged");
  config::Config c = path_config(obst_circle(), true, 0.225, plant);
  c.obstacles.push_back({0.663, -2.103, 0.5});
  REQUIRE(c.terminal_factor == config::Config{}.terminal_factor);
  REQUIRE(c.progress_weight == config::Config{}.progress_weight);
  const Path path(c.task.points, true);
  const double lap = path.length() / 0.225;
  const Run r = run(c, 2.0 * lap, lap);
  const Run t = run(c, 2.0 * lap, lap, true);
  report("tt-obst circle", plant, path, 0.225, r, t);
  INFO(plant << ": away RMS " << r.away_rms << " (tracking " << t.away_rms << "), whole lap " << r.rms_contour
             << " (" << t.rms_contour << "), progress " << r.last_s - r.first_s);
  CHECK(r.log.min_clearance_m >= 0.0);
  CHECK(r.log.commands_in_bounds);
  CHECK(r.max_contour > 0.05);                               // it left the path (the obstacle is across it)
  CHECK(r.last_s - r.first_s >= 0.9 * 0.225 * 2.0 * lap);    // kept the pace over both laps
  CHECK(r.away_rms < 0.005);                                 // back on the path away from the obstacle
  CHECK(r.away_rms < t.away_rms);                            // and below tracking there
  CHECK(r.rms_contour < t.rms_contour);                      // the second lap as a whole
}

// tt-figure8 (a 60 s lap of the figure-eight, config/scenarios/tt-figure8.json)
// beside the same curve as a closed path at its mean speed, 9.146 m / 60 s
// (config/scenarios/pf-tt-figure8.json), from tt-figure8's start pose, 0.106
// m off the curve: the contouring RMS over the lap and after the join (from
// 10 s), printed side by side; and the path with tt-figure8's own speed at
// each point (pf-tt-figure8.csv). Asserted: the path follower joins and stays
// within 3 mm RMS, makes about a lap, and with the trajectory's speeds is
// below the trajectory after the join on the lagged plant. Not asserted: at
// one speed it is not below it (the trajectory slows to 0.11 m/s in the
// lobes), nor over the whole lap (its join from the offset start is slower).
TEST_CASE("path following: tt-figure8 as a path task beside the trajectory task", "[path]") {
  const std::string plant = GENERATE(as<std::string>{}, "perfect", "lagged");
  const auto trajectory = read_trajectory_csv(std::string(NMPC_SOURCE_DIR) + "/config/scenarios/figure8.csv");
  const double lap = trajectory.back().t - trajectory.front().t;
  const Path probe(figure8_points(), true);
  const double speed = probe.length() / lap;
  config::Config c = path_config(figure8_points(), true, speed, plant);
  c.sim.start = {-0.1, 0.05, 0.6};
  const Run r = run(c, lap, 0.0);
  const Run t = run(c, lap, 0.0, true, 0.6, &trajectory);
  report("tt-figure8 as a path", plant, probe, speed, r, t);
  const Run r10 = run(c, lap, 10.0);
  const Run t10 = run(c, lap, 10.0, true, 0.6, &trajectory);
  report("tt-figure8 as a path, from 10 s", plant, probe, speed, r10, t10);
  INFO(plant << ": contouring RMS " << r.rms_contour << " m (trajectory " << t.rms_contour << "), from 10 s "
             << r10.rms_contour << " (" << t10.rms_contour << ")");
  // The same with tt-figure8's own speed at each point (pf-tt-figure8.csv).
  config::Config cs = c;
  for (std::size_t i = 0; i + 1 < trajectory.size(); ++i) cs.task.speeds.push_back(trajectory[i].v);
  const Run rs = run(cs, lap, 0.0);
  const Run rs10 = run(cs, lap, 10.0);
  report("tt-figure8 as a path, its speeds", plant, probe, speed, rs, t);
  report("tt-figure8 as a path, its speeds, from 10 s", plant, probe, speed, rs10, t10);
  CHECK(rs10.rms_contour < 0.003);
  if (plant == "lagged") CHECK(rs10.rms_contour < t10.rms_contour);  // after the join, below the trajectory's
  CHECK(r.log.commands_in_bounds);
  CHECK(r.max_contour <= 0.107);      // never further than the start's offset
  CHECK(r10.rms_contour < 0.003);     // joined
  CHECK(r.last_s - r.first_s >= 0.85 * probe.length());  // about a lap in the lap's time
}

// Per-point speeds: a 4 m straight route at 0.3 m/s for its first 2 m, then
// 0.1 m/s (x,y,speed). The progress rate, and the robot, follow the speed at
// the projected s: measured as the mean commanded speed over a stretch of each.
TEST_CASE("path following: per-point speeds, the desired speed at the projected s", "[path]") {
  const std::string plant = GENERATE(as<std::string>{}, "perfect", "lagged");
  Pts pts;
  std::vector<double> speeds;
  for (int i = 0; i <= 40; ++i) {
    pts.push_back({0.1 * i, 0.0});
    speeds.push_back(i <= 20 ? 0.3 : 0.1);
  }
  config::Config c = path_config(pts, false, 0.3, plant);
  c.task.speeds = speeds;
  auto mpc = make_controller(c);
  sim::Plant plant_(sim::plant_settings(c.sim), c.sim.start[0], c.sim.start[1], c.sim.start[2]);
  const sim::RunLog log = sim::run_closed_loop(*mpc, plant_, 40.0);
  double fast = 0, slow = 0;
  int nf = 0, ns = 0;
  for (const sim::TickRow& t : log.ticks) {
    if (t.truth.x > 0.8 && t.truth.x < 1.6) fast += t.result.command.v, ++nf;
    if (t.truth.x > 2.6 && t.truth.x < 3.4) slow += t.result.command.v, ++ns;
  }
  REQUIRE(nf > 0);
  REQUIRE(ns > 0);
  INFO(plant << ": mean v " << fast / nf << " on the 0.3 m/s stretch, " << slow / ns << " on the 0.1 m/s one; final x "
             << log.final_state.x);
  std::printf("{\"case\": \"per-point speeds\", \"plant\": \"%s\", \"fast_mean_v\": %.3f, \"slow_mean_v\": %.3f}\n",
              plant.c_str(), fast / nf, slow / ns);
  CHECK(log.commands_in_bounds);
  CHECK(fast / nf == Approx(0.3).margin(0.03));
  CHECK(slow / ns == Approx(0.1).margin(0.015));
  CHECK(std::hypot(log.final_state.x - 4.0, log.final_state.y) <= 0.005);  // and it still ends at the end
}


// The cold start of a path task started mid-path: the rollout guess follows
// the path from the projected s_0 (the nearest point) at the desired speed,
// not the time-parametrised curve from the path's start (which led the guess
// back to the first point). Measured: the first (cold) solve's iterations
// from 2 m along a straight route are those from its start (the same problem,
// shifted), and the first plan heads along the path.
TEST_CASE("path following: the cold start mid-path rolls out from the projected progress", "[path]") {
  const std::string plant = GENERATE(as<std::string>{}, "perfect", "lagged");
  Pts pts;
  for (int i = 0; i <= 50; ++i) pts.push_back({0.1 * i, 0.0});
  auto first_tick = [&](double x) {
    config::Config c = path_config(pts, false, 0.3, plant);
    c.sim.start = {x, -0.05, 0.0};
    auto mpc = make_controller(c);
    sim::Plant p(sim::plant_settings(c.sim), x, -0.05, 0.0);
    const sim::RunLog log = sim::run_closed_loop(*mpc, p, 1.0);
    REQUIRE(!log.ticks.empty());
    return log.ticks.front().result;
  };
  const TickResult at_start = first_tick(0.0), mid = first_tick(2.0);
  std::printf("{\"case\": \"cold start mid-path\", \"plant\": \"%s\", \"iterations_at_start\": %d, "
              "\"iterations_mid\": %d, \"v_mid\": %.3f}\n",
              plant.c_str(), at_start.solve.iterations, mid.solve.iterations, mid.command.v);
  INFO(plant << ": iterations from the start " << at_start.solve.iterations << ", from 2 m " << mid.solve.iterations
             << "; progress " << mid.progress_s);
  CHECK(mid.cold);
  CHECK(std::fabs(mid.progress_s - 2.0) < 0.02);  // joined at the nearest point
  CHECK(mid.solve.status == SolveStatus::Converged);
  CHECK(mid.solve.iterations <= at_start.solve.iterations + 1);
  CHECK(mid.command.v >= 0.0);
}


// tt-figure8 and pf-tt-figure8 as scripts/run_amrisim.sh runs them on AMRISim
// (the scenario files as shipped: nmpcd is not told the drive's dead time;
// 120 s, two laps of the path's time), here on the plant with AMRISim's
// Seekur Jr. drive (sim::mobilesim_profile(): 0.25 s from command to effect,
// 0.3 m/s^2, 100 deg/s^2). Contouring: the true pose's distance to the curve,
// over [10, 60) s, where both drive their first lap after the join, and over
// [60, 120) s, the path follower's second lap. tt-figure8's trajectory is one
// 60 s lap: over [60, 120) the tracker stands at its end, so a "second lap"
// score of it is mostly the contouring of a robot at rest (what made the path
// follower look 5-10x worse than tracking on AMRISim). Asserted: the tracker
// stands there; driving, the path follower is within 1.5x of the tracker
// (both are 4-5 mm off: the unmodelled dead time; AMRISim shows the same,
// docs/path-following.md); told the dead time (robot.dead_time_s), both drop
// below a quarter of that.
namespace {
struct DriveRun {
  double rms_first = 0, max_first = 0;    // [10, 60) s
  double rms_second = 0, max_second = 0;  // [60, 120) s
  double moved_second_m = 0;              // distance driven over [60, 120) s
};

DriveRun drive_scenario(const std::string& id, double told_dead_time_s) {
  config::Config c = config::load_file(std::string(NMPC_SOURCE_DIR) + "/config/scenarios/" + id + ".json");
  c.robot.dead_time_s = told_dead_time_s;
  const Path probe(figure8_points(), true);
  auto mpc = make_controller(c);
  sim::Plant plant(sim::mobilesim_profile(), c.sim.start[0], c.sim.start[1], c.sim.start[2]);
  const sim::RunLog log = sim::run_closed_loop(*mpc, plant, 120.0);
  DriveRun r;
  double s1 = 0, s2 = 0;
  int n1 = 0, n2 = 0;
  for (const sim::TickRow& t : log.ticks) {
    const double d = probe.distance(t.truth.x, t.truth.y);
    if (t.truth.t >= 10.0 && t.truth.t < 60.0) {
      s1 += d * d, ++n1;
      r.max_first = std::max(r.max_first, d);
    } else if (t.truth.t >= 60.0) {
      s2 += d * d, ++n2;
      r.max_second = std::max(r.max_second, d);
      r.moved_second_m += std::fabs(t.truth.v) * c.dt_s;
    }
  }
  r.rms_first = std::sqrt(s1 / std::max(n1, 1));
  r.rms_second = std::sqrt(s2 / std::max(n2, 1));
  return r;
}

void report_drive(const char* id, double told, const DriveRun& r) {
  std::printf("{\"case\": \"%s on the mobilesim drive\", \"dead_time_told_s\": %.2f, \"rms_10_60_mm\": %.2f, "
              "\"max_10_60_mm\": %.2f, \"rms_60_120_mm\": %.2f, \"max_60_120_mm\": %.2f, \"moved_60_120_m\": %.3f}\n",
              id, told, 1e3 * r.rms_first, 1e3 * r.max_first, 1e3 * r.rms_second, 1e3 * r.max_second, r.moved_second_m);
}
}  // namespace

TEST_CASE("path following: tt-figure8 and pf-tt-figure8 on AMRISim's drive, the dead time not told, side by side while both drive",
          "[path]") {
  const DriveRun pf = drive_scenario("pf-tt-figure8", 0.0), tt = drive_scenario("tt-figure8", 0.0);
  const DriveRun pf_told = drive_scenario("pf-tt-figure8", 0.25), tt_told = drive_scenario("tt-figure8", 0.25);
  report_drive("pf-tt-figure8", 0.0, pf);
  report_drive("tt-figure8", 0.0, tt);
  report_drive("pf-tt-figure8", 0.25, pf_told);
  report_drive("tt-figure8", 0.25, tt_told);
  const double lap_m = Path(figure8_points(), true).length();
  CHECK(tt.moved_second_m < 0.1 * lap_m);  // the one-lap trajectory has ended: the tracker stops and stands
  CHECK(pf.moved_second_m > 0.9 * lap_m);  // the path follower drives its second lap
  CHECK(pf.rms_first < 1.5 * tt.rms_first);
  CHECK(pf.rms_second < 1.5 * tt.rms_first);
  CHECK(pf_told.rms_second < 0.25 * pf.rms_second);  // the offset is the unmodelled dead time
  CHECK(tt_told.rms_first < 0.25 * tt.rms_first);
}
