// Perception (perception/): synthetic scans from the simulated laser
// (sim/laser.hpp) give the expected clusters, discs and tracks.
#include <catch2/catch.hpp>

#include <cmath>
#include <limits>

#include <algorithm>
#include <array>
#include <fstream>
#include <string>

#include "perception/perception.hpp"
#include "protocol/robot_link.hpp"
#include "sim/laser.hpp"

using namespace nmpc;
using namespace nmpc::perception;

namespace {

Settings settings() {
  Settings s;
  s.enabled = true;
  s.inflate_m = 0.0;
  return s;
}

sim::Laser laser(unsigned seed = 1, double noise = 0.01) {
  sim::LaserSettings l;
  l.noise_m = noise;
  l.seed = seed;
  return sim::Laser(l);
}

double dist(double ax, double ay, double bx, double by) { return std::hypot(ax - bx, ay - by); }

}  // namespace

TEST_CASE("Perception: a disc in front of the laser is one cluster, one disc at its centre within 3 cm") {
  auto l = laser();
  for (const auto& [x, y, r] : {std::array<double, 3>{3.0, 0.5, 0.3}, {1.5, -1.0, 0.25}, {6.0, 2.0, 0.4}}) {
    const Scan s = l.scan(0.0, 0.0, 0.0, 0.0, {{x, y, r}});
    const auto c = clusters(s, settings());
    INFO("disc at " << x << ", " << y << " r " << r);
    REQUIRE(c.size() == 1);
    REQUIRE(c[0].discs.size() == 1);
    CHECK(dist(c[0].discs[0].x, c[0].discs[0].y, x, y) <= 0.03);
    CHECK(c[0].discs[0].r >= r - 0.03);
    CHECK(c[0].discs[0].r <= r + 0.03);
  }
}

TEST_CASE("Perception: a wall is a row of discs no larger than max_disc_radius that covers the wall seen") {
  auto l = laser();
  // A wall 2 m ahead across the whole field of view, seen from a robot at (0, 0) facing +x.
  const Scan s = l.scan(0.0, 0.0, 0.0, 0.0, {}, {{2.0, -3.0, 2.0, 3.0}});
  Settings p = settings();
  const auto c = clusters(s, p);
  REQUIRE(c.size() == 1);
  const auto& d = c[0].discs;
  CHECK(d.size() >= 10);  // 6 m of wall (rays up to 8 m), chords of at most 0.57 m
  for (const Disc& k : d) {
    CHECK(k.r <= p.max_disc_radius_m + 0.02);
    CHECK(k.x > 2.0);  // centred behind the wall
    CHECK(k.x - k.r >= 2.0 - 0.45 * p.max_disc_radius_m);  // standing out in front of it by <= 0.41 h (+ noise)
  }
  // Every point of the wall between the outermost returns is inside a disc.
  const double y_lo = c[0].points.front().y, y_hi = c[0].points.back().y;
  for (double y = std::min(y_lo, y_hi); y <= std::max(y_lo, y_hi); y += 0.01) {
    bool inside = false;
    for (const Disc& k : d) inside = inside || dist(2.0, y, k.x, k.y) <= k.r + 0.03;  // 3 sigma of the range noise
    INFO("wall point y = " << y);
    CHECK(inside);
  }
  // In the world: static discs without a track.
  Perception per(p);
  REQUIRE(per.update(s));
  const auto obs = per.obstacles();
  REQUIRE(obs.size() == d.size());
  for (const Obstacle& o : obs) {
    CHECK(o.kind == ObstacleKind::Static);
    CHECK(o.id == -1);
    CHECK_FALSE(o.moving());
  }
}

TEST_CASE("Perception: a row's discs stay within max_disc_radius where its returns leave the chord (one return nearer the laser), and cover every return") {
  // A wall 2 m ahead, x from 2 to 0 in ray order, and one return 0.3 m nearer the laser
  // (a thing standing in front of it, seen as one cluster with it). Bounded by the chord's
  // length alone, the piece over it was a disc of 0.58 m.
  std::vector<Point> pts;
  for (int i = 100; i >= 0; --i) {
    pts.push_back({0.02 * i, 2.0});
    if (i == 14) pts.push_back({0.28, 1.7});
  }
  const double max_r = 0.4;
  const auto d = cover(pts, 1.2, max_r, {1.0, 0.0}, true);
  REQUIRE(d.size() >= 4);
  for (const Disc& k : d) CHECK(k.r <= max_r + 1e-9);
  for (const Point& q : pts) {
    bool inside = false;
    for (const Disc& k : d) inside = inside || dist(q.x, q.y, k.x, k.y) <= k.r + 1e-9;
    INFO("return (" << q.x << ", " << q.y << ")");
    CHECK(inside);
  }
}

