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
//
// Beside its reported motion an obstacle has motion bounds (its kind's, or
// explicit): what it may do without telling. The check of every outgoing
// command (command_check.hpp) asks of each "may it cover this point at time
// tau?" (may_cover): a person's reach grows from its stamp on, a static
// obstacle's never.
#pragma once

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <string>
#include <vector>

namespace nmpc {

// What an obstacle is decides what it may do without telling anyone: its
// motion bounds (below). Unknown: a moving obstacle counts as a person, one
// standing still as static (a box from a map or a config file); a tracker that
// reports people standing still must say "person".
enum class ObstacleKind { Unknown, Static, Person, Robot };
const char* to_string(ObstacleKind k);
// "unknown", "static", "person", "robot"; false for anything else.
bool parse_kind(const std::string& s, ObstacleKind& k);

// The top speed and acceleration (m/s, m/s^2) an obstacle may use between two
// reports, whatever it reported. A person: a brisk walker's 1.5 m/s, and
// 1.5 m/s^2 (a walker reaches walking speed from standing within a second,
// and turns through 90 degrees within a stride). A robot: a Seekur Jr.'s top
// speed 1.2 m/s and 1 m/s^2. Static: none.
//
// velocity_error: how far the reported velocity may be from the true one
// (m/s). A tracker that takes a velocity from two sightings a period apart
// reports the mean over that period: at 1.5 m/s^2 and 0.25 s it is off by up
// to 0.19 m/s, plus its noise (1 cm at each sighting, 0.25 s apart: up to
// 0.17 m/s at three sigma): 0.35 for a person.
// Another robot that reports its own velocity: 0.05.
struct MotionBounds {
  double speed = 0.0, accel = 0.0, velocity_error = 0.0;
};
inline constexpr MotionBounds kPersonBounds{1.5, 1.5, 0.35};
inline constexpr MotionBounds kRobotBounds{1.2, 1.0, 0.05};

// Faster than this an obstacle is taken for a sensor error (m/s); the bound
// keys (max_speed, max_accel) are capped at the same numbers.
constexpr double kMaxObstacleSpeed = 10.0;
constexpr double kMaxObstacleAccel = 20.0;
// The one range of every time key (a STATUS's t, an obstacle's t): a robot
// clock in Unix-epoch seconds (1.8e9 today) fits, with a microsecond's
// resolution left; beyond it a time is corrupt.
constexpr double kMaxTime_s = 4e9;
constexpr double kMaxCoordinate_m = 1e6, kMaxObstacleRadius_m = 1e3;

struct Obstacle {
  double x = 0, y = 0, r = 0;  // centre at time t (m) and r_o (m): obstacle + robot + safety margin
  double vx = 0, vy = 0;       // velocity of the centre (m/s)
  double t = 0;                // controller time (s) at which the centre is at (x, y)
  long id = -1;                // track id (>= 0) kept across sets; -1: none
  ObstacleKind kind = ObstacleKind::Unknown;
  // Explicit motion bounds (NaN: the kind's, bounds()); all three 0: it keeps to its line.
  double max_speed = std::numeric_limits<double>::quiet_NaN();
  double max_accel = std::numeric_limits<double>::quiet_NaN();
  double velocity_error = std::numeric_limits<double>::quiet_NaN();

