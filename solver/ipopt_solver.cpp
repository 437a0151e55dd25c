#include "solver/ipopt_solver.hpp"

#include "solver/kkt_ldl.hpp"

#include <IpIpoptApplication.hpp>
#include <IpoptConfig.h>
#include <IpIpoptData.hpp>
#include <IpSolveStatistics.hpp>
#include <IpTimingStatistics.hpp>
#include <IpTNLP.hpp>
#include <IpUtils.hpp>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <mutex>
#include <sstream>
#include <stdexcept>
#include <unistd.h>

// Ipopt's clock, replaced. Ipopt 3.11 times each of its internal tasks on
// entry and exit with CpuTime() and SysTime(), each a getrusage(RUSAGE_SELF)
// system call: ~770 calls per solve of ps-obst, 1.2 us each on this VM,
// a quarter of a 3 ms tick, and they contend across threads (the kernel sums
// the usage of every thread of the process). libipopt calls both through its
// PLT, so these definitions in our program take their place (the executable's
// definition of a symbol comes first in the dynamic linker's search). Ipopt
// uses them only for its timing statistics and its max_cpu_time option: its
// "CPU time" becomes the monotonic clock (read through the vDSO, no system
// call), so max_cpu_time limits wall time, and its "system time" is 0.
// WallclockTime() (gettimeofday, vDSO) stays Ipopt's. A test checks that Ipopt
// calls these (nmpc::ipopt_clock_reads).
namespace {
thread_local std::int64_t t_clock_reads = 0;
}
namespace Ipopt {
Number CpuTime() {
  ++t_clock_reads;
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}
Number SysTime() { return 0.0; }
}  // namespace Ipopt

namespace nmpc {

using Ipopt::Index;
using Ipopt::Number;
using Clock = std::chrono::steady_clock;

namespace {

// MUMPS (sequential) keeps global state: one Ipopt solve, construction or
// destruction per process at a time.
std::mutex& solve_mutex() {
  static std::mutex m;
  return m;
}

// The lock a solve with this linear solver needs: MUMPS's, or none.
std::unique_lock<std::mutex> solver_lock(LinearSolver ls) {
  if (ls == LinearSolver::Mumps) return std::unique_lock<std::mutex>(solve_mutex());
  return std::unique_lock<std::mutex>();
}

double seconds_since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

SolveStatus map_status(Ipopt::ApplicationReturnStatus s, bool budget_hit) {
  switch (s) {
    case Ipopt::Solve_Succeeded: return SolveStatus::Converged;
    case Ipopt::Solved_To_Acceptable_Level: return SolveStatus::Acceptable;
    case Ipopt::User_Requested_Stop:
      return budget_hit ? SolveStatus::BudgetExceeded : SolveStatus::Error;
    case Ipopt::Maximum_Iterations_Exceeded: return SolveStatus::MaxIterations;
    case Ipopt::Maximum_CpuTime_Exceeded: return SolveStatus::BudgetExceeded;
    case Ipopt::Search_Direction_Becomes_Too_Small: return SolveStatus::TinyStep;
    case Ipopt::Infeasible_Problem_Detected:
    case Ipopt::Restoration_Failed:
    case Ipopt::Diverging_Iterates: return SolveStatus::Infeasible;
    case Ipopt::Feasible_Point_Found:  // only in the square-problem mode
    case Ipopt::Error_In_Step_Computation:
    case Ipopt::Not_Enough_Degrees_Of_Freedom:
    case Ipopt::Invalid_Problem_Definition:
    case Ipopt::Invalid_Option:
    case Ipopt::Invalid_Number_Detected:
    case Ipopt::Unrecoverable_Exception:
    case Ipopt::NonIpopt_Exception_Thrown:
    case Ipopt::Insufficient_Memory:
    case Ipopt::Internal_Error: return SolveStatus::Error;
  }
  return SolveStatus::Error;  // not reached: every enumerator is handled above
}

// Options nmpcd sets before every solve: a user value would be overwritten.
constexpr const char* kSetPerSolve[] = {"mu_init", "warm_start_init_point", "warm_start_same_structure"};

void set_option(Ipopt::IpoptApplication& app, const IpoptOption& o) {
  Ipopt::OptionsList& opts = *app.Options();
  const Ipopt::SmartPtr<const Ipopt::RegisteredOption> reg = app.RegOptions()->GetOption(o.name);
  for (const char* own : kSetPerSolve)
    if (o.name == own)
      throw std::invalid_argument("Ipopt option '" + o.name +
                                  "' cannot be set: nmpcd sets it before every solve (warm start)");
  bool ok = std::visit(
      [&](const auto& v) {
        using T = std::decay_t<decltype(v)>;
        if constexpr (std::is_same_v<T, std::string>) return opts.SetStringValue(o.name, v);
        // JSON has one number type: 1 is also a valid value of a Number option.
        else if constexpr (std::is_same_v<T, int>)
          return IsValid(reg) && reg->Type() == Ipopt::OT_Number ? opts.SetNumericValue(o.name, static_cast<double>(v))
                                                                : opts.SetIntegerValue(o.name, v);
        else return opts.SetNumericValue(o.name, v);
      },
      o.value);
  if (!ok) throw std::invalid_argument("Ipopt option '" + o.name + "': unknown name or bad value");
}

}  // namespace

const char* ipopt_version() { return IPOPT_VERSION; }

std::int64_t ipopt_clock_reads() { return t_clock_reads; }

const char* to_string(LinearSolver s) {
  switch (s) {
    case LinearSolver::Mumps: return "mumps";
    case LinearSolver::Nmpc: return "nmpc";
  }
  return "?";
}

const char* to_string(SolveStatus s) {
  switch (s) {
    case SolveStatus::Converged: return "converged";
    case SolveStatus::Acceptable: return "acceptable";
    case SolveStatus::BudgetExceeded: return "budget_exceeded";
    case SolveStatus::MaxIterations: return "max_iterations";
    case SolveStatus::TinyStep: return "tiny_step";
    case SolveStatus::Infeasible: return "infeasible";
    case SolveStatus::Error: return "error";
    case SolveStatus::NotRun: return "not_run";
  }
  return "?";
}

// Thin TNLP: forwards every callback to Ocp; no exception crosses Ipopt.
class IpoptSolver::Nlp final : public Ipopt::TNLP {
 public:
  Nlp(Ocp& ocp, IpoptSolver& owner) : ocp_(ocp), o_(owner) {}

