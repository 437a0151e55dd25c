// The one check of every outgoing command (solver/command_check): what it
// simulates (dead time through the commands in flight, the lag model from the
// measured v, omega) and what it decides (the proposal, the replay, the brake).
#include <catch2/catch.hpp>

#include <array>
#include <cmath>
#include <cstdio>
#include <limits>
#include <random>
#include <vector>

#include "sim/plant.hpp"
#include "solver/command_check.hpp"

using namespace nmpc;

namespace {

MpcSettings settings(ModelType model = ModelType::Kinematic, double dead_time_s = 0.0) {
  MpcSettings s;
  s.ocp.steps = 8;
  s.ocp.dt_s = 0.25;
  s.model = model;
  s.tau_v_s = 0.3;
  s.tau_omega_s = 0.3;
  s.dead_time_s = dead_time_s;
  s.fallback_intervals = 2;
  return s;
}

// A plan from t_s along +x from x = x0 at constant v.
Plan straight(double t_s, double x0, double v, int n = 8) {
  Plan p;
  p.t_s = t_s;
  p.dt_s = 0.25;
  for (int k = 0; k <= n; ++k) p.x.push_back({x0 + v * 0.25 * k, 0.0, 0.0});
  for (int k = 0; k < n; ++k) p.u.push_back({v, 0.0});
  return p;
}

World world(long generation, std::vector<Obstacle> obs) { return World{generation, std::move(obs)}; }

// The project's rate-limited plant with the template's drive (0.3 m/s^2,
// 100 deg/s^2), up to 0.6 m/s along +x and cruising there (5 s).
sim::Plant cruising_drive(double dead_time_s = 0.0, double step_s = sim::PlantSettings{}.step_s) {
  sim::PlantSettings ps;
  ps.step_s = step_s;
  ps.dead_time_s = dead_time_s;
  ps.accel_v_mps2 = 0.3;
  ps.accel_omega_radps2 = 1.745;
  sim::Plant drive(ps, 0.0, 0.0, 0.0);
  drive.command(0.6, 0.0);
  drive.advance(5.0);
  return drive;
}

}  // namespace

TEST_CASE("Command check: the state when the command acts, through the commands in flight") {
  CommandCheck c(settings(ModelType::Kinematic, 0.3));
  // Sent for the STATUS at 9.75: 0.4 m/s, acting from 10.05. Measured at 10.0: 0.2 m/s.
  c.record_sent(9.75, {0.4, 0.0});
  const Measured m{10.0, {1.0, 0.0, 0.0}, 0.2, 0.0};
  double x0[kMaxStates];
  c.predict(m, x0);
  // 0.05 s at the measured 0.2 m/s, then 0.25 s at 0.4 m/s.
  CHECK(x0[0] == Approx(1.0 + 0.2 * 0.05 + 0.4 * 0.25).margin(1e-9));
  CHECK(x0[1] == Approx(0.0).margin(1e-12));
  // A new connection: nothing is in flight; the measured velocity goes on.
  c.reset();
  c.predict(m, x0);
  CHECK(x0[0] == Approx(1.0 + 0.2 * 0.3).margin(1e-9));
}

TEST_CASE("Command check: a fresh plan passes, a stale one refused against the newest world, then the replay or the brake") {
  const CommandCheck c(settings());
  const Measured m{10.0, {0.0, 0.0, 0.0}, 0.6, 0.0};
  const Plan fresh = straight(10.0, 0.0, 0.6);
  Proposal p;
  p.kind = Proposal::Kind::Plan;
  p.plan = &fresh;
  p.world_generation = 3;
  const Plan none;
  // Clear world: the plan's first control goes out.
  Outgoing out = c.decide(p, none, m, world(3, {}));
  CHECK(out.what == Outgoing::What::Plan);
  CHECK(std::string(out.sent) == kSentCmd);
  CHECK(out.command.v == 0.6);
  CHECK_FALSE(out.refused);
  // A newer set has an obstacle whose edge is 0.20 m ahead: 2 intervals at
  // 0.6 m/s (0.30 m) would enter it. Stale plan refused, nothing to replay: brake.
  const World newer = world(4, {{0.5, 0.0, 0.3}});
  out = c.decide(p, none, m, newer);
  CHECK(out.refused);
  CHECK(std::string(out.sent) == kSentStaleWorld);
  CHECK(out.what == Outgoing::What::Brake);
  CHECK(out.command.v == 0.0);
  CHECK(std::string(out.reason) == "plan hits an obstacle");
  // Solved against that very set: "refused", not "stale_world".
  p.world_generation = 4;
  CHECK(std::string(c.decide(p, none, m, newer).sent) == kSentRefused);
  // The last accepted plan turns away in time: it is replayed instead.
  Plan away = straight(9.75, -0.15, 0.0);
  for (auto& u : away.u) u = {0.1, 0.7};
  out = c.decide(p, away, m, newer);
  CHECK(out.refused);
  CHECK(out.what == Outgoing::What::Replay);
  CHECK(out.command.omega == 0.7);
  // The brake is never refused; with a static obstacle ahead (edge 0.2 m) it goes out.
  Proposal brake;
  brake.kind = Proposal::Kind::Brake;
  out = c.decide(brake, none, m, world(5, {{0.5, 0.0, 0.3}}));
  CHECK(out.what == Outgoing::What::Brake);
  CHECK_FALSE(out.refused);
  CHECK(std::string(out.sent) == kSentBrake);
  // Inside one (its centre 0.1 m ahead), the way out is sought instead: an arc backing off.
  out = c.decide(brake, none, m, world(5, {{0.1, 0.0, 0.3}}));
  CHECK_FALSE(out.refused);
  CHECK(std::string(out.sent) == kSentYield);
  CHECK(out.command.v < 0.0);
}

