#include "solver/ocp.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace nmpc {
namespace {

constexpr double kInf = 2e19;  // Ipopt treats |bound| >= 1e19 as infinite

// Stage cost of eq. (3.11): x_e' Q x_e + u_e' R u_e with the robot-frame error
// x_e of eq. (3.3) and u_e = (v_r cos(theta_e) - v, omega_r - omega) of eq. (3.5).
template <class T>
T stage_cost_t(const T& px, const T& py, const T& th, const T& v, const T& w, const RefPoint& r,
               const std::array<double, 3>& Q, const std::array<double, 2>& R) {
  const T dx = r.x - px, dy = r.y - py;
  const T c = cos(th), s = sin(th);
  const T xe = c * dx + s * dy;
  const T ye = c * dy - s * dx;
  const T the = r.theta - th;
  const T ue1 = r.v * cos(the) - v;
  const T ue2 = r.omega - w;
  return Q[0] * (xe * xe) + Q[1] * (ye * ye) + Q[2] * (the * the) + R[0] * (ue1 * ue1) +
         R[1] * (ue2 * ue2);
}

template <class T>
T terminal_cost_t(const T& px, const T& py, const T& th, const RefPoint& r,
                  const std::array<double, 3>& P) {
  const T dx = r.x - px, dy = r.y - py;
  const T c = cos(th), s = sin(th);
  const T xe = c * dx + s * dy;
  const T ye = c * dy - s * dx;
  const T the = r.theta - th;
  return P[0] * (xe * xe) + P[1] * (ye * ye) + P[2] * (the * the);
}

using Jet5 = Jet<5>;
using Jet3 = Jet<3>;
using Jet7 = Jet<7>;
using Jet4 = Jet<4>;

inline double inverse(double a) { return 1.0 / a; }
template <int n>
Jet<n> inverse(const Jet<n>& a) {
  const double r = 1.0 / a.v;
  return chain(a, r, -r * r, 2.0 * r * r * r);
}

// The path-following errors of a pose against the path at s (see ocp.hpp):
// lag, contouring, and the heading target sigma t in the robot frame (hc, hs)
// = (cos theta_e, sin theta_e).
template <class T>
struct PathErrors {
  T lag, con, hc, hs;
};
template <class T>
PathErrors<T> path_errors(const Path& path, double sigma, const T& px, const T& py, const T& th, const T& s) {
  T p[2], d1[2], d2[2];
  path.eval(s, p, d1, d2);
  const T n2 = d1[0] * d1[0] + d1[1] * d1[1];
  const T inv_n = inverse(sqrt(n2));
  const T tx = d1[0] * inv_n, ty = d1[1] * inv_n;
  const T ex = px - p[0], ey = py - p[1];
  const T c = cos(th), sn = sin(th);
  const T hx = sigma * tx, hy = sigma * ty;
  return {tx * ex + ty * ey, tx * ey - ty * ex, c * hx + sn * hy, c * hy - sn * hx};
}

// kappa: the path's curvature at the node, a constant of the solve (see
// Ocp::set_curvatures()): as a function of s it would bring the curve's third
// derivative, which jumps at every knot, into the gradient.
template <class T>
T path_stage_t(const T& px, const T& py, const T& th, const T& v, const T& w, const T& s, const T& vs,
               const PathTask& task, const OcpSettings& st, bool pin_end, const PathNode& c) {
  const double kappa = c.kappa;
  const double sigma = task.reverse ? -1.0 : 1.0;
  const PathErrors<T> e = path_errors(*task.path, sigma, px, py, th, s);
  const T ue1 = sigma * vs * e.hc - v;
  const T ue2 = kappa * vs - w;
  const T ds = vs - c.speed;
  T l = st.Q[0] * (e.lag * e.lag) + st.Q[1] * (e.con * e.con) + (2.0 * st.Q[2]) * (1.0 - e.hc) +
        st.R[0] * (ue1 * ue1) + st.R[1] * (ue2 * ue2) + c.progress_weight * (ds * ds);
  if (pin_end) {
    const T rest = task.path->length() - s;
    l = l + st.Q[0] * (rest * rest);
  }
  return l;
}

// pin_end: a node that reaches an open path's end at the task speed (from
// s_0: Ocp::pinned()); its progress is then held to the end, with the lag's
// weight, and the lag error brings the robot there: the point-stabilization
// cost at the end. (Without it the lag is measured against a free s_k, and
// nothing but the terminal cost brings the robot onto the end: its plan
// arrives at node N every tick, and it creeps, ever slower.)
template <class T>
T path_terminal_t(const T& px, const T& py, const T& th, const T& s, const PathTask& task,
                  const std::array<double, 3>& P, bool pin_end) {
  const PathErrors<T> e = path_errors(*task.path, task.reverse ? -1.0 : 1.0, px, py, th, s);
  T V = P[0] * (e.lag * e.lag) + P[1] * (e.con * e.con) + (2.0 * P[2]) * (1.0 - e.hc);
  if (pin_end) {
    const T rest = task.path->length() - s;
    V = V + P[0] * (rest * rest);
  }
  return V;
}

Jet7 path_stage_jet(const double* x, const double* u, double s, double vs, const PathTask& task,
                    const OcpSettings& st, bool pin_end, const PathNode& kappa) {
  return path_stage_t(Jet7::variable(x[kPoseX], 0), Jet7::variable(x[kPoseY], 1), Jet7::variable(x[kPoseTheta], 2),
                      Jet7::variable(u[0], 3), Jet7::variable(u[1], 4), Jet7::variable(s, 5),
                      Jet7::variable(vs, 6), task, st, pin_end, kappa);
}

Jet4 path_terminal_jet(const double* x, double s, const PathTask& task, const std::array<double, 3>& P,
                       bool pin_end) {
  return path_terminal_t(Jet4::variable(x[kPoseX], 0), Jet4::variable(x[kPoseY], 1),
                         Jet4::variable(x[kPoseTheta], 2), Jet4::variable(s, 3), task, P, pin_end);
}

Jet5 stage_jet(const double* x, const double* u, const RefPoint& r, const OcpSettings& s) {
  return stage_cost_t(Jet5::variable(x[kPoseX], 0), Jet5::variable(x[kPoseY], 1), Jet5::variable(x[kPoseTheta], 2),
                      Jet5::variable(u[0], 3), Jet5::variable(u[1], 4), r, s.Q, s.R);
}

Jet3 terminal_jet(const double* x, const RefPoint& r, const std::array<double, 3>& P) {
  return terminal_cost_t(Jet3::variable(x[kPoseX], 0), Jet3::variable(x[kPoseY], 1),
                         Jet3::variable(x[kPoseTheta], 2), r, P);
}

}  // namespace