  double x_at(double tau) const { return x + vx * (tau - t); }
  double y_at(double tau) const { return y + vy * (tau - t); }
  double speed() const { return std::hypot(vx, vy); }
  bool moving() const { return vx != 0.0 || vy != 0.0; }
  MotionBounds bounds() const {
    MotionBounds b;
    switch (kind) {
      case ObstacleKind::Static: break;
      case ObstacleKind::Person: b = kPersonBounds; break;
      case ObstacleKind::Robot: b = kRobotBounds; break;
      case ObstacleKind::Unknown: if (moving()) b = kPersonBounds; break;
    }
    if (!std::isnan(max_speed)) b.speed = max_speed;
    if (!std::isnan(max_accel)) b.accel = max_accel;
    if (!std::isnan(velocity_error)) b.velocity_error = velocity_error;
    b.speed = std::max(b.speed, speed());  // it already does what it reported
    return b;
  }
  bool bounded() const { const MotionBounds b = bounds(); return b.accel > 0.0 && b.speed > 0.0; }
  // How far beyond r the obstacle may be from its predicted centre at tau,
  // by its acceleration alone (the reachable set is also within
  // speed_reach(tau) of where it was at its stamp: may_cover() uses both).
  double accel_reach(double tau) const { return accel_reach(bounds(), std::max(0.0, tau - t)); }
  // The same with bounds b, s seconds after the stamp.
  static double accel_reach(const MotionBounds& b, double s) { return 0.5 * b.accel * s * s + b.velocity_error * s; }
  // Whether the obstacle (disc r + extra), moving within its bounds from its
  // stamp on, may cover the point (px, py) at time tau: its reachable set is
  // within both the disc around its predicted centre grown by accel_reach
  // (the acceleration, and the error of the reported velocity) and the disc
  // around where it was at t grown by its top speed.
  bool may_cover(double px, double py, double tau, double extra = 0.0) const {
    const double R = r + extra;
    // Squared distances, the bounds once: this runs for every obstacle at every sample of every check.
    const MotionBounds b = bounds();
    const double s = std::max(0.0, tau - t);
    const double dx = px - x_at(tau), dy = py - y_at(tau), reach = R + accel_reach(b, s);
    if (dx * dx + dy * dy >= reach * reach) return false;
    const double sx = px - x, sy = py - y, far = R + b.speed * s;
    return sx * sx + sy * sy < far * far;
  }
};

// Why o cannot be planned against ("" when it can): the first offending field,
// named with its value. The one check of an obstacle: the config's and the
// control API's parser, the controller and the problem all call it.
inline std::string why_invalid(const Obstacle& o) {
  auto bad = [](const char* key, double v, const std::string& need) {
    return std::string(key) + " = " + std::to_string(v) + ": " + need;
  };
  auto up_to = [](double v, const char* what) { return "must be finite and in [0, " + std::to_string(v) + "] " + what; };
  if (!(std::fabs(o.x) <= kMaxCoordinate_m)) return bad("x", o.x, "must be finite and within +-1e6 m");
  if (!(std::fabs(o.y) <= kMaxCoordinate_m)) return bad("y", o.y, "must be finite and within +-1e6 m");
  if (!(o.r > 0.0 && o.r <= kMaxObstacleRadius_m)) return bad("r", o.r, "must be > 0 and <= 1000 m");
  if (!std::isfinite(o.vx)) return bad("vx", o.vx, "must be finite");
  if (!std::isfinite(o.vy)) return bad("vy", o.vy, "must be finite");
  if (!(o.speed() <= kMaxObstacleSpeed))
    return bad("|(vx, vy)|", o.speed(), "must be <= " + std::to_string(kMaxObstacleSpeed) + " m/s (kMaxObstacleSpeed)");
  if (!(std::fabs(o.t) <= kMaxTime_s)) return bad("t", o.t, "must be finite and within +-4e9 s (kMaxTime_s)");
  if (o.id < -1) return "id = " + std::to_string(o.id) + ": must be >= 0 (or -1: none)";
  if (!std::isnan(o.max_speed) && !(o.max_speed >= 0.0 && o.max_speed <= kMaxObstacleSpeed))
    return bad("max_speed", o.max_speed, up_to(kMaxObstacleSpeed, "m/s"));
  if (!std::isnan(o.max_accel) && !(o.max_accel >= 0.0 && o.max_accel <= kMaxObstacleAccel))
    return bad("max_accel", o.max_accel, up_to(kMaxObstacleAccel, "m/s^2"));
  if (!std::isnan(o.velocity_error) && !(o.velocity_error >= 0.0 && o.velocity_error <= kMaxObstacleSpeed))
    return bad("velocity_error", o.velocity_error, up_to(kMaxObstacleSpeed, "m/s"));
  return "";
}

struct World {
  long generation = 0;  // 0: the set the controller was built with
  std::vector<Obstacle> obstacles;
};
using WorldPtr = std::shared_ptr<const World>;

inline const char* to_string(ObstacleKind k) {
  switch (k) {
    case ObstacleKind::Static: return "static";
    case ObstacleKind::Person: return "person";
    case ObstacleKind::Robot: return "robot";
    case ObstacleKind::Unknown: break;
  }
  return "unknown";
}

inline bool parse_kind(const std::string& s, ObstacleKind& k) {
  for (ObstacleKind c : {ObstacleKind::Unknown, ObstacleKind::Static, ObstacleKind::Person, ObstacleKind::Robot})
    if (s == to_string(c)) return k = c, true;
  return false;
}

}  // namespace nmpc
