#include "solver/mpc.hpp"

#include "solver/initial_guess.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace nmpc {

const char* to_string(TickStatus s) {
  switch (s) {
    case TickStatus::Solved: return "solved";
    case TickStatus::Truncated: return "truncated";
    case TickStatus::Fallback: return "fallback";
    case TickStatus::Braking: return "braking";
    case TickStatus::Holding: return "holding";
  }
  return "?";
}

MpcController::MpcController(const MpcSettings& settings,
                             std::shared_ptr<const Reference> reference,
                             std::vector<Obstacle> obstacles)
    : s_(settings), reference_(std::move(reference)) {
  if (!reference_) throw std::invalid_argument("MpcController: no reference");
  if (!(s_.budget_s > 0.0) || !(s_.first_budget_s > 0.0))
    throw std::invalid_argument("MpcController: budgets must be > 0");
  if (!(s_.stall_window_s > 0.0)) throw std::invalid_argument("MpcController: stall_window_s must be > 0");
  if (s_.fallback_intervals < 0) throw std::invalid_argument("MpcController: fallback_intervals must be >= 0");
  // The check of every outgoing command drives the plan's intervals
  // 0..fallback_intervals, then stops: the brake-aware rows are at that node.
  s_.ocp.stop_node = s_.fallback_intervals + 1;
  for (int i = 0; i < 2; ++i)
    if (!(s_.ocp.u_min[i] <= s_.ocp.u_max[i]))
      throw std::invalid_argument("MpcController: control lower bound above upper bound");
  if (!(s_.dead_time_s >= 0.0)) throw std::invalid_argument("MpcController: dead_time_s must be >= 0");
  if (s_.model == ModelType::Actuated) {
    if (!(s_.tau_v_s > 0.0) || !(s_.tau_omega_s > 0.0))
      throw std::invalid_argument("MpcController: actuator time constants must be > 0");
    model_ = std::make_shared<ActuatedUnicycleModel>(s_.ocp.dt_s, s_.substeps,
                                                     ActuatedUnicycleDynamics{s_.tau_v_s, s_.tau_omega_s});
  } else {
    model_ = std::make_shared<UnicycleModel>(s_.ocp.dt_s, s_.substeps);
  }
  if (model_->nx() > kMaxStates)
    throw std::invalid_argument("MpcController: a model of at most kMaxStates = " + std::to_string(kMaxStates) +
                                " states (the stack workspaces)");
  in_flight_.configure(in_flight_settings(s_));
  if (s_.estimate) ekf_ = std::make_unique<Ekf>(model_, s_.estimator);
  if (s_.obstacle_capacity < 0) throw std::invalid_argument("MpcController: obstacle_capacity must be >= 0");
  check_world(obstacles);
  auto world = std::make_shared<World>();
  world->obstacles = std::move(obstacles);
  world_ = std::move(world);
  const std::size_t n = world_->obstacles.size();
  slot_of_.assign(n, -1);
  reachable_.assign(n, 0);
  build(std::max<int>(s_.obstacle_capacity, s_.prune_obstacles ? 0 : static_cast<int>(n)));
  if (!s_.prune_obstacles) assign_slots(nullptr, 0.0);
}

// Builds the problem with `capacity` obstacle slots, all empty (the next
// assign_slots() fills them). Only a reachable set larger than the slots
// rebuilds it. A plan survives: the states and controls do not depend on the
// obstacles (only the slacks do), so its controls stay a valid fallback
// (checked against the obstacles when used); the multipliers of the obstacle
// rows start at zero. Exception-safe: the new problem is built before the old
// one is replaced.
void MpcController::build(int capacity) {
  auto ocp = std::make_unique<Ocp>(model_, s_.ocp, std::vector<Obstacle>{}, capacity, reference_->path_task());
  SolverSettings ss = s_.solver;
  // An acceptable stop must pass the check an applied solve gets (apply_or_fall_back).
  ss.acceptable_violation = std::min(ss.acceptable_violation, 0.5 * s_.accept_violation);
  auto solver = std::make_unique<IpoptSolver>(*ocp, ss, &abort_);
  solver_ = std::move(solver);  // the old solver (which refers to the old Ocp) goes first
  ocp_ = std::move(ocp);
  const OcpLayout& L = ocp_->layout();
  for (Plan* p : {&plan_, &candidate_}) {
    p->dt_s = s_.ocp.dt_s;
    p->x.reserve(L.N + 1);
    p->u.reserve(L.N);
  }
  // The states and controls of a kept iterate stay; its slacks (after them,
  // one per obstacle row) start at zero with the new obstacles.
  const std::size_t primal = static_cast<std::size_t>(L.n_vars() - L.n_slacks());
  for (std::vector<double>* v : {&guess_z_, &guess_zl_, &guess_zu_}) {
    if (!have_guess_) v->assign(L.n_vars(), 0.0);
    v->resize(L.n_vars());
    std::fill(v->begin() + primal, v->end(), 0.0);
  }
  guess_lambda_.resize(L.n_cons());
  std::fill(guess_lambda_.begin() + L.n_dyn(), guess_lambda_.end(), 0.0);
  std::fill(slot_of_.begin(), slot_of_.end(), -1);
  ++builds_;
}

// A slot's rows now hold another obstacle (or none): its iterate starts afresh.
void MpcController::forget_slot(int j) {
  const OcpLayout& L = ocp_->layout();
  for (int k = 1; k <= L.N; ++k) {
    guess_lambda_[L.g_obs(k, j)] = 0.0;
    if (L.slacks) guess_z_[L.s(k, j)] = guess_zl_[L.s(k, j)] = guess_zu_[L.s(k, j)] = 0.0;
  }
}

