// nmpc-crowd: the crowd benchmark (docs/crowd.md). Every scene x plant over
// many seeds, lockstep (sim/closed_loop), the real controller built from the
// shipped template (config/seekur-jr.json) with real Ipopt solves, walkers
// that do not avoid the robot, fed every tick by the tracker model
// (sim/crowd.hpp). Scored on the plant's true poses. One JSON line per
// scene/plant on stdout; progress on stderr.
//
//   nmpc-crowd [--seeds N] [--first-seed S] [--scene NAME[,NAME...]] [--plant perfect|lagged|both]
//              [--config TEMPLATE.json] [--jobs J] [--unchecked] [--trace FILE.csv]
//              [--silence HOLD_S [--silence-within M] [--silence-braking]] [--bridge-hold S]
//
// --silence: nmpcd falls silent at the first tick the robot moves with a
// walker within M (1.5) of contact; the bridge holds the last command HOLD_S
// and then sends zero (sim::CrowdSilence); --silence-braking: at the first
// such tick that sends the brake. --bridge-hold: the template's
// robot.bridge_hold_s (the check certifies every command held that long).
// By default every command goes through the one check of every outgoing
// command as nmpcd sends it (sim::ClosedLoop::check_commands); --unchecked:
// the controller's own command (what the controller alone does).
#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <mutex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "config/config.hpp"
#include "sim/crowd_scenes.hpp"

using namespace nmpc;

