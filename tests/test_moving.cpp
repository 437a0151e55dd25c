// Moving obstacles in closed loop (lockstep, real Ipopt): the true obstacles
// move, the controller is fed what a sensor sees at every status time (a new
// set, same ids, centres stamped then), and the clearance is measured over
// every fine integration step against each obstacle's true position at that
// instant. Perfect and lagging plants (sim/plant.hpp's profiles, the
// controller told what the plant is), with and without pose noise.
//
// Each property is also shown to fail when its ingredient is taken away: the
// same run with the motion hidden from the controller (it is fed vx = vy = 0,
// a static disc that jumps every tick) enters the obstacle.
//
// These discs keep to their lines (a cart, a robot that shares its plan), and
// the sensor says so (motion bounds zero: world.hpp), so the check of every
// command predicts them on their lines; people who turn without telling, and
// the reach the check then keeps from them, are the crowd tests' (test_crowd.cpp).
#include <catch2/catch.hpp>

#include <cmath>
#include <cstdio>
#include <random>
#include <cstring>

#include "app/setup.hpp"
#include "config/config.hpp"
#include "sim/closed_loop.hpp"
#include "solver/command_check.hpp"
#include "sim/score.hpp"
#include "sim/sim_setup.hpp"
#include "solver/command_check.hpp"

using namespace nmpc;

