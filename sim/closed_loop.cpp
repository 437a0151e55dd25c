#include "sim/closed_loop.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace nmpc::sim {

RunLog run_closed_loop(MpcController& mpc, Plant& plant, double duration_s) {
  RunLog log;
  const double dt = mpc.settings().ocp.dt_s;
  const int ticks = static_cast<int>(std::lround(duration_s / dt));
  log.ticks.reserve(ticks);
  auto clearance = [&](const PlantState& s) {
    double c = std::numeric_limits<double>::infinity();
    for (const Obstacle& o : mpc.obstacles()) c = std::min(c, std::hypot(s.x - o.x, s.y - o.y) - o.r);
    return c;
  };
  log.min_clearance_m = clearance(plant.truth());
  const auto& lo = mpc.settings().ocp.u_min;
  const auto& hi = mpc.settings().ocp.u_max;
  for (int i = 0; i < ticks; ++i) {
    TickRow row;
    row.truth = plant.truth();
    row.measured = plant.measured();
    const double pose[3] = {row.measured.x, row.measured.y, row.measured.theta};
    row.result = mpc.tick(row.measured.t, pose);
    const Command& c = row.result.command;
    if (!(c.v >= lo[0] && c.v <= hi[0] && c.omega >= lo[1] && c.omega <= hi[1]))
      log.commands_in_bounds = false;
    plant.command(c.v, c.omega);
    plant.advance(dt, [&](const PlantState& s) {
      log.min_clearance_m = std::min(log.min_clearance_m, clearance(s));
    });
    log.ticks.push_back(row);
  }
  log.final_state = plant.truth();
  return log;
}

PointScore score_point(const RunLog& log, double gx, double gy, double gtheta) {
  const PlantState& f = log.final_state;
  return {std::fabs(f.x - gx), std::fabs(f.y - gy), std::fabs(wrap_angle(f.theta - gtheta))};
}

TrackScore score_tracking(const RunLog& log, const Reference& ref, double from_s) {
  double s[5] = {0, 0, 0, 0, 0};
  int n = 0;
  const double t0 = log.ticks.empty() ? 0.0 : log.ticks.front().truth.t;
  for (const TickRow& row : log.ticks) {
    const double tau = row.truth.t - t0;
    if (tau < from_s - 1e-9) continue;
    const RefPoint r = ref.at(tau);
    const PlantState& p = row.truth;
    const double dx = r.x - p.x, dy = r.y - p.y;
    const double c = std::cos(p.theta), sn = std::sin(p.theta);
    const double e[5] = {c * dx + sn * dy, -sn * dx + c * dy, wrap_angle(r.theta - p.theta),
                         p.v - r.v, p.omega - r.omega};
    for (int i = 0; i < 5; ++i) s[i] += e[i] * e[i];
    ++n;
  }
  auto rms = [n](double v) { return n ? std::sqrt(v / n) : 0.0; };
  return {rms(s[0]), rms(s[1]), rms(s[2]), rms(s[3]), rms(s[4]), n};
}

TimingScore score_timing(const RunLog& log, int skip_first) {
  std::vector<double> ms;
  std::vector<int> it;
  double solve = 0, cb = 0, ls = 0;
  int fallbacks = 0;
  for (std::size_t i = 0; i < log.ticks.size(); ++i) {
    const TickResult& r = log.ticks[i].result;
    if (r.status == TickStatus::Fallback || r.status == TickStatus::Failed) ++fallbacks;
    if (static_cast<int>(i) < skip_first || r.status == TickStatus::Holding) continue;  // no solve
    ms.push_back(1e3 * r.solve.time_s);
    it.push_back(r.solve.iterations);
    solve += r.solve.time_s;
    cb += r.solve.callback_time_s;
    ls += r.solve.linear_solver_time_s;
  }
  TimingScore t{};
  t.fallbacks = fallbacks;
  if (ms.empty()) return t;
  std::sort(ms.begin(), ms.end());
  std::sort(it.begin(), it.end());
  auto q = [&](double p) { return ms[std::min(ms.size() - 1, static_cast<std::size_t>(p * ms.size()))]; };
  t.median_ms = q(0.5);
  t.p90_ms = q(0.9);
  t.p99_ms = q(0.99);
  t.max_ms = ms.back();
  t.iters_median = it[it.size() / 2];
  t.iters_max = it.back();
  t.callback_share = solve > 0 ? cb / solve : 0.0;
  t.linear_solver_share = solve > 0 ? ls / solve : 0.0;
  return t;
}

}  // namespace nmpc::sim