namespace {

int usage(int rc) {
  std::fputs(
      "usage: nmpc-crowd [--seeds N] [--first-seed S] [--scene NAME[,NAME...]] [--plant perfect|lagged|both]\n"
      "                  [--config TEMPLATE.json] [--jobs J] [--unchecked] [--trace FILE.csv]\n"
      "                  [--silence HOLD_S [--silence-within M] [--silence-braking]] [--bridge-hold S]\n"
      "scenes: walker circle corridor overtake stepout (default: all); --seeds default 50; --plant default both\n",
      stderr);
  return rc;
}

double median(std::vector<double> v) {
  if (v.empty()) return NAN;
  std::sort(v.begin(), v.end());
  const std::size_t n = v.size();
  return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

std::string num(double v, const char* f = "%.3g") {
  if (!std::isfinite(v)) return "null";
  char b[64];
  std::snprintf(b, sizeof b, f, v);
  return b;
}

}  // namespace

int main(int argc, char** argv) {
  int seeds = 50, jobs = 1;
  bool checked = true;
  unsigned first = 1;
  std::vector<std::string> scenes = sim::crowd_scene_names();
  std::vector<std::string> plants{"perfect", "lagged"};
  std::string templ_path = std::string(NMPC_SOURCE_DIR) + "/config/seekur-jr.json";
  std::string trace_path;
  sim::CrowdSilence silence;
  bool silenced = false;
  double bridge_hold_s = -1.0;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--help" || a == "-h") return usage(0);
    if (a == "--silence-braking") {
      silence.braking = true;
      continue;
    }
    if (a == "--unchecked") {
      checked = false;
      continue;
    }
    if (i + 1 >= argc) {
      std::fprintf(stderr, "nmpc-crowd: unknown or incomplete argument '%s'\n", a.c_str());
      return usage(2);
    }
    const std::string v = argv[++i];
    if (a == "--seeds") seeds = std::atoi(v.c_str());
    else if (a == "--first-seed") first = static_cast<unsigned>(std::atol(v.c_str()));
    else if (a == "--jobs") jobs = std::max(1, std::atoi(v.c_str()));
    else if (a == "--config") templ_path = v;
    else if (a == "--trace") trace_path = v;
    else if (a == "--silence") silence.hold_s = std::atof(v.c_str()), silenced = true;
    else if (a == "--silence-within") silence.within_m = std::atof(v.c_str());
    else if (a == "--bridge-hold") bridge_hold_s = std::atof(v.c_str());
    else if (a == "--plant") {
      if (v == "both") plants = {"perfect", "lagged"};
      else if (v == "perfect" || v == "lagged") plants = {v};
      else return usage(2);
    } else if (a == "--scene") {
      scenes.clear();
      std::stringstream ss(v);
      for (std::string s; std::getline(ss, s, ',');) {
        if (std::find(sim::crowd_scene_names().begin(), sim::crowd_scene_names().end(), s) ==
            sim::crowd_scene_names().end()) {
          std::fprintf(stderr, "nmpc-crowd: unknown scene '%s'\n", s.c_str());
          return usage(2);
        }
        scenes.push_back(s);
      }
    } else {
      std::fprintf(stderr, "nmpc-crowd: unknown or incomplete argument '%s'\n", a.c_str());
      return usage(2);
    }
  }
  if (seeds < 1) return usage(2);
  std::FILE* trace = nullptr;
  if (!trace_path.empty()) {
    if (seeds != 1 || scenes.size() != 1 || plants.size() != 1) {
      std::fprintf(stderr, "nmpc-crowd: --trace needs one run: --seeds 1, one --scene and one --plant\n");
      return usage(2);
    }
    trace = std::fopen(trace_path.c_str(), "w");
    if (!trace) {
      std::fprintf(stderr, "nmpc-crowd: --trace %s: cannot open for writing\n", trace_path.c_str());
      return 1;
    }
  }
  config::Config templ;
  try {
    templ = config::load_file(templ_path);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "nmpc-crowd: %s\n", e.what());
    return 1;
  }
  if (bridge_hold_s >= 0.0) templ.robot.bridge_hold_s = bridge_hold_s;
  std::mutex io;
  for (const std::string& scene : scenes) {
    for (const std::string& plant : plants) {
      const auto t0 = std::chrono::steady_clock::now();
      // The empty world: the same route and static obstacles, no walkers.
      const sim::CrowdResult empty = sim::run_crowd(templ, sim::make_crowd_scene(scene, first), plant, first, false, checked);
      std::vector<sim::CrowdResult> res(seeds);
      std::atomic<int> next{0}, done{0};
      auto work = [&] {
        for (int k; (k = next++) < seeds;) {
          const unsigned seed = first + static_cast<unsigned>(k);
          res[k] = sim::run_crowd(templ, sim::make_crowd_scene(scene, seed), plant, seed, true, checked, trace,
                                 silenced ? &silence : nullptr);
          const sim::CrowdResult& r = res[k];
          std::lock_guard<std::mutex> l(io);
          std::fprintf(stderr, "[%s/%s %d/%d] seed %u: contacts %d (moving %d), deepest %.3f m, closing %.2f s, %s %.1f s\n",
                       scene.c_str(), plant.c_str(), ++done, seeds, seed, r.contacts, r.moving_entries, r.deepest_m,
                       r.closing_s, r.reached ? "goal at" : "NO GOAL by", r.reached ? r.time_to_goal_s : r.duration_s);
        }
      };
      std::vector<std::thread> pool;
      for (int j = 0; j < std::min(jobs, seeds); ++j) pool.emplace_back(work);
      for (auto& t : pool) t.join();

      int contact = 0, moving_entry = 0, moving_sample = 0, closing = 0, reached = 0, failed = 0;
      long yields = 0, evades = 0, refused = 0;
      double deepest = 0, vmax = 0, closing_max = 0, min_static = INFINITY;
      std::vector<double> ttg, still, stepv;
      for (const sim::CrowdResult& r : res) {
        contact += r.contacts > 0;
        moving_entry += r.moving_entries > 0;
        moving_sample += r.moving_contact_s > 0;
        closing += r.closing_s > 0;
        reached += r.reached;
        failed += r.failed_ticks;
        yields += r.yield_ticks;
        evades += r.evade_ticks;
        refused += r.refused_ticks;
        deepest = std::max(deepest, r.deepest_m);
        vmax = std::max(vmax, r.max_contact_speed);
        closing_max = std::max(closing_max, r.closing_s);
        min_static = std::min(min_static, r.min_static_clearance_m);
        if (r.reached) ttg.push_back(r.time_to_goal_s);
        still.push_back(r.still_s);
        if (r.stepout_speed >= 0) stepv.push_back(r.stepout_speed);
      }
      const double ttg_med = median(ttg);
      const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      std::string line = "{\"scene\": \"" + scene + "\", \"plant\": \"" + plant + "\", \"checked\": " +
                         (checked ? "true" : "false") + ", \"runs\": " +
                         std::to_string(seeds) + ", \"first_seed\": " + std::to_string(first) +
                         ", \"contact_runs\": " + std::to_string(contact) + ", \"deepest_m\": " + num(deepest) +
                         ", \"moving_contact_start_runs\": " + std::to_string(moving_entry) +
                         ", \"moving_contact_any_runs\": " + std::to_string(moving_sample) +
                         ", \"max_contact_speed_mps\": " + num(vmax) + ", \"closing_inside_runs\": " +
                         std::to_string(closing) + ", \"closing_inside_max_s\": " + num(closing_max) +
                         ", \"success_runs\": " + std::to_string(seeds - contact) +
                         ", \"reached_runs\": " + std::to_string(reached) + ", \"time_to_goal_median_s\": " +
                         num(ttg_med) + ", \"empty_time_to_goal_s\": " +
                         num(empty.reached ? empty.time_to_goal_s : NAN) + ", \"time_ratio\": " +
                         num(empty.reached ? ttg_med / empty.time_to_goal_s : NAN) +
                         ", \"still_median_s\": " + num(median(still)) + ", \"still_max_s\": " +
                         num(still.empty() ? NAN : *std::max_element(still.begin(), still.end())) +
                         ", \"failed_ticks\": " + std::to_string(failed) + ", \"yield_ticks\": " +
                         std::to_string(yields) + ", \"evade_ticks\": " + std::to_string(evades) +
                         ", \"refused_ticks\": " + std::to_string(refused) + ", \"min_static_clearance_m\": " +
                         num(min_static) +
                         (stepv.empty() ? std::string()
                                        : ", \"stepout_speed_median_mps\": " + num(median(stepv)) +
                                              ", \"stepout_speed_max_mps\": " +
                                              num(*std::max_element(stepv.begin(), stepv.end()))) +
                         ", \"wall_s\": " + num(wall, "%.1f") + "}";
      std::printf("%s\n", line.c_str());
      std::fflush(stdout);
    }
  }
  if (trace) std::fclose(trace);
  return 0;
}
