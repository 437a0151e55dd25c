#include "sim/plant.hpp"

#include <algorithm>
#include <cmath>

namespace nmpc::sim {

PlantSettings mobilesim_profile() {
  PlantSettings s;
  s.dead_time_s = 0.25;
  s.accel_v_mps2 = 0.3;
  s.accel_omega_radps2 = 100.0 * 3.14159265358979323846 / 180.0;
  return s;
}

PlantSettings lagged_profile() {
  PlantSettings s = mobilesim_profile();
  s.dead_time_s = 0.2;
  s.tau_v_s = 0.3;
  s.tau_omega_s = 0.2;
  return s;
}

Plant::Plant(const PlantSettings& s, double x, double y, double theta) : s_(s), rng_(s.seed) {
  st_.x = x;
  st_.y = y;
  st_.theta = theta;
}

void Plant::command(double v, double omega) {
  pending_.push_back({st_.t + s_.dead_time_s, v, omega});
}

namespace {
// First-order lag toward target, then the acceleration limit, over h seconds;
// `limited` is set when the limit cut the lag's step short (by more than rounding).
double actuate(double current, double target, double tau, double accel, double h, bool& limited) {
  double next = tau > 0.0 ? target + (current - target) * std::exp(-h / tau) : target;
  const double dmax = accel * h;
  const double out = std::clamp(next, current - dmax, current + dmax);
  limited = limited || std::fabs(out - next) > 1e-12 + 1e-9 * dmax;
  return out;
}
// sin(a)/a, stable near 0.
double sinc(double a) { return std::fabs(a) < 1e-6 ? 1.0 - a * a / 6.0 : std::sin(a) / a; }
}  // namespace

void Plant::step(double h) {
  while (!pending_.empty() && pending_.front().t_effective <= st_.t + 1e-12) {
    target_v_ = std::clamp(pending_.front().v, -s_.v_max_mps, s_.v_max_mps);
    target_omega_ = std::clamp(pending_.front().omega, -s_.omega_max_radps, s_.omega_max_radps);
    pending_.pop_front();
  }
  const double v0 = st_.v, w0 = st_.omega;
  bool limited = false;
  st_.v = actuate(v0, target_v_, s_.tau_v_s, s_.accel_v_mps2, h, limited);
  st_.omega = actuate(w0, target_omega_, s_.tau_omega_s, s_.accel_omega_radps2, h, limited);
  if (limited) accel_limited_s_ += h;
  // Exact arc for the step's mean velocities (exact when they are constant).
  const double v = 0.5 * (v0 + st_.v), w = 0.5 * (w0 + st_.omega);
  const double dth = w * h;
  const double mid = st_.theta + 0.5 * dth;
  const double chord = v * h * sinc(0.5 * dth);
  st_.x += chord * std::cos(mid);
  st_.y += chord * std::sin(mid);
  st_.theta += dth;
  st_.t += h;
}

PlantState Plant::measured() {
  PlantState m = st_;
  if (s_.noise_xy_m > 0.0) {
    std::normal_distribution<double> n(0.0, s_.noise_xy_m);
    m.x += n(rng_);
    m.y += n(rng_);
  }
  if (s_.noise_theta_rad > 0.0) {
    std::normal_distribution<double> n(0.0, s_.noise_theta_rad);
    m.theta += n(rng_);
  }
  return m;
}

}  // namespace nmpc::sim
