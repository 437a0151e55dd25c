// What the controller hands to the robot: a command, and the plan it is the
// first control of (kept to be replayed when no fresh solve is there in time).
#pragma once

#include <array>
#include <vector>

namespace nmpc {

struct Command {
  double v = 0.0;      // m/s
  double omega = 0.0;  // rad/s
};

// An accepted plan: x[k] (k = 0..N) from controller time t_s, u[k] held over
// [t_s + k dt, t_s + (k+1) dt).
struct Plan {
  double t_s = 0.0;
  double dt_s = 0.0;
  std::vector<std::array<double, 3>> x;
  std::vector<Command> u;
  // The check of every outgoing command passed it for this many intervals and
  // the stop after them (0: not yet checked): a replay may go as far.
  int certified_intervals = 0;
  bool empty() const { return u.empty(); }
};

}  // namespace nmpc