double obstacle_node_radius(double r, const OcpSettings& s, double obstacle_speed) {
  r += s.obstacle_margin_m;
  if (!s.continuous_clearance) return r;
  const double vmax = std::max(std::fabs(s.u_min[0]), std::fabs(s.u_max[0]));
  const double L = vmax * s.dt_s;
  const double phi = std::max(std::fabs(s.u_min[1]), std::fabs(s.u_max[1])) * s.dt_s;
  const double rho = r + L * phi / 8.0;  // the sagitta of the robot's own arc (see the header)
  const double chord = (vmax + std::fabs(obstacle_speed)) * s.dt_s;  // of the path relative to the centre
  return std::sqrt(rho * rho + 0.25 * chord * chord);
}

double obstacle_reach(const Obstacle& o, double tau, const OcpSettings& s) {
  if (!(s.reach_cap_m > 0.0) || !o.bounded()) return 0.0;
  return std::min(s.reach_cap_m, o.accel_reach(s.continuous_clearance ? tau + s.dt_s : tau));
}

double obstacle_full_reach(const Obstacle& o, double tau) { return o.bounded() ? o.accel_reach(tau) : 0.0; }

double stop_radius(const Obstacle& o, double t_K, double v, const OcpSettings& s, double* d1, double* d2,
                   bool stamp_disc) {
  const double R = obstacle_node_radius(o.r, s, o.speed());
  if (d1) *d1 = 0.0;
  if (d2) *d2 = 0.0;
  if (!o.bounded()) return R;
  const MotionBounds mb = o.bounds();
  const double sigma = std::max(0.0, t_K - o.t);
  const double b = s.brake_limit(0);
  if (!std::isfinite(b)) return R + (stamp_disc ? mb.speed * sigma : Obstacle::accel_reach(mb, sigma));  // it stops at once
  const double eps = OcpSettings::kStopSpeedEps;
  const double q = std::sqrt(v * v + eps * eps);
  const double T = q / b, T1 = v / (b * q), T2 = eps * eps / (b * q * q * q);  // duration of the stop
  const double D = v * v / (2.0 * b), D1 = v / b, D2 = 1.0 / b;                  // its distance
  if (stamp_disc) {  // around the stamped position, which does not move
    if (d1) *d1 = D1 + mb.speed * T1;
    if (d2) *d2 = D2 + mb.speed * T2;
    return R + D + mb.speed * (sigma + T);
  }
  const double w = o.speed();
  const double tau = sigma + T;  // the obstacle's time since its stamp when the robot is at rest
  const double A = 0.5 * mb.accel * tau * tau + mb.velocity_error * tau;
  const double A1 = mb.accel * tau + mb.velocity_error, A2 = mb.accel;
  if (d1) *d1 = D1 + w * T1 + A1 * T1;
  if (d2) *d2 = D2 + w * T2 + A2 * T1 * T1 + A1 * T2;
  return R + D + w * T + A;
}

double obstacle_plan_reach(const Obstacle& o, double t0, const OcpSettings& s) {
  double m = obstacle_reach(o, t0 + (s.steps + 1) * s.dt_s, s);
  if (s.brake_aware && o.bounded()) {
    const int K = std::clamp(s.stop_node, 1, std::max(1, s.steps));
    const double vmax = std::max(std::fabs(s.u_min[0]), std::fabs(s.u_max[0]));
    // The form Ocp::update_radii() takes: around the stamped position (within
    // |v_o| (t0 - t) of the centre predicted at t0) when that disc is the smaller.
    const MotionBounds mb = o.bounds();
    const double s1 = std::max(0.0, t0 + (s.continuous_clearance ? 2 : 1) * s.dt_s - o.t);
    const bool stamp = mb.speed * s1 < Obstacle::accel_reach(mb, s1);
    const double drift = stamp ? o.speed() * std::max(0.0, t0 - o.t) : 0.0;
    m = std::max(m, stop_radius(o, t0 + K * s.dt_s, vmax, s, nullptr, nullptr, stamp) + drift -
                        obstacle_node_radius(o.r, s, o.speed()));
  }
  return m;
}

