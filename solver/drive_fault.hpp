// A drive that does not move as commanded: a fault, not a goal to push for.
//
// Detect. Every STATUS, the velocities the drive should have by now are
// predicted from the commands in flight (in_flight.hpp: the one record, with
// its act times, dead time and the STOP's brake), through the controller's
// own lag model (DiscreteModel::lag_tau: first-order lag, none for the
// kinematic model) and the drive's acceleration / braking limits (the ramp of
// a rate-limited drive). The prediction runs on by itself (it is not reset to
// each measurement: a robot against a wall measures zero every time, while
// the drive it is told about would be at the command by now). On each axis
// the shortfall is how much the measured velocity falls short of the
// predicted one in the predicted direction, sign(pred) (pred - measured): a
// robot pushed faster, or moving while told to stand, is not pushing into
// anything. A drive fault is raised when on v or omega the shortfall has
// exceeded its threshold at every STATUS for window_s, while the drive gained
// less than half the threshold (kGain) toward the prediction (in two
// measurements in a row: one jump of a reported velocity is no gain) and the
// prediction kept its direction (a gain, or a reversal, restarts that clock):
// longer than dead time, lag and a ramp explain (these are in the
// prediction), so a push against something or an e-stop. A drive that ramps
// slower than it was told (or was not told its limits) still gains: slow, not
// blocked; one against a wall gains nothing.
//
// React (react() below, used by nmpcd's answer_cmd and the lockstep loop):
// while the fault stands, what goes out is the brake, ramped from the
// measured velocities (the robot is not doing what was sent, so the last
// command is no measure of it), never a yield; it clears on a new task, an
// operator's resume, or when what the one check passed (a fresh plan, a
// replay or a yield) points away from the blocked direction on every blocked
// axis (away()).
#pragma once

#include <limits>
#include <string>

#include "solver/command_check.hpp"

namespace nmpc {

// Values of Outgoing::sent / telemetry's `sent` for the brake of a drive fault.
inline constexpr const char* kSentDriveFault = "drive_fault";

class DriveFault {
 public:
  struct Fault {
    std::string reason;          // which axes fell short, and by how much
    double since_s = 0.0;        // controller time of the STATUS it was raised at
    double expected[2] = {0, 0}; // v, omega the commands in flight should have given then
    double measured[2] = {0, 0}; // v, omega measured then
    int blocked[2] = {0, 0};     // per axis: +1 / -1 the direction that fell short, 0 followed
  };

  // The share of the threshold a drive must gain toward the prediction to restart the clock.
  static constexpr double kGain = 0.5;

  explicit DriveFault(const DriveFaultSettings& s = {}) : s_(s) {}
  void configure(const DriveFaultSettings& s) { s_ = s; }
  const DriveFaultSettings& settings() const { return s_; }

  // The STATUS at controller time t_s measured `measured`. Call before
  // CommandCheck::reconcile (which forgets what acted when the drive is off):
  // the record still holds every command that acted since the previous STATUS.
  // True when a fault was raised by this STATUS.
  bool observe(const CommandCheck& check, double t_s, const Command& measured);
  // A new connection (or a gap): the prediction starts again from the next
  // measurement. A fault that stands stays (the robot is where it was).
  void restart() {
    have_ = false;
    short_since_[0] = short_since_[1] = kNone;
  }
  // A new task, an operator's resume, a motion away: the fault is gone and
  // the prediction starts again from the next measurement.
  void clear() {
    active_ = false;
    restart();
  }

  bool active() const { return active_; }
  const Fault& fault() const { return fault_; }
  // The velocities predicted at the newest STATUS.
  Command expected() const { return {pred_[0], pred_[1]}; }
  // The longest the drive has been short without gaining, so far (s): how
  // close a run came to a fault (window_s).
  double longest_short_s() const { return longest_short_s_; }
  // The largest shortfall of v (k 0, m/s) and omega (k 1, rad/s) so far.
  double peak_shortfall(int k) const { return peak_[k]; }
  // The command is a motion away from the contact: on every blocked axis it
  // points the other way, by at least a tenth of that axis's threshold.
  bool away(const Command& u) const;

  // THE reaction, between the check and the wire: `out` is what the one check
  // decided. While a fault stands it becomes the brake (zero, which the drive
  // brakes from by itself, from what it does: Outgoing::drive_brakes; sent
  // kSentDriveFault), unless it is a checked motion away, which goes out and
  // clears the fault. True when it cleared.
  bool react(const CommandCheck& check, Outgoing& out);

 private:
  static constexpr double kNone = std::numeric_limits<double>::quiet_NaN();
  DriveFaultSettings s_;
  bool have_ = false;    // pred_ is the prediction at t_
  double t_ = 0.0;
  double pred_[2] = {0, 0};
  Command acting_{0.0, 0.0};   // the command acting at t_ (before the record's next one)
  // Per axis: the STATUS since which it has been short without gaining, and what it measured then.
  double short_since_[2] = {kNone, kNone};
  double short_from_[2] = {0, 0};
  int short_sign_[2] = {0, 0};  // the predicted direction then
  double last_[2] = {0, 0};     // the measurement before
  bool active_ = false;
  double longest_short_s_ = 0.0;
  double peak_[2] = {0, 0};
  Fault fault_;
};

}  // namespace nmpc
