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
// The braking limit `brake` (NaN: accel) while |current| falls.
double actuate(double current, double target, double tau, double accel, double brake, double h, bool& limited) {
  double next = tau > 0.0 ? target + (current - target) * std::exp(-h / tau) : target;
  const double dmax = (current * (next - current) < 0.0 && !std::isnan(brake) ? brake : accel) * h;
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
  st_.v = actuate(v0, target_v_, s_.tau_v_s, s_.accel_v_mps2, s_.brake_v_mps2, h, limited);
  st_.omega = actuate(w0, target_omega_, s_.tau_omega_s, s_.accel_omega_radps2, s_.brake_omega_radps2, h, limited);
  if (limited) accel_limited_s_ += h;
  // Exact arc for the step's mean velocities (exact when they are constant).
  const double v = 0.5 * (v0 + st_.v), w = 0.5 * (w0 + st_.omega);
  const double dth = w * h;
  const double mid = st_.theta + 0.5 * dth;
  const double chord = v * h * sinc(0.5 * dth);
  const double x = st_.x + chord * std::cos(mid), y = st_.y + chord * std::sin(mid);
  bool blocked = false;
  for (const PlantSettings::Block& b : s_.blocks) {
    const double d = std::hypot(x - b.x, y - b.y);
    blocked = blocked || (d < b.r && d < std::hypot(st_.x - b.x, st_.y - b.y));
  }
  if (blocked) {  // pushing into it: it does not give, the wheels stop
    st_.v = 0.0;
    if (std::isnan(first_blocked_t_)) first_blocked_t_ = st_.t;
    blocked_s_ += h;
  } else {
    st_.x = x;
    st_.y = y;
  }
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

ObstacleField::ObstacleField(std::vector<TrueObstacle> obstacles, unsigned seed, double horizon_s) : rng_(seed) {
  std::mt19937 turns(seed);
  std::uniform_real_distribution<double> angle(0.25 * 3.14159265358979323846, 0.75 * 3.14159265358979323846);
  std::bernoulli_distribution side(0.5);
  for (const TrueObstacle& o : obstacles) {
    std::vector<Leg> legs{{0.0, o.x, o.y, o.vx, o.vy}};
    for (double t = o.turn_every_s; o.turn_every_s > 0.0 && t < horizon_s; t += o.turn_every_s) {
      const Leg& p = legs.back();
      const double a = side(turns) ? angle(turns) : -angle(turns);
      const double c = std::cos(a), sn = std::sin(a);
      legs.push_back({t, p.x0 + p.vx * (t - p.t0), p.y0 + p.vy * (t - p.t0), c * p.vx - sn * p.vy, sn * p.vx + c * p.vy});
    }
    legs_.push_back(std::move(legs));
    r_.push_back(o.r);
    id_.push_back(o.id);
  }
}

void ObstacleField::state(std::size_t i, double t, double& x, double& y, double& vx, double& vy) const {
  const std::vector<Leg>& legs = legs_[i];
  std::size_t k = 0;
  if (legs.size() > 1) {
    const double T = legs[1].t0;  // legs are turn_every_s long
    k = std::min(legs.size() - 1, static_cast<std::size_t>(std::max(0.0, std::floor(t / T))));
    while (k > 0 && legs[k].t0 > t) --k;  // rounding at a leg's start
  }
  const Leg& l = legs[k];
  x = l.x0 + l.vx * (t - l.t0);
  y = l.y0 + l.vy * (t - l.t0);
  vx = l.vx;
  vy = l.vy;
}

double ObstacleField::clearance(double px, double py, double t) const {
  double c = std::numeric_limits<double>::infinity();
  for (std::size_t i = 0; i < size(); ++i) {
    double x, y, vx, vy;
    state(i, t, x, y, vx, vy);
    c = std::min(c, std::hypot(px - x, py - y) - r_[i]);
  }
  return c;
}

void ObstacleField::sense(double t, const SensorSettings& s, std::vector<Obstacle>& out) {
  out.clear();
  order_.resize(size());
  for (std::size_t i = 0; i < size(); ++i) order_[i] = i;
  if (s.shuffle) std::shuffle(order_.begin(), order_.end(), rng_);
  std::normal_distribution<double> noise(0.0, s.noise_xy_m > 0.0 ? s.noise_xy_m : 1.0);
  for (std::size_t i : order_) {
    Obstacle o;
    double vx, vy;
    state(i, t, o.x, o.y, vx, vy);
    if (s.noise_xy_m > 0.0) {
      o.x += noise(rng_);
      o.y += noise(rng_);
    }
    o.r = r_[i];
    o.vx = s.hide_motion ? 0.0 : vx;
    o.vy = s.hide_motion ? 0.0 : vy;
    o.t = t;
    o.id = s.ids ? id_[i] : -1;
    o.kind = s.kind;
    o.max_speed = s.max_speed;
    o.max_accel = s.max_accel;
    o.velocity_error = s.velocity_error;
    out.push_back(o);
  }
}

}  // namespace nmpc::sim