Ocp::Ocp(std::shared_ptr<const DiscreteModel> model, const OcpSettings& settings,
         std::vector<Obstacle> obstacles, int capacity, const PathTask* path)
    : model_(std::move(model)), s_(settings), obstacles_(std::move(obstacles)) {
  if (capacity < 0) throw std::invalid_argument("Ocp: capacity must be >= 0");
  active_.assign(obstacles_.size(), 1);
  if (capacity > static_cast<int>(obstacles_.size())) {
    obstacles_.resize(capacity, Obstacle{0.0, 0.0, 0.0});
    active_.resize(capacity, 0);
  }
  if (!model_) throw std::invalid_argument("Ocp: no model");
  if (model_->nx() < kPoseSize || model_->nu() != 2 || model_->heading_index() != kPoseTheta)
    throw std::invalid_argument("Ocp: model must have pose states (x, y, theta) first and 2 controls");
  if (s_.steps < 1) throw std::invalid_argument("Ocp: steps must be >= 1");
  L_.nx = model_->nx();
  L_.nu = model_->nu();
  work_next_.resize(L_.nx);
  work_hess_.resize((L_.nx + L_.nu) * (L_.nx + L_.nu));
  L_.N = s_.steps;
  L_.n_obstacles = static_cast<int>(obstacles_.size());
  L_.rate_rows = s_.has_accel_limits() && L_.N > 1;
  // A lag state follows its command at (u - v) / tau: where the drive limits
  // the acceleration, the rows |u_k - v_k| <= accel tau keep the plan within
  // what the lag model describes (the plant cuts a larger step short).
  L_.lag_rows = L_.rate_rows && (model_->lag_tau(0) > 0.0 || model_->lag_tau(1) > 0.0);
  if (L_.lag_rows && L_.nx < kPoseSize + L_.nu)
    throw std::invalid_argument("Ocp: a model with lag states needs one per control after the pose");
  if (!(s_.soft_obstacle_weight >= 0.0) || !std::isfinite(s_.soft_obstacle_weight))
    throw std::invalid_argument("Ocp: soft_obstacle_weight must be finite and >= 0");
  L_.slacks = s_.soft_obstacle_weight > 0.0 && L_.n_obstacles > 0;
  if (!(s_.progress_weight >= 0.0) || !std::isfinite(s_.progress_weight))
    throw std::invalid_argument("Ocp: progress_weight must be finite and >= 0");
  if (s_.brake_aware && s_.stop_node < 1) throw std::invalid_argument("Ocp: stop_node must be >= 1");
  if (s_.brake_aware && std::isfinite(s_.brake_limit(0)) && L_.n_obstacles > 0) {
    if (!(s_.brake_limit(0) > 0.0)) throw std::invalid_argument("Ocp: braking limit must be > 0");
    L_.stop = std::min(s_.stop_node, L_.N);
    if (model_->lag_tau(0) > 0.0 && L_.nx >= kPoseSize + L_.nu) {  // the lag state x_K's v
      L_.stop_v = L_.x(L_.stop) + kPoseSize;
      L_.stop_block = L_.stop;
      L_.stop_block_i = kPoseSize;
    } else {  // u_{K-1}'s v, reached at the end of its interval
      L_.stop_v = L_.u(L_.stop - 1);
      L_.stop_block = L_.stop - 1;
      L_.stop_block_i = L_.nx;
    }
  }
  if (path) {
    L_.progress = true;
    path_.path = path->path;
    set_path(*path);
  }
  // The slack variables are scaled so that their cost gradient is 100, not
  // the weight: Ipopt scales the objective by 100 / its largest gradient, and
  // a 1e8 entry shrank everything else by 1e-6 (ps-obst with noise: median 17
  // iterations instead of 9; with scaling, the same as hard rows). The price:
  // from deep inside an obstacle the solve may fail (the checked fallback then
  // decides, as with hard rows), where unscaled it found a way out.
  slack_unit_ = L_.slacks ? 100.0 / s_.soft_obstacle_weight : 0.0;
  for (int i = 0; i < 2; ++i)
    if (!(s_.accel[i] > 0.0)) throw std::invalid_argument("Ocp: acceleration limits must be > 0 (or +inf)");
  for (std::size_t j = 0; j < obstacles_.size(); ++j) {
    const Obstacle& o = obstacles_[j];
    if (active_[j]) {
      const std::string why = why_invalid(o);
      if (!why.empty()) throw std::invalid_argument("Ocp: obstacle " + std::to_string(j) + ": " + why);
    }
    node_radius_.push_back(active_[j] ? obstacle_node_radius(o.r, s_, o.speed()) : 0.0);
  }
  if (s_.stabilizer == Stabilizer::TerminalCost)
    for (int i = 0; i < 3; ++i) P_[i] = s_.terminal_factor * s_.Q[i];
  Pn_ = P_;

  x0_.assign(L_.nx, 0.0);
  stop_extra_.assign(L_.n_obstacles, 0.0);
  stamp_disc_.assign(L_.n_obstacles, 0);
  brake_K_ = s_.brake_aware ? std::min(s_.stop_node, L_.N) : 0;
  node_r_.assign(static_cast<std::size_t>(L_.n_obstacles) * (L_.N + 1), 0.0);
  for (int j = 0; j < L_.n_obstacles; ++j) {
    if (!active_[j]) park(j);
    update_radii(j);
  }
  refs_.assign(L_.N + 1, RefPoint{});
  if (L_.progress) {
    path_jet_.resize(L_.N);
    node_.assign(L_.N, PathNode{});
  }
  dyn_next_.assign(L_.N * L_.nx, 0.0);
  dyn_jac_.assign(L_.N * L_.nx * L_.nz(), 0.0);
  dyn_hess_.assign(L_.N * L_.nx * L_.nz() * L_.nz(), 0.0);
}

void Ocp::set_path(const PathTask& task) {
  if (!L_.progress) throw std::invalid_argument("Ocp: set_path on a problem built without a path");
  if (!task.path) throw std::invalid_argument("Ocp: no path");
  if (path_.path && path_.path->closed() != task.path->closed())
    throw std::invalid_argument("Ocp: set_path: open and closed paths need a new problem");
  if (!(task.speed > 0.0) || !std::isfinite(task.speed)) throw std::invalid_argument("Ocp: path speed must be > 0");
  const double vmax = task.reverse ? -s_.u_min[0] : s_.u_max[0];
  if (!(vmax > 0.0))
    throw std::invalid_argument(task.reverse ? "Ocp: a reverse path needs a negative lower speed limit"
                                             : "Ocp: a path needs a positive upper speed limit");
  path_ = task;
  // The progress rate may exceed the speed limit a little: |dC/ds| is not
  // exactly 1, and an upper bound the robot cannot reach would only be slack.
  vs_max_ = vmax;
  path_.speed = std::min(task.speed, vmax);
  set_progress_start(s0_);
}

