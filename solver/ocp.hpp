// Direct multiple-shooting transcription of the thesis OCP (eqs. 3.11-3.14).
//
// Decision vector z = (x_0, u_0, x_1, u_1, ..., u_{N-1}, x_N), x_0 fixed to the
// measured state by equal bounds. Constraints: the shooting gaps
// F(x_k, u_k) - x_{k+1} = 0 (k < N), the obstacle rows
// |p_k - o_j(t_k)|^2 - R_j^2 >= 0 (k = 1..N, every obstacle j, its centre
// predicted at the node's time t_k = t_0 + k dt: a constant per row, so the
// rows' derivatives keep their structure), and, with
// acceleration limits, the rate rows |u_k - u_{k-1}| <= accel dt (k = 1..N-1;
// u_0 against the last command sent is a bound), and, when the model has lag
// states (DiscreteModel::lag_tau), the lag rows |u_k - v_k| <= accel tau
// (k = 1..N-1; k = 0 a bound on u_0): see lag_bound(). All derivatives are
// exact; every index comes from OcpLayout.
//
// Soft obstacles (soft_obstacle_weight > 0, the default): every obstacle row
// has a slack s_kj >= 0 (after x_N in z; z holds s_kj / slack unit, unit 1),
// |p_k - o_j|^2 - R_j^2 + s_kj >= 0, and the cost gains weight * sum s_kj. An exact (L1) penalty: when a plan
// clear of every obstacle exists near the iterate and the weight exceeds the
// rows' multipliers, the solution is the hard one; when none exists (the
// plant drifted into a node's margin, an obstacle appeared close ahead, the
// robot is inside one) the solve still succeeds, with the plan that enters
// the obstacles least, instead of failing into a straight-line brake.
#pragma once

#include <array>
#include <cmath>
#include <limits>
#include <memory>
#include <string>
#include <vector>

#include "solver/model.hpp"
#include "solver/path.hpp"
#include "solver/reference.hpp"
#include "solver/world.hpp"

