// nmpc-bench: per-tick solve time of the controller, closed loop on the
// simulated plant, one JSON line per case.
//
//   nmpc-bench [--quick] [--only SUBSTRING] [--scenarios DIR] [--linear-solver mumps|nmpc|both]
//              [--lockstep] [--max-iter K] [--cold-guess hold|rollout] [--ipopt NAME=VALUE]...
//              [--terminal-factor F] [--trace] [--profile]
//
// --max-iter sets every case's solver.max_iter: with --lockstep, an iteration
// budget per tick in place of the wall-clock one (the standstill cases);
// --cold-guess hold starts cold solves from every node at x_0 (the guess
// before the rollout, solver/initial_guess.hpp) for comparison;
// --ipopt adds an Ipopt option to every case's solver.ipopt (a value that parses
// as an integer is an int, as a number a double, else a string); --terminal-factor
// sets stabilizer.factor; --trace prints one line per tick (iterations, status);
// --profile one line per case: mean ms per tick in our callbacks, the linear
// solver (Ipopt's timing; null for MUMPS, whose numeric factorization Ipopt
// 3.11 does not time) and the rest, Ipopt itself.
// iters_mean / iters_total count the solved ticks as iters_median does (the
// first, cold tick and holding ticks left out); err_mm / err_rad: the final
// point error of point tasks; rms_xy_m / rms_theta: the second lap's tracking RMS (as tests/test_scenarios.cpp).
//
// Every case runs with each linear solver asked for (default both: MUMPS, then
// nmpcd's LDL'), one line each with a "linear_solver" key, and with both a
// line with the ratio of the medians (mumps / nmpc). callback_share and
// linear_solver_share split the solve time (the rest is Ipopt itself);
// linear_solver_share is null for MUMPS, whose numeric factorization Ipopt
// 3.11 does not time. --lockstep drops the
// wall-clock budgets (every solve runs to convergence or max_iter), so that
// callgrind's instruction counts compare the same work:
//   valgrind --tool=callgrind nmpc-bench --quick --lockstep --only 'sweep-N20-obs3$' --linear-solver nmpc
//
// Cases: ipopt-floor (Ipopt's fixed cost of a re-solve, run_floor), every thesis
// scenario (perfect plant), then a sweep over the horizon
// N in {10, 20, 40, 80, 160} and 0 / 3 / 10 / 30 obstacles on ps-obst with
// small plant noise (2 mm, 2 mrad) so that warm starts are not trivially optimal,
// then two controllers solving at once in two threads (threads2-*, N = 20, 3
// obstacles), then moving obstacles fed every tick (moving-N20-obs3/10, with
// ids and without: moving-noids-*) against the same obstacles static
// (static-*), then the cost of the lag model: ps-obst on the lagged plant (2 mm
// noise) with dead time and acceleration limits, kinematic vs actuated model
// (and their ratio), then the control-API test's goal set mid-run (midrun-goal,
// perfect plant, and midrun-goal-noise), then the standstill starts
// (standstill-N*-obs*: a goal 9.5 m ahead, obstacles off the route).
// Solves run with the real-time budgets (robot.clock realtime), as beside a robot.
// Compare ratios within one run: the machine is shared and noisy.
#include <algorithm>
#include <array>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <chrono>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "config/config.hpp"
#include "app/setup.hpp"
#include "sim/score.hpp"
#include "sim/sim_setup.hpp"
#include "sim/closed_loop.hpp"
#include "solver/command_check.hpp"
#include "sim/laser.hpp"
#include "perception/perception.hpp"
#include "solver/ipopt_solver.hpp"
#include "solver/kkt_ldl.hpp"
#include "solver/path.hpp"
#include "solver/reference.hpp"

using namespace nmpc;

