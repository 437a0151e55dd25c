// The one check of every outgoing command (solver/command_check): what it
// simulates (dead time through the commands in flight, the lag model from the
// measured v, omega) and what it decides (the proposal, the replay, the brake).
#include <catch2/catch.hpp>

#include <cmath>
#include <limits>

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
  // The brake is never refused, even heading into an obstacle.
  Proposal brake;
  brake.kind = Proposal::Kind::Brake;
  out = c.decide(brake, none, m, world(5, {{0.1, 0.0, 0.3}}));
  CHECK(out.what == Outgoing::What::Brake);
  CHECK_FALSE(out.refused);
  CHECK(std::string(out.sent) == kSentBrake);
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
  CHECK(braked.command.v == Approx(0.6 - 0.3 * 0.25));
}