  bool warm = false;
  Clock::time_point deadline, last_iteration;
  bool budget_hit = false;
  const std::atomic<bool>* abort = nullptr;
  int iterations = 0;
  double callback_s = 0.0;
  double final_cost = 0.0;
  double max_violation = 0.0;
  double linear_solver_s = 0.0;  // Ipopt's total for this solve, read at its end
  double mu = 0.0;               // barrier parameter of the last iteration

  bool get_nlp_info(Index& n, Index& m, Index& nnz_jac, Index& nnz_h,
                    IndexStyleEnum& style) override {
    const OcpLayout& L = ocp_.layout();
    n = L.n_vars();
    m = L.n_cons();
    nnz_jac = L.nnz_jac();
    nnz_h = L.nnz_hess();
    style = C_STYLE;
    return true;
  }

  bool get_bounds_info(Index, Number* x_l, Number* x_u, Index, Number* g_l,
                       Number* g_u) override {
    return guard("get_bounds_info", [&] {
      ocp_.bounds(x_l, x_u, g_l, g_u);
      g_l_.assign(g_l, g_l + ocp_.layout().n_cons());
      g_u_.assign(g_u, g_u + ocp_.layout().n_cons());
    });
  }

  bool get_starting_point(Index n, bool init_x, Number* x, bool init_z, Number* z_l, Number* z_u,
                          Index m, bool init_lambda, Number* lambda) override {
    return guard("get_starting_point", [&] {
      if (init_x) std::copy(o_.z_.begin(), o_.z_.begin() + n, x);
      if (init_z) {
        std::copy(o_.zl_.begin(), o_.zl_.begin() + n, z_l);
        std::copy(o_.zu_.begin(), o_.zu_.begin() + n, z_u);
      }
      if (init_lambda) std::copy(o_.lambda_.begin(), o_.lambda_.begin() + m, lambda);
    });
  }

