#include "solver/reference.hpp"

#include "solver/csv_rows.hpp"

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <stdexcept>

namespace nmpc {

std::string GoalReference::describe() const {
  char buf[160];
  if (tolerance_.active())
    std::snprintf(buf, sizeof buf, "point goal (%.4f, %.4f, %.4f), tolerance %.4g m / %.4g rad", goal_.x, goal_.y,
                  goal_.theta, tolerance_.xy_m, tolerance_.theta_rad);
  else
    std::snprintf(buf, sizeof buf, "point goal (%.4f, %.4f, %.4f)", goal_.x, goal_.y, goal_.theta);
  return buf;
}

std::string CircleReference::describe() const {
  char buf[160];
  std::snprintf(buf, sizeof buf, "circle centre (%.4f, %.4f) radius %.3f w0 %.4f", cx_, cy_, r_,
                w0_);
  return buf;
}

TrajectoryReference::TrajectoryReference(std::vector<Sample> samples)
    : samples_(std::move(samples)) {
  if (samples_.empty()) throw std::invalid_argument("trajectory has no samples");
  for (std::size_t i = 0; i < samples_.size(); ++i) {
    const Sample& s = samples_[i];
    for (double f : {s.t, s.x, s.y, s.theta, s.v, s.omega})
      if (!std::isfinite(f))
        throw std::invalid_argument("trajectory sample " + std::to_string(i) + " is not finite");
    if (i > 0 && !(s.t > samples_[i - 1].t))
      throw std::invalid_argument("trajectory time not strictly increasing at sample " +
                                  std::to_string(i));
  }
  for (std::size_t i = 1; i < samples_.size(); ++i)
    samples_[i].theta += unwrap_offset(samples_[i].theta, samples_[i - 1].theta);
}

RefPoint TrajectoryReference::at(double t) const {
  const Sample& first = samples_.front();
  const Sample& last = samples_.back();
  if (t <= first.t) return {first.x, first.y, first.theta, first.v, first.omega};
  if (t >= last.t) return {last.x, last.y, last.theta, 0.0, 0.0};
  // Binary search for the interval [a, b] containing t.
  std::size_t lo = 0, hi = samples_.size() - 1;
  while (hi - lo > 1) {
    const std::size_t mid = (lo + hi) / 2;
    (samples_[mid].t <= t ? lo : hi) = mid;
  }
  const Sample& a = samples_[lo];
  const Sample& b = samples_[hi];
  const double s = (t - a.t) / (b.t - a.t);
  auto lerp = [s](double p, double q) { return p + s * (q - p); };
  return {lerp(a.x, b.x), lerp(a.y, b.y), lerp(a.theta, b.theta), lerp(a.v, b.v),
          lerp(a.omega, b.omega)};
}

std::string TrajectoryReference::describe() const {
  char buf[160];
  std::snprintf(buf, sizeof buf, "trajectory of %zu samples over %.2f s", samples_.size(),
                samples_.back().t - samples_.front().t);
  return buf;
}

PathReference::PathReference(PathTask task, GoalTolerance tolerance) : task_(std::move(task)), tolerance_(tolerance) {
  if (!task_.path) throw std::invalid_argument("path task without a path");
  if (!(task_.speed > 0.0) || !std::isfinite(task_.speed)) throw std::invalid_argument("path task speed must be > 0");
  if (task_.path->closed()) tolerance_ = {};  // a loop has no end to reach
}

RefPoint PathReference::at_progress(double s) const {
  const Path::Pose q = task_.path->pose(s);
  const double sign = task_.reverse ? -1.0 : 1.0;
  return {q.x, q.y, q.theta + (task_.reverse ? kPi : 0.0), sign * task_.speed, q.kappa * task_.speed};
}

RefPoint PathReference::at(double t) const {
  const Path& p = *task_.path;
  const double s = task_.speed * std::max(0.0, t);
  if (!p.closed() && s >= p.length()) {
    RefPoint r = at_progress(p.length());
    r.v = r.omega = 0.0;
    return r;
  }
  return at_progress(s);
}

std::string PathReference::describe() const {
  char buf[200];
  std::snprintf(buf, sizeof buf, "%s path of %zu points, %.3f m long, speed %.3f m/s%s", task_.path->closed() ? "closed" : "open",
                task_.path->points().size(), task_.path->length(), task_.speed, task_.reverse ? ", reverse" : "");
  return buf;
}

std::vector<TrajectoryReference::Sample> path_as_trajectory(const PathTask& task, double dt_s, double laps) {
  const PathReference ref(task);
  const double T = task.path->length() * (task.path->closed() ? laps : 1.0) / task.speed;
  std::vector<TrajectoryReference::Sample> out;
  for (int i = 0; i * dt_s <= T + 1e-9; ++i) {
    const RefPoint r = ref.at(i * dt_s);
    out.push_back({i * dt_s, r.x, r.y, r.theta, r.v, r.omega});
  }
  return out;  // TrajectoryReference unwraps the heading
}

std::vector<TrajectoryReference::Sample> read_trajectory_csv(const std::string& path) {
  std::vector<TrajectoryReference::Sample> out;
  for_each_csv_row(path, "t,x,y,theta,v,omega", [&](const std::vector<double>& f, const std::string&) {
    out.push_back({f[0], f[1], f[2], f[3], f[4], f[5]});
  });
  return out;
}

}  // namespace nmpc
