#include "solver/in_flight.hpp"

#include <algorithm>
#include <cmath>

namespace nmpc {

void InFlight::configure(const InFlightSettings& s) {
  s_ = s;
  // The commands of the last dead time + 2 dt can be acting (a reply at the
  // deadline acts up to a period later): no allocation on the tick path.
  cap_ = static_cast<std::size_t>(std::ceil(s_.dead_time_s / s_.dt_s)) + 8;
  if (sent_.size() > cap_) sent_.erase(sent_.begin(), sent_.end() - static_cast<long>(cap_));
  sent_.reserve(cap_);
}

void InFlight::record(double t_s, const Command& u, double late_s, bool stop) {
  const Sent e{t_s, t_s + s_.dead_time_s + std::max(0.0, late_s), stop ? Command{0.0, 0.0} : u, stop};
  if (!sent_.empty() && t_s < sent_.back().t_s - 1e-9) return;  // older than what is known
  // A second line for the same STATUS (a STOP after a CMD, a CMD after the
  // link's STOP): the robot runs the first until the second acts, so both are
  // kept, each from its own act time; one acting no later than the first
  // replaces it (lockstep: both at once).
  if (!sent_.empty() && std::fabs(sent_.back().t_s - t_s) < 1e-9 && e.acts_s <= sent_.back().acts_s + 1e-12) {
    sent_.back() = e;
    sent_.back().acts_s = std::max(sent_.back().acts_s, e.acts_s);
    return;
  }
  if (sent_.size() >= cap_) sent_.erase(sent_.begin());
  sent_.push_back(e);
}

void InFlight::assign(const InFlight& other) {
  s_ = other.s_;
  cap_ = other.cap_;
  sent_.assign(other.sent_.begin(), other.sent_.end());  // within the reserved capacity
}

bool InFlight::reconcile(double t_s, const Command& measured) {
  // What acted before the last dead time + 2 dt can no longer act.
  while (!sent_.empty() && sent_.front().acts_s < t_s - 2.0 * s_.dt_s) sent_.erase(sent_.begin());
  const Sent* acting = nullptr;
  for (const Sent& e : sent_)
    if (e.acts_s <= t_s + 1e-12) acting = &e;
  if (!acting || acting->stop) return false;  // a STOP's ramp starts from the measured
  const bool off = std::fabs(measured.v - acting->u.v) > s_.follow_tolerance[0] ||
                   std::fabs(measured.omega - acting->u.omega) > s_.follow_tolerance[1];
  if (!off) return false;
  // The drive is not doing what was sent: what has acted is forgotten.
  sent_.erase(std::remove_if(sent_.begin(), sent_.end(), [&](const Sent& e) { return e.acts_s <= t_s + 1e-12; }),
              sent_.end());
  return true;
}

Command InFlight::ramp_from_at_act(const DiscreteModel& model, const double* x, const Command& achieved) const {
  if (!sent_.empty() && !sent_.back().stop) return sent_.back().u;
  if (model.nx() >= kPoseSize + 2) return {x[kPoseSize], x[kPoseSize + 1]};
  return achieved;
}

DriveSlew InFlight::slew() const {
  DriveSlew d;
  for (int k = 0; k < 2; ++k) d.accel[k] = s_.accel[k], d.brake[k] = s_.brake[k];
  return d;
}

void InFlight::predict(const DiscreteModel& model, double t_from, double t_to, const double* x, const Command& before,
                       double* out, Command* achieved) const {
  const int nx = model.nx();
  std::copy(x, x + nx, out);
  double next[kMaxStates];
  for_each_driven(model, t_from, t_to, before, [&](const double* u, double h) {
    model.advance(out, u, h, next);
    std::copy(next, next + nx, out);
  }, achieved);
}

}  // namespace nmpc
