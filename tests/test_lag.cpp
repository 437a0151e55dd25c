// The eight thesis experiments on lagging plants (the fake robot's mobilesim
// and lagged profiles, with pose noise), the controller's model set to match:
// dead time, acceleration limits, and for the lagged plant the actuated model.
// Lockstep and no wall-clock budget: the same result on any machine.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstdio>
#include <random>

#include "config/config.hpp"
#include "app/setup.hpp"
#include "sim/score.hpp"
#include "sim/sim_setup.hpp"
#include "sim/closed_loop.hpp"

using namespace nmpc;

namespace {

config::Config load(const std::string& id) {
  config::Config c = config::load_file(std::string(NMPC_SOURCE_DIR) + "/config/scenarios/" + id + ".json");
  REQUIRE(c.robot.clock == "lockstep");
  return c;
}

// The goal tolerance of the lag runs: half of the 10 mm / 0.02 rad asked of the final
// error, the other half left for the estimate's error and the stop.
constexpr double kTolXy = 0.005, kTolTheta = 0.01;
constexpr double kMargin = 0.04;  // clearance.margin_m of the lag runs (2 and 3 cm were not enough: README)

// The controller told what the plant is; `wrong` scales the dead time, the
// time constants and the acceleration limits it is told (1: the truth).
config::Config matched(config::Config c, const std::string& plant, bool ekf = true, double wrong = 1.0) {
  c.sim.plant = plant;
  const sim::PlantSettings p = sim::plant_settings(c.sim);
  c.robot.dead_time_s = wrong * p.dead_time_s;
  c.accel_v_mps2 = wrong * p.accel_v_mps2;
  c.accel_omega_radps2 = wrong * p.accel_omega_radps2;
  if (ekf) {
    c.estimator.type = "ekf";
    c.estimator.pose_sigma_m = std::max(p.noise_xy_m, 1e-3);
    c.estimator.heading_sigma_rad = std::max(p.noise_theta_rad, 1e-3);
    c.estimator.velocity_sigma = {0.01, 0.01};  // the fake robot reports v, omega (as encoders do)
  }
  if (p.tau_v_s > 0) {
    c.model.type = "actuated";
    c.model.tau_v_s = wrong * p.tau_v_s;
    c.model.tau_omega_s = wrong * p.tau_omega_s;
  }
  if (c.task.type == config::TaskConfig::Type::Point) c.task.tolerance = {kTolXy, kTolTheta};
  // Room for what the model does not know: the lagged plant also limits the
  // acceleration of its lagging velocities, which the actuated model does not.
  c.obstacle_margin_m = kMargin;
  return c;
}

struct Outcome {
  sim::RunLog log;
  double err_pos = 0, err_theta = 0;             // point
  sim::TrackScore track{};                        // circle
  bool accel_ok = true;
  double held_share = 0.0;  // share of the last 20 s of ticks that held the goal
};

int stalled_ticks(const sim::RunLog& log) {
  int n = 0;
  for (const sim::TickRow& t : log.ticks) n += t.result.stalled;
  return n;
}

Outcome run(const config::Config& c) {
  auto mpc = make_controller(c);
  sim::Plant plant(sim::plant_settings(c.sim), c.sim.start[0], c.sim.start[1], c.sim.start[2]);
  Outcome o;
  o.log = sim::run_closed_loop(*mpc, plant, sim::scoring_duration_s(c));
  if (c.task.type == config::TaskConfig::Type::Point) {
    const sim::PointScore s = sim::score_point(o.log, c.task.goal[0], c.task.goal[1], c.task.goal[2]);
    o.err_pos = std::hypot(s.err_x, s.err_y);
    o.err_theta = s.err_theta;
    // The hold is left when the estimate strays beyond twice the tolerance for
    // three ticks: with 5 mm of pose noise around a 5 mm tolerance that happens
    // now and then, and the robot re-solves from where it stands. Asserted is
    // that it stays stopped at the goal, not that the last tick held.
    const std::size_t n = std::min(o.log.ticks.size(), static_cast<std::size_t>(std::lround(20.0 / c.dt_s)));
    int held = 0;
    for (std::size_t i = o.log.ticks.size() - n; i < o.log.ticks.size(); ++i)
      held += o.log.ticks[i].result.status == TickStatus::Holding;
    o.held_share = n > 0 ? static_cast<double>(held) / static_cast<double>(n) : 0.0;
  } else {
    o.track = sim::score_tracking(o.log, *make_reference(c.task), 2.0 * kPi / std::fabs(c.task.w0_radps));
  }
  // Every command within accel dt of the one before (1e-9 of rounding); the
  // plant's limits when the controller was not told them. The brake is zero,
  // which the drive brakes from by itself (as from a STOP), and the command
  // after it ramps from the velocities the drive has reached when it acts:
  // the measured ones less what the drive brakes over the dead time at most.
  const sim::PlantSettings ps = sim::plant_settings(c.sim);
  const double av = c.accel_v_mps2 > 0 ? c.accel_v_mps2 : ps.accel_v_mps2;
  const double aw = c.accel_omega_radps2 > 0 ? c.accel_omega_radps2 : ps.accel_omega_radps2;
  const double bv = c.brake_v_mps2 > 0 ? c.brake_v_mps2 : av, bw = c.brake_omega_radps2 > 0 ? c.brake_omega_radps2 : aw;
  for (std::size_t i = 1; i < o.log.ticks.size(); ++i) {
    const sim::TickRow& before = o.log.ticks[i - 1];
    if (o.log.ticks[i].brakes) continue;
    const Command a = before.brakes ? Command{o.log.ticks[i].measured.v, o.log.ticks[i].measured.omega}
                                    : before.result.command;
    const double slack[2] = {before.brakes ? bv * c.robot.dead_time_s : 0.0, before.brakes ? bw * c.robot.dead_time_s : 0.0};
    const Command& b = o.log.ticks[i].result.command;
    if (std::fabs(b.v - a.v) > av * c.dt_s + slack[0] + 1e-9 || std::fabs(b.omega - a.omega) > aw * c.dt_s + slack[1] + 1e-9)
      o.accel_ok = false;
  }
  return o;
}

void check(const std::string& id, const std::string& plant, unsigned seed = 1) {
  config::Config c = matched(load(id), plant);
  c.sim.seed = seed;
  const Outcome o = run(c);
  INFO(id << " on " << plant << ", noise seed " << seed << ": final " << o.err_pos << " m / " << o.err_theta
          << " rad; RMS " << o.track.rms_x
          << " / " << o.track.rms_y << " / " << o.track.rms_theta << "; clearance " << o.log.min_clearance_m
          << "; fallbacks " << sim::score_timing(o.log).fallbacks << "; held " << o.held_share
          << " of the last 20 s");
  CHECK(o.log.commands_in_bounds);
  CHECK(o.accel_ok);
  CHECK(o.log.min_clearance_m >= 0.0);
  CHECK(stalled_ticks(o.log) == 0);  // reaching the goal (and holding there) is no stall
  CHECK(o.log.drive_faults == 0);    // the drive does what it is told: never a drive fault
  CHECK(o.log.drive_short_longest_s <= 0.5 * c.drive_fault_window_s);  // nor half way to one
  if (c.task.type == config::TaskConfig::Type::Point) {
    // 10 mm / 0.02 rad, on the true pose, stopped at the goal.
    CHECK(o.held_share >= 0.5);
    CHECK(o.err_pos <= 0.010);
    CHECK(o.err_theta <= 0.020);
  } else if (id != "tt-obst") {  // tt-obst's second lap holds the detour
    CHECK(o.track.rms_x <= 0.010);
    CHECK(o.track.rms_y <= 0.012);
    CHECK(o.track.rms_theta <= 0.020);
  }
}

}  // namespace