namespace {

constexpr double kTolXy = 0.005, kTolTheta = 0.01;  // task.tolerance of every run
constexpr double kMargin = 0.04;                    // clearance.margin_m (as the lag runs: README)

struct Setup {
  std::string plant = "perfect";  // perfect | lagged
  bool noise = false;             // 5 mm / 5 mrad pose noise (with an EKF)
  unsigned seed = 1;
};

std::string describe(const Setup& s) {
  return s.plant + (s.noise ? " plant, pose noise" : " plant, no noise") + ", seed " + std::to_string(s.seed);
}

// A point task from start to goal, no obstacles of its own (the field's come
// through set_world), the controller matched to the plant.
config::Config make_config(const Setup& su, std::array<double, 3> start, std::array<double, 3> goal) {
  config::Config c = config::load_file(std::string(NMPC_SOURCE_DIR) + "/config/scenarios/ps-obst.json");
  c.obstacles.clear();
  c.task.goal = goal;
  c.task.tolerance = {kTolXy, kTolTheta};
  c.sim.start = start;
  c.sim.plant = su.plant;
  c.sim.seed = su.seed;
  c.sim.noise_xy_m = su.noise ? 0.005 : 0.0;
  c.sim.noise_theta_rad = su.noise ? 0.005 : 0.0;
  const sim::PlantSettings p = sim::plant_settings(c.sim);
  if (su.plant != "perfect") {
    c.robot.dead_time_s = p.dead_time_s;
    c.accel_v_mps2 = p.accel_v_mps2;
    c.accel_omega_radps2 = p.accel_omega_radps2;
    c.model.type = "actuated";
    c.model.tau_v_s = p.tau_v_s;
    c.model.tau_omega_s = p.tau_omega_s;
  }
  if (su.noise || su.plant != "perfect") {
    c.estimator.type = "ekf";
    c.estimator.pose_sigma_m = std::max(p.noise_xy_m, 1e-3);
    c.estimator.heading_sigma_rad = std::max(p.noise_theta_rad, 1e-3);
    c.estimator.velocity_sigma = {0.01, 0.01};
  }
  c.obstacle_margin_m = kMargin;
  return c;
}

// A sensor that reports each disc as keeping to its line.
sim::SensorSettings line_keeping() {
  sim::SensorSettings s;
  s.max_speed = 0.0;  // no faster than it goes
  s.max_accel = 0.0;  // on its line
  s.velocity_error = 0.0;  // as reported
  return s;
}

struct Outcome {
  sim::RunLog log;
  double err_pos = 0, err_theta = 0;
  int holds_left = 0;  // ticks where a hold ended (Holding, then not)
};

Outcome run(const Setup& su, std::array<double, 3> start, std::array<double, 3> goal,
            std::vector<sim::TrueObstacle> obstacles, double duration_s, sim::SensorSettings sensor = line_keeping(),
            bool yield = true) {
  config::Config c = make_config(su, start, goal);
  c.yield = yield;
  auto mpc = make_controller(c);
  sim::Plant plant(sim::plant_settings(c.sim), start[0], start[1], start[2]);
  sim::ObstacleField field(std::move(obstacles), su.seed);
  Outcome o;
  o.log = sim::run_closed_loop(*mpc, plant, duration_s, &field, sensor);
  const sim::PointScore s = sim::score_point(o.log, goal[0], goal[1], goal[2]);
  o.err_pos = std::hypot(s.err_x, s.err_y);
  o.err_theta = s.err_theta;
  for (std::size_t i = 1; i < o.log.ticks.size(); ++i)
    o.holds_left += o.log.ticks[i - 1].result.status == TickStatus::Holding &&
                    o.log.ticks[i].result.status != TickStatus::Holding;
  return o;
}

// The final error the task must reach: the tolerance on the true pose, and
// with pose noise twice it (the hold is entered on the estimate, which is
// a few mm off the truth: the lag runs' 10 mm).
double final_bound(const Setup& su) { return su.noise ? 2.0 * kTolXy : kTolXy; }

void check_case(const char* name, const Setup& su, const Outcome& o) {
  INFO(name << ", " << describe(su) << ": min true clearance " << o.log.min_clearance_m << " m, final error "
            << o.err_pos << " m / " << o.err_theta << " rad");
  CHECK(o.log.commands_in_bounds);
  CHECK(o.log.min_clearance_m >= 0.0);
  CHECK(o.err_pos <= final_bound(su));
  // Waiting for an obstacle to cross (or pass) is no stall (MpcController::update_stall).
  CHECK(std::none_of(o.log.ticks.begin(), o.log.ticks.end(), [](const sim::TickRow& t) { return t.result.stalled; }));
  std::printf("  %-10s %-34s clearance %+.4f m  final %.4f m\n", name, describe(su).c_str(), o.log.min_clearance_m,
              o.err_pos);
}

const Setup kSetups[] = {{"perfect", false}, {"perfect", true}, {"lagged", false}, {"lagged", true}};

// The robot drives from the origin to (6, 0) facing +x.
constexpr std::array<double, 3> kStart{0.0, 0.0, 0.0}, kGoal{6.0, 0.0, 0.0};

// Crossing: a disc from the right side at 0.4 m/s whose path meets the
// robot's where the robot would be if it drove straight on.
std::vector<sim::TrueObstacle> crossing() { return {{3.0, -2.4, 0.5, 0.0, 0.4, 0.0, 1}}; }
// Head-on: towards the robot along its line, slightly off it.
std::vector<sim::TrueObstacle> head_on() { return {{9.0, 0.1, 0.5, -0.4, 0.0, 0.0, 1}}; }
// Overtaken: slower ahead on the robot's line, drifting off it (it passes
// the goal 0.19 m clear of the held robot).
std::vector<sim::TrueObstacle> overtaken() { return {{1.5, 0.05, 0.4, 0.1, 0.012, 0.0, 1}}; }
// The first time the robot is ahead of the overtaken obstacle by its radius (-1: never).
double overtook_at(const sim::RunLog& log) {
  for (const sim::TickRow& r : log.ticks)
    if (r.truth.x > 1.5 + 0.1 * r.truth.t + 0.4) return r.truth.t;
  return -1.0;
}

}  // namespace

TEST_CASE("Moving obstacles: crossing at 0.4 m/s, head-on, overtaken: true clearance >= 0 and the goal reached",
          "[moving]") {
  std::printf("moving obstacles (true clearance over every 1 ms step, final error on the true pose):\n");
  for (const Setup& su : kSetups) {
    check_case("crossing", su, run(su, kStart, kGoal, crossing(), 40.0));
    check_case("head-on", su, run(su, kStart, kGoal, head_on(), 50.0));
    const Outcome o = run(su, kStart, kGoal, overtaken(), 60.0);
    check_case("overtaken", su, o);
    INFO(describe(su));
    CHECK(overtook_at(o.log) > 0.0);   // it went past, not behind it all the way
    CHECK(overtook_at(o.log) < 10.0);
  }
}

