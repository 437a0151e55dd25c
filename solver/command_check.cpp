#include "solver/command_check.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace nmpc {

CommandCheck::CommandCheck(const MpcSettings& s) { configure(s); }

void CommandCheck::configure(const MpcSettings& s) {
  s_ = s;
  if (s_.model == ModelType::Actuated)
    model_ = std::make_unique<ActuatedUnicycleModel>(s_.ocp.dt_s, s_.substeps,
                                                     ActuatedUnicycleDynamics{s_.tau_v_s, s_.tau_omega_s});
  else
    model_ = std::make_unique<UnicycleModel>(s_.ocp.dt_s, s_.substeps);
  if (model_->nx() > kMaxStates) throw std::invalid_argument("CommandCheck: model larger than kMaxStates");
  in_flight_.configure(in_flight_settings(s_));
}

void CommandCheck::predict(const Measured& m, double* x0, Command* achieved) const {
  double x[kMaxStates] = {m.pose[kPoseX], m.pose[kPoseY], m.pose[kPoseTheta]};
  if (model_->nx() > kPoseSize) {  // the actuated model: the achieved velocities are states
    x[kPoseSize] = m.v;
    x[kPoseSize + 1] = m.omega;
  }
  in_flight_.predict(*model_, m.t_s, acts_at(m), x, Command{m.v, m.omega}, x0, achieved);
}

FallbackDecision CommandCheck::check(const Plan& plan, int intervals, const Measured& m, const World& world) const {
  double x0[kMaxStates];
  Command achieved;
  predict(m, x0, &achieved);
  const Command last = in_flight_.ramp_from_at_act(*model_, x0, achieved);
  // x0 is the state when the command acts: the obstacles are taken from there on.
  return checked_fallback(plan, m.t_s, x0, world.obstacles, intervals, s_.ocp, &last, 0.0,
                          {model_.get(), x0, &achieved}, acts_at(m));
}

// Zero from m on: checked, its first control ramps to it from the last command sent.
Plan CommandCheck::stop_plan(const Measured& m) const {
  Plan stop;
  stop.t_s = m.t_s;
  stop.dt_s = s_.ocp.dt_s;
  stop.u.assign(2, Command{0.0, 0.0});
  return stop;
}

FallbackDecision CommandCheck::check_brake(const Measured& m, const World& world) const {
  FallbackDecision d = check(stop_plan(m), 1, m, world);
  d.command = clip_command(s_.ocp, {0.0, 0.0});  // the drive brakes from it at its braking limit
  return d;
}

bool CommandCheck::held(const Command& u, const Measured& m, const World& world) const {
  if (!(s_.bridge_hold_s > 0.0) || (u.v == 0.0 && u.omega == 0.0)) return true;
  // Whole intervals (a little longer is the side a held command errs on);
  // then checked_fallback's brake, which on a drive that slews by itself is
  // the drive's own stop from zero (DriveSlew at the braking limit).
  const int n = std::max(1, static_cast<int>(std::ceil(s_.bridge_hold_s / s_.ocp.dt_s - 1e-9)));
  Plan hold;
  hold.t_s = m.t_s;
  hold.dt_s = s_.ocp.dt_s;
  hold.u.assign(n, u);
  return check(hold, n - 1, m, world).replay;
}

// Why a motion that passes the check is refused all the same.
static constexpr const char* kHeldReason = "held by the bridge (nmpcd failing after it) it may meet an obstacle";

