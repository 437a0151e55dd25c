// Extended Kalman filter over the controller's model state (x, y, theta and,
// for the actuated model, v, omega), driven by the commands sent (each acting
// from its STATUS's time + dead time, as in the controller's prediction).
// Measurements: the pose of every STATUS, and its v, omega when the model has
// them as states and velocity_sigma > 0. The process noise covers what the
// model does not know (acceleration limits, slip); a measurement whose
// normalized innovation is beyond reset_gate (a relocalization, a teleport in
// a simulator) resets the filter to it.
#pragma once

#include <Eigen/Dense>

#include <memory>

#include "solver/model.hpp"

namespace nmpc {

struct EstimatorSettings {
  double pose_sigma_m = 0.005;        // std dev of the reported position
  double heading_sigma_rad = 0.005;   // ... of the reported heading
  double velocity_sigma[2] = {0.0, 0.0};   // ... of the reported v, omega (0: not used)
  // Measured on the lagging plants (5 mm / 5 mrad noise): 0.01 left 3 cm of
  // noise-driven wander at the goal, 0.0005 brings it under 1-2 cm.
  double process_pos = 0.0005;        // m per sqrt(s): position random walk beyond the model
  double process_heading = 0.0005;    // rad per sqrt(s)
  double process_vel[2] = {0.2, 0.3};  // actuator states, per sqrt(s)
  double reset_gate = 25.0;           // normalized innovation squared that resets the filter
};

class Ekf {
 public:
  static constexpr int kMax = 5;
  using Vec = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMax, 1>;
  using Mat = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0, kMax, kMax>;

  Ekf(std::shared_ptr<const DiscreteModel> model, const EstimatorSettings& s);

  bool initialized() const { return init_; }
  void clear() { init_ = false; }  // the next measurement restarts it
  // Starts from a measurement (pose, then actuator states as measured).
  void reset(double t_s, const double* z);
  // Propagates the estimate by h seconds under control u.
  void predict(const double u[2], double h);
  // Fuses a measurement at the current time; false when it was beyond the
  // gate and the filter was reset to it instead.
  bool update(double t_s, const double* z);

  const double* state() const { return x_.data(); }
  double time() const { return t_; }
  const Mat& covariance() const { return P_; }

 private:
  std::shared_ptr<const DiscreteModel> model_;
  EstimatorSettings s_;
  int n_ = 3;
  bool init_ = false;
  double t_ = 0.0;
  Vec x_;
  Mat P_;
};

}  // namespace nmpc