// Pruning: only the obstacles a node of the horizon can reach from x0 (at
// controller time t0) take a slot. Robot and obstacle close in on each other
// at most at max|v| + |v_o|, so an obstacle whose centre at t0 is further than
// its node radius (with the reach of the horizon's end, the largest any node
// keeps) plus (max|v| + |v_o|) (N + 1) dt from x0 cannot meet a node
// of this horizon. An obstacle keeps its slot while it stays reachable, so its
// multipliers shift with it. More reachable obstacles than slots rebuild the
// problem with twice the slots (or as many as needed). x0 null: every
// obstacle (no pruning).
void MpcController::assign_slots(const double* x0, double t0) {
  const OcpLayout& L0 = ocp_->layout();
  const std::vector<Obstacle>& obstacles = world_->obstacles;
  const double vmax = std::max(std::fabs(s_.ocp.u_min[0]), std::fabs(s_.ocp.u_max[0]));
  const double horizon = (L0.N + 1) * s_.ocp.dt_s;
  int needed = 0;
  for (std::size_t i = 0; i < obstacles.size(); ++i) {
    const Obstacle& o = obstacles[i];
    reachable_[i] = !x0 || !s_.prune_obstacles ||
                    std::hypot(x0[kPoseX] - o.x_at(t0), x0[kPoseY] - o.y_at(t0)) -
                            (obstacle_node_radius(o.r, s_.ocp, o.speed()) + obstacle_plan_reach(o, t0, s_.ocp)) <=
                        (vmax + o.speed()) * horizon;
    needed += reachable_[i];
  }
  if (needed > ocp_->capacity()) build(std::max(needed, 2 * ocp_->capacity()));
  for (std::size_t i = 0; i < obstacles.size(); ++i)
    if (slot_of_[i] >= 0 && !reachable_[i]) {
      ocp_->clear_slot(slot_of_[i]);
      forget_slot(slot_of_[i]);
      slot_of_[i] = -1;
    }
  int free_slot = 0;
  for (std::size_t i = 0; i < obstacles.size(); ++i) {
    if (!reachable_[i] || slot_of_[i] >= 0) continue;
    while (ocp_->active(free_slot)) ++free_slot;  // exists: needed <= capacity
    ocp_->set_slot(free_slot, obstacles[i]);
    forget_slot(free_slot);
    slot_of_[i] = free_slot;
  }
}

void MpcController::set_reference(std::shared_ptr<const Reference> reference) {
  if (!reference) throw std::invalid_argument("MpcController: no reference");
  const bool rebuild = reference->path_task() || reference_->path_task();  // the progress block comes or goes
  std::shared_ptr<const Reference> old = std::move(reference_);
  reference_ = std::move(reference);
  if (rebuild) {
    try {
      build(ocp_->capacity());
    } catch (...) {  // the task cannot be built: the old one stays, with its problem
      reference_ = std::move(old);
      build(ocp_->capacity());
      throw;
    }
  }
  progress_ = std::numeric_limits<double>::quiet_NaN();
  have_guess_ = false;
  stall_valid_ = false;
  task_started_ = false;
  holding_ = false;
  plan_.u.clear();
  plan_.x.clear();
  have_guess_ = false;  // the command history stays: those commands are still acting
}

void MpcController::check_world(const std::vector<Obstacle>& obstacles) {
  for (std::size_t i = 0; i < obstacles.size(); ++i) {
    const std::string why = why_invalid(obstacles[i]);
    if (!why.empty()) throw std::invalid_argument("MpcController: obstacles[" + std::to_string(i) + "]." + why);
    for (std::size_t j = 0; j < i && obstacles[i].id >= 0; ++j)
      if (obstacles[j].id == obstacles[i].id)
        throw std::invalid_argument("MpcController: obstacles[" + std::to_string(i) + "].id = " +
                                    std::to_string(obstacles[i].id) + ": repeated");
  }
}

void MpcController::set_obstacles(std::vector<Obstacle> obstacles) {
  auto world = std::make_shared<World>();
  world->generation = world_generation_ + 1;
  world->obstacles = std::move(obstacles);
  set_world(std::move(world));
}

// Which slot each obstacle of the new set inherits: an obstacle with a track
// id takes the slot of the old one with the same id; a set without any ids of
// the same size as a set without ids is taken for the same obstacles, in
// order (the old rule, e.g. a config's static obstacles moved). Every other
// obstacle starts without a slot, and every slot not inherited is emptied
// (its multipliers forgotten); the next tick assigns them.
void MpcController::set_world(WorldPtr world) {
  if (!world) throw std::invalid_argument("MpcController: no world");
  check_world(world->obstacles);
  const std::vector<Obstacle>& old = world_->obstacles;
  const std::vector<Obstacle>& now = world->obstacles;
  auto has_ids = [](const std::vector<Obstacle>& v) {
    return std::any_of(v.begin(), v.end(), [](const Obstacle& o) { return o.id >= 0; });
  };
  const bool by_order = !has_ids(old) && !has_ids(now) && old.size() == now.size();
  next_slot_of_.assign(now.size(), -1);
  for (std::size_t i = 0; i < now.size(); ++i) {
    if (by_order) {
      next_slot_of_[i] = slot_of_[i];
    } else if (now[i].id >= 0) {
      for (std::size_t j = 0; j < old.size(); ++j)
        if (old[j].id == now[i].id) next_slot_of_[i] = slot_of_[j];
    }
  }
  kept_.assign(static_cast<std::size_t>(ocp_->capacity()), 0);  // workspaces: no allocation once sized
  for (std::size_t i = 0; i < now.size(); ++i)
    if (next_slot_of_[i] >= 0) {
      kept_[next_slot_of_[i]] = 1;
      ocp_->set_slot(next_slot_of_[i], now[i]);  // the same obstacle, moved: its multipliers stay
    }
  for (int j = 0; j < ocp_->capacity(); ++j)
    if (!kept_[j] && ocp_->active(j)) {
      forget_slot(j);
      ocp_->clear_slot(j);
    }
  slot_of_.swap(next_slot_of_);
  reachable_.assign(now.size(), 0);
  world_ = std::move(world);
  world_generation_ = world_->generation;
  if (!s_.prune_obstacles) assign_slots(nullptr, 0.0);
}

