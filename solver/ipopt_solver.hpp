// Ipopt on the transcribed OCP: one long-lived IpoptApplication and TNLP,
// primal-dual warm start, and a wall-clock budget per solve enforced through
// intermediate_callback (Ipopt 3.11 has no max_wall_time).
//
// Two linear solvers for Ipopt's KKT systems (SolverSettings::linear_solver):
// Debian's sequential MUMPS, which is not thread-safe, so every solve, and the
// construction and destruction of every Ipopt object (which set up and free
// MUMPS state), take one process-wide mutex; or nmpcd's own LDL'
// (solver/kkt_ldl.hpp, under Ipopt's MA27 interface), which keeps all its state
// in the arrays of its Ipopt instance, so solves with it take no mutex and two
// controllers in two threads solve in parallel.
//
// The budget is checked between Ipopt iterations, acados-style: a solve stops
// when the next iteration, predicted to take as long as the last one, would
// end past the budget. An infinite budget means none (max_iter bounds the
// solve): lockstep simulation, where results must not depend on machine speed.
#pragma once

#include <cstdint>

#include <atomic>
#include <memory>
#include <string>
#include <variant>
#include <vector>

#include "solver/ocp.hpp"

namespace nmpc {

// Closed set of outcomes; every Ipopt return code maps to one (ipopt_solver.cpp).
enum class SolveStatus {
  Converged,      // Solve_Succeeded
  Acceptable,     // Solved_To_Acceptable_Level
  BudgetExceeded, // stopped by the wall-clock budget; the iterate may still be usable
  MaxIterations,  // max_iter reached; the iterate may still be usable
  TinyStep,       // Search_Direction_Becomes_Too_Small: stalled; usable if feasible
  Infeasible,     // locally infeasible, restoration failed, ...
  Error,          // invalid numbers, exceptions, internal errors
  NotRun,         // no solve this tick (a reached goal is held)
};
const char* to_string(SolveStatus s);
// Version of the Ipopt library this was built against, e.g. "3.11.9".
const char* ipopt_version();
// How many times Ipopt has read its CPU clock on this thread: nmpcd replaces
// Ipopt's CpuTime() (see ipopt_solver.cpp); this counts its calls, so that a
// test can check that Ipopt really calls ours.
std::int64_t ipopt_clock_reads();

struct IpoptOption {
  std::string name;
  std::variant<std::string, int, double> value;
};

enum class LinearSolver {
  Mumps,  // Debian's MUMPS (sequential): solves serialised process-wide
  Nmpc,   // nmpcd's LDL' (kkt_ldl.hpp) as Ipopt's ma27: no mutex
};
const char* to_string(LinearSolver s);

struct SolverSettings {
  double tol = 1e-8;
  LinearSolver linear_solver = LinearSolver::Nmpc;
  int max_iter = 100;
  // Ipopt's "acceptable" stop of a warm start, fitted to pose noise: a point
  // whose scaled optimality error is below acceptable_tol for acceptable_iter
  // iterates in a row, with every constraint within acceptable_violation (all
  // solves), is taken. solver.ipopt acceptable_tol / acceptable_iter, if
  // given, replace both for every solve. Under a
  // few mm of pose noise the warm solves near the goal otherwise crawled to
  // max_iter (filter line search at alpha ~4e-4, mu 1e-6, inf_pr stuck near
  // 3e-6): a point already good to the noise level was refused for tol 1e-8
  // (docs/convergence.md, "The crawl near the goal"). The controller keeps
  // acceptable_violation below its accept_violation, so that such a result is
  // applied, not braked on.
  double acceptable_tol = 1e-4;
  int acceptable_iter = 3;
  double acceptable_violation = 5e-6;
  // Extra Ipopt options, applied last; an unknown name or a bad value is an
  // error at construction. hessian_approximation cannot be changed (the
  // product always uses the exact Hessian), nor linear_solver with
  // LinearSolver::Nmpc (no mutex is taken then), nor the options nmpcd sets on
  // every solve (mu_init, warm_start_init_point, warm_start_same_structure).
  // An integer value is accepted for a Number-valued option.
  std::vector<IpoptOption> options;
};

struct SolveReport {
  SolveStatus status = SolveStatus::Error;
  int ipopt_code = 0;         // Ipopt::ApplicationReturnStatus
  int iterations = 0;
  double time_s = 0.0;        // wall clock of the solve
  double callback_time_s = 0.0;  // wall clock spent in our NLP callbacks
  // Wall clock in the KKT solver, as Ipopt times it (analysis, factorization,
  // solves). Complete for nmpc (Ipopt's MA27 interface times all three); for
  // MUMPS Ipopt 3.11 does not time the numeric factorization, so it is short.
  double linear_solver_time_s = 0.0;
  double cost = 0.0;
  double max_violation = 0.0; // largest constraint violation at the returned point
  double final_mu = 0.0;      // barrier parameter of the last iteration (where a continued solve resumes)
};

class IpoptSolver {
 public:
  // abort: when non-null and set (from any thread), a running solve ends at
  // its next iteration and every later one at once (shutdown).
  IpoptSolver(Ocp& ocp, const SolverSettings& settings,
              const std::atomic<bool>* abort = nullptr);  // throws std::invalid_argument
  ~IpoptSolver();  // under the process-wide solver mutex (with MUMPS)
  IpoptSolver(const IpoptSolver&) = delete;
  IpoptSolver& operator=(const IpoptSolver&) = delete;

  // Start point in, solution out (z, constraint multipliers, bound multipliers).
  std::vector<double>& z() { return z_; }
  std::vector<double>& lambda() { return lambda_; }
  std::vector<double>& z_lower() { return zl_; }
  std::vector<double>& z_upper() { return zu_; }
  const std::vector<double>& z() const { return z_; }

  // Solve from the current start; warm also starts from the stored multipliers.
  // budget_s: wall-clock budget, +inf for none. mu_init: the barrier parameter
  // to start from (<= 0: 0.1 cold, kWarmMu warm). A solve cut short continues
  // at the barrier it had reached, not at kWarmMu: its iterate is centred for
  // that barrier, far from the optimum, and at a tiny barrier Ipopt takes
  // short steps (the fraction to the boundary) for tens of iterations. A warm
  // solve with mu_init > 0 is taken as such a continued solve (its multipliers
  // take Ipopt's primal step, a fresh warm solve's min-dual-infeas).
  SolveReport solve(double budget_s, bool warm, double mu_init = 0.0);
  static constexpr double kWarmMu = 1e-6;

  // Run Ipopt's second-order derivative checker at the current start point and
  // return its printed report (used by tests).
  std::string derivative_test(double perturbation = 1e-7, double tol = 1e-4);

 private:
  class Nlp;
  Ocp& ocp_;
  std::vector<double> z_, lambda_, zl_, zu_;
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// Ipopt's own fixed cost of a warm re-solve with nmpcd's options and linear
// solver, measured on a 3-variable NLP (a quadratic, one linear equality,
// bounds far away) whose target moves by target_step before every solve
// (0: every solve starts at the optimum): the floor under any tick
// (nmpc-bench's ipopt-floor case). The per-solve options are set as
// IpoptSolver::solve sets them, only when they change; options_when_changed
// false sets them before every solve (their cost is the difference).
struct FloorSolve {
  double time_s = 0.0;
  int iterations = 0;
};
std::vector<FloorSolve> measure_ipopt_floor(const SolverSettings& settings, int solves, bool options_when_changed = true,
                                            double target_step = 1e-3);

}  // namespace nmpc