void Ocp::set_progress_start(double s0) {
  s0_ = path_.path && !path_.path->closed() ? std::clamp(s0, 0.0, path_.path->length()) : s0;
  pin_from_ = L_.N + 1;
  if (path_.path && !path_.path->closed())
    for (int k = 0; k <= L_.N; ++k)
      if (nominal_progress(k) >= path_.path->length()) {
        pin_from_ = k;
        break;
      }
}

// s_0 advanced k intervals at the desired speed (the speed at each s reached).
double Ocp::nominal_progress(int k) const {
  double s = s0_;
  for (int i = 0; i < k; ++i) s += s_.dt_s * std::min(path_.speed_at(s), path_.speed);
  return s;
}

void Ocp::set_curvatures(const double* z) {
  if (!L_.progress) return;
  const Path& path = *path_.path;
  // Is the path ahead blocked: the path at a node's nominal progress
  // (nominal_progress(k), what the task asks for) inside an obstacle's node radius at
  // that node's time? From the nominal progress, not z's: a plan that stopped
  // in front of an obstacle has all its s_k there, outside it.
  bool blocked = false, blocked_end = false;
  double nominal = s0_;  // nominal_progress(k), advanced with k
  for (int k = 1; k <= L_.N; ++k) {
    nominal += s_.dt_s * std::min(path_.speed_at(nominal), path_.speed);
    const double sn = path.closed() ? nominal : std::min(nominal, path.length());
    const Path::Pose q = path.pose(sn);
    for (int j = 0; j < L_.n_obstacles; ++j)
      if (active_[j] && std::hypot(q.x - centre_x(j, k), q.y - centre_y(j, k)) < node_radius(j, k)) {
        blocked = true;
        blocked_end = blocked_end || k == L_.N;
      }
  }
  for (int i = 0; i < 3; ++i)
    Pn_[i] = blocked_end && !pinned(L_.N) ? std::min(P_[i], kBlockedTerminalFactor * s_.Q[i]) : P_[i];
  for (int k = 0; k < L_.N; ++k) {
    node_[k].kappa = path.pose(z[L_.ps(k)]).kappa;
    node_[k].speed = std::min(path_.speed_at(z[L_.ps(k)]), path_.speed);
    node_[k].progress_weight = blocked ? kBlockedProgressFactor * s_.progress_weight : s_.progress_weight;
  }
}

void Ocp::init_progress(double* z) const {
  if (!L_.progress) return;
  double s = s0_;
  for (int k = 0; k <= L_.N; ++k) {
    double vs = path_.speed;
    if (!path_.path->closed()) vs = std::min(vs, (path_.path->length() - s) / s_.dt_s);
    z[L_.ps(k)] = s;
    if (k < L_.N) z[L_.pv(k)] = std::max(0.0, vs);
    s += s_.dt_s * std::max(0.0, vs);
  }
}

double Ocp::path_stage_cost(const double* x, const double* u, double s, double vs, int k) const {
  return path_stage_t(x[kPoseX], x[kPoseY], x[kPoseTheta], u[0], u[1], s, vs, path_, s_, pinned(k), node_[k]);
}

double Ocp::path_terminal_cost(const double* x, double s) const {
  return path_terminal_t(x[kPoseX], x[kPoseY], x[kPoseTheta], s, path_, Pn_, pinned(L_.N));
}

void Ocp::set_slot(int j, const Obstacle& o) {
  const std::string why = why_invalid(o);
  if (!why.empty()) throw std::invalid_argument("Ocp: obstacle: " + why);
  obstacles_.at(j) = o;
  active_[j] = 1;
  node_radius_[j] = obstacle_node_radius(o.r, s_, o.speed());
  update_radii(j);
}

void Ocp::set_time(double t0) {
  t0_ = t0;
  for (int j = 0; j < L_.n_obstacles; ++j) update_radii(j);
}

void Ocp::update_radii(int j) {
  double* r = &node_r_[static_cast<std::size_t>(j) * (L_.N + 1)];
  const Obstacle& o = obstacles_[j];
  for (int k = 0; k <= L_.N; ++k) r[k] = node_radius_[j] + (active_[j] ? obstacle_reach(o, t0_ + k * s_.dt_s, s_) : 0.0);
  stop_extra_[j] = 0.0;
  stamp_disc_[j] = 0;
  if (!s_.brake_aware || !active_[j] || !o.bounded()) return;
  // Brake-aware: nodes before the stop keep the whole reach (at the next
  // node's time with between-nodes clearance, as obstacle_reach()), the stop
  // node stop_radius() (here at v = 0; its row takes z's speed), plus what
  // the capped reach keeps beyond it (room the later nodes count on).
  const int K = brake_K_;
  const int next = s_.continuous_clearance ? 1 : 0;
  const MotionBounds mb = o.bounds();
  const double s1 = std::max(0.0, t0_ + (1 + next) * s_.dt_s - o.t);  // node 1's row's time since the stamp
  if (mb.speed * s1 < Obstacle::accel_reach(mb, s1)) {
    // An old stamp: the top-speed disc around the stamped position is the
    // smaller, at every later time too (its ratio to the reach only falls).
    stamp_disc_[j] = 1;
    for (int k = 1; k < K; ++k) r[k] = node_radius_[j] + mb.speed * std::max(0.0, t0_ + (k + next) * s_.dt_s - o.t);
    r[K] = stop_radius(o, t0_ + K * s_.dt_s, 0.0, s_, nullptr, nullptr, true);
    return;
  }
  for (int k = 1; k < K; ++k)
    r[k] = std::max(r[k], node_radius_[j] + obstacle_full_reach(o, t0_ + (k + next) * s_.dt_s));
  const double rho0 = stop_radius(o, t0_ + K * s_.dt_s, 0.0, s_);
  stop_extra_[j] = std::max(0.0, r[K] - rho0);
  r[K] = rho0 + stop_extra_[j];
}

