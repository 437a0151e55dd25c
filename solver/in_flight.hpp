// The commands in flight: what the robot will do with the commands nmpcd has
// sent and that have not yet acted, and with those acting now.
//
// One model, used by both sides of a tick: the controller predicts its x_0 with
// it (MpcController::predict) and the check of every outgoing command
// (CommandCheck) predicts the state its command will meet with it. The daemon
// keeps the one record (what really went out on the wire) and hands a copy to
// the controller with every STATUS, so the two cannot differ.
//
// Each command acts from its act time: the STATUS's time plus the dead time,
// and later when the reply itself went out late (a reply at the deadline acts
// reply_deadline_s later than one sent at once). A STOP is a command too: the
// drive brakes by itself from what it was doing, at its braking limit.
//
// What the robot does beats what was sent: when the measured velocities are
// far from the command acting on them (a STOP that acted, the bridge's own
// hold or missed-reply stop, an e-stop, a robot pushed), the commands that
// have acted are forgotten: the measured velocities go on until the next
// command still in flight acts, and the next command ramps from them.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstddef>
#include <vector>

#include "solver/model.hpp"
#include "solver/plan.hpp"

namespace nmpc {

struct InFlightSettings {
  double dead_time_s = 0.0;  // from a STATUS's time to when a prompt reply to it acts
  double dt_s = 0.25;        // the control period
  // The drive's braking limits (m/s^2, rad/s^2; +inf: none): a STOP's ramp.
  double brake[2] = {1e300, 1e300};
  // Its acceleration limits (1e300: none). With a finite limit and a model
  // without lag states, the velocities slew toward each command (DriveSlew).
  double accel[2] = {1e300, 1e300};
  // Beyond these differences (m/s, rad/s) between the measured velocities and
  // the command acting on them, the drive is not following what was sent.
  double follow_tolerance[2] = {0.15, 0.5};
};

class InFlight {
 public:
  struct Sent {
    double t_s = 0.0;    // controller time of the STATUS it answered
    double acts_s = 0.0; // controller time from which it acts
    Command u;           // for a STOP: zero
    bool stop = false;   // a STOP line: the drive brakes by itself
  };

  InFlight() = default;
  explicit InFlight(const InFlightSettings& s) { configure(s); }
  // New settings; what is recorded stays (within the new capacity).
  void configure(const InFlightSettings& s);
  const InFlightSettings& settings() const { return s_; }
  // Nothing sent before is known to be in flight (a new connection).
  void reset() { sent_.clear(); }
  // A line that went out for the STATUS at t_s, `late_s` after a prompt reply
  // would have (0: at once). A second line for the same STATUS that acts
  // later is kept beside the first (the robot runs the first until then); one
  // acting at the same time replaces it. One older than the newest is ignored.
  void record(double t_s, const Command& u, double late_s = 0.0, bool stop = false);
  // The same as a copy of another record (the daemon's), without allocating
  // once the capacity is there.
  void assign(const InFlight& other);

  // The STATUS at t_s measured (v, omega): forgets what can no longer act, and
  // what has acted when the drive is not following it (see the top).
  // Returns true when the measurement overrode what was sent.
  bool reconcile(double t_s, const Command& measured);

  // The newest line recorded (null: none).
  const Sent* last() const { return sent_.empty() ? nullptr : &sent_.back(); }
  // The command the next one is rate-limited after: the last CMD sent, or,
  // after a STOP (the drive braking by itself through the dead time) or with
  // nothing recorded, the velocities the drive has when the next command acts:
  // a lag model's states in x (model size, at that time), else `achieved`
  // (predict()'s).
  Command ramp_from_at_act(const DiscreteModel& model, const double* x, const Command& achieved) const;