TEST_CASE("Command check: the replay is simulated with the lag model from the measured v (a lagging drive coasts)") {
  // Robot at 0.6 m/s, obstacle edge 0.40 m ahead; the accepted plan (one
  // interval old) replays 0.6 m/s for two intervals (0.30 m), then stops.
  const Plan old = straight(9.75, -0.15, 0.6);
  const Measured m{10.0, {0.0, 0.0, 0.0}, 0.6, 0.0};
  const World w = world(1, {{0.7, 0.0, 0.3}});
  Proposal late;
  late.kind = Proposal::Kind::Replay;
  late.late = true;
  // Stopping at once (kinematic model): 0.10 m short, replayed.
  const Outgoing kin = CommandCheck(settings(ModelType::Kinematic)).decide(late, old, m, w);
  CHECK(kin.what == Outgoing::What::Replay);
  CHECK(std::string(kin.sent) == kSentLateReplay);
  // Lag 0.3 s: it coasts ~0.18 m more, inside: braked now.
  const Outgoing act = CommandCheck(settings(ModelType::Actuated)).decide(late, old, m, w);
  CHECK(act.what == Outgoing::What::Brake);
  CHECK(std::string(act.sent) == kSentLateBrake);
  CHECK(act.command.v == 0.0);
  // And the measured velocity is what coasts: reported at rest, the same replay
  // (accelerating through the lag from 0) stays clear.
  const Measured rest{10.0, {0.0, 0.0, 0.0}, 0.0, 0.0};
  CHECK(CommandCheck(settings(ModelType::Actuated)).decide(late, old, rest, w).what == Outgoing::What::Replay);
}

TEST_CASE("Command check: obstacles are taken at the time the command acts (t + dead time), not at the STATUS's") {
  // The robot drives +x at 0.4 m/s (no acceleration limits: it stops at
  // once); dead time 0.5 s. Its command acts over [t + 0.5, t + 1.0] s, from
  // x = 0.2 to 0.4, then it stops. An obstacle (bounds zero: it moves on its
  // line) comes along -x at 0.8 m/s: at t + 1.0 s its centre is at 0.65, 0.25 m
  // from the robot, inside r = 0.3. Taken over [t, t + 0.5] s instead it would
  // stay 0.85 m away and the plan would pass.
  const CommandCheck c(settings(ModelType::Kinematic, 0.5));
  const Measured m{10.0, {0.0, 0.0, 0.0}, 0.4, 0.0};
  const Plan drive = straight(10.0, 0.0, 0.4);
  Obstacle o{1.45, 0.0, 0.3};
  o.vx = -0.8;
  o.t = 10.0;
  o.max_speed = 0.0;
  o.max_accel = 0.0;
  o.velocity_error = 0.0;
  const FallbackDecision d = c.check(drive, 2, m, world(0, {o}));
  CHECK_FALSE(d.replay);
  CHECK(std::string(d.reason) == "plan hits an obstacle");
  // The same track stamped 0.5 s later (0.4 m further back at t): 0.65 m at
  // the end, and the plan passes.
  o.t = 10.5;
  CHECK(c.check(drive, 2, m, world(0, {o})).replay);
}

TEST_CASE("Command check: when not even braking stops clear, a fresh plan clear over its whole horizon goes out (evade)") {
  // The robot drives +x at 0.6 m/s with 0.3 m/s^2 (it needs 2 s and 0.6 m to
  // stop); an obstacle (edge 0.7 m behind) overtakes it at 1.2 m/s. Braking
  // now (by 0.30 m), or after the plan's first intervals (by 0.04 m), it is
  // caught before it stands; the fresh plan turns left off the obstacle's
  // track and stays clear over its horizon and the stop after it (by 0.05 m).
  MpcSettings s = settings();
  s.ocp.accel = {0.3, std::numeric_limits<double>::infinity()};
  const CommandCheck c(s);
  const Measured m{10.0, {0.0, 0.0, 0.0}, 0.6, 0.0};
  Plan turn = straight(10.0, 0.0, 0.6);
  for (auto& u : turn.u) u = {0.6, 0.7};
  Proposal p;
  p.kind = Proposal::Kind::Plan;
  p.plan = &turn;
  p.world_generation = 1;
  Obstacle o{-1.0, 0.0, 0.3};
  o.vx = 1.2;
  o.t = 10.0;
  o.max_speed = 0.0;  // it keeps to its line (a person's bounds: the property test below)
  o.max_accel = 0.0;
  o.velocity_error = 0.0;
  const World w = world(1, {o});
  REQUIRE_FALSE(c.check(turn, s.fallback_intervals, m, w).replay);  // stop after two intervals: caught
  REQUIRE_FALSE(c.check_brake(m, w).replay);                         // brake now: caught
  const Outgoing out = c.decide(p, Plan{}, m, w);
  CHECK(std::string(out.sent) == kSentEvade);
  CHECK(out.what == Outgoing::What::Plan);
  CHECK_FALSE(out.refused);
  CHECK(out.command.v == Approx(0.6));
  CHECK(out.command.omega == Approx(0.7));
  // A plan that is not clear over its horizon either (straight on, overtaken)
  // is not sent: instead of the brake, which is caught, an arc off the
  // obstacle's track that passes the check (a yield) goes out.
  const Plan on = straight(10.0, 0.0, 0.6);
  p.plan = &on;
  REQUIRE_FALSE(c.check(on, static_cast<int>(on.u.size()), m, w).replay);
  const Outgoing yielded = c.decide(p, Plan{}, m, w);
  CHECK(yielded.what == Outgoing::What::Yield);
  CHECK(std::string(yielded.sent) == kSentYield);
  CHECK(std::fabs(yielded.command.omega) > 0.3);  // it turns off the track
  // Nothing to turn into (omega bounds zero): the brake that stops soonest.
  MpcSettings straight_only = s;
  straight_only.ocp.u_min[1] = 0.0;
  straight_only.ocp.u_max[1] = 0.0;
  const Outgoing braked = CommandCheck(straight_only).decide(p, Plan{}, m, w);
  CHECK(braked.what == Outgoing::What::Brake);
  CHECK(std::string(braked.sent) == kSentRefused);
  // Zero, which the drive brakes from at its limit: not a ramp step (0.525),
  // which the bridge would hold at that speed if nmpcd failed after it.
  CHECK(braked.command.v == 0.0);
  CHECK(braked.drive_brakes);
}