double Ocp::row_radius(int j, int k, const double* z) const {
  if (k != L_.stop || !active_[j] || !obstacles_[j].bounded()) return node_radius(j, k);
  return stop_radius(obstacles_[j], t0_ + k * s_.dt_s, z[L_.stop_v], s_, nullptr, nullptr, stamp_disc(j)) + stop_extra_[j];
}

// An inactive slot's row keeps its bounds (Ipopt, warm_start_same_structure,
// fixes which rows have finite bounds at the first solve: a row made free and
// later bounded again would be silently ignored) and its Jacobian entries, but
// its value is the constant kParkedRow (plus its slack): it always holds, with
// zero gradient and curvature. (A far-away point obstacle instead, 50 m off,
// made a cold solve that converges in 22 iterations without it hit max_iter.)
void Ocp::park(int j) {
  obstacles_[j] = Obstacle{x0_[kPoseX], x0_[kPoseY], 0.0};  // static: the same at every node
  node_radius_[j] = 0.0;
  if (!node_r_.empty()) update_radii(j);
}

void Ocp::clear_slot(int j) {
  active_.at(j) = 0;
  park(j);
}

std::vector<Obstacle> Ocp::obstacles() const {
  std::vector<Obstacle> out;
  for (std::size_t j = 0; j < obstacles_.size(); ++j)
    if (active_[j]) out.push_back(obstacles_[j]);
  return out;
}

void Ocp::set_obstacles(const std::vector<Obstacle>& obstacles) {
  if (static_cast<int>(obstacles.size()) > capacity())
    throw std::invalid_argument("Ocp::set_obstacles: more obstacles than slots; build a new Ocp");
  for (int j = 0; j < capacity(); ++j) {
    if (j < static_cast<int>(obstacles.size())) set_slot(j, obstacles[j]);
    else clear_slot(j);
  }
}

void Ocp::set_initial_state(const double* x0) {
  std::copy(x0, x0 + L_.nx, x0_.begin());
  for (int j = 0; j < capacity(); ++j)
    if (!active_[j]) park(j);
}

void Ocp::set_previous_control(const double* u_prev) {
  have_u_prev_ = u_prev != nullptr;
  if (u_prev) std::copy(u_prev, u_prev + 2, u_prev_.begin());
}

void Ocp::bounds(double* z_l, double* z_u, double* g_l, double* g_u) const {
  std::fill(z_l, z_l + L_.n_vars(), -kInf);
  std::fill(z_u, z_u + L_.n_vars(), kInf);
  for (int i = 0; i < L_.nx; ++i) z_l[L_.x(0) + i] = z_u[L_.x(0) + i] = x0_[i];
  std::fill(z_l + L_.n_vars() - L_.n_slacks(), z_l + L_.n_vars(), 0.0);  // slacks >= 0
  for (int k = 0; k < L_.N; ++k)
    for (int i = 0; i < L_.nu; ++i) {
      z_l[L_.u(k) + i] = s_.u_min[i];
      z_u[L_.u(k) + i] = s_.u_max[i];
    }
  // The first control within accel dt of the last command sent (kept inside
  // the box, which always holds it: it was sent clipped), and within the lag
  // bound of the achieved value (lag_bound() keeps the two intersecting).
  for (int i = 0; i < L_.nu; ++i) {
    const Interval u0 = first_control_range(i);
    z_l[L_.u(0) + i] = u0.lo;
    z_u[L_.u(0) + i] = u0.hi;
    if (L_.lag_rows && model_->lag_tau(i) > 0.0) {
      const double b = lag_bound(i), v0 = x0_[kPoseSize + i];
      z_l[L_.u(0) + i] = std::max(u0.lo, v0 - b);
      z_u[L_.u(0) + i] = std::min(u0.hi, v0 + b);
    }
  }
  if (L_.progress) {
    const double s_hi = path_.path->closed() ? kInf : path_.path->length();
    for (int k = 0; k <= L_.N; ++k) {
      z_l[L_.ps(k)] = k == 0 ? s0_ : -kInf;
      z_u[L_.ps(k)] = k == 0 ? s0_ : s_hi;
      if (k < L_.N) {
        z_l[L_.pv(k)] = 0.0;
        z_u[L_.pv(k)] = vs_max_;
      }
    }
    for (int k = 0; k < L_.N; ++k) g_l[L_.g_prog(k)] = g_u[L_.g_prog(k)] = 0.0;
  }
  std::fill(g_l, g_l + L_.n_dyn(), 0.0);
  std::fill(g_u, g_u + L_.n_dyn(), 0.0);
  const int obs_end = L_.n_dyn() + L_.N * L_.n_obstacles;
  std::fill(g_l + L_.n_dyn(), g_l + obs_end, 0.0);  // inactive slots too (see park())
  std::fill(g_u + L_.n_dyn(), g_u + obs_end, kInf);
  for (int k = 1; k < L_.N && L_.rate_rows; ++k)
    for (int i = 0; i < L_.nu; ++i) {
      const double d = std::isfinite(s_.accel[i]) ? s_.accel[i] * s_.dt_s : kInf;
      g_l[L_.g_rate(k) + i] = -d;
      g_u[L_.g_rate(k) + i] = d;
    }
  for (int k = 1; k < L_.N && L_.lag_rows; ++k)
    for (int i = 0; i < L_.nu; ++i) {
      const double b = lag_bound(i);
      g_l[L_.g_lag(k) + i] = -b;
      g_u[L_.g_lag(k) + i] = b;
    }
}