namespace nmpc {

// What makes point stabilization converge despite Brockett's obstruction
// (see README, "Stabilizing ingredient").
enum class Stabilizer {
  None,          // the plain thesis cost, no terminal term (for comparison)
  TerminalCost,  // terminal cost V_f(x_N) = x_e(N)' (P_factor Q) x_e(N)
};

struct OcpSettings {
  int steps = 20;      // N
  double dt_s = 0.25;  // interval length
  std::array<double, 3> Q{1, 1, 1};
  std::array<double, 2> R{1, 1};
  std::array<double, 2> u_min{-0.3, -0.7};  // (v m/s, omega rad/s)
  std::array<double, 2> u_max{0.6, 0.7};
  Stabilizer stabilizer = Stabilizer::TerminalCost;
  double terminal_factor = 1e4;  // P = terminal_factor * Q
  // Inflate r_o so that the continuous path between two feasible nodes stays
  // clear (chord and arc sagitta bound, see obstacle_node_radius()).
  bool continuous_clearance = true;
  // |u_k - u_{k-1}| <= accel * dt_s per control (m/s^2, rad/s^2); +inf: none.
  std::array<double, 2> accel{std::numeric_limits<double>::infinity(), std::numeric_limits<double>::infinity()};
  // The drive's braking limits (m/s^2, rad/s^2), which may be harder than
  // accel: how fast a brake ramps to zero (NaN: accel).
  std::array<double, 2> brake{std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::quiet_NaN()};
  double brake_limit(int i) const { return std::isnan(brake[i]) ? accel[i] : brake[i]; }
  // L1 penalty per m^2 of obstacle-row slack (see the top); 0: hard rows.
  double soft_obstacle_weight = 1e8;
  // Added to every r_o in the plan: room for what the model does not know
  // (the plant's path between ticks may differ from the predicted one).
  double obstacle_margin_m = 0.0;
  // Room for what a bounded obstacle (a person, a robot: Obstacle::bounds())
  // may do without telling: node k keeps min(reach_cap_m, accel_reach) more
  // from its predicted centre (obstacle_reach(); m; 0: none, the default: the
  // plan hugs the straight-line prediction; docs/controller.md, "Room for a
  // turn", for why it is off and what 0.8 does in a crowd).
  double reach_cap_m = 0.0;
  // Plans that know the brake (docs/controller.md, "Plans that know the
  // brake"): for every bounded obstacle, nodes 1..stop_node-1 keep its whole
  // reach (uncapped), and node stop_node, where the check of every outgoing
  // command begins its stop (fallback_intervals + 1: the check drives the
  // plan's intervals 0..fallback_intervals), keeps the robot's stopping
  // distance at brake_limit(0) from its speed there, plus what the obstacle
  // may cover while the robot stops (stop_radius()): a sufficient condition
  // for the check's passive-safety test, so the plan passes it by
  // construction instead of being refused. Off: the rows of before.
  bool brake_aware = false;
  int stop_node = 3;
  // Smoothing of |v| in the stop's duration T(v) = sqrt(v^2 + eps^2) / b (m/s).
  static constexpr double kStopSpeedEps = 0.03;
  // Path following: weight of (v_s - speed)^2, the progress rate against the task's speed.
  double progress_weight = 100.0;
  bool has_accel_limits() const { return std::isfinite(accel[0]) || std::isfinite(accel[1]); }
};

// Radius that nodes must keep from an obstacle centre (each node from the
// centre at that node's time) so that the path driven between two such nodes
// never comes closer than r to the moving centre.
//
// Static obstacle: the arc between the nodes is at most L = max|v| dt long and
// turns at most phi = max|omega| dt; it stays within L phi / 8 of its chord,
// and a chord of length <= L between two points at distance
// >= sqrt(rho^2 + (L/2)^2) from the centre stays at distance >= rho = r + L phi / 8.
//
// Moving obstacle (speed |v_o|, constant velocity): look at the path relative
// to the centre, q(t) = p(t) - o(t). Its end points are the two nodes measured
// against the centre at their own times, i.e. exactly what the rows
// constrain. o(t) is linear in t, so q'' = p'': the relative path bends no
// more than the arc does, and its deviation from its chord is bounded by the
// same max|p''| dt^2 / 8 = L phi / 8 (the sagitta term is unchanged). Only its
// chord is longer: |q(dt) - q(0)| <= (max|v| + |v_o|) dt. So the same bound
// holds with the chord length (max|v| + |v_o|) dt.
double obstacle_node_radius(double r, const OcpSettings& s, double obstacle_speed = 0.0);

// What a node at controller time tau keeps from o's predicted centre beyond
// obstacle_node_radius(): where o may be by then within its bounds without
// telling, 1/2 a s^2 from its stamp (Obstacle::accel_reach), capped at
// s.reach_cap_m (a plan cannot keep a person's 3 s reach: it would freeze in
// any crowd). Taken at tau + dt with between-nodes clearance: the path from
// the node before to this one then keeps the reach of every time on it (both
// ends keep at least the reach at this node's time, and the reach only
// grows). 0 for a static obstacle (no bounds): its rows are unchanged.
double obstacle_reach(const Obstacle& o, double tau, const OcpSettings& s);

// The whole reach of a bounded obstacle at controller time tau (uncapped;
// 0 for a static one): what the check of every outgoing command assumes.
double obstacle_full_reach(const Obstacle& o, double tau);

// The radius node s.stop_node keeps from o's centre predicted at that node's
// time t_K, as a function of the robot's speed v there (brake_aware):
//   rho(v) = R + d(v) + |v_o| T(v) + A(sigma + T(v))
// R = obstacle_node_radius(), b = s.brake_limit(0), d(v) = v^2 / (2 b) the
// stopping distance, T(v) = sqrt(v^2 + eps^2) / b its duration (|v| / b,
// smoothed), A(s) = 1/2 a s^2 + e s the obstacle's reach s after its stamp
// (Obstacle::accel_reach), sigma = t_K - its stamp. While the robot stops, it
// is within d(v) of p_K and the centre within |v_o| T of c(t_K), and the reach
// only grows: |p_K - c(t_K)| >= rho(v) keeps it out of may_cover() until at rest.
// b infinite (no limits): d = T = 0, rho = R + A(sigma). Static obstacle: R.
// d1, d2 (optional): d rho / dv, d^2 rho / dv^2.
// stamp_disc: the same against the disc around its stamped position grown by
// its top speed u: rho(v) = R + d(v) + u (sigma + T(v)) (Ocp::stamp_disc()).
double stop_radius(const Obstacle& o, double t_K, double v, const OcpSettings& s, double* d1 = nullptr,
                   double* d2 = nullptr, bool stamp_disc = false);

// The most any node's row keeps beyond obstacle_node_radius() for o, with
// node 0 at t0 (for pruning: obstacle_reach() at the horizon's end, and with
// brake_aware the stop row at the top speed).
double obstacle_plan_reach(const Obstacle& o, double t0, const OcpSettings& s);

// Path following: the constants of one node's stage cost for one solve (Ocp::set_curvatures()).
struct PathNode {
  double kappa = 0.0;            // curvature in omega_r
  double speed = 0.0;            // desired progress rate
  double progress_weight = 0.0;  // weight of (v_s - speed)^2
};

struct OcpLayout {
  int nx = 0, nu = 0, N = 0;
  int n_obstacles = 0;     // obstacle slots (rows per node); an inactive slot's rows are free
  bool rate_rows = false;  // acceleration limits: (N-1) nu rows after the obstacle rows
  bool lag_rows = false;   // acceleration limits and lag states: (N-1) nu rows after the rate rows
  bool slacks = false;     // soft obstacle rows: N n_obstacles slacks after x_N (and the progress block)
  // Path following: the progress s_k (k = 0..N) and its rate v_s,k (k < N)
  // after x_N, as (s_0, v_s0, s_1, v_s1, ..., s_N), and N progress rows
  // s_k + dt v_s,k - s_{k+1} = 0 after every other row.
  bool progress = false;
  // Plans that know the brake with a finite braking limit: node stop's
  // obstacle rows also depend on the robot's speed there, z[stop_v] (the
  // kinematic model: u_{stop-1}'s v, which the rate rows make reached by the
  // end of the interval; a lag model: x_stop's v): one more Jacobian entry per
  // row, and the Hessian's existing diagonal entry of that variable.
  int stop = 0;         // the stop node (1..N; 0: no speed-dependent rows)
  int stop_v = -1;      // index of the speed variable in z
  int stop_block = -1;  // the Hessian block (interval) holding stop_v, and its place in it
  int stop_block_i = -1;
  int nz() const { return nx + nu; }                // one interval block (x_k, u_k)
  int x(int k) const { return k * (nx + nu); }      // first index of x_k
  int u(int k) const { return k * (nx + nu) + nx; } // first index of u_k
  int n_progress() const { return progress ? 2 * N + 1 : 0; }
  int ps(int k) const { return N * (nx + nu) + nx + 2 * k; }      // s_k
  int pv(int k) const { return N * (nx + nu) + nx + 2 * k + 1; }  // v_s,k
  int n_slacks() const { return slacks ? N * n_obstacles : 0; }
  int s(int k, int j) const { return N * (nx + nu) + nx + n_progress() + (k - 1) * n_obstacles + j; }  // k = 1..N
  int n_vars() const { return N * (nx + nu) + nx + n_progress() + n_slacks(); }
  int n_dyn() const { return N * nx; }
  int n_rate() const { return rate_rows ? (N - 1) * nu : 0; }
  int n_lag() const { return lag_rows ? (N - 1) * nu : 0; }
  int n_prog_rows() const { return progress ? N : 0; }
  int n_cons() const { return n_dyn() + N * n_obstacles + n_rate() + n_lag() + n_prog_rows(); }
  int g_dyn(int k) const { return k * nx; }  // first gap row of interval k
  int g_obs(int k, int j) const { return n_dyn() + (k - 1) * n_obstacles + j; }  // k = 1..N
  int g_rate(int k) const { return n_dyn() + N * n_obstacles + (k - 1) * nu; }  // k = 1..N-1
  int g_lag(int k) const { return n_dyn() + N * n_obstacles + n_rate() + (k - 1) * nu; }  // k = 1..N-1
  int g_prog(int k) const { return n_dyn() + N * n_obstacles + n_rate() + n_lag() + k; }  // k = 0..N-1
  int nnz_jac() const {
    return N * nx * (nz() + 1) + N * n_obstacles * 2 + n_slacks() + 2 * n_rate() + 2 * n_lag() + 3 * n_prog_rows() +
           (stop > 0 ? n_obstacles : 0);
  }
  // Path following adds, per interval, s_k and v_s,k against the pose and
  // controls of block k and each other (13), and s_N against x_N's pose (4).
  int nnz_hess_progress() const { return progress ? 13 * N + 4 : 0; }
  int nnz_hess() const { return N * nz() * (nz() + 1) / 2 + nx * (nx + 1) / 2 + nnz_hess_progress(); }
};

class Ocp {
 public:
  // capacity: obstacle slots (at least obstacles.size()); the first
  // obstacles.size() slots hold the obstacles, the others are inactive.
  // path: a path-following problem (the progress block and rows, and the
  // path cost below instead of the reference's); null: the thesis OCP.
  Ocp(std::shared_ptr<const DiscreteModel> model, const OcpSettings& settings,
      std::vector<Obstacle> obstacles, int capacity = 0, const PathTask* path = nullptr);