void MpcController::fill_references(double tau, double theta) {
  auto& refs = ocp_->refs();
  const double dt = s_.ocp.dt_s;
  for (int k = 0; k <= ocp_->layout().N; ++k) refs[k] = reference_->at(tau + k * dt);
  // Unwrap the reference heading against the measured one: a goal at -3.0 seen
  // from 3.0 is a 0.28 rad turn, not 6 rad.
  const double off = unwrap_offset(refs[0].theta, theta);
  for (RefPoint& r : refs) r.theta += off;
}

// The rollout of a feedback law (initial_guess.hpp); or, ColdGuess::Hold or
// a robot inside an obstacle's node radius, every node at x0 and every
// control holding the last command (zero at rest): from inside, the solve
// then pushes the nodes straight out, where a rollout would lead them out
// and back along the edge toward the goal.
void MpcController::cold_start(const double* x0, const Command& last) {
  const OcpLayout& L = ocp_->layout();
  std::vector<double>& z = solver_->z();
  bool inside = false;
  for (int j = 0; j < ocp_->capacity(); ++j)
    inside = inside || (ocp_->active(j) && std::hypot(x0[kPoseX] - ocp_->centre_x(j, 0),
                                                      x0[kPoseY] - ocp_->centre_y(j, 0)) < ocp_->node_radius(j, 0));
  if (s_.cold_guess == ColdGuess::Rollout && !inside) {
    rollout_guess(*ocp_, x0, last, z.data());
    return;
  }
  const Command u = clip(last);
  for (int k = 0; k <= L.N; ++k) std::copy(x0, x0 + L.nx, &z[L.x(k)]);
  for (int k = 0; k < L.N; ++k) {
    z[L.u(k)] = u.v;
    z[L.u(k) + 1] = u.omega;
  }
  ocp_->init_slacks(z.data());
}

// Shift the latest iterate by `shift` intervals; past its end, hold the last
// control and propagate the model. Multipliers shift with their rows.
void MpcController::warm_start(int shift, const double* x0) {
  const OcpLayout& L = ocp_->layout();
  std::vector<double>& z = solver_->z();
  std::vector<double>& lam = solver_->lambda();
  std::vector<double>& zl = solver_->z_lower();
  std::vector<double>& zu = solver_->z_upper();
  const int nx = L.nx, nu = L.nu;
  const int th = model_->heading_index();
  // Bring the plan's continuous heading next to the measured one.
  const double off = unwrap_offset(guess_z_[L.x(std::min(shift, L.N)) + th], x0[th]);
  for (int k = 0; k <= L.N; ++k) {
    const int src = std::min(k + shift, L.N);
    if (k + shift <= L.N) {
      std::copy(&guess_z_[L.x(src)], &guess_z_[L.x(src)] + nx, &z[L.x(k)]);
      z[L.x(k) + th] += off;
    } else {
      model_->step(&z[L.x(k - 1)], &z[L.u(k - 1)], &z[L.x(k)]);
    }
    std::copy(&guess_zl_[L.x(src)], &guess_zl_[L.x(src)] + nx, &zl[L.x(k)]);
    std::copy(&guess_zu_[L.x(src)], &guess_zu_[L.x(src)] + nx, &zu[L.x(k)]);
    if (k < L.N) {
      const int usrc = std::min(k + shift, L.N - 1);
      std::copy(&guess_z_[L.u(usrc)], &guess_z_[L.u(usrc)] + nu, &z[L.u(k)]);
      std::copy(&guess_zl_[L.u(usrc)], &guess_zl_[L.u(usrc)] + nu, &zl[L.u(k)]);
      std::copy(&guess_zu_[L.u(usrc)], &guess_zu_[L.u(usrc)] + nu, &zu[L.u(k)]);
      std::copy(&guess_lambda_[L.g_dyn(usrc)], &guess_lambda_[L.g_dyn(usrc)] + nx, &lam[L.g_dyn(k)]);
    }
    if (k >= 1)
      for (int j = 0; j < L.n_obstacles; ++j) {
        lam[L.g_obs(k, j)] = guess_lambda_[L.g_obs(src, j)];
        if (L.slacks) {  // the slack values themselves: init_slacks() below
          zl[L.s(k, j)] = guess_zl_[L.s(src, j)];
          zu[L.s(k, j)] = guess_zu_[L.s(src, j)];
        }
      }
  }
  std::copy(x0, x0 + nx, &z[L.x(0)]);
  ocp_->init_slacks(z.data());  // the shifted nodes' own need (x_0 does not enter a row)
}

