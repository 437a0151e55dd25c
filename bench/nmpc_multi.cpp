// nmpc-multi: K controllers ticking at 5 Hz in one process (the target: p99
// tick latency <= 20 ms with e.g. 8 and 20 on 2 cores). One JSON line per case.
//
//   nmpc-multi [--robots 1,8,20] [--seconds S] [--workers W] [--linear-solver nmpc|mumps|both]
//              [--scenarios DIR] [--hog]
//
// Robot k runs thesis scenario k mod 8 (ps-map, ps-mocap, ps-dgps, ps-obst,
// tt-map, tt-mocap, tt-dgps, tt-obst) on its own simulated plant (sim::Plant,
// perfect, 2 mm / 2 mrad pose noise, seed k + 1), with its own controller built
// as nmpc-bench builds it (make_controller, robot.clock "realtime": the solve
// budgets apply). The r-th repeat of a scenario (r = k / 8 > 0) starts from a
// moved pose and has a moved goal (points) or a larger radius (circles), so
// no two robots are copies.
//
// Period: every scenario runs with dt = 0.2 s (5 Hz, the target's rate;
// the thesis files have 0.2-0.3 s), horizon steps as in its file. Each
// robot's tick is released every 0.2 s of wall clock, the K phases staggered
// evenly over the period, and ticks are run by W worker threads (default: the
// hardware's cores) taking due ticks in release order (app/periodic_pool.hpp).
// A tick is sim::ClosedLoop::step(): the plant's status, the controller's
// tick, the command applied and the plant advanced by dt (lockstep plant,
// real-time controller). Its latency is completion - release (queueing
// included); the solve's budget is the controller's own (0.1 s, 1 s for the
// first, cold solve), not cut to a reply deadline as nmpcd does.
//
// Per case: tick latency and solve time over the warm ticks (round >= 1; each
// robot's first, cold tick is reported apart as cold_latency_max_ms), ticks
// later than the period, fallbacks (ticks not solved or truncated, as
// nmpc-bench counts them), the process's CPU time over wall time x cores, and
// per scenario how well its robots were controlled: for a point the distance
// to the goal at the start and the end, for a circle the position RMS of the
// robot-frame error from 20 s on, and the least clearance from the obstacles
// (the worst over the scenario's robots), with their median solve time.
// start_delay (release to start: waiting for a worker, or the OS) and exec
// (start to finish: the tick itself, with MUMPS the wait for its mutex too)
// split the latency; solve_* is Ipopt's own time (after the mutex).
// Exits 1 if a controller throws, a command is out of bounds or not finite, or
// a robot was not controlled: a point robot that covered less than half of
// min(its start distance, v_max x seconds) towards its goal, a circle's RMS
// above 0.1 m (0.5 m with tt-obst's obstacle on the circle, which it leaves the
// circle for), or a path that entered an obstacle. Runs shorter than 30 s are
// too short to tell (the approach to a circle is not over): their scores are
// printed (circles: RMS over the second half) but only commands and clearance
// are checked ("control_checked": false).
//
// --hog: one busy process per core (same priority) for the whole run.
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <map>
#include <memory>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "app/periodic_pool.hpp"
#include "app/setup.hpp"
#include "config/config.hpp"
#include "sim/closed_loop.hpp"
#include "sim/sim_setup.hpp"

using namespace nmpc;

