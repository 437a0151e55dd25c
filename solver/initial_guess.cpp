#include "solver/initial_guess.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace nmpc {

namespace {

// Gains, per second: with dt = 0.25 s each is well below 1 / dt (the
// discrete loop stays monotone). Tuned on the standstill starts and the
// thesis scenarios (docs/convergence.md); the guess needs no accuracy.
constexpr double kRho = 0.5;     // point: v = kRho * distance (then clipped)
constexpr double kAlpha = 1.5;   // point: omega = kAlpha * bearing error
constexpr double kNear = 0.3;    // point: within this distance, turn to the goal heading
constexpr double kBehind = 1.5;  // point: a goal behind the robot closer than this is reached backward
constexpr double kX = 1.0, kY = 4.0, kTheta = 2.0;  // tracking (Kanayama)
constexpr double kAvoid = 1.0;   // m beyond an obstacle's node radius where the path starts to bend
constexpr double kStraight = 0.2;  // |tangent . goal direction| below this: the goal is straight through

// The push of one disc-like obstacle (the point of it nearest p at (cx, cy),
// radius R beyond it) on the direction of travel from p: away from it and
// along its tangent on the goal's side (u), growing from 0 at kAvoid beyond
// R to twice the goal's pull at R. Where the goal lies nearly straight
// through the obstacle, the side is (ex, ey)'s if given (a capsule's nearer
// end: the shorter way round), so that the side does not flip with every
// millimetre across the line to the goal.
void add_push(double px, double py, double cx, double cy, double R, double ux, double uy, double& dx, double& dy,
              double ex = 0.0, double ey = 0.0) {
  const double rx = px - cx, ry = py - cy, dist = std::hypot(rx, ry);
  if (dist >= R + kAvoid || dist < 1e-9) return;
  const double w = 2.0 * std::min(1.0, (R + kAvoid - dist) / kAvoid);
  const double nx = rx / dist, ny = ry / dist;
  // The tangent on the side the goal lies on (either one when straight ahead).
  double tx = -ny, ty = nx;
  const double side = std::fabs(tx * ux + ty * uy) < kStraight && (ex != 0.0 || ey != 0.0) ? tx * ex + ty * ey
                                                                                           : tx * ux + ty * uy;
  if (side < 0.0) tx = -tx, ty = -ty;
  dx += w * (nx + tx);
  dy += w * (ny + ty);
}

// The direction of travel from p toward (gx, gy), bent around the obstacle
// slots at node k. Two slots whose node radii overlap close the gap between
// them: they push as one capsule (the segment between their centres, the
// larger radius around it), so the way leads round the pair. Pushed apart
// one by one, their pushes cancel in the gap and the guess runs into it; the
// solve then converges to a plan wedged there, standing still (a lagged-plant
// random field stalled 3.7 m before its goal so).
void travel_direction(const Ocp& ocp, int k, double px, double py, double gx, double gy, double& dx, double& dy) {
  const double d = std::hypot(gx - px, gy - py);
  dx = d > 1e-9 ? (gx - px) / d : 0.0;
  dy = d > 1e-9 ? (gy - py) / d : 0.0;
  const double ux = dx, uy = dy;
  const int n = ocp.capacity();
  for (int j = 0; j < n; ++j) {
    if (!ocp.active(j)) continue;
    const double ox = ocp.centre_x(j, k), oy = ocp.centre_y(j, k), R = ocp.node_radius(j, k);
    // An obstacle beyond the goal does not bend the way there.
    if (std::hypot(gx - ox, gy - oy) + 1e-9 < R) continue;
    bool paired = false;
    for (int i = 0; i < n; ++i) {
      if (i == j || !ocp.active(i)) continue;
      const double qx = ocp.centre_x(i, k), qy = ocp.centre_y(i, k), Ri = ocp.node_radius(i, k);
      const double sx = qx - ox, sy = qy - oy, len2 = sx * sx + sy * sy;
      if (len2 >= (R + Ri) * (R + Ri)) continue;
      // A partner whose node radius holds the goal pushes nothing (the goal is
      // in it): no capsule with it, this slot then pushes on its own (as a
      // capsule member it pushed nothing either, and the guess ran through it).
      if (std::hypot(gx - qx, gy - qy) + 1e-9 < Ri) continue;
      paired = true;
      if (i < j) continue;  // each pair once
      const double t = len2 > 1e-18 ? std::clamp(((px - ox) * sx + (py - oy) * sy) / len2, 0.0, 1.0) : 0.0;
      // Toward the nearer end (the first one at the middle: a fixed choice);
      // for a pair that stands still only (moving ones part again: measured,
      // a moving field of test_moving then had a collision).
      const bool still = ocp.centre_x(j, k) == ocp.centre_x(j, 0) && ocp.centre_y(j, k) == ocp.centre_y(j, 0) &&
                         ocp.centre_x(i, k) == ocp.centre_x(i, 0) && ocp.centre_y(i, k) == ocp.centre_y(i, 0);
      const double e = !still ? 0.0 : t > 0.5 ? 1.0 : -1.0;
      add_push(px, py, ox + t * sx, oy + t * sy, std::max(R, Ri), ux, uy, dx, dy, e * sx, e * sy);
    }
    if (!paired) add_push(px, py, ox, oy, R, ux, uy, dx, dy);
  }
}

Command point_law(const Ocp& ocp, int k, const double* x, int th, const RefPoint& r) {
  const double px = x[kPoseX], py = x[kPoseY], theta = x[th];
  const double gx = r.x - px, gy = r.y - py, rho = std::hypot(gx, gy);
  if (rho < kNear) {
    // Close: regulate the distance along the heading, turn to the goal heading.
    const double along = std::cos(theta) * gx + std::sin(theta) * gy;
    return {kRho * along, kAlpha * (r.theta - theta)};  // continuous heading, as the cost sees it
  }
  double dx, dy;
  travel_direction(ocp, k, px, py, r.x, r.y, dx, dy);
  double alpha = wrap_angle(std::atan2(dy, dx) - theta);
  double sign = 1.0;
  if (std::fabs(alpha) > 0.5 * kPi && rho < kBehind) {  // close behind: back up to it
    alpha = wrap_angle(alpha + kPi);
    sign = -1.0;
  }
  // Slow while not facing the way: no speed at a right angle.
  const double v = sign * kRho * rho * std::max(0.0, std::cos(alpha));
  return {v, kAlpha * alpha};
}

Command tracking_law(const double* x, int th, const RefPoint& r) {
  const double c = std::cos(x[th]), s = std::sin(x[th]);
  const double dx = r.x - x[kPoseX], dy = r.y - x[kPoseY];
  const double ex = c * dx + s * dy, ey = -s * dx + c * dy, et = r.theta - x[th];
  return {r.v * std::cos(et) + kX * ex, r.omega + r.v * (kY * ey + kTheta * std::sin(et))};
}

// The least, over the active obstacle slots, of |p - o_j| - R_j at node k
// (negative: inside a node radius); +inf without obstacles.
double node_clearance(const Ocp& ocp, int k, const double* x) {
  double c = std::numeric_limits<double>::infinity();
  for (int j = 0; j < ocp.capacity(); ++j)
    if (ocp.active(j))
      c = std::min(c, std::hypot(x[kPoseX] - ocp.centre_x(j, k), x[kPoseY] - ocp.centre_y(j, k)) - ocp.node_radius(j, k));
  return c;
}

}  // namespace