TEST_CASE("Perception: two discs closer than a robot width are two clusters, each its own disc") {
  auto l = laser();
  // Surfaces 0.5 m apart (a Seekur Jr. is 1.1 m wide).
  const Scan s = l.scan(0.0, 0.0, 0.0, 0.0, {{3.0, 0.45, 0.2}, {3.0, -0.45, 0.2}});
  const auto c = clusters(s, settings());
  REQUIRE(c.size() == 2);
  for (const auto& k : c) REQUIRE(k.discs.size() == 1);
  // Ray order runs from -90 degrees: the right disc first.
  CHECK(dist(c[0].discs[0].x, c[0].discs[0].y, 3.0, -0.45) <= 0.03);
  CHECK(dist(c[1].discs[0].x, c[1].discs[0].y, 3.0, 0.45) <= 0.03);
  // With the robot's radius on each, the two discs overlap: no way between.
  Settings p = settings();
  p.inflate_m = 0.55;
  Perception per(p);
  per.update(s);
  const auto o = per.obstacles();
  REQUIRE(o.size() == 2);
  CHECK(dist(o[0].x, o[0].y, o[1].x, o[1].y) < o[0].r + o[1].r);
}

TEST_CASE("Perception: a moving disc over 20 scans keeps its id, position within 3 cm, velocity within 0.05 m/s after 5 scans") {
  auto l = laser(7);
  Perception per(settings());
  const double vx = -0.3, vy = 0.6, dt = 0.25;
  long id = -2;
  for (int k = 0; k < 20; ++k) {
    const double t = k * dt, x = 4.0 + vx * t, y = -1.5 + vy * t;
    // The robot drives too (the scan's pose is used).
    const double rx = 0.2 * t, ry = 0.0, rth = 0.05 * t;
    REQUIRE(per.update(l.scan(t, rx, ry, rth, {{x, y, 0.25}})));
    const auto& tracks = per.tracker().tracks();
    INFO("scan " << k);
    REQUIRE(tracks.size() == 1);
    if (k == 0) id = tracks[0].id;
    CHECK(tracks[0].id == id);
    CHECK(dist(tracks[0].s(0), tracks[0].s(1), x, y) <= 0.03);
    const auto o = per.obstacles();
    REQUIRE(o.size() == 1);
    CHECK(o[0].id == id);
    CHECK(o[0].t == Approx(t));
    if (k >= 5) {
      CHECK(dist(tracks[0].s(2), tracks[0].s(3), vx, vy) <= 0.05);
      CHECK(o[0].moving());
      CHECK(o[0].velocity_error >= dist(o[0].vx, o[0].vy, vx, vy));
      CHECK(o[0].bounds().speed >= 1.5);  // moving and unknown: a person's bounds
    }
  }
}

