// Simulated robot: unicycle integrated at fine resolution with an actuator
// model (dead time, first-order lag, acceleration limits, saturation) and pose
// noise on what it reports. With the default settings it is the perfect plant
// of the thesis's "ACADO simulation": commanded velocity applied exactly.
#pragma once

#include <deque>
#include <limits>
#include <random>
#include <vector>

#include "solver/world.hpp"

namespace nmpc::sim {

struct PlantSettings {
  double step_s = 1e-3;             // integration step
  double dead_time_s = 0.0;         // command to first effect
  double tau_v_s = 0.0;             // first-order lag time constants (0 = none)
  double tau_omega_s = 0.0;
  double accel_v_mps2 = std::numeric_limits<double>::infinity();  // |dv/dt| limit
  double accel_omega_radps2 = std::numeric_limits<double>::infinity();
  // |dv/dt| limit while |v| falls (NaN: the acceleration limit): a drive may brake harder.
  double brake_v_mps2 = std::numeric_limits<double>::quiet_NaN();
  double brake_omega_radps2 = std::numeric_limits<double>::quiet_NaN();
  double v_max_mps = std::numeric_limits<double>::infinity();     // saturation |v|
  double omega_max_radps = std::numeric_limits<double>::infinity();
  double noise_xy_m = 0.0;          // std dev of reported position noise
  double noise_theta_rad = 0.0;     // std dev of reported heading noise
  unsigned seed = 1;
  // Discs the robot's centre cannot enter (a box or a wall, r including the
  // robot's half-size): a step that would take the centre deeper into one
  // leaves the position where it was and the velocity v at zero (the wheels
  // do not turn against it; turning on the spot still does). Nobody is told.
  struct Block {
    double x = 0, y = 0, r = 0;
  };
  std::vector<Block> blocks;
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
  const PlantSettings& settings() const { return s_; }
  // What a localization system would report: truth plus noise.
  PlantState measured();
  // Time (s) during which the acceleration limit cut the first-order lag
  // short: the drive did not do what a lag model of it predicts.
  double accel_limited_s() const { return accel_limited_s_; }
  // The first time a block stopped the robot (NaN: never), and the time it has spent stopped by one.
  double first_blocked_t() const { return first_blocked_t_; }
  double blocked_s() const { return blocked_s_; }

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
  double first_blocked_t_ = std::numeric_limits<double>::quiet_NaN(), blocked_s_ = 0.0;
  std::mt19937 rng_;
};

// The true obstacles of a simulated world: discs moving at constant velocity,
// or walkers that turn by a random angle (45 to 135 degrees either way, from
// the seed) every turn_every_s, which no sensor reports in advance.
struct TrueObstacle {
  double x = 0, y = 0, r = 0;  // centre at time 0, r_o
  double vx = 0, vy = 0;       // velocity (of the first leg, for a walker)
  double turn_every_s = 0.0;   // > 0: a walker
  long id = -1;                // the track id a sensor reports (-1: none)
};

// What the controller is fed each tick, as a sensor would.
struct SensorSettings {
  double noise_xy_m = 0.0;   // std dev of the reported centre
  bool hide_motion = false;  // report vx = vy = 0 (the controller sees a static disc that jumps)
  bool ids = true;           // report the track ids
  bool shuffle = false;      // report in a random order every time (sensors do not keep one)
  unsigned seed = 7;
  // What the sensor says each obstacle is (world.hpp: its motion bounds).
  ObstacleKind kind = ObstacleKind::Unknown;
  double max_speed = std::numeric_limits<double>::quiet_NaN();
  double max_accel = std::numeric_limits<double>::quiet_NaN();
  double velocity_error = std::numeric_limits<double>::quiet_NaN();
};

class ObstacleField {
 public:
  // Walkers' legs are drawn up to horizon_s (after it the last leg goes on).
  explicit ObstacleField(std::vector<TrueObstacle> obstacles, unsigned seed = 1, double horizon_s = 600.0);
  std::size_t size() const { return legs_.size(); }
  double radius(std::size_t i) const { return r_[i]; }
  // True centre and velocity of obstacle i at time t >= 0.
  void state(std::size_t i, double t, double& x, double& y, double& vx, double& vy) const;
  // min over obstacles of |p - o_i(t)| - r_i (+inf without obstacles).
  double clearance(double x, double y, double t) const;
  // The set a sensor reports at time t: centres (with noise) stamped t, the
  // current velocities (or zero: hide_motion), the ids.
  void sense(double t, const SensorSettings& s, std::vector<Obstacle>& out);

 private:
  struct Leg {
    double t0, x0, y0, vx, vy;
  };
  std::vector<std::vector<Leg>> legs_;
  std::vector<double> r_;
  std::vector<long> id_;
  std::mt19937 rng_;
  std::vector<std::size_t> order_;
};

}  // namespace nmpc::sim
