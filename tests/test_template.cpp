// The shipped template (config/seekur-jr.json) knows the drive, and nmpcd says
// so when a config does not.
#include <catch2/catch.hpp>

#include <cmath>

#include "app/setup.hpp"
#include "config/config.hpp"
#include "sim/closed_loop.hpp"
#include "sim/plant.hpp"
#include "sim/score.hpp"
#include "sim/sim_setup.hpp"
#include "solver/reference.hpp"

using namespace nmpc;

namespace {
const std::string kTemplate = std::string(NMPC_SOURCE_DIR) + "/config/seekur-jr.json";
const std::string kScenarios = std::string(NMPC_SOURCE_DIR) + "/config/scenarios/";
}  // namespace

TEST_CASE("Template: seekur-jr.json ships the drive model, margin, estimator, goal tolerance and state file") {
  const config::Config c = config::load_file(kTemplate);
  CHECK(c.robot.clock == "realtime");
  CHECK(c.accel_v_mps2 == 0.3);        // what AMRISim's Seekur Jr. does (identified)
  CHECK(c.accel_omega_radps2 == 1.745);
  CHECK(c.robot.dead_time_s == 0.3);   // SIP cycle + the drive's latency: the safe end of 0.23 +- 0.07 s
  CHECK(c.obstacle_margin_m == 0.03);
  CHECK(c.estimator.type == "ekf");
  CHECK(c.task.tolerance[0] > 0.0);
  CHECK(c.task.tolerance[1] > 0.0);
  CHECK(c.state_file == "/var/lib/nmpcd/state.json");
  CHECK(config::drive_model_warning(c).empty());
  CHECK(config::config_warnings(c).empty());  // a user who copies the template gets no warning
}

TEST_CASE("Template: a clearance.soft_weight above 0 and below 1e4 gets one warning naming the key and value") {
  config::Config c = config::load_file(kTemplate);
  c.soft_obstacle_weight = 1000.0;
  const std::vector<std::string> w = config::config_warnings(c);
  REQUIRE(w.size() == 1);
  INFO(w[0]);
  CHECK(w[0].find(kTemplate + ": clearance.soft_weight = 1000.0 is below 1e4") == 0);
  CHECK(w[0] == config::soft_weight_warning(c));
  for (const double fine : {0.0, 1e4, 1e8}) {  // hard rows, the threshold, the default
    c.soft_obstacle_weight = fine;
    CHECK(config::soft_weight_warning(c).empty());
  }
}

TEST_CASE("Template: a config without the drive keys gets one warning naming the missing ones") {
  config::Config c = config::load_file(kScenarios + "ps-obst.json");
  const std::string all = config::drive_model_warning(c);
  INFO(all);
  CHECK(all.find("limits.accel_v_mps2, limits.accel_omega_radps2, robot.dead_time_s not set") != std::string::npos);
  CHECK(all.find(kScenarios + "ps-obst.json") == 0);
  CHECK(all.find('\n') == std::string::npos);
  c.accel_v_mps2 = 0.5;
  c.accel_omega_radps2 = 2.0;
  const std::string one = config::drive_model_warning(c);
  CHECK(one.find(": robot.dead_time_s not set") != std::string::npos);
  CHECK(one.find("accel") == std::string::npos);
}

namespace {
// The template's controller as shipped, with a scenario's task, obstacles and
// start (as an operator would set them over the control API); lockstep, so
// that the result does not depend on this machine's speed. The plant: dead
// time 0.25 s (a little shorter than the template tells: the side that costs little), the acceleration
// limits AMRISim's Seekur Jr. was identified with, ARIA's odometry resolution
// as noise.
config::Config template_on(const std::string& id) {
  config::Config c = config::load_file(kTemplate);
  const config::Config s = config::load_file(kScenarios + id + ".json");
  c.robot.clock = "lockstep";
  const auto tolerance = c.task.tolerance;
  c.task = s.task;
  if (c.task.type == config::TaskConfig::Type::Point) c.task.tolerance = tolerance;
  c.obstacles = s.obstacles;
  c.sim = s.sim;
  c.sim.plant = "mobilesim";
  c.sim.dead_time_s = 0.25;  // a little shorter than the template says
  c.sim.accel_v_mps2 = 0.3;
  c.sim.accel_omega_radps2 = 1.745;
  c.sim.noise_xy_m = 0.001;
  c.sim.noise_theta_rad = 0.0015;
  return c;
}
}  // namespace

TEST_CASE("Template: on a plant with AMRISim's Seekur Jr. drive, tt-map tracks within the AMRISim stage's limits") {
  const config::Config c = template_on("tt-map");
  auto mpc = make_controller(c);
  sim::Plant plant(sim::plant_settings(c.sim), c.sim.start[0], c.sim.start[1], c.sim.start[2]);
  const sim::RunLog log = sim::run_closed_loop(*mpc, plant, sim::scoring_duration_s(c));
  const sim::TrackScore t = sim::score_tracking(log, *make_reference(c.task), 2.0 * kPi / std::fabs(c.task.w0_radps));
  INFO("second lap RMS x / y / theta " << t.rms_x << " / " << t.rms_y << " / " << t.rms_theta);
  CHECK(log.commands_in_bounds);
  CHECK(t.rms_x <= 0.010);
  CHECK(t.rms_y <= 0.012);
  CHECK(t.rms_theta <= 0.020);
}

TEST_CASE("Template: on a plant with AMRISim's Seekur Jr. drive, ps-obst stays clear and ends at the goal") {
  const config::Config c = template_on("ps-obst");
  const auto tolerance = c.task.tolerance;
  auto mpc = make_controller(c);
  sim::Plant plant(sim::plant_settings(c.sim), c.sim.start[0], c.sim.start[1], c.sim.start[2]);
  const sim::RunLog log = sim::run_closed_loop(*mpc, plant, sim::scoring_duration_s(c));
  const sim::PlantState& f = log.final_state;
  const double err_pos = std::hypot(f.x - c.task.goal[0], f.y - c.task.goal[1]);
  const double err_theta = std::fabs(wrap_angle(f.theta - c.task.goal[2]));
  INFO("clearance " << log.min_clearance_m << " m, final error " << err_pos << " m, " << err_theta << " rad");
  CHECK(log.commands_in_bounds);
  CHECK(log.min_clearance_m >= 0.0);
  CHECK(err_pos <= 2 * tolerance[0]);  // the tolerance, and as much again for the estimate's error
  CHECK(err_theta <= 2 * tolerance[1]);
}