TEST_CASE("Perception: a cluster that splits keeps its id on one part, the other gets a new one, both then tracked") {
  auto l = laser(3);
  Perception per(settings());
  const double dt = 0.25;
  std::vector<long> ids_first;
  long before = -1, a_id = -1, b_id = -1;
  int split_at = -1;
  for (int k = 0; k < 24; ++k) {
    const double t = k * dt;
    // Two discs side by side (one blob), apart at 0.4 m/s each from scan 4 on.
    const double off = 0.19 + (k >= 4 ? 0.4 * (t - 4 * dt) : 0.0);
    per.update(l.scan(t, 0.0, 0.0, 0.0, {{3.0, off, 0.18}, {3.0, -off, 0.18}}));
    const auto& c = per.last_clusters();
    INFO("scan " << k << ", offset " << off);
    if (split_at < 0 && c.size() == 1) {
      REQUIRE(per.tracker().tracks().size() == 1);
      before = per.tracker().tracks()[0].id;
      continue;
    }
    REQUIRE(c.size() == 2);
    const auto& asg = per.tracker().assignment();
    REQUIRE(asg.size() == 2);
    const Track& right = per.tracker().tracks()[asg[0]];  // ray order: -y first
    const Track& left = per.tracker().tracks()[asg[1]];
    if (split_at < 0) {
      split_at = k;
      CHECK((right.id == before || left.id == before));
      CHECK(right.id != left.id);
      a_id = right.id;
      b_id = left.id;
    }
    CHECK(right.id == a_id);
    CHECK(left.id == b_id);
    // Small discs (0.18 m, 5-6 returns each at 3-3.7 m) jitter more than the
    // 0.25 m one above: measured up to 4.5 cm and 0.1 m/s off.
    // The part that kept the id was tracked at the pair's middle: its filter
    // takes a few scans to follow the jump to its own centre.
    if (k >= split_at + 3) {
      CHECK(dist(right.s(0), right.s(1), 3.0, -off) <= 0.05);
      CHECK(dist(left.s(0), left.s(1), 3.0, off) <= 0.05);
    }
    if (k >= split_at + 8) {
      CHECK(dist(right.s(2), right.s(3), 0.0, -0.4) <= 0.12);
      CHECK(dist(left.s(2), left.s(3), 0.0, 0.4) <= 0.12);
    }
  }
  CHECK(split_at > 4);
  CHECK(split_at < 16);
}

TEST_CASE("Perception: a standing box seen from a moving robot stays a static obstacle") {
  auto l = laser(11);
  Perception per(settings());
  for (int k = 0; k < 20; ++k) {
    const double t = 0.25 * k;
    per.update(l.scan(t, 0.3 * t, 0.1 * t, 0.02 * t, {{4.0, 0.6, 0.3}}));
    const auto o = per.obstacles();
    REQUIRE(o.size() == 1);
    INFO("scan " << k << " speed " << per.tracker().tracks()[0].speed());
    CHECK_FALSE(o[0].moving());
    CHECK(o[0].bounds().speed == 0.0);
    // The side seen changes as the robot drives: measured up to 3.6 cm.
    CHECK(dist(o[0].x, o[0].y, 4.0, 0.6) <= 0.04);
  }
}

TEST_CASE("Perception: a track not seen is kept for drop_after_s where it was, then dropped") {
  auto l = laser();
  Settings p = settings();
  Perception per(p);
  for (int k = 0; k < 4; ++k) per.update(l.scan(0.25 * k, 0, 0, 0, {{3.0, 0.0, 0.3}}));
  const long id = per.obstacles().at(0).id;
  // Gone from the scans (0.75 s is the last sighting).
  double t = 0.75;
  while (t + 0.25 - 0.75 <= p.tracker.drop_after_s + 1e-9) {
    t += 0.25;
    per.update(l.scan(t, 0, 0, 0, {}));
    const auto o = per.obstacles();
    REQUIRE(o.size() == 1);
    CHECK(o[0].id == id);
    CHECK(dist(o[0].x, o[0].y, 3.0, 0.0) <= 0.03);
  }
  per.update(l.scan(t + 0.25, 0, 0, 0, {}));
  CHECK(per.obstacles().empty());
}

TEST_CASE("Perception: NaN, inf, negative, too near and max-range returns are no returns, an old scan is refused") {
  Settings p = settings();
  Scan s;
  s.t = 1.0;
  s.a0 = -M_PI / 2;
  s.da = M_PI / 180;
  const double nan = std::numeric_limits<double>::quiet_NaN(), inf = std::numeric_limits<double>::infinity();
  s.ranges = {nan, inf, -inf, -1.0, 0.0, 0.01, p.range_max_m, 1e300, nan};
  CHECK(scan_points(s, p).empty());
  Perception per(p);
  CHECK(per.update(s));
  CHECK(per.obstacles().empty());
  CHECK_FALSE(per.update(s));  // the same t again
  s.t = 0.5;
  CHECK_FALSE(per.update(s));
  // A single stray return (a mixed pixel) is not an obstacle; min_points = 2.
  s.t = 2.0;
  s.ranges.assign(181, nan);
  s.ranges[90] = 2.0;
  CHECK(per.update(s));
  CHECK(per.obstacles().empty());
  Scan empty;
  empty.t = 3.0;
  CHECK(per.update(empty));
  CHECK(per.obstacles().empty());
}