  bool eval_f(Index, const Number* x, bool new_x, Number& f) override {
    return timed("eval_f", new_x, [&] { f = ocp_.objective(x); });
  }
  bool eval_grad_f(Index, const Number* x, bool new_x, Number* grad) override {
    return timed("eval_grad_f", new_x, [&] { ocp_.gradient(x, grad); });
  }
  bool eval_g(Index, const Number* x, bool new_x, Index, Number* g) override {
    return timed("eval_g", new_x, [&] { ocp_.constraints(x, g); });
  }
  bool eval_jac_g(Index, const Number* x, bool new_x, Index, Index, Index* rows, Index* cols,
                  Number* values) override {
    if (values == nullptr) return guard("jac_structure", [&] { ocp_.jacobian_structure(rows, cols); });
    return timed("eval_jac_g", new_x, [&] { ocp_.jacobian_values(x, values); });
  }
  bool eval_h(Index, const Number* x, bool new_x, Number obj_factor, Index, const Number* lambda,
              bool, Index, Index* rows, Index* cols, Number* values) override {
    if (values == nullptr) return guard("hess_structure", [&] { ocp_.hessian_structure(rows, cols); });
    return timed("eval_h", new_x, [&] { ocp_.hessian_values(x, obj_factor, lambda, values); });
  }

  void finalize_solution(Ipopt::SolverReturn, Index n, const Number* x, const Number* z_l,
                         const Number* z_u, Index m, const Number* g, const Number* lambda,
                         Number obj, const Ipopt::IpoptData* data,
                         Ipopt::IpoptCalculatedQuantities*) override {
    if (data != nullptr) {
      // Ipopt times every linear-solver call itself (wall clock, summed over
      // this solve: measured, the totals restart with every (Re)OptimizeTNLP).
      Ipopt::TimingStatistics& t = const_cast<Ipopt::IpoptData*>(data)->TimingStats();
      linear_solver_s = t.LinearSystemSymbolicFactorization().TotalWallclockTime() +
                        t.LinearSystemFactorization().TotalWallclockTime() +
                        t.LinearSystemBackSolve().TotalWallclockTime();
    }
    std::copy(x, x + n, o_.z_.begin());
    std::copy(z_l, z_l + n, o_.zl_.begin());
    std::copy(z_u, z_u + n, o_.zu_.begin());
    std::copy(lambda, lambda + m, o_.lambda_.begin());
    final_cost = obj;
    max_violation = 0.0;
    for (Index i = 0; i < m; ++i)
      max_violation = std::max({max_violation, g_l_[i] - g[i], g[i] - g_u_[i]});
  }

  bool intermediate_callback(Ipopt::AlgorithmMode mode, Index iter, Number, Number, Number, Number mu_now,
                             Number, Number, Number, Number, Index, const Ipopt::IpoptData*,
                             Ipopt::IpoptCalculatedQuantities*) override {
    iterations = iter;
    if (mode == Ipopt::RegularMode) mu = mu_now;  // restoration's own barrier is not the problem's
    if (abort && abort->load(std::memory_order_relaxed)) return false;
    // Stop when the next iteration, if it takes as long as the last one,
    // would end past the deadline.
    const auto now = Clock::now();
    const auto predicted_end = now + (now - last_iteration);
    last_iteration = now;
    if (predicted_end > deadline) {
      budget_hit = true;
      return false;
    }
    return true;
  }

 private:
  template <class F>
  bool guard(const char* what, F&& f) {
    try {
      f();
      return true;
    } catch (const std::exception& e) {
      spdlog::error("solver: {} failed: {}", what, e.what());
    } catch (...) {
      spdlog::error("solver: {} failed: unknown exception", what);
    }
    return false;
  }
  template <class F>
  bool timed(const char* what, bool new_x, F&& f) {
    const auto t0 = Clock::now();
    if (new_x) ocp_.invalidate();
    const bool ok = guard(what, f);
    callback_s += seconds_since(t0);
    return ok;
  }

