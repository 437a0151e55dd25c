// The one check of every command that leaves nmpcd.
//
// Whatever produced a command (a fresh solve, a solve that finished after a
// newer obstacle set arrived, the deadline fallback, the controller's own
// replay), it goes out only through CommandCheck::decide, at the moment it is
// sent, against the world as it is then (the newest World):
//
//   1. the state when the command will act: from the measured state of the
//      STATUS it answers (pose and measured v, omega), through the commands
//      already in flight over the dead time, with the controller's own model
//      (lag included) — MpcController::predict's computation, on the
//      daemon's side;
//   2. the proposal re-simulated from there with that model, each control
//      rate-limited after the one before, then braking to rest
//      (checked_fallback): a fresh plan and a replay of the last accepted
//      plan alike for at most fallback_intervals (the robot can always stop
//      clear after what it was sent, whether or not a later solve succeeds);
//   3. passed: its first control goes out. Refused: the checked replay of the
//      last accepted plan, else the brake (zero, as fast as the acceleration
//      limits allow: the least a drive can do). Only when the brake itself
//      does not stop clear either (an obstacle coming at the robot) does a
//      fresh plan that is clear over its whole horizon go out instead (evade).
//
// Outgoing::sent names what went out and, when the proposal was refused, why
// (telemetry's `sent` column): see kSent* below.
#pragma once

#include <cstddef>
#include <memory>
#include <vector>

#include "solver/fallback.hpp"
#include "solver/model.hpp"
#include "solver/mpc.hpp"
#include "solver/world.hpp"

namespace nmpc {

// What a command is for: the STATUS it answers, as measured.
struct Measured {
  double t_s = 0.0;            // controller time of the STATUS
  double pose[3] = {0, 0, 0};  // x, y, theta
  double v = 0.0, omega = 0.0;
};

// What is proposed to go out.
struct Proposal {
  enum class Kind {
    Plan,    // a fresh plan made for this STATUS (first control = its command)
    Replay,  // replay the last accepted plan (deadline, or the solve failed)
    Brake,   // the controller asked to brake (hold, failed solve): never refused
  } kind = Kind::Brake;
  const Plan* plan = nullptr;    // Kind::Plan: the fresh plan
  long world_generation = 0;     // the World the plan was solved against
  bool late = false;             // answered at the reply deadline
};

struct Outgoing {
  Command command;
  enum class What { Plan, Replay, Brake } what = What::Brake;
  const char* sent = "";    // telemetry's `sent`
  const char* reason = "";  // why a proposal was refused or why it brakes ("" when it went out as proposed)
  bool refused = false;     // the proposal did not pass
};

// Values of Outgoing::sent.
inline constexpr const char* kSentCmd = "cmd";                  // a fresh plan passed
inline constexpr const char* kSentReplay = "replay";            // the controller's replay passed
inline constexpr const char* kSentBrake = "brake";              // the controller braked
inline constexpr const char* kSentLateReplay = "late_replay";   // at the deadline: the replay passed
inline constexpr const char* kSentLateBrake = "late_brake";     // at the deadline: no safe replay
// A fresh plan solved against an older obstacle set than the newest failed
// the check (what went out instead: status Fallback = replay, Braking = brake).
inline constexpr const char* kSentStaleWorld = "stale_world";
// A fresh plan solved against the newest set failed the check: the robot
// could not stop clear after its first intervals (its own horizon may be
// clear: e.g. a moving obstacle alongside, or the measured state differs from
// what the solve predicted).
inline constexpr const char* kSentRefused = "refused";
// A fresh plan failed the stop-clear check, and so did every alternative (the
// replay, the brake itself: an obstacle is coming at the robot), but the plan
// stays clear over its whole horizon and stops clear after it: the plan went out.
inline constexpr const char* kSentEvade = "evade";
// A replay proposed by the controller failed the check against the newest set.
inline constexpr const char* kSentReplayRefused = "replay_refused";

class CommandCheck {
 public:
  // The model, bounds, acceleration limits, dead time and replay length of the controller.
  explicit CommandCheck(const MpcSettings& s);

  // New settings (config reload); the commands in flight stay known.
  void configure(const MpcSettings& s);
  // A new connection: the robot may have stopped or been moved; nothing
  // sent before is known to be in flight.
  void reset();
  // The command that went out for the STATUS at controller time t_s. This is
  // the daemon's one record of what was sent (it reads last_recorded()).
  void record_sent(double t_s, const Command& u);
  struct Sent {
    double t_s;  // controller time of the STATUS it answered
    Command u;
  };
  // The newest command recorded since the last reset (null: none).
  const Sent* last_recorded() const { return history_.empty() ? nullptr : &history_.back(); }

  // The state (model size) when a command for m would act, at m.t_s + dead time.
  void predict(const Measured& m, double* x0) const;
  // checked_fallback of `plan` from that state for `intervals` intervals.
  FallbackDecision check(const Plan& plan, int intervals, const Measured& m, const World& world) const;
  // The same for braking now (zero, as fast as the acceleration limits allow).
  FallbackDecision check_brake(const Measured& m, const World& world) const;

  // THE decision: the proposal if it passes, else the checked replay of
  // `accepted` (the last plan that went out; may be empty), else the brake.
  Outgoing decide(const Proposal& p, const Plan& accepted, const Measured& m, const World& world) const;

  const MpcSettings& settings() const { return s_; }

 private:
  Command last_sent(const Measured& m) const;

  MpcSettings s_;
  std::unique_ptr<DiscreteModel> model_;
  std::vector<Sent> history_;  // oldest first; those that may still act
  std::size_t cap_ = 0;
};

}  // namespace nmpc
