// Receding-horizon controller: one tick per robot status.
//
//   tick(t, measured state, command sent for the previous STATUS):
//     0. dead time d: the state at t + d, when the new command will act,
//        predicted from the measured state through the commands sent but not
//        yet acting, with the model the controller plans with
//     1. reference along the horizon at task time t + d - t_task, heading
//        unwrapped against the measured heading
//     2. warm start: the latest iterate shifted by the intervals elapsed since it
//        (primal and dual), x_0 = the predicted state; u_0 within accel dt of
//        the last command sent
//     3. Ipopt solve within the wall-clock budget (none: +inf)
//     4. accept a converged solve, or a budget/iteration-limited (or stalled)
//        one whose constraint violation is small (one that enters an
//        obstacle's margin only if it passes the fallback's check); otherwise the checked
//        fallback (fallback.hpp): replay the last accepted plan if it is young
//        and, re-simulated from the measured pose, clear of the obstacles;
//        else brake
//     5. clip the command to the bounds (and replace anything non-finite) and
//        to accel dt of the last command sent (braking as fast as allowed)
//   Obstacles move at constant velocity (world.hpp): node k of the horizon
//   is constrained against each centre predicted at t + d + k dt.
//   A point goal with a tolerance (GoalTolerance) is held instead of steps 2-4
//   once braking from the predicted state would end within it; the
//   hold ends when the state is outside twice the tolerance on kReleaseTicks
//   ticks in a row (noise alone does not end it), with a new task, or at
//   once when an obstacle, as predicted, comes within its node radius of the
//   robot over the horizon (it solves, may move out of the way, and returns).
//
// t is the controller's clock (the daemon keeps it continuous across robot
// reconnects). One thread at a time may call a controller; several controllers
// may live in several threads (the solver serializes MUMPS; with
// solver.linear_solver nmpc they solve in parallel).
// Nothing is allocated by tick() once the controller is built; set_obstacles()
// with a different count rebuilds the problem and allocates.
#pragma once

#include <limits>
#include <memory>
#include <vector>

#include "solver/estimator.hpp"
#include "solver/fallback.hpp"
#include "solver/in_flight.hpp"
#include "solver/ipopt_solver.hpp"
#include "solver/model.hpp"
#include "solver/ocp.hpp"
#include "solver/reference.hpp"