// The sanitizer build runs the two obstacle scenarios (clearance is the hard
// constraint); the Release build all eight.
// Point stabilization ends where the noise happens to leave it: three noise
// seeds each (one under the sanitizers).
#ifdef NMPC_SANITIZED
#define SCENARIOS {"ps-obst", "tt-obst"}
constexpr unsigned kSeeds = 1;
constexpr int kFields = 3;
#else
#define SCENARIOS {"ps-map", "ps-mocap", "ps-dgps", "ps-obst", "tt-map", "tt-mocap", "tt-dgps", "tt-obst"}
constexpr unsigned kSeeds = 3;
constexpr int kFields = 50;
#endif

void check_seeds(const std::string& id, const std::string& plant) {
  const unsigned seeds = id.rfind("ps-", 0) == 0 ? kSeeds : 1;
  for (unsigned seed = 1; seed <= seeds; ++seed) check(id, plant, seed);
}

TEST_CASE("Lagging plant (mobilesim: dead time, acceleration limits, noise): the thesis scenarios") {
  for (const char* id : SCENARIOS) {
    SECTION(id) { check_seeds(id, "mobilesim"); }
  }
}

TEST_CASE("Lagging plant (lagged: first-order lag, dead time, acceleration limits, noise): the thesis scenarios") {
  for (const char* id : SCENARIOS) {
    SECTION(id) { check_seeds(id, "lagged"); }
  }
}