double CommandCheck::predicted_clearance(const Plan& plan, int intervals, const Measured& m,
                                         const World& world) const {
  double x[kMaxStates], next[kMaxStates];
  Command achieved;
  predict(m, x, &achieved);
  const int nx = model_->nx();
  Command prev = in_flight_.ramp_from_at_act(*model_, x, achieved);
  // Twice the horizon: a person walking at the robot must be seen coming while it
  // is still far enough away for the robot to get off its line (its reach grows
  // faster than the robot can move).
  const double dt = s_.ocp.dt_s, look = 2.0 * s_.ocp.steps * dt;
  const double t0 = acts_at(m);
  const long k0 = std::lround((m.t_s - plan.t_s) / dt);  // the plan's interval for this STATUS
  double tau = t0;
  const double t_end = tau + std::max(look, static_cast<double>(plan.u.size()) * dt);
  double worst = std::numeric_limits<double>::infinity();
  auto clearance = [&](const double* p, double at) {
    for (const Obstacle& o : world.obstacles)
      worst = std::min(worst, std::hypot(p[0] - o.x_at(at), p[1] - o.y_at(at)) - o.r - s_.ocp.obstacle_margin_m);
  };
  // Where it stands once the motion is over, against the obstacles as they
  // come (the motion itself is the check's: checked_fallback).
  auto at_rest = [&] { return prev.v == 0.0 && prev.omega == 0.0; };
  if (at_rest()) clearance(x, tau);
  for (int k = 0; tau < t_end - 1e-9 && k < 4000; ++k) {
    const long j = k0 + static_cast<long>(std::floor((tau - t0) / dt + 1e-9));
    prev = j >= 0 && j - k0 <= intervals && j < static_cast<long>(plan.u.size()) ? rate_limit(s_.ocp, plan.u[j], &prev)
                                                                                 : brake_command(s_.ocp, &prev);
    const double u[2] = {prev.v, prev.omega};
    for (int s = 0; s < 4; ++s) {
      model_->advance(x, u, dt / 4, next);
      std::copy(next, next + nx, x);
      tau += dt / 4;
      if (at_rest()) clearance(x, tau);
    }
  }
  return worst;
}

// Instead of the brake: the fresh plan over its whole horizon, or an arc away,
// whichever passes the check and keeps the most room from the obstacles as
// predicted; only if that is more room than the brake leaves, or the brake did
// not pass.
void CommandCheck::seek_way_out(const Measured& m, const World& world, Outgoing& out) const {
  if (!s_.yield || world.obstacles.empty()) return;
  const FallbackDecision brake = check_brake(m, world);
  const double stay = predicted_clearance(stop_plan(m), 0, m, world);
  if (brake.replay && stay > 0.0) return;  // it stops, and nothing is predicted to come where it stands
  double best = brake.replay ? stay : -std::numeric_limits<double>::infinity();
  const char* chosen = nullptr;
  auto consider = [&](const Plan& cand, int intervals, const char* sent, Outgoing::What what) {
    const FallbackDecision d = check(cand, intervals, m, world);
    if (!d.replay || (brake.replay && !held(d.command, m, world))) return;
    const double c = predicted_clearance(cand, intervals, m, world);
    if (c > best + 0.02) {  // 2 cm more room, or any that passes when the brake does not
      best = c;
      chosen = sent;
      out.command = d.command;
      out.what = what;
      out.drive_brakes = false;
    }
  };
  Plan arc;
  arc.t_s = m.t_s;
  arc.dt_s = s_.ocp.dt_s;
  const double vs[3] = {s_.ocp.u_max[0], 0.5 * s_.ocp.u_max[0], s_.ocp.u_min[0]};
  const double ws[5] = {s_.ocp.u_min[1], 0.5 * s_.ocp.u_min[1], 0.0, 0.5 * s_.ocp.u_max[1], s_.ocp.u_max[1]};
  for (int n : kYieldIntervals)
    for (double v : vs)
      for (double w : ws) {
        if (v == 0.0) continue;
        arc.u.assign(n + 1, Command{v, w});
        consider(arc, n, kSentYield, Outgoing::What::Yield);
      }
  if (!chosen) return;
  out.sent = chosen;  // `refused` stays as the proposal's: a refused plan that became a yield was refused
}

