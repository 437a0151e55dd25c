// The world the controllers read: obstacles with their motion, as one
// immutable, versioned set.
//
// An obstacle is a disc whose centre moves at constant velocity: at controller
// time tau it is at (x + vx (tau - t), y + vy (tau - t)). A static obstacle has
// vx = vy = 0 (and then t does not matter). A sensor's track id, when given,
// lets an obstacle keep its place in the problem (and its multipliers) across
// sets.
//
// A World is published once and never changed: the daemon's I/O thread makes a
// new one for every accepted set (generation + 1) and hands the same
// shared_ptr to every reader (the solve worker, the check of every outgoing
// command), so a result can tell which set it was solved against by its
// generation. Other robots' plans will enter here too, as moving obstacles.
#pragma once

#include <cmath>
#include <memory>
#include <string>
#include <vector>

namespace nmpc {

struct Obstacle {
  double x = 0, y = 0, r = 0;  // centre at time t (m) and r_o (m): obstacle + robot + safety margin
  double vx = 0, vy = 0;       // velocity of the centre (m/s)
  double t = 0;                // controller time (s) at which the centre is at (x, y)
  long id = -1;                // track id (>= 0) kept across sets; -1: none
  double x_at(double tau) const { return x + vx * (tau - t); }
  double y_at(double tau) const { return y + vy * (tau - t); }
  double speed() const { return std::hypot(vx, vy); }
  bool moving() const { return vx != 0.0 || vy != 0.0; }
};

// Faster than this an obstacle is taken for a sensor error (m/s).
constexpr double kMaxObstacleSpeed = 10.0;

// Why o cannot be planned against ("" when it can): the first offending field,
// named with its value. The one check every reader of an obstacle relies on
// (the controller, the problem, the daemon's parser).
inline std::string why_invalid(const Obstacle& o) {
  auto bad = [](const char* key, double v, const char* need) {
    return std::string(key) + " = " + std::to_string(v) + ": " + need;
  };
  if (!std::isfinite(o.x)) return bad("x", o.x, "must be finite");
  if (!std::isfinite(o.y)) return bad("y", o.y, "must be finite");
  if (!std::isfinite(o.r) || !(o.r > 0.0)) return bad("r", o.r, "must be finite and > 0");
  if (!std::isfinite(o.vx)) return bad("vx", o.vx, "must be finite");
  if (!std::isfinite(o.vy)) return bad("vy", o.vy, "must be finite");
  if (!(o.speed() <= kMaxObstacleSpeed))
    return bad("|(vx, vy)|", o.speed(), "must be <= 10 m/s (kMaxObstacleSpeed)");
  if (!std::isfinite(o.t)) return bad("t", o.t, "must be finite");
  if (o.id < -1) return "id = " + std::to_string(o.id) + ": must be >= 0 (or -1: none)";
  return "";
}

struct World {
  long generation = 0;  // 0: the set the controller was built with
  std::vector<Obstacle> obstacles;
};
using WorldPtr = std::shared_ptr<const World>;

}  // namespace nmpc
