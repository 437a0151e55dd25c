#include "solver/command_check.hpp"

#include <algorithm>
#include <cmath>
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
  // As the controller: the commands of the last dead time + 2 dt can be acting.
  cap_ = static_cast<std::size_t>(std::ceil(s_.dead_time_s / s_.ocp.dt_s)) + 8;
  if (history_.size() > cap_) history_.erase(history_.begin(), history_.end() - static_cast<long>(cap_));
  history_.reserve(cap_);
}

void CommandCheck::reset() { history_.clear(); }

void CommandCheck::record_sent(double t_s, const Command& u) {
  if (!history_.empty() && std::fabs(history_.back().t_s - t_s) < 1e-9) {
    history_.back().u = u;  // a STOP after a CMD for the same STATUS: the STOP acts
    return;
  }
  if (!history_.empty() && t_s < history_.back().t_s) return;
  if (history_.size() >= cap_) history_.erase(history_.begin());
  history_.push_back({t_s, u});
}

// The command the next one is rate-limited after: the last one sent, or
// without one, what the robot reports it is doing.
Command CommandCheck::last_sent(const Measured& m) const {
  return history_.empty() ? Command{m.v, m.omega} : history_.back().u;
}

void CommandCheck::predict(const Measured& m, double* x0) const {
  const int nx = model_->nx();
  double x[kMaxStates] = {m.pose[kPoseX], m.pose[kPoseY], m.pose[kPoseTheta]};
  if (nx > kPoseSize) {  // the actuated model: the achieved velocities are states
    x[kPoseSize] = m.v;
    x[kPoseSize + 1] = m.omega;
  }
  // Over [t, t + d) the commands sent for earlier STATUS act (the one sent for
  // the STATUS at t_i from t_i + d); before the first known one, the measured
  // velocities go on.
  const double d = s_.dead_time_s, t_to = m.t_s + d;
  Command acting{m.v, m.omega};
  std::size_t i = 0;
  while (i < history_.size() && history_[i].t_s + d <= m.t_s + 1e-12) acting = history_[i++].u;
  double tau = m.t_s, next[kMaxStates];
  while (tau < t_to - 1e-12) {
    const double change = i < history_.size() ? std::min(t_to, history_[i].t_s + d) : t_to;
    if (change > tau) {
      const double u[2] = {acting.v, acting.omega};
      model_->advance(x, u, change - tau, next);
      std::copy(next, next + nx, x);
    }
    tau = std::max(tau, change);
    if (i < history_.size() && history_[i].t_s + d <= tau + 1e-12) acting = history_[i++].u;
  }
  std::copy(x, x + nx, x0);
}

FallbackDecision CommandCheck::check(const Plan& plan, int intervals, const Measured& m, const World& world) const {
  double x0[kMaxStates];
  predict(m, x0);
  const Command last = last_sent(m);
  // x0 is the state at t + dead time: the obstacles are taken from there on.
  return checked_fallback(plan, m.t_s, x0, world.obstacles, intervals, s_.ocp, &last, 0.0, {model_.get(), x0},
                          m.t_s + s_.dead_time_s);
}

FallbackDecision CommandCheck::check_brake(const Measured& m, const World& world) const {
  Plan stop;  // zero from now on: rate_limit ramps to it from the last command sent
  stop.t_s = m.t_s;
  stop.dt_s = s_.ocp.dt_s;
  stop.u.assign(2, Command{0.0, 0.0});
  return check(stop, 1, m, world);
}

Outgoing CommandCheck::decide(const Proposal& p, const Plan& accepted, const Measured& m, const World& world) const {
  Outgoing out;
  const Command last = last_sent(m);
  auto replay_or_brake = [&](const char* sent_replay, const char* sent_brake) {
    const FallbackDecision d = check(accepted, s_.fallback_intervals, m, world);
    out.command = d.command;  // the replayed control, or the brake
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
      // can still stop clear if no later solve succeeds.
      const FallbackDecision d =
          p.plan ? check(*p.plan, s_.fallback_intervals, m, world) : FallbackDecision{false, {}, "no plan"};
      if (d.replay) {
        out.command = d.command;
        out.what = Outgoing::What::Plan;
        out.sent = p.late ? kSentLateReplay : kSentCmd;
        return out;
      }
      out.refused = true;
      out.reason = d.reason;
      out.sent = p.world_generation < world.generation ? kSentStaleWorld : kSentRefused;
      // The last accepted plan, unless it is the one just refused.
      if (p.plan != &accepted) {
        replay_or_brake(nullptr, nullptr);
      } else {
        out.command = rate_limit(s_.ocp, {0.0, 0.0}, &last);
        out.what = Outgoing::What::Brake;
      }
      // Nothing that stops clear (an obstacle is coming at the robot faster than
      // it can get out of the way by stopping): a fresh plan that stays clear
      // over its whole horizon, and stops clear after it, is then the safer command.
      if (out.what == Outgoing::What::Brake && p.plan && !check_brake(m, world).replay) {
        const FallbackDecision whole = check(*p.plan, static_cast<int>(p.plan->u.size()), m, world);
        if (whole.replay) {
          out.command = whole.command;
          out.what = Outgoing::What::Plan;
          out.sent = kSentEvade;
          out.refused = false;
        }
      }
      return out;
    }
    case Proposal::Kind::Replay: {
      replay_or_brake(p.late ? kSentLateReplay : kSentReplay, p.late ? kSentLateBrake : kSentReplayRefused);
      if (!p.late && out.what == Outgoing::What::Brake) {
        // Refused only when the replay would hit: none, or one too old to replay, is no refusal.
        const std::string why = out.reason;
        out.refused = why != "no plan" && why != "plan too old";
        if (!out.refused) out.sent = kSentBrake;
      }
      return out;
    }
    case Proposal::Kind::Brake:
      break;
  }
  out.command = rate_limit(s_.ocp, {0.0, 0.0}, &last);
  out.what = Outgoing::What::Brake;
  out.sent = p.late ? kSentLateBrake : kSentBrake;
  return out;
}

}  // namespace nmpc