namespace {

std::string g_only;  // run only the cases whose name contains this (a trailing '$': ends with it; '|' separates alternatives)

bool selected_one(const std::string& name, const std::string& only) {
  if (!only.empty() && only.back() == '$') {
    const std::string tail = only.substr(0, only.size() - 1);
    return name.size() >= tail.size() && name.compare(name.size() - tail.size(), tail.size(), tail) == 0;
  }
  return name.find(only) != std::string::npos;
}

// --only A|B|C: any of the alternatives.
bool selected(const std::string& name) {
  std::size_t from = 0;
  for (;;) {
    const std::size_t bar = g_only.find('|', from);
    if (selected_one(name, g_only.substr(from, bar == std::string::npos ? std::string::npos : bar - from))) return true;
    if (bar == std::string::npos) return false;
    from = bar + 1;
  }
}
std::vector<std::string> g_solvers = {"mumps", "nmpc"};
bool g_lockstep = false;  // no budgets: the same work on any machine (for callgrind)
std::vector<std::pair<std::string, config::OptionValue>> g_ipopt;  // --ipopt, appended to every case's
double g_terminal_factor = -1;                                       // --terminal-factor (< 0: the case's)
bool g_trace = false;
bool g_profile = false;  // --profile: a line per case splitting the tick into callbacks, linear solver, Ipopt
ColdGuess g_cold_guess = ColdGuess::Rollout;  // --cold-guess hold: the guess held at x_0, for comparison
int g_max_iter = 0;      // --max-iter: solver.max_iter of every case (0: the case's); with --lockstep, a per-tick iteration budget

config::OptionValue parse_option_value(const std::string& v) {
  char* end = nullptr;
  const long i = std::strtol(v.c_str(), &end, 10);
  if (!v.empty() && *end == '\0') return static_cast<int>(i);
  const double d = std::strtod(v.c_str(), &end);
  if (!v.empty() && *end == '\0') return d;
  return v;
}

// nmpc's factorization counters over one run (kkt::stats() deltas; zero for MUMPS).
struct KktCounts {
  std::int64_t v[9] = {};
  static KktCounts now() {
    const kkt::Stats& s = kkt::stats();
    KktCounts k;
    k.v[0] = s.factorizations;
    k.v[1] = s.solves;
    k.v[2] = s.singular_cancel + s.singular_growth;
    k.v[3] = s.factor_flops;
    k.v[4] = s.analyses + s.reanalyses;
    k.v[5] = s.last_lnz;
    k.v[6] = s.reorders;
    k.v[7] = s.singular_growth;
    k.v[8] = s.factor_lnz;
    return k;
  }
};
KktCounts g_kkt0;

void report(const std::string& name, const config::Config& c, const sim::RunLog& log) {
  const sim::TimingScore t = sim::score_timing(log);
  const KktCounts k1 = KktCounts::now();
  const double ticks = std::max<double>(1.0, static_cast<double>(log.ticks.size()));
  // Mean and total iterations over the ticks score_timing counts (first, cold tick and holding ticks left out).
  long iters_total = 0;
  int solved = 0, max_iter_ticks = 0;  // warm ticks stopped by solver.max_iter (the crawl)
  for (std::size_t i = 1; i < log.ticks.size(); ++i) {
    if (log.ticks[i].result.status == TickStatus::Holding) continue;
    iters_total += log.ticks[i].result.solve.iterations;
    max_iter_ticks += log.ticks[i].result.solve.status == SolveStatus::MaxIterations;
    ++solved;
  }
  char err[64] = "";
  if (c.task.type == config::TaskConfig::Type::Point) {
    const sim::PointScore e = sim::score_point(log, c.task.goal[0], c.task.goal[1], c.task.goal[2]);
    std::snprintf(err, sizeof err, ", \"err_mm\": %.3f, \"err_rad\": %.4f", 1e3 * std::hypot(e.err_x, e.err_y),
                  e.err_theta);
  } else {
    const sim::TrackScore r = sim::score_tracking(log, *make_reference(c.task), 2.0 * kPi / std::fabs(c.task.w0_radps));
    std::snprintf(err, sizeof err, ", \"rms_xy_m\": %.2e, \"rms_theta\": %.2e", std::hypot(r.rms_x, r.rms_y), r.rms_theta);
  }
  // Ipopt 3.11 does not time MUMPS's numeric factorization: no share for it.
  char ls_share[16] = "null";
  if (c.linear_solver != "mumps") std::snprintf(ls_share, sizeof ls_share, "%.3f", t.linear_solver_share);
  std::printf(
      "{\"case\": \"%s\", \"linear_solver\": \"%s\", \"N\": %d, \"obstacles\": %zu, \"ticks\": %zu, "
      "\"median_ms\": %.3f, \"p90_ms\": %.3f, \"p99_ms\": %.3f, \"max_ms\": %.3f, \"iters_median\": %d, "
      "\"iters_mean\": %.2f, \"iters_max\": %d, \"iters_total\": %ld, \"callback_share\": %.3f, "
      "\"linear_solver_share\": %s, \"fallbacks\": %d, \"max_iter_ticks\": %d%s}\n",
      name.c_str(), c.linear_solver.c_str(), c.steps, c.obstacles.size(), log.ticks.size(), t.median_ms,
      t.p90_ms, t.p99_ms, t.max_ms, t.iters_median, solved ? static_cast<double>(iters_total) / solved : 0.0,
      t.iters_max, iters_total, t.callback_share, ls_share, t.fallbacks, max_iter_ticks, err);
  if (c.linear_solver == "nmpc") {  // per tick over the run; nnz(L) per factorization and at the last analysis
    const double fact = std::max<double>(1.0, double(k1.v[0] - g_kkt0.v[0]));
    std::printf("{\"case\": \"%s\", \"kkt\": {\"lnz_mean\": %.0f, \"lnz_last\": %lld, "
                "\"factorizations_per_tick\": %.2f, \"solves_per_tick\": %.2f, \"singular\": %lld, "
                "\"of_them_growth\": %lld, \"mflop_per_tick\": %.3f, \"analyses\": %lld, "
                "\"reorders_per_tick\": %.2f}}\n",
                name.c_str(), double(k1.v[8] - g_kkt0.v[8]) / fact, static_cast<long long>(k1.v[5]),
                (k1.v[0] - g_kkt0.v[0]) / ticks, (k1.v[1] - g_kkt0.v[1]) / ticks,
                static_cast<long long>(k1.v[2] - g_kkt0.v[2]), static_cast<long long>(k1.v[7] - g_kkt0.v[7]),
                (k1.v[3] - g_kkt0.v[3]) / ticks * 1e-6, static_cast<long long>(k1.v[4] - g_kkt0.v[4]),
                (k1.v[6] - g_kkt0.v[6]) / ticks);
  }
  if (g_profile) {  // where a tick's time goes, mean ms per solved tick (first, cold tick left out)
    double total = 0, callbacks = 0, linear = 0;
    std::vector<double> times;
    for (std::size_t i = 1; i < log.ticks.size(); ++i) {
      const SolveReport& r = log.ticks[i].result.solve;
      if (log.ticks[i].result.status == TickStatus::Holding) continue;
      total += r.time_s;
      callbacks += r.callback_time_s;
      linear += r.linear_solver_time_s;
      times.push_back(r.time_s);
    }
    const double n = std::max(1, solved), ms = 1e3 / n;
    // The tail: the ticks at or above the 99th percentile of solve time, what
    // they are made of (iterations, and the same split per iteration).
    double tail_at = 0.0;
    if (!times.empty()) {
      std::sort(times.begin(), times.end());
      tail_at = times[std::min(times.size() - 1, static_cast<std::size_t>(0.99 * static_cast<double>(times.size())))];
    }
    double t_total = 0, t_cb = 0, t_lin = 0;
    long t_iters = 0, t_ticks = 0;
    for (std::size_t i = 1; i < log.ticks.size(); ++i) {
      const SolveReport& r = log.ticks[i].result.solve;
      if (log.ticks[i].result.status == TickStatus::Holding || r.time_s < tail_at || !(tail_at > 0)) continue;
      t_total += r.time_s;
      t_cb += r.callback_time_s;
      t_lin += r.linear_solver_time_s;
      t_iters += r.iterations;
      ++t_ticks;
    }
    const double it_ms = t_iters > 0 ? 1e3 / static_cast<double>(t_iters) : 0.0;
    char lin[16] = "null", tlin[16] = "null";
    if (c.linear_solver != "mumps") {
      std::snprintf(lin, sizeof lin, "%.3f", linear * ms);
      std::snprintf(tlin, sizeof tlin, "%.4f", t_lin * it_ms);
    }
    // MUMPS: Ipopt 3.11 leaves its numeric factorization untimed, so it is in "ipopt_ms".
    const double mumps = c.linear_solver == "mumps" ? 0.0 : 1.0;
    std::printf("{\"case\": \"%s\", \"linear_solver\": \"%s\", \"profile_ms_per_tick\": {\"solve\": %.3f, "
                "\"callbacks\": %.3f, \"linear_solver\": %s, \"ipopt\": %.3f}, \"p99_ticks\": {\"from_ms\": %.3f, "
                "\"iters_mean\": %.1f, \"ms_per_iter\": %.4f, \"callbacks\": %.4f, \"linear_solver\": %s, "
                "\"ipopt\": %.4f}}\n",
                name.c_str(), c.linear_solver.c_str(), total * ms, callbacks * ms, lin,
                (total - callbacks - mumps * linear) * ms, 1e3 * tail_at,
                t_ticks > 0 ? static_cast<double>(t_iters) / static_cast<double>(t_ticks) : 0.0,
                t_total * it_ms, t_cb * it_ms, tlin, (t_total - t_cb - mumps * t_lin) * it_ms);
  }
  if (g_trace)
    for (std::size_t i = 0; i < log.ticks.size(); ++i) {
      const TickResult& k = log.ticks[i].result;
      std::printf("  tick %zu t=%.2f iters=%d status=%s solve=%s err=(%.4f %.4f %.4f) slack=%.2e\n", i, k.t_s,
                  k.solve.iterations, to_string(k.status), to_string(k.solve.status), k.error[0], k.error[1],
                  k.error[2], k.plan_slack);
    }
  std::fflush(stdout);
}

// The command-line overrides every case takes (--lockstep, --ipopt, --terminal-factor, --max-iter).
void apply_overrides(config::Config& c) {
  c.robot.clock = g_lockstep ? "lockstep" : "realtime";  // the scenario files are lockstep: measure with the budgets
  c.ipopt.insert(c.ipopt.end(), g_ipopt.begin(), g_ipopt.end());
  if (g_terminal_factor >= 0) c.terminal_factor = g_terminal_factor;
  if (g_max_iter > 0) c.max_iter = g_max_iter;
}

// The controller nmpcd would build, with the --cold-guess asked for.
std::unique_ptr<MpcController> make_bench_controller(const config::Config& c) {
  MpcSettings s = mpc_settings(c);
  s.cold_guess = g_cold_guess;
  return std::make_unique<MpcController>(s, make_reference(c.task), make_obstacles(c.obstacles));
}

sim::RunLog run_one(config::Config c, double duration_s) {
  apply_overrides(c);
  auto mpc = make_bench_controller(c);
  sim::Plant plant(sim::plant_settings(c.sim), c.sim.start[0], c.sim.start[1], c.sim.start[2]);
  return sim::run_closed_loop(*mpc, plant, duration_s);
}

// The case with every linear solver asked for; reports each, and the ratio.
// Returns the last solver's log.
sim::RunLog run(const std::string& name, config::Config c, double duration_s) {
  sim::RunLog log;
  double median[2] = {0, 0};
  for (const std::string& ls : g_solvers) {
    c.linear_solver = ls;
    g_kkt0 = KktCounts::now();
    log = run_one(c, duration_s);
    report(name, c, log);
    median[ls == "nmpc"] = sim::score_timing(log).median_ms;
  }
  if (median[0] > 0 && median[1] > 0)
    std::printf("{\"case\": \"%s\", \"mumps_over_nmpc_median\": %.2f}\n", name.c_str(), median[0] / median[1]);
  return log;
}

// The case with moving obstacles fed every tick as a sensor would (a new set,
// centres stamped at the status time; with ids or not, in a shuffled order
// every tick: a sensor keeps no order). `c` carries the obstacles at t = 0
// (for the report's count); the controller starts without them. Returns the
// last solver's log.
sim::RunLog run_moving(const std::string& name, config::Config c, const std::vector<sim::TrueObstacle>& obstacles,
                       bool ids, double duration_s) {
  sim::RunLog log;
  for (const std::string& ls : g_solvers) {
    c.linear_solver = ls;
    config::Config run = c;
    apply_overrides(run);
    run.obstacles.clear();
    g_kkt0 = KktCounts::now();
    auto mpc = make_bench_controller(run);
    sim::Plant plant(sim::plant_settings(run.sim), run.sim.start[0], run.sim.start[1], run.sim.start[2]);
    sim::ObstacleField field(obstacles);
    sim::SensorSettings sensor;
    sensor.ids = ids;
    sensor.shuffle = true;
    log = sim::run_closed_loop(*mpc, plant, duration_s, &field, sensor);
    report(name, c, log);
    std::printf("{\"case\": \"%s\", \"linear_solver\": \"%s\", \"min_true_clearance_m\": %.4f}\n", name.c_str(),
                ls.c_str(), log.min_clearance_m);
  }
  return log;
}

// Sweep obstacles: ps-obst's three, then further ones away from the route
// (drawn from the case's seed), so the problem stays the same task with more
// (mostly inactive) constraints.
void add_sweep_obstacles(config::Config& c, int n_obs, std::mt19937& rng) {
  c.obstacles.resize(std::min(n_obs, 3));
  std::uniform_real_distribution<double> ux(5.5, 9.0), uy(-4.0, 4.0);
  while (static_cast<int>(c.obstacles.size()) < n_obs) c.obstacles.push_back({ux(rng), uy(rng), 0.3});
}

void with_sweep_noise(config::Config& c) {
  c.sim.noise_xy_m = 0.002;
  c.sim.noise_theta_rad = 0.002;
}

void run_scenarios(const std::string& dir, bool quick) {
  for (const char* id : {"ps-map", "ps-mocap", "ps-dgps", "ps-obst", "tt-map", "tt-mocap", "tt-dgps", "tt-obst"}) {
    if (!selected(id)) continue;
    const config::Config c = config::load_file(dir + "/" + id + ".json");
    const double d = sim::scoring_duration_s(c);
    run(id, c, quick ? std::min(d, 20.0) : d);
  }
}

void run_sweep(const config::Config& base, bool quick) {
  for (int N : {10, 20, 40, 80, 160}) {
    for (int n_obs : {0, 3, 10, 30}) {
      const std::string name = "sweep-N" + std::to_string(N) + "-obs" + std::to_string(n_obs);
      if (!selected(name)) continue;
      config::Config c = base;
      c.steps = N;
      with_sweep_noise(c);
      std::mt19937 rng(static_cast<unsigned>(N * 100 + n_obs));
      add_sweep_obstacles(c, n_obs, rng);
      run(name, c, quick ? 10.0 : 60.0);
    }
  }
}

// A laser scan's worth of obstacles, few of them reachable: sweep-N20-obs10's
// ten plus 190 scattered 10-30 m from the route's middle (pruned: never
// within max|v| (N + 1) dt of the robot). Pruning makes it cost what the ten do.
void run_field(const config::Config& base, bool quick) {
  if (!selected("field200-N20")) return;
  config::Config c = base;
  with_sweep_noise(c);
  std::mt19937 rng(20 * 100 + 10);  // the sweep's N = 20, 10-obstacle draw, continued
  add_sweep_obstacles(c, 10, rng);
  const sim::TimingScore ten = sim::score_timing(run("field10-N20", c, quick ? 10.0 : 60.0));
  std::uniform_real_distribution<double> ua(0.0, 2 * kPi), ur(10.0, 30.0);
  while (c.obstacles.size() < 200) {
    const double a = ua(rng), r = ur(rng);
    c.obstacles.push_back({2.5 + r * std::cos(a), -0.5 + r * std::sin(a), 0.3});
  }
  const sim::TimingScore many = sim::score_timing(run("field200-N20", c, quick ? 10.0 : 60.0));
  std::printf("{\"case\": \"field200-over-field10\", \"linear_solver\": \"%s\", \"median_ratio\": %.2f}\n",
              g_solvers.back().c_str(), ten.median_ms > 0 ? many.median_ms / ten.median_ms : 0.0);
}

// Moving obstacles, N = 20: ps-obst's three (and seven more away from the
// route, as sweep-N20-obs10) each given a velocity (0.05 to 0.15 m/s, any
// direction), fed every tick with and without ids (shuffled order), against
// the same obstacles static and known from the start. Ratio lines: moving
// (with ids) over static, median and p99, per linear solver run last.
void run_moving_cases(const config::Config& base, bool quick) {
  for (int n_obs : {3, 10}) {
    const std::string tag = "N20-obs" + std::to_string(n_obs);
    if (!selected("moving-" + tag) && !selected("static-" + tag) && !selected("moving-noids-" + tag)) continue;
    config::Config c = base;
    with_sweep_noise(c);
    std::mt19937 rng(static_cast<unsigned>(20 * 100 + n_obs));  // the sweep's draw
    add_sweep_obstacles(c, n_obs, rng);
    std::mt19937 vr(7 + n_obs);
    std::uniform_real_distribution<double> us(0.05, 0.15), ua(-kPi, kPi);
    std::vector<sim::TrueObstacle> moving;
    for (std::size_t i = 0; i < c.obstacles.size(); ++i) {
      const double sp = us(vr), a = ua(vr);
      const auto& o = c.obstacles[i];
      moving.push_back({o.x, o.y, o.r, sp * std::cos(a), sp * std::sin(a), 0.0, static_cast<long>(i)});
    }
    const double d = quick ? 10.0 : 60.0;
    const sim::TimingScore st = sim::score_timing(run("static-" + tag, c, d));
    const sim::TimingScore mv = sim::score_timing(run_moving("moving-" + tag, c, moving, true, d));
    const sim::TimingScore no = sim::score_timing(run_moving("moving-noids-" + tag, c, moving, false, d));
    std::printf("{\"case\": \"moving-over-static-%s\", \"linear_solver\": \"%s\", \"median_ratio\": %.2f, "
                "\"p99_ratio\": %.2f, \"noids_median_ratio\": %.2f}\n",
                tag.c_str(), g_solvers.back().c_str(), st.median_ms > 0 ? mv.median_ms / st.median_ms : 0.0,
                st.p99_ms > 0 ? mv.p99_ms / st.p99_ms : 0.0, st.median_ms > 0 ? no.median_ms / st.median_ms : 0.0);
  }
}

// Two controllers ticking at once in two threads (ps-obst, N = 20, 3
// obstacles, noise): MUMPS's mutex serialises their solves, nmpc's LDL'
// takes none. Each controller's ticks are reported.
void run_threads(const config::Config& base, bool quick) {
  if (!selected("threads2-N20-obs3")) return;
  config::Config c = base;
  with_sweep_noise(c);
  for (const std::string& ls : g_solvers) {
    c.linear_solver = ls;
    sim::RunLog logs[2];
    std::thread t0([&] { logs[0] = run_one(c, quick ? 10.0 : 60.0); });
    std::thread t1([&] { logs[1] = run_one(c, quick ? 10.0 : 60.0); });
    t0.join();
    t1.join();
    report("threads2-N20-obs3-a", c, logs[0]);
    report("threads2-N20-obs3-b", c, logs[1]);
  }
}

// The control-API test's new goal mid-run (tests/integration/test_e2e.cpp,
// "a goal set mid-run is reached"): ps-mocap from (1.1508, 1.5571, 0.0195)
// for 60 ticks, then the goal (2, 0, 1) for 480, perfect plant; and the
// same with the sweep's pose noise. err_mm is the final distance to (2, 0).
void run_midrun(const std::string& dir) {
  for (const double noise : {0.0, 0.002}) {
    const std::string name = noise > 0 ? "midrun-goal-noise" : "midrun-goal";
    if (!selected(name)) continue;
    config::Config c = config::load_file(dir + "/ps-mocap.json");
    c.sim.noise_xy_m = noise;
    c.sim.noise_theta_rad = noise;
    c.sim.start = {1.1508, 1.5571, 0.0195};
    for (const std::string& ls : g_solvers) {
      config::Config run = c;
      run.linear_solver = ls;
      apply_overrides(run);
      auto mpc = make_bench_controller(run);
      sim::Plant plant(sim::plant_settings(run.sim), run.sim.start[0], run.sim.start[1], run.sim.start[2]);
      sim::RunLog first = sim::run_closed_loop(*mpc, plant, 60 * run.dt_s);
      config::TaskConfig goal = run.task;
      goal.goal = {2.0, 0.0, 1.0};
      mpc->set_reference(make_reference(goal));
      sim::RunLog log = sim::run_closed_loop(*mpc, plant, 480 * run.dt_s);
      run.task = goal;
      report(name, run, log);
    }
  }
}

// The cost of the lag model: ps-obst on the lagged plant (2 mm noise) with
// dead time and acceleration limits, kinematic vs actuated model.
void run_lag_model(const config::Config& base, bool quick) {
  double median[2] = {0, 0};
  for (const char* model : {"kinematic", "actuated"}) {
    const std::string name = std::string("lag-model-") + model;
    if (!selected(name)) continue;
    config::Config c = base;
    c.sim.plant = "lagged";
    with_sweep_noise(c);
    const sim::PlantSettings p = sim::plant_settings(c.sim);
    c.robot.dead_time_s = p.dead_time_s;
    c.accel_v_mps2 = p.accel_v_mps2;
    c.accel_omega_radps2 = p.accel_omega_radps2;
    c.model.type = model;
    c.model.tau_v_s = p.tau_v_s;
    c.model.tau_omega_s = p.tau_omega_s;
    const sim::RunLog log = run(name, c, quick ? 20.0 : 60.0);
    median[name == "lag-model-actuated"] = sim::score_timing(log).median_ms;
  }
  if (median[0] > 0 && median[1] > 0)
    std::printf("{\"case\": \"lag-model-ratio\", \"actuated_over_kinematic_median\": %.2f}\n", median[1] / median[0]);
}

// One line for a standstill / coldgoal case (see run_standstill()).
void report_standstill(const std::string& name, const std::string& ls, int N, int n_obs, const sim::RunLog& log) {
  int first_move = -1, first_converged = -1, longest_cut = 0, cut = 0, fallbacks = 0;
  for (std::size_t i = 0; i < log.ticks.size(); ++i) {
    const TickResult& k = log.ticks[i].result;
    if (first_move < 0 && (std::fabs(k.command.v) > 1e-6 || std::fabs(k.command.omega) > 1e-6))
      first_move = static_cast<int>(i);
    // An acceptable stop is a solve that ended (it is applied as one and not continued).
    const bool converged = k.solve.status == SolveStatus::Converged || k.solve.status == SolveStatus::Acceptable;
    if (first_converged < 0 && converged) first_converged = static_cast<int>(i);
    cut = converged || k.status == TickStatus::Holding ? 0 : cut + 1;
    longest_cut = std::max(longest_cut, cut);
    fallbacks += k.status == TickStatus::Fallback || k.status == TickStatus::Braking;
  }
  const TickResult& cold = log.ticks.front().result;
  const sim::PlantState& f = log.final_state;
  const sim::TimingScore t = sim::score_timing(log);  // the ticks after the cold one
  std::printf("{\"case\": \"%s\", \"linear_solver\": \"%s\", \"N\": %d, \"obstacles\": %d, "
              "\"cold_iters\": %d, \"cold_status\": \"%s\", \"cold_ms\": %.1f, \"first_move_tick\": %d, "
              "\"first_converged_tick\": %d, \"longest_unconverged_run\": %d, \"fallbacks\": %d, "
              "\"median_ms\": %.3f, \"p99_ms\": %.3f, \"final_x\": %.3f, \"final_y\": %.3f}\n",
              name.c_str(), ls.c_str(), N, n_obs, cold.solve.iterations, to_string(cold.solve.status),
              1e3 * cold.solve.time_s, first_move, first_converged, longest_cut, fallbacks, t.median_ms, t.p99_ms,
              f.x, f.y);
  if (g_trace)
    for (std::size_t i = 0; i < log.ticks.size(); ++i) {
      const TickResult& k = log.ticks[i].result;
      std::printf("  tick %zu iters=%d status=%s solve=%s continued=%d cold=%d v=%.3f w=%.3f\n", i,
                  k.solve.iterations, to_string(k.status), to_string(k.solve.status), k.continued_ticks, k.cold,
                  k.command.v, k.command.omega);
    }
  std::fflush(stdout);
}

// From standstill at the origin, point goal 9.5 m straight ahead, obstacles
// off the route (centres 0.9-3.5 m to either side, r 0.3: their surface at
// least 0.6 m from y = 0), N = 20 / 80 / 160 with 0 / 12 / 30 obstacles, 10 s,
// budget 0.15 s. One line per case: the cold solve's iterations, the first tick
// that commands a non-zero velocity, the first converged tick, the longest run
// of ticks continuing a solve that was cut short, and the final error.
// Then the cold start alone (coldgoal-*: the first tick only, the same
// obstacles) for goals behind the robot (-3, 0, 0), beside it (0, 3, pi/2)
// and across the heading wrap (start heading 3.0, goal (-3, 0.3, -3.0)).
void run_standstill(const config::Config& base) {
  struct Goal {
    const char* name;
    std::array<double, 3> start, goal;
    double duration_s;
  };
  const Goal goals[] = {{"standstill", {0, 0, 0}, {9.5, 0, 0}, 10.0},
                        {"coldgoal-behind", {0, 0, 0}, {-3.0, 0, 0}, 0.25},
                        {"coldgoal-beside", {0, 0, 0}, {0, 3.0, 0.5 * kPi}, 0.25},
                        {"coldgoal-wrap", {0, 0, 3.0}, {-3.0, 0.3, -3.0}, 0.25}};
  for (const Goal& g : goals)
    for (int N : {20, 80, 160}) {
      for (int n_obs : {0, 12, 30}) {
        const std::string name = std::string(g.name) + "-N" + std::to_string(N) + "-obs" + std::to_string(n_obs);
        if (!selected(name)) continue;
        config::Config c = base;
        c.steps = N;
        c.budget_s = 0.15;
        c.sim.start = g.start;
        c.task.goal = g.goal;
        c.obstacles.clear();
        std::mt19937 rng(static_cast<unsigned>(N * 100 + n_obs));
        std::uniform_real_distribution<double> ux(1.0, 10.0), uy(0.9, 3.5);
        for (int i = 0; i < n_obs; ++i) c.obstacles.push_back({ux(rng), (i % 2 ? -1.0 : 1.0) * uy(rng), 0.3});
        double median[2] = {0, 0};
        for (const std::string& ls : g_solvers) {
          config::Config run = c;
          run.linear_solver = ls;
          const sim::RunLog log = run_one(run, g.duration_s);
          report_standstill(name, ls, N, n_obs, log);
          median[ls == "nmpc"] = sim::score_timing(log).median_ms;
        }
        if (median[0] > 0 && median[1] > 0)
          std::printf("{\"case\": \"%s\", \"mumps_over_nmpc_median\": %.2f}\n", name.c_str(), median[0] / median[1]);
      }
    }
}

// ipopt-floor: Ipopt's fixed cost of a warm re-solve with nmpcd's options
// (solver/ipopt_solver.hpp, measure_ipopt_floor), 2000 solves of a
// 3-variable NLP, per linear solver, its target still (target_step 0: every
// solve starts at the optimum) or moved before every solve; "options_set":
// "when_changed" (as nmpcd sets its per-solve options) or "every_solve". Compare with ps-obst's median tick
// (one iteration) in the same run.
void run_floor(const config::Config& base) {
  if (!selected("ipopt-floor")) return;
  for (const std::string& ls : g_solvers)
    for (const double step : {0.0, 1e-3})
    for (const bool when_changed : {true, false}) {
      SolverSettings s;
      s.tol = base.tol;
      s.max_iter = base.max_iter;
      s.linear_solver = ls == "mumps" ? LinearSolver::Mumps : LinearSolver::Nmpc;
      const std::vector<FloorSolve> r = measure_ipopt_floor(s, 2000, when_changed, step);
      std::vector<double> ms;
      std::vector<int> it;
      for (const FloorSolve& f : r) ms.push_back(1e3 * f.time_s), it.push_back(f.iterations);
      std::sort(ms.begin(), ms.end());
      std::sort(it.begin(), it.end());
      const auto at = [&](double q) { return ms[static_cast<std::size_t>(q * static_cast<double>(ms.size() - 1))]; };
      std::printf("{\"case\": \"ipopt-floor\", \"linear_solver\": \"%s\", \"options_set\": \"%s\", \"target_step\": %g, \"solves\": %zu, "
                  "\"median_ms\": %.4f, \"p10_ms\": %.4f, \"p90_ms\": %.4f, \"iters_median\": %d, \"iters_max\": %d}\n",
                  ls.c_str(), when_changed ? "when_changed" : "every_solve", step, ms.size(), at(0.5), at(0.1), at(0.9), it[it.size() / 2],
                  it.back());
      std::fflush(stdout);
    }
}

// The one check of every outgoing command, on the I/O thread: what
// CommandCheck::decide costs per reply, with the template's drive (limits,
// 0.3 s dead time), 1 to 201 people around the robot. "plan_passes": a fresh
// plan that passes (an ordinary tick); "hold_person_coming": the robot holds
// and a person walks at it, so the brake does not pass and the arcs away are
// searched (the yield).
void run_check(const config::Config& base) {
  if (!selected("check")) return;
  config::Config c = base;
  c.robot.dead_time_s = 0.3;
  c.accel_v_mps2 = 0.3;
  c.accel_omega_radps2 = 1.745;
  const MpcSettings s = mpc_settings(c);
  for (const int n : {1, 51, 201})
    for (const bool yield : {false, true}) {
      std::mt19937 rng(7);
      std::uniform_real_distribution<double> pos(-12.0, 12.0), vel(-0.6, 0.6);
      std::vector<Obstacle> people;
      // The one that matters: 2.5 m ahead walking at the robot (yield), or far off (pass).
      const Obstacle lead{yield ? 2.5 : 6.0, yield ? 0.0 : 6.0, 0.55, yield ? -1.0 : 0.0, 0.0};
      people.push_back(lead);
      while (static_cast<int>(people.size()) < n) {
        const Obstacle o{pos(rng), pos(rng), 0.55, vel(rng), vel(rng)};
        if (std::hypot(o.x, o.y) > 6.0) people.push_back(o);
      }
      for (Obstacle& o : people) o.t = 10.0, o.kind = ObstacleKind::Person;
      const World world{1, people};
      CommandCheck check(s);
      const Command v{yield ? 0.0 : 0.3, 0.0};
      check.record_sent(9.75, v);
      const Measured m{10.0, {0.0, 0.0, 0.0}, v.v, 0.0};
      Plan plan;
      plan.t_s = 10.0;
      plan.dt_s = s.ocp.dt_s;
      plan.u.assign(s.ocp.steps, v);
      Proposal p;
      p.kind = yield ? Proposal::Kind::Brake : Proposal::Kind::Plan;
      p.plan = &plan;
      p.world_generation = 1;
      std::vector<double> ms;
      const char* sent = "";
      for (int rep = 0; rep < 60; ++rep) {
        const auto t0 = std::chrono::steady_clock::now();
        const Outgoing out = check.decide(p, Plan{}, m, world);
        ms.push_back(1e3 * std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
        sent = out.sent;
      }
      std::sort(ms.begin(), ms.end());
      std::printf("{\"case\": \"check\", \"proposal\": \"%s\", \"obstacles\": %d, \"sent\": \"%s\", \"decides\": %zu, "
                  "\"median_ms\": %.4f, \"p90_ms\": %.4f, \"max_ms\": %.4f}\n",
                  yield ? "hold_person_coming" : "plan_passes", n, sent, ms.size(), ms[ms.size() / 2],
                  ms[ms.size() * 9 / 10], ms.back());
      std::fflush(stdout);
    }
}

// Returns false (after printing the usage) for an unknown argument.
bool parse_args(int argc, char** argv, std::string& dir, bool& quick) {
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--quick")) {
      quick = true;
    } else if (!std::strcmp(argv[i], "--only") && i + 1 < argc) {
      g_only = argv[++i];
    } else if (!std::strcmp(argv[i], "--lockstep")) {
      g_lockstep = true;
    } else if (!std::strcmp(argv[i], "--ipopt") && i + 1 < argc && std::strchr(argv[i + 1], '=')) {
      const std::string kv = argv[++i];
      const std::size_t eq = kv.find('=');
      g_ipopt.emplace_back(kv.substr(0, eq), parse_option_value(kv.substr(eq + 1)));
    } else if (!std::strcmp(argv[i], "--terminal-factor") && i + 1 < argc) {
      g_terminal_factor = std::strtod(argv[++i], nullptr);
    } else if (!std::strcmp(argv[i], "--max-iter") && i + 1 < argc) {
      g_max_iter = std::atoi(argv[++i]);
    } else if (!std::strcmp(argv[i], "--cold-guess") && i + 1 < argc &&
               (!std::strcmp(argv[i + 1], "hold") || !std::strcmp(argv[i + 1], "rollout"))) {
      g_cold_guess = !std::strcmp(argv[++i], "hold") ? ColdGuess::Hold : ColdGuess::Rollout;
    } else if (!std::strcmp(argv[i], "--trace")) {
      g_trace = true;
    } else if (!std::strcmp(argv[i], "--profile")) {
      g_profile = true;
    } else if (!std::strcmp(argv[i], "--scenarios") && i + 1 < argc) {
      dir = argv[++i];
    } else if (!std::strcmp(argv[i], "--linear-solver") && i + 1 < argc &&
               (!std::strcmp(argv[i + 1], "mumps") || !std::strcmp(argv[i + 1], "nmpc") ||
                !std::strcmp(argv[i + 1], "both"))) {
      const std::string v = argv[++i];
      g_solvers = v == "both" ? std::vector<std::string>{"mumps", "nmpc"} : std::vector<std::string>{v};
    } else {
      std::fprintf(stderr,
                   "usage: nmpc-bench [--quick] [--only SUBSTRING] [--scenarios DIR] "
                   "[--linear-solver mumps|nmpc|both] [--lockstep] [--max-iter K] [--cold-guess hold|rollout] "
                   "[--ipopt NAME=VALUE]... "
                   "[--terminal-factor F] [--trace] [--profile]\n");
      return false;
    }
  }
  return true;
}