// Path following: s_0, the controller's progress state, is the latest
// iterate's s at the intervals elapsed (the plan's s_1 a tick later), not
// re-projected every tick (the robot may be off the path around an obstacle:
// the progress goes on, and it rejoins further along). At the task's first
// solve it is the nearest point of the path (heading breaking ties); later,
// it is re-projected (near where it was) only when the robot is further than
// kReprojectM from the path at s_0 (pushed, or a stall).
void MpcController::start_progress(bool warm, int shift, const double* x0) {
  constexpr double kReprojectM = 1.0;
  const OcpLayout& L = ocp_->layout();
  const PathTask& task = ocp_->path_task();
  const Path& path = *task.path;
  std::vector<double>& z = solver_->z();
  const int th = model_->heading_index();
  double s0 = progress_;
  if (warm) {
    std::vector<double>& lam = solver_->lambda();
    std::vector<double>& zl = solver_->z_lower();
    std::vector<double>& zu = solver_->z_upper();
    for (int k = 0; k <= L.N; ++k) {
      const int src = std::min(k + shift, L.N), usrc = std::min(k + shift, L.N - 1);
      z[L.ps(k)] = k + shift <= L.N ? guess_z_[L.ps(src)] : z[L.ps(k - 1)] + s_.ocp.dt_s * z[L.pv(k - 1)];
      if (!path.closed()) z[L.ps(k)] = std::min(z[L.ps(k)], path.length());
      zl[L.ps(k)] = guess_zl_[L.ps(src)];
      zu[L.ps(k)] = guess_zu_[L.ps(src)];
      if (k < L.N) {
        z[L.pv(k)] = guess_z_[L.pv(usrc)];
        zl[L.pv(k)] = guess_zl_[L.pv(usrc)];
        zu[L.pv(k)] = guess_zu_[L.pv(usrc)];
        lam[L.g_prog(k)] = guess_lambda_[L.g_prog(usrc)];
      }
    }
    s0 = z[L.ps(0)];
  }
  if (!std::isfinite(s0)) s0 = path.nearest(x0[kPoseX], x0[kPoseY], x0[th] + (task.reverse ? kPi : 0.0));
  const Path::Pose at = path.pose(s0);
  if (std::hypot(at.x - x0[kPoseX], at.y - x0[kPoseY]) > kReprojectM) {
    double lo = s0 - kReprojectM, hi = s0 + 3.0 * kReprojectM;
    if (!path.closed()) {
      lo = std::max(lo, 0.0);
      hi = std::min(hi, path.length());
    }
    s0 = path.nearest_in(x0[kPoseX], x0[kPoseY], lo, hi);
  }
  ocp_->set_progress_start(s0);
  progress_ = ocp_->progress_start();
  if (warm) z[L.ps(0)] = progress_;
  else ocp_->init_progress(z.data());
  ocp_->set_curvatures(z.data());
}

// The guess's first command did not go out, so the robot did not follow the
// guess: it braked or stood (a brake, a STOP), or ran on with the command
// before or a replay of the last plan (a SKIP, a deadline reply). Where it
// now is tells which: the shift, from 0 to the intervals elapsed, whose node
// lies nearest the predicted state (position, and heading at kHeadingM a
// radian). A robot that stood gets 0 (no gap opens at x_0); one that ran on
// gets about the intervals elapsed, as if the command had gone out.
int MpcController::fitted_shift(int elapsed, const double* x0) const {
  constexpr double kHeadingM = 0.5;
  const OcpLayout& L = ocp_->layout();
  const int th = model_->heading_index();
  int best = 0;
  double best_d = std::numeric_limits<double>::infinity();
  for (int k = 0; k <= std::min(elapsed, L.N - 1); ++k) {
    const double* g = &guess_z_[L.x(k)];
    const double d = std::hypot(g[kPoseX] - x0[kPoseX], g[kPoseY] - x0[kPoseY]) +
                     kHeadingM * std::fabs(wrap_angle(g[th] - x0[th]));
    if (d < best_d) best = k, best_d = d;
  }
  return best;
}

bool MpcController::jumped(int shift, const double* x0) const {
  const OcpLayout& L = ocp_->layout();
  const double* g = &guess_z_[L.x(shift)];
  const int th = model_->heading_index();
  return std::hypot(g[kPoseX] - x0[kPoseX], g[kPoseY] - x0[kPoseY]) > kJumpM ||
         std::fabs(wrap_angle(g[th] - x0[th])) > kJumpRad;
}

void MpcController::command_not_sent(double t_s) {
  if (have_guess_ && std::fabs(guess_t_ - t_s) < 1e-9 && guess_applied_) guess_applied_ = false, guess_overridden_ = true;
}

void MpcController::keep_iterate(double t_s, const TickResult& r) {
  guess_z_ = solver_->z();  // same sizes: copies, no allocation
  guess_lambda_ = solver_->lambda();
  guess_zl_ = solver_->z_lower();
  guess_zu_ = solver_->z_upper();
  guess_t_ = t_s;
  have_guess_ = true;
  const bool converged = r.solve.status == SolveStatus::Converged || r.solve.status == SolveStatus::Acceptable;
  guess_mu_ = converged ? 0.0 : std::max(r.solve.final_mu, IpoptSolver::kWarmMu);
  guess_continued_ = converged ? 0 : r.continued_ticks + 1;
}

