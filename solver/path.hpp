// A geometric path for path following: a C^2 cubic spline, parameterised by
// (very nearly) arc length, with exact derivatives in its parameter.
//
// Construction, from the given points:
//  1. an interpolating cubic spline through the points in the chord-length
//     parameter (natural ends for an open path, periodic for a closed one);
//  2. that curve sampled at equal arc-length steps h (<= kMaxKnotSpacing),
//     and a second cubic spline of the same kind through those samples, with
//     the knots at the samples' arc lengths s_i = i h.
// The second spline is the path: its parameter s is the arc length of the
// first at the knots, and |dC/ds| stays within about 1e-4 of 1 between them
// (tests/test_path.cpp measures it). Everything downstream (the OCP's cost,
// its derivatives) uses the spline itself in s, so the derivatives are exact
// whatever |dC/ds| is; s only reads as "metres along the path".
//
// A closed path is periodic in s with period length(); an open one is
// evaluated on [0, length()] and continued by its end cubics outside.
#pragma once

#include <array>
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "solver/jet.hpp"

namespace nmpc {

// A path's limits (Path's, and the parser's through why_path_invalid): points
// closer than this count as repeated; a direction change larger than this at
// a point is a cusp (the robot would have to stop and reverse).
inline constexpr double kPathMinPointDistance = 1e-6;
inline constexpr double kPathCuspAngleRad = 150.0 * 3.14159265358979323846 / 180.0;

// Why `points` cannot make a path ("" when they can): header-only, for the
// config's task parser, which does not link the solver.
inline std::string why_path_invalid(const std::vector<std::array<double, 2>>& pts_in, bool closed) {
  constexpr double kMinPointDistance = kPathMinPointDistance, kCuspAngleRad = kPathCuspAngleRad;
  auto point_name = [](std::size_t i) { return "points[" + std::to_string(i) + "]"; };
  std::vector<std::array<double, 2>> pts = pts_in;
  for (std::size_t i = 0; i < pts.size(); ++i)
    if (!std::isfinite(pts[i][0]) || !std::isfinite(pts[i][1])) return point_name(i) + " is not finite";
  if (closed && pts.size() >= 2 && std::hypot(pts.back()[0] - pts[0][0], pts.back()[1] - pts[0][1]) < kMinPointDistance)
    pts.pop_back();
  const std::size_t need = closed ? 3 : 2;
  if (pts.size() < need)
    return "has " + std::to_string(pts.size()) + " distinct points; a" + (closed ? " closed" : "n open") +
           " path needs at least " + std::to_string(need);
  const std::size_t n = pts.size();
  const std::size_t segs = closed ? n : n - 1;
  for (std::size_t i = 0; i < segs; ++i) {
    const auto& a = pts[i];
    const auto& b = pts[(i + 1) % n];
    if (std::hypot(b[0] - a[0], b[1] - a[1]) < kMinPointDistance)
      return point_name((i + 1) % n) + " repeats " + point_name(i) + " (consecutive points must differ)";
  }
  for (std::size_t i = closed ? 0 : 1; i < (closed ? n : n - 1); ++i) {
    const auto& a = pts[(i + n - 1) % n];
    const auto& b = pts[i];
    const auto& c = pts[(i + 1) % n];
    const double ux = b[0] - a[0], uy = b[1] - a[1], vx = c[0] - b[0], vy = c[1] - b[1];
    const double turn = std::atan2(ux * vy - uy * vx, ux * vx + uy * vy);
    if (std::fabs(turn) > kCuspAngleRad) {
      char buf[200];
      std::snprintf(buf, sizeof buf,
                    " is a cusp: the path turns back by %.0f deg there (more than %.0f); split it into two tasks "
                    "(and drive the second with reverse if needed)",
                    std::fabs(turn) * 180.0 / 3.14159265358979323846, kCuspAngleRad * 180.0 / 3.14159265358979323846);
      return point_name(i) + buf;
    }
  }
  return "";
}

class Path {
 public:
  static constexpr double kMaxKnotSpacing = 0.05;  // m between the knots of the arc-length spline
  static constexpr double kMinPointDistance = kPathMinPointDistance;  // (above)
  static constexpr double kCuspAngleRad = kPathCuspAngleRad;

  // Throws std::invalid_argument naming the point ("points[3] ...") for fewer
  // than 2 points (3 when closed), a non-finite coordinate, a repeated point
  // or a cusp. A closed path's last point may repeat its first (it is dropped).
  Path(std::vector<std::array<double, 2>> points, bool closed);
  // The reason `points` cannot make a path ("" when they can).
  static std::string why_invalid(const std::vector<std::array<double, 2>>& points, bool closed) {
    return why_path_invalid(points, closed);
  }