// Path following against tracking the same curve: pf-figure8 (the figure-eight
// as a closed path, N = 20) and that path as a time-stamped trajectory at the
// same speed (path_as_trajectory), one lap each, the same controller
// settings: what the progress state and its rate cost per tick. The
// contouring RMS is the true pose's distance to the path over the lap.
void run_path_cases(const std::string& dir, bool quick) {
  for (const bool track : {false, true}) {
    const std::string name = track ? "path-figure8-N20-tracking" : "path-figure8-N20";
    if (!selected(name)) continue;
    config::Config c = config::load_file(dir + "/pf-figure8.json");
    apply_overrides(c);
    const Path path(c.task.points, c.task.closed);
    const double lap = path.length() / c.task.speed_mps;
    for (const std::string& ls : g_solvers) {
      c.linear_solver = ls;
      auto mpc = make_bench_controller(c);
      if (track) {
        const PathTask task{std::make_shared<Path>(path), c.task.speed_mps, c.task.reverse, {}};
        mpc->set_reference(std::make_shared<TrajectoryReference>(path_as_trajectory(task, c.dt_s, 3.0)));
      }
      sim::Plant plant(sim::plant_settings(c.sim), c.sim.start[0], c.sim.start[1], c.sim.start[2]);
      const sim::RunLog log = sim::run_closed_loop(*mpc, plant, quick ? 0.5 * lap : lap);
      const sim::TimingScore t = sim::score_timing(log);
      double sum = 0.0;
      for (const sim::TickRow& k : log.ticks) sum += std::pow(path.distance(k.truth.x, k.truth.y), 2);
      std::printf("{\"case\": \"%s\", \"linear_solver\": \"%s\", \"N\": %d, \"ticks\": %zu, \"median_ms\": %.3f, "
                  "\"p90_ms\": %.3f, \"p99_ms\": %.3f, \"max_ms\": %.3f, \"iters_median\": %d, \"iters_max\": %d, "
                  "\"fallbacks\": %d, \"rms_contour_mm\": %.2f}\n",
                  name.c_str(), ls.c_str(), c.steps, log.ticks.size(), t.median_ms, t.p90_ms, t.p99_ms, t.max_ms,
                  t.iters_median, t.iters_max, t.fallbacks,
                  1e3 * std::sqrt(sum / std::max<std::size_t>(1, log.ticks.size())));
      std::fflush(stdout);
    }
  }
}

