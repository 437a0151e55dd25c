// Lockstep closed loop of a controller and a simulated plant (scored by sim/score.hpp).
#pragma once

#include <functional>
#include <limits>
#include <memory>
#include <vector>

#include "sim/crowd.hpp"
#include "sim/plant.hpp"
#include "sim/score.hpp"
#include "solver/command_check.hpp"
#include "solver/drive_fault.hpp"
#include "solver/mpc.hpp"

namespace nmpc::sim {

struct TickRow {
  PlantState truth;     // plant state when the status was taken
  PlantState measured;  // what the controller saw
  TickResult result;
  const char* sent = "";  // with the check (the default): what it sent (kSentCmd, kSentYield, ...)
  bool brakes = false;    // the command is the brake: zero, the drive's own brake (Outgoing::drive_brakes)
};

struct RunLog {
  std::vector<TickRow> ticks;
  PlantState final_state;
  // Over every fine integration step of the true path, against every
  // obstacle's true position at that instant (the field's, or the
  // controller's obstacles as they move).
  double min_clearance_m;
  double violated_s = 0.0;       // time the true path spent inside an obstacle (clearance < 0)
  int violations = 0;            // times it entered one
  bool commands_in_bounds = true;
  double accel_limited_s = 0.0;  // Plant::accel_limited_s() at the end
  // With the check: drive faults raised (solver/drive_fault.hpp), and the time of the first (NaN: none).
  int drive_faults = 0;
  double first_drive_fault_t = std::numeric_limits<double>::quiet_NaN();
  double drive_short_longest_s = 0.0;  // DriveFault::longest_short_s() at the end
  double drive_shortfall_peak[2] = {0, 0};  // DriveFault::peak_shortfall() at the end
};

// One controller and its plant, one tick at a time (lockstep): step() takes a
// status, ticks the controller, applies its command at once and advances the
// plant by dt. run_closed_loop() is a loop of step(); a caller that schedules
// ticks itself (nmpc-multi: many robots, wall-clock releases) calls step().
//
// With an ObstacleField the obstacles are the field's: before every tick the
// controller is fed what the sensor sees at the status time (a new World,
// same ids), and the clearance is against the field's true positions.
class ClosedLoop {
 public:
  // check: every command through the one check (check_commands below), as nmpcd sends it.
  ClosedLoop(MpcController& mpc, Plant& plant, int expected_ticks = 0, ObstacleField* field = nullptr,
             SensorSettings sensor = {}, bool check = true);
  // Walkers (sim/crowd.hpp): the crowd moves with every fine plant step (its
  // aimed turns and triggers see the robot's true position); before every
  // tick the tracker's sighting at the status time, with `statics` (the
  // world's static obstacles, which the set replaces too), is fed as a new
  // World. The clearance then counts each walker's disc as its radius plus
  // the tracker's robot radius, at its true position.
  void set_crowd(Crowd* crowd, Tracker* tracker, std::vector<Obstacle> statics);
  // Called after every fine plant step with the true state (the crowd, if
  // any, already moved to the same time): for scoring.
  std::function<void(const PlantState&)> on_step;
  // As nmpcd sends commands: every tick's proposal (its fresh plan, the
  // controller's replay or its brake) goes through the one check of every
  // outgoing command (CommandCheck::decide, as daemon/service.cpp's
  // answer_cmd) against the newest world, the check's record of what went
  // out is the controller's (TickInput::in_flight), and a tick whose own plan
  // did not go out is told to the controller (command_not_sent). On by
  // default; off: the controller's command is applied as it is (what the
  // controller alone does, for comparison).
  void check_commands(bool on);
  const TickRow& step();
  // One period without the controller: the plant runs u (what a bridge does
  // when nmpcd stops answering: the last command held, then zero); the
  // obstacles and the clearance go on as in step().
  void coast(const Command& u);
  const RunLog& log() const { return log_; }
  // The drive fault as nmpcd keeps it (a new task set on the controller clears it: clear()).
  DriveFault& drive_fault() { return drive_fault_; }
  // The log, with final_state set to the plant's state now.
  RunLog finish();

 private:
  double clearance(const PlantState& s) const;
  void track(const PlantState& s);
  MpcController& mpc_;
  Plant& plant_;
  RunLog log_;
  ObstacleField* field_;
  SensorSettings sensor_;
  std::vector<Obstacle> sensed_;
  bool inside_ = false;
  std::unique_ptr<CommandCheck> check_;
  std::shared_ptr<const Plan> accepted_;
  DriveFault drive_fault_;
  double unsent_t_ = std::numeric_limits<double>::quiet_NaN();
  Crowd* crowd_ = nullptr;
  Tracker* tracker_ = nullptr;
  std::vector<Obstacle> statics_;
};

// Runs `duration_s` of robot time: every dt_s a status is taken, the controller
// ticks and its command is applied at once (lockstep).
RunLog run_closed_loop(MpcController& mpc, Plant& plant, double duration_s, ObstacleField* field = nullptr,
                       SensorSettings sensor = {}, bool check = true);

// The true path at every status time, and the ticks as telemetry would show them.
std::vector<PathSample> true_path(const RunLog& log);
std::vector<TickSample> tick_samples(const RunLog& log);

// The scores of sim/score.hpp on a lockstep run.
PointScore score_point(const RunLog& log, double gx, double gy, double gtheta);
// RMS over the ticks with task time >= from_s (the second lap).
TrackScore score_tracking(const RunLog& log, const Reference& ref, double from_s);
TimingScore score_timing(const RunLog& log, int skip_first = 1);

}  // namespace nmpc::sim