void describe_tick(const Reference& ref, double task_time_s, const double pose[3],
                   const std::vector<Obstacle>& obstacles, TickResult& r) {
  const double t = r.t_s;  // the clearance is against the obstacles where they are at the tick's time
  r.task_time_s = task_time_s;
  if (const PathTask* task = ref.path_task()) {
    // The reference is the path at the progress state (the nearest point when
    // there is none: a tick the controller did not solve).
    const Path& path = *task->path;
    const double s0 = r.progress_s;
    double near;
    if (std::isfinite(s0)) {
      const double lo = path.closed() ? s0 - 1.0 : std::max(0.0, s0 - 1.0);
      const double hi = path.closed() ? s0 + 1.0 : std::min(path.length(), s0 + 1.0);
      near = path.nearest_in(pose[kPoseX], pose[kPoseY], lo, hi);
    } else {
      near = path.nearest(pose[kPoseX], pose[kPoseY], pose[kPoseTheta] + (task->reverse ? kPi : 0.0));
    }
    const double s = std::isfinite(s0) ? s0 : near;
    const Path::Pose q = path.pose(near);
    r.contouring_m = std::cos(q.theta) * (pose[kPoseY] - q.y) - std::sin(q.theta) * (pose[kPoseX] - q.x);
    r.lag_m = s - near;
    r.progress_s = s;
    r.progress_fraction = s / path.length();
    const Path::Pose at = path.pose(s);
    const double sign = task->reverse ? -1.0 : 1.0;
    r.reference = {at.x, at.y, at.theta + (task->reverse ? kPi : 0.0), sign * task->speed, at.kappa * task->speed};
  } else {
    r.reference = ref.at(task_time_s);
  }
  r.reference.theta += unwrap_offset(r.reference.theta, pose[kPoseTheta]);
  const double dx = r.reference.x - pose[kPoseX], dy = r.reference.y - pose[kPoseY];
  const double c = std::cos(pose[kPoseTheta]), s = std::sin(pose[kPoseTheta]);
  r.error[0] = c * dx + s * dy;
  r.error[1] = -s * dx + c * dy;
  r.error[2] = r.reference.theta - pose[kPoseTheta];
  r.min_clearance_m = std::numeric_limits<double>::infinity();
  for (const Obstacle& o : obstacles)
    r.min_clearance_m =
        std::min(r.min_clearance_m, std::hypot(pose[kPoseX] - o.x_at(t), pose[kPoseY] - o.y_at(t)) - o.r);
}

// Where the robot comes to rest when braked from x0 (as fast as the limits
// allow after `acting`, through the model's actuator lag): a few seconds of
// braking intervals are enough for any drive this is meant for.
void MpcController::rest_state(const double* x0, Command acting, double* out) const {
  const int nx = model_->nx();
  std::copy(x0, x0 + nx, out);
  double next[kMaxStates];
  for (int k = 0; k < 20; ++k) {
    acting = brake(&acting);
    const double u[2] = {acting.v, acting.omega};
    model_->step(out, u, next);
    std::copy(next, next + nx, out);
  }
}

// Whether an obstacle, as predicted, comes within its node radius of the
// point p at some time of [t0, t0 + N dt] (the centre moves on a line: its
// closest approach to p is found exactly).
bool MpcController::threatened(const double* p, double t0) const {
  const double T = ocp_->layout().N * s_.ocp.dt_s;
  for (const Obstacle& o : world_->obstacles) {
    const double dx = o.x_at(t0) - p[kPoseX], dy = o.y_at(t0) - p[kPoseY];
    const double v2 = o.vx * o.vx + o.vy * o.vy;
    const double tc = v2 > 0.0 ? std::clamp(-(dx * o.vx + dy * o.vy) / v2, 0.0, T) : 0.0;
    // The radius of the horizon's last node (the reach only grows): at least the rows' at tc.
    const double R = obstacle_node_radius(o.r, s_.ocp, o.speed()) + obstacle_reach(o, t0 + T, s_.ocp);
    if (std::hypot(dx + o.vx * tc, dy + o.vy * tc) < R) return true;
  }
  return false;
}

bool MpcController::update_hold(const double* x0, const Command& acting, double t0) {
  const GoalTolerance tol = reference_->tolerance();
  if (!tol.active()) return holding_ = false;
  // An open path's end is a goal once the progress has reached it.
  const PathTask* path = reference_->path_task();
  if (path && !(progress_ >= path->path->length() - 0.01)) return holding_ = false;
  const RefPoint g = reference_->at(path ? std::numeric_limits<double>::infinity() : 0.0);
  const int th = model_->heading_index();
  auto within = [&](const double* x, double factor) {
    return std::hypot(x[0] - g.x, x[1] - g.y) <= factor * tol.xy_m &&
           std::fabs(wrap_angle(x[th] - g.theta)) <= factor * tol.theta_rad;
  };
  if (!holding_) {
    // Enter when braking now ends within the tolerance, not beyond it, and no
    // obstacle is predicted to come at the robot standing there.
    double rest[kMaxStates];
    rest_state(x0, acting, rest);
    holding_ = within(rest, 1.0) && !threatened(rest, t0);
    outside_ = 0;
  } else if (threatened(x0, t0)) {
    holding_ = false;  // a held robot keeps watching: it solves, and may move out of the way
    outside_ = 0;
  } else if (!within(x0, 2.0)) {
    if (++outside_ >= kReleaseTicks) holding_ = false;
  } else {
    outside_ = 0;
  }
  return holding_;
}