// u_0's range before the lag rows: the box, and accel dt around the last command sent.
Ocp::Interval Ocp::first_control_range(int i) const {
  Interval r{s_.u_min[i], s_.u_max[i]};
  if (have_u_prev_ && std::isfinite(s_.accel[i])) {
    const double d = s_.accel[i] * s_.dt_s;
    r.lo = std::clamp(u_prev_[i] - d, s_.u_min[i], s_.u_max[i]);
    r.hi = std::clamp(u_prev_[i] + d, s_.u_min[i], s_.u_max[i]);
  }
  return r;
}

double Ocp::lag_bound(int i) const {
  const double tau = model_->lag_tau(i);
  if (!L_.lag_rows || !(tau > 0.0) || !std::isfinite(s_.accel[i])) return kInf;
  const Interval u0 = first_control_range(i);
  const double v0 = x0_[kPoseSize + i];
  const double gap = std::max({0.0, u0.lo - v0, v0 - u0.hi});  // distance from v0 to u_0's range
  // Plus the gap, not the larger of the two: u_0's range must keep a width
  // (equal bounds would make Ipopt treat u_0 as fixed, another structure).
  return s_.accel[i] * tau + gap;
}

double Ocp::stage_cost(const double* x, const double* u, const RefPoint& r) const {
  return stage_cost_t(x[kPoseX], x[kPoseY], x[kPoseTheta], u[0], u[1], r, s_.Q, s_.R);
}

double Ocp::terminal_cost(const double* x, const RefPoint& r) const {
  return terminal_cost_t(x[kPoseX], x[kPoseY], x[kPoseTheta], r, P_);
}

double Ocp::objective(const double* z) const {
  double J = 0.0;
  for (int i = L_.n_vars() - L_.n_slacks(); i < L_.n_vars(); ++i) J += s_.soft_obstacle_weight * slack_unit_ * z[i];
  if (L_.progress) {
    for (int k = 0; k < L_.N; ++k) J += path_stage_cost(z + L_.x(k), z + L_.u(k), z[L_.ps(k)], z[L_.pv(k)], k);
    return J + path_terminal_cost(z + L_.x(L_.N), z[L_.ps(L_.N)]);
  }
  for (int k = 0; k < L_.N; ++k) J += stage_cost(z + L_.x(k), z + L_.u(k), refs_[k]);
  return J + terminal_cost(z + L_.x(L_.N), refs_[L_.N]);
}

void Ocp::init_slacks(double* z) const {
  for (int k = 1; k <= L_.N && L_.slacks; ++k)
    for (int j = 0; j < L_.n_obstacles; ++j) {
      if (!active_[j]) {
        z[L_.s(k, j)] = 0.0;
        continue;
      }
      const double dx = z[L_.x(k)] - centre_x(j, k), dy = z[L_.x(k) + 1] - centre_y(j, k);
      const double R = row_radius(j, k, z);
      const double need = R * R - dx * dx - dy * dy;
      z[L_.s(k, j)] = need > 0.0 ? need / slack_unit_ : 0.0;
    }
}

double Ocp::max_slack(const double* z) const {
  double m = 0.0;
  for (int k = 1; k <= L_.N && L_.slacks; ++k)
    for (int j = 0; j < L_.n_obstacles; ++j)
      if (active_[j]) {
        // Entering the reach (node_radius() beyond base_node_radius()) is
        // room not kept, not an obstacle entered: only the slack beyond it counts.
        const double R = row_radius(j, k, z), R0 = node_radius_[j];
        m = std::max(m, z[L_.s(k, j)] * slack_unit_ - (R * R - R0 * R0));
      }
  return m;
}

void Ocp::gradient(const double* z, double* grad) const {
  std::fill(grad, grad + L_.n_vars(), 0.0);
  std::fill(grad + L_.n_vars() - L_.n_slacks(), grad + L_.n_vars(), s_.soft_obstacle_weight * slack_unit_);
  if (L_.progress) {
    for (int k = 0; k < L_.N; ++k) {
      const Jet7 l = path_stage_jet(z + L_.x(k), z + L_.u(k), z[L_.ps(k)], z[L_.pv(k)], path_, s_, pinned(k), node_[k]);
      for (int i = 0; i < 3; ++i) grad[L_.x(k) + i] += l.g[i];
      for (int i = 0; i < 2; ++i) grad[L_.u(k) + i] += l.g[3 + i];
      grad[L_.ps(k)] += l.g[5];
      grad[L_.pv(k)] += l.g[6];
    }
    const Jet4 vf = path_terminal_jet(z + L_.x(L_.N), z[L_.ps(L_.N)], path_, Pn_, pinned(L_.N));
    for (int i = 0; i < 3; ++i) grad[L_.x(L_.N) + i] += vf.g[i];
    grad[L_.ps(L_.N)] += vf.g[3];
    return;
  }
  for (int k = 0; k < L_.N; ++k) {
    const Jet5 l = stage_jet(z + L_.x(k), z + L_.u(k), refs_[k], s_);
    for (int i = 0; i < 3; ++i) grad[L_.x(k) + i] += l.g[i];
    for (int i = 0; i < 2; ++i) grad[L_.u(k) + i] += l.g[3 + i];
  }
  const Jet3 vf = terminal_jet(z + L_.x(L_.N), refs_[L_.N], P_);
  for (int i = 0; i < 3; ++i) grad[L_.x(L_.N) + i] += vf.g[i];
}

