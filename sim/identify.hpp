// nmpc-identify: the drive's dead time, first-order lags and acceleration
// limits, estimated from a log of the commands sent and the velocities
// measured (docs/identify.md). Depends on nothing else of ours.
//
// Model, per channel (v and omega alike), with one dead time d for both:
//   the command sent at t acts from t + d; the velocity follows it as
//   dx/dt = clamp((u - x) / tau, -a, a)   (-b, b while |x| falls: the braking limit b >= a)
// (the plant of sim/plant.hpp, and what nmpcd's actuated model plus its
// acceleration limits assume). It is integrated exactly, piecewise: a ramp at
// the limit a while |u - x| > a tau, an exponential after.
#pragma once

#include <stdexcept>
#include <string>
#include <vector>

namespace nmpc::identify {

struct IdentifyError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

// One stretch of the log without a restart or a gap.
struct Run {
  std::vector<double> t, v, omega;  // the velocities measured, at t (s)
  struct Command {
    double t, v, omega;  // sent at t (before the dead time)
  };
  std::vector<Command> commands;  // by time
};

struct Log {
  std::string file;
  std::string format;  // "telemetry" (nmpcd) or "bridge" (nmpc-aria-bridge --truth-csv / --odom-csv)
  std::vector<Run> runs;
  int rows = 0;
  double period_s = 0.0;  // median sample period
};

// Reads nmpcd's telemetry CSV or the ARIA bridge's log; throws IdentifyError
// naming the file, the line and the column on bad input.
Log read_log(const std::string& path);
Log parse_log(const std::string& text, const std::string& origin);

struct Estimate {
  double value = 0.0;
  double se = 0.0;  // jackknife standard error over the log's blocks
  double lo() const { return value - 2.0 * se < 0.0 ? 0.0 : value - 2.0 * se; }
  double hi() const { return value + 2.0 * se; }
};

struct Options {
  double max_dead_time_s = 1.0;  // searched over [0, max]
  int blocks = 5;                // jackknife blocks
  // Excitation the log must show, per channel: command changes from one
  // command to the next of at least step_v / step_omega, at least min_steps times.
  double step_v = 0.05, step_omega = 0.1;
  int min_steps = 3;
  // The fitted response must have been at its acceleration limit this long
  // (summed over the log), or the limit was not seen.
  double min_limited_s = 1.0;
  // Below this, a time constant is reported as none (kinematic model).
  double min_tau_s = 0.03;
};

struct Result {
  Estimate dead_time_s, tau_v_s, tau_omega_s, accel_v_mps2, accel_omega_radps2;
  // The braking limits: the rate while |v| (|omega|) falls (limits.brake_*).
  Estimate brake_v_mps2, brake_omega_radps2;
  double rms_v = 0.0, rms_omega = 0.0;    // residual of the fitted model (m/s, rad/s)
  double limited_v_s = 0.0, limited_omega_s = 0.0;  // time the fitted response was at a limit
  double brake_limited_v_s = 0.0, brake_limited_omega_s = 0.0;  // ... of it at the braking limit
  int samples = 0;
  bool lag_v() const;  // a time constant worth modelling (>= Options::min_tau_s)
  bool lag_omega() const;
  // A braking limit seen (half of min_limited_s at it) and harder than the
  // acceleration limit beyond both 95% intervals: config_section() writes it.
  bool brakes_harder_v() const;
  bool brakes_harder_omega() const;
  // ... softer than the acceleration limit beyond both intervals: the
  // acceleration key is written as the braking limit (the config's brake
  // cannot be below its accel; the check must not brake harder than the drive).
  bool brakes_softer_v() const;
  bool brakes_softer_omega() const;
  // The values config_section() writes (channel 0: v, 1: omega): the low end of each interval.
  double written_accel(int channel) const;
  double written_brake(int channel) const;
  double min_tau_s = 0.03;
  double min_limited_s = 1.0;
};

// Throws IdentifyError when the log does not excite the drive enough (naming
// what is missing: which channel's steps, which acceleration limit).
Result identify(const Log& log, const Options& options = {});

// The keys of nmpcd's config (robot.dead_time_s, model, limits.accel_*, and
// limits.brake_* where the drive brakes harder), as JSON to merge into it.
std::string config_section(const Result& r);
// A readable table: each value, its standard error and interval.
std::string report(const Log& log, const Result& r);

}  // namespace nmpc::identify
