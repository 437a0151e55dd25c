// Fixtures shared by the unit tests.
#pragma once

#include <limits>

#include "solver/mpc.hpp"

namespace nmpc::test {

// dt 0.25 s and the Seekur Jr.'s command bounds (v in [-0.3, 0.6] m/s, omega
// within 0.7 rad/s); everything else as OcpSettings has it.
inline OcpSettings seekur_bounds() {
  OcpSettings s;
  s.dt_s = 0.25;
  s.u_min = {-0.3, -0.7};
  s.u_max = {0.6, 0.7};
  return s;
}

// A short horizon (N = 5, dt 0.3 s) with moderate weights, for derivative
// checks: the differences test the code, not the weights.
inline OcpSettings small_ocp_settings() {
  OcpSettings s;
  s.steps = 5;
  s.dt_s = 0.3;
  s.Q = {3, 2, 0.5};
  s.R = {4, 5};
  s.terminal_factor = 10.0;
  s.soft_obstacle_weight = 3.0;
  return s;
}

// The mocap scenarios' controller (N = 20) with no wall-clock budget (as in
// lockstep): every result is the same on a slow (sanitizer, loaded) machine
// as on a fast one; max_iter bounds a solve.
inline MpcSettings mocap_settings() {
  MpcSettings s;
  s.budget_s = s.first_budget_s = std::numeric_limits<double>::infinity();
  s.ocp = seekur_bounds();
  s.ocp.steps = 20;
  s.ocp.Q = {3, 2, 0.5};
  s.ocp.R = {4, 5};
  return s;
}

}  // namespace nmpc::test
