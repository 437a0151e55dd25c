// The one check of every command that leaves nmpcd.
//
// Whatever produced a command (a fresh solve, a solve that finished after a
// newer obstacle set arrived, the deadline fallback, the controller's own
// replay or brake), it goes out only through CommandCheck::decide, at the
// moment it is sent, against the world as it is then (the newest World).
//
// Its invariant is passive motion safety: whatever the obstacles do within
// their motion bounds (world.hpp: a person's reach grows from its stamp), if a
// contact happens the robot is at rest.
//
//   1. the state when the command will act: from the measured state of the
//      STATUS it answers, through the commands in flight (in_flight.hpp: the
//      one record of what went out, shared with the controller; a late reply
//      acts later), with the controller's model (lag included);
//   2. the proposal re-simulated from there, each control rate-limited after
//      the one before, then braking at the drive's braking limit until the
//      robot is at rest (checked_fallback): while it moves, no obstacle may
//      be able to cover it, and it never goes deeper into one it is already
//      inside of. A fresh plan for fallback_intervals, or else for its whole
//      horizon; a replay of the last accepted plan for as many intervals as
//      it was passed for (the robot can always be brought to rest after what
//      it was sent, whether or not a later solve succeeds);
//   3. nmpcd may fail right after it: the bridge then holds the command for
//      robot.bridge_hold_s (its hold or reply timeout) and the drive brakes.
//      A command also passes only if that holds clear too (held()); unless
//      the brake itself does not pass (then nothing is certified against a
//      failure, and the motion that passes the check is the best left);
//   4. passed: its first control goes out. Refused: the checked replay of the
//      last accepted plan, else the brake (zero, which the drive brakes from
//      at its braking limit: the one that stops soonest, held or not).
//   5. Whenever the brake is what would go out and it does not pass either,
//      or the robot will stand where an obstacle is predicted to come (a
//      person walking at a robot that holds its goal, brakes or whose solves
//      fail), a motion away is sought: the fresh plan over its whole horizon
//      (evade) or one of a few arcs away (yield), each through the same
//      check; the one that keeps most room from the predicted obstacles goes out.
//
// Outgoing::sent names what went out and, when the proposal was refused, why
// (telemetry's `sent` column): see kSent* below.
#pragma once

#include <algorithm>
#include <cstddef>
#include <memory>
#include <vector>

#include "solver/fallback.hpp"
#include "solver/in_flight.hpp"
#include "solver/model.hpp"
#include "solver/mpc.hpp"
#include "solver/world.hpp"

namespace nmpc {

// What a command is for: the STATUS it answers, as measured.
struct Measured {
  double t_s = 0.0;            // controller time of the STATUS
  double pose[3] = {0, 0, 0};  // x, y, theta
  double v = 0.0, omega = 0.0;
  // The reply goes out this long after its STATUS arrived (real time): it acts
  // that much later than at t_s + dead time; until then what is in flight acts.
  double late_s = 0.0;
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
  // Yield: an arc away from an obstacle coming at the robot (not a plan of the controller's).
  enum class What { Plan, Replay, Brake, Yield } what = What::Brake;
  const char* sent = "";    // telemetry's `sent`
  const char* reason = "";  // why a proposal was refused or why it brakes ("" when it went out as proposed)
  bool refused = false;     // the proposal did not pass
  // A fresh plan that went out: the intervals it was checked for (the
  // caller keeps it as the accepted plan with Plan::certified_intervals = this).
  int certified = 0;
  // The brake: zero, which the drive brakes from by itself at its braking
  // limit (a ramp step would be held at its speed if nmpcd failed after it).
  // The caller records it like a STOP (record_sent's stop): the next command
  // ramps from the measured velocities, not from zero.
  bool drive_brakes = false;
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
// A fresh plan failed the check of its first intervals and the stop after
// them, and so did the brake itself (an obstacle is coming at the robot), but
// it passed over its whole horizon and the stop after it: the plan went out.
inline constexpr const char* kSentEvade = "evade";
// A replay proposed by the controller failed the check against the newest set.
inline constexpr const char* kSentReplayRefused = "replay_refused";
// Instead of the brake (the robot would stand where an obstacle is predicted
// to come, or the brake itself did not pass): an arc away that passed the check.
inline constexpr const char* kSentYield = "yield";

class CommandCheck {
 public:
  // The model, bounds, acceleration limits, dead time and replay length of the controller.
  explicit CommandCheck(const MpcSettings& s);