namespace nmpc {

enum class ModelType {
  Kinematic,  // unicycle, controls act at once (thesis eq. 3.1)
  Actuated,   // unicycle with first-order lag of v and omega (states x, y, theta, v, omega)
};

// The first solve of a task (and one after a failed solve) starts from:
enum class ColdGuess {
  Rollout,  // a rollout of a feedback law toward the reference, around the obstacles (initial_guess.hpp)
  Hold,     // every node at x_0, every control the last command (for comparison)
};

// A drive that does not move as commanded (drive_fault.hpp): the measured v or
// omega short of what the commands in flight should give, by more than
// shortfall, at every STATUS for window_s.
struct DriveFaultSettings {
  bool enabled = true;
  double window_s = 1.0;
  double shortfall[2] = {0.15, 0.5};  // m/s, rad/s
};

struct MpcSettings {
  OcpSettings ocp;
  ModelType model = ModelType::Kinematic;
  double tau_v_s = 0.3, tau_omega_s = 0.3;  // actuated model's time constants
  double dead_time_s = 0.0;       // from a STATUS's time to when its command acts
  bool estimate = false;          // EKF over the model state (estimator.hpp)
  EstimatorSettings estimator;
  int substeps = 2;               // RK4 substeps per interval
  SolverSettings solver;
  double budget_s = 0.1;          // wall-clock budget of one tick's solve (+inf: none)
  double first_budget_s = 1.0;    // budget of the first solve of a task (cold start)
  double accept_violation = 1e-5; // max constraint violation to apply a truncated solve
  // solver.cold_guess; the rollout converges in fewer iterations (docs/convergence.md).
  ColdGuess cold_guess = ColdGuess::Rollout;
  int fallback_intervals = 2;     // a plan is replayed for at most this many intervals
  // robot.bridge_hold_s: the bridge holds the last command this long when
  // nmpcd stops answering; the check certifies every command held (0: not).
  double bridge_hold_s = 0.0;
  bool yield = true;              // clearance.yield: the check seeks a way out instead of the brake (command_check.hpp)
  // Obstacle slots the problem starts with (it grows, by rebuilding, only when
  // more obstacles are reachable at once); prune: only reachable ones take one.
  int obstacle_capacity = 0;
  bool prune_obstacles = true;
  // solver.stall_window_s: seconds at rest without progress before a tick
  // reports `stalled` (see MpcController::update_stall). Longer than a turn on
  // the spot by pi at the default 0.7 rad/s (4.5 s) and its acceleration.
  double stall_window_s = 8.0;
  DriveFaultSettings drive_fault;  // used by nmpcd and the lockstep loop, not by the controller
};

// The commands-in-flight settings of a controller's (dead time, period,
// braking limits, how far a drive may be from what it was sent).
InFlightSettings in_flight_settings(const MpcSettings& s);

enum class TickStatus {
  Solved,     // converged; first control applied
  Truncated,  // stopped by budget, max_iter or a tiny step at a feasible point; first control applied
  Fallback,   // solve failed or late; the checked replay of the last accepted plan applied
  Braking,    // solve failed or late and no safe plan: the braking command applied
  Holding,    // point goal reached within its tolerance: stopped there, no solve
};
const char* to_string(TickStatus s);

// What a tick is told.
struct TickInput {
  double t_s = 0.0;             // controller time of the STATUS
  double pose[3] = {0, 0, 0};   // measured x, y, theta
  double v = 0.0, omega = 0.0;  // measured velocities (initial actuator state)
  // A new connection: the robot may have stopped or been moved; forget the
  // commands sent before (and restart the estimator).
  bool reset = false;
  // The command actually sent for the previous STATUS, at that STATUS's time
  // (it may differ from this controller's output: a deadline fallback). Unset:
  // the controller's own last output.
  bool has_previous = false;
  double previous_t_s = 0.0;
  Command previous;
  // The daemon's record of every line that went out (in_flight.hpp): when
  // given, it replaces the controller's own record, so the controller and the
  // check of every outgoing command predict from the same commands in flight.
  std::shared_ptr<const InFlight> in_flight;
};

struct TickResult {
  TickStatus status = TickStatus::Braking;
  SolveReport solve;
  Command command;
  RefPoint reference;       // reference at this tick (heading unwrapped to the robot's)
  double t_s = 0.0;         // controller time of the tick
  double task_time_s = 0.0; // time since the task started
  bool late = false;        // answered at the reply deadline, before the solve ended (daemon)
  double error[3] = {0, 0, 0};  // robot-frame error x_e (eq. 3.3)
  double min_clearance_m = 0.0; // min over obstacles of |p - o| - r_o (+inf without obstacles)
  double estimate[5] = {0, 0, 0, 0, 0};       // the state at t the controller used (EKF, or as measured)
  double initial_state[5] = {0, 0, 0, 0, 0};  // x_0 of the OCP: the state predicted at t + dead time
  bool estimator_reset = false;               // the measurement jumped: the EKF restarted from it
  const char* brake_reason = "";  // why a Braking tick brakes
  double plan_slack = 0.0;        // largest obstacle-row slack of the applied plan (m^2; > 0: it enters a margin)
  long world_generation = 0;      // the obstacle set (World::generation) this tick was solved against
  // Path following (NaN for the other tasks): the progress state s_0 (m along
  // the path), s_0 / length (a closed path's counts laps), and the pose's
  // errors against the path: contouring (signed lateral distance to the
  // nearest point, left > 0) and lag (s_0 minus the nearest point's s).
  double progress_s = std::numeric_limits<double>::quiet_NaN();
  double progress_fraction = std::numeric_limits<double>::quiet_NaN();
  double contouring_m = std::numeric_limits<double>::quiet_NaN();
  double lag_m = std::numeric_limits<double>::quiet_NaN();
  // Ticks in a row before this one whose solves were cut short (budget,
  // max_iter, a tiny step) and continued into this one's: 0 for a solve
  // started cold or from a converged one.
  int continued_ticks = 0;
  // The solve started cold (from the rollout guess): the first of a task, or
  // no usable iterate, or the pose jumped away from the iterate's (more than
  // kJumpM / kJumpRad).
  bool cold = false;
  // Stall: for stalled_s seconds the robot has stayed within kStallMoveM of
  // one spot (standing, or dithering there), not holding, not at its task's
  // end, no moving obstacle within the horizon's reach (it may be waiting for
  // one), and its error to the task has not fallen (kStallProgressM);
  // stalled once that is at least MpcSettings::stall_window_s. A signal
  // only: the command is unchanged.
  bool stalled = false;
  double stalled_s = 0.0;
  // A drive fault stands (drive_fault.hpp; set by whoever sends the command: nmpcd, the lockstep loop).
  bool drive_fault = false;
};

// The figures reported beside a tick (telemetry, state): reference at task
// time (heading unwrapped to the robot's), robot-frame error, clearance (to
// each obstacle's centre predicted at r.t_s, which must be set).
void describe_tick(const Reference& ref, double task_time_s, const double pose[3],
                   const std::vector<Obstacle>& obstacles, TickResult& r);

class MpcController {
 public:
  MpcController(const MpcSettings& settings, std::shared_ptr<const Reference> reference,
                std::vector<Obstacle> obstacles = {});

