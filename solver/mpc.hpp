// Receding-horizon controller: one tick per robot status.
//
//   tick(t, measured pose):
//     1. reference along the horizon at task time t - t_task, heading unwrapped
//        against the measured heading
//     2. warm start: the latest iterate shifted by the intervals elapsed since it
//        (primal and dual), x_0 = measured pose
//     3. Ipopt solve within the wall-clock budget
//     4. accept a converged solve, or a budget/iteration-limited one whose
//        constraint violation is small; otherwise fall back to the next control
//        of the last accepted plan, and when none is left, brake
//     5. clip the command to the bounds (and replace anything non-finite)
//
// Nothing is allocated by tick() once the controller is built; set_obstacles()
// with a different count rebuilds the problem and allocates.
#pragma once

#include <memory>
#include <vector>

#include "solver/ipopt_solver.hpp"
#include "solver/model.hpp"
#include "solver/ocp.hpp"
#include "solver/reference.hpp"

namespace nmpc {

struct MpcSettings {
  OcpSettings ocp;
  int substeps = 2;               // RK4 substeps per interval
  SolverSettings solver;
  double budget_s = 0.1;          // wall-clock budget of one tick's solve
  double first_budget_s = 1.0;    // budget of the first solve of a task (cold start)
  double accept_violation = 1e-5; // max constraint violation to apply a truncated solve
};

enum class TickStatus {
  Solved,     // converged; first control applied
  Truncated,  // stopped by budget or max_iter at a feasible point; first control applied
  Fallback,   // solve failed; next control of the last accepted plan applied
  Failed,     // solve failed and no plan left; braking command applied
};
const char* to_string(TickStatus s);

struct Command {
  double v = 0.0;      // m/s
  double omega = 0.0;  // rad/s
};

struct TickResult {
  TickStatus status = TickStatus::Failed;
  SolveReport solve;
  Command command;
  RefPoint reference;       // reference at this tick (heading unwrapped to the robot's)
  double task_time_s = 0.0; // time since the task started
  double error[3] = {0, 0, 0};  // robot-frame error x_e (eq. 3.3)
  double min_clearance_m = 0.0; // min over obstacles of |p - o| - r_o (+inf without obstacles)
};

class MpcController {
 public:
  MpcController(const MpcSettings& settings, std::shared_ptr<const Reference> reference,
                std::vector<Obstacle> obstacles = {});

  // New task: task time restarts at the next tick, which is solved cold.
  void set_reference(std::shared_ptr<const Reference> reference);
  // New obstacle set; same count keeps the problem, another count rebuilds it.
  void set_obstacles(std::vector<Obstacle> obstacles);

  // One control step at robot time t_s for the measured pose (x, y, theta).
  TickResult tick(double t_s, const double pose[3]);

  const MpcSettings& settings() const { return s_; }
  const Reference& reference() const { return *reference_; }
  const std::vector<Obstacle>& obstacles() const { return ocp_->obstacles(); }
  const Ocp& ocp() const { return *ocp_; }
  // Last accepted plan: x_k = plan_state(k) (k = 0..N), u_k = plan_control(k) (k < N).
  bool has_plan() const { return have_plan_; }
  const double* plan_state(int k) const { return &plan_z_[ocp_->layout().x(k)]; }
  const double* plan_control(int k) const { return &plan_z_[ocp_->layout().u(k)]; }
  double plan_time() const { return plan_t_; }

  Command clip(Command c) const;
  Command brake() const { return clip({0.0, 0.0}); }

 private:
  void build(std::vector<Obstacle> obstacles);
  void fill_references(double tau, double theta);
  void warm_start(int shift, const double* x0);
  void cold_start(const double* x0);
  void keep_iterate(double t_s);

  MpcSettings s_;
  std::shared_ptr<const DiscreteModel> model_;
  std::shared_ptr<const Reference> reference_;
  std::unique_ptr<Ocp> ocp_;
  std::unique_ptr<IpoptSolver> solver_;

  bool task_started_ = false;
  double task_t0_ = 0.0;
  // Last accepted plan: the fallback, never a failed solve's output.
  bool have_plan_ = false;
  double plan_t_ = 0.0;
  std::vector<double> plan_z_;
  // Latest finite primal-dual iterate, accepted or not: the next warm start,
  // so that a hard problem keeps making progress over ticks.
  bool have_guess_ = false;
  double guess_t_ = 0.0;
  std::vector<double> guess_z_, guess_lambda_, guess_zl_, guess_zu_;
};

}  // namespace nmpc