TEST_CASE("Perception: a scan recorded on AMRISim (its Seekur Jr.'s simulated laser through nmpc-aria-bridge --laser) gives the two boxes in view") {
  // ps-obst's route with its three obstacles as 0.5 m boxes in AMRISim's map, the robot at
  // sim.start (0.978, 1.594, 0.07); the box at (4.27, -0.862) is hidden behind the one at
  // (2.744, -0.964). 469 rays at 0.5 degrees, the laser 0.527 m ahead of the robot's centre.
  std::ifstream in(std::string(NMPC_SOURCE_DIR) + "/tests/fixtures/amrisim-scan-ps-obst-boxes.txt");
  std::string line;
  REQUIRE(std::getline(in, line));
  const protocol::BridgeMessage m = protocol::parse_bridge_line(line);
  const auto* s = std::get_if<protocol::Scan>(&m);
  REQUIRE(s);
  REQUIRE(s->ranges.size() == 469);
  const Scan scan{s->t, s->x, s->y, s->theta, s->lx, s->ly, s->ltheta, s->a0, s->da, s->ranges};
  const auto c = clusters(scan, settings());
  REQUIRE(c.size() == 2);
  const std::array<std::array<double, 2>, 2> boxes = {{{2.744, -0.964}, {2.763, 0.863}}};
  for (std::size_t i = 0; i < 2; ++i) {
    INFO("box " << i);
    REQUIRE(c[i].blob());
    const Disc& d = c[i].discs[0];
    // A box's centre from the corner the laser sees (half its width behind the nearest
    // return): 7 cm off, measured; its disc no smaller than the box's half-diagonal less that.
    CHECK(dist(d.x, d.y, boxes[i][0], boxes[i][1]) <= 0.08);
    CHECK(d.r >= 0.354 - 0.08);
    CHECK(d.r <= 0.45);
  }
}

TEST_CASE("Perception: a laser that sweeps clockwise (da < 0) over more than 180 degrees drops a track it should see after drop_after_s") {
  // A 240-degree laser, its rays from +120 to -120 degrees (the same scan as the simulated
  // laser's counter-clockwise one, reversed); the box 3 m off at -110 degrees, in view.
  sim::LaserSettings ls;
  ls.rays = 241;
  ls.fov_deg = 240.0;
  ls.noise_m = 0.01;
  sim::Laser l(ls);
  const double bx = 3.0 * std::cos(-110.0 * M_PI / 180.0), by = 3.0 * std::sin(-110.0 * M_PI / 180.0);
  auto clockwise = [](Scan s) {
    s.a0 += s.da * static_cast<double>(s.ranges.size() - 1);
    s.da = -s.da;
    std::reverse(s.ranges.begin(), s.ranges.end());
    return s;
  };
  Settings p = settings();
  Perception per(p);
  for (int k = 0; k < 4; ++k) per.update(clockwise(l.scan(0.25 * k, 0, 0, 0, {{bx, by, 0.3}})));
  REQUIRE(per.obstacles().size() == 1);
  CHECK(dist(per.obstacles()[0].x, per.obstacles()[0].y, bx, by) <= 0.03);
  // Gone from the scans while in view: dropped after drop_after_s, not kept as out of view.
  double t = 0.75;
  while (t + 0.25 - 0.75 <= p.tracker.drop_after_s + 1e-9) {
    t += 0.25;
    per.update(clockwise(l.scan(t, 0, 0, 0, {})));
    REQUIRE(per.obstacles().size() == 1);
  }
  per.update(clockwise(l.scan(t + 0.25, 0, 0, 0, {})));
  CHECK(per.obstacles().empty());
}

TEST_CASE("Perception: a standing track out of view stays where it was last seen, not carried on by its filter's small velocity") {
  // A box creeping at 0.05 m/s (below moving_speed_mps: reported standing) for 3 s, then behind
  // the robot (it turned round) for 40 s: without the hold, its filtered velocity would carry
  // it 2 m (on AMRISim such a disc drifted over the robot standing beside it).
  auto l = laser(5);
  Settings p = settings();
  p.tracker.keep_out_of_view_s = 60.0;
  Perception per(p);
  double t = 0.0;
  for (int k = 0; k <= 12; ++k, t += 0.25) per.update(l.scan(t, 0, 0, 0, {{3.0, 0.05 * t, 0.3}}));
  REQUIRE(per.obstacles().size() == 1);
  const Obstacle seen = per.obstacles()[0];
  REQUIRE_FALSE(seen.moving());
  REQUIRE(per.tracker().tracks()[0].speed() > 0.02);  // the filter has the creep
  for (; t < 43.0; t += 0.25) {
    per.update(l.scan(t, 0, 0, M_PI, {{3.0, 0.6, 0.3}}));  // behind the laser: not in the scan
    const auto o = per.obstacles();
    REQUIRE(o.size() == 1);
    CHECK(o[0].id == seen.id);
    CHECK(dist(o[0].x, o[0].y, seen.x, seen.y) <= 0.03);
    CHECK_FALSE(o[0].moving());
  }
}

