// Perception: a laser scan -> the obstacles nmpcd was not told about.
//
//   Scan (ranges at angles, robot time, laser pose on the robot, robot pose at scan time)
//     -> points in the world frame (no return, NaN, inf, out of [range_min, range_max]: dropped)
//     -> clusters (adaptive breakpoint: consecutive points further apart than the gap a
//        surface at lambda to the ray would leave, plus 3 sigma of range noise, split)
//     -> discs covering each cluster (a cluster wider than blob_width, a wall, is a row of
//        discs of at most max_disc_radius sharing end points: the line between them stays covered)
//     -> tracks (tracker.hpp: a cluster covered by one disc, a blob, is tracked with a
//        constant-velocity Kalman filter; a row of discs is static structure)
//     -> world obstacles stamped with the scan's time (obstacles())
//
// No sockets, no threads: one call per scan, on whoever's thread holds the Perception.
#pragma once

#include <vector>

#include "perception/tracker.hpp"
#include "solver/world.hpp"

namespace nmpc::perception {


struct Scan {
  double t = 0;                       // robot time the scan was taken at (s)
  double x = 0, y = 0, theta = 0;     // robot pose at t (world frame, as STATUS)
  double lx = 0, ly = 0, ltheta = 0;  // laser pose on the robot
  double a0 = 0, da = 0;              // angle of the first ray and between rays (laser frame, rad)
  std::vector<double> ranges;         // m; NaN / inf / <= 0: no return
};

struct Point {
  double x, y;
};
struct Disc {
  double x, y, r;  // r: covering radius of the points, without inflate_m
};
struct Cluster {
  std::vector<Point> points;  // in ray order
  std::vector<Disc> discs;    // one for a blob, a row for a wall
  // It runs into the scan's first or last ray: part of it may be out of view,
  // so its centre cannot be told. Covered by a row, never a track's sighting.
  bool truncated = false;
  bool blob() const { return discs.size() == 1 && !truncated; }
};

// The returns in the world frame, in ray order; `ray` (if given) gets each point's ray index.
std::vector<Point> scan_points(const Scan& s, const Settings& p, std::vector<int>* ray = nullptr);
// Clusters of the scan's points, each with its discs.
std::vector<Cluster> clusters(const Scan& s, const Settings& p);
// Where the laser is in the world at the scan.
Point laser_origin(const Scan& s);
// The discs covering points (in ray order, seen from origin): one if no two
// are further apart than blob_width (a blob), else (or with row) a row of
// discs of radius <= max_radius (a wall).
std::vector<Disc> cover(const std::vector<Point>& pts, double blob_width, double max_radius, Point origin, bool row = false);

class Perception {
 public:
  explicit Perception(const Settings& s) : s_(s), tracker_(s.tracker) {}
  const Settings& settings() const { return s_; }
  // One scan: clusters, then the tracks. Scans must come in time order (an
  // older or equal t is refused: false).
  bool update(const Scan& scan);
  // The world obstacles of the newest scan, stamped in robot time (+ t_offset:
  // the controller clock's offset). Blobs: their track's id (id_base + track
  // id), position, velocity (0 below the tracker's moving speed) and
  // velocity_error; unconfirmed ones static. A track not seen in this scan
  // but within drop_after_s: where it was last seen, at that time. Walls: a row
  // of static discs, no id.
  std::vector<Obstacle> obstacles(double t_offset = 0.0, long id_base = 0) const;
  const std::vector<Cluster>& last_clusters() const { return clusters_; }
  const Tracker& tracker() const { return tracker_; }
  double last_t() const { return last_t_; }
  bool have_scan() const { return have_; }
  void reset();

 private:
  Settings s_;
  Tracker tracker_;
  std::vector<Cluster> clusters_;
  double last_t_ = 0;
  bool have_ = false;
};

}  // namespace nmpc::perception
