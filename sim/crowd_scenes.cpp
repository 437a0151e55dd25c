#include "sim/crowd_scenes.hpp"

#include <algorithm>
#include <cmath>
#include <random>
#include <stdexcept>

#include "app/setup.hpp"
#include "sim/closed_loop.hpp"

namespace nmpc::sim {

namespace {
constexpr double kPi = 3.14159265358979323846;
constexpr double kWalkerR = 0.3;  // a person's radius (m)

double uni(std::mt19937& g, double a, double b) { return std::uniform_real_distribution<double>(a, b)(g); }

// (a) One turning walker beside a 6 m point-stabilisation route: 0.5 m/s,
// turns of 45-135 deg every 2-4 s at 3 rad/s and 1.5 m/s^2, half of its turns
// straight at the robot. It starts 1.5 m to one side of the route, heading
// across it.
CrowdScene walker(std::mt19937& g) {
  CrowdScene s;
  s.goal = {6, 0, 0};
  WalkerSpec w;
  const double side = std::bernoulli_distribution(0.5)(g) ? 1.0 : -1.0;
  w.x = uni(g, 2.0, 4.0);
  w.y = 1.5 * side;
  w.heading_rad = -side * kPi / 2;
  w.speed_mps = 0.5;
  w.r = kWalkerR;
  w.turn_every_s = {2, 4};
  w.turn_deg = {45, 135};
  w.aimed = 0.5;
  s.walkers.push_back(w);
  s.time_limit_s = 40;
  return s;
}

// (b) CrowdNav's circle crossing: five walkers on a circle of radius 4 m (+-
// 0.25 m of noise), each walking to its antipodal point at U(0.5, 1.0) m/s
// and stopping there, blind to the robot, which crosses the circle from
// (0, -4) to (0, 4). Starts and goals keep 1.2 m from the robot's start and
// goal and 0.8 m from each other (CrowdNav's rejection sampling).
CrowdScene circle(std::mt19937& g) {
  CrowdScene s;
  s.start = {0, -4, kPi / 2};
  s.goal = {0, 4, kPi / 2};
  const double R = 4.0;
  while (s.walkers.size() < 5) {
    const double a = uni(g, 0, 2 * kPi);
    WalkerSpec w;
    w.x = R * std::cos(a) + uni(g, -0.25, 0.25);
    w.y = R * std::sin(a) + uni(g, -0.25, 0.25);
    w.goal = {-w.x, -w.y};
    w.has_goal = true;
    w.speed_mps = uni(g, 0.5, 1.0);
    w.r = kWalkerR;
    bool ok = true;
    for (const auto& p : {std::array<double, 2>{s.start[0], s.start[1]}, std::array<double, 2>{s.goal[0], s.goal[1]}})
      ok = ok && std::hypot(w.x - p[0], w.y - p[1]) > 1.2 && std::hypot(w.goal[0] - p[0], w.goal[1] - p[1]) > 1.2;
    for (const WalkerSpec& o : s.walkers)
      ok = ok && std::hypot(w.x - o.x, w.y - o.y) > 0.8 && std::hypot(w.goal[0] - o.goal[0], w.goal[1] - o.goal[1]) > 0.8;
    if (ok) s.walkers.push_back(w);
  }
  s.time_limit_s = 45;
  return s;
}

// (c) A corridor: walls as two rows of discs (r 5 m as told, robot radius
// included, 2.5 m apart: the robot's centre has |y| <= 1.2 m, a wall bulges
// 0.16 m between discs), the robot driving 10 m along it, three walkers
// coming the other way at U(0.5, 0.9) m/s, each at its own U(-0.9, 0.9) m
// lane offset, starting 11 to 17 m out and walking to x = -4.
CrowdScene corridor(std::mt19937& g) {
  CrowdScene s;
  s.goal = {10, 0, 0};
  long id = 0;
  for (double x = -3.0; x <= 15.01; x += 2.5)
    for (double side : {-1.0, 1.0}) {
      Obstacle o;
      o.x = x;
      o.y = side * (1.2 + 5.0);
      o.r = 5.0;
      o.id = id++;
      o.kind = ObstacleKind::Static;
      s.statics.push_back(o);
    }
  for (int i = 0; i < 3; ++i) {
    WalkerSpec w;
    w.x = 11.0 + 2.0 * i + uni(g, 0.0, 1.0);
    w.y = uni(g, -0.9, 0.9);
    w.goal = {-4.0, w.y};
    w.has_goal = true;
    w.speed_mps = uni(g, 0.5, 0.9);
    w.r = kWalkerR;
    s.walkers.push_back(w);
  }
  s.time_limit_s = 45;
  return s;
}

// (d) Overtaken: a walker starts 3 m behind the robot, U(0.3, 0.8) m to
// either side of the route, and walks straight along it at U(0.8, 1.0) m/s
// (faster than the robot's 0.6), blind to it.
CrowdScene overtake(std::mt19937& g) {
  CrowdScene s;
  s.goal = {8, 0, 0};
  WalkerSpec w;
  const double side = std::bernoulli_distribution(0.5)(g) ? 1.0 : -1.0;
  w.x = -3.0;
  w.y = side * uni(g, 0.3, 0.8);
  w.goal = {20.0, w.y};
  w.has_goal = true;
  w.speed_mps = uni(g, 0.8, 1.0);
  w.r = kWalkerR;
  s.walkers.push_back(w);
  s.time_limit_s = 35;
  return s;
}

// (e) Step-out: an occluder (a disc of 0.5 m, its edge 1 m from the route;
// told to nmpcd as r 1.05) at (4, 1.5); a walker stands behind it, unseen,
// and sets off across the route at U(0.5, 1.0) m/s (from rest, 1.5 m/s^2)
// when the robot comes within U(2, 3.5) m of it.
CrowdScene stepout(std::mt19937& g) {
  CrowdScene s;
  s.goal = {8, 0, 0};
  Obstacle occ;
  occ.x = 4.0;
  occ.y = 1.5;
  occ.r = 0.5 + kRobotRadius;
  occ.id = 0;
  occ.kind = ObstacleKind::Static;
  s.statics.push_back(occ);
  WalkerSpec w;
  w.x = 4.85 + uni(g, -0.05, 0.1);
  w.y = 2.1;
  w.goal = {w.x, -4.0};
  w.has_goal = true;
  w.speed_mps = uni(g, 0.5, 1.0);
  w.r = kWalkerR;
  w.trigger_m = uni(g, 2.0, 3.5);
  w.hidden_until_start = true;
  s.walkers.push_back(w);
  s.time_limit_s = 35;
  return s;
}
}  // namespace

const std::vector<std::string>& crowd_scene_names() {
  static const std::vector<std::string> names{"walker", "circle", "corridor", "overtake", "stepout"};
  return names;
}

CrowdScene make_crowd_scene(const std::string& name, unsigned seed) {
  std::seed_seq seq{seed, 0xc0ffeeu};
  std::mt19937 g(seq);
  CrowdScene s;
  if (name == "walker") s = walker(g);
  else if (name == "circle") s = circle(g);
  else if (name == "corridor") s = corridor(g);
  else if (name == "overtake") s = overtake(g);
  else if (name == "stepout") s = stepout(g);
  else throw std::invalid_argument("unknown crowd scene '" + name + "' (walker, circle, corridor, overtake, stepout)");
  s.name = name;
  return s;
}

PlantSettings crowd_plant(const std::string& plant) {
  PlantSettings p;
  if (plant == "lagged") {
    p.dead_time_s = 0.2;
    p.accel_v_mps2 = 0.3;
    p.accel_omega_radps2 = 100.0 * kPi / 180.0;
  } else if (plant != "perfect") {
    throw std::invalid_argument("unknown plant '" + plant + "' (perfect, lagged)");
  }
  return p;
}

config::Config crowd_config(const config::Config& templ, const CrowdScene& scene, const std::string& plant) {
  config::Config c = templ;
  c.robot.clock = "lockstep";
  c.telemetry_csv.clear();
  c.state_file.clear();
  c.obstacles.clear();  // fed every tick (statics and walkers) as the world
  c.task = config::TaskConfig{};
  c.task.type = config::TaskConfig::Type::Point;
  c.task.goal = scene.goal;
  c.task.tolerance = templ.task.tolerance;
  const PlantSettings p = crowd_plant(plant);
  c.robot.dead_time_s = p.dead_time_s;
  c.accel_v_mps2 = std::isfinite(p.accel_v_mps2) ? p.accel_v_mps2 : 0.0;
  c.accel_omega_radps2 = std::isfinite(p.accel_omega_radps2) ? p.accel_omega_radps2 : 0.0;
  c.sim.start = scene.start;
  return c;
}

CrowdResult run_crowd(const config::Config& templ, const CrowdScene& scene, const std::string& plant, unsigned seed,
                      bool with_walkers, bool checked, std::FILE* trace, const CrowdSilence* silence) {
  const config::Config c = crowd_config(templ, scene, plant);
  auto mpc = make_controller(c);
  PlantSettings ps = crowd_plant(plant);
  ps.seed = seed;
  Plant pl(ps, scene.start[0], scene.start[1], scene.start[2]);
  Crowd crowd(with_walkers ? scene.walkers : std::vector<WalkerSpec>{}, seed);
  TrackerSettings ts;
  ts.noise_m = 0.01;
  ts.robot_radius_m = kRobotRadius;
  ts.seed = seed;
  Tracker tracker(ts);
  const int max_ticks = static_cast<int>(std::ceil(scene.time_limit_s / c.dt_s));
  ClosedLoop loop(*mpc, pl, max_ticks);
  loop.set_crowd(&crowd, &tracker, scene.statics);
  loop.check_commands(checked);

  CrowdResult r;
  r.min_clearance_m = std::numeric_limits<double>::infinity();
  r.min_static_clearance_m = std::numeric_limits<double>::infinity();
  std::vector<bool> inside(crowd.size(), false), started(crowd.size(), false);
  for (std::size_t i = 0; i < crowd.size(); ++i) started[i] = crowd.state(i).started;
  const double h = ps.step_s;
  loop.on_step = [&](const PlantState& s) {
    const double speed = std::fabs(s.v);
    for (const Obstacle& o : scene.statics)
      r.min_static_clearance_m = std::min(r.min_static_clearance_m, std::hypot(s.x - o.x, s.y - o.y) - o.r);
    for (std::size_t i = 0; i < crowd.size(); ++i) {
      const WalkerState& w = crowd.state(i);
      if (!started[i] && w.started) {
        started[i] = true;
        if (r.stepout_speed < 0) r.stepout_speed = speed;
      }
      const double dx = w.x - s.x, dy = w.y - s.y, d = std::hypot(dx, dy);
      const double depth = crowd.spec(i).r + kRobotRadius - d;
      r.min_clearance_m = std::min(r.min_clearance_m, -depth);
      const bool in = depth > 0.0;
      if (in) {
        r.deepest_m = std::max(r.deepest_m, depth);
        r.max_contact_speed = std::max(r.max_contact_speed, speed);
        if (speed > kMovingSpeed) r.moving_contact_s += h;
        // The robot's own velocity towards the walker's centre.
        const double toward = d > 1e-9 ? s.v * (std::cos(s.theta) * dx + std::sin(s.theta) * dy) / d : 0.0;
        if (toward > 0.01) r.closing_s += h;
        if (!inside[i]) {
          ++r.contacts;
          if (speed > kMovingSpeed) ++r.moving_entries;
        }
      }
      inside[i] = in;
    }
    if (!r.reached) {
      const double th = std::remainder(s.theta - scene.goal[2], 2 * kPi);
      if (std::hypot(s.x - scene.goal[0], s.y - scene.goal[1]) <= kGoalPos && std::fabs(th) <= kGoalTheta) {
        r.reached = true;
        r.time_to_goal_s = s.t;
      } else if (std::fabs(s.v) < 0.01 && std::fabs(s.omega) < 0.01) {
        r.still_s += h;
      }
    }
  };
  if (trace) {
    std::fprintf(trace, "t,x,y,theta,v,omega,cmd_v,cmd_omega,sent,status");
    for (std::size_t i = 0; i < crowd.size(); ++i) std::fprintf(trace, ",gap%zu", i);
    std::fprintf(trace, "\n");
  }
  for (int k = 0; k < max_ticks; ++k) {
    const TickRow& row = loop.step();
    ++r.ticks;
    if (trace) {
      const PlantState& s = row.truth;
      std::fprintf(trace, "%.3f,%.4f,%.4f,%.4f,%.4f,%.4f,%.4f,%.4f,%s,%s", s.t, s.x, s.y, s.theta, s.v, s.omega,
                   row.result.command.v, row.result.command.omega, row.sent, to_string(row.result.status));
      for (std::size_t i = 0; i < crowd.size(); ++i) {
        const WalkerState& w = crowd.state(i);
        std::fprintf(trace, ",%.3f", std::hypot(w.x - s.x, w.y - s.y) - crowd.spec(i).r - kRobotRadius);
      }
      std::fprintf(trace, "\n");
    }
    if (row.result.status == TickStatus::Fallback || row.result.status == TickStatus::Braking) ++r.failed_ticks;
    const std::string sent = row.sent;
    r.yield_ticks += sent == "yield";
    r.evade_ticks += sent == "evade";
    r.refused_ticks += sent == "refused" || sent == "stale_world" || sent == "replay_refused";
    if (r.reached && pl.truth().t >= r.time_to_goal_s + kAfterGoalS) break;
    if (silence && std::fabs(pl.truth().v) > kMovingSpeed &&
        (!silence->braking || row.result.status == TickStatus::Braking)) {
      double gap = std::numeric_limits<double>::infinity();
      for (std::size_t i = 0; i < crowd.size(); ++i)
        gap = std::min(gap, std::hypot(crowd.state(i).x - pl.truth().x, crowd.state(i).y - pl.truth().y) -
                                crowd.spec(i).r - kRobotRadius);
      if (gap < silence->within_m) {  // nmpcd falls silent: the bridge holds, then zero
        r.silenced_at_s = pl.truth().t;
        const Command held = row.result.command;
        // Held hold_s from this tick: this tick's period (loop.step() ran it), then n - 1 more.
        const int n = static_cast<int>(std::ceil(silence->hold_s / c.dt_s - 1e-9));
        for (int j = 1; j < n; ++j) loop.coast(held);
        double rest_s = 0.0;
        for (int j = k + n; j < max_ticks && rest_s < 2.0; ++j) {
          loop.coast({0.0, 0.0});
          rest_s = std::fabs(pl.truth().v) < 1e-3 && std::fabs(pl.truth().omega) < 1e-3 ? rest_s + c.dt_s : 0.0;
        }
        break;
      }
    }
  }
  r.duration_s = pl.truth().t;
  return r;
}

}  // namespace nmpc::sim