namespace {

// The property test's robot: what the check sends, driven by the project's
// rate-limited plant (sim/plant: its velocities slew at the acceleration
// limits, 2 ms steps), not by the check's own model: the command in flight
// over the dead time, the plan's first `intervals` controls each rate-limited
// after the one before, then the brake at the braking limit to rest.
struct Driven {
  std::vector<std::array<double, 4>> path;  // t, x, y, moving (1) or at rest (0)
};

Driven drive_then_brake(const MpcSettings& s, const Measured& m, const Command& in_flight, const Plan& plan,
                        int intervals) {
  Driven d;
  sim::PlantSettings ps;
  ps.step_s = 0.002;
  ps.accel_v_mps2 = s.ocp.accel[0];
  ps.accel_omega_radps2 = s.ocp.accel[1];
  sim::Plant drive(ps, 0.0, 0.0, 0.0);
  // Up to the measured velocities (the command in flight), then placed at the measured pose.
  drive.command(in_flight.v, in_flight.omega);
  drive.advance(5.0);
  const sim::PlantState o = drive.truth();
  const double turn = m.pose[2] - o.theta, c = std::cos(turn), sn = std::sin(turn);
  auto run = [&](const Command& u, double T) {
    drive.command(u.v, u.omega);
    drive.advance(T, [&](const sim::PlantState& st) {
      const double dx = st.x - o.x, dy = st.y - o.y;
      d.path.push_back({m.t_s + (st.t - o.t), m.pose[0] + c * dx - sn * dy, m.pose[1] + sn * dx + c * dy,
                        (st.v != 0.0 || st.omega != 0.0) ? 1.0 : 0.0});
    });
  };
  run(in_flight, s.dead_time_s);
  Command prev = in_flight;
  for (int j = 0; j <= intervals && j < static_cast<int>(plan.u.size()); ++j) {  // as the check: the first and `intervals` more
    prev = rate_limit(s.ocp, plan.u[j], &prev);
    run(prev, s.ocp.dt_s);
  }
  for (int j = 0; j < 200 && (prev.v != 0.0 || prev.omega != 0.0); ++j) {
    prev = brake_command(s.ocp, &prev);
    run(prev, s.ocp.dt_s);
  }
  run(prev, s.ocp.dt_s);  // the last brake command is reached at the end of its interval
  return d;
}

// An obstacle moving adversarially within its bounds from its stamp: each
// strategy picks an acceleration (at most max_accel) per step; the speed is
// capped at max_speed. Returns the least distance from the robot's path
// (while it moves) to the obstacle's centre, less r (< 0: a contact while moving).
// Its true velocity at the stamp is off the reported one by its velocity
// error, towards the robot's start (the worst direction for a near robot).
template <class Strategy>
double adversary(const Obstacle& o, const Driven& robot, Strategy&& accel) {
  const MotionBounds b = o.bounds();
  const double ex = robot.path.front()[1] - o.x, ey = robot.path.front()[2] - o.y, en = std::max(std::hypot(ex, ey), 1e-9);
  double x = o.x, y = o.y, vx = o.vx + b.velocity_error * ex / en, vy = o.vy + b.velocity_error * ey / en, t = o.t;
  double worst = std::numeric_limits<double>::infinity();
  constexpr double h = 0.002;
  const double t0 = robot.path.front()[0] - h;  // the robot's sample i is at t0 + (i + 1) h
  while (t < robot.path.back()[0]) {
    const long i = std::lround((t - t0) / h) - 1;  // the robot's sample nearest t (within 1 ms)
    if (i >= 0) {
      const auto& r = robot.path[static_cast<std::size_t>(i)];
      if (r[3] > 0.0) worst = std::min(worst, std::hypot(r[1] - x, r[2] - y) - o.r);
    }
    double ax, ay;
    accel(t, x, y, vx, vy, ax, ay);
    const double an = std::hypot(ax, ay);
    if (an > b.accel) ax *= b.accel / an, ay *= b.accel / an;
    vx += ax * h, vy += ay * h;
    const double sp = std::hypot(vx, vy);
    if (sp > b.speed) vx *= b.speed / sp, vy *= b.speed / sp;
    x += vx * h, y += vy * h;
    t += h;
  }
  return worst;
}

}  // namespace

