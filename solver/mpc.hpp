// Receding-horizon controller: one tick per robot status.
//
//   tick(t, measured pose):
//     1. reference along the horizon at task time t - t_task, heading unwrapped
//        against the measured heading
//     2. warm start: the latest iterate shifted by the intervals elapsed since it
//        (primal and dual), x_0 = measured pose
//     3. Ipopt solve within the wall-clock budget (none: +inf)
//     4. accept a converged solve, or a budget/iteration-limited (or stalled)
//        one whose constraint violation is small; otherwise the checked
//        fallback (fallback.hpp): replay the last accepted plan if it is young
//        and, re-simulated from the measured pose, clear of the obstacles;
//        else brake
//     5. clip the command to the bounds (and replace anything non-finite)
//
// t is the controller's clock (the daemon keeps it continuous across robot
// reconnects). One thread at a time may call a controller; several controllers
// may live in several threads (the solver serializes MUMPS).
// Nothing is allocated by tick() once the controller is built; set_obstacles()
// with a different count rebuilds the problem and allocates.
#pragma once

#include <limits>
#include <memory>
#include <vector>

#include "solver/fallback.hpp"
#include "solver/ipopt_solver.hpp"
#include "solver/model.hpp"
#include "solver/ocp.hpp"
#include "solver/reference.hpp"

namespace nmpc {

struct MpcSettings {
  OcpSettings ocp;
  int substeps = 2;               // RK4 substeps per interval
  SolverSettings solver;
  double budget_s = 0.1;          // wall-clock budget of one tick's solve (+inf: none)
  double first_budget_s = 1.0;    // budget of the first solve of a task (cold start)
  double accept_violation = 1e-5; // max constraint violation to apply a truncated solve
  int fallback_intervals = 2;     // a plan is replayed for at most this many intervals
};

enum class TickStatus {
  Solved,     // converged; first control applied
  Truncated,  // stopped by budget, max_iter or a tiny step at a feasible point; first control applied
  Fallback,   // solve failed or late; the checked replay of the last accepted plan applied
  Failed,     // solve failed or late and no safe plan; braking command applied
};
const char* to_string(TickStatus s);

struct TickResult {
  TickStatus status = TickStatus::Failed;
  SolveReport solve;
  Command command;
  RefPoint reference;       // reference at this tick (heading unwrapped to the robot's)
  double t_s = 0.0;         // controller time of the tick
  double task_time_s = 0.0; // time since the task started
  bool late = false;        // answered at the reply deadline, before the solve ended (daemon)
  double error[3] = {0, 0, 0};  // robot-frame error x_e (eq. 3.3)
  double min_clearance_m = 0.0; // min over obstacles of |p - o| - r_o (+inf without obstacles)
  const char* brake_reason = "";  // why a Failed tick brakes
};

// The figures reported beside a tick (telemetry, state): reference at task
// time (heading unwrapped to the robot's), robot-frame error, clearance.
void describe_tick(const Reference& ref, double task_time_s, const double pose[3],
                   const std::vector<Obstacle>& obstacles, TickResult& r);

class MpcController {
 public:
  MpcController(const MpcSettings& settings, std::shared_ptr<const Reference> reference,
                std::vector<Obstacle> obstacles = {});

  // New task: task time restarts at the next tick, which is solved cold.
  void set_reference(std::shared_ptr<const Reference> reference);
  // New obstacle set; same count keeps the problem, another count rebuilds it.
  void set_obstacles(std::vector<Obstacle> obstacles);

  // One control step at controller time t_s for the measured pose (x, y,
  // theta); the solve's budget is at most max_budget_s.
  TickResult tick(double t_s, const double pose[3],
                  double max_budget_s = std::numeric_limits<double>::infinity());
  // Ends a running solve at its next iteration, and every later one (shutdown).
  // The only member that may be called from another thread.
  void abort() { abort_ = true; }
  // False until the first tick of the current task (whose solve is cold).
  bool task_started() const { return task_started_; }
  // The checked fallback at time t_s from the measured pose, against `obstacles`.
  FallbackDecision fallback(double t_s, const double pose[3], const std::vector<Obstacle>& obstacles) const;

  const MpcSettings& settings() const { return s_; }
  const Reference& reference() const { return *reference_; }
  const std::vector<Obstacle>& obstacles() const { return ocp_->obstacles(); }
  const Ocp& ocp() const { return *ocp_; }
  // Last accepted plan (empty when there is none for this task).
  const Plan& plan() const { return plan_; }
  bool has_plan() const { return !plan_.empty(); }
  const double* plan_state(int k) const { return plan_.x[k].data(); }
  double plan_time() const { return plan_.t_s; }

  Command clip(Command c) const { return clip_command(s_.ocp, c); }
  Command brake() const { return clip({0.0, 0.0}); }

 private:
  void build(std::vector<Obstacle> obstacles);
  void fill_references(double tau, double theta);
  void warm_start(int shift, const double* x0);
  void cold_start(const double* x0);
  void keep_iterate(double t_s);
  void keep_plan(double t_s);

  MpcSettings s_;
  std::shared_ptr<const DiscreteModel> model_;
  std::shared_ptr<const Reference> reference_;
  std::unique_ptr<Ocp> ocp_;
  std::unique_ptr<IpoptSolver> solver_;

  std::atomic<bool> abort_{false};
  bool task_started_ = false;
  double task_t0_ = 0.0;
  // Last accepted plan: the fallback, never a failed solve's output.
  Plan plan_;
  // Latest finite primal-dual iterate, accepted or not: the next warm start,
  // so that a hard problem keeps making progress over ticks.
  bool have_guess_ = false;
  double guess_t_ = 0.0;
  std::vector<double> guess_z_, guess_lambda_, guess_zl_, guess_zu_;
};

}  // namespace nmpc