void rollout_guess(const Ocp& ocp, const double* x0, const Command& last, double* z) {
  const OcpLayout& L = ocp.layout();
  const DiscreteModel& model = ocp.model();
  const OcpSettings& s = ocp.settings();
  const int th = model.heading_index();
  std::copy(x0, x0 + L.nx, &z[L.x(0)]);
  Command prev = clip_command(s, last);
  for (int k = 0; k < L.N; ++k) {
    const double* x = &z[L.x(k)];
    RefPoint r = ocp.refs()[k];
    if (const Path* path = ocp.path()) {  // a path task: the path at z's s_k (from the projected s_0), at v_s,k
      const double sign = ocp.path_task().reverse ? -1.0 : 1.0, vs = z[L.pv(k)];
      const Path::Pose q = path->pose(z[L.ps(k)]);
      r = {q.x, q.y, q.theta + (sign < 0.0 ? kPi : 0.0), sign * vs, q.kappa * vs};
    }
    const bool moving = std::fabs(r.v) > 1e-9 || std::fabs(r.omega) > 1e-9;
    Command u = rate_limit(s, moving ? tracking_law(x, th, r) : point_law(ocp, k, x, th, r), &prev);
    double* next = &z[L.x(k + 1)];
    const double uk[2] = {u.v, u.omega};
    model.step(x, uk, next);
    // A node that would enter an obstacle's node radius (an obstacle coming
    // at the path, one the field did not bend it around enough): take the
    // control of a few extremes that stays furthest out. A guess through an
    // obstacle is a trap for the solve: near the centre the row's gradient
    // vanishes, and the slack's penalty cannot push the path out.
    if (node_clearance(ocp, k + 1, next) < 0.0) {
      const double vs[3] = {s.u_max[0], 0.0, s.u_min[0]};
      const double ws[3] = {s.u_max[1], 0.0, s.u_min[1]};
      double best = node_clearance(ocp, k + 1, next), trial[kMaxStates];
      for (double v : vs)
        for (double w : ws) {
          const Command c = rate_limit(s, {v, w}, &prev);
          const double uc[2] = {c.v, c.omega};
          model.step(x, uc, trial);
          const double clear = node_clearance(ocp, k + 1, trial);
          if (clear > best) {
            best = clear;
            u = c;
            std::copy(trial, trial + L.nx, next);
          }
        }
    }
    z[L.u(k)] = u.v;
    z[L.u(k) + 1] = u.omega;
    prev = u;
  }
  ocp.init_slacks(z);
}

}  // namespace nmpc