// The controller's dead time, time constants and acceleration
// limits all off by -50 % or +50 % from the lagged plant's.
#ifdef NMPC_SANITIZED
#define WRONG {0.5}
#define WRONG_SCENARIOS {"ps-obst"}
#else
#define WRONG {0.5, 1.5}
#define WRONG_SCENARIOS {"ps-obst", "tt-obst"}
#endif

TEST_CASE("Lagging plant, wrong model (lag, dead time, limits off by 50 %): clear of the obstacles, within 2 cm") {
  for (const double wrong : WRONG) {
    for (const char* id : WRONG_SCENARIOS) {
      const config::Config c = matched(load(id), "lagged", true, wrong);
      const Outcome o = run(c);
      INFO(id << ", controller told x" << wrong << ": final " << o.err_pos << " m / " << o.err_theta
              << " rad; clearance " << o.log.min_clearance_m << "; fallbacks " << sim::score_timing(o.log).fallbacks);
      CHECK(o.log.commands_in_bounds);
      CHECK(o.log.min_clearance_m >= 0.0);
      CHECK(o.log.drive_faults == 0);  // a drive told 50 % wrong is still no drive fault
      if (c.task.type == config::TaskConfig::Type::Point) {
        CHECK(o.err_pos <= 0.02);
        CHECK(o.err_theta <= 0.04);
      }
    }
  }
}

// Fields of random obstacles across the route of ps-obst
// (3-5 circles, r_o 0.3-0.6 m, centres within 0.6 m of the straight line from
// start to goal, none within 0.3 m of the start or the goal), on the lagged
// plant with the matched controller, with and without pose noise. Asserted:
// clearance >= 0 on the true path at the plant's 1 ms steps, every command in
// bounds and within the acceleration limits. Whether the goal is reached is
// counted, not asserted (a field may close the way).
std::vector<config::ObstacleConfig> random_field(const config::Config& c, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> along(0.2, 0.8), across(-0.6, 0.6), radius(0.3, 0.6);
  const double sx = c.sim.start[0], sy = c.sim.start[1], gx = c.task.goal[0], gy = c.task.goal[1];
  const double len = std::hypot(gx - sx, gy - sy), ux = (gx - sx) / len, uy = (gy - sy) / len;
  const int count = 3 + static_cast<int>(seed % 3);
  std::vector<config::ObstacleConfig> field;
  while (static_cast<int>(field.size()) < count) {
    const double a = along(rng) * len, b = across(rng), r = radius(rng);
    config::ObstacleConfig o;
    o.x = sx + a * ux - b * uy, o.y = sy + a * uy + b * ux, o.r = r;
    if (std::hypot(o.x - sx, o.y - sy) < r + 0.3 || std::hypot(o.x - gx, o.y - gy) < r + 0.3) continue;
    field.push_back(o);
  }
  return field;
}

void check_fields(bool noise) {
  int reached = 0, ever_stalled = 0;
  double worst = std::numeric_limits<double>::infinity();
  for (int seed = 1; seed <= kFields; ++seed) {
    config::Config c = load("ps-obst");
    c.obstacles = random_field(c, static_cast<unsigned>(seed));
    if (!noise) c.sim.noise_xy_m = c.sim.noise_theta_rad = 0.0;
    c.sim.seed = static_cast<unsigned>(seed);
    c.sim.duration_s = 40.0;
    c = matched(c, "lagged");
    const Outcome o = run(c);
    INFO("field " << seed << (noise ? " with" : " without") << " noise: clearance " << o.log.min_clearance_m
                  << " m, final " << o.err_pos << " m");
    CHECK(o.log.min_clearance_m >= 0.0);
    CHECK(o.log.commands_in_bounds);
    CHECK(o.accel_ok);
    CHECK(o.log.drive_faults == 0);  // trapped in a field or not, the drive does what it is told
    worst = std::min(worst, o.log.min_clearance_m);
    const int stalled = stalled_ticks(o.log);
    if (o.err_pos <= 0.01) ++reached;
    else std::printf("  field %d %s noise: not reached, final %.3f m, stalled on %d ticks\n", seed, noise ? "with" : "without",
                     o.err_pos, stalled);
    // A robot trapped in a field is reported stalled; one at its goal does
    // not end stalled (on the way it may have been trapped for a while and
    // got out: then the flag cleared).
    const bool stalled_at_end = !o.log.ticks.empty() && o.log.ticks.back().result.stalled;
    if (o.err_pos <= 0.01) CHECK(!stalled_at_end);
    if (o.err_pos >= 0.5) CHECK(stalled > 0);
    if (stalled > 0) ++ever_stalled;
  }
  std::printf("random fields %s noise: %d of %d reached the goal within 1 cm in 40 s; least clearance %.4f m; "
              "%d stalled on some tick\n",
              noise ? "with" : "without", reached, kFields, worst, ever_stalled);
  CHECK(reached * 5 >= kFields * 4);  // and it drives: a robot that stood still would be "clear" too
}