TEST_CASE("Moving obstacles: the same runs with the motion hidden from the controller enter the obstacle",
          "[moving]") {
  // What makes these runs safe is the prediction: fed each obstacle as a
  // static disc where it is at every status (what nmpcd did before obstacles
  // could move), the robot plans past where the obstacle is, not where it
  // will be, and is hit. (Overtaking a slower obstacle that moves away is
  // safe either way; an obstacle from behind is shown to need the prediction
  // by the held robot's test below.)
  sim::SensorSettings hidden = line_keeping();
  hidden.hide_motion = true;
  for (const Setup& su : {Setup{"perfect", false}, Setup{"lagged", false}}) {
    INFO(describe(su));
    const Outcome cross_seen = run(su, kStart, kGoal, crossing(), 40.0);
    const Outcome cross_blind = run(su, kStart, kGoal, crossing(), 40.0, hidden);
    const Outcome head_seen = run(su, kStart, kGoal, head_on(), 50.0);
    const Outcome head_blind = run(su, kStart, kGoal, head_on(), 50.0, hidden);
    std::printf("  motion hidden, %-26s crossing %+.4f m (seen %+.4f), head-on %+.4f m (seen %+.4f)\n",
                describe(su).c_str(), cross_blind.log.min_clearance_m, cross_seen.log.min_clearance_m,
                head_blind.log.min_clearance_m, head_seen.log.min_clearance_m);
    CHECK(cross_seen.log.min_clearance_m >= 0.0);
    CHECK(cross_blind.log.min_clearance_m < 0.0);
    CHECK(head_seen.log.min_clearance_m >= 0.0);
    CHECK(head_blind.log.min_clearance_m < 0.0);
  }
}
TEST_CASE("A held robot that an obstacle walks towards leaves the hold, keeps clear, and returns to its goal",
          "[moving]") {
  // The robot starts at its goal (held from the first tick without noise); a
  // disc comes through the goal, from the side at 0.3 m/s or from behind at
  // 0.25 m/s.
  const std::array<double, 3> g{3.0, 0.0, 0.0};
  const std::vector<sim::TrueObstacle> from_side{{3.0, -3.5, 0.5, 0.0, 0.3, 0.0, 1}};
  const std::vector<sim::TrueObstacle> from_behind{{0.0, 0.02, 0.5, 0.25, 0.0, 0.0, 1}};
  sim::SensorSettings hidden = line_keeping();
  hidden.hide_motion = true;
  for (const Setup& su : kSetups)
    for (const auto* obs : {&from_side, &from_behind}) {
      const char* name = obs == &from_side ? "held, side" : "held, back";
      const Outcome o = run(su, g, g, *obs, 45.0);
      check_case(name, su, o);
      INFO(name << ", " << describe(su));
      CHECK(o.log.ticks.back().result.status == TickStatus::Holding);  // back at the goal, holding
      if (!su.noise) {
        CHECK(o.log.ticks.front().result.status == TickStatus::Holding);
        CHECK(o.holds_left >= 1);  // it left the hold for the obstacle
        // Blind to the motion the hold never sees it coming: the robot is hit where it stands.
        const Outcome blind = run(su, g, g, *obs, 45.0, hidden);
        std::printf("  %-10s %-34s motion hidden: clearance %+.4f m\n", name, describe(su).c_str(),
                    blind.log.min_clearance_m);
        CHECK(blind.log.min_clearance_m < 0.0);
      }
    }
}

// A field of 20 random constant-velocity discs (0.25 to 0.5 m, 0.1 to 0.4 m/s,
// any direction) around the way from the start to the goal, drawn so that
// none starts within 1.5 m of the robot and none comes within its radius
// plus 0.6 m of the goal after 25 s (the task can end). Release: 20 seeds x
// the four setups; the sanitizer build runs 2 seeds.
#ifdef NMPC_SANITIZED
constexpr unsigned kFieldSeeds = 2;
#else
constexpr unsigned kFieldSeeds = 20;
#endif

