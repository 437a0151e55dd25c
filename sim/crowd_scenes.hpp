// The crowd scenes (docs/crowd.md): a point-stabilisation route among walkers
// who do not avoid the robot, generated from a seed; and one lockstep run of
// the real controller (real Ipopt solves) on the perfect or the lagged plant,
// scored on the plant's true poses against the walkers' true positions.
// Shared by bench/nmpc_crowd.cpp (many seeds) and tests/test_crowd.cpp (few).
#pragma once

#include <array>
#include <cstdio>
#include <string>
#include <vector>

#include "config/config.hpp"
#include "sim/crowd.hpp"
#include "sim/plant.hpp"

namespace nmpc::sim {

struct CrowdScene {
  std::string name;
  std::array<double, 3> start{0, 0, 0}, goal{0, 0, 0};
  std::vector<WalkerSpec> walkers;
  std::vector<Obstacle> statics;  // r = obstacle + robot radius, as nmpcd is told
  double time_limit_s = 40.0;     // the goal must be reached within this
};

// walker | circle | corridor | overtake | stepout
const std::vector<std::string>& crowd_scene_names();
// Throws std::invalid_argument naming the scene for an unknown name.
CrowdScene make_crowd_scene(const std::string& name, unsigned seed);

// The plants: "perfect" (commands act at once) or "lagged" (0.2 s dead time,
// 0.3 m/s^2, 100 deg/s^2; no pose noise). The controller is the shipped
// template config/seekur-jr.json (its limits, weights, margin, EKF, solver),
// lockstep, told the plant's drive (perfect: no dead time, no acceleration
// limit; lagged: the template's own drive values, which are these).
PlantSettings crowd_plant(const std::string& plant);
config::Config crowd_config(const config::Config& templ, const CrowdScene& scene, const std::string& plant);

constexpr double kRobotRadius = 0.55;    // Seekur Jr. (tracker: walker r + this)
constexpr double kMovingSpeed = 0.05;    // m/s: above it the robot counts as moving
constexpr double kGoalPos = 0.05, kGoalTheta = 0.1;  // "reached": within 5 cm and 0.1 rad (true pose)
constexpr double kAfterGoalS = 3.0;      // a run goes on this long after the goal was reached

struct CrowdResult {
  int contacts = 0;                // entries into a walker's disc (walker r + robot r)
  double deepest_m = 0.0;          // max penetration (m, >= 0)
  int moving_entries = 0;          // entries that began with |v| > kMovingSpeed
  double moving_contact_s = 0.0;   // time in contact with |v| > kMovingSpeed
  double max_contact_speed = 0.0;  // max |v| while in contact
  double closing_s = 0.0;          // time inside with the robot's own velocity towards the walker's centre
  double min_clearance_m = 0.0;    // against walkers (negative: inside)
  double min_static_clearance_m = 0.0;  // against the static obstacles (as nmpcd is told them)
  bool reached = false;
  double time_to_goal_s = -1.0;
  double still_s = 0.0;            // before the goal (or the limit): |v| < 0.01 and |omega| < 0.01
  double duration_s = 0.0;
  double stepout_speed = -1.0;     // stepout: the robot's speed when the walker set off
  int ticks = 0, failed_ticks = 0;
  int yield_ticks = 0, evade_ticks = 0, refused_ticks = 0;  // what the check sent (checked runs)
  double silenced_at_s = -1.0;     // CrowdSilence: when nmpcd fell silent (-1: it did not)
};

// nmpcd falling silent in the middle of a run: after the first tick at which
// the robot moves (> kMovingSpeed) with a walker within within_m of contact,
// no more replies; the bridge holds the last command for hold_s (its hold or
// reply timeout, in whole periods) and then sends zero, and the run goes on
// until the robot has been at rest for 2 s (or the time limit).
// braking: only at a tick whose command is the brake (the controller's or the check's).
struct CrowdSilence {
  double hold_s = 0.0;
  double within_m = 1.5;
  bool braking = false;
};

// One run; with_walkers false: the same scene without its walkers (the
// empty world's time to goal). checked (default): every command goes through
// the one check of every outgoing command, as nmpcd sends it
// (ClosedLoop::check_commands); false: the controller's command as it is.
// trace, when given: one CSV row per tick (the true pose and speed, what the
// check sent, the controller's status, and each walker's true distance to the
// robot's disc: negative inside), for looking into one run.
CrowdResult run_crowd(const config::Config& templ, const CrowdScene& scene, const std::string& plant,
                      unsigned seed, bool with_walkers = true, bool checked = true, std::FILE* trace = nullptr,
                      const CrowdSilence* silence = nullptr);

}  // namespace nmpc::sim