// Two cases, so that ctest runs them side by side.
TEST_CASE("Lagging plant: random obstacle fields across the route stay clear, with pose noise") { check_fields(true); }
TEST_CASE("Lagging plant: random obstacle fields across the route stay clear, without noise") { check_fields(false); }

// The lag rows (ocp.hpp): a plan keeps every command within accel tau of the
// achieved velocity, so the drive's acceleration limit never cuts its lag
// short and the actuated model predicts what the lagged plant does. Without
// them ps-obst's plant was limited for a few seconds of the run (see README).
TEST_CASE("Lagging plant: the drive's acceleration limit never cuts the modelled lag short") {
  for (const char* id : {"ps-obst", "tt-obst", "ps-map"}) {
    config::Config c = matched(load(id), "lagged", false);
    c.sim.noise_xy_m = c.sim.noise_theta_rad = 0.0;
    const Outcome o = run(c);
    INFO(id << ": acceleration limit acting for " << o.log.accel_limited_s << " s; clearance "
            << o.log.min_clearance_m << " m");
    CHECK(o.log.accel_limited_s <= 0.01);  // ten of the plant's 1 ms steps: rounding at a switch
    CHECK(o.accel_ok);
  }
}

TEST_CASE("Lagging plant: the lag model is what keeps tt-obst clear and the commands within the drive's limits") {
  config::Config c = load("tt-obst");
  c.sim.plant = "mobilesim";
  const Outcome unmodelled = run(c);  // the controller believes its commands act at once
  const Outcome modelled = run(matched(c, "mobilesim"));
  INFO("clearance: " << unmodelled.log.min_clearance_m << " m unmodelled, " << modelled.log.min_clearance_m
                     << " m modelled");
  CHECK(unmodelled.log.min_clearance_m < 0.0);  // it clips the obstacle
  CHECK(!unmodelled.accel_ok);                   // and asks for jumps no drive can follow
  CHECK(modelled.log.min_clearance_m >= 0.0);
  CHECK(modelled.accel_ok);
  // A drive slower than the controller was told gains on its commands: slow, not blocked.
  CHECK(unmodelled.log.drive_faults == 0);
  CHECK(modelled.log.drive_faults == 0);
}

// No drive fault where the drive does what it is told, even when the
// controller is told nothing of it (no dead time, no limits, no lag: it asks
// for jumps, and the drive ramps behind them): the thesis scenarios on both
// lagging plants (with the drive told: the two cases above). Asserted: no
// fault, and no shortfall over the threshold lasting 0.6 of the window
// (printed: the largest shortfall and the longest such run, 0.5 s at most).
TEST_CASE("Drive fault: never raised on the lagging plants with the drive not told", "[drive_fault]") {
  for (const char* plant : {"mobilesim", "lagged"})
    for (const char* id : SCENARIOS) {
      config::Config c = load(id);
      c.sim.plant = plant;
      const Outcome o = run(c);
      std::printf("drive shortfall %s on %s, drive not told: peak %.3f m/s %.3f rad/s, longest over the threshold "
                  "%.2f s\n",
                  id, plant, o.log.drive_shortfall_peak[0], o.log.drive_shortfall_peak[1], o.log.drive_short_longest_s);
      INFO(id << " on " << plant);
      CHECK(o.log.drive_faults == 0);
      CHECK(o.log.drive_short_longest_s <= 0.6 * c.drive_fault_window_s);
    }
}

