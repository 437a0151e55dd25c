#include "perception/perception.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace nmpc::perception {
namespace {

constexpr double kPi = 3.14159265358979323846;

Point centroid(const std::vector<Point>& pts, std::size_t a, std::size_t b) {
  Point c{0, 0};
  for (std::size_t i = a; i <= b; ++i) c.x += pts[i].x, c.y += pts[i].y;
  const double n = static_cast<double>(b - a + 1);
  return {c.x / n, c.y / n};
}

double farthest(const std::vector<Point>& pts, std::size_t a, std::size_t b, Point c) {
  double r = 0;
  for (std::size_t i = a; i <= b; ++i) r = std::max(r, std::hypot(pts[i].x - c.x, pts[i].y - c.y));
  return r;
}

// The algebraic (Kasa) circle fit; false when the points lie on a line.
bool fit_circle(const std::vector<Point>& pts, Point& c, double& r, double& rms) {
  const Point m = centroid(pts, 0, pts.size() - 1);
  double suu = 0, suv = 0, svv = 0, suuu = 0, svvv = 0, suvv = 0, svuu = 0;
  for (const Point& p : pts) {
    const double u = p.x - m.x, v = p.y - m.y;
    suu += u * u, suv += u * v, svv += v * v;
    suuu += u * u * u, svvv += v * v * v, suvv += u * v * v, svuu += v * u * u;
  }
  const double det = suu * svv - suv * suv;
  if (!(std::fabs(det) > 1e-12)) return false;
  const double bu = 0.5 * (suuu + suvv), bv = 0.5 * (svvv + svuu);
  const double uc = (bu * svv - bv * suv) / det, vc = (suu * bv - suv * bu) / det;
  const double n = static_cast<double>(pts.size());
  c = {m.x + uc, m.y + vc};
  r = std::sqrt(uc * uc + vc * vc + (suu + svv) / n);
  double e = 0;
  for (const Point& p : pts) e += std::pow(std::hypot(p.x - c.x, p.y - c.y) - r, 2);
  rms = std::sqrt(e / n);
  return std::isfinite(r);
}

}  // namespace

Point laser_origin(const Scan& s) {
  const double c = std::cos(s.theta), sn = std::sin(s.theta);
  return {s.x + c * s.lx - sn * s.ly, s.y + sn * s.lx + c * s.ly};
}

std::vector<Point> scan_points(const Scan& s, const Settings& p, std::vector<int>* ray) {
  std::vector<Point> out;
  if (ray) ray->clear();
  const Point o = laser_origin(s);
  for (std::size_t i = 0; i < s.ranges.size(); ++i) {
    const double r = s.ranges[i];
    if (!std::isfinite(r) || r < p.range_min_m || r >= p.range_max_m) continue;  // >=: a max-range return
    const double a = s.theta + s.ltheta + s.a0 + s.da * static_cast<double>(i);
    out.push_back({o.x + r * std::cos(a), o.y + r * std::sin(a)});
    if (ray) ray->push_back(static_cast<int>(i));
  }
  return out;
}