TEST_CASE("Passive safety: no command the check accepts ends in a contact while the robot moves, whatever people do within their bounds") {
  // Random worlds (a robot driving at up to its top speed, 1-4 people around
  // it, 0.9-6 m away, reported up to 0.3 s ago, walking at up to 1 m/s), random plans, and
  // for every plan the check accepts, adversarial people within a person's
  // bounds (1.5 m/s, 1.5 m/s^2, its reported velocity 0.35 m/s off, towards
  // the robot): each aims at the robot's position at one of
  // eight moments of its motion (with the acceleration that gets it there),
  // pursues it, or turns at random every 0.2-0.8 s; and the same after going
  // straight on until a random moment (the turn at the worst time).
  MpcSettings s = settings(ModelType::Kinematic, 0.2);
  s.ocp.u_min = {-0.3, -0.7};
  s.ocp.u_max = {0.6, 0.7};
  s.ocp.accel = {0.3, 1.745};
  s.ocp.obstacle_margin_m = 0.03;  // the template's: the robot's own sampling gap (< 5 mm) is inside it
  std::mt19937 rng(20261222);
  std::uniform_real_distribution<double> U(0.0, 1.0);
  auto uni = [&](double a, double b) { return a + (b - a) * U(rng); };
  int worlds = 0, accepted = 0, violations = 0, straight_line_contacts = 0, adversaries = 0;
  double least = std::numeric_limits<double>::infinity();
  for (int w = 0; w < 1500; ++w, ++worlds) {
    CommandCheck c(s);
    const Command u_prev{uni(-0.3, 0.6), uni(-0.7, 0.7)};
    c.record_sent(9.75, u_prev);  // acting from 9.95: the robot runs it when measured at 10
    const Measured m{10.0, {0.0, 0.0, uni(-kPi, kPi)}, u_prev.v, u_prev.omega};
    World world;
    const int n = 1 + static_cast<int>(U(rng) * 4);
    for (int k = 0; k < n; ++k) {
      Obstacle o;
      const double a = uni(-kPi, kPi), d = uni(0.9, 6.0), sp = uni(0.0, 1.0), head = uni(-kPi, kPi);
      o.x = d * std::cos(a), o.y = d * std::sin(a), o.r = 0.3 + 0.55;
      o.vx = sp * std::cos(head), o.vy = sp * std::sin(head);
      o.t = 10.0 - uni(0.0, 0.3);
      o.kind = ObstacleKind::Person;
      world.obstacles.push_back(o);
    }
    Plan plan;
    plan.t_s = 10.0;
    plan.dt_s = 0.25;
    const Command u{uni(-0.3, 0.6), uni(-0.7, 0.7)};
    plan.u.assign(8, u);
    plan.x.assign(9, {0.0, 0.0, 0.0});
    const int intervals = U(rng) < 0.5 ? s.fallback_intervals : 8;
    // The same plan against people taken to walk their straight line (bounds zero):
    // passed there, the adversary must be able to reach it (the test has teeth).
    World line = world;
    for (Obstacle& o : line.obstacles) o.max_speed = 0.0, o.max_accel = 0.0, o.velocity_error = 0.0;
    const bool passes = c.check(plan, intervals, m, world).replay;
    const bool passes_line = c.check(plan, intervals, m, line).replay;
    if (!passes && !passes_line) continue;
    const Driven robot = drive_then_brake(s, m, u_prev, plan, intervals);
    double worst = std::numeric_limits<double>::infinity();
    for (const Obstacle& o : world.obstacles) {
      const MotionBounds b = o.bounds();
      auto toward = [&](double tx, double ty, double x, double y, double& ax, double& ay) {
        ax = tx - x, ay = ty - y;
        const double nn = std::hypot(ax, ay);
        if (nn > 1e-9) ax *= b.accel / nn, ay *= b.accel / nn;
      };
      // Aim at the robot's position at a moment of its motion.
      for (int k = 1; k <= 8; ++k) {
        const auto& target = robot.path[robot.path.size() * k / 9];
        worst = std::min(worst, adversary(o, robot, [&](double t, double x, double y, double vx, double vy, double& ax,
                                                        double& ay) {
          const double left = std::max(target[0] - t, 0.05);
          // The constant acceleration that puts it there then (clipped to its bound).
          ax = 2.0 * (target[1] - x - vx * left) / (left * left);
          ay = 2.0 * (target[2] - y - vy * left) / (left * left);
        }));
        ++adversaries;
      }
      // Pursuit of the robot's current position, from the start or after a straight walk.
      for (double go = 0.0; go < 1.0; go += 0.25) {
        const double turn_at = o.t + go * (robot.path.back()[0] - o.t);
        worst = std::min(worst, adversary(o, robot, [&](double t, double x, double y, double, double, double& ax,
                                                        double& ay) {
          ax = ay = 0.0;
          if (t < turn_at) return;
          std::size_t i = 0;
          while (i + 1 < robot.path.size() && robot.path[i][0] < t) ++i;
          toward(robot.path[i][1], robot.path[i][2], x, y, ax, ay);
        }));
        ++adversaries;
      }
      // Random turns at full acceleration.
      double next = o.t, dir = 0.0;
      worst = std::min(worst, adversary(o, robot, [&](double t, double, double, double, double, double& ax, double& ay) {
        if (t >= next) next = t + uni(0.2, 0.8), dir = uni(-kPi, kPi);
        ax = b.accel * std::cos(dir), ay = b.accel * std::sin(dir);
      }));
      ++adversaries;
    }
    if (passes) {
      ++accepted;
      least = std::min(least, worst);
      if (worst < 0.0) ++violations;
    } else if (worst < 0.0) {
      ++straight_line_contacts;
    }
  }
  INFO(worlds << " worlds, " << accepted << " plans accepted, " << adversaries << " adversarial motions, least clearance "
              << least << " m; plans a straight-line check passes and an adversary reaches: " << straight_line_contacts);
  CHECK(accepted > 200);  // the check does not refuse everything
  CHECK(violations == 0);
  CHECK(least >= 0.0);
  CHECK(straight_line_contacts > 50);  // the adversaries reach what a straight-line prediction lets through
  WARN("passive safety: " << worlds << " worlds, " << accepted << " accepted plans, " << adversaries
                          << " adversarial motions, 0 contacts while moving required, " << violations
                          << " found; least clearance " << least << " m; straight-line check: "
                          << straight_line_contacts << " plans reached");
}

TEST_CASE("Commands in flight: a STOP is the drive's own brake from what it does, and the next command ramps from the measured speed") {
  MpcSettings s = settings(ModelType::Kinematic, 0.2);
  s.ocp.accel = {0.3, 1.745};
  CommandCheck c(s);
  c.record_sent(9.75, {0.6, 0.0});               // acting from 9.95
  c.record_sent(10.0, {0.0, 0.0}, 0.0, true);    // STOP bad_status, acting from 10.2
  // At 10.25 the robot reports 0.585 m/s: braking by itself at 0.3 m/s^2.
  const Measured m{10.25, {1.0, 0.0, 0.0}, 0.585, 0.0};
  CHECK_FALSE(c.reconcile(m));  // braking after a STOP is what a STOP does
  double x0[kMaxStates];
  c.predict(m, x0);
  // Over the dead time it brakes on from 0.585 at 0.3 m/s^2 (pieces of dt / 4, mid-point speeds).
  CHECK(x0[0] == Approx(1.0 + 0.585 * 0.2 - 0.5 * 0.3 * 0.2 * 0.2).margin(2e-3));
  CHECK(x0[0] > 1.0 + 0.1);  // not taken to be at rest
  // The next command ramps from the measured 0.585, not from the STOP's zero.
  Plan on = straight(10.25, 1.0, 0.6);
  const Outgoing out = c.decide({Proposal::Kind::Plan, &on, 0, false}, Plan{}, m, world(0, {}));
  CHECK(out.command.v == Approx(0.6));  // within one ramp (0.075) of 0.585: the plan's own speed
}