  // New settings (config reload); the commands in flight stay known.
  void configure(const MpcSettings& s);
  // A new connection: the robot may have stopped or been moved; nothing
  // sent before is known to be in flight.
  void reset() { in_flight_.reset(); }
  // The line that went out for the STATUS at controller time t_s (a STOP:
  // stop true; late_s: how much later than a prompt reply it went out). This
  // is the daemon's one record of what was sent; the controller gets a copy.
  void record_sent(double t_s, const Command& u, double late_s = 0.0, bool stop = false) {
    in_flight_.record(t_s, u, late_s, stop);
  }
  // The STATUS m arrived: what no longer acts is forgotten, and what acted
  // when the drive is not following it (in_flight.hpp). True: it was not.
  bool reconcile(const Measured& m) { return in_flight_.reconcile(m.t_s, {m.v, m.omega}); }
  const InFlight& in_flight() const { return in_flight_; }

  // When a command for m acts: m.t_s + dead time + m.late_s.
  double acts_at(const Measured& m) const { return m.t_s + s_.dead_time_s + std::max(0.0, m.late_s); }
  // The state (model size) then, and the velocities the drive has reached then.
  void predict(const Measured& m, double* x0, Command* achieved = nullptr) const;
  // checked_fallback of `plan` from that state for `intervals` intervals.
  FallbackDecision check(const Plan& plan, int intervals, const Measured& m, const World& world) const;
  // The same for braking now (zero, as fast as the drive brakes).
  FallbackDecision check_brake(const Measured& m, const World& world) const;
  // u held from when it acts for robot.bridge_hold_s, then the drive's stop:
  // what the robot does if nmpcd fails right after sending u. True when that
  // passes the check too (always with bridge_hold_s 0, and for zero).
  bool held(const Command& u, const Measured& m, const World& world) const;

  // THE decision: the proposal if it passes, else the checked replay of
  // `accepted` (the last plan that went out; may be empty), else the brake,
  // or instead of the brake a motion away (see the top).
  Outgoing decide(const Proposal& p, const Plan& accepted, const Measured& m, const World& world) const;

  // The least clearance (m) from the obstacles' predicted centres (their
  // reported motion, no bounds) of where the robot stands after driving
  // `plan` from m's state for `intervals` and braking, over twice the
  // horizon; +inf without obstacles.
  double predicted_clearance(const Plan& plan, int intervals, const Measured& m, const World& world) const;
  // The arcs a yield chooses from: (v, omega) for 1 + n intervals, n of these
  // (check()'s count: the intervals after the first), then the brake. Not
  // fewer than a fresh plan's fallback_intervals: a one-interval step away,
  // certified as that interval and the brake, is held for two intervals if
  // nmpcd hangs after it (the bridge's reply timeout), three if it answers SKIP
  // (hold_s); measured: it made the circle crossing's no-contact runs 37 of 50
  // instead of 29, and with nmpcd silenced after it moving contacts came back.
  static constexpr int kYieldIntervals[3] = {2, 4, 8};

  const MpcSettings& settings() const { return s_; }
  const DiscreteModel& model() const { return *model_; }  // the controller's model (its lag)

 private:
  Plan stop_plan(const Measured& m) const;
  // A motion away instead of the brake in `out`, if one passes and keeps more room.
  void seek_way_out(const Measured& m, const World& world, Outgoing& out) const;

  MpcSettings s_;
  std::unique_ptr<DiscreteModel> model_;
  InFlight in_flight_;
};

}  // namespace nmpc
