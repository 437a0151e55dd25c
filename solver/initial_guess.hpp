// The cold start's guess: a rollout of a simple feedback law through the
// model, so that the first solve of a task starts from a trajectory that
// satisfies the shooting gaps, the control bounds and the acceleration limits
// and heads for the reference around the inflated obstacles, instead of from
// every node at x_0 (which the solver must first pull apart, at a large
// barrier, against the huge multipliers of the terminal cost).
//
// The law, at node k with state x_k and target r = refs[k] (the goal for a
// point task):
//   - a moving reference (r.v or r.omega non-zero): Kanayama's tracking law,
//     v = v_r cos e_theta + k_x e_x, omega = omega_r + v_r (k_y e_y + k_theta sin e_theta),
//     in the robot-frame error e (thesis eq. 3.3);
//   - a point: drive toward it (backward when it is close behind), turning to
//     its bearing, slowing down as it comes near, and within kNear of it turn
//     to the goal heading;
//   - the direction of travel bends around every obstacle slot whose node
//     radius it comes near: away from the centre and along the side the goal
//     lies on (a vector field, not a planner: a guess, the solve does the rest).
// Each control is clipped to the bounds and to accel dt of the previous one
// (the last command sent for u_0).
#pragma once

#include "solver/fallback.hpp"
#include "solver/model.hpp"
#include "solver/ocp.hpp"

namespace nmpc {

// Writes the states and controls of the rollout from x0 (nx) into z (the
// OCP's layout: x_0 = x0) and the slacks that make its obstacle rows hold.
// The OCP's references, time and obstacle slots must be set. No allocation.
void rollout_guess(const Ocp& ocp, const double* x0, const Command& last, double* z);

}  // namespace nmpc