TEST_CASE("Commands in flight: a STOP in flight on a rate-limited drive is braked once, at the braking limit, not lagged twice") {
  // The template's drive: 0.3 m/s^2 both ways, 0.3 s dead time; cruising at 0.6 m/s when a STOP goes out.
  InFlightSettings fs;
  fs.dead_time_s = 0.3;
  fs.accel[0] = fs.brake[0] = 0.3;
  fs.accel[1] = fs.brake[1] = 1.745;
  InFlight f(fs);
  f.record(-0.25, {0.6, 0.0});                // acting from 0.05
  f.record(0.0, {0.0, 0.0}, 0.0, true);       // STOP, acting from 0.3
  UnicycleModel model(0.25, 2);
  const double x[3] = {0.0, 0.0, 0.0};
  double out[kMaxStates];
  Command achieved{1.0, 1.0};
  f.predict(model, 0.0, 4.0, x, {0.6, 0.0}, out, &achieved);
  // The project's rate-limited plant, told the same: 0.6 until 0.3, then zero.
  sim::Plant drive = cruising_drive();
  const double x_cruise = drive.truth().x;
  drive.advance(0.3);
  drive.command(0.0, 0.0);
  drive.advance(3.7);
  const double truth = drive.truth().x - x_cruise;
  CHECK(truth == Approx(0.18 + 0.6).margin(2e-3));  // 0.3 s at 0.6, then 0.6^2 / (2 0.3)
  // The prediction is the plant's stop (the ramp handed to the slew as commands
  // lagged it twice: 0.7985 m, 1.9 cm beyond), and at rest.
  CHECK(out[0] == Approx(truth).margin(2e-3));
  CHECK(achieved.v == Approx(0.0).margin(1e-12));
}

TEST_CASE("Commands in flight: a stop nmpcd never sent (the robot reports rest while 0.5 m/s acts) is believed") {
  MpcSettings s = settings(ModelType::Kinematic, 0.2);
  s.ocp.accel = {0.3, 1.745};
  CommandCheck c(s);
  c.record_sent(9.5, {0.5, 0.0});
  c.record_sent(9.75, {0.5, 0.0});  // acting from 9.95
  const Measured m{10.0, {1.0, 0.0, 0.0}, 0.0, 0.0};  // an e-stop, the bridge's own hold
  CHECK(c.reconcile(m));
  double x0[kMaxStates];
  c.predict(m, x0);
  CHECK(x0[0] == Approx(1.0).margin(1e-12));  // at rest, as measured
  Plan on = straight(10.0, 1.0, 0.6);
  const Outgoing out = c.decide({Proposal::Kind::Plan, &on, 0, false}, Plan{}, m, world(0, {}));
  CHECK(out.command.v == Approx(0.3 * 0.25));  // one ramp from rest, not from the 0.5 sent
  // A drive that follows (0.48 against 0.5: within two ramps): nothing is forgotten.
  CommandCheck f(s);
  f.record_sent(9.75, {0.5, 0.0});
  CHECK_FALSE(f.reconcile({10.0, {1.0, 0.0, 0.0}, 0.48, 0.0}));
}

TEST_CASE("Commands in flight: a reply sent late acts as much later, and the check predicts the state then") {
  CommandCheck c(settings(ModelType::Kinematic, 0.2));
  c.record_sent(9.75, {0.4, 0.0});  // acting from 9.95
  Measured m{10.0, {0.0, 0.0, 0.0}, 0.4, 0.0};
  m.late_s = 0.2;  // answered at the reply deadline
  CHECK(c.acts_at(m) == Approx(10.4));
  double x0[kMaxStates];
  c.predict(m, x0);
  CHECK(x0[0] == Approx(0.4 * 0.4).margin(1e-12));  // 0.4 s of 0.4 m/s, not 0.2 s
  c.record_sent(10.0, {0.2, 0.0}, 0.2);
  REQUIRE(c.in_flight().last());
  CHECK(c.in_flight().last()->acts_s == Approx(10.4));
}

TEST_CASE("Commands in flight: after a SKIP the controller predicts from what went out, as the check does") {
  // The controller's own command for the STATUS at 0 was not sent (a SKIP: a
  // newer STATUS overtook it); the daemon's record has the brake before it.
  // Given the daemon's record, the controller's x0 is the check's, bit for bit.
  MpcSettings s = settings(ModelType::Kinematic, 0.3);
  s.ocp.steps = 10;
  auto ref = std::make_shared<GoalReference>(3.0, 0.0, 0.0);
  MpcController mpc(s, ref);
  CommandCheck c(s);
  TickInput in;
  in.t_s = 0.0;
  in.v = 0.2;
  c.reconcile({0.0, {0, 0, 0}, 0.2, 0.0});
  in.in_flight = std::make_shared<const InFlight>(c.in_flight());
  const TickResult first = mpc.tick(in);
  REQUIRE(first.command.v > 0.2);  // it would speed up: that command is never sent
  c.record_sent(-0.25, {0.2, 0.0});  // what the daemon knows went out before
  TickInput next;
  next.t_s = 0.25;
  next.pose[0] = 0.05;
  next.v = 0.2;
  const Measured m{0.25, {0.05, 0.0, 0.0}, 0.2, 0.0};
  c.reconcile(m);
  next.in_flight = std::make_shared<const InFlight>(c.in_flight());
  const TickResult r = mpc.tick(next);
  double x0[kMaxStates];
  c.predict(m, x0);
  CHECK(r.initial_state[0] == x0[0]);
  CHECK(r.initial_state[1] == x0[1]);
  CHECK(r.initial_state[2] == x0[2]);
}

