// Simulated robot: unicycle integrated at fine resolution with an actuator
// model (dead time, first-order lag, acceleration limits, saturation) and pose
// noise on what it reports. With the default settings it is the perfect plant
// of the thesis's "ACADO simulation": commanded velocity applied exactly.
#pragma once

#include <deque>
#include <limits>
#include <random>

namespace nmpc::sim {

struct PlantSettings {
  double step_s = 1e-3;             // integration step
  double dead_time_s = 0.0;         // command to first effect
  double tau_v_s = 0.0;             // first-order lag time constants (0 = none)
  double tau_omega_s = 0.0;
  double accel_v_mps2 = std::numeric_limits<double>::infinity();  // |dv/dt| limit
  double accel_omega_radps2 = std::numeric_limits<double>::infinity();
  double v_max_mps = std::numeric_limits<double>::infinity();     // saturation |v|
  double omega_max_radps = std::numeric_limits<double>::infinity();
  double noise_xy_m = 0.0;          // std dev of reported position noise
  double noise_theta_rad = 0.0;     // std dev of reported heading noise
  unsigned seed = 1;
};

// Settings that reproduce what MobileSim's (AMRISim's) Seekur Jr. model shows:
// ~0.25 s from command to first visible change, 0.3 m/s^2 and 100 deg/s^2.
PlantSettings mobilesim_profile();
// First-order lag and dead time: tau_v 0.3 s, tau_omega 0.2 s, 0.2 s dead time,
// plus MobileSim's acceleration limits (a lagging skid-steer drive).
PlantSettings lagged_profile();

struct PlantState {
  double t = 0, x = 0, y = 0, theta = 0, v = 0, omega = 0;
};

class Plant {
 public:
  Plant(const PlantSettings& s, double x, double y, double theta);

  // Command (m/s, rad/s) given now; it takes effect after the dead time.
  void command(double v, double omega);
  // Integrate for duration_s; on_step(state) is called after every fine step.
  template <class F>
  void advance(double duration_s, F&& on_step) {
    const double t_end = st_.t + duration_s;
    while (st_.t < t_end - 1e-12) {
      step(std::min(s_.step_s, t_end - st_.t));
      on_step(static_cast<const PlantState&>(st_));
    }
  }
  void advance(double duration_s) {
    advance(duration_s, [](const PlantState&) {});
  }

  const PlantState& truth() const { return st_; }
  // What a localization system would report: truth plus noise.
  PlantState measured();
  // Time (s) during which the acceleration limit cut the first-order lag
  // short: the drive did not do what a lag model of it predicts.
  double accel_limited_s() const { return accel_limited_s_; }

 private:
  void step(double h);
  struct Pending {
    double t_effective, v, omega;
  };
  PlantSettings s_;
  PlantState st_;
  std::deque<Pending> pending_;
  double target_v_ = 0.0, target_omega_ = 0.0;
  double accel_limited_s_ = 0.0;
  std::mt19937 rng_;
};

}  // namespace nmpc::sim
