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

// Which of the options nmpcd sets per solve are its own (not given in solver.ipopt).
struct OwnOptions {
  bool acceptable = true;   // acceptable_tol / acceptable_iter
  bool alpha_for_y = true;
};

// nmpcd's options on a new application (Initialize included), the user's last.
OwnOptions configure(Ipopt::IpoptApplication& app, const SolverSettings& s) {
  std::istringstream no_options_file;  // never read ipopt.opt from the working directory
  app.Initialize(no_options_file);
  Ipopt::OptionsList& o = *app.Options();
  OwnOptions own;
  o.SetIntegerValue("print_level", 0);
  o.SetStringValue("sb", "yes");
  o.SetStringValue("hessian_approximation", "exact");
  o.SetNumericValue("tol", s.tol);
  o.SetIntegerValue("max_iter", s.max_iter);
  o.SetNumericValue("acceptable_constr_viol_tol", s.acceptable_violation);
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
  o.SetStringValue("linear_solver", s.linear_solver == LinearSolver::Nmpc ? "ma27" : "mumps");
  for (const IpoptOption& opt : s.options) {
    if (opt.name == "hessian_approximation")
      throw std::invalid_argument(
          "Ipopt option 'hessian_approximation' cannot be set: nmpcd always uses the exact Hessian");
    // With nmpc no mutex is taken: another Ipopt linear solver (MUMPS) would run unserialised.
    if (opt.name == "linear_solver" && s.linear_solver == LinearSolver::Nmpc)
      throw std::invalid_argument(
          "Ipopt option 'linear_solver' cannot be set with solver.linear_solver nmpc (it takes no solver mutex)");
    set_option(app, opt);
    if (opt.name == "acceptable_tol" || opt.name == "acceptable_iter") own.acceptable = false;
    if (opt.name == "alpha_for_y") own.alpha_for_y = false;
  }
  return own;
}

// The per-solve options as last set: each is set only when it changes. Every
// Set*Value costs Ipopt a registry look-up, lower-casing and validation: 21 k
// instructions a solve by callgrind, 1.8 % of Ipopt's fixed cost of a
// one-iteration re-solve (nmpc-bench's ipopt-floor), for values that stay the
// same from one warm tick to the next. The cache holds only because nothing
// but set_per_solve writes these options on this application.
struct PerSolveSet {
  bool valid = false;
  bool warm = false, mdi = false;
  double mu_init = 0.0;
};

// The options that depend on the solve: warm or cold, continued, its barrier.
void set_per_solve(Ipopt::OptionsList& o, const SolverSettings& s, OwnOptions own, bool warm, bool continued,
                   double mu_init, PerSolveSet& last) {
  const bool mdi = warm && !continued;
  const bool warm_changed = !last.valid || warm != last.warm;
  const bool mu_changed = !last.valid || mu_init != last.mu_init;
  const bool mdi_changed = !last.valid || mdi != last.mdi;
  last = {true, warm, mdi, mu_init};
  if (warm_changed) o.SetStringValue("warm_start_init_point", warm ? "yes" : "no");
  // A warm start is already near the central path: start with a small barrier.
  // 1e-6 measured against 1e-3 ... 1e-8 on the noisy sweep and the thesis
  // scenarios (nmpc-bench --lockstep, README "Iterations"): 19 % fewer
  // iterations than 1e-4, the same results. A continued solve (cut short)
  // passes the barrier it had reached instead (docs/convergence.md).
  if (mu_changed) o.SetNumericValue("mu_init", mu_init);
  // The acceptable stop fitted to pose noise is for warm starts (the noise
  // keeps them just off their plan); a cold solve runs to tol, with Ipopt's
  // own acceptable level (1e-6 over 15 iterates), so the first plan is exact.
  if (own.acceptable && warm_changed) {
    o.SetNumericValue("acceptable_tol", warm ? s.acceptable_tol : 1e-6);
    o.SetIntegerValue("acceptable_iter", warm ? s.acceptable_iter : 15);
  }

  // The constraint multipliers' step. Ipopt's default (primal) moves them by
  // the primal step only: where the filter cuts that to 2^-6 ... 2^-11 for
  // tens of iterations, they stay stale, the dual infeasibility cannot fall
  // and the Hessian built with them gives the same poor direction (a max_iter
  // fallback of the noisy sweep). min-dual-infeas lets them take the step
  // that minimises the new dual infeasibility. Only on a fresh warm start.
  // Cold solves are the measured hazard: with it on every solve, the cold
  // solve that left a moving-obstacle test's hold ended on another plan, the
  // solves after it hit max_iter 19 ticks in a row, the robot braked and the
  // obstacle walked into it where it stood (docs/convergence.md, "The last
  // fallback tick"). Continued solves keep the primal step as a precaution,
  // not a measured need: with it on them too, that test and the sweep pass.
  if (own.alpha_for_y && mdi_changed) o.SetStringValue("alpha_for_y", mdi ? "min-dual-infeas" : "primal");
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
  OwnOptions own;  // the per-solve options not given in solver.ipopt
  PerSolveSet last_set;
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
  impl_->own = configure(*impl_->app, settings);
}

IpoptSolver::~IpoptSolver() {
  const std::unique_lock<std::mutex> lock = solver_lock(impl_->settings.linear_solver);
  impl_.reset();
}