  Ocp& ocp_;
  IpoptSolver& o_;
  std::vector<double> g_l_, g_u_;
};

struct IpoptSolver::Impl {
  Ipopt::SmartPtr<Ipopt::IpoptApplication> app;
  Ipopt::SmartPtr<Nlp> nlp;
  SolverSettings settings;
  bool solved_once = false;
  bool own_acceptable = true;  // no solver.ipopt acceptable_tol / acceptable_iter: set per solve
};

IpoptSolver::IpoptSolver(Ocp& ocp, const SolverSettings& settings, const std::atomic<bool>* abort)
    : ocp_(ocp), impl_(std::make_unique<Impl>()) {
  const OcpLayout& L = ocp.layout();
  z_.assign(L.n_vars(), 0.0);
  zl_.assign(L.n_vars(), 0.0);
  zu_.assign(L.n_vars(), 0.0);
  lambda_.assign(L.n_cons(), 0.0);

  impl_->settings = settings;
  if (settings.linear_solver == LinearSolver::Nmpc) kkt::register_with_ipopt();
  const std::unique_lock<std::mutex> lock = solver_lock(settings.linear_solver);
  impl_->app = IpoptApplicationFactory();
  impl_->nlp = new Nlp(ocp, *this);
  impl_->nlp->abort = abort;
  std::istringstream no_options_file;  // never read ipopt.opt from the working directory
  impl_->app->Initialize(no_options_file);
  Ipopt::OptionsList& o = *impl_->app->Options();
  o.SetIntegerValue("print_level", 0);
  o.SetStringValue("sb", "yes");
  o.SetStringValue("hessian_approximation", "exact");
  o.SetNumericValue("tol", settings.tol);
  o.SetIntegerValue("max_iter", settings.max_iter);
  o.SetNumericValue("acceptable_constr_viol_tol", settings.acceptable_violation);
  // Warm starts: keep the shifted primal-dual point close to where it was put.
  o.SetStringValue("mu_strategy", "monotone");
  o.SetNumericValue("warm_start_bound_push", 1e-9);
  o.SetNumericValue("warm_start_bound_frac", 1e-9);
  o.SetNumericValue("warm_start_slack_bound_push", 1e-9);
  o.SetNumericValue("warm_start_slack_bound_frac", 1e-9);
  o.SetNumericValue("warm_start_mult_bound_push", 1e-9);
  // Measured with callgrind on ps-obst (instruction counts, same results):
  // AMD ordering and no forced refinement step cut the work per tick by 28 %;
  // MUMPS's analysis runs on every solve, so its ordering cost matters.
  o.SetIntegerValue("mumps_pivot_order", 0);
  o.SetIntegerValue("min_refinement_steps", 0);
  // nmpcd's LDL' is registered as Ipopt's MA27 (kkt_ldl.hpp).
  o.SetStringValue("linear_solver", settings.linear_solver == LinearSolver::Nmpc ? "ma27" : "mumps");
  for (const IpoptOption& opt : settings.options) {
    if (opt.name == "hessian_approximation")
      throw std::invalid_argument(
          "Ipopt option 'hessian_approximation' cannot be set: nmpcd always uses the exact Hessian");
    // With nmpc no mutex is taken: another Ipopt linear solver (MUMPS) would run unserialised.
    if (opt.name == "linear_solver" && settings.linear_solver == LinearSolver::Nmpc)
      throw std::invalid_argument(
          "Ipopt option 'linear_solver' cannot be set with solver.linear_solver nmpc (it takes no solver mutex)");
    set_option(*impl_->app, opt);
    if (opt.name == "acceptable_tol" || opt.name == "acceptable_iter") impl_->own_acceptable = false;
  }
}

IpoptSolver::~IpoptSolver() {
  const std::unique_lock<std::mutex> lock = solver_lock(impl_->settings.linear_solver);
  impl_.reset();
}

SolveReport IpoptSolver::solve(double budget_s, bool warm, double mu_init) {
  const std::unique_lock<std::mutex> lock = solver_lock(impl_->settings.linear_solver);
  Nlp& nlp = *impl_->nlp;
  Ipopt::OptionsList& o = *impl_->app->Options();
  o.SetStringValue("warm_start_init_point", warm ? "yes" : "no");
  // A warm start is already near the central path: start with a small barrier.
  // 1e-6 measured against 1e-3 ... 1e-8 on the noisy sweep and the thesis
  // scenarios (nmpc-bench --lockstep, README "Iterations"): 19 % fewer
  // iterations than 1e-4, the same results. A continued solve (cut short)
  // passes the barrier it had reached instead (docs/convergence.md).
  if (!(mu_init > 0.0)) mu_init = warm ? kWarmMu : 0.1;
  o.SetNumericValue("mu_init", mu_init);
  // The acceptable stop fitted to pose noise is for warm starts (the noise
  // keeps them just off their plan); a cold solve runs to tol, with Ipopt's
  // own acceptable level (1e-6 over 15 iterates), so the first plan is exact.
  if (impl_->own_acceptable) {
    o.SetNumericValue("acceptable_tol", warm ? impl_->settings.acceptable_tol : 1e-6);
    o.SetIntegerValue("acceptable_iter", warm ? impl_->settings.acceptable_iter : 15);
  }

  const auto t0 = Clock::now();
  nlp.deadline = std::isfinite(budget_s)
                     ? t0 + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(budget_s))
                     : Clock::time_point::max();
  nlp.last_iteration = t0;
  nlp.budget_hit = false;
  nlp.iterations = 0;
  nlp.callback_s = 0.0;
  nlp.max_violation = 0.0;
  nlp.final_cost = 0.0;
  nlp.linear_solver_s = 0.0;
  nlp.mu = mu_init;
  Ipopt::ApplicationReturnStatus code;
  try {
    // Re-optimizing the same TNLP keeps Ipopt's structures and MUMPS's symbolic
    // analysis. warm_start_same_structure must only be set after the first
    // solve: set before it, Ipopt 3.11 fails every solve.
    if (impl_->solved_once) {
      code = impl_->app->ReOptimizeTNLP(impl_->nlp);
    } else {
      code = impl_->app->OptimizeTNLP(impl_->nlp);
      impl_->solved_once = true;
      o.SetStringValue("warm_start_same_structure", "yes");
    }
  } catch (const std::exception& e) {
    spdlog::error("solver: Ipopt threw: {}", e.what());
    code = Ipopt::NonIpopt_Exception_Thrown;
  }
  SolveReport r;
  r.ipopt_code = static_cast<int>(code);
  r.status = map_status(code, nlp.budget_hit);
  r.iterations = nlp.iterations;
  r.time_s = seconds_since(t0);
  r.callback_time_s = nlp.callback_s;
  r.linear_solver_time_s = nlp.linear_solver_s;
  r.cost = nlp.final_cost;
  r.max_violation = nlp.max_violation;
  r.final_mu = nlp.mu;
  return r;
}