  // New task: task time restarts at the next tick, which is solved cold.
  void set_reference(std::shared_ptr<const Reference> reference);
  // New obstacle set, as a published World: its generation is reported by
  // every later tick (TickResult::world_generation). An obstacle with the
  // track id of one in the previous set keeps its slot and multipliers; a set
  // without ids the size of a previous set without ids is the same obstacles
  // moved, in order. Never rebuilds the problem by itself: obstacles take
  // slots at the next tick. Throws std::invalid_argument (naming the obstacle,
  // the key and the value: why_invalid()) for an invalid one or a repeated id,
  // and then keeps the previous world.
  void set_world(WorldPtr world);
  // The same for a bare set: a World of generation world_generation() + 1.
  void set_obstacles(std::vector<Obstacle> obstacles);
  const WorldPtr& world() const { return world_; }
  long world_generation() const { return world_generation_; }
  // Times the Ipopt problem was built (the first included): a growth of the
  // obstacle slots beyond capacity.
  long builds() const { return builds_; }

  // One control step; the solve's budget is at most max_budget_s.
  TickResult tick(const TickInput& in, double max_budget_s = std::numeric_limits<double>::infinity());
  // The same for a pose alone (velocities as last commanded).
  TickResult tick(double t_s, const double pose[3],
                  double max_budget_s = std::numeric_limits<double>::infinity());
  // Takes over what a controller being replaced (config reload) knows of the
  // robot: the commands sent (dead-time prediction) and, for the same task, the
  // task time (a circle keeps its phase). Its plan is not taken: the problem may differ.
  void inherit(const MpcController& old, bool same_task);
  // Ends a running solve at its next iteration, and every later one (shutdown).
  // The only member that may be called from another thread.
  void abort() { abort_ = true; }
  // False until the first tick of the current task (whose solve is cold).
  bool task_started() const { return task_started_; }
  // True while a reached point goal is held (TickStatus::Holding).
  bool holding() const { return holding_; }
  static constexpr int kReleaseTicks = 3;
  // Obstacle-row slack (m^2) above which a plan counts as entering a margin
  // (the interior point leaves ~1e-9 on inactive slacks).
  static constexpr double kSlackTolerance = 1e-6;
  // A pose this far from the latest iterate's (at the time of x_0) is a jump
  // (a re-localisation, the robot moved by hand): the iterate is no start.
  static constexpr double kJumpM = 0.3, kJumpRad = 0.3;
  // The stall detector (TickResult::stalled): the displacement (m) that
  // counts as moving, and the least fall of the error (m: distance to the
  // reference, or the robot's arc position on a path) that counts as
  // progress (or kStallProgressShare of the error, if less); within kStallProgressM of a point goal (or of its tolerance, if
  // larger) or an open path's end the task counts as reached.
  static constexpr double kStallMoveM = 0.1, kStallProgressM = 0.05, kStallProgressShare = 0.1;
  // Records a command sent for the STATUS at t_s (the daemon: one whose tick
  // was not solved here, or an answer that differed from this controller's).
  void record_sent(double t_s, const Command& u);
  // The command this controller gave for the STATUS at t_s did not go out (the
  // daemon sent a replay, a brake, a SKIP or a STOP instead): the robot did not
  // move along that tick's iterate; the next solve shifts it to where the
  // robot then is (fitted_shift), not by the intervals elapsed.
  void command_not_sent(double t_s);
  // The state at t + dead time from the measured state x (model size), through
  // the commands sent before t (history).
  void predict(double t_s, const double* x, double* out, Command* achieved = nullptr) const;
  const DiscreteModel& model() const { return *model_; }

  const MpcSettings& settings() const { return s_; }
  const Reference& reference() const { return *reference_; }
  const std::vector<Obstacle>& obstacles() const { return world_->obstacles; }  // all of them, pruned or not
  const Ocp& ocp() const { return *ocp_; }
  // Last accepted plan (empty when there is none for this task).
  const Plan& plan() const { return plan_; }
  bool has_plan() const { return !plan_.empty(); }
  const double* plan_state(int k) const { return plan_.x[k].data(); }
  double plan_time() const { return plan_.t_s; }