SolveReport IpoptSolver::solve(double budget_s, bool warm, double mu_init) {
  const std::unique_lock<std::mutex> lock = solver_lock(impl_->settings.linear_solver);
  Nlp& nlp = *impl_->nlp;
  Ipopt::OptionsList& o = *impl_->app->Options();
  const bool continued = warm && mu_init > 0.0;  // the caller passes a cut solve's barrier
  if (!(mu_init > 0.0)) mu_init = warm ? kWarmMu : 0.1;
  set_per_solve(o, impl_->settings, impl_->own, warm, continued, mu_init, impl_->last_set);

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

namespace {

// min sum (x_i - c_i)^2  s.t.  x_0 + x_1 + x_2 = 1,  -10 <= x_i <= 10.
class FloorNlp final : public Ipopt::TNLP {
 public:
  static constexpr Index kN = 3;
  double c[kN] = {0.2, 0.5, 0.9};
  double x[kN] = {0, 0, 0}, zl[kN] = {0, 0, 0}, zu[kN] = {0, 0, 0}, lambda = 0.0;
  int iterations = 0;

  bool get_nlp_info(Index& n, Index& m, Index& nnz_jac, Index& nnz_h, IndexStyleEnum& style) override {
    n = kN, m = 1, nnz_jac = kN, nnz_h = kN, style = C_STYLE;
    return true;
  }
  bool get_bounds_info(Index, Number* x_l, Number* x_u, Index, Number* g_l, Number* g_u) override {
    for (Index i = 0; i < kN; ++i) x_l[i] = -10.0, x_u[i] = 10.0;
    g_l[0] = g_u[0] = 1.0;
    return true;
  }
  bool get_starting_point(Index, bool init_x, Number* x0, bool init_z, Number* z_l, Number* z_u, Index,
                          bool init_lambda, Number* l) override {
    if (init_x) std::copy(x, x + kN, x0);
    if (init_z) std::copy(zl, zl + kN, z_l), std::copy(zu, zu + kN, z_u);
    if (init_lambda) l[0] = lambda;
    return true;
  }
  bool eval_f(Index, const Number* v, bool, Number& f) override {
    f = 0.0;
    for (Index i = 0; i < kN; ++i) f += (v[i] - c[i]) * (v[i] - c[i]);
    return true;
  }
  bool eval_grad_f(Index, const Number* v, bool, Number* g) override {
    for (Index i = 0; i < kN; ++i) g[i] = 2.0 * (v[i] - c[i]);
    return true;
  }
  bool eval_g(Index, const Number* v, bool, Index, Number* g) override {
    g[0] = v[0] + v[1] + v[2];
    return true;
  }
  bool eval_jac_g(Index, const Number*, bool, Index, Index, Index* rows, Index* cols, Number* values) override {
    for (Index i = 0; i < kN; ++i) {
      if (values == nullptr) rows[i] = 0, cols[i] = i;
      else values[i] = 1.0;
    }
    return true;
  }
  bool eval_h(Index, const Number*, bool, Number obj_factor, Index, const Number*, bool, Index, Index* rows,
              Index* cols, Number* values) override {
    for (Index i = 0; i < kN; ++i) {
      if (values == nullptr) rows[i] = cols[i] = i;
      else values[i] = 2.0 * obj_factor;
    }
    return true;
  }
  bool intermediate_callback(Ipopt::AlgorithmMode, Index iter, Number, Number, Number, Number, Number, Number,
                             Number, Number, Index, const Ipopt::IpoptData*,
                             Ipopt::IpoptCalculatedQuantities*) override {
    iterations = iter;
    return true;
  }
  void finalize_solution(Ipopt::SolverReturn, Index, const Number* v, const Number* z_l, const Number* z_u, Index,
                         const Number*, const Number* l, Number, const Ipopt::IpoptData*,
                         Ipopt::IpoptCalculatedQuantities*) override {
    std::copy(v, v + kN, x), std::copy(z_l, z_l + kN, zl), std::copy(z_u, z_u + kN, zu);
    lambda = l[0];
  }
};

}  // namespace

std::vector<FloorSolve> measure_ipopt_floor(const SolverSettings& settings, int solves, bool options_when_changed,
                                            double target_step) {
  if (settings.linear_solver == LinearSolver::Nmpc) kkt::register_with_ipopt();
  const std::unique_lock<std::mutex> lock = solver_lock(settings.linear_solver);
  Ipopt::SmartPtr<Ipopt::IpoptApplication> app = IpoptApplicationFactory();
  Ipopt::SmartPtr<FloorNlp> nlp = new FloorNlp;
  const OwnOptions own = configure(*app, settings);
  Ipopt::OptionsList& o = *app->Options();
  PerSolveSet last;
  set_per_solve(o, settings, own, false, false, 0.1, last);
  app->OptimizeTNLP(nlp);
  o.SetStringValue("warm_start_same_structure", "yes");
  std::vector<FloorSolve> out;
  out.reserve(static_cast<std::size_t>(std::max(solves, 0)));
  for (int k = 0; k < solves; ++k) {
    for (double& ci : nlp->c) ci += target_step * ((k % 2) ? -1.0 : 1.0);  // the target moves, as a tick's x_0 does
    const auto t0 = Clock::now();
    if (!options_when_changed) last.valid = false;  // set every one, as before the cache
    set_per_solve(o, settings, own, true, false, IpoptSolver::kWarmMu, last);
    app->ReOptimizeTNLP(nlp);
    out.push_back({seconds_since(t0), nlp->iterations});
  }
  return out;
}

}  // namespace nmpc