  const OcpLayout& layout() const { return L_; }
  const OcpSettings& settings() const { return s_; }
  const DiscreteModel& model() const { return *model_; }
  // Obstacle slots: the structure is fixed; an inactive slot's rows are the
  // constant kParkedRow >= 0 (they always hold: multipliers 0, slacks 0).
  static constexpr double kParkedRow = 1.0;
  int capacity() const { return L_.n_obstacles; }
  bool active(int j) const { return active_[j] != 0; }
  const Obstacle& slot(int j) const { return obstacles_[j]; }
  void set_slot(int j, const Obstacle& o);
  void clear_slot(int j);
  // The active slots' obstacles (for tests and telemetry).
  std::vector<Obstacle> obstacles() const;
  // Puts obstacles in the first slots and clears the others (no more than capacity()).
  void set_obstacles(const std::vector<Obstacle>& obstacles);
  // Slot j's radius at node k (k = 0..N): obstacle_node_radius() plus
  // obstacle_reach() at the node's time (set_time()); what its rows use.
  double node_radius(int j, int k) const { return node_r_[j * (L_.N + 1) + k]; }
  // Without the reach: the same at every node.
  double base_node_radius(int j) const { return node_radius_[j]; }
  // What slot j's row at node k keeps at z (the stop node's depends on z's
  // speed there: stop_radius(); elsewhere node_radius()).
  double row_radius(int j, int k, const double* z) const;