namespace {

constexpr double kPeriod_s = 0.2;
constexpr double kTrackFrom_s = 20.0;  // circles: RMS from here on
constexpr double kCheckFrom_s = 30.0;  // shorter runs: scores reported, control not checked
const char* const kScenarios[] = {"ps-map", "ps-mocap", "ps-dgps", "ps-obst", "tt-map", "tt-mocap", "tt-dgps", "tt-obst"};

// Scenario k mod 8, its r-th variant (r = k / 8), at dt = 0.2 s, as a robot runs it.
config::Config robot_config(const std::string& dir, int k, const std::string& linear_solver) {
  const std::string id = kScenarios[k % 8];
  config::Config c = config::load_file(dir + "/" + id + ".json");
  const int r = k / 8;
  c.dt_s = kPeriod_s;
  c.robot.clock = "realtime";
  c.linear_solver = linear_solver;
  c.sim.noise_xy_m = 0.002;
  c.sim.noise_theta_rad = 0.002;
  c.sim.seed = static_cast<unsigned>(k + 1);
  if (c.task.type == config::TaskConfig::Type::Point) {
    c.sim.start[0] += 0.2 * r;
    c.sim.start[1] -= 0.15 * r;
    c.sim.start[2] += 0.4 * r;
    c.task.goal[0] -= 0.15 * r;
    c.task.goal[1] += 0.2 * r;
    c.task.goal[2] += 0.3 * r;
  } else {
    c.sim.start[0] += 0.2 * r;
    c.sim.start[1] -= 0.1 * r;
    c.sim.start[2] += 0.5 * r;
    c.task.radius_m += 0.1 * r;
  }
  for (const config::ObstacleConfig& o : c.obstacles) {  // the variants keep start and goal clear
    const double ds = std::hypot(c.sim.start[0] - o.x, c.sim.start[1] - o.y) - o.r;
    const double dg = c.task.type == config::TaskConfig::Type::Point
                          ? std::hypot(c.task.goal[0] - o.x, c.task.goal[1] - o.y) - o.r
                          : 1.0;
    if (ds < 0.2 || dg < 0.2) throw std::runtime_error(id + " variant " + std::to_string(r) + " starts or ends at an obstacle");
  }
  return c;
}

struct Robot {
  config::Config cfg;
  std::unique_ptr<MpcController> mpc;
  std::unique_ptr<sim::Plant> plant;
  std::unique_ptr<sim::ClosedLoop> loop;
};

double quantile(std::vector<double> v, double p) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<std::size_t>(p * v.size()))];
}

struct Usage {
  double cpu_s;
  long minor_faults;
};
Usage usage() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return {u.ru_utime.tv_sec + u.ru_stime.tv_sec + 1e-6 * (u.ru_utime.tv_usec + u.ru_stime.tv_usec), u.ru_minflt};
}

// Per scenario: robots, and the worst of their scores.
struct ControlScore {
  int robots = 0;
  bool point = false;
  double worst_start_m = 0, worst_final_m = 0;  // points: distance to goal
  double worst_rms_m = 0;                                        // circles
  double least_clearance_m = INFINITY;                           // with obstacles
  std::vector<double> solve_ms;                                  // its robots' warm solves
};

