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

using namespace nmpc;

namespace {

using Pts = std::vector<std::array<double, 2>>;

Pts figure8_points() {
  Pts out;
  for (const auto& s : read_trajectory_csv(std::string(NMPC_SOURCE_DIR) + "/config/scenarios/figure8.csv"))
    out.push_back({s.x, s.y});
  out.pop_back();  // the last sample repeats the first
  return out;
}

Pts rounded_rectangle(double w = 2.0, double h = 1.0, double r = 0.5) {
  Pts out;
  auto line = [&](double x0, double y0, double x1, double y1) {
    const int n = static_cast<int>(std::ceil(std::hypot(x1 - x0, y1 - y0) / 0.1 - 1e-9));
    for (int i = 0; i < n; ++i) out.push_back({x0 + (x1 - x0) * i / n, y0 + (y1 - y0) * i / n});
  };
  auto arc = [&](double cx, double cy, double a0) {
    for (int i = 0; i < 8; ++i) {
      const double a = a0 + 0.5 * kPi * i / 8;
      out.push_back({cx + r * std::cos(a), cy + r * std::sin(a)});
    }
  };
  line(0, 0, w - 2 * r, 0);
  arc(w - 2 * r, r, -0.5 * kPi);
  line(w - r, r, w - r, h - r);
  arc(w - 2 * r, h - r, 0.0);
  line(w - 2 * r, h, 0, h);
  arc(0, h - r, 0.5 * kPi);
  line(-r, h - r, -r, r);
  arc(0, r, kPi);
  return out;
}

// tt-obst's circle (thesis 5.4), clockwise from its top, as points.
[[maybe_unused]] Pts obst_circle() {
  Pts out;
  for (int i = 0; i < 64; ++i) {
    const double a = 2.0 * kPi * i / 64;
    out.push_back({0.3301 + 1.5 * std::sin(a), -0.4489 + 1.5 * std::cos(a)});
  }
  return out;
}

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
};

// from_s: the scored ticks start at this task time.
Run run(const config::Config& c, double duration_s, double from_s, bool track = false,
        bool unused = false) {
  (void)unused;
  const Path path(c.task.points, c.task.closed);
  auto mpc = make_controller(c);
  if (track) {
    const PathTask task{std::make_shared<Path>(path), c.task.speed_mps, c.task.reverse};
    mpc->set_reference(std::make_shared<TrajectoryReference>(path_as_trajectory(task, c.dt_s, 3.0)));
  }
  sim::Plant plant(sim::plant_settings(c.sim), c.sim.start[0], c.sim.start[1], c.sim.start[2]);
  Run r;
  r.log = sim::run_closed_loop(*mpc, plant, duration_s);
  double sum = 0.0;
  int n = 0;
  for (const sim::TickRow& t : r.log.ticks) {
    if (!track && r.done_s < 0 && !c.task.closed && t.result.progress_s >= path.length() - 0.01)
      r.done_s = t.result.task_time_s;
    if (t.result.task_time_s < from_s) continue;
    const double d = path.distance(t.truth.x, t.truth.y);
    sum += d * d;
    ++n;
    r.max_contour = std::max(r.max_contour, d);
  }
  r.rms_contour = n > 0 ? std::sqrt(sum / n) : 0.0;
  if (std::getenv("PATH_DEBUG") && mpc->has_plan()) {
    const int N = mpc->ocp().layout().N;
    std::printf("plan x0 %.4f %.4f x_N %.4f %.4f s0 %.4f\n", mpc->plan_state(0)[0], mpc->plan_state(0)[1],
                mpc->plan_state(N)[0], mpc->plan_state(N)[1], mpc->ocp().progress_start());
  }
  if (std::getenv("PATH_DEBUG"))
    for (std::size_t i = r.log.ticks.size() > 30 ? r.log.ticks.size() - 30 : 0; i < r.log.ticks.size(); i += 3) {
      const sim::TickRow& t = r.log.ticks[i];
      std::printf("t %.1f s %.4f L %.4f status %s cmd %.4f %.4f truth %.4f %.4f lag %.4f\n", t.result.task_time_s,
                  t.result.progress_s, path.length(), to_string(t.result.status), t.result.command.v,
                  t.result.command.omega, t.truth.x, t.truth.y, t.result.lag_m);
    }
  const Path::Pose end = path.pose(path.length());
  r.final_err = std::hypot(r.log.final_state.x - end.x, r.log.final_state.y - end.y);
  r.final_theta = std::fabs(wrap_angle(r.log.final_state.theta - end.theta));
  return r;
}

}  // namespace

TEST_CASE("path following: closed-loop figures", "[path]") {
  const std::string plant = GENERATE(as<std::string>{}, "perfect", "lagged");
  struct Case {
    const char* name;
    Pts pts;
    bool closed;
    double speed;
  };
  const Case cases[] = {{"figure-eight", figure8_points(), true, 0.22},
                        {"rounded rectangle, closed", rounded_rectangle(), true, 0.3},
                        {"rounded rectangle, open", rounded_rectangle(), false, 0.3}};
  for (const Case& k : cases) {
    const config::Config c = path_config(k.pts, k.closed, k.speed, plant);
    const Path path(k.pts, k.closed);
    const double lap = path.length() / k.speed;
    const Run r = run(c, k.closed ? 2.0 * lap : lap + 15.0, k.closed ? lap : 0.0);
    const Run t = k.closed ? run(c, 2.0 * lap, lap, true) : Run{};
    std::printf("{\"case\": \"%s\", \"plant\": \"%s\", \"length_m\": %.3f, \"pf_rms_contour_mm\": %.2f, \"pf_max_contour_mm\": %.2f, "
                "\"tt_rms_contour_mm\": %.2f, \"final_mm\": %.2f, \"final_rad\": %.4f, \"done_s\": %.1f, \"length_over_speed_s\": %.1f, "
                "\"clearance\": %.3f}\n",
                k.name, plant.c_str(), path.length(), 1e3 * r.rms_contour, 1e3 * r.max_contour, 1e3 * t.rms_contour,
                1e3 * r.final_err, r.final_theta, r.done_s, lap, r.log.min_clearance_m);
  }
}