// A cluttered room seen by a 181-ray laser over 180 degrees (sim/laser.hpp):
// a 10 m x 6 m room's walls, eight boxes and two people standing, the robot
// driving through it to a goal at its far end. perception-room: every tick's
// scan through perception (the timing of Perception::update + obstacles(), the
// ray casting left out) and the controller given what it sees, walls as rows
// of discs; told-room: the same boxes and people told, the walls not. Reports
// perception ms per scan (median, p99), the solve's and the tick's total
// (perception + the whole lockstep step: estimate, solve, check), and the obstacles the controller was given.
void run_perception_room(const config::Config& base, bool quick) {
  if (!selected("perception-room") && !selected("told-room")) return;
  const std::vector<sim::LaserDisc> things = {{2.0, 1.2, 0.3},  {2.5, -1.0, 0.25}, {3.5, 0.2, 0.3},  {4.5, 1.8, 0.4},
                                              {5.0, -1.6, 0.3}, {6.0, 0.9, 0.25},  {6.5, -0.6, 0.35}, {7.5, 2.0, 0.3},
                                              {4.0, -2.3, 0.25}, {8.0, -1.8, 0.25}};
  const std::vector<sim::LaserSegment> walls = {{-1, -3, 9, -3}, {9, -3, 9, 3}, {9, 3, -1, 3}, {-1, 3, -1, -3}};
  config::Config c = base;
  c.task.type = config::TaskConfig::Type::Point;
  c.task.goal = {8.0, 0.3, 0.0};
  c.sim.start = {0.0, 0.0, 0.0};
  c.sim.noise_xy_m = 0.002;
  c.sim.noise_theta_rad = 0.002;
  c.obstacle_margin_m = 0.03;
  const double robot_r = 0.3;  // the discs are the things + the robot's radius, told or seen
  const double duration = quick ? 20.0 : 40.0;
  for (const bool seen : {true, false}) {
    const std::string name = seen ? "perception-room" : "told-room";
    if (!selected(name)) continue;
    for (const std::string& ls : g_solvers) {
      config::Config run = c;
      run.linear_solver = ls;
      run.obstacles.clear();
      if (!seen)
        for (const auto& d : things) run.obstacles.push_back({d.x, d.y, d.r + robot_r});
      apply_overrides(run);
      auto mpc = make_bench_controller(run);
      sim::Plant plant(sim::plant_settings(run.sim), run.sim.start[0], run.sim.start[1], run.sim.start[2]);
      sim::ClosedLoop loop(*mpc, plant, static_cast<int>(duration / run.dt_s));
      perception::Settings ps;
      ps.enabled = true;
      ps.inflate_m = robot_r;
      perception::Perception per(ps);
      sim::Laser laser(sim::LaserSettings{});
      std::vector<double> per_ms, tick_ms, solve_ms;
      std::size_t seen_max = 0, seen_sum = 0;
      double true_clear = INFINITY;
      loop.on_step = [&](const sim::PlantState& st) {
        for (const auto& d : things) true_clear = std::min(true_clear, std::hypot(st.x - d.x, st.y - d.y) - d.r - robot_r);
      };
      const int ticks = static_cast<int>(duration / run.dt_s);
      for (int k = 0; k < ticks; ++k) {
        double p_ms = 0.0;
        if (seen) {
          const sim::PlantState& t = plant.truth();
          const perception::Scan scan = laser.scan(t.t, t.x, t.y, t.theta, things, walls);
          const auto t0 = std::chrono::steady_clock::now();
          per.update(scan);
          auto w = std::make_shared<World>();
          w->generation = mpc->world_generation() + 1;
          w->obstacles = per.obstacles(0.0, 1000000);
          p_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
          seen_max = std::max(seen_max, w->obstacles.size());
          seen_sum += w->obstacles.size();
          mpc->set_world(std::move(w));
          per_ms.push_back(p_ms);
        }
        const auto t1 = std::chrono::steady_clock::now();
        const sim::TickRow& row = loop.step();  // the tick: estimate, solve, check
        const double step_ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t1).count();
        solve_ms.push_back(1e3 * row.result.solve.time_s);
        tick_ms.push_back(p_ms + step_ms);
      }
      const sim::RunLog log = loop.finish();
      auto pct = [](std::vector<double> v, double q) {
        if (v.empty()) return 0.0;
        std::sort(v.begin(), v.end());
        return v[std::min(v.size() - 1, static_cast<std::size_t>(q * (v.size() - 1) + 0.5))];
      };
      const sim::PointScore e = sim::score_point(log, run.task.goal[0], run.task.goal[1], run.task.goal[2]);
      std::printf("{\"case\": \"%s\", \"linear_solver\": \"%s\", \"rays\": 181, \"ticks\": %d, "
                  "\"perception_median_ms\": %.4f, \"perception_p99_ms\": %.4f, \"solve_median_ms\": %.3f, "
                  "\"solve_p99_ms\": %.3f, \"tick_median_ms\": %.3f, \"tick_p99_ms\": %.3f, \"tick_max_ms\": %.3f, "
                  "\"obstacles_mean\": %.1f, \"obstacles_max\": %zu, \"fallbacks\": %d, \"err_mm\": %.1f, "
                  "\"min_true_clearance_m\": %.3f}\n",
                  name.c_str(), ls.c_str(), ticks, pct(per_ms, 0.5), pct(per_ms, 0.99), pct(solve_ms, 0.5),
                  pct(solve_ms, 0.99), pct(tick_ms, 0.5), pct(tick_ms, 0.99), pct(tick_ms, 1.0),
                  seen ? static_cast<double>(seen_sum) / ticks : static_cast<double>(run.obstacles.size()),
                  seen ? seen_max : run.obstacles.size(), sim::score_timing(log).fallbacks,
                  1e3 * std::hypot(e.err_x, e.err_y), true_clear);
      std::fflush(stdout);
    }
  }
}

}  // namespace

int main(int argc, char** argv) {
  std::string dir = std::string(NMPC_SOURCE_DIR) + "/config/scenarios";
  bool quick = false;
  if (!parse_args(argc, argv, dir, quick)) return 2;
  try {
    const config::Config base = config::load_file(dir + "/ps-obst.json");
    run_floor(base);
    run_scenarios(dir, quick);
    run_sweep(base, quick);
    run_field(base, quick);
    run_moving_cases(base, quick);
    run_threads(base, quick);
    run_midrun(dir);
    run_lag_model(base, quick);
    run_standstill(base);
    run_check(base);
    run_path_cases(dir, quick);
    run_perception_room(base, quick);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "nmpc-bench: %s\n", e.what());
    return 1;
  }
  return 0;
}