  // Controller time of node 0 (the time of x_0); node k is at t0 + k dt, and
  // its obstacle rows use each obstacle's centre predicted at that time.
  void set_time(double t0);
  double time() const { return t0_; }
  // The centre node k's row of slot j is against: the obstacle's centre
  // predicted at the node's time (the parked position for an inactive slot),
  // or, for a brake-aware row that uses the top-speed disc (stamp_disc()),
  // where it was at its stamp.
  double centre_x(int j, int k) const { return stamp_row(j, k) ? obstacles_[j].x : obstacles_[j].x_at(t0_ + k * s_.dt_s); }
  double centre_y(int j, int k) const { return stamp_row(j, k) ? obstacles_[j].y : obstacles_[j].y_at(t0_ + k * s_.dt_s); }
  // Brake-aware rows (nodes 1..stop node) of slot j use the disc around the
  // obstacle's stamped position grown by its top speed (Obstacle::may_cover's
  // second disc) instead of the reach around its predicted centre: when its
  // stamp is old enough that that disc is the smaller one already at node 1's
  // row (speed s < 1/2 a s^2 + dv s; it then stays smaller).
  bool stamp_disc(int j) const { return stamp_disc_[j] != 0; }
  bool stamp_row(int j, int k) const { return stamp_disc_[j] != 0 && k >= 1 && k <= brake_K_; }

  // Per-solve inputs: measured state (nx) and reference at nodes 0..N, and the
  // last command sent (u_0 may differ from it by at most accel dt; nullptr: free).
  void set_initial_state(const double* x0);
  void set_previous_control(const double* u_prev);
  const double* initial_state() const { return x0_.data(); }
  std::vector<RefPoint>& refs() { return refs_; }
  const std::vector<RefPoint>& refs() const { return refs_; }

