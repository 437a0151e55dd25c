// nmpcd configuration: plain data read from one JSON file, validated strictly.
// Every key is listed in README.md ("Configuration"); an unknown key, a wrong
// type or an out-of-range value throws ConfigError naming the file, the key
// path, the value and what is allowed. Depends on nothing else of ours.
#pragma once

#include <array>
#include <map>
#include <stdexcept>
#include <string>
#include <variant>
#include <vector>

#include <nlohmann/json_fwd.hpp>

#include "perception/settings.hpp"
#include "solver/world.hpp"

namespace nmpc::config {

struct ConfigError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

struct Endpoint {
  std::string host = "127.0.0.1";
  int port = 0;
};

struct RobotConfig : Endpoint {
  double status_timeout_s = 0.0;  // default 3 * dt_s
  // realtime: a robot. Each STATUS is answered by arrival + reply_deadline_s
  //   at the latest (by the checked fallback when the solve is not done).
  // lockstep: a simulator that waits for every reply. No deadline, no solve
  //   budget (solver.max_iter bounds a solve): results do not depend on the
  //   machine's speed. Never beside a real robot.
  std::string clock = "realtime";
  double reply_deadline_s = 0.0;  // default 0.8 * dt_s; must be < dt_s
  double dead_time_s = 0.0;       // from a STATUS's time until its command acts (reply latency included)
  // How long the bridge goes on with the last CMD when nmpcd stops answering
  // (nmpc-aria-bridge: the longer of its hold_s, 0.75 s, and one period plus
  // its reply_timeout_s). > 0: every command that goes out is also checked
  // held this long and then braked by the drive. 0 (the default): not; near
  // people it refuses most plans on a rate-limited drive (docs/safety.md).
  double bridge_hold_s = 0.0;
};

struct EstimatorConfig {
  std::string type = "none";  // none | ekf
  double pose_sigma_m = 0.005, heading_sigma_rad = 0.005;
  std::array<double, 2> velocity_sigma{0.0, 0.0};  // 0: reported v, omega not used
  double process_pos = 0.0005, process_heading = 0.0005;
  std::array<double, 2> process_vel{0.2, 0.3};
  double reset_gate = 25.0;
};

struct ModelConfig {
  std::string type = "kinematic";  // kinematic | actuated
  double tau_v_s = 0.3, tau_omega_s = 0.3;  // actuated: first-order lag time constants
};

struct ControlConfig : Endpoint {
  std::string token;  // empty: no token required
};

struct TaskConfig {
  enum class Type { Point, Circle, Trajectory, Path } type = Type::Point;
  std::array<double, 3> goal{0, 0, 0};  // point: x, y, theta
  std::array<double, 2> tolerance{0, 0};  // point, open path's end: reached within m, rad (0, 0: never, keep regulating)
  std::array<double, 2> center{0, 0};   // circle
  double radius_m = 1.5;
  double w0_radps = 0.15;
  std::string file;                     // trajectory CSV (path: x,y CSV), absolute after loading
  // path: the points (from "points", or read from "file"), joined by a C^2
  // spline (solver/path.hpp), followed at speed_mps; closed: a loop; reverse:
  // driven backwards. Validated: >= 2 distinct points (3 closed), finite, no
  // repeated consecutive point, no cusp.
  std::vector<std::array<double, 2>> points;
  double speed_mps = 0.3;
  // path: the desired speed at each point (m/s, > 0; from "speeds" or the
  // file's speed column), interpolated along the path; empty: speed_mps
  // everywhere. speed_names[i] names where speeds[i] came from (for errors).
  std::vector<double> speeds;
  std::vector<std::string> speed_names;
  bool closed = false, reverse = false;
};

// An obstacle as given (config or set_obstacles): the controller's Obstacle
// (solver/world.hpp), its t in robot time. Without t (has_t false) nmpcd
// stamps it on the conservative side (daemon/service.cpp, publish_world).
struct ObstacleConfig : Obstacle {
  bool has_t = false;
};

// An obstacle of the simulated world (the fake robot moves it and feeds it to
// nmpcd over the control API, as a sensor would). A walker changes its
// direction every turn_every_s (by a random angle, speed kept) without telling
// anyone.
struct SimObstacle {
  double x = 0, y = 0, r = 0, vx = 0, vy = 0;
  double turn_every_s = 0.0;  // > 0: a walker
};

// A walker of the simulated world (sim.walkers[i]; sim/crowd.hpp moves it):
// a person, blind to the robot, who turns without telling.
struct SimWalker {
  std::array<double, 2> start{0, 0};        // start: [x, y] (required)
  double speed_mps = 0.5;                   // speed (required), m/s
  double r = 0.3;                           // r: the person's radius (m)
  double heading_deg = 0.0;                 // heading_deg: initial heading (with a goal: towards it)
  std::array<double, 2> turn_every_s{0, 0}; // turn.every_s: [a, b] s between turns (absent: never turns)
  std::array<double, 2> turn_deg{45, 135};  // turn.deg: [lo, hi] degrees, either way
  double aimed = 0.0;                       // turn.aimed: share of turns straight towards the robot (0..1)
  double turn_rate_radps = 3.0;             // turn_rate_radps: heading rate bound
  double accel_mps2 = 1.5;                  // accel_mps2: speed change / centripetal bound
  bool has_goal = false;
  std::array<double, 2> goal{0, 0};         // goal: [x, y]: walks there,
  bool walk_on = false;                     // at_goal: "stop" (default) | "walk_on"
  double trigger_m = 0.0;                   // trigger_m: stands until the robot is this close to its start
  bool hidden_until_start = false;          // hidden_until_start: the tracker does not see it standing
};

struct SimConfig {
  std::array<double, 3> start{0, 0, 0};
  std::string plant = "perfect";  // perfect | mobilesim | lagged
  double duration_s = 0.0;        // 0: the scenario's scoring duration
  double noise_xy_m = -1, noise_theta_rad = -1;  // < 0: the profile's value
  double dead_time_s = -1, accel_v_mps2 = -1, accel_omega_radps2 = -1;
  double tau_v_s = -1, tau_omega_s = -1;
  unsigned seed = 1;
  std::string trajectory_csv;     // where the fake robot writes the true path
  std::vector<SimObstacle> obstacles;  // moving obstacles, fed to nmpcd every tick
  // sim.blocks: discs the robot's centre cannot enter (r: the thing's radius +
  // the robot's), told to nobody: driving into one, the robot stops dead (a
  // box, a wall; sim/plant.hpp). Only x, y, r.
  std::vector<SimObstacle> blocks;
  double feed_noise_m = 0.0;           // sim.feed.noise_m: position noise of the fed obstacles
  bool feed_enabled = true;            // sim.feed.enabled: false: nothing is fed (the laser alone sees)
  std::vector<SimWalker> walkers;      // sim.walkers: people, reported by the tracker every tick
  double tracker_noise_m = 0.01;       // sim.tracker.noise_m: std dev of a reported walker centre
  double robot_radius_m = 0.55;        // sim.tracker.robot_radius_m: added to a walker's r
  // sim.laser: the fake robot's simulated laser (sim/laser.hpp); scans go out
  // on the link to an nmpcd that subscribed. enabled: the section is there.
  bool laser = false;
  int laser_rays = 181;
  double laser_fov_deg = 180.0, laser_range_max_m = 10.0, laser_noise_m = 0.01;
  std::array<double, 3> laser_pose{0, 0, 0};  // sim.laser.pose: [x, y, theta] on the robot
  // sim.hidden_obstacles: static discs of the fake robot's world that nmpcd is
  // not told (only its laser can see them); scored like the others.
  std::vector<SimObstacle> hidden_obstacles;
};

using OptionValue = std::variant<std::string, int, double>;

struct Config {
  std::string file;  // where it was read from
  RobotConfig robot{{"127.0.0.1", 7272}, 0.0};
  ControlConfig control{{"127.0.0.1", 7373}, ""};
  // viewer: the live view in a browser (HTTP + WebSocket, daemon/viewer.hpp); port 0: off.
  // Loopback by default; the control API's token is required when one is set.
  Endpoint viewer{"127.0.0.1", 0};
  double dt_s = 0.25;
  int steps = 20;
  int substeps = 2;
  std::array<double, 2> v_mps{-0.3, 0.6};
  std::array<double, 2> omega_radps{-0.7, 0.7};
  double accel_v_mps2 = 0.0, accel_omega_radps2 = 0.0;  // 0: no limit
  // The drive's braking limits, when it brakes harder than it accelerates (0: the accel limits).
  double brake_v_mps2 = 0.0, brake_omega_radps2 = 0.0;
  ModelConfig model;
  EstimatorConfig estimator;
  std::array<double, 3> Q{1, 1, 1};
  std::array<double, 2> R{1, 1};
  double progress_weight = 100.0;  // weights.progress: path following's (v_s - speed)^2
  std::string stabilizer = "terminal_cost";  // terminal_cost | none
  double terminal_factor = 1e4;
  bool continuous_clearance = true;
  // clearance.yield: a robot that would stand where an obstacle is predicted
  // to come (or cannot brake clear) moves away along a checked arc (command_check.hpp).
  bool yield = true;
  double soft_obstacle_weight = 1e8;  // clearance.soft_weight: L1 penalty of obstacle-row slack (0: hard rows)
  double obstacle_margin_m = 0.0;     // clearance.margin_m: added to every obstacle's r in the plan
  double reach_cap_m = 0.0;           // clearance.reach_cap_m: the most a node keeps for a bounded obstacle's reach
  // clearance.brake_aware: the plan's first nodes keep a bounded obstacle's
  // whole reach, and the node where the check's stop begins the robot's
  // stopping distance too (OcpSettings::brake_aware): plans that pass the check.
  bool brake_aware = true;
  TaskConfig task;
  std::vector<ObstacleConfig> obstacles;
  double tol = 1e-8;
  int max_iter = 100;
  std::string linear_solver = "nmpc";  // solver.linear_solver: nmpc (nmpcd's LDL', no solver mutex) | mumps
  double budget_s = 0.1;
  double first_budget_s = 1.0;
  double accept_violation = 1e-5;
  int fallback_intervals = 2;
  int obstacles_capacity = 0;   // obstacle slots to start with (grown when more are reachable)
  bool prune_obstacles = true;  // only obstacles the horizon can reach become rows
  std::string cold_guess = "rollout";  // solver.cold_guess: rollout (a feedback law's path) | hold (every node at x_0)
  double stall_window_s = 8.0;  // solver.stall_window_s: at rest without progress this long: `stalled`
  // drive_fault: the measured v or omega short of what the commands in flight
  // should give by more than shortfall_v_mps / shortfall_omega_radps at every
  // STATUS for window_s: nmpcd brakes and reports it (solver/drive_fault.hpp).
  bool drive_fault = true;
  double drive_fault_window_s = 1.0;
  std::array<double, 2> drive_fault_shortfall{0.15, 0.5};
  std::vector<std::pair<std::string, OptionValue>> ipopt;  // extra Ipopt options, in file order
  std::string telemetry_csv;  // empty: no telemetry
  double telemetry_max_bytes = 100e6;  // rotate to <csv>.1 beyond this size (0: never)
  std::string telemetry_mcap;  // telemetry.mcap: an MCAP recording of every tick (empty: none)
  std::string state_file;  // operator stop + API task across restarts; default beside telemetry.csv; empty: off
  std::string log_level = "info";
  int realtime_priority = 0;  // process.realtime_priority: SCHED_FIFO 1-99 for the I/O and solver threads, mlockall (0: off)
  perception::Settings perception;  // perception: the laser's obstacles (enabled: the section is there)
  SimConfig sim;
};

// Empty when the task can be driven within the config's speed limits; else
// one line naming the keys (a path needs speed in its direction of travel:
// limits.v_mps[1] > 0 forward, limits.v_mps[0] < 0 when task.reverse).
std::string task_limits_error(const TaskConfig& t, const Config& c);

// Reads and validates; relative file paths resolve against the file's folder.
Config load_file(const std::string& path);
// Same, from JSON text; `origin` names the source in messages, `base_dir`
// resolves relative paths.
Config load_text(const std::string& text, const std::string& origin, const std::string& base_dir);
// One line naming the drive keys left unset (limits.accel_v_mps2,
// limits.accel_omega_radps2, robot.dead_time_s) while obstacles can be set (the
// control API always can): without them the plan assumes commands act at once
// and at any rate, and can clip an obstacle. Empty when all are set.
std::string drive_model_warning(const Config& c);
// One line when clearance.soft_weight is above 0 (hard rows) but below 1e4:
// while a path ahead is blocked the plan trades slack for progress, so at 1e3
// applied plans enter the obstacle margin late in the horizon and at 1e2 the
// robot brakes in front of the obstacle and stalls. Empty otherwise.
std::string soft_weight_warning(const Config& c);
// Every warning above that applies, for the log at start and in --check-config.
std::vector<std::string> config_warnings(const Config& c);
// Validates one task object (as in the config's "task", or a control request).
TaskConfig parse_task(const nlohmann::json& j, const std::string& origin, const std::string& base_dir);
std::vector<ObstacleConfig> parse_obstacles(const nlohmann::json& j, const std::string& origin);

}  // namespace nmpc::config
