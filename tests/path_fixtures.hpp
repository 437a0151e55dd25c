// Paths shared by the path-following tests (test_path.cpp, test_path_loop.cpp).
#pragma once

#include <array>
#include <cmath>
#include <string>
#include <vector>

#include "solver/reference.hpp"

namespace nmpc::test {

using Pts = std::vector<std::array<double, 2>>;

// The figure-eight of tt-figure8 (config/scenarios/figure8.csv), as points.
inline Pts figure8_points() {
  Pts out;
  for (const auto& s : read_trajectory_csv(std::string(NMPC_SOURCE_DIR) + "/config/scenarios/figure8.csv"))
    out.push_back({s.x, s.y});
  out.pop_back();  // the last sample repeats the first
  return out;
}

// A 2 x 1 m rectangle with corners rounded at radius r, anticlockwise from
// (0, 0) heading +x: lines and quarter arcs, sampled every ~0.1 m (a corner's
// arcs meet where a side is 0 long).
inline Pts rounded_rectangle(double w = 2.0, double h = 1.0, double r = 0.5) {
  Pts out;
  auto line = [&](double x0, double y0, double x1, double y1) {
    const int n = static_cast<int>(std::ceil(std::hypot(x1 - x0, y1 - y0) / 0.1 - 1e-9));
    for (int i = 0; i < n; ++i) out.push_back({x0 + (x1 - x0) * i / n, y0 + (y1 - y0) * i / n});
  };
  auto arc = [&](double cx, double cy, double a0) {
    for (int i = 0; i < 8; ++i) {
      const double a = a0 + 0.5 * kPi * i / 8;
      out.push_back({cx + r * std::cos(a), cy + r * std::sin(a)});
    }
  };
  line(0, 0, w - 2 * r, 0);
  arc(w - 2 * r, r, -0.5 * kPi);
  line(w - r, r, w - r, h - r);
  arc(w - 2 * r, h - r, 0.0);
  line(w - 2 * r, h, 0, h);
  arc(0, h - r, 0.5 * kPi);
  line(-r, h - r, -r, r);
  arc(0, r, kPi);
  return out;
}

// tt-obst's circle (thesis 5.4), clockwise from its top, as points.
inline Pts obst_circle() {
  Pts out;
  for (int i = 0; i < 64; ++i) {
    const double a = 2.0 * kPi * i / 64;
    out.push_back({0.3301 + 1.5 * std::sin(a), -0.4489 + 1.5 * std::cos(a)});
  }
  return out;
}

// 2 m along +x, a quarter circle of radius 0.5 m, 2 m along +y (the robot's
// turning radius at 0.3 m/s and 0.7 rad/s is 0.43 m).
inline Pts corner_route() {
  Pts out;
  for (int i = 0; i < 20; ++i) out.push_back({0.1 * i, 0.0});
  for (int i = 0; i < 8; ++i) {
    const double a = -0.5 * kPi + 0.5 * kPi * i / 8;
    out.push_back({2.0 + 0.5 * std::cos(a), 0.5 + 0.5 * std::sin(a)});
  }
  for (int i = 0; i <= 20; ++i) out.push_back({2.5, 0.5 + 0.1 * i});
  return out;
}


}  // namespace nmpc::test