  Command clip(Command c) const { return clip_command(s_.ocp, c); }
  // Zero velocity, as fast as the drive brakes after `last`.
  Command brake(const Command* last = nullptr) const { return brake_command(s_.ocp, last); }

 private:
  TickResult step(const TickInput& in, double max_budget_s);  // tick() without describe_tick()
  // step()'s steps, in order (see step()).
  void record_previous(const TickInput& in);
  bool start_task(double t_s);
  void estimate_state(const TickInput& in, double* measured, TickResult& r);
  void hold(const Command& last, TickResult& r);
  void solve_from(const double* x0, const Command& last, bool first_of_task, double max_budget_s, TickResult& r);
  void apply_or_fall_back(const double* x0, const Command& last, TickResult& r);
  void build(int capacity);
  void assign_slots(const double* x0, double t0);
  static void check_world(const std::vector<Obstacle>& obstacles);
  void forget_slot(int j);
  void fill_references(double tau, double theta);
  // Enters or leaves the hold at a point goal from x0 and the command acting then.
  // t0: the time of x0. A predicted obstacle coming at the robot ends the hold.
  bool update_hold(const double* x0, const Command& acting, double t0);
  bool threatened(const double* p, double t0) const;
  void rest_state(const double* x0, Command acting, double* out) const;
  void warm_start(int shift, const double* x0);
  void start_progress(bool warm, int shift, const double* x0);
  bool jumped(int shift, const double* x0) const;
  int fitted_shift(int elapsed, const double* x0) const;
  void cold_start(const double* x0, const Command& last);
  void keep_iterate(double t_s, const TickResult& r);
  void update_stall(const TickInput& in, TickResult& r);
  bool moving_obstacle_near(const double* p, double t) const;
  void keep_plan(double t_s);
  void fill_plan(Plan& plan, double t_s) const;
  FallbackDecision check_plan(const Plan& plan, double t_s, const double* x0, const Command& last) const;

  MpcSettings s_;
  std::shared_ptr<const DiscreteModel> model_;
  std::shared_ptr<const Reference> reference_;
  std::unique_ptr<Ocp> ocp_;
  std::unique_ptr<IpoptSolver> solver_;

  std::atomic<bool> abort_{false};
  bool task_started_ = false;
  bool holding_ = false;  // at the point goal (see the top of this file)
  int outside_ = 0;       // consecutive ticks outside twice the tolerance while holding
  double task_t0_ = 0.0;
  // Path following: the progress s_0 of the last solve (NaN before the first of a task).
  double progress_ = std::numeric_limits<double>::quiet_NaN();
  // Last accepted plan: the fallback, never a failed solve's output.
  Plan plan_;
  Plan candidate_;  // a soft solve that enters a margin, checked before it becomes plan_
  // Latest finite primal-dual iterate, accepted or not: the next warm start,
  // so that a hard problem keeps making progress over ticks.
  bool have_guess_ = false;
  double guess_t_ = 0.0;
  // A guess from a solve cut short: the barrier it had reached (0: none, it
  // converged) and how many ticks in a row it has been continued.
  double guess_mu_ = 0.0;
  int guess_continued_ = 0;
  // Whether the guess's first control was sent: if not (a fallback, a brake,
  // a SKIP), the robot did not move along it, and the shift fits where it is.
  bool guess_applied_ = false;
  // The guess was applied here, but the daemon sent something else for it
  // (command_not_sent): the next shift is fitted to the robot's pose.
  bool guess_overridden_ = false;
  std::vector<double> guess_z_, guess_lambda_, guess_zl_, guess_zu_;
  // The commands in flight (the daemon's record when it gives one), for the prediction.
  InFlight in_flight_;
  std::unique_ptr<Ekf> ekf_;  // null: the measurement is the state
  Command ekf_velocities_;    // the velocities measured at the estimator's last update
  Command x0_achieved_;       // the velocities the drive has reached at this tick's x0 (predict())
  // The world (every obstacle), and the slot each holds in the problem (-1: pruned).
  WorldPtr world_;
  std::vector<int> slot_of_, next_slot_of_;  // next_slot_of_, kept_: set_world()'s workspaces
  std::vector<char> kept_;
  std::vector<char> reachable_;  // assign_slots()'s workspace
  long builds_ = 0;
  long world_generation_ = 0;
  // The stall detector: the time, error and position of the last tick that
  // moved or made progress (valid: set since the task started).
  bool stall_valid_ = false;
  double stall_t0_ = 0.0, stall_e0_ = 0.0, stall_x0_ = 0.0, stall_y0_ = 0.0;
  double stall_last_t_ = 0.0;  // the previous tick's time (a gap restarts the clock)
};

}  // namespace nmpc