  void bounds(double* z_l, double* z_u, double* g_l, double* g_u) const;
  // The lag rows' bound for control i this solve: accel_i tau_i (the drive
  // can follow a command that far from the achieved value without its
  // acceleration limit cutting the first-order lag short), or more when the
  // measured state is further than that from every u_0 the other bounds allow
  // (a blocked wheel, an estimate off): then that distance is added, and
  // holding u_0 keeps every row feasible, since the lag only brings v_k closer
  // to a held command. +inf
  // when the control has no lag state or no acceleration limit.
  double lag_bound(int i) const;
  double objective(const double* z) const;
  // Largest obstacle-row slack of z (m^2; 0 with hard rows): > 0, the plan enters an obstacle's node radius
  // (base_node_radius(): slack within a bounded obstacle's reach, R_k^2 - R_0^2, does not count).
  double max_slack(const double* z) const;
  // Sets z's slacks to the least that makes its obstacle rows hold (a start
  // that is feasible for them; 0 where a node is clear).
  void init_slacks(double* z) const;
  void gradient(const double* z, double* grad) const;
  void constraints(const double* z, double* g) const;
  void jacobian_structure(int* rows, int* cols) const;
  void jacobian_values(const double* z, double* vals);
  void hessian_structure(int* rows, int* cols) const;
  void hessian_values(const double* z, double obj_factor, const double* lambda, double* vals);
  // The point z changed: cached model derivatives are stale.
  void invalidate() { derivs_valid_ = false; }

  // Path following (layout().progress). The cost, per node k < N, with the
  // path C at s_k, its unit tangent t, curvature kappa, the direction sign
  // sigma (-1: reverse, the robot faces -t), e = p_k - C(s_k):
  //   Q0 (t . e)^2                     lag error
  // + Q1 (t x e)^2                     contouring error
  // + Q2 2 (1 - cos theta_e)           heading: sigma t in the robot frame is (cos theta_e, sin theta_e), eq. (3.3)
  // + R0 (sigma v_s cos theta_e - v)^2 + R1 (kappa_k v_s - omega)^2   eq. (3.5) with v_r = sigma v_s, omega_r = kappa_k v_s
  // + w_k (v_s - speed_k)^2            w_k = progress_weight (see below), speed_k the
  //                                    desired speed at z's s_k (PathTask::speed_at)
  // and at x_N the first three with P = terminal_factor Q; on an open path,
  // at the nodes k that reach its end L at the desired speed
  // (nominal_progress(k) >= L: pinned(k)), Q0 (L - s_k)^2 too (P0 at x_N). s_0 is fixed (the
  // controller's progress state); v_s in [0, the speed limit in the direction
  // of travel]; an open path's s_k <= length() (it ends at the last point).
  //
  // An obstacle across the path ahead (blocked: the path at some node's
  // nominal progress nominal_progress(k) is inside an obstacle's node radius at
  // that node's time): w_k = kBlockedProgressFactor progress_weight, and, when
  // node N's nominal point is inside one, P = kBlockedTerminalFactor Q at x_N.
  // Otherwise the plan stops in front of the obstacle and stays: the
  // quadratic progress cost makes slowing down cheap (slowing by 10% costs 1%
  // of stopping), and every way round leaves node N off the path at 1e4 Q,
  // while stopping keeps the progress with the robot at zero lag. Where the
  // path is clear (and at an open path's end) the terminal cost is the full
  // one: it is what makes the plan rejoin the path briskly. The factors:
  // at 100 / 100 the progress still gave way while blocked, the detour came
  // later than tracking's and its rejoin fell into the clear stretch after
  // the obstacle (contouring there 3.62 mm against tracking's 3.20); at 1000
  // the progress keeps the task's pace through the detour (it is tracking's),
  // and node N, inside the obstacle, pulls at 300 Q: less than tracking's
  // 1e4 Q towards a point inside, so the rejoin is steeper (3.16 / 2.10 mm
  // against 3.20 / 2.59, perfect / lagged; docs/path-following.md).
  static constexpr double kBlockedProgressFactor = 1000.0;
  static constexpr double kBlockedTerminalFactor = 300.0;
  const Path* path() const { return path_.path.get(); }
  const PathTask& path_task() const { return path_; }
  // Another path for the same layout (throws if the problem has none, or if
  // open / closed differ: the bounds' structure would change).
  void set_path(const PathTask& path);
  void set_progress_start(double s0);
  double progress_start() const { return s0_; }
  double progress_rate_max() const { return vs_max_; }
  // z's progress block from s_0 (cold start): s_k advancing at the task speed
  // (an open path's held at its end), v_s at that speed.
  void init_progress(double* z) const;
  // The constants of this solve's path cost (after set_progress_start(), the
  // obstacles and set_time()): per node, kappa_k, the curvature in the cost's
  // omega_r, the path's at z's s_k (the warm start's). (As a function of s it
  // would bring the spline's third derivative, which jumps at every knot, into
  // the gradient: Ipopt then ran into max_iter along the bends.) And the
  // desired speed, w_k and the terminal weights (blocked or not, above).
  void set_curvatures(const double* z);
  const std::array<double, 3>& path_terminal_weights() const { return Pn_; }
  double curvature(int k) const { return node_[k].kappa; }
  const PathNode& path_node(int k) const { return node_[k]; }
  bool pinned(int k) const { return k >= pin_from_; }
  // s_0 advanced k intervals at the desired speed (the nominal progress).
  double nominal_progress(int k) const;
  double path_stage_cost(const double* x, const double* u, double s, double vs, int k) const;
  double path_terminal_cost(const double* x, double s) const;