void MpcController::fill_plan(Plan& plan, double t_s) const {
  const OcpLayout& L = ocp_->layout();
  const std::vector<double>& z = solver_->z();
  plan.t_s = t_s;
  plan.dt_s = s_.ocp.dt_s;
  plan.x.resize(L.N + 1);  // within the reserved capacity: no allocation
  plan.u.resize(L.N);
  for (int k = 0; k <= L.N; ++k) std::copy(&z[L.x(k)], &z[L.x(k)] + 3, plan.x[k].data());
  for (int k = 0; k < L.N; ++k) plan.u[k] = {z[L.u(k)], z[L.u(k) + 1]};
}

void MpcController::keep_plan(double t_s) { fill_plan(plan_, t_s); }

// The fallback's check of `plan` from x0 (the state when the command acts,
// through what is in flight), with the model: a lagging drive does not follow
// the commands' arcs.
FallbackDecision MpcController::check_plan(const Plan& plan, double t_s, const double* x0, const Command& last) const {
  // The slew starts from the velocities reached at x0 (x0_achieved_), as the check's does.
  return checked_fallback(plan, t_s, x0, world_->obstacles, s_.fallback_intervals, s_.ocp, &last, 0.0,
                          {model_.get(), x0, &x0_achieved_}, t_s + s_.dead_time_s);
}

// From t to t + d the robot runs on commands already sent. x has the model's
// state followed by the measured (v, omega), taken to continue before the
// first known command.
void MpcController::predict(double t_s, const double* x, double* out, Command* achieved) const {
  const int nx = model_->nx();
  in_flight_.predict(*model_, t_s, t_s + s_.dead_time_s, x, Command{x[nx], x[nx + 1]}, out, achieved);
}

void MpcController::record_sent(double t_s, const Command& u) { in_flight_.record(t_s, u); }

void MpcController::inherit(const MpcController& old, bool same_task) {
  in_flight_.assign(old.in_flight_);
  in_flight_.configure(in_flight_settings(s_));  // this controller's dead time and capacity
  if (same_task && old.task_started_) {
    task_started_ = true;
    task_t0_ = old.task_t0_;
  }
}

TickResult MpcController::tick(double t_s, const double pose[3], double max_budget_s) {
  TickInput in;
  in.t_s = t_s;
  std::copy(pose, pose + 3, in.pose);
  if (const InFlight::Sent* last = in_flight_.last()) {
    in.v = last->u.v;
    in.omega = last->u.omega;
  }
  return tick(in, max_budget_s);
}

TickResult MpcController::tick(const TickInput& in, double max_budget_s) {
  TickResult r = step(in, max_budget_s);
  r.world_generation = world_generation_;
  if (reference_->path_task()) r.progress_s = progress_;
  // The figures reported beside the tick (telemetry, state): not part of the algorithm.
  describe_tick(*reference_, r.task_time_s, in.pose, world_->obstacles, r);
  update_stall(in, r);
  return r;
}

// Whether a moving obstacle can reach a node of the horizon from p at time t
// (the pruning's bound): the way may open, so a robot standing then waits.
bool MpcController::moving_obstacle_near(const double* p, double t) const {
  const double vmax = std::max(std::fabs(s_.ocp.u_min[0]), std::fabs(s_.ocp.u_max[0]));
  const double horizon = (ocp_->layout().N + 1) * s_.ocp.dt_s;
  for (const Obstacle& o : world_->obstacles)
    if (o.speed() > 0.0 && std::hypot(p[kPoseX] - o.x_at(t), p[kPoseY] - o.y_at(t)) -
                                   (obstacle_node_radius(o.r, s_.ocp, o.speed()) + obstacle_reach(o, t + horizon, s_.ocp)) <=
                               (vmax + o.speed()) * horizon)
      return true;
  return false;
}

// The stall signal (TickResult::stalled). The error is the distance to the
// reference (a point goal; a trajectory's reference moves on, so a robot
// standing sees it grow), or minus the robot's arc position on a path (the
// nearest point near the progress state: the progress state itself may run
// on without the robot). The clock restarts after a gap in the ticks, on any tick that moves the
// robot (its estimated position) more than kStallMoveM from where the clock
// started, holds, is at the task's end, or may be waiting for a moving
// obstacle; and on a fall of the error by kStallProgressM, or (a distance)
// by kStallProgressShare of itself if less (the last decimetres to a goal
// are slow, and progress). Displacement, not
// speed: trapped under pose noise the robot dithers in place at up to
// 0.1 m/s, and that is as much a stall as standing.
void MpcController::update_stall(const TickInput& in, TickResult& r) {
  double e = std::hypot(r.error[0], r.error[1]);
  bool reached = e <= std::max(kStallProgressM, reference_->tolerance().active() ? reference_->tolerance().xy_m : 0.0);
  const PathTask* path = reference_->path_task();
  if (path) {
    const double along = r.progress_s - r.lag_m;
    e = -along;
    reached = !path->path->closed() && along >= path->path->length() - kStallProgressM;
  }
  const double* p = r.estimate;
  const bool moved = std::hypot(p[kPoseX] - stall_x0_, p[kPoseY] - stall_y0_) > kStallMoveM;
  // A gap in the ticks (an operator stop, an outage): the controller did not
  // command the robot in it, so the time is no time without progress.
  const bool gap = r.t_s - stall_last_t_ > 2.0 * s_.ocp.dt_s;
  stall_last_t_ = r.t_s;
  if (!stall_valid_ || gap || moved || holding_ || reached || !std::isfinite(e) || moving_obstacle_near(in.pose, in.t_s) ||
      e < stall_e0_ - (path ? kStallProgressM : std::min(kStallProgressM, kStallProgressShare * stall_e0_))) {
    stall_valid_ = std::isfinite(e);
    stall_t0_ = r.t_s;
    stall_e0_ = e;
    stall_x0_ = p[kPoseX];
    stall_y0_ = p[kPoseY];
  }
  r.stalled_s = r.t_s - stall_t0_;
  r.stalled = r.stalled_s >= s_.stall_window_s - 1e-9;
}
// (1) What was sent: on a new connection forget it; record the command sent
// for the previous STATUS (if told) and forget what can no longer be acting.
void MpcController::record_previous(const TickInput& in) {
  if (in.reset) {
    in_flight_.reset();
    holding_ = false;
    if (ekf_) ekf_->clear();
  }
  if (in.in_flight) {
    in_flight_.assign(*in.in_flight);  // the daemon's record of what went out: the one the check uses
  } else if (in.has_previous) {
    record_sent(in.previous_t_s, in.previous);
  }
  in_flight_.reconcile(in.t_s, Command{in.v, in.omega});
}