  // The commands acting over [t_from, t_to), before the first recorded one
  // `before`: f(u, h) per piece, in order (a STOP's ramp in pieces of at most dt / 4).
  // stop_as_zero: a STOP is given as the command zero, for a caller that
  // slews toward each command at the braking limit itself (DriveSlew: the
  // ramp given to it would be lagged twice).
  template <class F>
  void for_each_acting(double t_from, double t_to, Command before, F&& f, bool stop_as_zero = false) const;
  // The state at t_to from x (model size) at t_from, through the commands acting.
  // A model without lag states and a drive with limits: the velocities slew
  // from `before` (the measured) toward each command at its limits
  // (DriveSlew); `achieved`, when given, gets them at t_to (else the last
  // command acting, which such a model reaches at once).
  void predict(const DiscreteModel& model, double t_from, double t_to, const double* x, const Command& before,
               double* out, Command* achieved = nullptr) const;
  // The drive's slew (DriveSlew) for a model without lag states.
  DriveSlew slew() const;
  // What drives `model` over [t_from, t_to): f(u, h) per piece, in order, with
  // u the velocities the model is advanced with. A model without lag states
  // and a drive with limits: the mean velocities of each piece (at most dt / 8)
  // as the drive slews from `before` (the velocities at t_from, also the
  // command before the first recorded one) toward the commands acting; else
  // the commands acting. `achieved`, when given, gets the velocities at t_to.
  // The one model of the drive: predict() and the controller's estimator use it.
  template <class F>
  void for_each_driven(const DiscreteModel& model, double t_from, double t_to, const Command& before, F&& f,
                       Command* achieved = nullptr) const;

  const std::vector<Sent>& sent() const { return sent_; }
  std::size_t capacity() const { return cap_; }

 private:
  InFlightSettings s_;
  std::vector<Sent> sent_;  // oldest first
  std::size_t cap_ = 8;
};

template <class F>
void InFlight::for_each_acting(double t_from, double t_to, Command before, F&& f, bool stop_as_zero) const {
  Command acting = before;
  bool stop = false;
  double stop_t = t_from;  // when the acting STOP started to act (or t_from)
  Command stop_from = before;
  std::size_t i = 0;
  auto take = [&](const Sent& e, double at) {
    if (e.stop && !stop) stop_from = acting, stop_t = at;
    stop = e.stop;
    acting = e.u;
  };
  while (i < sent_.size() && sent_[i].acts_s <= t_from + 1e-12) take(sent_[i++], t_from);
  if (stop) stop_t = t_from, stop_from = before;  // a STOP acting at t_from brakes from what is measured
  double tau = t_from;
  while (tau < t_to - 1e-12) {
    const double change = i < sent_.size() ? std::min(t_to, sent_[i].acts_s) : t_to;
    if (change > tau) {
      if (!stop || stop_as_zero) {
        const double u[2] = {stop ? 0.0 : acting.v, stop ? 0.0 : acting.omega};
        f(u, change - tau);
      } else {
        // The drive's own brake: from stop_from toward zero at the braking limits.
        const double piece = s_.dt_s / 4.0;
        for (double a = tau; a < change - 1e-12; a += piece) {
          const double b = std::min(change, a + piece), mid = 0.5 * (a + b) - stop_t;
          double u[2] = {stop_from.v, stop_from.omega};
          for (int k = 0; k < 2; ++k) {
            const double dv = s_.brake[k] * mid;
            u[k] = u[k] > 0.0 ? std::max(0.0, u[k] - dv) : std::min(0.0, u[k] + dv);
          }
          f(u, b - a);
        }
      }
    }
    tau = std::max(tau, change);
    while (i < sent_.size() && sent_[i].acts_s <= tau + 1e-12) take(sent_[i++], tau);
  }
}

template <class F>
void InFlight::for_each_driven(const DiscreteModel& model, double t_from, double t_to, const Command& before, F&& f,
                               Command* achieved) const {
  const DriveSlew d = slew();
  const bool slewing = model.nx() == kPoseSize && d.active();
  double va[2] = {before.v, before.omega};
  // Slewing, a STOP is the slew toward zero at the braking limit: the drive's own brake.
  for_each_acting(t_from, t_to, before, [&](const double* u, double h) {
    if (!slewing) {
      f(u, h);
      va[0] = u[0], va[1] = u[1];
      return;
    }
    const int n = std::max(1, static_cast<int>(std::ceil(h / (s_.dt_s / 8.0) - 1e-9)));
    for (int i = 0; i < n; ++i) {
      double mean[2];
      d.step(va, u, h / n, mean);
      f(static_cast<const double*>(mean), h / n);
    }
  }, slewing);
  if (achieved) *achieved = Command{va[0], va[1]};
}

}  // namespace nmpc