Outgoing CommandCheck::decide(const Proposal& p, const Plan& accepted, const Measured& m, const World& world) const {
  Outgoing out;
  const Command zero = clip_command(s_.ocp, {0.0, 0.0});  // the brake: the drive brakes from it by itself
  // Does the brake pass? (Asked at most once.) When it does not, nothing is
  // certified against nmpcd failing, and a motion that passes the check is
  // not refused for how it would be held.
  int brake_passes = -1;
  auto brake_ok = [&] {
    if (brake_passes < 0) brake_passes = check_brake(m, world).replay ? 1 : 0;
    return brake_passes == 1;
  };
  auto holds = [&](const Command& u) { return held(u, m, world) || !brake_ok(); };
  auto replay_or_brake = [&](const char* sent_replay, const char* sent_brake) {
    // For fallback_intervals, or else as far as it was passed for (a plan that
    // went out over its whole horizon), as a fresh plan is checked.
    FallbackDecision d = check(accepted, s_.fallback_intervals, m, world);
    if (!d.replay && accepted.certified_intervals > s_.fallback_intervals) {
      const FallbackDecision whole = check(accepted, accepted.certified_intervals, m, world);
      if (whole.replay) d = whole;
    }
    if (d.replay && !holds(d.command)) d = FallbackDecision{false, zero, kHeldReason};
    out.command = d.replay ? d.command : zero;  // the replayed control, or the brake
    out.what = d.replay ? Outgoing::What::Replay : Outgoing::What::Brake;
    if (!d.replay && !*out.reason) out.reason = d.reason;
    if (sent_replay) out.sent = d.replay ? sent_replay : sent_brake;
  };
  switch (p.kind) {
    case Proposal::Kind::Plan: {
      // A fresh plan: as far as a replay of it could go (fallback_intervals),
      // then the stop. Not its whole horizon: a soft plan may enter a margin
      // late in the horizon (the controller applies it when its start is
      // safe), and with a sensor updating every tick every plan is solved
      // against the set before; what makes a command safe is that the robot
      // can still stop, passively safe, if no later solve succeeds.
      // Failing that, over its whole horizon and the stop after it (a plan
      // that weaves between moving obstacles cannot always stop where it is).
      const FallbackDecision d =
          p.plan ? check(*p.plan, s_.fallback_intervals, m, world) : FallbackDecision{false, {}, "no plan"};
      const int whole = p.plan ? static_cast<int>(p.plan->u.size()) : 0;
      const FallbackDecision w = d.replay || !p.plan ? d : check(*p.plan, whole, m, world);
      const bool passes = (d.replay || w.replay) && holds(d.replay ? d.command : w.command);
      if (passes) {
        out.command = d.replay ? d.command : w.command;
        out.what = Outgoing::What::Plan;
        out.certified = d.replay ? s_.fallback_intervals : whole;
        out.sent = p.late ? kSentLateReplay : d.replay || brake_ok() ? kSentCmd : kSentEvade;
        return out;
      }
      out.refused = true;
      out.reason = d.replay || w.replay ? kHeldReason : d.reason;
      out.sent = p.world_generation < world.generation ? kSentStaleWorld : kSentRefused;
      // The last accepted plan (never the one just refused: the daemon holds
      // a fresh plan apart until it passes).
      replay_or_brake(nullptr, nullptr);
      break;
    }
    case Proposal::Kind::Replay: {
      replay_or_brake(p.late ? kSentLateReplay : kSentReplay, p.late ? kSentLateBrake : kSentReplayRefused);
      if (!p.late && out.what == Outgoing::What::Brake) {
        // Refused only when the replay would hit: none, or one too old to replay, is no refusal.
        const std::string why = out.reason;
        out.refused = why != "no plan" && why != "plan too old";
        if (!out.refused) out.sent = kSentBrake;
      }
      break;
    }
    case Proposal::Kind::Brake:
      out.command = zero;
      out.what = Outgoing::What::Brake;
      out.sent = p.late ? kSentLateBrake : kSentBrake;
      break;
  }
  out.drive_brakes = out.what == Outgoing::What::Brake;
  if (out.what == Outgoing::What::Brake) seek_way_out(m, world, out);
  return out;
}

}  // namespace nmpc