  double length() const { return length_; }
  bool closed() const { return closed_; }
  const std::vector<std::array<double, 2>>& points() const { return points_; }
  // s of each of points() (nearly: the knots' arc length, see the top).
  const std::vector<double>& point_s() const { return point_s_; }

  // Position C(s) and its first two derivatives in s, for double or Jet s.
  template <class T>
  void eval(const T& s, T p[2], T d1[2], T d2[2]) const {
    const double sv = value_of(s);
    double shift = 0.0;  // a constant: the derivatives in s are unchanged
    if (closed_) shift = -length_ * std::floor(sv / length_);
    int i = static_cast<int>(std::floor((sv + shift) / h_));
    i = std::max(0, std::min(i, segments_ - 1));
    const T d = s + (shift - i * h_);
    for (int c = 0; c < 2; ++c) {
      const double* k = &coef_[(i * 2 + c) * 4];
      p[c] = k[0] + d * (k[1] + d * (k[2] + d * k[3]));
      d1[c] = k[1] + d * (2.0 * k[2] + d * (3.0 * k[3]));
      d2[c] = 2.0 * k[2] + d * (6.0 * k[3]);
    }
  }
  // Pose on the path at s: position, tangent heading (rad, atan2) and curvature (1/m).
  struct Pose {
    double x, y, theta, kappa;
  };
  Pose pose(double s) const;

  // The s of the point of the path nearest to (x, y); among points nearly as
  // near (within tie_m: the crossing of a figure-eight, a path passing twice)
  // the one whose tangent is closest to the heading theta.
  double nearest(double x, double y, double theta, double tie_m = 0.05) const;
  // The s of the nearest point within [s_lo, s_hi] (not wrapped: a closed
  // path's s may run past length()).
  double nearest_in(double x, double y, double s_lo, double s_hi) const;
  // Distance from (x, y) to the path (the nearest point's).
  double distance(double x, double y) const;

 private:
  double refine(double x, double y, double s, double s_lo, double s_hi) const;
  std::vector<std::array<double, 2>> points_;
  std::vector<double> point_s_;
  bool closed_ = false;
  double length_ = 0.0;
  double h_ = 0.0;  // knot spacing of the arc-length spline
  int segments_ = 0;
  std::vector<double> coef_;  // per segment, per coordinate: c0..c3 in (s - s_i)
};

// A path-following task: the path, the desired speed along it (m/s) and the
// direction (reverse: driven backwards, the robot facing against the tangent).
// speeds: the desired speed at each of path->points() (empty: speed
// everywhere), linear in s between them (a closed path's last back to its
// first); speed is then their largest (the nominal pace: an open path's
// pinned end, the blocked-path test, a cold start).
struct PathTask {
  std::shared_ptr<const Path> path;
  double speed = 0.3;
  bool reverse = false;
  std::vector<double> speeds;

  double speed_at(double s) const {
    if (speeds.empty()) return speed;
    const std::vector<double>& ps = path->point_s();
    const double L = path->length();
    s = path->closed() ? s - L * std::floor(s / L) : std::clamp(s, 0.0, L);
    const int n = static_cast<int>(ps.size());
    const int i = std::clamp(static_cast<int>(std::upper_bound(ps.begin(), ps.end(), s) - ps.begin()) - 1, 0, n - 1);
    if (i + 1 >= n && !path->closed()) return speeds[n - 1];
    const double s1 = i + 1 < n ? ps[i + 1] : L, v1 = i + 1 < n ? speeds[i + 1] : speeds[0];
    return speeds[i] + (s - ps[i]) / (s1 - ps[i]) * (v1 - speeds[i]);
  }
};

// The task from the config's points (a closed path's repeated last point, and
// its speed, dropped as the Path drops it). Throws std::invalid_argument.
inline PathTask make_path_task(const std::vector<std::array<double, 2>>& points, bool closed, double speed,
                               bool reverse, std::vector<double> speeds) {
  PathTask t{std::make_shared<Path>(points, closed), speed, reverse, std::move(speeds)};
  if (!t.speeds.empty()) {
    if (t.speeds.size() == t.path->points().size() + 1) t.speeds.pop_back();
    if (t.speeds.size() != t.path->points().size()) throw std::invalid_argument("path: one speed per point");
    for (double v : t.speeds)
      if (!(v > 0.0) || !std::isfinite(v)) throw std::invalid_argument("path: speeds must be finite and > 0");
    t.speed = *std::max_element(t.speeds.begin(), t.speeds.end());
  }
  return t;
}

}  // namespace nmpc
