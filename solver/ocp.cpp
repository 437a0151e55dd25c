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

Ocp::Ocp(std::shared_ptr<const DiscreteModel> model, const OcpSettings& settings,
         std::vector<Obstacle> obstacles, int capacity)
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

  x0_.assign(L_.nx, 0.0);
  for (int j = 0; j < L_.n_obstacles; ++j)
    if (!active_[j]) park(j);
  refs_.assign(L_.N + 1, RefPoint{});
  dyn_next_.assign(L_.N * L_.nx, 0.0);
  dyn_jac_.assign(L_.N * L_.nx * L_.nz(), 0.0);
  dyn_hess_.assign(L_.N * L_.nx * L_.nz() * L_.nz(), 0.0);
}

void Ocp::set_slot(int j, const Obstacle& o) {
  const std::string why = why_invalid(o);
  if (!why.empty()) throw std::invalid_argument("Ocp: obstacle: " + why);
  obstacles_.at(j) = o;
  active_[j] = 1;
  node_radius_[j] = obstacle_node_radius(o.r, s_, o.speed());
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
  for (int k = 0; k < L_.N; ++k) J += stage_cost(z + L_.x(k), z + L_.u(k), refs_[k]);
  for (int i = L_.n_vars() - L_.n_slacks(); i < L_.n_vars(); ++i) J += s_.soft_obstacle_weight * slack_unit_ * z[i];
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
      const double need = node_radius_[j] * node_radius_[j] - dx * dx - dy * dy;
      z[L_.s(k, j)] = need > 0.0 ? need / slack_unit_ : 0.0;
    }
}

double Ocp::max_slack(const double* z) const {
  double m = 0.0;
  for (int k = 1; k <= L_.N && L_.slacks; ++k)
    for (int j = 0; j < L_.n_obstacles; ++j)
      if (active_[j]) m = std::max(m, z[L_.s(k, j)]);
  return m * slack_unit_;
}

void Ocp::gradient(const double* z, double* grad) const {
  std::fill(grad, grad + L_.n_vars(), 0.0);
  for (int k = 0; k < L_.N; ++k) {
    const Jet5 l = stage_jet(z + L_.x(k), z + L_.u(k), refs_[k], s_);
    for (int i = 0; i < 3; ++i) grad[L_.x(k) + i] += l.g[i];
    for (int i = 0; i < 2; ++i) grad[L_.u(k) + i] += l.g[3 + i];
  }
  const Jet3 vf = terminal_jet(z + L_.x(L_.N), refs_[L_.N], P_);
  for (int i = 0; i < 3; ++i) grad[L_.x(L_.N) + i] += vf.g[i];
  std::fill(grad + L_.n_vars() - L_.n_slacks(), grad + L_.n_vars(), s_.soft_obstacle_weight * slack_unit_);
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
      g[L_.g_obs(k, j)] = !active_[j] ? kParkedRow
                          : dx * dx + dy * dy - node_radius_[j] * node_radius_[j] +
                                (L_.slacks ? slack_unit_ * z[L_.s(k, j)] : 0.0);
    }
  for (int k = 1; k < L_.N && L_.rate_rows; ++k)
    for (int i = 0; i < L_.nu; ++i) g[L_.g_rate(k) + i] = z[L_.u(k) + i] - z[L_.u(k - 1) + i];
  for (int k = 1; k < L_.N && L_.lag_rows; ++k)
    for (int i = 0; i < L_.nu; ++i) g[L_.g_lag(k) + i] = z[L_.u(k) + i] - z[L_.x(k) + kPoseSize + i];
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
    if (k < L_.N) {
      const Jet5 l = stage_jet(z + L_.x(k), z + L_.u(k), refs_[k], s_);
      const int map[5] = {0, 1, 2, nx, nx + 1};
      for (int a = 0; a < 5; ++a)
        for (int b = 0; b < 5; ++b) H[map[a] * size + map[b]] += obj_factor * l.hess(a, b);
      for (int i = 0; i < nx; ++i) {
        const double lam = lambda[L_.g_dyn(k) + i];
        const double* Hi = &dyn_hess_[(k * nx + i) * nz * nz];
        for (int a = 0; a < nz * nz; ++a) H[a] += lam * Hi[a];
      }
    } else {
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
    for (int i = 0; i < size; ++i)
      for (int c = 0; c <= i; ++c) vals[n++] = H[i * size + c];
  }
}

}  // namespace nmpc
