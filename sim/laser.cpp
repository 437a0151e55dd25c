#include "sim/laser.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace nmpc::sim {

perception::Scan Laser::scan(double t, double x, double y, double theta, const std::vector<LaserDisc>& discs,
                             const std::vector<LaserSegment>& segments) {
  perception::Scan sc;
  sc.t = t;
  sc.x = x, sc.y = y, sc.theta = theta;
  sc.lx = s_.x, sc.ly = s_.y, sc.ltheta = s_.theta;
  const double fov = s_.fov_deg * M_PI / 180.0;
  sc.a0 = -0.5 * fov;
  sc.da = s_.rays > 1 ? fov / (s_.rays - 1) : 0.0;
  const double ox = x + std::cos(theta) * s_.x - std::sin(theta) * s_.y;
  const double oy = y + std::sin(theta) * s_.x + std::cos(theta) * s_.y;
  std::normal_distribution<double> noise(0.0, s_.noise_m);
  sc.ranges.resize(s_.rays);
  for (int i = 0; i < s_.rays; ++i) {
    const double a = theta + s_.theta + sc.a0 + sc.da * i;
    const double dx = std::cos(a), dy = std::sin(a);
    double best = std::numeric_limits<double>::infinity();
    for (const LaserDisc& d : discs) {  // |o + s u - c| = r, smallest s > 0
      const double fx = ox - d.x, fy = oy - d.y;
      const double b = fx * dx + fy * dy, c = fx * fx + fy * fy - d.r * d.r;
      const double disc = b * b - c;
      if (disc < 0.0) continue;
      const double s0 = -b - std::sqrt(disc);
      if (s0 > 0.0) best = std::min(best, s0);
      else if (c < 0.0) best = std::min(best, 0.0);  // the laser is inside it
    }
    for (const LaserSegment& g : segments) {
      const double ex = g.x1 - g.x0, ey = g.y1 - g.y0;
      const double den = dx * ey - dy * ex;
      if (std::fabs(den) < 1e-12) continue;
      const double wx = g.x0 - ox, wy = g.y0 - oy;
      const double s = (wx * ey - wy * ex) / den, u = (wx * dy - wy * dx) / den;
      if (s > 0.0 && u >= 0.0 && u <= 1.0) best = std::min(best, s);
    }
    double r = best + (s_.noise_m > 0.0 ? noise(rng_) : 0.0);
    if (!(best < s_.range_max_m)) r = s_.range_max_m;  // no hit: a max-range return
    sc.ranges[i] = std::clamp(r, 0.0, s_.range_max_m);
  }
  return sc;
}

}  // namespace nmpc::sim
