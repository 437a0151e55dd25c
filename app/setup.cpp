#include "app/setup.hpp"

#include <cmath>
#include <limits>

namespace nmpc {

MpcSettings mpc_settings(const config::Config& c) {
  MpcSettings s;
  s.ocp.steps = c.steps;
  s.ocp.dt_s = c.dt_s;
  s.ocp.Q = c.Q;
  s.ocp.R = c.R;
  s.ocp.progress_weight = c.progress_weight;
  s.ocp.u_min = {c.v_mps[0], c.omega_radps[0]};
  s.ocp.u_max = {c.v_mps[1], c.omega_radps[1]};
  s.ocp.stabilizer = c.stabilizer == "none" ? Stabilizer::None : Stabilizer::TerminalCost;
  s.ocp.terminal_factor = c.terminal_factor;
  s.ocp.continuous_clearance = c.continuous_clearance;
  s.ocp.soft_obstacle_weight = c.soft_obstacle_weight;
  s.ocp.obstacle_margin_m = c.obstacle_margin_m;
  s.ocp.reach_cap_m = c.reach_cap_m;
  s.ocp.brake_aware = c.brake_aware;
  constexpr double inf = std::numeric_limits<double>::infinity();
  s.ocp.accel = {c.accel_v_mps2 > 0 ? c.accel_v_mps2 : inf, c.accel_omega_radps2 > 0 ? c.accel_omega_radps2 : inf};
  const double same = std::numeric_limits<double>::quiet_NaN();  // the accel limits
  s.ocp.brake = {c.brake_v_mps2 > 0 ? c.brake_v_mps2 : same, c.brake_omega_radps2 > 0 ? c.brake_omega_radps2 : same};
  s.model = c.model.type == "actuated" ? ModelType::Actuated : ModelType::Kinematic;
  s.tau_v_s = c.model.tau_v_s;
  s.tau_omega_s = c.model.tau_omega_s;
  s.dead_time_s = c.robot.dead_time_s;
  s.bridge_hold_s = c.robot.bridge_hold_s;
  s.estimate = c.estimator.type == "ekf";
  const config::EstimatorConfig& e = c.estimator;
  s.estimator.pose_sigma_m = e.pose_sigma_m;
  s.estimator.heading_sigma_rad = e.heading_sigma_rad;
  s.estimator.velocity_sigma[0] = e.velocity_sigma[0];
  s.estimator.velocity_sigma[1] = e.velocity_sigma[1];
  s.estimator.process_pos = e.process_pos;
  s.estimator.process_heading = e.process_heading;
  s.estimator.process_vel[0] = e.process_vel[0];
  s.estimator.process_vel[1] = e.process_vel[1];
  s.estimator.reset_gate = e.reset_gate;
  s.substeps = c.substeps;
  s.solver.tol = c.tol;
  s.solver.max_iter = c.max_iter;
  s.solver.linear_solver = c.linear_solver == "nmpc" ? LinearSolver::Nmpc : LinearSolver::Mumps;
  for (const auto& [name, value] : c.ipopt) s.solver.options.push_back({name, value});
  // Lockstep: the simulator waits, so no wall-clock budget; max_iter bounds
  // each solve and the result is the same on any machine.
  const bool lockstep = c.robot.clock == "lockstep";
  s.budget_s = lockstep ? std::numeric_limits<double>::infinity() : c.budget_s;
  s.first_budget_s = lockstep ? std::numeric_limits<double>::infinity() : c.first_budget_s;
  s.accept_violation = c.accept_violation;
  s.fallback_intervals = c.fallback_intervals;
  s.yield = c.yield;
  s.obstacle_capacity = c.obstacles_capacity;
  s.prune_obstacles = c.prune_obstacles;
  s.cold_guess = c.cold_guess == "hold" ? ColdGuess::Hold : ColdGuess::Rollout;
  s.stall_window_s = c.stall_window_s;
  s.drive_fault.enabled = c.drive_fault;
  s.drive_fault.window_s = c.drive_fault_window_s;
  s.drive_fault.shortfall[0] = c.drive_fault_shortfall[0];
  s.drive_fault.shortfall[1] = c.drive_fault_shortfall[1];
  return s;
}

std::shared_ptr<const Reference> make_reference(const config::TaskConfig& t) {
  using T = config::TaskConfig::Type;
  switch (t.type) {
    case T::Point:
      return std::make_shared<GoalReference>(t.goal[0], t.goal[1], t.goal[2],
                                             GoalTolerance{t.tolerance[0], t.tolerance[1]});
    case T::Circle:
      return std::make_shared<CircleReference>(t.center[0], t.center[1], t.radius_m, t.w0_radps);
    case T::Trajectory:
      try {
        return std::make_shared<TrajectoryReference>(read_trajectory_csv(t.file));
      } catch (const std::exception& e) {
        throw config::ConfigError(std::string("task.file: ") + e.what());
      }
    case T::Path:
      try {
        return std::make_shared<PathReference>(make_path_task(t.points, t.closed, t.speed_mps, t.reverse, t.speeds),
                                               GoalTolerance{t.tolerance[0], t.tolerance[1]});
      } catch (const std::exception& e) {
        throw config::ConfigError(std::string("task.points: ") + e.what());
      }
  }
  throw config::ConfigError("task.type: unknown");
}

std::vector<Obstacle> make_obstacles(const std::vector<config::ObstacleConfig>& obs) {
  std::vector<Obstacle> out;
  // t: as given (the daemon turns robot time into controller time and stamps
  // those without one at the next STATUS).
  for (const auto& o : obs) {
    out.push_back(o);
    if (!o.has_t) out.back().t = 0.0;
  }
  return out;
}

std::unique_ptr<MpcController> make_controller(const config::Config& c) {
  return std::make_unique<MpcController>(mpc_settings(c), make_reference(c.task),
                                         make_obstacles(c.obstacles));
}

}  // namespace nmpc

namespace nmpc {

std::string check_one_solve(const config::Config& c) {
  std::unique_ptr<MpcController> mpc = make_controller(c);
  // From 10 cm beside the task's start, as a robot would be.
  const RefPoint r = mpc->reference().at(0.0);
  const double pose[3] = {r.x - 0.1 * std::sin(r.theta), r.y + 0.1 * std::cos(r.theta), r.theta};
  const TickResult t = mpc->tick(0.0, pose);
  if (t.solve.status == SolveStatus::Error)
    return std::string("one test solve failed: Ipopt returned code ") + std::to_string(t.solve.ipopt_code) +
           " (" + to_string(t.solve.status) + "); check solver.ipopt (e.g. a linear_solver that is not installed)";
  return "";
}

}  // namespace nmpc
