#include "solver/drive_fault.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "solver/fallback.hpp"

namespace nmpc {

namespace {

// The command acting at t in the record (the newest that acts by then), else `fallback`.
Command acting_at(const InFlight& f, double t, const Command& fallback) {
  Command u = fallback;
  for (const InFlight::Sent& e : f.sent())
    if (e.acts_s <= t + 1e-12) u = e.u;
  return u;
}

int sign(double x) { return x > 0.0 ? 1 : x < 0.0 ? -1 : 0; }

}  // namespace

bool DriveFault::observe(const CommandCheck& check, double t_s, const Command& measured) {
  if (!s_.enabled) return false;
  const InFlight& f = check.in_flight();
  const double m[2] = {measured.v, measured.omega};
  if (!have_ || !(t_s > t_)) {  // the first STATUS (or one not after the last): the prediction starts here
    have_ = true;
    t_ = t_s;
    pred_[0] = m[0];
    pred_[1] = m[1];
    last_[0] = m[0];
    last_[1] = m[1];
    acting_ = acting_at(f, t_s, measured);
    short_since_[0] = short_since_[1] = kNone;
    return false;
  }
  // The drive as the controller models it: the commands acting over [t_, t_s]
  // (a STOP's brake included), through the model's lag, at most at the
  // drive's acceleration limit when speeding up and its braking limit when
  // slowing down.
  const DiscreteModel& model = check.model();
  const OcpSettings& o = check.settings().ocp;
  f.for_each_acting(t_, t_s, acting_, [&](const double* u, double h) {
    for (int k = 0; k < 2; ++k) {
      const double tau = model.lag_tau(k);
      double next = tau > 0.0 ? u[k] + (pred_[k] - u[k]) * std::exp(-h / tau) : u[k];
      const bool faster = std::fabs(next) > std::fabs(pred_[k]) && next * pred_[k] >= 0.0;
      const double a = faster ? o.accel[k] : o.brake_limit(k);
      if (std::isfinite(a)) next = std::clamp(next, pred_[k] - a * h, pred_[k] + a * h);
      pred_[k] = next;
    }
  });
  acting_ = acting_at(f, t_s, acting_);
  t_ = t_s;
  // Per axis: short of the prediction, in its direction, by more than the
  // threshold, and since when without gaining half that toward it (a drive
  // that ramps slower than told still gains; one against a wall does not)
  // and without the prediction reversing (a new direction is a new command).
  bool fault = false;
  double shortfall[2];
  for (int k = 0; k < 2; ++k) {
    const int dir = sign(pred_[k]);
    shortfall[k] = dir * (pred_[k] - m[k]);
    peak_[k] = std::max(peak_[k], shortfall[k]);
    // Gained: in this measurement and the one before (a single jump of a reported velocity is no gain).
    const double gained = std::min(dir * (m[k] - short_from_[k]), dir * (last_[k] - short_from_[k]));
    last_[k] = m[k];
    if (!(shortfall[k] > s_.shortfall[k])) {
      short_since_[k] = kNone;
    } else if (std::isnan(short_since_[k]) || dir != short_sign_[k] || gained >= kGain * s_.shortfall[k]) {
      short_since_[k] = t_s;  // short from here (again: it reversed, or it gained)
      short_from_[k] = m[k];
      short_sign_[k] = sign(pred_[k]);
    }
    fault = fault || t_s - short_since_[k] >= s_.window_s - 1e-9;  // false while NaN
    if (!std::isnan(short_since_[k])) longest_short_s_ = std::max(longest_short_s_, t_s - short_since_[k]);
  }
  if (active_ || !fault) return false;
  active_ = true;
  fault_ = Fault{};
  fault_.since_s = t_s;
  char b[240];
  int n = 0;
  for (int k = 0; k < 2; ++k) {
    fault_.expected[k] = pred_[k];
    fault_.measured[k] = m[k];
    fault_.blocked[k] = t_s - short_since_[k] >= s_.window_s - 1e-9 ? sign(pred_[k]) : 0;
    if (fault_.blocked[k] != 0 && n < 160)
      n += std::snprintf(b + n, sizeof b - n, "%s%s %.3f %s measured against %.3f expected for %.2f s",
                         n ? ", " : "", k == 0 ? "v" : "omega", m[k], k == 0 ? "m/s" : "rad/s", pred_[k],
                         t_s - short_since_[k]);
  }
  fault_.reason = b;
  return true;
}

bool DriveFault::away(const Command& u) const {
  const double c[2] = {u.v, u.omega};
  bool any = false;
  for (int k = 0; k < 2; ++k) {
    if (fault_.blocked[k] == 0) continue;
    any = true;
    if (!(c[k] * fault_.blocked[k] <= -0.1 * s_.shortfall[k])) return false;
  }
  return any;
}

bool DriveFault::react(const CommandCheck& check, Outgoing& out) {
  if (!active_) return false;
  if (out.what != Outgoing::What::Brake && away(out.command)) {
    clear();
    return true;
  }
  // The brake: zero, which the drive brakes from by itself, from what it does
  // (recorded like a STOP: the next command ramps from the measured velocities).
  out.command = clip_command(check.settings().ocp, {0.0, 0.0});
  out.what = Outgoing::What::Brake;
  out.drive_brakes = true;
  out.sent = kSentDriveFault;
  out.reason = "drive fault";
  return false;
}

}  // namespace nmpc
