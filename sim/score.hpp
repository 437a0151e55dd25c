// The scores of docs/scenarios.md ("How a run is scored"), in one place, for
// every run: the lockstep closed loop of the tests and benchmarks, and the files
// a run over TCP leaves behind (a bridge's true path, nmpcd's telemetry).
#pragma once

#include <nlohmann/json.hpp>

#include <optional>
#include <string>
#include <vector>

#include "config/config.hpp"
#include "solver/reference.hpp"

namespace nmpc::sim {

// The robot's true state at one status time.
struct PathSample {
  double t, x, y, theta, v, omega;
};
// One controller tick as nmpcd saw it (a telemetry row).
struct TickSample {
  double t = 0, cmd_v = 0, cmd_omega = 0;
  std::string status;  // TickStatus: "solved", "fallback", "holding", ...
  double solve_ms = 0, callback_ms = 0, linear_solver_ms = 0;
  int iterations = 0;
};

struct PointScore {
  double err_x, err_y, err_theta;  // |final pose - goal|, theta wrapped
};
struct TrackScore {
  double rms_x, rms_y, rms_theta, rms_v, rms_omega;  // robot-frame error, v - v_r, w - w_r
  int samples;
};
// Path following: the true path's distance to the task's path (contouring
// error), and for an open path the final pose against its end.
struct PathScore {
  double rms_contour_m, max_contour_m;
  double end_err_m, end_err_theta;  // open path (0 for a closed one)
  int samples;
};
struct TimingScore {
  double median_ms = 0, p90_ms = 0, p99_ms = 0, max_ms = 0;
  int iters_median = 0, iters_max = 0;
  double callback_share = 0;       // time in our callbacks / solve time
  double linear_solver_share = 0;  // time in the KKT solver / solve time (Ipopt's own timing)
  int fallbacks = 0;          // ticks that were not solved or truncated
  int holding_ticks = 0;      // ticks held at a goal (no solve: left out of the times)
};

// Robot time a scenario runs for: 120 s for a point, two laps of a circle, a
// trajectory's last time plus 10 s (config sim.duration_s overrides).
double scoring_duration_s(const config::Config& c);
// Task time from which tracking is scored: the second lap of a circle; the
// whole of a trajectory (it has no laps).
double tracking_from_s(const config::Config& c);

PointScore score_point(const PathSample& final_state, double gx, double gy, double gtheta);
// RMS over the samples with t - path.front().t >= from_s.
TrackScore score_tracking(const std::vector<PathSample>& path, const Reference& ref, double from_s);
// Compute times over the ticks after the first skip_first (the cold start) that solved.
TimingScore score_timing(const std::vector<TickSample>& ticks, int skip_first = 1);
// From task time from_s on (a closed path: its second lap).
PathScore score_path(const std::vector<PathSample>& path, const config::TaskConfig& task, double from_s);

// A whole run, scored as docs/scenarios.md says for its task.
struct RunScore {
  std::string kind;  // "point", "tracking" or "path"
  std::string plant;
  int ticks = 0;
  std::optional<PointScore> point;
  std::optional<TrackScore> tracking;
  std::optional<PathScore> path;
  std::optional<double> min_clearance_m;  // none without obstacles
  bool commands_in_bounds = true;
  TimingScore timing;
};
// out_of_bounds: commands the robot itself counted outside the limits.
RunScore score_run(const config::Config& c, const std::vector<PathSample>& path, const PathSample& final_state,
                   const std::vector<TickSample>& ticks, std::optional<double> min_clearance_m,
                   int out_of_bounds = 0);
nlohmann::json to_json(const RunScore& s);

// The files of a run over TCP (scripts/run_scenario.sh): DIR/config.json,
// DIR/truth.csv (the bridge's true path), DIR/telemetry.csv (nmpcd) and
// DIR/robot.json (the bridge's summary: final pose, clearance over its fine
// path, commands it counted out of bounds). Throws std::runtime_error naming the
// file and what is wrong with it.
RunScore score_run_dir(const std::string& dir);
// The reference at every path time (for plots): t, x, y, theta, v, omega.
std::vector<PathSample> sample_reference(const Reference& ref, const std::vector<PathSample>& path);

}  // namespace nmpc::sim