std::vector<Disc> cover(const std::vector<Point>& pts, double blob_width, double max_radius, Point origin, bool row) {
  std::vector<Disc> out;
  if (pts.empty()) return out;
  const std::size_t n = pts.size();
  const Point m = centroid(pts, 0, n - 1);
  const double width = std::max(farthest(pts, 0, n - 1, pts.front()), farthest(pts, 0, n - 1, pts.back()));
  if (!row && width <= blob_width) {
    // A blob. Its points are the side the laser sees, so its centre lies
    // behind them: the fitted circle's centre when the circle fits (a round
    // thing: a post, a leg, a disc), else half the blob's width behind its
    // nearest point along the bearing of its middle (a box face or corner).
    Point c, fc;
    double fr, rms;
    if (n >= 5 && fit_circle(pts, fc, fr, rms) && fr <= blob_width && rms <= 0.1 * fr &&
        std::hypot(fc.x - m.x, fc.y - m.y) <= fr &&
        std::hypot(fc.x - origin.x, fc.y - origin.y) > std::hypot(m.x - origin.x, m.y - origin.y)) {
      c = fc;
    } else {
      const Point mid{0.5 * (pts.front().x + pts.back().x), 0.5 * (pts.front().y + pts.back().y)};
      const double half = 0.5 * std::hypot(pts.back().x - pts.front().x, pts.back().y - pts.front().y);
      const double d = std::max(1e-9, std::hypot(mid.x - origin.x, mid.y - origin.y));
      const double ux = (mid.x - origin.x) / d, uy = (mid.y - origin.y) / d;
      double near = std::numeric_limits<double>::infinity();
      for (const Point& p : pts) near = std::min(near, (p.x - origin.x) * ux + (p.y - origin.y) * uy);
      c = {origin.x + (near + half) * ux, origin.y + (near + half) * uy};
    }
    out.push_back({c.x, c.y, farthest(pts, 0, n - 1, c)});
    return out;
  }
  // A wall: pieces of chord <= 2 h, each sharing its end point with the next,
  // each covered by a disc centred h behind its chord's middle (away from the
  // laser), of radius <= max_radius = h sqrt 2: it stands out in front of the
  // chord by 0.41 h, where one centred on the chord would by h.
  // A piece grows while its disc stays within max_radius: on a straight wall that is a chord
  // of 2 h; where the returns between its ends are not on the chord (two boxes, or a box and a
  // robot, seen as one cluster, a corner) it ends sooner. Bounded by the chord's length alone,
  // such a disc grew to 0.63 m (+ inflate) on AMRISim and covered the robot standing beside the
  // pair, which braked for the rest of the run.
  const double h = max_radius / std::sqrt(2.0);
  auto disc = [&](std::size_t a, std::size_t b) {
    const Point mid{0.5 * (pts[a].x + pts[b].x), 0.5 * (pts[a].y + pts[b].y)};
    const double cx = pts[b].x - pts[a].x, cy = pts[b].y - pts[a].y, cl = std::max(1e-9, std::hypot(cx, cy));
    double nx = -cy / cl, ny = cx / cl;  // the chord's normal, turned away from the laser
    if (nx * (mid.x - origin.x) + ny * (mid.y - origin.y) < 0.0) nx = -nx, ny = -ny;
    const double e = std::min(h, 0.5 * cl);
    const Point c{mid.x + e * nx, mid.y + e * ny};
    return Disc{c.x, c.y, farthest(pts, a, b, c)};
  };
  std::size_t a = 0;
  while (a + 1 < n) {
    std::size_t b = a + 1;
    while (b + 1 < n && disc(a, b + 1).r <= max_radius * (1.0 + 1e-9)) ++b;
    out.push_back(disc(a, b));
    a = b;
  }
  return out;
}

std::vector<Cluster> clusters(const Scan& s, const Settings& p) {
  std::vector<int> ray;
  const std::vector<Point> pts = scan_points(s, p, &ray);
  std::vector<Cluster> out;
  const double lambda = p.lambda_deg * kPi / 180.0;
  auto close = [&](std::size_t i) {  // point i joins point i - 1's cluster
    const double dphi = std::fabs(s.da) * (ray[i] - ray[i - 1]);
    if (dphi >= lambda) return false;
    const double prev = s.ranges[ray[i - 1]];
    const double gap = std::max(p.min_gap_m, prev * std::sin(dphi) / std::sin(lambda - dphi) + 3.0 * p.noise_m);
    return std::hypot(pts[i].x - pts[i - 1].x, pts[i].y - pts[i - 1].y) <= gap;
  };
  std::vector<Point> cur;
  int first_ray = 0, last_ray = 0;
  const int n_rays = static_cast<int>(s.ranges.size());
  auto flush = [&] {
    if (static_cast<int>(cur.size()) >= p.min_points) {
      Cluster c;
      c.points = cur;
      c.truncated = first_ray == 0 || last_ray == n_rays - 1;
      c.discs = cover(cur, p.blob_width_m, p.max_disc_radius_m, laser_origin(s), c.truncated);
      out.push_back(std::move(c));
    }
    cur.clear();
  };
  for (std::size_t i = 0; i < pts.size(); ++i) {
    if (i > 0 && !close(i)) flush();
    if (cur.empty()) first_ray = ray[i];
    last_ray = ray[i];
    cur.push_back(pts[i]);
  }
  flush();
  return out;
}

