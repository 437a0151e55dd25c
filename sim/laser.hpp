// A simulated 2D laser rangefinder (a SICK LMS on a Seekur Jr., as ARIA hands
// its scans over): rays from the laser's pose against discs (obstacles,
// walkers) and segments (walls), Gaussian range noise, a range limit. A ray
// that hits nothing within range_max_m returns range_max_m, as a real laser
// does (perception drops it: its range_max_m is at most the laser's).
#pragma once

#include <random>
#include <vector>

#include "perception/perception.hpp"

namespace nmpc::sim {

struct LaserSettings {
  int rays = 181;
  double fov_deg = 180.0;      // centred on the laser's x axis
  double range_max_m = 10.0;
  double noise_m = 0.01;       // range noise, 1 sigma
  double x = 0, y = 0, theta = 0;  // the laser's pose on the robot
  unsigned seed = 1;
};

struct LaserDisc {
  double x, y, r;
};
struct LaserSegment {
  double x0, y0, x1, y1;
};

class Laser {
 public:
  explicit Laser(const LaserSettings& s) : s_(s), rng_(s.seed) {}
  const LaserSettings& settings() const { return s_; }
  // One scan at robot time t from the robot pose (x, y, theta).
  perception::Scan scan(double t, double x, double y, double theta, const std::vector<LaserDisc>& discs,
                        const std::vector<LaserSegment>& segments = {});

 private:
  LaserSettings s_;
  std::mt19937 rng_;
};

}  // namespace nmpc::sim