TEST_CASE("Never deeper: inside a person's disc only commands that take the robot no closer to its centre go out") {
  // A person stepped in: the robot (at the origin, heading +x, 0.3 m/s) is
  // 0.5 m from the centre of a disc of r 0.85, which is ahead of it. The plan
  // goes on straight (deeper). A drive without acceleration limits and no
  // dead time can stop or back off at once: what goes out is the way out, a
  // yield that backs off. (With acceleration limits every command goes
  // deeper until the robot has stopped: then the brake that stops soonest
  // goes out, the next case.)
  MpcSettings s = settings(ModelType::Kinematic, 0.0);
  const CommandCheck c(s);
  const Measured m{10.0, {0.0, 0.0, 0.0}, 0.3, 0.0};
  Obstacle person{0.5, 0.0, 0.85};
  person.t = 10.0;
  person.kind = ObstacleKind::Person;
  const World w = world(1, {person});
  const Plan on = straight(10.0, 0.0, 0.3);
  REQUIRE(std::string(c.check(on, 2, m, w).reason) == "plan goes deeper into an obstacle");
  const Outgoing out = c.decide({Proposal::Kind::Plan, &on, 1, false}, Plan{}, m, w);
  // Driven for a period (the command, then the check's own brake), the robot ends no closer to the centre.
  double p[3] = {0, 0, 0}, q[3];
  unicycle_arc(p, out.command.v, out.command.omega, 0.25, q);
  INFO("sent " << out.sent << " v " << out.command.v << " omega " << out.command.omega);
  CHECK(std::string(out.sent) == kSentYield);  // the way out: backing off
  CHECK(std::hypot(q[0] - 0.5, q[1]) > 0.5);
  CHECK(out.command.v < 0.0);
  // 0.3 m/s^2: nothing can keep from going deeper; the brake that stops soonest.
  MpcSettings limited = s;
  limited.ocp.accel = {0.3, 1.745};
  const Outgoing braked = CommandCheck(limited).decide({Proposal::Kind::Plan, &on, 1, false}, Plan{}, m, w);
  CHECK(braked.what == Outgoing::What::Brake);
  CHECK(braked.command.v == 0.0);  // the drive brakes from it at 0.3 m/s^2
  CHECK(braked.drive_brakes);
}

TEST_CASE("Commands in flight: a STOP sent after a CMD for the same STATUS keeps the CMD acting until the STOP acts") {
  // The CMD for the STATUS at 10 goes out at once (acting from 10.2), the
  // link's own STOP 0.2 s later (acting from 10.4): from 10.2 to 10.4 the
  // robot runs the CMD, then brakes from it. Measured at 10.25 (0.3 m/s).
  MpcSettings s = settings(ModelType::Kinematic, 0.2);
  s.ocp.accel = {0.3, 1.745};
  CommandCheck c(s);
  c.record_sent(9.75, {0.3, 0.0});
  c.record_sent(10.0, {0.375, 0.0});
  c.record_sent(10.0, {0.0, 0.0}, 0.2, true);
  REQUIRE(c.in_flight().sent().size() == 3);
  const Measured m{10.25, {0.0, 0.0, 0.0}, 0.3, 0.0};
  double x0[kMaxStates];
  c.predict(m, x0);
  // 10.25-10.4 the drive climbs from the measured 0.3 toward the CMD's 0.375
  // at 0.3 m/s^2 (to 0.345), then 10.4-10.45 the STOP acts: about 0.35 m/s.
  CHECK(x0[0] == Approx(0.15 * (0.3 + 0.345) / 2 + 0.05 * 0.35).margin(2e-3));
  CHECK(x0[0] > 0.3 * 0.2 + 0.005);  // faster than the previous command's 0.3 m/s: not braked at once
  // In lockstep (both at once) the STOP replaces the CMD: the robot runs the STOP.
  CommandCheck l(s);
  l.record_sent(10.0, {0.375, 0.0});
  l.record_sent(10.0, {0.0, 0.0}, 0.0, true);
  CHECK(l.in_flight().sent().size() == 1);
  CHECK(l.in_flight().last()->stop);
}

TEST_CASE("Command check: a rate-limited drive reaches each command at the end of its interval, and the check counts the stop it really makes") {
  // The template's drive: 0.3 m/s^2, 100 deg/s^2, 0.3 s dead time; the kinematic model is its lag model.
  MpcSettings s = settings(ModelType::Kinematic, 0.3);
  s.ocp.accel[0] = 0.3;
  s.ocp.accel[1] = 1.745;
  CommandCheck c(s);
  // Cruising at 0.6 m/s along +x: the command sent for the STATUS before acts until this one's does.
  c.record_sent(-0.25, {0.6, 0.0});
  const Measured m{0.0, {0.0, 0.0, 0.0}, 0.6, 0.0};
  // The brake from here, as the check sends it (one command per interval), run on
  // the project's rate-limited plant (no dead time: the timeline below is the one
  // the commands act on): where the robot really comes to rest.
  sim::Plant drive = cruising_drive();  // up to speed
  const double x_cruise = drive.truth().x;
  drive.advance(0.3);  // the dead time: the command in flight (0.6) acts until the first brake does
  Command last{0.6, 0.0};
  for (int j = 0; j < 12; ++j) {
    last = brake_command(s.ocp, &last);
    drive.command(last.v, last.omega);
    drive.advance(0.25);
  }
  drive.advance(1.0);
  REQUIRE(drive.truth().v == Approx(0.0).margin(1e-9));
  const double stop_x = drive.truth().x - x_cruise;  // from the STATUS's pose
  // 0.3 s at 0.6, then 0.6^2 / (2 * 0.3) = 0.6 m of ramp, reached a command per interval late.
  CHECK(stop_x == Approx(0.18 + 0.6).margin(0.01));
  // A static box whose edge (with the margin) is 1 cm short of that: the brake must not pass
  // (a check that takes each command as reached at once counts 0.075 m less and passed it).
  const double r = 0.3, margin = s.ocp.obstacle_margin_m;
  auto world_at = [&](double edge) { return world(1, {{edge + r + margin, 0.0, r}}); };
  const FallbackDecision short_of = c.check_brake(m, world_at(stop_x - 0.01));
  CHECK_FALSE(short_of.replay);
  // 1 cm beyond it: the brake passes.
  CHECK(c.check_brake(m, world_at(stop_x + 0.01)).replay);
}