void Ocp::constraints(const double* z, double* g) const {
  const int nx = L_.nx;
  double* next = work_next_.data();
  for (int k = 0; k < L_.N; ++k) {
    model_->step(z + L_.x(k), z + L_.u(k), next);
    for (int i = 0; i < nx; ++i) g[L_.g_dyn(k) + i] = next[i] - z[L_.x(k + 1) + i];
  }
  for (int k = 1; k <= L_.N; ++k)
    for (int j = 0; j < L_.n_obstacles; ++j) {
      const double dx = z[L_.x(k)] - centre_x(j, k), dy = z[L_.x(k) + 1] - centre_y(j, k);
      const double R = active_[j] ? row_radius(j, k, z) : 0.0;
      g[L_.g_obs(k, j)] = !active_[j] ? kParkedRow
                          : dx * dx + dy * dy - R * R + (L_.slacks ? slack_unit_ * z[L_.s(k, j)] : 0.0);
    }
  for (int k = 1; k < L_.N && L_.rate_rows; ++k)
    for (int i = 0; i < L_.nu; ++i) g[L_.g_rate(k) + i] = z[L_.u(k) + i] - z[L_.u(k - 1) + i];
  for (int k = 1; k < L_.N && L_.lag_rows; ++k)
    for (int i = 0; i < L_.nu; ++i) g[L_.g_lag(k) + i] = z[L_.u(k) + i] - z[L_.x(k) + kPoseSize + i];
  for (int k = 0; k < L_.N && L_.progress; ++k)
    g[L_.g_prog(k)] = z[L_.ps(k)] + s_.dt_s * z[L_.pv(k)] - z[L_.ps(k + 1)];
}

void Ocp::jacobian_structure(int* rows, int* cols) const {
  int n = 0;
  for (int k = 0; k < L_.N; ++k)
    for (int i = 0; i < L_.nx; ++i) {
      for (int c = 0; c < L_.nz(); ++c) {  // dF_i/d(x_k, u_k)
        rows[n] = L_.g_dyn(k) + i;
        cols[n++] = L_.x(k) + c;
      }
      rows[n] = L_.g_dyn(k) + i;  // -x_{k+1,i}
      cols[n++] = L_.x(k + 1) + i;
    }
  for (int k = 1; k <= L_.N; ++k)
    for (int j = 0; j < L_.n_obstacles; ++j)
    {
      for (int c = 0; c < 2; ++c) {  // d/dx_k, d/dy_k
        rows[n] = L_.g_obs(k, j);
        cols[n++] = L_.x(k) + c;
      }
      if (L_.slacks) {  // d/ds_kj
        rows[n] = L_.g_obs(k, j);
        cols[n++] = L_.s(k, j);
      }
      if (k == L_.stop) {  // d/dv at the stop node (brake-aware)
        rows[n] = L_.g_obs(k, j);
        cols[n++] = L_.stop_v;
      }
    }
  for (int k = 1; k < L_.N && L_.rate_rows; ++k)
    for (int i = 0; i < L_.nu; ++i) {  // u_k,i - u_{k-1},i
      rows[n] = L_.g_rate(k) + i;
      cols[n++] = L_.u(k) + i;
      rows[n] = L_.g_rate(k) + i;
      cols[n++] = L_.u(k - 1) + i;
    }
  for (int k = 1; k < L_.N && L_.lag_rows; ++k)
    for (int i = 0; i < L_.nu; ++i) {  // u_k,i - v_k,i
      rows[n] = L_.g_lag(k) + i;
      cols[n++] = L_.u(k) + i;
      rows[n] = L_.g_lag(k) + i;
      cols[n++] = L_.x(k) + kPoseSize + i;
    }
  for (int k = 0; k < L_.N && L_.progress; ++k)
    for (int c : {L_.ps(k), L_.pv(k), L_.ps(k + 1)}) {  // s_k + dt v_s,k - s_{k+1}
      rows[n] = L_.g_prog(k);
      cols[n++] = c;
    }
  if (n != L_.nnz_jac()) throw std::logic_error("Ocp: Jacobian structure count mismatch");
}

void Ocp::ensure_derivatives(const double* z) {
  if (derivs_valid_) return;
  const int nx = L_.nx, nz = L_.nz();
  for (int k = 0; k < L_.N; ++k)
    model_->step_derivatives(z + L_.x(k), z + L_.u(k), &dyn_next_[k * nx],
                             &dyn_jac_[k * nx * nz], &dyn_hess_[k * nx * nz * nz]);
  derivs_valid_ = true;
}

void Ocp::jacobian_values(const double* z, double* vals) {
  ensure_derivatives(z);
  const int nx = L_.nx, nz = L_.nz();
  int n = 0;
  for (int k = 0; k < L_.N; ++k)
    for (int i = 0; i < nx; ++i) {
      for (int c = 0; c < nz; ++c) vals[n++] = dyn_jac_[(k * nx + i) * nz + c];
      vals[n++] = -1.0;
    }
  for (int k = 1; k <= L_.N; ++k)
    for (int j = 0; j < L_.n_obstacles; ++j) {
      const double a = active_[j] ? 2.0 : 0.0;  // an inactive slot's row is constant
      vals[n++] = a * (z[L_.x(k)] - centre_x(j, k));
      vals[n++] = a * (z[L_.x(k) + 1] - centre_y(j, k));
      if (L_.slacks) vals[n++] = active_[j] ? slack_unit_ : 0.0;  // an inactive slack is decoupled
      if (k == L_.stop) {
        double d1 = 0.0;
        if (active_[j] && obstacles_[j].bounded()) {
          const double R =
              stop_radius(obstacles_[j], t0_ + k * s_.dt_s, z[L_.stop_v], s_, &d1, nullptr, stamp_disc(j)) + stop_extra_[j];
          d1 = -2.0 * R * d1;
        }
        vals[n++] = d1;
      }
    }
  for (int k = 1; k < L_.N && L_.rate_rows; ++k)
    for (int i = 0; i < L_.nu; ++i) {
      vals[n++] = 1.0;
      vals[n++] = -1.0;
    }
  for (int k = 1; k < L_.N && L_.lag_rows; ++k)
    for (int i = 0; i < L_.nu; ++i) {
      vals[n++] = 1.0;
      vals[n++] = -1.0;
    }
  for (int k = 0; k < L_.N && L_.progress; ++k) {
    vals[n++] = 1.0;
    vals[n++] = s_.dt_s;
    vals[n++] = -1.0;
  }
}