TEST_CASE("Perception: a track whose disc covers the laser, not seen, is dropped after drop_after_s (not kept as out of view)") {
  auto l = laser(6);
  Settings p = settings();
  Perception per(p);
  for (int k = 0; k < 4; ++k) per.update(l.scan(0.25 * k, 0, 0, 0, {{3.0, 0.0, 0.3}}));
  REQUIRE(per.obstacles().size() == 1);
  // The laser now at the track's centre, nothing there: whatever it was would be seen all round.
  double t = 0.75;
  for (; t <= 0.75 + p.tracker.drop_after_s + 0.3; t += 0.25) per.update(l.scan(t, 3.0, 0.0, 0, {}));
  CHECK(per.obstacles().empty());
}

TEST_CASE("Perception: a moving track that leaves the laser's view is kept keep_moving_out_of_view_s on its line, then dropped (0: after drop_after_s)") {
  // A thing walking at 0.5 m/s across behind a 180-degree laser's edge: from (1, 2) along -x
  // (the laser at the origin facing +x), out of view once x < 0 (after ~2 s).
  auto l = laser(8);
  for (const double keep : {0.0, 3.0}) {
    Settings p = settings();
    p.tracker.keep_moving_out_of_view_s = keep;
    Perception per(p);
    double t = 0.0, last_seen = 0.0;
    long id = -1;
    for (; t < 8.0; t += 0.25) {
      const double x = 2.0 - 0.5 * t;
      per.update(l.scan(t, 0, 0, 0, {{x, 2.0, 0.2}}));
      const auto o = per.obstacles();
      if (x > 0.3) {  // wholly in view
        REQUIRE(o.size() == 1);
        id = o[0].id;
        last_seen = t;
        continue;
      }
      if (x > -0.3) continue;  // at the edge: truncated clusters, tentative tracks
      INFO("keep " << keep << " t " << t << " (last wholly seen " << last_seen << ")");
      const auto it = std::find_if(o.begin(), o.end(), [&](const Obstacle& k) { return k.id == id; });
      if (t - last_seen < keep) {
        REQUIRE(it != o.end());
        CHECK(it->moving());
        CHECK(dist(it->x, it->y, x, 2.0) <= 0.25);  // on its line, where it is
      } else if (t - last_seen > keep + 1.0) {
        CHECK(o.empty());
      }
      if (keep == 0.0) CHECK(it == o.end());  // out of view and moving: dropped as before
    }
  }
}

TEST_CASE("Perception: a standing box's track is kept while the box is seen as part of a row (merged with a wall beside it)") {
  // A box 3 m ahead, tracked; then a wall from its upper edge on, seen as one cluster with it,
  // wider than blob_width: no blob goes to the track. It is still there: kept (on AMRISim box C,
  // merged with box B behind it, was dropped, and the robot later backed into it).
  auto l = laser(9);
  Settings p = settings();
  Perception per(p);
  double t = 0.0;
  for (; t < 1.0; t += 0.25) per.update(l.scan(t, 0, 0, 0, {{3.0, 0.0, 0.3}}));
  REQUIRE(per.obstacles().size() == 1);
  const long id = per.obstacles()[0].id;
  for (; t < 4.0; t += 0.25) {
    per.update(l.scan(t, 0, 0, 0, {{3.0, 0.0, 0.3}}, {{2.75, 0.15, 2.75, 2.5}}));
    REQUIRE(per.last_clusters().size() == 1);
    REQUIRE_FALSE(per.last_clusters()[0].blob());
    const auto o = per.obstacles();
    INFO("t " << t);
    CHECK(std::any_of(o.begin(), o.end(), [&](const Obstacle& k) { return k.id == id; }));
  }
}
