// Lockstep closed loop of a controller and a simulated plant, and the scores
// of ../shared/SCENARIOS.md ("How we score a run").
#pragma once

#include <vector>

#include "sim/plant.hpp"
#include "solver/mpc.hpp"

namespace nmpc::sim {

struct TickRow {
  PlantState truth;     // plant state when the status was taken
  PlantState measured;  // what the controller saw
  TickResult result;
};

struct RunLog {
  std::vector<TickRow> ticks;
  PlantState final_state;
  double min_clearance_m;    // over every fine integration step of the true path
  bool commands_in_bounds = true;
};

// Runs `duration_s` of robot time: every dt_s a status is taken, the controller
// ticks and its command is applied at once (lockstep).
RunLog run_closed_loop(MpcController& mpc, Plant& plant, double duration_s);

struct PointScore {
  double err_x, err_y, err_theta;  // |final pose - goal|, theta wrapped
};
PointScore score_point(const RunLog& log, double gx, double gy, double gtheta);

struct TrackScore {
  double rms_x, rms_y, rms_theta, rms_v, rms_omega;  // robot-frame error, v - v_r, w - w_r
  int samples;
};
// RMS over the ticks with task time >= from_s (the second lap).
TrackScore score_tracking(const RunLog& log, const Reference& ref, double from_s);

struct TimingScore {
  double median_ms, p90_ms, p99_ms, max_ms;
  int iters_median, iters_max;
  double callback_share;  // time in our callbacks / solve time
  double linear_solver_share;  // time in the KKT solver / solve time (Ipopt's own timing)
  int fallbacks;          // ticks that were not solved or truncated
};
TimingScore score_timing(const RunLog& log, int skip_first = 1);

}  // namespace nmpc::sim