std::vector<sim::TrueObstacle> random_field(unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> ux(-1.0, 7.0), uy(-4.0, 4.0), ur(0.25, 0.5), us(0.1, 0.4), ua(-kPi, kPi);
  std::vector<sim::TrueObstacle> out;
  while (out.size() < 20) {
    sim::TrueObstacle o;
    o.x = ux(rng), o.y = uy(rng), o.r = ur(rng);
    const double sp = us(rng), a = ua(rng);
    o.vx = sp * std::cos(a), o.vy = sp * std::sin(a);
    o.id = static_cast<long>(out.size()) + 10;
    if (std::hypot(o.x - kStart[0], o.y - kStart[1]) < o.r + 1.5) continue;
    // Closest approach to the goal over t >= 25 s.
    const double x25 = o.x + 25.0 * o.vx - kGoal[0], y25 = o.y + 25.0 * o.vy - kGoal[1];
    const double tc = std::max(0.0, -(x25 * o.vx + y25 * o.vy) / (sp * sp));
    if (std::hypot(x25 + tc * o.vx, y25 + tc * o.vy) < o.r + 0.6) continue;
    out.push_back(o);
  }
  return out;
}

TEST_CASE("A field of 20 random moving obstacles over 20 seeds: true clearance >= 0 and the goal reached",
          "[moving][field]") {
  for (const Setup& base : kSetups) {
    double worst = 1e9, worst_err = 0.0;
    for (unsigned seed = 1; seed <= kFieldSeeds; ++seed) {
      Setup su = base;
      su.seed = seed;
      const Outcome o = run(su, kStart, kGoal, random_field(seed), 45.0);
      INFO("field, " << describe(su) << ": min true clearance " << o.log.min_clearance_m << " m, final error "
                     << o.err_pos << " m");
      CHECK(o.log.commands_in_bounds);
      CHECK(o.log.min_clearance_m >= 0.0);
      CHECK(o.err_pos <= final_bound(su));
      worst = std::min(worst, o.log.min_clearance_m);
      worst_err = std::max(worst_err, o.err_pos);
    }
    std::printf("  field      %-26s (%u seeds) worst clearance %+.4f m, worst final %.4f m\n",
                (base.plant + (base.noise ? ", noise" : ", no noise")).c_str(), kFieldSeeds, worst, worst_err);
  }
}

TEST_CASE("Walker: a disc that turns every 4 s without telling, crossing the robot's way (reported, not bounded)",
          "[moving][walker]") {
  // The controller predicts a straight line; every 4 s the walker turns by 45
  // to 135 degrees. Nothing bounds what an unannounced turn does within the
  // reaction time, so only what the run did is printed; asserted is that the
  // controller never sends a command outside its bounds and still ends the task.
#ifdef NMPC_SANITIZED
  constexpr unsigned kWalkerSeeds = 1;
#else
  constexpr unsigned kWalkerSeeds = 5;
#endif
  for (const Setup& su : kSetups)
    for (unsigned seed = 1; seed <= kWalkerSeeds; ++seed) {
      Setup s = su;
      s.seed = seed;
      std::vector<sim::TrueObstacle> walker{{3.0, -1.5, 0.5, 0.0, 0.4, 4.0, 1}};
      sim::SensorSettings sensor;  // a walker: a person's bounds (the default for a moving obstacle of no kind)
      sensor.noise_xy_m = 0.01;
      sensor.seed = seed;
      const Outcome o = run(s, kStart, kGoal, walker, 60.0, sensor);
      // What the controller did on the ticks within 0.2 m of the walker's true rim.
      int near = 0, failed = 0, slack = 0;
      for (const sim::TickRow& r : o.log.ticks) {
        if (r.result.min_clearance_m > 0.2) continue;  // as the controller saw it (the sensed centre)
        ++near;
        failed += r.result.status == TickStatus::Braking || r.result.status == TickStatus::Fallback;
        slack += r.result.plan_slack > MpcController::kSlackTolerance;
      }
      std::printf("  walker     %-34s clearance %+.4f m, inside %d times for %.2f s, final %.4f m; "
                  "%d ticks within 0.2 m: %d failed/fallback, %d with a plan entering the margin\n",
                  describe(s).c_str(), o.log.min_clearance_m, o.log.violations, o.log.violated_s, o.err_pos, near,
                  failed, slack);
      CHECK(o.log.commands_in_bounds);
    }
}