// review1: the one model of the drive against sim::Plant with the same lines,
// on a rate-limited drive (0.3 m/s^2, 100 deg/s^2, dead time 0.3 s), braking
// at the acceleration limit and at twice it: a STOP while driving, late,
// while reversing, while turning, a STOP and a CMD for the same STATUS (either
// order), a STOP that acted before the STATUS, one acting within the
// prediction, a reversal. The prediction is the plant's within 1 mm.
TEST_CASE("InFlight::predict of STOPs and CMDs in flight is sim::Plant's on a rate-limited drive", "[in_flight]") {
  struct Line {
    double t, v, w;
    bool stop;
    double late;
  };
  struct Case {
    const char* name;
    double v0, w0;
    std::vector<Line> lines;
    double t0;
  };
  const std::vector<Case> cases = {
      {"STOP, forward", 0.6, 0.0, {{0, 0, 0, true, 0}}, 0.0},
      {"STOP, forward, late", 0.6, 0.0, {{0, 0, 0, true, 0.15}}, 0.15},
      {"STOP, reversing", -0.3, 0.0, {{0, 0, 0, true, 0}}, 0.0},
      {"STOP, turning", 0.4, 0.7, {{0, 0, 0, true, 0}}, 0.0},
      {"STOP then CMD, same STATUS", 0.6, 0.0, {{0, 0, 0, true, 0}, {0, 0.6, 0, false, 0.1}}, 0.1},
      {"CMD then STOP, same STATUS", 0.4, 0.0, {{0, 0.475, 0, false, 0}, {0, 0, 0, true, 0.1}}, 0.1},
      {"STOP acted before the STATUS", 0.6, 0.0, {{-0.5, 0, 0, true, 0}}, 0.0},
      {"STOP acting within, turning", 0.6, 0.5, {{-0.25, 0, 0, true, 0}}, 0.0},
      {"reversal", 0.6, 0.0, {{0, -0.3, 0, false, 0}}, 0.0},
  };
  for (double brake : {0.3, 0.6})
    for (const Case& c : cases) {
      INFO(c.name << ", brake " << brake);
      const double dead = 0.3, dt = 0.25;
      sim::PlantSettings ps;
      ps.dead_time_s = dead;
      ps.accel_v_mps2 = 0.3;
      ps.accel_omega_radps2 = 1.745;
      ps.brake_v_mps2 = brake;
      ps.brake_omega_radps2 = 1.745;
      sim::Plant pl(ps, 0, 0, 0);
      pl.command(c.v0, c.w0);
      pl.advance(10.0);  // steady at (v0, w0)
      const double off = pl.truth().t + 1.0;  // t = 0 here; lines from t = -1
      InFlightSettings f;
      f.dead_time_s = dead;
      f.dt_s = dt;
      f.accel[0] = 0.3;
      f.accel[1] = 1.745;
      f.brake[0] = brake;
      f.brake[1] = 1.745;
      f.follow_tolerance[0] = 0.24;
      f.follow_tolerance[1] = 1.0;
      InFlight in(f);
      in.record(-1.5, {c.v0, c.w0});
      for (const Line& l : c.lines) {
        const double sent = l.t + l.late + off;
        if (sent > pl.truth().t) pl.advance(sent - pl.truth().t);
        pl.command(l.stop ? 0.0 : l.v, l.stop ? 0.0 : l.w);
        in.record(l.t, {l.v, l.w}, l.late, l.stop);
      }
      if (c.t0 + off > pl.truth().t) pl.advance(c.t0 + off - pl.truth().t);
      const sim::PlantState m = pl.truth();
      in.reconcile(c.t0, {m.v, m.omega});
      UnicycleModel model(dt, 4);
      const double x[3] = {m.x, m.y, m.theta};
      double out[3];
      Command achieved;
      in.predict(model, c.t0, 3.0, x, {m.v, m.omega}, out, &achieved);
      pl.advance(3.0 + off - pl.truth().t);
      const sim::PlantState e = pl.truth();
      CHECK(std::hypot(out[0] - e.x, out[1] - e.y) < 1e-3);
      CHECK(std::fabs(out[2] - e.theta) < 1e-3);
      CHECK(std::fabs(achieved.v - e.v) < 1e-6);
      CHECK(std::fabs(achieved.omega - e.omega) < 1e-6);
    }
}

// When nmpcd falls silent the bridge holds the last CMD (for hold_s, 0.75 s, or
// one period plus its reply timeout) and then sends zero. The brake goes out as
// zero, which a rate-limited drive brakes from at its limit by itself: held or
// not, the robot stops where the check's stop said. The ramp step it once was
// (0.525 m/s after 0.6) was held at that speed: about 0.85 m where 0.60 m was
// certified after the dead time.
TEST_CASE("Brake: the brake is zero, recorded like a STOP, and held by a silent bridge it stops where the check said",
          "[in_flight]") {
  MpcSettings s = settings(ModelType::Kinematic, 0.2);
  s.ocp.accel = {0.3, 1.745};
  CommandCheck c(s);
  c.record_sent(9.75, {0.6, 0.0});  // acting since 9.95
  const Measured m{10.0, {0.0, 0.0, 0.0}, 0.6, 0.0};
  const Outgoing out = c.decide(Proposal{}, Plan{}, m, world(1, {}));  // the controller brakes
  REQUIRE(out.what == Outgoing::What::Brake);
  CHECK(out.drive_brakes);
  CHECK(out.command.v == 0.0);
  CHECK(out.command.omega == 0.0);
  // Recorded like a STOP: the next command ramps from what the robot does, not from zero.
  c.record_sent(10.0, out.command, 0.0, out.drive_brakes);
  const double x[kMaxStates] = {0.0, 0.0, 0.0};
  CHECK(c.in_flight().ramp_from_at_act(c.model(), x, {0.45, 0.0}).v == Approx(0.45));
  // The drive at 0.6 m/s: u held 0.75 s by the bridge, then zero (each after the 0.2 s dead time).
  auto stop_distance = [](const Command& u) {
    sim::Plant drive = cruising_drive(0.2, 0.002);
    const double x0 = drive.truth().x;
    drive.command(u.v, u.omega);
    drive.advance(0.75);
    drive.command(0.0, 0.0);
    drive.advance(5.0);
    REQUIRE(drive.truth().v == 0.0);
    return drive.truth().x - x0;
  };
  const double certified = 0.6 * 0.2 + 0.6 * 0.6 / (2 * 0.3);  // the dead time at 0.6, then 0.3 m/s^2 to rest
  const Command from{0.6, 0.0};
  const double sent = stop_distance(out.command), ramp_step = stop_distance(brake_command(s.ocp, &from));
  std::printf("brake held by a silent bridge: certified %.3f m, the brake (zero) %.3f m, a ramp step %.3f m\n", certified,
              sent, ramp_step);
  CHECK(sent <= certified + 0.005);
  CHECK(ramp_step > certified + 0.15);  // what the ramp step did
}