bool Perception::update(const Scan& scan) {
  if (have_ && !(scan.t > last_t_)) return false;
  clusters_ = clusters(scan, s_);
  std::vector<Blob> blobs;
  for (const Cluster& c : clusters_)
    if (c.blob()) blobs.push_back({c.discs[0].x, c.discs[0].y, c.discs[0].r});
  // Whether this scan should have seen a track: inside its field of view and
  // range, and its ray there not stopped short of it by something nearer.
  const Point o = laser_origin(scan);
  const double heading = scan.theta + scan.ltheta;
  auto in_view = [&](const Track& k) {
    if (scan.ranges.empty() || scan.da == 0.0) return false;
    const double d = std::hypot(k.s(0) - o.x, k.s(1) - o.y);
    if (d - k.r >= s_.range_max_m) return false;
    // A disc over the laser itself: whatever it is would be seen on the rays round it; not seen,
    // it is not there (kept as out of view, it would hold the robot where it stands).
    if (d <= k.r) return true;
    const double a = std::remainder(std::atan2(k.s(1) - o.y, k.s(0) - o.x) - heading - scan.a0, 2 * kPi);
    // a from the first ray in the sweep's own direction: [0, 2 pi) counter-clockwise (da > 0),
    // (-2 pi, 0] clockwise (da < 0), so a field of view beyond 180 degrees is all in view.
    const double i = (a < 0 && scan.da > 0 ? a + 2 * kPi : a > 0 && scan.da < 0 ? a - 2 * kPi : a) / scan.da;
    const long ray = std::lround(i);
    // All of it inside the field of view (off its edge a cluster is truncated, not a sighting).
    const double half = std::asin(std::min(1.0, k.r / d)) / std::fabs(scan.da) + 1.0;
    if (i - half < 0.0 || i + half > static_cast<double>(scan.ranges.size() - 1)) return false;
    const double r = scan.ranges[ray];
    return !(std::isfinite(r) && r >= s_.range_min_m && r < d - k.r - 3 * s_.noise_m);  // nothing nearer on its ray
  };
  // A standing track whose centre a row's disc of this scan covers: the box is still there, seen
  // as part of a wider cluster (on AMRISim box C merged with B behind it; its track was dropped as
  // unseen, and once the row left the view the robot backed into C).
  auto covered = [&](const Track& k) {
    for (const Cluster& c : clusters_) {
      if (c.blob()) continue;
      for (const Disc& d : c.discs)
        if (std::hypot(k.s(0) - d.x, k.s(1) - d.y) <= d.r) return true;
    }
    return false;
  };
  tracker_.update(scan.t, blobs, in_view, covered);
  last_t_ = scan.t;
  have_ = true;
  return true;
}

std::vector<Obstacle> Perception::obstacles(double t_offset, long id_base) const {
  std::vector<Obstacle> out;
  if (!have_) return out;
  const TrackerSettings& ts = tracker_.settings();
  for (const Track& k : tracker_.tracks()) {
    Obstacle o;
    o.x = k.s(0);
    o.y = k.s(1);
    o.r = std::max(k.r, 0.02) + s_.inflate_m;  // two returns at one point still have a size
    o.t = k.t + t_offset;
    o.id = id_base + k.id;
    o.kind = ObstacleKind::Unknown;  // moving: a person's bounds; standing: static (world.hpp)
    if (k.confirmed(ts) && k.speed() >= ts.moving_speed_mps) {
      o.vx = k.s(2);
      o.vy = k.s(3);
      o.velocity_error = std::min(kMaxObstacleSpeed, ts.velocity_sigmas * k.velocity_sigma());
    }
    out.push_back(o);
  }
  for (const Cluster& c : clusters_) {
    if (c.blob()) continue;
    for (const Disc& d : c.discs) {
      Obstacle o;
      o.x = d.x;
      o.y = d.y;
      o.r = std::max(d.r, 0.02) + s_.inflate_m;
      o.t = last_t_ + t_offset;
      o.kind = ObstacleKind::Static;
      out.push_back(o);
    }
  }
  return out;
}

void Perception::reset() {
  tracker_.reset();
  clusters_.clear();
  have_ = false;
}

}  // namespace nmpc::perception
