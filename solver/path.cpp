#include "solver/path.hpp"

#include <Eigen/Sparse>
#include <Eigen/SparseLU>

#include <algorithm>
#include <cstdio>

namespace nmpc {
namespace {

// Second derivatives M_i of the interpolating cubic spline through (t_i, y_i),
// i = 0..n (n segments): natural (M_0 = M_n = 0), or periodic (y_n = y_0,
// M_n = M_0, the equation at t_0 wraps around).
std::vector<double> spline_moments(const std::vector<double>& t, const std::vector<double>& y, bool periodic) {
  const int n = static_cast<int>(t.size()) - 1;
  std::vector<double> M(n + 1, 0.0);
  const int first = periodic ? 0 : 1, last = n - 1;  // the unknowns M_first..M_last
  const int m = last - first + 1;
  if (m <= 0) return M;
  auto h = [&](int i) { return t[(i + n) % n + 1] - t[(i + n) % n]; };  // h_i, wrapping for i = -1
  auto col = [&](int i) { return ((i - first) % m + m) % m; };
  std::vector<Eigen::Triplet<double>> trip;
  Eigen::VectorXd rhs(m);
  for (int i = first; i <= last; ++i) {
    const int r = i - first;
    const double h0 = h(i - 1), h1 = h(i);
    const double y_prev = i == 0 ? y[n - 1] : y[i - 1];
    rhs[r] = 6.0 * ((y[i + 1] - y[i]) / h1 - (y[i] - y_prev) / h0);
    trip.emplace_back(r, r, 2.0 * (h0 + h1));
    if (periodic || i - 1 >= first) trip.emplace_back(r, col(i - 1), h0);
    if (periodic || i + 1 <= last) trip.emplace_back(r, col(i + 1), h1);
  }
  Eigen::SparseMatrix<double> A(m, m);
  A.setFromTriplets(trip.begin(), trip.end());  // duplicates (m <= 2, periodic) are summed, as they must be
  Eigen::SparseLU<Eigen::SparseMatrix<double>> lu(A);
  if (lu.info() != Eigen::Success) throw std::invalid_argument("path: spline system is singular");
  const Eigen::VectorXd x = lu.solve(rhs);
  for (int i = first; i <= last; ++i) M[i] = x[i - first];
  if (periodic) M[n] = M[0];
  return M;
}

// Polynomial coefficients c0..c3 in (t - t_i) of segment i, appended to out.
void append_coefficients(const std::vector<double>& t, const std::vector<double>& y, const std::vector<double>& M,
                         int i, double* out) {
  const double h = t[i + 1] - t[i];
  out[0] = y[i];
  out[1] = (y[i + 1] - y[i]) / h - h * (2.0 * M[i] + M[i + 1]) / 6.0;
  out[2] = 0.5 * M[i];
  out[3] = (M[i + 1] - M[i]) / (6.0 * h);
}

// A cubic spline through points in a parameter t (non-uniform knots).
struct Spline2 {
  std::vector<double> t;
  std::vector<double> coef;  // per segment, per coordinate, 4
  Spline2(const std::vector<std::array<double, 2>>& pts, const std::vector<double>& knots, bool periodic)
      : t(knots) {
    const int n = static_cast<int>(t.size()) - 1;
    coef.resize(static_cast<std::size_t>(n) * 8);
    for (int c = 0; c < 2; ++c) {
      std::vector<double> y(n + 1);
      for (int i = 0; i <= n; ++i) y[i] = pts[i][c];
      const std::vector<double> M = spline_moments(t, y, periodic);
      for (int i = 0; i < n; ++i) append_coefficients(t, y, M, i, &coef[(i * 2 + c) * 4]);
    }
  }
  std::array<double, 2> at(double u) const {
    const int n = static_cast<int>(t.size()) - 1;
    int i = static_cast<int>(std::upper_bound(t.begin(), t.end(), u) - t.begin()) - 1;
    i = std::max(0, std::min(i, n - 1));
    const double d = u - t[i];
    std::array<double, 2> p{};
    for (int c = 0; c < 2; ++c) {
      const double* k = &coef[(i * 2 + c) * 4];
      p[c] = k[0] + d * (k[1] + d * (k[2] + d * k[3]));
    }
    return p;
  }
};

}  // namespace

Path::Path(std::vector<std::array<double, 2>> points, bool closed) : points_(std::move(points)), closed_(closed) {
  const std::string why = why_invalid(points_, closed_);
  if (!why.empty()) throw std::invalid_argument("path: " + why);
  if (closed_ && std::hypot(points_.back()[0] - points_[0][0], points_.back()[1] - points_[0][1]) < kMinPointDistance)
    points_.pop_back();
  // 1. The chord-length spline through the points.
  std::vector<std::array<double, 2>> pts = points_;
  if (closed_) pts.push_back(points_[0]);
  std::vector<double> u(pts.size(), 0.0);
  for (std::size_t i = 1; i < pts.size(); ++i)
    u[i] = u[i - 1] + std::hypot(pts[i][0] - pts[i - 1][0], pts[i][1] - pts[i - 1][1]);
  const Spline2 first(pts, u, closed_);
  // Its arc length, tabulated finely (chords of 1/64 of a segment: the length
  // error is of the order chord^2 curvature^2, far below a millimetre).
  constexpr int kSub = 64;
  std::vector<double> tab_u{0.0}, tab_s{0.0};
  std::array<double, 2> prev = first.at(0.0);
  for (std::size_t i = 0; i + 1 < u.size(); ++i)
    for (int j = 1; j <= kSub; ++j) {
      const double uu = u[i] + (u[i + 1] - u[i]) * j / kSub;
      const std::array<double, 2> p = first.at(uu);
      tab_u.push_back(uu);
      tab_s.push_back(tab_s.back() + std::hypot(p[0] - prev[0], p[1] - prev[1]));
      prev = p;
    }
  length_ = tab_s.back();
  for (std::size_t i = 0; i < points_.size(); ++i) point_s_.push_back(tab_s[i * kSub]);
  // 2. Samples at equal arc length, and the spline through them in s.
  segments_ = std::max(4, static_cast<int>(std::ceil(length_ / kMaxKnotSpacing)));
  h_ = length_ / segments_;
  std::vector<std::array<double, 2>> samples(segments_ + 1);
  std::vector<double> knots(segments_ + 1);
  for (int i = 0; i <= segments_; ++i) {
    const double s = i * h_;
    knots[i] = s;
    const std::size_t j = std::min<std::size_t>(
        tab_s.size() - 1, std::max<std::size_t>(1, std::lower_bound(tab_s.begin(), tab_s.end(), s) - tab_s.begin()));
    const double f = (s - tab_s[j - 1]) / (tab_s[j] - tab_s[j - 1]);
    samples[i] = first.at(tab_u[j - 1] + f * (tab_u[j] - tab_u[j - 1]));
  }
  if (closed_) samples.back() = samples.front();
  const Spline2 second(samples, knots, closed_);
  coef_ = second.coef;
}

Path::Pose Path::pose(double s) const {
  double p[2], d1[2], d2[2];
  eval(s, p, d1, d2);
  const double n2 = d1[0] * d1[0] + d1[1] * d1[1];
  return {p[0], p[1], std::atan2(d1[1], d1[0]), (d1[0] * d2[1] - d1[1] * d2[0]) / (n2 * std::sqrt(n2))};
}

// Newton on (C(s) - q) . C'(s) = 0 from s, kept within [s_lo, s_hi].
double Path::refine(double x, double y, double s, double s_lo, double s_hi) const {
  for (int it = 0; it < 20; ++it) {
    double p[2], d1[2], d2[2];
    eval(s, p, d1, d2);
    const double ex = p[0] - x, ey = p[1] - y;
    const double f = ex * d1[0] + ey * d1[1];
    const double fp = d1[0] * d1[0] + d1[1] * d1[1] + ex * d2[0] + ey * d2[1];
    if (!(fp > 0.0)) break;  // not a minimum nearby: keep the sampled point
    const double next = std::clamp(s - f / fp, s_lo, s_hi);
    if (std::fabs(next - s) < 1e-12) return next;
    s = next;
  }
  return s;
}

double Path::nearest_in(double x, double y, double s_lo, double s_hi) const {
  double best = s_lo, best_d = std::numeric_limits<double>::infinity();
  const int n = std::max(1, static_cast<int>(std::ceil((s_hi - s_lo) / h_)));
  for (int i = 0; i <= n; ++i) {
    const double s = std::min(s_hi, s_lo + i * h_);
    const Pose q = pose(s);
    const double d = std::hypot(q.x - x, q.y - y);
    if (d < best_d) {
      best_d = d;
      best = s;
    }
  }
  return refine(x, y, best, std::max(s_lo, best - h_), std::min(s_hi, best + h_));
}

double Path::nearest(double x, double y, double theta, double tie_m) const {
  // Two passes over the knots, nothing stored (no allocation: the controller
  // calls this on a task's first tick).
  auto dist = [&](int i) {
    const Pose q = pose(i * h_);
    return std::hypot(q.x - x, q.y - y);
  };
  double dmin = std::numeric_limits<double>::infinity();
  for (int i = 0; i <= segments_; ++i) dmin = std::min(dmin, dist(i));
  double best = 0.0, best_align = -2.0;
  double prev = std::numeric_limits<double>::infinity(), cur = dist(0);
  for (int i = 0; i <= segments_; ++i) {
    const double next = i < segments_ ? dist(i + 1) : std::numeric_limits<double>::infinity();
    const bool local_min = cur <= prev && cur <= next;
    if (local_min && cur <= dmin + tie_m) {
      const double align = std::cos(pose(i * h_).theta - theta);
      if (align > best_align) {
        best_align = align;
        best = i * h_;
      }
    }
    prev = cur;
    cur = next;
  }
  const double lo = closed_ ? best - h_ : std::max(0.0, best - h_);
  const double hi = closed_ ? best + h_ : std::min(length_, best + h_);
  double s = refine(x, y, best, lo, hi);
  if (closed_) s -= length_ * std::floor(s / length_);
  return s;
}

double Path::distance(double x, double y) const {
  const double s = nearest(x, y, 0.0, 0.0);
  const Pose q = pose(s);
  return std::hypot(q.x - x, q.y - y);
}

}  // namespace nmpc