// robot.bridge_hold_s > 0: a command passes only if, held that long and then
// braked by the drive, it keeps clear too. A plan that turns away from a
// standing obstacle ahead passes its own check (it turns, then brakes); held
// straight it runs into the obstacle's disc, and is refused for it.
TEST_CASE("Command check: with bridge_hold_s a plan that passes only by turning later is refused, held straight") {
  MpcSettings s = settings();
  s.ocp.accel = {0.3, 1.745};
  Obstacle o;
  o.x = 1.2, o.y = 0.0, o.r = 0.5;  // static, ahead: held straight, the stop ends at 0.79 m
  const World w = world(1, {o});
  // From 0.5 m/s: 0.5 straight for the first interval, then hard left.
  Plan turn;
  turn.t_s = 10.0;
  turn.dt_s = 0.25;
  turn.u = {{0.5, 0.0}, {0.5, 1.2}, {0.5, 1.7}, {0.4, 1.7}, {0.3, 1.7}, {0.2, 1.7}, {0.1, 1.7}, {0.0, 0.0}};
  for (std::size_t k = 0; k <= turn.u.size(); ++k) turn.x.push_back({0.0, 0.0, 0.0});
  const Measured m{10.0, {0.0, 0.0, 0.0}, 0.5, 0.0};
  const Proposal p{Proposal::Kind::Plan, &turn, 1, false};
  CommandCheck loose(s);
  loose.record_sent(9.75, {0.5, 0.0});
  const Outgoing a = loose.decide(p, Plan{}, m, w);
  INFO("without: sent " << a.sent << " " << a.reason);
  REQUIRE(a.what == Outgoing::What::Plan);
  s.bridge_hold_s = 0.75;
  CommandCheck held(s);
  held.record_sent(9.75, {0.5, 0.0});
  const FallbackDecision br = held.check_brake(m, w);
  INFO("brake: " << br.replay << " " << br.reason << "; margin " << s.ocp.obstacle_margin_m);
  CHECK(!held.held(a.command, m, w));
  const Outgoing b = held.decide(p, Plan{}, m, w);
  INFO("with: sent " << b.sent << " " << b.reason);
  CHECK(b.refused);
  CHECK(b.what == Outgoing::What::Brake);
  CHECK(std::string(b.reason).find("held by the bridge") != std::string::npos);
}

// Reviewed: after a STOP or the brake the drive brakes by itself through the
// dead time, so the next command ramps from where the drive is when it acts,
// not from the velocity measured at the STATUS (which would let it step two
// acceleration steps above what the drive does then).
TEST_CASE("Command check: after the brake the next command ramps from the velocity the drive has when it acts") {
  MpcSettings s = settings(ModelType::Kinematic, 0.2);
  s.ocp.accel = {0.3, 1.745};
  s.ocp.u_min = {-1.0, -1.0};
  s.ocp.u_max = {1.0, 1.0};
  CommandCheck c(s);
  c.record_sent(9.75, {0.0, 0.0}, 0.0, true);  // the brake, acting from 9.95
  const Measured m{10.0, {0.0, 0.0, 0.0}, 0.585, 0.0};  // braking since 9.95 at 0.3 m/s^2
  const Plan fast = straight(10.0, 0.0, 0.8);
  const Outgoing out = c.decide({Proposal::Kind::Plan, &fast, 1, false}, Plan{}, m, world(1, {}));
  REQUIRE(out.what == Outgoing::What::Plan);
  // At 10.2, when it acts, the drive is at 0.585 - 0.3 * 0.2 = 0.525: one step above, 0.6.
  CHECK(out.command.v == Approx(0.525 + 0.3 * 0.25).margin(1e-9));
}

// Never deeper, for a person walking away faster than the robot follows: the
// distance grows, but a robot inside the person's disc does not drive at the
// person's centre (the crowd bench's "closing on the centre from inside").
TEST_CASE("Never deeper: inside a person walking away, a plan that follows is refused, one that backs off passes") {
  MpcSettings s = settings();
  Obstacle person;
  person.x = 0.3, person.y = 0.0, person.r = 0.85, person.vx = 0.5, person.t = 10.0;
  person.kind = ObstacleKind::Person;
  const World w = world(1, {person});
  const Measured m{10.0, {0.0, 0.0, 0.0}, 0.3, 0.0};
  CommandCheck c(s);
  c.record_sent(9.75, {0.3, 0.0});
  const Plan follow = straight(10.0, 0.0, 0.3);
  const FallbackDecision d = c.check(follow, s.fallback_intervals, m, w);
  INFO("follow: " << d.reason);
  CHECK(!d.replay);
  CHECK(std::string(d.reason) == "plan drives at an obstacle it is inside of");
  const Plan back = straight(10.0, 0.0, -0.3);
  CHECK(c.check(back, s.fallback_intervals, m, w).replay);
}