namespace {

// Five walkers crossing the robot's way (0.3-0.6 m/s, turning by 45-135
// degrees every 4-8 s), the perfect plant, no noise. Every command goes
// through the one check of outgoing commands (the lockstep loop runs it as
// nmpcd does; the passive-safety rule: no obstacle may be able to cover the
// robot before it is at rest); refused: `sent` refused, stale_world or
// replay_refused.
struct CrowdRun {
  int plans = 0, refused = 0;
  int inside_reach = 0;  // ticks with a walker within its grown radius (base + cap) of the robot but outside the base
  double t_goal = -1.0;
};

CrowdRun crowd_run(unsigned seed, double cap) {
  config::Config c = make_config(Setup{"perfect", false, seed}, kStart, {8.0, 0.0, 0.0});
  c.task.tolerance = {0.05, 0.1};
  c.reach_cap_m = cap;
  auto mpc = make_controller(c);
  sim::Plant plant(sim::plant_settings(c.sim), 0.0, 0.0, 0.0);
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> ux(1.5, 6.5), uy(1.5, 3.0), us(0.3, 0.6), ua(-0.5, 0.5), ut(4.0, 8.0);
  std::vector<sim::TrueObstacle> walkers;
  for (long i = 0; i < 5; ++i) {
    const double side = i % 2 ? 1.0 : -1.0, x = ux(rng), y = side * uy(rng), sp = us(rng);
    const double a = std::atan2(-side, ua(rng));
    walkers.push_back({x, y, 0.8, sp * std::cos(a), sp * std::sin(a), ut(rng), i + 1});
  }
  sim::ObstacleField field(walkers, seed);
  sim::ClosedLoop loop(*mpc, plant, 200, &field);  // every command through the one check, as nmpcd sends it
  CrowdRun out;
  for (int i = 0; i < 200 && out.t_goal < 0.0; ++i) {
    const sim::TickRow& row = loop.step();
    const Measured m{row.measured.t, {row.measured.x, row.measured.y, row.measured.theta}, row.measured.v,
                     row.measured.omega};
    ++out.plans;  // ticks
    out.refused += std::strcmp(row.sent, kSentRefused) == 0 || std::strcmp(row.sent, kSentStaleWorld) == 0 ||
                   std::strcmp(row.sent, kSentReplayRefused) == 0;
    for (const Obstacle& o : mpc->obstacles()) {
      const double d = std::hypot(m.pose[0] - o.x_at(m.t_s), m.pose[1] - o.y_at(m.t_s));
      const double base = obstacle_node_radius(o.r, mpc->settings().ocp, o.speed());
      if (d > base && d < base + cap) {
        ++out.inside_reach;
        break;
      }
    }
    if (std::hypot(row.truth.x - 8.0, row.truth.y) < 0.05) out.t_goal = row.truth.t;
  }
  return out;
}

}  // namespace