  // Stage cost l(x_k, u_k) (eq. 3.11) and terminal cost, exposed for tests and telemetry.
  double stage_cost(const double* x, const double* u, const RefPoint& r) const;
  double terminal_cost(const double* x, const RefPoint& r) const;

 private:
  struct Interval {
    double lo, hi;
  };
  Interval first_control_range(int i) const;
  void ensure_derivatives(const double* z);
  void park(int j);  // an inactive slot's obstacle, out of reach of x0
  void update_radii(int j);  // node_r_ of slot j from its obstacle and t0_

  std::shared_ptr<const DiscreteModel> model_;
  OcpSettings s_;
  std::vector<Obstacle> obstacles_;  // one per slot (an inactive one parked out of reach)
  std::vector<char> active_;
  std::vector<double> node_radius_;  // per slot, without the reach
  std::vector<double> node_r_;       // per slot and node (N + 1 each): node_radius()
  std::vector<double> stop_extra_;   // per slot: the stop row's constant beyond stop_radius() (update_radii())
  std::vector<char> stamp_disc_;     // per slot: stamp_disc()
  int brake_K_ = 0;                  // brake-aware: the stop node min(stop_node, N); 0: off
  double t0_ = 0.0;          // controller time of node 0 (set_time())
  double slack_unit_ = 0.0;  // m^2 of slack per unit of a slack variable (see the constructor)
  OcpLayout L_;
  std::array<double, 3> P_{};  // terminal weights (zero when no terminal cost)
  std::array<double, 3> Pn_{};  // path following: this solve's terminal weights (set_curvatures())

  std::vector<double> x0_;
  std::vector<RefPoint> refs_;
  PathTask path_;
  double s0_ = 0.0, vs_max_ = 0.0;
  int pin_from_ = 0;  // the first node pinned to an open path's end (N + 1: none)
  bool have_u_prev_ = false;
  std::array<double, 2> u_prev_{};

  // Workspace, sized once: model value, Jacobian and output Hessians per interval.
  bool derivs_valid_ = false;
  std::vector<double> dyn_next_, dyn_jac_, dyn_hess_;
  // Workspaces sized from the model: one state, one (nx+nu)^2 block.
  mutable std::vector<double> work_next_;
  std::vector<double> work_hess_;
  std::vector<PathNode> node_;    // set_curvatures()
  std::vector<Jet<7>> path_jet_;  // hessian_values()'s path stage jets, one per interval
  Jet<4> path_terminal_;
};

}  // namespace nmpc