std::string IpoptSolver::derivative_test(double perturbation, double tol) {
  std::lock_guard<std::mutex> lock(solve_mutex());  // a fresh application with MUMPS
  char path[] = "/tmp/nmpc-derivtest-XXXXXX";
  const int fd = mkstemp(path);
  if (fd < 0) throw std::runtime_error("derivative_test: cannot create temporary file");
  close(fd);
  Ipopt::SmartPtr<Ipopt::IpoptApplication> app = IpoptApplicationFactory();
  std::istringstream none;
  app->Initialize(none);
  app->OpenOutputFile(path, Ipopt::J_MOREDETAILED);
  Ipopt::OptionsList& o = *app->Options();
  o.SetIntegerValue("print_level", 0);
  o.SetStringValue("sb", "yes");
  o.SetStringValue("derivative_test", "second-order");
  o.SetNumericValue("derivative_test_perturbation", perturbation);
  o.SetNumericValue("derivative_test_tol", tol);
  o.SetStringValue("derivative_test_print_all", "yes");
  o.SetNumericValue("point_perturbation_radius", 0.0);
  o.SetIntegerValue("max_iter", 0);
  // The checker runs at the start point: keep it where we put it.
  o.SetNumericValue("bound_push", 1e-12);
  o.SetNumericValue("bound_frac", 1e-12);
  impl_->nlp->deadline = Clock::time_point::max();
  impl_->nlp->last_iteration = Clock::now();
  app->OptimizeTNLP(impl_->nlp);
  app = nullptr;  // closes the output file
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  std::remove(path);
  return ss.str();
}

}  // namespace nmpc