// Runs one case; returns false if a robot was not controlled (after printing the line).
bool run_case(const std::string& dir, int robots, int workers, const std::string& ls, double seconds, bool hog) {
  std::vector<Robot> fleet(robots);
  const long rounds = std::lround(seconds / kPeriod_s);
  for (int k = 0; k < robots; ++k) {
    Robot& r = fleet[k];
    r.cfg = robot_config(dir, k, ls);
    r.mpc = make_controller(r.cfg);
    r.plant = std::make_unique<sim::Plant>(sim::plant_settings(r.cfg.sim), r.cfg.sim.start[0], r.cfg.sim.start[1],
                                           r.cfg.sim.start[2]);
    r.loop = std::make_unique<sim::ClosedLoop>(*r.mpc, *r.plant, static_cast<int>(rounds));
  }

  PeriodicPool pool(robots, workers, std::chrono::duration_cast<PeriodicPool::Clock::duration>(
                                         std::chrono::duration<double>(kPeriod_s)));
  const Usage use0 = usage();
  const auto wall0 = PeriodicPool::Clock::now();
  std::vector<PeriodicPool::Tick> ticks;
  ticks = pool.run(rounds, [&](int k, long n) {
    try {
      fleet[k].loop->step();
    } catch (const std::exception& e) {
      throw std::runtime_error("robot " + std::to_string(k) + " (" + kScenarios[k % 8] + "), tick " +
                               std::to_string(n) + ": the controller threw: " + e.what());
    }
  });
  const double wall = std::chrono::duration<double>(PeriodicPool::Clock::now() - wall0).count();
  const Usage use1 = usage();
  const double cpu = use1.cpu_s - use0.cpu_s;

  std::vector<double> latency, delay, exec, solve;  // warm ticks
  double cold_max = 0;
  int over_period = 0, fallbacks = 0, iters_max = 0;
  for (const PeriodicPool::Tick& t : ticks) {
    const double ms = 1e3 * std::chrono::duration<double>(t.finish - t.release).count();
    if (t.round == 0) {
      cold_max = std::max(cold_max, ms);
      continue;
    }
    latency.push_back(ms);
    delay.push_back(1e3 * std::chrono::duration<double>(t.start - t.release).count());
    exec.push_back(1e3 * std::chrono::duration<double>(t.finish - t.start).count());
    if (ms > 1e3 * kPeriod_s) ++over_period;
  }
  bool ok = true;
  const bool check = seconds >= kCheckFrom_s;
  std::map<std::string, ControlScore> control;
  for (int k = 0; k < robots; ++k) {
    Robot& r = fleet[k];
    const sim::RunLog log = r.loop->finish();
    if (!log.commands_in_bounds) {
      std::fprintf(stderr, "nmpc-multi: robot %d (%s): a command out of bounds or not finite\n", k, kScenarios[k % 8]);
      ok = false;
    }
    for (std::size_t i = 1; i < log.ticks.size(); ++i) {
      const TickResult& res = log.ticks[i].result;
      if (res.status == TickStatus::Holding) continue;
      solve.push_back(1e3 * res.solve.time_s);
      control[kScenarios[k % 8]].solve_ms.push_back(1e3 * res.solve.time_s);
      iters_max = std::max(iters_max, res.solve.iterations);
    }
    fallbacks += sim::score_timing(log).fallbacks;
    ControlScore& s = control[kScenarios[k % 8]];
    ++s.robots;
    s.least_clearance_m = std::min(s.least_clearance_m, log.min_clearance_m);
    if (!(log.min_clearance_m >= 0.0)) {
      std::fprintf(stderr, "nmpc-multi: robot %d (%s): its path entered an obstacle by %.4f m\n", k,
                   kScenarios[k % 8], -log.min_clearance_m);
      ok = false;
    }
    if (r.cfg.task.type == config::TaskConfig::Type::Point) {
      s.point = true;
      const auto& g = r.cfg.task.goal;
      const double d0 = std::hypot(r.cfg.sim.start[0] - g[0], r.cfg.sim.start[1] - g[1]);
      const double d1 = std::hypot(log.final_state.x - g[0], log.final_state.y - g[1]);
      s.worst_start_m = std::max(s.worst_start_m, d0);
      s.worst_final_m = std::max(s.worst_final_m, d1);
      const double reachable = std::min(d0, r.cfg.v_mps[1] * seconds);
      if (check && !(d0 - d1 >= 0.5 * reachable)) {
        std::fprintf(stderr, "nmpc-multi: robot %d (%s): %.3f m from its goal after %.0f s (started %.3f m away)\n",
                     k, kScenarios[k % 8], d1, seconds, d0);
        ok = false;
      }
    } else {
      const double from_s = std::min(kTrackFrom_s, 0.5 * seconds);  // a short run: its second half
      const sim::TrackScore t = sim::score_tracking(log, r.mpc->reference(), from_s);
      const double rms = std::hypot(t.rms_x, t.rms_y);
      s.worst_rms_m = std::max(s.worst_rms_m, rms);
      if (check && !(t.samples > 0 && rms <= (r.cfg.obstacles.empty() ? 0.1 : 0.5))) {
        std::fprintf(stderr, "nmpc-multi: robot %d (%s): tracking position RMS %.3f m from %.0f s on (%d samples)\n", k,
                     kScenarios[k % 8], rms, from_s, t.samples);
        ok = false;
      }
    }
  }

  auto ms = [](double x) { return std::round(1e3 * x) / 1e3; };  // 1 us is enough
  nlohmann::ordered_json scenarios;
  for (const auto& [id, s] : control) {
    nlohmann::ordered_json j = {{"robots", s.robots}};
    if (s.point) {
      j["start_m"] = ms(s.worst_start_m);
      j["final_m"] = std::round(1e4 * s.worst_final_m) / 1e4;
    } else {
      j["rms_m"] = std::round(1e4 * s.worst_rms_m) / 1e4;
    }
    if (std::isfinite(s.least_clearance_m)) j["clearance_m"] = std::round(1e4 * s.least_clearance_m) / 1e4;
    j["solve_median_ms"] = ms(quantile(s.solve_ms, 0.5));
    scenarios[id] = j;
  }
  const unsigned cores = std::max(1u, std::thread::hardware_concurrency());
  const nlohmann::ordered_json line = {
      {"case", "multi-K" + std::to_string(robots)},
      {"robots", robots},
      {"workers", workers},
      {"linear_solver", ls},
      {"hog", hog},
      {"period_s", kPeriod_s},
      {"dt_s", kPeriod_s},  // every scenario at the period (see the top of this file)
      {"seconds", seconds},
      {"ticks", ticks.size()},
      {"warm_ticks", latency.size()},
      {"latency_median_ms", ms(quantile(latency, 0.5))},
      {"latency_p90_ms", ms(quantile(latency, 0.9))},
      {"latency_p99_ms", ms(quantile(latency, 0.99))},
      {"latency_max_ms", ms(quantile(latency, 1.0))},
      {"cold_latency_max_ms", ms(cold_max)},
      {"over_period", over_period},
      {"start_delay_median_ms", ms(quantile(delay, 0.5))},
      {"start_delay_p99_ms", ms(quantile(delay, 0.99))},
      {"exec_median_ms", ms(quantile(exec, 0.5))},
      {"exec_p99_ms", ms(quantile(exec, 0.99))},
      {"solve_median_ms", ms(quantile(solve, 0.5))},
      {"solve_p99_ms", ms(quantile(solve, 0.99))},
      {"solve_max_ms", ms(quantile(solve, 1.0))},
      {"iters_max", iters_max},
      {"fallbacks", fallbacks},
      {"cpu_util", ms(cpu / (wall * cores))},
      {"minor_faults_per_tick",
       std::round(10.0 * static_cast<double>(use1.minor_faults - use0.minor_faults) / std::max<std::size_t>(1, ticks.size())) / 10},
      {"wall_s", std::round(10 * wall) / 10},
      {"control_checked", check},
      {"scenarios", scenarios}};
  std::printf("%s\n", line.dump().c_str());
  std::fflush(stdout);
  return ok;
}