// The first tick of a task: task time starts, no plan, no guess (a cold solve).
bool MpcController::start_task(double t_s) {
  if (task_started_) return false;
  task_started_ = true;
  task_t0_ = t_s;
  plan_.u.clear();
  plan_.x.clear();
  have_guess_ = false;
  return true;
}

// (2) The state now (model size: pose, then actuator states), as measured or
// as the estimator sees it, followed by the measured velocities (for the
// prediction).
void MpcController::estimate_state(const TickInput& in, double* measured, TickResult& r) {
  const int nx = model_->nx();
  const double t_s = in.t_s;
  std::fill(measured, measured + kMaxStates + 2, 0.0);
  std::copy(in.pose, in.pose + 3, measured);
  measured[3] = in.v;  // the actuated model's lag states: the measured velocities
  measured[4] = in.omega;
  measured[nx] = in.v;
  measured[nx + 1] = in.omega;
  if (ekf_) {
    if (!ekf_->initialized() || t_s < ekf_->time() - 1e-9 || t_s - ekf_->time() > 10.0) {
      ekf_->reset(t_s, measured);
    } else {
      // Driven as the controller and the check predict (InFlight::for_each_driven:
      // a rate-limited drive slews from the velocities measured at the last update).
      in_flight_.for_each_driven(*model_, ekf_->time(), t_s, ekf_velocities_,
                                 [&](const double* u, double h) { ekf_->predict(u, h); });
      r.estimator_reset = !ekf_->update(t_s, measured);
    }
    ekf_velocities_ = Command{in.v, in.omega};
    std::copy(ekf_->state(), ekf_->state() + nx, measured);
  }
  std::copy(measured, measured + std::min(nx, 5), r.estimate);
}

// (4) At the goal: stop (as fast as allowed) and stay; the next solve after
// the hold starts cold, from wherever the robot is then.
void MpcController::hold(const Command& last, TickResult& r) {
  r.status = TickStatus::Holding;
  r.solve.status = SolveStatus::NotRun;
  r.command = brake(&last);
  plan_.u.clear();
  plan_.x.clear();
  have_guess_ = false;
}

// (4) The start: the latest iterate shifted by the intervals elapsed since it;
// not shifted after this controller's own fallback or brake (the plan it
// replayed is another; measured: fitting the shift there too lost two noisy
// lagged-plant random fields); when the daemon sent something else for an
// applied plan (command_not_sent), by the shift that fits where the robot
// went (fitted_shift). Or cold. Then the solve, within the budget: only a task's very
// first solve gets the long one; a later cold start (after a failed solve)
// must still answer within the tick. A solve cut short resumes at its barrier.
void MpcController::solve_from(const double* x0, const Command& last, bool first_of_task, double max_budget_s,
                               TickResult& r) {
  const OcpLayout& L = ocp_->layout();
  auto intervals_since = [&](double t) { return static_cast<int>(std::lround((r.t_s - t) / s_.ocp.dt_s)); };
  const int elapsed = have_guess_ ? intervals_since(guess_t_) : L.N + 1;
  const int shift = !have_guess_ || guess_applied_ ? elapsed : guess_overridden_ ? fitted_shift(elapsed, x0) : 0;
  const bool warm = have_guess_ && shift >= 0 && shift < L.N && !jumped(shift, x0);
  // A cold path start takes its progress first: the rollout follows the path from it.
  if (L.progress && !warm) start_progress(warm, shift, x0);
  if (warm)
    warm_start(shift, x0);
  else
    cold_start(x0, last);
  if (L.progress && warm) start_progress(warm, shift, x0);
  r.cold = !warm;
  ocp_->set_initial_state(x0);
  const double u_prev[2] = {last.v, last.omega};
  ocp_->set_previous_control(u_prev);
  r.continued_ticks = warm ? guess_continued_ : 0;
  r.solve = solver_->solve(std::min(first_of_task ? s_.first_budget_s : s_.budget_s, max_budget_s), warm,
                           warm ? guess_mu_ : 0.0);
}