// A drive that does not move as commanded (solver/drive_fault.hpp), in the
// lockstep loop as nmpcd runs it: ps-obst on the lagged plant, its three
// obstacles gone from the config and put in the plant as blocks (sim.blocks:
// the robot stops dead against one). The robot drives into the third; the
// fault is raised within 2 s of the touch and from 2 s after it no command of
// more than 0.05 m/s goes out. Then a goal 1 m behind the robot: the plan's
// first command reverses, away from the block, and clears the fault; the robot
// gets there. With the detection off the same run pushes at the block.
TEST_CASE("Drive fault (lockstep): braked within 2 s of touching a block nobody told, cleared by a motion away",
          "[drive_fault]") {
  const bool enabled = GENERATE(true, false);
  config::Config c = matched(load("ps-obst"), "lagged");
  for (const auto& o : c.obstacles) c.sim.blocks.push_back({o.x, o.y, o.r, 0.0, 0.0, 0.0});
  c.obstacles.clear();
  c.drive_fault = enabled;
  auto mpc = make_controller(c);
  sim::Plant plant(sim::plant_settings(c.sim), c.sim.start[0], c.sim.start[1], c.sim.start[2]);
  sim::ClosedLoop loop(*mpc, plant);
  const int ticks = static_cast<int>(std::lround(15.0 / c.dt_s));
  for (int i = 0; i < ticks; ++i) loop.step();
  const double touched = plant.first_blocked_t();
  REQUIRE(std::isfinite(touched));
  double pushed = 0.0;
  for (const sim::TickRow& r : loop.log().ticks)
    if (r.measured.t >= touched + 2.0) pushed = std::max(pushed, r.result.command.v);
  const double raised = loop.log().first_drive_fault_t;
  INFO("detection " << (enabled ? "on" : "off") << ": touched at " << touched << " s, fault at " << raised
                    << " s, largest command from 2 s after the touch " << pushed << " m/s");
  if (!enabled) {
    CHECK(pushed > 0.3);  // what the property below excludes
    return;
  }
  std::printf("drive fault (ClosedLoop, lagged plant): touched at %.3f s, raised at %.3f s (%.2f s later)\n", touched,
              raised, raised - touched);
  CHECK(raised >= touched);
  CHECK(raised - touched <= 2.0);
  CHECK(loop.log().drive_faults == 1);
  CHECK(pushed <= 0.05);
  CHECK(loop.drive_fault().active());
  CHECK(loop.drive_fault().fault().blocked[0] == 1);
  // Away: a goal 1 m straight behind.
  const sim::PlantState p = plant.truth();
  config::TaskConfig back = c.task;
  back.goal = {p.x - std::cos(p.theta), p.y - std::sin(p.theta), p.theta};
  mpc->set_reference(make_reference(back));
  double cleared = std::numeric_limits<double>::quiet_NaN();
  for (int i = 0; i < ticks; ++i) {
    const sim::TickRow& r = loop.step();
    if (std::isnan(cleared) && !r.result.drive_fault) cleared = r.measured.t;
  }
  INFO("cleared at " << cleared << " s; final " << plant.truth().x << ", " << plant.truth().y);
  CHECK(std::isfinite(cleared));
  CHECK(!loop.drive_fault().active());
  CHECK(loop.log().drive_faults == 1);
  CHECK(std::hypot(plant.truth().x - back.goal[0], plant.truth().y - back.goal[1]) < 0.05);
}

// The stall signal: random field 25 traps the robot in a notch of its wall
// of discs (with either guess, with and without noise). From the tick it
// comes to rest there (the last tick further than kStallMoveM from where it
// ends) the controller reports `stalled` within the window and a few ticks,
// and keeps reporting it to the end, with stalled_s growing.
TEST_CASE("Lagging plant: a robot trapped in front of a wall of discs is reported stalled within the window",
          "[stall]") {
  config::Config c = load("ps-obst");
  c.obstacles = random_field(c, 25);
  c.sim.noise_xy_m = c.sim.noise_theta_rad = 0.0;
  c.sim.seed = 25;
  c.sim.duration_s = 30.0;
  c = matched(c, "lagged");
  const Outcome o = run(c);
  const auto& ticks = o.log.ticks;
  REQUIRE(!ticks.empty());
  const sim::PlantState end = ticks.back().truth;
  double rest_t = ticks.front().result.t_s;
  for (const sim::TickRow& t : ticks)
    if (std::hypot(t.truth.x - end.x, t.truth.y - end.y) > MpcController::kStallMoveM) rest_t = t.result.t_s;
  double set_t = -1.0;
  for (const sim::TickRow& t : ticks)
    if (t.result.stalled && set_t < 0.0) set_t = t.result.t_s;
  bool stays = set_t >= 0.0;
  for (const sim::TickRow& t : ticks)
    if (t.result.t_s >= set_t && !t.result.stalled) stays = false;
  const double window = mpc_settings(c).stall_window_s;
  INFO("final " << o.err_pos << " m; at rest from t = " << rest_t << " s, stalled from " << set_t
                << " s, stalled_s at the end " << ticks.back().result.stalled_s << " s");
  REQUIRE(o.err_pos > 1.0);  // the trap this is about
  CHECK(set_t >= 0.0);
  CHECK(set_t <= rest_t + window + 3 * c.dt_s);
  CHECK(stays);
  CHECK(ticks.back().result.stalled_s >= ticks.back().result.t_s - set_t + window - 1e-9);
}
