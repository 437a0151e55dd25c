// References the controller tracks: a constant goal (point stabilization,
// u_r = 0), the thesis circle, or a time-stamped trajectory.
#pragma once

#include <cmath>
#include <string>
#include <vector>

#include "solver/path.hpp"

namespace nmpc {

constexpr double kPi = 3.14159265358979323846;

// Wrap an angle to (-pi, pi].
inline double wrap_angle(double a) {
  a = std::fmod(a + kPi, 2.0 * kPi);
  if (a <= 0.0) a += 2.0 * kPi;
  return a - kPi;
}

// The multiple of 2*pi that, added to `angle`, brings it nearest to `near`.
inline double unwrap_offset(double angle, double near) {
  return 2.0 * kPi * std::round((near - angle) / (2.0 * kPi));
}

// One reference sample: pose (m, m, rad) and velocities (m/s, rad/s).
struct RefPoint {
  double x = 0, y = 0, theta = 0, v = 0, omega = 0;
};

// When a point goal counts as reached (nav2's goal checker): within xy_m of
// the goal and theta_rad of its heading. Zero: never; keep regulating.
struct GoalTolerance {
  double xy_m = 0.0, theta_rad = 0.0;
  bool active() const { return xy_m > 0.0 && theta_rad > 0.0; }
};

class Reference {
 public:
  virtual ~Reference() = default;
  // Reference at task time t_s (seconds since the task started); heading is
  // continuous in t (never wrapped), so the OCP stays smooth.
  virtual RefPoint at(double t_s) const = 0;
  virtual std::string describe() const = 0;
  // True when the reference is a fixed pose with zero velocity.
  virtual bool is_point() const { return false; }
  // A point goal's (or an open path's end's) tolerance (inactive for everything else).
  virtual GoalTolerance tolerance() const { return {}; }
  // A path to follow (the OCP gets a progress state): null for the others.
  virtual const PathTask* path_task() const { return nullptr; }
};

class GoalReference final : public Reference {
 public:
  GoalReference(double x, double y, double theta, GoalTolerance tolerance = {})
      : goal_{x, y, theta, 0.0, 0.0}, tolerance_(tolerance) {}
  RefPoint at(double) const override { return goal_; }
  std::string describe() const override;
  bool is_point() const override { return true; }
  GoalTolerance tolerance() const override { return tolerance_; }

 private:
  RefPoint goal_;
  GoalTolerance tolerance_;
};

// Clockwise circle of the thesis (chapter 5):
// x_r = cx + r sin(w0 t), y_r = cy + r cos(w0 t), theta_r = -w0 t, v_r = r w0, omega_r = -w0.
class CircleReference final : public Reference {
 public:
  CircleReference(double cx, double cy, double radius_m, double w0_radps)
      : cx_(cx), cy_(cy), r_(radius_m), w0_(w0_radps) {}
  RefPoint at(double t) const override {
    return {cx_ + r_ * std::sin(w0_ * t), cy_ + r_ * std::cos(w0_ * t), -w0_ * t, r_ * w0_, -w0_};
  }
  std::string describe() const override;

 private:
  double cx_, cy_, r_, w0_;
};

// Samples (t, x, y, theta, v, omega) with strictly increasing t; linear
// interpolation, heading unwrapped at construction. Before the first sample the
// first pose is held, after the last the last pose is held with zero velocity.
class TrajectoryReference final : public Reference {
 public:
  struct Sample {
    double t, x, y, theta, v, omega;
  };
  explicit TrajectoryReference(std::vector<Sample> samples);  // throws std::invalid_argument
  RefPoint at(double t) const override;
  std::string describe() const override;
  const std::vector<Sample>& samples() const { return samples_; }

 private:
  std::vector<Sample> samples_;
};

// A path to follow (solver/path.hpp): the controller plans along it by its
// own progress state, not by time. at(t) is the same curve as a trajectory
// at the task speed (the pose at arc length speed t; an open path's last pose
// with zero velocity after its end, a closed path's wraps): what tracking it
// would follow, and the goal of an open path (at(+inf)).
class PathReference final : public Reference {
 public:
  explicit PathReference(PathTask task, GoalTolerance tolerance = {});  // throws std::invalid_argument
  RefPoint at(double t_s) const override;
  // The pose at arc length s, heading that of the robot (the tangent's, or against it when reverse).
  RefPoint at_progress(double s) const;
  std::string describe() const override;
  GoalTolerance tolerance() const override { return tolerance_; }
  const PathTask* path_task() const override { return &task_; }

 private:
  PathTask task_;
  GoalTolerance tolerance_;
};

// Samples of the curve as a time-stamped trajectory at the task speed, every
// dt_s from t = 0 to the end of an open path (a closed one: `laps` laps),
// heading unwrapped: tracking the same path, for comparison.
std::vector<TrajectoryReference::Sample> path_as_trajectory(const PathTask& task, double dt_s, double laps = 1.0);

// Reads t,x,y,theta,v,omega CSV (one header line). Throws std::runtime_error
// naming the file and line on bad input.
std::vector<TrajectoryReference::Sample> read_trajectory_csv(const std::string& path);

}  // namespace nmpc