// (5) Apply the solve if it is usable (a soft one that enters a margin only
// if it passes the fallback's check), else replay the accepted plan if that
// is safe, else brake. Keeps the iterate for the next tick when it is progress.
void MpcController::apply_or_fall_back(const double* x0, const Command& last, TickResult& r) {
  const OcpLayout& L = ocp_->layout();
  const SolveStatus st = r.solve.status;
  const bool usable_iterate = (st == SolveStatus::BudgetExceeded || st == SolveStatus::MaxIterations ||
                               st == SolveStatus::TinyStep) &&
                              r.solve.max_violation <= s_.accept_violation;
  const std::vector<double>& z = solver_->z();
  const bool finite = std::all_of(z.begin(), z.end(), [](double v) { return std::isfinite(v); });
  // An iterate cut short by the budget or max_iter is progress worth continuing
  // from; one from an infeasible or failed solve is not, and would mislead the
  // next solve (e.g. once an obstacle the robot was inside is removed).
  const bool progress = st == SolveStatus::Converged || st == SolveStatus::Acceptable ||
                        st == SolveStatus::BudgetExceeded || st == SolveStatus::MaxIterations ||
                        (st == SolveStatus::TinyStep && usable_iterate);
  if (finite && progress) keep_iterate(r.t_s, r);  // guess_applied_ is set below
  else if (!progress) have_guess_ = false;
  // Ipopt's "acceptable" level allows a constraint violation of
  // acceptable_constr_viol_tol (1e-2 by default): such a result must pass the
  // same violation check as a truncated one.
  const bool acceptable = st == SolveStatus::Acceptable && r.solve.max_violation <= s_.accept_violation;
  bool apply = finite && (st == SolveStatus::Converged || acceptable || usable_iterate);
  const double slack = apply ? ocp_->max_slack(z.data()) : 0.0;
  if (apply && slack > kSlackTolerance) {
    // A soft solve that enters an obstacle's margin: the least-entering plan,
    // but a local one (it may be heading through, to a goal behind). Applied
    // only if it passes the fallback's check: from the measured pose, through
    // what is in flight, its first intervals and the stop after them never
    // enter an obstacle the robot is outside of, nor go deeper into one it is in.
    fill_plan(candidate_, r.t_s);
    apply = check_plan(candidate_, r.t_s, x0, last).replay;
  }
  guess_applied_ = apply;
  guess_overridden_ = false;
  if (apply) {
    r.status = st == SolveStatus::Converged || acceptable ? TickStatus::Solved : TickStatus::Truncated;
    r.command = rate_limit(s_.ocp, {z[L.u(0)], z[L.u(0) + 1]}, &last);
    r.plan_slack = slack;
    keep_plan(r.t_s);
  } else {
    // Never apply a failed solve: replay the accepted plan if that is safe.
    const FallbackDecision d = check_plan(plan_, r.t_s, x0, last);
    r.status = d.replay ? TickStatus::Fallback : TickStatus::Braking;
    r.command = d.command;
    r.brake_reason = d.reason;
  }
}

// The algorithm: (1) record what was sent and forget what no longer acts,
// (2) estimate the state now, (3) predict it to when the new command acts,
// (4) hold at a reached goal, or warm/cold start and solve, (5) apply the plan
// if it is usable, else replay the accepted plan if that is safe, else brake.
TickResult MpcController::step(const TickInput& in, double max_budget_s) {
  TickResult r;
  r.t_s = in.t_s;
  record_previous(in);
  const bool first_of_task = start_task(in.t_s);
  r.task_time_s = in.t_s - task_t0_;
  double measured[kMaxStates + 2];
  estimate_state(in, measured, r);
  double x0[kMaxStates];
  predict(in.t_s, measured, x0, &x0_achieved_);
  // The command u_0 is rate-limited after: the last CMD, or after a STOP or the
  // brake the velocities the drive has reached when u_0 acts (as the check's).
  const Command last = in_flight_.ramp_from_at_act(*model_, x0, x0_achieved_);
  std::copy(x0, x0 + std::min(model_->nx(), 5), r.initial_state);
  const double t0 = in.t_s + s_.dead_time_s;  // the time of x0: node k at t0 + k dt
  // Obstacles the horizon can reach take slots (this may rebuild the problem:
  // everything the problem holds is set after it).
  assign_slots(x0, t0);
  ocp_->set_time(t0);
  fill_references(r.task_time_s + s_.dead_time_s, x0[model_->heading_index()]);
  if (update_hold(x0, last, t0)) {
    hold(last, r);
  } else {
    solve_from(x0, last, first_of_task, max_budget_s, r);
    apply_or_fall_back(x0, last, r);
  }
  record_sent(in.t_s, r.command);  // what is sent, unless the caller says otherwise next tick
  return r;
}

}  // namespace nmpc

namespace nmpc {

InFlightSettings in_flight_settings(const MpcSettings& s) {
  InFlightSettings f;
  f.dead_time_s = s.dead_time_s;
  f.dt_s = s.ocp.dt_s;
  for (int i = 0; i < 2; ++i) {
    const double lim = s.ocp.brake_limit(i);
    f.brake[i] = std::isfinite(lim) ? lim : 1e300;
    f.accel[i] = std::isfinite(s.ocp.accel[i]) ? s.ocp.accel[i] : 1e300;
    // A drive that follows its commands is within two acceleration steps of
    // the one acting (a dead time told a little wrong), plus a tenth of its
    // range for noise; a lagging drive's lag is its model's (the measured
    // velocities are its lag states): only a much larger gap is "not following".
    const double range = s.ocp.u_max[i] - s.ocp.u_min[i];
    const double step = std::isfinite(s.ocp.accel[i]) ? std::min(range, 2.0 * s.ocp.accel[i] * s.ocp.dt_s) : range;
    f.follow_tolerance[i] = 0.1 * range + step + (s.model == ModelType::Actuated ? 0.5 * range : 0.0);
  }
  return f;
}

}  // namespace nmpc
