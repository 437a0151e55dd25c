#include "sim/crowd.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

namespace nmpc::sim {

namespace {
constexpr double kPi = 3.14159265358979323846;
double wrap(double a) { return std::remainder(a, 2.0 * kPi); }
}  // namespace

std::vector<WalkerSpec> walker_specs(const std::vector<config::SimWalker>& ws) {
  std::vector<WalkerSpec> out;
  for (const config::SimWalker& w : ws) {
    WalkerSpec s;
    s.x = w.start[0];
    s.y = w.start[1];
    s.heading_rad = w.heading_deg * kPi / 180.0;
    s.speed_mps = w.speed_mps;
    s.r = w.r;
    s.turn_every_s = w.turn_every_s;
    s.turn_deg = w.turn_deg;
    s.aimed = w.aimed;
    s.turn_rate_radps = w.turn_rate_radps;
    s.accel_mps2 = w.accel_mps2;
    s.has_goal = w.has_goal;
    s.goal = w.goal;
    s.walk_on = w.walk_on;
    s.trigger_m = w.trigger_m;
    s.hidden_until_start = w.hidden_until_start;
    out.push_back(s);
  }
  return out;
}

Crowd::Crowd(std::vector<WalkerSpec> specs, unsigned seed) : specs_(std::move(specs)) {
  for (std::size_t i = 0; i < specs_.size(); ++i) {
    const WalkerSpec& s = specs_[i];
    std::seed_seq seq{seed, static_cast<unsigned>(i), 0x5eedu};
    rng_.emplace_back(seq);
    WalkerState w;
    w.x = s.x;
    w.y = s.y;
    w.heading = s.has_goal ? std::atan2(s.goal[1] - s.y, s.goal[0] - s.x) : s.heading_rad;
    w.started = !(s.trigger_m > 0.0);
    st_.push_back(w);
    target_heading_.push_back(w.heading);
    next_turn_t_.push_back(s.turn_every_s[1] > 0.0
                               ? std::uniform_real_distribution<double>(s.turn_every_s[0], s.turn_every_s[1])(rng_[i])
                               : INFINITY);
  }
}

void Crowd::step(double h, double rx, double ry) {
  const double t1 = t_ + h;
  for (std::size_t i = 0; i < specs_.size(); ++i) {
    const WalkerSpec& s = specs_[i];
    WalkerState& w = st_[i];
    if (!w.started && std::hypot(rx - s.x, ry - s.y) <= s.trigger_m) {
      w.started = true;
      // Its turns count from when it sets off.
      if (s.turn_every_s[1] > 0.0) next_turn_t_[i] = t_ + std::uniform_real_distribution<double>(s.turn_every_s[0], s.turn_every_s[1])(rng_[i]);
    }
    double target_speed = w.started ? s.speed_mps : 0.0;
    const bool to_goal = s.has_goal && !w.at_goal;
    if (w.started && to_goal) {
      const double dx = s.goal[0] - w.x, dy = s.goal[1] - w.y, d = std::hypot(dx, dy);
      if (d > 0.02) target_heading_[i] = std::atan2(dy, dx);
      // Brake to stop at the goal (a walk-on walker keeps its pace).
      if (!s.walk_on) target_speed = std::min(target_speed, std::sqrt(2.0 * s.accel_mps2 * std::max(0.0, d - 0.01)));
      if (d <= (s.walk_on ? std::max(0.05, w.speed * h) : 0.02)) {
        w.at_goal = true;
        if (s.turn_every_s[1] > 0.0)
          next_turn_t_[i] = t_ + std::uniform_real_distribution<double>(s.turn_every_s[0], s.turn_every_s[1])(rng_[i]);
      }
    }
    if (s.has_goal && w.at_goal && !s.walk_on) target_speed = 0.0;
    // A turn: towards the robot (aimed), or by a random angle either way.
    if (w.started && !to_goal && t1 >= next_turn_t_[i]) {
      std::mt19937& g = rng_[i];
      const bool aimed = std::bernoulli_distribution(std::clamp(s.aimed, 0.0, 1.0))(g);
      const double mag = std::uniform_real_distribution<double>(s.turn_deg[0], s.turn_deg[1])(g) * kPi / 180.0;
      const bool left = std::bernoulli_distribution(0.5)(g);
      if (aimed)
        target_heading_[i] = std::atan2(ry - w.y, rx - w.x);
      else
        target_heading_[i] = wrap(w.heading + (left ? mag : -mag));
      next_turn_t_[i] += std::uniform_real_distribution<double>(s.turn_every_s[0], s.turn_every_s[1])(g);
      ++turns_;
    }
    // Bounded turn rate (and centripetal acceleration), bounded speed change.
    const double rate = std::min(s.turn_rate_radps, s.accel_mps2 / std::max(w.speed, 1e-3));
    const double dh = std::clamp(wrap(target_heading_[i] - w.heading), -rate * h, rate * h);
    const double v0 = w.speed;
    w.speed = v0 + std::clamp(target_speed - v0, -s.accel_mps2 * h, s.accel_mps2 * h);
    const double mid = w.heading + 0.5 * dh, v = 0.5 * (v0 + w.speed);
    w.x += v * std::cos(mid) * h;
    w.y += v * std::sin(mid) * h;
    w.heading = wrap(w.heading + dh);
    w.vx = w.speed * std::cos(w.heading);
    w.vy = w.speed * std::sin(w.heading);
  }
  t_ = t1;
}

void Crowd::advance_to(double t, double rx, double ry, double max_step_s) {
  while (t_ < t - 1e-12) step(std::min(max_step_s, t - t_), rx, ry);
}

void Tracker::sense(const Crowd& crowd, double t, std::vector<Obstacle>& out) {
  last_.resize(crowd.size());
  std::normal_distribution<double> noise(0.0, s_.noise_m > 0.0 ? s_.noise_m : 1.0);
  for (std::size_t i = 0; i < crowd.size(); ++i) {
    // Drawn for every walker every time, seen or not: the noise of one does
    // not depend on whether another is hidden.
    const double nx = s_.noise_m > 0.0 ? noise(rng_) : 0.0, ny = s_.noise_m > 0.0 ? noise(rng_) : 0.0;
    if (!crowd.visible(i)) {
      last_[i].seen = false;
      continue;
    }
    const WalkerState& w = crowd.state(i);
    Obstacle o;
    o.x = w.x + nx;
    o.y = w.y + ny;
    o.r = crowd.spec(i).r + s_.robot_radius_m;
    Last& l = last_[i];
    if (l.seen && t > l.t) {
      o.vx = (o.x - l.x) / (t - l.t);
      o.vy = (o.y - l.y) / (t - l.t);
    }
    o.t = t;
    o.id = s_.first_id + static_cast<long>(i);
    mark_person(o);
    l = {true, t, o.x, o.y};
    out.push_back(o);
  }
}

std::string persons_json(const std::vector<Obstacle>& obs) {
  std::string s;
  char b[320];
  for (const Obstacle& o : obs) {
    std::snprintf(b, sizeof b, R"(%s{%s"id": %ld, "x": %.9g, "y": %.9g, "r": %.9g, "vx": %.9g, "vy": %.9g, "t": %.6f})",
                  s.empty() ? "" : ", ", kPersonKindJson, o.id, o.x, o.y, o.r, o.vx,
                  o.vy, o.t);
    s += b;
  }
  return s;
}

}  // namespace nmpc::sim