// The Hessian of the Lagrangian is block diagonal: one dense (nx+nu) block per
// interval (stage cost, gap multipliers times model Hessians, obstacle rows of
// node k) and an nx block for x_N; the slacks enter linearly (no entries).
// Only the lower triangles are filled, row by row.
void Ocp::hessian_structure(int* rows, int* cols) const {
  int n = 0;
  for (int k = 0; k <= L_.N; ++k) {
    const int size = k < L_.N ? L_.nz() : L_.nx;
    for (int i = 0; i < size; ++i)
      for (int c = 0; c <= i; ++c) {
        rows[n] = L_.x(k) + i;
        cols[n++] = L_.x(k) + c;
      }
  }
  // Path following: s_k and v_s,k against the pose and controls of their
  // block, then against each other (lower triangle: they come after x_N).
  for (int k = 0; k <= L_.N && L_.progress; ++k) {
    const int base[5] = {L_.x(k), L_.x(k) + 1, L_.x(k) + 2, L_.u(k), L_.u(k) + 1};
    const int nb = k < L_.N ? 5 : 3;
    for (int row : {L_.ps(k), L_.pv(k)}) {
      if (k == L_.N && row == L_.pv(k)) break;  // no v_s,N
      for (int c = 0; c < nb; ++c) {
        rows[n] = row;
        cols[n++] = base[c];
      }
      for (int c = L_.ps(k); c <= row; ++c) {
        rows[n] = row;
        cols[n++] = c;
      }
    }
  }
  if (n != L_.nnz_hess()) throw std::logic_error("Ocp: Hessian structure count mismatch");
}

void Ocp::hessian_values(const double* z, double obj_factor, const double* lambda, double* vals) {
  ensure_derivatives(z);
  const int nx = L_.nx, nz = L_.nz();
  double* H = work_hess_.data();
  int n = 0;
  for (int k = 0; k <= L_.N; ++k) {
    const int size = k < L_.N ? nz : nx;
    std::fill(H, H + size * size, 0.0);
    // Cost: pose entries map to block rows 0..2, controls to nx, nx+1.
    const int map[5] = {0, 1, 2, nx, nx + 1};
    if (k < L_.N && L_.progress) {
      const Jet7& l = path_jet_[k] =
          path_stage_jet(z + L_.x(k), z + L_.u(k), z[L_.ps(k)], z[L_.pv(k)], path_, s_, pinned(k), node_[k]);
      for (int a = 0; a < 5; ++a)
        for (int b = 0; b < 5; ++b) H[map[a] * size + map[b]] += obj_factor * l.hess(a, b);
    } else if (k == L_.N && L_.progress) {
      path_terminal_ = path_terminal_jet(z + L_.x(k), z[L_.ps(k)], path_, Pn_, pinned(L_.N));
      for (int a = 0; a < 3; ++a)
        for (int b = 0; b < 3; ++b) H[a * size + b] += obj_factor * path_terminal_.hess(a, b);
    } else if (k < L_.N) {
      const Jet5 l = stage_jet(z + L_.x(k), z + L_.u(k), refs_[k], s_);
      for (int a = 0; a < 5; ++a)
        for (int b = 0; b < 5; ++b) H[map[a] * size + map[b]] += obj_factor * l.hess(a, b);
    }
    if (k < L_.N) {
      for (int i = 0; i < nx; ++i) {
        const double lam = lambda[L_.g_dyn(k) + i];
        const double* Hi = &dyn_hess_[(k * nx + i) * nz * nz];
        for (int a = 0; a < nz * nz; ++a) H[a] += lam * Hi[a];
      }
    } else if (!L_.progress) {
      const Jet3 vf = terminal_jet(z + L_.x(k), refs_[k], P_);
      for (int a = 0; a < 3; ++a)
        for (int b = 0; b < 3; ++b) H[a * size + b] += obj_factor * vf.hess(a, b);
    }
    if (k >= 1)
      for (int j = 0; j < L_.n_obstacles; ++j) {
        if (!active_[j]) continue;  // a constant row
        const double lam = lambda[L_.g_obs(k, j)];
        H[0] += 2.0 * lam;
        H[size + 1] += 2.0 * lam;
      }
    if (k == L_.stop_block)  // the stop rows' -rho(v)^2: separable, on v's diagonal only
      for (int j = 0; j < L_.n_obstacles; ++j) {
        if (!active_[j] || !obstacles_[j].bounded()) continue;
        double d1 = 0.0, d2 = 0.0;
        const double R =
            stop_radius(obstacles_[j], t0_ + L_.stop * s_.dt_s, z[L_.stop_v], s_, &d1, &d2, stamp_disc(j)) + stop_extra_[j];
        const int i = L_.stop_block_i;
        H[i * size + i] += lambda[L_.g_obs(L_.stop, j)] * (-2.0) * (d1 * d1 + R * d2);
      }
    for (int i = 0; i < size; ++i)
      for (int c = 0; c <= i; ++c) vals[n++] = H[i * size + c];
  }
  // The progress entries, in hessian_structure()'s order (Jet variables: the
  // pose 0..2, controls 3, 4, s 5, v_s 6; terminal: the pose, s 3).
  for (int k = 0; k < L_.N && L_.progress; ++k) {
    const Jet7& l = path_jet_[k];
    for (int row : {5, 6}) {
      for (int c = 0; c < 5; ++c) vals[n++] = obj_factor * l.hess(row, c);
      for (int c = 5; c <= row; ++c) vals[n++] = obj_factor * l.hess(row, c);
    }
  }
  if (L_.progress) {
    for (int c = 0; c < 4; ++c) vals[n++] = obj_factor * path_terminal_.hess(3, c);
  }
}

}  // namespace nmpc
