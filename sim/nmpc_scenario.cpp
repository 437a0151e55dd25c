// nmpc-scenario: runs one scenario config closed-loop in this process
// (controller + simulated plant in lockstep, no sockets) and writes
//   OUT/ticks.csv     one row per tick
//   OUT/summary.json  the SCENARIOS.md scores
//
//   nmpc-scenario CONFIG.json --out DIR [--plant perfect|mobilesim] [--duration S]
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <string>
#include <filesystem>

#include "config/config.hpp"
#include "daemon/setup.hpp"
#include "sim/closed_loop.hpp"

using namespace nmpc;

namespace {
int usage() {
  std::fprintf(stderr, "usage: nmpc-scenario CONFIG.json --out DIR [--plant perfect|mobilesim] [--duration S]\n");
  return 2;
}
}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) return usage();
  std::string cfg_path = argv[1], out, plant_name;
  double duration = 0.0;
  for (int i = 2; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--out") && i + 1 < argc) out = argv[++i];
    else if (!std::strcmp(argv[i], "--plant") && i + 1 < argc) plant_name = argv[++i];
    else if (!std::strcmp(argv[i], "--duration") && i + 1 < argc) duration = std::atof(argv[++i]);
    else return usage();
  }
  if (out.empty()) return usage();
  try {
    config::Config c = config::load_file(cfg_path);
    if (!plant_name.empty()) {
      if (plant_name != "perfect" && plant_name != "mobilesim") return usage();
      c.sim.plant = plant_name;
    }
    if (duration > 0) c.sim.duration_s = duration;
    auto mpc = make_controller(c);
    sim::Plant plant(plant_settings(c.sim), c.sim.start[0], c.sim.start[1], c.sim.start[2]);
    const sim::RunLog log = sim::run_closed_loop(*mpc, plant, scoring_duration_s(c));
    std::filesystem::create_directories(out);

    std::ofstream csv(out + "/ticks.csv");
    csv << "t,x,y,theta,v,omega,meas_x,meas_y,meas_theta,ref_x,ref_y,ref_theta,ref_v,ref_omega,"
           "err_x,err_y,err_theta,cmd_v,cmd_omega,status,iterations,solve_ms,clearance_m\n";
    char buf[1024];
    for (const sim::TickRow& r : log.ticks) {
      const TickResult& k = r.result;
      std::snprintf(buf, sizeof buf,
                    "%.4f,%.9f,%.9f,%.9f,%.6f,%.6f,%.9f,%.9f,%.9f,%.9f,%.9f,%.9f,%.6f,%.6f,%.9g,%.9g,"
                    "%.9g,%.6f,%.6f,%s,%d,%.4f,%.6f\n",
                    r.truth.t, r.truth.x, r.truth.y, r.truth.theta, r.truth.v, r.truth.omega,
                    r.measured.x, r.measured.y, r.measured.theta, k.reference.x, k.reference.y,
                    k.reference.theta, k.reference.v, k.reference.omega, k.error[0], k.error[1],
                    k.error[2], k.command.v, k.command.omega, to_string(k.status),
                    k.solve.iterations, 1e3 * k.solve.time_s,
                    std::isfinite(k.min_clearance_m) ? k.min_clearance_m : -1.0);
      csv << buf;
    }

    const sim::TimingScore t = sim::score_timing(log);
    std::ofstream js(out + "/summary.json");
    js << "{\n  \"config\": \"" << cfg_path << "\",\n  \"plant\": \"" << c.sim.plant << "\",\n";
    js << "  \"duration_s\": " << scoring_duration_s(c) << ",\n";
    if (c.task.type == config::TaskConfig::Type::Point) {
      const auto s = sim::score_point(log, c.task.goal[0], c.task.goal[1], c.task.goal[2]);
      std::snprintf(buf, sizeof buf, "  \"kind\": \"point\", \"err_x\": %.3g, \"err_y\": %.3g, \"err_theta\": %.3g,\n",
                    s.err_x, s.err_y, s.err_theta);
    } else {
      const auto ref = make_reference(c.task);
      const double lap = c.task.type == config::TaskConfig::Type::Circle ? 2 * kPi / std::fabs(c.task.w0_radps) : 0.0;
      const auto s = sim::score_tracking(log, *ref, lap);
      std::snprintf(buf, sizeof buf,
                    "  \"kind\": \"tracking\", \"rms_x\": %.3g, \"rms_y\": %.3g, \"rms_theta\": %.3g, "
                    "\"rms_v\": %.3g, \"rms_omega\": %.3g,\n",
                    s.rms_x, s.rms_y, s.rms_theta, s.rms_v, s.rms_omega);
    }
    js << buf;
    char clearance[32] = "null";  // no obstacles
    if (std::isfinite(log.min_clearance_m)) std::snprintf(clearance, sizeof clearance, "%.6g", log.min_clearance_m);
    std::snprintf(buf, sizeof buf,
                  "  \"min_clearance_m\": %s, \"commands_in_bounds\": %s, \"ticks\": %zu, \"fallbacks\": %d,\n"
                  "  \"median_ms\": %.3f, \"p99_ms\": %.3f, \"max_ms\": %.3f, \"iters_median\": %d, \"iters_max\": %d\n}\n",
                  clearance, log.commands_in_bounds ? "true" : "false", log.ticks.size(), t.fallbacks, t.median_ms,
                  t.p99_ms, t.max_ms, t.iters_median, t.iters_max);
    js << buf;
    std::printf("nmpc-scenario: %s -> %s/ticks.csv, %s/summary.json\n", cfg_path.c_str(), out.c_str(), out.c_str());
  } catch (const std::exception& e) {
    std::fprintf(stderr, "nmpc-scenario: %s\n", e.what());
    return 1;
  }
  return 0;
}