std::vector<int> parse_list(const std::string& s) {
  std::vector<int> out;
  std::size_t pos = 0;
  while (pos <= s.size()) {
    const std::size_t comma = std::min(s.find(',', pos), s.size());
    const int k = std::atoi(s.substr(pos, comma - pos).c_str());
    if (k < 1) throw std::invalid_argument("--robots: positive integers separated by commas");
    out.push_back(k);
    pos = comma + 1;
  }
  return out;
}

// One busy child process per core, killed when this goes out of scope.
struct Hog {
  std::vector<pid_t> pids;
  explicit Hog(unsigned n) {
    for (unsigned i = 0; i < n; ++i) {
      const pid_t p = fork();
      if (p == 0) {
        for (volatile unsigned long x = 0;; x = x + 1) {
        }
      }
      if (p > 0) pids.push_back(p);
    }
  }
  ~Hog() {
    for (pid_t p : pids) kill(p, SIGKILL);
    for (pid_t p : pids) waitpid(p, nullptr, 0);
  }
};

}  // namespace

int main(int argc, char** argv) {
  std::string dir = std::string(NMPC_SOURCE_DIR) + "/config/scenarios";
  std::vector<int> robots = {1, 8, 20};
  double seconds = 60.0;
  int workers = static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  std::vector<std::string> solvers = {"nmpc", "mumps"};
  bool hog = false;
  try {
    for (int i = 1; i < argc; ++i) {
      const bool has_value = i + 1 < argc;
      if (!std::strcmp(argv[i], "--robots") && has_value) {
        robots = parse_list(argv[++i]);
      } else if (!std::strcmp(argv[i], "--seconds") && has_value && std::atof(argv[i + 1]) >= 2 * kPeriod_s) {
        seconds = std::atof(argv[++i]);
      } else if (!std::strcmp(argv[i], "--workers") && has_value && std::atoi(argv[i + 1]) >= 1) {
        workers = std::atoi(argv[++i]);
      } else if (!std::strcmp(argv[i], "--scenarios") && has_value) {
        dir = argv[++i];
      } else if (!std::strcmp(argv[i], "--hog")) {
        hog = true;
      } else if (!std::strcmp(argv[i], "--linear-solver") && has_value &&
                 (!std::strcmp(argv[i + 1], "mumps") || !std::strcmp(argv[i + 1], "nmpc") ||
                  !std::strcmp(argv[i + 1], "both"))) {
        const std::string v = argv[++i];
        solvers = v == "both" ? std::vector<std::string>{"nmpc", "mumps"} : std::vector<std::string>{v};
      } else {
        throw std::invalid_argument(std::string("bad argument '") + argv[i] + "'");
      }
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr,
                 "nmpc-multi: %s\nusage: nmpc-multi [--robots 1,8,20] [--seconds S] [--workers W] "
                 "[--linear-solver nmpc|mumps|both] [--scenarios DIR] [--hog]\n",
                 e.what());
    return 2;
  }
  bool ok = true;
  try {
    const std::unique_ptr<Hog> hogs = hog ? std::make_unique<Hog>(std::max(1u, std::thread::hardware_concurrency())) : nullptr;
    for (int k : robots)
      for (const std::string& ls : solvers) ok = run_case(dir, k, workers, ls, seconds, hog) && ok;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "nmpc-multi: %s\n", e.what());
    return 1;
  }
  if (!ok) {
    std::fprintf(stderr, "nmpc-multi: some robot was not controlled (see above)\n");
    return 1;
  }
  return 0;
}