TEST_CASE("Walkers crossing: with the reach in the plan, fewer plans are refused by the check, and the goal is reached",
          "[moving][reach]") {
  // Growth off (clearance.reach_cap_m 0, the default): the plan hugs each
  // walker's straight-line prediction and the passive-safety check refuses
  // it more often; with a 0.3 m cap the plan keeps room for what a person may
  // do. Measured over these 12 seeds (this stop's main: the check in the
  // lockstep loop, a person's velocity error 0.35 m/s, the margin band not
  // "inside"): 477 refusals off, 446 on (6.5 % fewer; 418 / 356 before those
  // last two changes); 11 of 12 seeds at the goal either way (off: not seed
  // 3; on: not seed 12), 10 within 1.5 times the time without. Asserted:
  // that, and no worse.
  const double cap = 0.3;
  int refused_off = 0, refused_on = 0, near = 0, reached = 0, reached_off = 0, in_time = 0;
  for (unsigned seed = 1; seed <= 12; ++seed) {
    const CrowdRun off = crowd_run(seed, 0.0);
    const CrowdRun on = crowd_run(seed, cap);
    std::printf("  crowd seed %u: growth off %d of %d ticks refused, goal at %.2f s; on %d of %d, goal at %.2f s "
                "(%d ticks with a walker within base + cap)\n",
                seed, off.refused, off.plans, off.t_goal, on.refused, on.plans, on.t_goal, on.inside_reach);
    INFO("seed " << seed);
    reached_off += off.t_goal > 0.0;
    reached += on.t_goal > 0.0;  // not frozen: it crosses,
    in_time += on.t_goal > 0.0 && (off.t_goal < 0.0 || on.t_goal <= 1.5 * off.t_goal);  // at most half as long again
    refused_off += off.refused, refused_on += on.refused, near += on.inside_reach;
  }
  std::printf("  crowd: reached %d of 12 off, %d on (%d in time); refused %d off, %d on\n", reached_off, reached, in_time,
              refused_off, refused_on);
  CHECK(reached >= reached_off);
  CHECK(reached >= 10);
  CHECK(in_time >= 9);
  CHECK(near > 20);  // among walkers that come inside the grown radius
  CHECK(refused_off > 100);
  CHECK(refused_on < 0.95 * refused_off);
}

TEST_CASE("Yield: a robot holding its goal that a person walks at yields along checked arcs, and no contact begins while it moves",
          "[moving][yield]") {
  // The robot holds its goal (3, 0); a person (disc r 0.85: 0.3 m + the
  // robot's 0.55) walks straight at it along -x at 0.5 m/s, blind to it, and
  // on through. The sensor says "person" (1.5 m/s, 1.5 m/s^2). Measured with
  // and without yielding (clearance.yield): the time in contact, the yield
  // ticks; asserted: yields happen only when on, and every contact begins
  // with the robot at rest (passive safety), either way.
  const std::array<double, 3> g{3.0, 0.0, 0.0};
  const std::vector<sim::TrueObstacle> walker{{9.0, 0.05, 0.85, -0.5, 0.0, 0.0, 1}};
  sim::SensorSettings person;
  person.kind = ObstacleKind::Person;
  for (const Setup& su : {Setup{"perfect", false}, Setup{"lagged", false}}) {
    double contact_s[2] = {0, 0};
    int began_moving[2] = {0, 0}, yields[2] = {0, 0};
    for (int y = 0; y < 2; ++y) {
      const Outcome o = run(su, g, g, walker, 30.0, person, y == 1);
      contact_s[y] = o.log.violated_s;
      sim::ObstacleField field(walker, su.seed);
      bool inside = false;
      for (const sim::TickRow& r : o.log.ticks) {
        yields[y] += std::string(r.sent) == kSentYield;
        const bool now = field.clearance(r.truth.x, r.truth.y, r.truth.t) < 0.0;
        began_moving[y] += now && !inside && std::fabs(r.truth.v) > 0.05;
        inside = now;
      }
    }
    std::printf("  yield      %-34s in contact %.2f s without yielding, %.2f s with (%d yield ticks); contacts "
                "begun while moving: %d / %d\n",
                describe(su).c_str(), contact_s[0], contact_s[1], yields[1], began_moving[0], began_moving[1]);
    INFO(describe(su));
    CHECK(contact_s[0] > 1.0);  // standing, it is walked through
    CHECK(yields[0] == 0);
    CHECK(yields[1] > 0);
    CHECK(began_moving[0] == 0);
    CHECK(began_moving[1] == 0);
  }
}
