// The checked fallback: what the robot is sent when no fresh solve is there in
// time (the solve failed, or the reply deadline came first).
//
// The last accepted plan may be replayed only while it is at most
// max_intervals intervals old, and only if the controls it would still replay,
// re-simulated from the measured pose (exact unicycle arcs, 16 samples per
// interval) against the obstacles as they are now, each moving as predicted
// (its centre at every sample's time), keep clear of every one of
// them: never closer than r to an obstacle the robot is outside of, never
// closer to the centre of one it is already inside. Otherwise the robot brakes:
// zero velocity clipped to the bounds, reached as fast as the acceleration
// limits allow (without limits it moves the robot nowhere; with them the robot
// coasts down along its path, which is the least a drive can do). The same
// check also covers obstacles set after the plan was made.
#pragma once

#include <limits>
#include <vector>

#include "solver/ocp.hpp"
#include "solver/plan.hpp"

namespace nmpc {

struct FallbackDecision {
  bool replay = false;    // false: brake
  Command command;        // the replayed control, or the braking command
  const char* reason = "";  // why it brakes ("" when it replays)
};

// Within the bounds of s; a non-finite component becomes 0 first.
Command clip_command(const OcpSettings& s, Command c);

// Within the bounds, and within accel dt of `last` when there is one.
Command rate_limit(const OcpSettings& s, Command c, const Command* last);
// Zero within the bounds, reached from `last` as fast as the drive brakes
// (OcpSettings::brake_limit: brake dt per control).
Command brake_command(const OcpSettings& s, const Command* last);
// Below these a lag state counts as at rest (m/s, rad/s): a first-order lag
// creeps on for seconds after its command is zero, and a contact at 2 cm/s
// is the obstacle's (the crowd benchmark counts contacts above 5 cm/s).
inline constexpr double kRestSpeed = 0.02, kRestTurnRate = 0.05;

// `limits`: bounds and acceleration limits; what is simulated is what would
// be sent (each replayed control rate-limited after the one before), then the
// ramp down to zero that follows the last replayable interval. `last`: the
// command already sent (nullptr: none), which drives the robot for `lead_s`
// (the dead time) before a replayed control acts; simulated and checked first.
// `model`, when given: the robot is simulated with it from `state` (its state
// at t_s: pose first, then e.g. the lagging velocities) instead of with exact
// unicycle arcs of the commands (which a drive with lag does not follow).
// `start_t_s`: the controller time of `pose` / `state`, where the simulation
// starts (NaN, the default: t_s, the STATUS's time, as when the measured pose
// is given and `last` drives it through the dead time `lead_s`; the controller
// passes its predicted x0 and t_s + dead time). Each sample at start_t_s + s
// is checked against every obstacle's centre predicted at that time
// (Obstacle::x_at, y_at); "inside" is decided at the start, against the
// centres at start_t_s.
// `achieved`, when given: the velocities the drive has reached at the start.
// A model without lag states (or none) with finite acceleration or braking
// limits: the velocities slew toward each command at those limits
// (DriveSlew), from `achieved`, else from `last`, else the first control.
struct FallbackModel {
  const DiscreteModel* model = nullptr;
  const double* state = nullptr;
  const Command* achieved = nullptr;
};
FallbackDecision checked_fallback(const Plan& plan, double t_s, const double pose[3],
                                  const std::vector<Obstacle>& obstacles, int max_intervals,
                                  const OcpSettings& limits, const Command* last = nullptr, double lead_s = 0.0,
                                  FallbackModel m = {},
                                  double start_t_s = std::numeric_limits<double>::quiet_NaN());

// Pose after driving (v, omega) for h seconds from pose (exact arc).
void unicycle_arc(const double pose[3], double v, double omega, double h, double out[3]);

}  // namespace nmpc
