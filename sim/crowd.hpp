// Walkers: people of a simulated world who turn without telling, and the
// tracker that reports them to the controller as a real people tracker would.
//
// A walker is blind to the robot (it never avoids it). It walks at its speed,
// turning at a bounded rate and accelerating at a bounded rate (no instant
// heading or speed jump): every U(turn.every_s) seconds it picks a new
// heading, by U(turn.deg) degrees either way, or, with probability
// turn.aimed, straight at where the robot is then. With a goal it walks to it
// (braking to stop there), then stops or walks on (and turns from then on).
// With trigger_m it stands at its start until the robot comes that close
// (stepping out from behind an occluder; hidden_until_start: the tracker does
// not see it while it stands).
//
// Everything random is drawn from the seed, one generator per walker, so the
// lockstep closed loop (sim/closed_loop) and the fake robot (sim/fake_robot)
// move the walkers identically for the same robot path: both advance them
// once per fine plant step, with the robot's true position.
#pragma once

#include <array>
#include <random>
#include <string>
#include <vector>

#include "config/config.hpp"
#include "solver/world.hpp"

namespace nmpc::sim {

struct WalkerSpec {
  double x = 0, y = 0;           // start (m)
  double heading_rad = 0;        // initial heading (with a goal: towards it)
  double speed_mps = 0.5;        // walking speed
  double r = 0.3;                // the person's radius (m)
  std::array<double, 2> turn_every_s{0, 0};  // [a, b]; b = 0: never turns
  std::array<double, 2> turn_deg{45, 135};   // turn magnitude range, either way
  double aimed = 0.0;            // share of turns straight towards the robot (0..1)
  double turn_rate_radps = 3.0;  // heading rate bound (also bounded by accel / speed)
  double accel_mps2 = 1.5;       // speed change and centripetal acceleration bound
  bool has_goal = false;
  std::array<double, 2> goal{0, 0};
  bool walk_on = false;          // at the goal: false = stop there, true = walk on
  double trigger_m = 0.0;        // > 0: stands until the robot is within this of its start
  bool hidden_until_start = false;
};

// The walkers of a config's sim.walkers (config/config.hpp SimWalker).
std::vector<WalkerSpec> walker_specs(const std::vector<config::SimWalker>& w);

struct WalkerState {
  double x = 0, y = 0, heading = 0, speed = 0;  // true state
  double vx = 0, vy = 0;                        // true velocity
  bool started = false, at_goal = false;
};

class Crowd {
 public:
  Crowd(std::vector<WalkerSpec> specs, unsigned seed);
  std::size_t size() const { return specs_.size(); }
  const WalkerSpec& spec(std::size_t i) const { return specs_[i]; }
  const WalkerState& state(std::size_t i) const { return st_[i]; }
  double time() const { return t_; }
  // Integrates every walker by h (s), the robot (blindly ignored but for aimed
  // turns and triggers) at (rx, ry).
  void step(double h, double rx, double ry);
  // Every walker's step up to time t in steps of at most max_step_s.
  void advance_to(double t, double rx, double ry, double max_step_s = 1e-3);
  // Is walker i reported by a tracker (not hidden behind its occluder)?
  bool visible(std::size_t i) const { return !(specs_[i].hidden_until_start && !st_[i].started); }
  long turns() const { return turns_; }

 private:
  std::vector<WalkerSpec> specs_;
  std::vector<WalkerState> st_;
  std::vector<double> target_heading_, next_turn_t_;
  std::vector<std::mt19937> rng_;
  double t_ = 0.0;
  long turns_ = 0;
};

// --- What the tracker tells the controller -------------------------------
// The obstacle kind of a tracked person (its motion bounds: solver/world.hpp),
// set in this one place for both feeds: the lockstep world and the control
// API's set_obstacles.
inline void mark_person(Obstacle& o) { o.kind = ObstacleKind::Person; }
inline constexpr const char* kPersonKindJson = "\"kind\": \"person\", ";

struct TrackerSettings {
  double noise_m = 0.01;         // std dev of each reported centre coordinate
  double robot_radius_m = 0.55;  // added to the walker's radius (Seekur Jr.: 1.05 x 0.84 m)
  long first_id = 100;           // walker i is reported with id first_id + i
  unsigned seed = 1;
};

// Every call is one sighting: each visible walker at time t with noise, its
// velocity from its last two sightings (0 at the first), stamped t, r =
// walker radius + robot radius, its id, its kind (mark_person).
class Tracker {
 public:
  explicit Tracker(const TrackerSettings& s) : s_(s), rng_(s.seed * 2654435761u + 97u) {}
  const TrackerSettings& settings() const { return s_; }
  void sense(const Crowd& crowd, double t, std::vector<Obstacle>& out);

 private:
  struct Last {
    bool seen = false;
    double t = 0, x = 0, y = 0;
  };
  TrackerSettings s_;
  std::mt19937 rng_;
  std::vector<Last> last_;
};

// The tracker's people as a set_obstacles request's "obstacles" array
// entries (no brackets): id, x, y, r, vx, vy, t and the person kind.
std::string persons_json(const std::vector<Obstacle>& obs);

}  // namespace nmpc::sim
