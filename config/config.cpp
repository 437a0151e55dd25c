#include "config/config.hpp"

#include "solver/csv_rows.hpp"
#include "solver/path.hpp"

#include <nlohmann/json.hpp>

#include <arpa/inet.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <initializer_list>
#include <sstream>

namespace nmpc::config {
namespace {

using json = nlohmann::json;

std::string show(const json& v) {
  std::string s = v.dump();
  return s.size() > 60 ? s.substr(0, 57) + "..." : s;
}

// One JSON object at a key path; every read names the path in its error.
class Obj {
 public:
  Obj(const json& j, std::string path, const std::string& origin)
      : j_(j), path_(std::move(path)), origin_(origin) {
    if (!j_.is_object()) fail(path_, j_, "an object");
  }

  [[noreturn]] void fail(const std::string& key_path, const json& v, const std::string& allowed) const {
    throw ConfigError(origin_ + ": " + (key_path.empty() ? "(top level)" : key_path) + ": " +
                      show(v) + " is not allowed; expected " + allowed);
  }
  std::string key(const std::string& k) const { return path_.empty() ? k : path_ + "." + k; }
  bool has(const std::string& k) const { return j_.contains(k); }
  const json& at(const std::string& k) const { return j_.at(k); }

  void only(std::initializer_list<const char*> allowed) const {
    for (auto it = j_.begin(); it != j_.end(); ++it) {
      bool ok = false;
      std::string list;
      for (const char* a : allowed) {
        ok = ok || it.key() == a;
        list += list.empty() ? a : std::string(", ") + a;
      }
      if (!ok)
        throw ConfigError(origin_ + ": " + key(it.key()) + ": unknown key; allowed here: " + list);
    }
  }

  void number(const std::string& k, double& out, double lo, double hi, bool lo_open = false) const {
    if (!has(k)) return;
    const json& v = at(k);
    char range[96];
    std::snprintf(range, sizeof range, "a number in %s%g, %g]", lo_open ? "(" : "[", lo, hi);
    if (!v.is_number()) fail(key(k), v, range);
    const double d = v.get<double>();
    if (!std::isfinite(d) || d > hi || (lo_open ? d <= lo : d < lo)) fail(key(k), v, range);
    out = d;
  }
  void integer(const std::string& k, int& out, int lo, int hi) const {
    if (!has(k)) return;
    const json& v = at(k);
    const std::string range = "an integer in [" + std::to_string(lo) + ", " + std::to_string(hi) + "]";
    if (!v.is_number_integer()) fail(key(k), v, range);
    const long long i = v.get<long long>();
    if (i < lo || i > hi) fail(key(k), v, range);
    out = static_cast<int>(i);
  }
  void string(const std::string& k, std::string& out, std::initializer_list<const char*> choices = {}) const {
    if (!has(k)) return;
    const json& v = at(k);
    std::string list;
    for (const char* c : choices) list += (list.empty() ? "" : " | ") + std::string(c);
    if (!v.is_string()) fail(key(k), v, choices.size() ? "one of " + list : "a string");
    const std::string s = v.get<std::string>();
    if (choices.size()) {
      bool ok = false;
      for (const char* c : choices) ok = ok || s == c;
      if (!ok) fail(key(k), v, "one of " + list);
    }
    out = s;
  }
  void boolean(const std::string& k, bool& out) const {
    if (!has(k)) return;
    if (!at(k).is_boolean()) fail(key(k), at(k), "true or false");
    out = at(k).get<bool>();
  }
  template <std::size_t N>
  void numbers(const std::string& k, std::array<double, N>& out, double lo, double hi) const {
    if (!has(k)) return;
    const json& v = at(k);
    char what[96];
    std::snprintf(what, sizeof what, "an array of %zu numbers in [%g, %g]", N, lo, hi);
    if (!v.is_array() || v.size() != N) fail(key(k), v, what);
    for (std::size_t i = 0; i < N; ++i) {
      if (!v[i].is_number()) fail(key(k), v, what);
      const double d = v[i].get<double>();
      if (!std::isfinite(d) || d < lo || d > hi) fail(key(k), v, what);
      out[i] = d;
    }
  }
  void required(const std::string& k) const {
    if (!has(k)) throw ConfigError(origin_ + ": " + key(k) + ": missing (required)");
  }
  const std::string& origin() const { return origin_; }

 private:
  const json& j_;
  std::string path_;
  const std::string& origin_;
};

constexpr double kBig = 1e6;  // bound on coordinates (m) and such

std::string resolve(const std::string& base_dir, const std::string& p) {
  if (p.empty() || p[0] == '/' || base_dir.empty()) return p;
  return base_dir + "/" + p;
}

void read_endpoint(const Obj& o, Endpoint& e) {
  o.string("host", e.host);
  if (e.host.empty()) o.fail(o.key("host"), o.at("host"), "a host name or address");
  o.integer("port", e.port, 1, 65535);
}

// A path's points from a CSV file: header x,y (or x,y,speed: the desired
// speed at each point), then one point per line.
void read_path_csv(const std::string& path, const std::string& key, TaskConfig& t) {
  try {
    for_each_csv_row(path, "x,y", [&](const std::vector<double>& p, const std::string& where) {
      for (int c = 0; c < 2; ++c)
        if (std::fabs(p[c]) > kBig)
          throw std::runtime_error(where + ": " + (c ? "y" : "x") + " = " + show(json(p[c])) + " is beyond 1e6 m");
      t.points.push_back({p[0], p[1]});
      if (p.size() == 3) {
        if (!(p[2] > 0.0) || p[2] > 10.0)
          throw std::runtime_error(where + ": speed = " + show(json(p[2])) + " in column 3 is not allowed; expected a speed in (0, 10] m/s");
        t.speeds.push_back(p[2]);
        t.speed_names.push_back(key + ": " + where + ": speed (column 3)");
      }
    }, "x,y,speed");
  } catch (const std::runtime_error& e) {
    throw ConfigError(key + ": " + e.what());
  }
}

void read_path_task(const Obj& o, const std::string& base_dir, TaskConfig& t) {
  o.only({"type", "points", "file", "speed", "speeds", "closed", "reverse", "tolerance"});
  t.type = TaskConfig::Type::Path;
  if (o.has("points") == o.has("file"))
    throw ConfigError(o.origin() + ": " + o.key("points") + ": give exactly one of points and file");
  if (o.has("points")) {
    const json& a = o.at("points");
    const char* what = "an array of at least 2 points [x, y] (finite numbers)";
    if (!a.is_array()) o.fail(o.key("points"), a, what);
    for (std::size_t i = 0; i < a.size(); ++i) {
      const std::string k = o.key("points") + "[" + std::to_string(i) + "]";
      if (!a[i].is_array() || a[i].size() != 2 || !a[i][0].is_number() || !a[i][1].is_number())
        o.fail(k, a[i], "a point [x, y] of two numbers");
      const std::array<double, 2> p{a[i][0].get<double>(), a[i][1].get<double>()};
      if (!std::isfinite(p[0]) || !std::isfinite(p[1]) || std::fabs(p[0]) > kBig || std::fabs(p[1]) > kBig)
        o.fail(k, a[i], "a point [x, y] of finite numbers within 1e6 m");
      t.points.push_back(p);
    }
  } else {
    o.string("file", t.file);
    t.file = resolve(base_dir, t.file);
    read_path_csv(t.file, o.origin() + ": " + o.key("file"), t);
  }
  if (o.has("speeds")) {  // per point, as the file's speed column (the daemon saves a task so)
    const json& a = o.at("speeds");
    if (o.has("file") || !a.is_array() || a.size() != t.points.size())
      o.fail(o.key("speeds"), a, "with points only: one speed (m/s) per point");
    for (std::size_t i = 0; i < a.size(); ++i) {
      const std::string k = o.key("speeds") + "[" + std::to_string(i) + "]";
      if (!a[i].is_number() || !(a[i].get<double>() > 0.0) || a[i].get<double>() > 10.0)
        o.fail(k, a[i], "a speed in (0, 10] m/s");
      t.speeds.push_back(a[i].get<double>());
      t.speed_names.push_back(o.origin() + ": " + k);
    }
  }
  o.number("speed", t.speed_mps, 0.0, 10.0, true);
  o.boolean("closed", t.closed);
  o.boolean("reverse", t.reverse);
  o.numbers("tolerance", t.tolerance, 0.0, 10.0);
  if ((t.tolerance[0] > 0.0) != (t.tolerance[1] > 0.0))
    o.fail(o.key("tolerance"), o.at("tolerance"), "[m, rad] both > 0, or [0, 0] (never reached: keep regulating)");
  const std::string why = why_path_invalid(t.points, t.closed);
  if (!why.empty()) {
    // Name the point with the key it was given by ("task.points[3]"), or the file.
    const std::string where = o.has("file") ? o.key("file") + " (" + t.file + ")" : o.key("points");
    const bool names_point = why.rfind("points[", 0) == 0;
    throw ConfigError(o.origin() + ": " + (names_point && !o.has("file") ? o.key(why) : where + ": " + why));
  }
}

TaskConfig read_task(const Obj& o, const std::string& base_dir) {
  TaskConfig t;
  o.required("type");
  std::string type;
  o.string("type", type, {"point", "circle", "trajectory", "path"});
  if (type == "point") {
    o.only({"type", "goal", "tolerance"});
    o.required("goal");
    t.type = TaskConfig::Type::Point;
    o.numbers("goal", t.goal, -kBig, kBig);
    o.numbers("tolerance", t.tolerance, 0.0, 10.0);
    if ((t.tolerance[0] > 0.0) != (t.tolerance[1] > 0.0))
      o.fail(o.key("tolerance"), o.at("tolerance"), "[m, rad] both > 0, or [0, 0] (never reached: keep regulating)");
  } else if (type == "circle") {
    o.only({"type", "center", "radius", "w0"});
    o.required("center");
    t.type = TaskConfig::Type::Circle;
    o.numbers("center", t.center, -kBig, kBig);
    o.number("radius", t.radius_m, 0.0, 1e4, true);
    o.number("w0", t.w0_radps, -10.0, 10.0);
  } else if (type == "path") {
    read_path_task(o, base_dir, t);
  } else {
    o.only({"type", "file"});
    o.required("file");
    t.type = TaskConfig::Type::Trajectory;
    o.string("file", t.file);
    t.file = resolve(base_dir, t.file);
  }
  return t;
}

// The disc and its velocity, as every obstacle (the controller's and the fake
// robot's own) has them: x, y, r required, |(vx, vy)| within the one limit.
template <class Disc>
void read_disc(const Obj& o, Disc& ob) {
  o.required("x");
  o.required("y");
  o.required("r");
  o.number("x", ob.x, -kMaxCoordinate_m, kMaxCoordinate_m);
  o.number("y", ob.y, -kMaxCoordinate_m, kMaxCoordinate_m);
  o.number("r", ob.r, 0.0, kMaxObstacleRadius_m, true);
  o.number("vx", ob.vx, -kMaxObstacleSpeed, kMaxObstacleSpeed);
  o.number("vy", ob.vy, -kMaxObstacleSpeed, kMaxObstacleSpeed);
  if (std::hypot(ob.vx, ob.vy) > kMaxObstacleSpeed) {
    char what[64];
    std::snprintf(what, sizeof what, "a speed |(vx, vy)| <= %g m/s", kMaxObstacleSpeed);
    o.fail(o.key("vx"), json::array({ob.vx, ob.vy}), what);
  }
}

std::vector<ObstacleConfig> read_obstacles(const json& j, const std::string& path,
                                           const std::string& origin) {
  if (!j.is_array())
    throw ConfigError(origin + ": " + path + ": " + show(j) +
                      " is not allowed; expected an array of {id, x, y, r, vx, vy, t, kind, max_speed, max_accel, velocity_error}");
  std::vector<ObstacleConfig> out;
  for (std::size_t i = 0; i < j.size(); ++i) {
    Obj o(j[i], path + "[" + std::to_string(i) + "]", origin);
    o.only({"id", "x", "y", "r", "vx", "vy", "t", "kind", "max_speed", "max_accel", "velocity_error"});
    ObstacleConfig ob;
    read_disc(o, ob);
    ob.has_t = o.has("t");
    o.number("t", ob.t, -kMaxTime_s, kMaxTime_s);
    if (o.has("kind")) {
      std::string kind;
      o.string("kind", kind, {"unknown", "static", "person", "robot"});
      parse_kind(kind, ob.kind);
    }
    o.number("max_speed", ob.max_speed, 0.0, kMaxObstacleSpeed);
    o.number("max_accel", ob.max_accel, 0.0, kMaxObstacleAccel);
    o.number("velocity_error", ob.velocity_error, 0.0, kMaxObstacleSpeed);
    // The one check every reader of an obstacle relies on (world.hpp): the
    // ranges above are its, so this names only what they cannot (none today).
    if (const std::string why = why_invalid(ob); !why.empty())
      throw ConfigError(origin + ": " + path + "[" + std::to_string(i) + "]: " + why);
    if (o.has("id")) {
      int id = -1;
      o.integer("id", id, 0, 2147483647);
      ob.id = id;
      for (std::size_t k = 0; k < out.size(); ++k)
        if (out[k].id == ob.id)
          o.fail(o.key("id"), o.at("id"), "an id not used by another obstacle of the set (" + path + "[" +
                                                 std::to_string(k) + "] has it too)");
    }
    out.push_back(ob);
  }
  return out;
}

void read_limits(const Obj& o, const char* k, std::array<double, 2>& lim) {
  o.numbers(k, lim, -100.0, 100.0);
  // Zero must be inside: it is the braking command.
  if (o.has(k) && !(lim[0] <= 0.0 && 0.0 <= lim[1] && lim[0] < lim[1]))
    o.fail(o.key(k), o.at(k), "[lo, hi] with lo <= 0 <= hi and lo < hi");
}

// What can be run is what is accepted: the timing keys must fit together.
void check_timing(const Config& c, const std::string& origin) {
  auto fail = [&](const std::string& what) { throw ConfigError(origin + ": " + what); };
  auto num = [](double v) {
    char b[32];
    std::snprintf(b, sizeof b, "%g", v);
    return std::string(b);
  };
  const std::string dt = "horizon.dt_s (" + num(c.dt_s) + ")";
  const std::string deadline = "robot.reply_deadline_s (" + num(c.robot.reply_deadline_s) + ")";
  if (!(c.robot.reply_deadline_s < c.dt_s)) fail(deadline + " must be < " + dt + ": a reply must leave before the next STATUS");
  if (!(c.budget_s < c.robot.reply_deadline_s))
    fail("solver.budget_s (" + num(c.budget_s) + ") must be < " + deadline + ": the solve must end before its reply is due");
  if (!(c.first_budget_s >= c.budget_s))
    fail("solver.first_budget_s (" + num(c.first_budget_s) + ") must be >= solver.budget_s (" + num(c.budget_s) + ")");
  if (!(c.robot.status_timeout_s > c.dt_s))
    fail("robot.status_timeout_s (" + num(c.robot.status_timeout_s) + ") must be > " + dt +
         ": a STATUS every dt would otherwise be called stale");
}

// Horizon (first: the robot's defaults depend on dt), robot, control.
void read_connection(const Obj& top, Config& c, const std::string& origin, [[maybe_unused]] const std::string& base_dir) {
  if (top.has("horizon")) {
    const Obj o(top.at("horizon"), "horizon", origin);
    o.only({"dt_s", "steps", "substeps"});
    o.number("dt_s", c.dt_s, 0.0, 10.0, true);
    o.integer("steps", c.steps, 1, 1000);
    o.integer("substeps", c.substeps, 1, 100);
  }
  c.robot.status_timeout_s = 3.0 * c.dt_s;
  c.robot.reply_deadline_s = 0.8 * c.dt_s;
  if (top.has("robot")) {
    const Obj o(top.at("robot"), "robot", origin);
    o.only({"host", "port", "status_timeout_s", "clock", "reply_deadline_s", "dead_time_s", "bridge_hold_s"});
    read_endpoint(o, c.robot);
    o.number("status_timeout_s", c.robot.status_timeout_s, 0.0, 3600.0, true);
    o.string("clock", c.robot.clock, {"realtime", "lockstep"});
    o.number("reply_deadline_s", c.robot.reply_deadline_s, 0.0, 3600.0, true);
    o.number("dead_time_s", c.robot.dead_time_s, 0.0, 10.0);
    o.number("bridge_hold_s", c.robot.bridge_hold_s, 0.0, 10.0);
  }
  if (top.has("control")) {
    const Obj o(top.at("control"), "control", origin);
    o.only({"host", "port", "token"});
    read_endpoint(o, c.control);
    // The control API binds to this address: it must be a numeric one.
    unsigned char addr[16];
    if (o.has("host") && inet_pton(AF_INET, c.control.host.c_str(), addr) != 1 &&
        inet_pton(AF_INET6, c.control.host.c_str(), addr) != 1)
      o.fail(o.key("host"), o.at("host"), "a numeric IPv4 or IPv6 address to listen on, e.g. 127.0.0.1");
    o.string("token", c.control.token);
  }
  // The live view (daemon/viewer.hpp): off unless a port is given.
  if (top.has("viewer")) {
    const Obj o(top.at("viewer"), "viewer", origin);
    o.only({"host", "port"});
    o.string("host", c.viewer.host);
    o.integer("port", c.viewer.port, 0, 65535);
    unsigned char addr[16];
    if (inet_pton(AF_INET, c.viewer.host.c_str(), addr) != 1 && inet_pton(AF_INET6, c.viewer.host.c_str(), addr) != 1)
      o.fail(o.key("host"), o.at("host"), "a numeric IPv4 or IPv6 address to listen on, e.g. 127.0.0.1");
    if (c.viewer.port != 0 && c.viewer.port == c.control.port && c.viewer.host == c.control.host)
      o.fail(o.key("port"), o.at("port"), "a port other than control.port");
  }
}

// Limits, estimator, model.
void read_drive(const Obj& top, Config& c, const std::string& origin, [[maybe_unused]] const std::string& base_dir) {
  if (top.has("limits")) {
    const Obj o(top.at("limits"), "limits", origin);
    o.only({"v_mps", "omega_radps", "accel_v_mps2", "accel_omega_radps2", "brake_v_mps2", "brake_omega_radps2"});
    read_limits(o, "v_mps", c.v_mps);
    read_limits(o, "omega_radps", c.omega_radps);
    o.number("accel_v_mps2", c.accel_v_mps2, 0.0, 1e4, true);
    o.number("accel_omega_radps2", c.accel_omega_radps2, 0.0, 1e4, true);
    o.number("brake_v_mps2", c.brake_v_mps2, 0.0, 1e4, true);
    o.number("brake_omega_radps2", c.brake_omega_radps2, 0.0, 1e4, true);
    // A brake softer than the acceleration would let the plan count on stops the drive cannot make.
    if (c.brake_v_mps2 > 0.0 && c.accel_v_mps2 > 0.0 && c.brake_v_mps2 < c.accel_v_mps2)
      o.fail(o.key("brake_v_mps2"), o.at("brake_v_mps2"), "a braking limit >= accel_v_mps2");
    if (c.brake_omega_radps2 > 0.0 && c.accel_omega_radps2 > 0.0 && c.brake_omega_radps2 < c.accel_omega_radps2)
      o.fail(o.key("brake_omega_radps2"), o.at("brake_omega_radps2"), "a braking limit >= accel_omega_radps2");
  }
  if (top.has("estimator")) {
    const Obj o(top.at("estimator"), "estimator", origin);
    o.only({"type", "pose_sigma_m", "heading_sigma_rad", "velocity_sigma", "process_pos", "process_heading",
            "process_vel", "reset_gate"});
    EstimatorConfig& e = c.estimator;
    o.string("type", e.type, {"none", "ekf"});
    o.number("pose_sigma_m", e.pose_sigma_m, 0.0, 100.0, true);
    o.number("heading_sigma_rad", e.heading_sigma_rad, 0.0, 10.0, true);
    o.numbers("velocity_sigma", e.velocity_sigma, 0.0, 100.0);
    o.number("process_pos", e.process_pos, 0.0, 100.0, true);
    o.number("process_heading", e.process_heading, 0.0, 100.0, true);
    o.numbers("process_vel", e.process_vel, 0.0, 100.0);
    if (o.has("process_vel") && !(e.process_vel[0] > 0 && e.process_vel[1] > 0))
      o.fail(o.key("process_vel"), o.at("process_vel"), "two numbers > 0");
    o.number("reset_gate", e.reset_gate, 0.0, 1e12, true);
  }
  if (top.has("model")) {
    const Obj o(top.at("model"), "model", origin);
    o.only({"type", "tau_v_s", "tau_omega_s"});
    o.string("type", c.model.type, {"kinematic", "actuated"});
    o.number("tau_v_s", c.model.tau_v_s, 0.0, 100.0, true);
    o.number("tau_omega_s", c.model.tau_omega_s, 0.0, 100.0, true);
  }
}

// Weights, stabilizer, clearance.
void read_cost(const Obj& top, Config& c, const std::string& origin, [[maybe_unused]] const std::string& base_dir) {
  if (top.has("weights")) {
    const Obj o(top.at("weights"), "weights", origin);
    o.only({"Q", "R", "progress"});
    o.numbers("Q", c.Q, 0.0, 1e8);
    o.number("progress", c.progress_weight, 0.0, 1e8);
    o.numbers("R", c.R, 0.0, 1e8);
    if (o.has("R") && !(c.R[0] > 0.0 && c.R[1] > 0.0))
      o.fail(o.key("R"), o.at("R"), "two numbers > 0 (R must be positive definite)");
  }
  if (top.has("stabilizer")) {
    const Obj o(top.at("stabilizer"), "stabilizer", origin);
    o.only({"type", "factor"});
    o.string("type", c.stabilizer, {"terminal_cost", "none"});
    o.number("factor", c.terminal_factor, 0.0, 1e8);
  }
  if (top.has("clearance")) {
    const Obj o(top.at("clearance"), "clearance", origin);
    o.only({"between_nodes", "soft_weight", "margin_m", "reach_cap_m", "yield", "brake_aware"});
    o.boolean("between_nodes", c.continuous_clearance);
    o.boolean("brake_aware", c.brake_aware);
    o.boolean("yield", c.yield);
    o.number("soft_weight", c.soft_obstacle_weight, 0.0, 1e12);
    o.number("margin_m", c.obstacle_margin_m, 0.0, 10.0);
    o.number("reach_cap_m", c.reach_cap_m, 0.0, 10.0);
  }
}

// Solver.
void read_solver(const Obj& top, Config& c, const std::string& origin, [[maybe_unused]] const std::string& base_dir) {
  if (top.has("solver")) {
    const Obj o(top.at("solver"), "solver", origin);
    o.only({"tol", "max_iter", "linear_solver", "budget_s", "first_budget_s", "accept_violation",
            "fallback_intervals", "obstacles_capacity", "prune_obstacles", "cold_guess", "stall_window_s", "ipopt"});
    o.number("tol", c.tol, 0.0, 1.0, true);
    o.integer("max_iter", c.max_iter, 1, 100000);
    o.string("linear_solver", c.linear_solver, {"mumps", "nmpc"});
    o.number("budget_s", c.budget_s, 0.0, 60.0, true);
    o.number("first_budget_s", c.first_budget_s, 0.0, 600.0, true);
    o.number("accept_violation", c.accept_violation, 0.0, 1.0, true);
    o.integer("fallback_intervals", c.fallback_intervals, 0, 1000);
    o.integer("obstacles_capacity", c.obstacles_capacity, 0, 10000);
    o.boolean("prune_obstacles", c.prune_obstacles);
    o.string("cold_guess", c.cold_guess, {"rollout", "hold"});
    o.number("stall_window_s", c.stall_window_s, 0.0, 3600.0, true);
    if (o.has("ipopt")) {
      const Obj ip(o.at("ipopt"), "solver.ipopt", origin);
      for (auto it = o.at("ipopt").begin(); it != o.at("ipopt").end(); ++it) {
        const json& v = it.value();
        if (v.is_string()) c.ipopt.emplace_back(it.key(), v.get<std::string>());
        else if (v.is_number_integer()) c.ipopt.emplace_back(it.key(), v.get<int>());
        else if (v.is_number()) c.ipopt.emplace_back(it.key(), v.get<double>());
        else ip.fail(ip.key(it.key()), v, "a string or a number (an Ipopt option value)");
      }
    }
  }
}

// drive_fault (solver/drive_fault.hpp). The window must be at least dt and the
// dead time together (a command must act and be measured); by default 1 s, or
// two periods and the dead time when that is longer.
void read_drive_fault(const Obj& top, Config& c, const std::string& origin) {
  c.drive_fault_window_s = std::max(1.0, 2.0 * c.dt_s + c.robot.dead_time_s);
  if (!top.has("drive_fault")) return;
  const Obj o(top.at("drive_fault"), "drive_fault", origin);
  o.only({"enabled", "window_s", "shortfall_v_mps", "shortfall_omega_radps"});
  o.boolean("enabled", c.drive_fault);
  o.number("window_s", c.drive_fault_window_s, 0.0, 60.0, true);
  o.number("shortfall_v_mps", c.drive_fault_shortfall[0], 0.0, 10.0, true);
  o.number("shortfall_omega_radps", c.drive_fault_shortfall[1], 0.0, 100.0, true);
  if (!(c.drive_fault_window_s >= c.dt_s + c.robot.dead_time_s)) {
    char what[128];
    std::snprintf(what, sizeof what, "at least horizon.dt_s + robot.dead_time_s (%g s): a command must act and be measured",
                  c.dt_s + c.robot.dead_time_s);
    o.fail(o.key("window_s"), o.at("window_s"), what);
  }
}

// Telemetry, state_file, process, log, description.
void read_output(const Obj& top, Config& c, const std::string& origin, [[maybe_unused]] const std::string& base_dir) {
  if (top.has("telemetry")) {
    const Obj o(top.at("telemetry"), "telemetry", origin);
    o.only({"csv", "max_bytes", "mcap"});
    o.string("csv", c.telemetry_csv);
    o.number("max_bytes", c.telemetry_max_bytes, 0.0, 1e12);
    o.string("mcap", c.telemetry_mcap);
    c.telemetry_csv = resolve(base_dir, c.telemetry_csv);
    c.telemetry_mcap = resolve(base_dir, c.telemetry_mcap);
    if (!c.telemetry_mcap.empty() && c.telemetry_mcap == c.telemetry_csv)
      o.fail(o.key("mcap"), o.at("mcap"), "a file other than telemetry.csv");
  }
  // Where an operator stop and a task set over the control API survive a
  // restart. Absent: beside the telemetry file (none without telemetry); "": off.
  if (top.has("state_file")) {
    top.string("state_file", c.state_file);
    c.state_file = resolve(base_dir, c.state_file);
  } else if (!c.telemetry_csv.empty()) {
    const std::size_t slash = c.telemetry_csv.find_last_of('/');
    c.state_file = (slash == std::string::npos ? std::string(".") : c.telemetry_csv.substr(0, slash)) + "/nmpcd-state.json";
  }
  if (top.has("process")) {
    const Obj o(top.at("process"), "process", origin);
    o.only({"realtime_priority"});
    o.integer("realtime_priority", c.realtime_priority, 0, 99);
  }
  if (top.has("log")) {
    const Obj o(top.at("log"), "log", origin);
    o.only({"level"});
    o.string("level", c.log_level, {"trace", "debug", "info", "warn", "error", "off"});
  }
  if (top.has("description") && !top.at("description").is_string())
    top.fail("description", top.at("description"), "a string");
}

// An [lo, hi] pair with lo <= hi (both within [min, max]).
void range(const Obj& o, const std::string& k, std::array<double, 2>& out, double min, double max) {
  o.numbers(k, out, min, max);
  if (o.has(k) && !(out[0] <= out[1])) {
    char what[96];
    std::snprintf(what, sizeof what, "[lo, hi] with lo <= hi, within [%g, %g]", min, max);
    o.fail(o.key(k), o.at(k), what);
  }
}

SimWalker read_walker(const Obj& w) {
  w.only({"start", "speed", "r", "heading_deg", "turn", "turn_rate_radps", "accel_mps2", "goal", "at_goal",
          "trigger_m", "hidden_until_start"});
  SimWalker s;
  w.required("start");
  w.required("speed");
  w.numbers("start", s.start, -kBig, kBig);
  w.number("speed", s.speed_mps, 0.0, 5.0, true);
  w.number("r", s.r, 0.0, 5.0, true);
  w.number("heading_deg", s.heading_deg, -360.0, 360.0);
  if (w.has("turn")) {
    const Obj t(w.at("turn"), w.key("turn"), w.origin());
    t.only({"every_s", "deg", "aimed"});
    t.required("every_s");
    range(t, "every_s", s.turn_every_s, 0.0, 1e6);
    if (!(s.turn_every_s[0] > 0.0)) t.fail(t.key("every_s"), t.at("every_s"), "[a, b] with 0 < a <= b (seconds between turns)");
    range(t, "deg", s.turn_deg, 0.0, 180.0);
    t.number("aimed", s.aimed, 0.0, 1.0);
  }
  w.number("turn_rate_radps", s.turn_rate_radps, 0.0, 100.0, true);
  w.number("accel_mps2", s.accel_mps2, 0.0, 100.0, true);
  s.has_goal = w.has("goal");
  w.numbers("goal", s.goal, -kBig, kBig);
  if (w.has("at_goal")) {
    if (!s.has_goal) w.fail(w.key("at_goal"), w.at("at_goal"), "no at_goal without a goal");
    std::string a;
    w.string("at_goal", a, {"stop", "walk_on"});
    s.walk_on = a == "walk_on";
  }
  w.number("trigger_m", s.trigger_m, 0.0, 1e6, true);
  w.boolean("hidden_until_start", s.hidden_until_start);
  if (s.hidden_until_start && !(s.trigger_m > 0.0))
    w.fail(w.key("hidden_until_start"), w.at("hidden_until_start"), "true only with trigger_m (it is hidden while it stands)");
  return s;
}

// Sim (the fake robot's world).
void read_sim(const Obj& top, Config& c, const std::string& origin, [[maybe_unused]] const std::string& base_dir) {
  if (top.has("sim")) {
    const Obj o(top.at("sim"), "sim", origin);
    o.only({"start", "plant", "duration_s", "noise_xy_m", "noise_theta_rad", "dead_time_s",
            "accel_v_mps2", "accel_omega_radps2", "tau_v_s", "tau_omega_s", "seed", "trajectory_csv",
            "obstacles", "feed", "walkers", "tracker", "blocks", "laser", "hidden_obstacles"});
    SimConfig& s = c.sim;
    o.numbers("start", s.start, -kBig, kBig);
    o.string("plant", s.plant, {"perfect", "mobilesim", "lagged"});
    o.number("duration_s", s.duration_s, 0.0, 1e7);
    o.number("noise_xy_m", s.noise_xy_m, 0.0, 10.0);
    o.number("noise_theta_rad", s.noise_theta_rad, 0.0, 10.0);
    o.number("dead_time_s", s.dead_time_s, 0.0, 10.0);
    o.number("accel_v_mps2", s.accel_v_mps2, 0.0, 1e6, true);
    o.number("accel_omega_radps2", s.accel_omega_radps2, 0.0, 1e6, true);
    o.number("tau_v_s", s.tau_v_s, 0.0, 100.0);
    o.number("tau_omega_s", s.tau_omega_s, 0.0, 100.0);
    int seed = 1;
    o.integer("seed", seed, 0, 2147483647);
    s.seed = static_cast<unsigned>(seed);
    o.string("trajectory_csv", s.trajectory_csv);
    s.trajectory_csv = resolve(base_dir, s.trajectory_csv);
    if (o.has("obstacles")) {
      const json& a = o.at("obstacles");
      if (!a.is_array()) o.fail("sim.obstacles", a, "an array of {x, y, r, vx, vy, walker}");
      for (std::size_t i = 0; i < a.size(); ++i) {
        const Obj so(a[i], "sim.obstacles[" + std::to_string(i) + "]", origin);
        so.only({"x", "y", "r", "vx", "vy", "walker"});
        SimObstacle ob;
        read_disc(so, ob);
        if (so.has("walker")) {
          const Obj w(so.at("walker"), so.key("walker"), origin);
          w.only({"turn_every_s"});
          w.required("turn_every_s");
          w.number("turn_every_s", ob.turn_every_s, 0.0, 1e6, true);
        }
        s.obstacles.push_back(ob);
      }
    }
    if (o.has("blocks")) {
      const json& a = o.at("blocks");
      if (!a.is_array()) o.fail("sim.blocks", a, "an array of {x, y, r}");
      for (std::size_t i = 0; i < a.size(); ++i) {
        const Obj so(a[i], "sim.blocks[" + std::to_string(i) + "]", origin);
        so.only({"x", "y", "r"});
        SimObstacle ob;
        read_disc(so, ob);
        s.blocks.push_back(ob);
      }
    }
    if (o.has("feed")) {
      const Obj f(o.at("feed"), "sim.feed", origin);
      f.only({"noise_m", "enabled"});
      f.number("noise_m", s.feed_noise_m, 0.0, 10.0);
      f.boolean("enabled", s.feed_enabled);
    }
    if (o.has("walkers")) {
      const json& a = o.at("walkers");
      if (!a.is_array()) o.fail("sim.walkers", a, "an array of {start, speed, ...}");
      for (std::size_t i = 0; i < a.size(); ++i) s.walkers.push_back(read_walker(Obj(a[i], "sim.walkers[" + std::to_string(i) + "]", origin)));
    }
    if (o.has("tracker")) {
      const Obj f(o.at("tracker"), "sim.tracker", origin);
      f.only({"noise_m", "robot_radius_m"});
      f.number("noise_m", s.tracker_noise_m, 0.0, 1.0);
      f.number("robot_radius_m", s.robot_radius_m, 0.0, 10.0);
    }
    if (o.has("laser")) {
      const Obj f(o.at("laser"), "sim.laser", origin);
      f.only({"enabled", "rays", "fov_deg", "range_max_m", "noise_m", "pose"});
      s.laser = true;
      f.boolean("enabled", s.laser);
      f.integer("rays", s.laser_rays, 1, static_cast<int>(1081));
      f.number("fov_deg", s.laser_fov_deg, 0.0, 360.0, true);
      f.number("range_max_m", s.laser_range_max_m, 0.0, 100.0, true);
      f.number("noise_m", s.laser_noise_m, 0.0, 1.0);
      f.numbers("pose", s.laser_pose, -10.0, 10.0);
    }
    if (o.has("hidden_obstacles")) {
      const json& a = o.at("hidden_obstacles");
      if (!a.is_array()) o.fail("sim.hidden_obstacles", a, "an array of {x, y, r}");
      for (std::size_t i = 0; i < a.size(); ++i) {
        const Obj so(a[i], "sim.hidden_obstacles[" + std::to_string(i) + "]", origin);
        so.only({"x", "y", "r"});
        SimObstacle ob;
        read_disc(so, ob);
        s.hidden_obstacles.push_back(ob);
      }
    }
  }
}

// perception: the laser's obstacles (perception/settings.hpp).
void read_perception(const Obj& top, Config& c, const std::string& origin) {
  if (!top.has("perception")) return;
  const Obj o(top.at("perception"), "perception", origin);
  o.only({"enabled", "range_min_m", "range_max_m", "noise_m", "lambda_deg", "min_gap_m", "min_points",
          "blob_width_m", "max_disc_radius_m", "inflate_m", "scan_timeout_s", "reverse_mps", "tracker"});
  perception::Settings& p = c.perception;
  p.enabled = true;
  o.boolean("enabled", p.enabled);
  o.number("range_min_m", p.range_min_m, 0.0, 100.0);
  o.number("range_max_m", p.range_max_m, 0.0, 100.0, true);
  if (!(p.range_min_m < p.range_max_m))
    o.fail(o.key("range_min_m"), o.has("range_min_m") ? o.at("range_min_m") : json(p.range_min_m),
           "a number below perception.range_max_m (" + show(json(p.range_max_m)) + ")");
  o.number("noise_m", p.noise_m, 0.0, 1.0);
  o.number("lambda_deg", p.lambda_deg, 1.0, 89.0);
  o.number("min_gap_m", p.min_gap_m, 0.0, 10.0);
  o.integer("min_points", p.min_points, 1, 1000);
  o.number("blob_width_m", p.blob_width_m, 0.0, 20.0);
  o.number("max_disc_radius_m", p.max_disc_radius_m, 0.01, 10.0);
  o.number("inflate_m", p.inflate_m, 0.0, 10.0);
  o.number("scan_timeout_s", p.scan_timeout_s, 0.0, 3600.0);
  o.number("reverse_mps", p.reverse_mps, 0.0, 100.0);
  // Backing up into what no sensor sees: a laser in front (a Seekur Jr.'s LMS, 180-270 degrees)
  // sees nothing behind the robot, and a thing that walked there out of its view is not in the
  // world. While perception is on the robot backs up no faster than reverse_mps (default 0:
  // not at all); a robot whose rear is covered (a rear laser, a bumper) can allow it.
  if (p.enabled) c.v_mps[0] = std::max(c.v_mps[0], -p.reverse_mps);
  if (o.has("tracker")) {
    const Obj t(o.at("tracker"), "perception.tracker", origin);
    t.only({"gate_m", "accel_noise_mps2", "measurement_noise_m", "initial_speed_mps", "confirm_sightings",
            "drop_after_s", "moving_speed_mps", "velocity_sigmas", "shrink_mps",
            "keep_out_of_view_s", "keep_moving_out_of_view_s"});
    perception::TrackerSettings& k = p.tracker;
    t.number("gate_m", k.gate_m, 0.0, 10.0, true);
    t.number("accel_noise_mps2", k.accel_noise_mps2, 0.0, kMaxObstacleAccel, true);
    t.number("measurement_noise_m", k.measurement_noise_m, 0.0, 1.0, true);
    t.number("initial_speed_mps", k.initial_speed_mps, 0.0, kMaxObstacleSpeed, true);
    t.integer("confirm_sightings", k.confirm_sightings, 1, 100);
    t.number("drop_after_s", k.drop_after_s, 0.0, 60.0);
    t.number("moving_speed_mps", k.moving_speed_mps, 0.0, kMaxObstacleSpeed);
    t.number("velocity_sigmas", k.velocity_sigmas, 0.0, 10.0);
    t.number("shrink_mps", k.shrink_mps, 0.0, 100.0);
    t.number("keep_out_of_view_s", k.keep_out_of_view_s, 0.0, 3600.0);
    t.number("keep_moving_out_of_view_s", k.keep_moving_out_of_view_s, 0.0, 60.0);
  }
}

}  // namespace

TaskConfig parse_task(const json& j, const std::string& origin, const std::string& base_dir) {
  return read_task(Obj(j, "task", origin), base_dir);
}

std::vector<ObstacleConfig> parse_obstacles(const json& j, const std::string& origin) {
  return read_obstacles(j, "obstacles", origin);
}

Config load_text(const std::string& text, const std::string& origin, const std::string& base_dir) {
  json j;
  try {
    j = json::parse(text);
  } catch (const json::exception& e) {  // parse_error, and out_of_range for 1e400
    throw ConfigError(origin + ": not valid JSON: " + e.what());
  }
  Config c;
  c.file = origin;
  const Obj top(j, "", origin);
  top.only({"robot", "control", "horizon", "limits", "model", "estimator", "weights", "stabilizer", "clearance", "task",
            "obstacles", "solver", "drive_fault", "telemetry", "state_file", "process", "log", "sim", "bridge",
            "viewer", "perception", "description"});
  // `bridge` is read by the robot bridge (nmpc-aria-bridge) only; nmpcd ignores it.
  read_connection(top, c, origin, base_dir);
  read_drive(top, c, origin, base_dir);
  read_cost(top, c, origin, base_dir);
  if (top.has("task")) c.task = read_task(Obj(top.at("task"), "task", origin), base_dir);
  if (top.has("obstacles")) c.obstacles = read_obstacles(top.at("obstacles"), "obstacles", origin);
  read_solver(top, c, origin, base_dir);
  read_drive_fault(top, c, origin);
  read_output(top, c, origin, base_dir);
  read_sim(top, c, origin, base_dir);
  read_perception(top, c, origin);
  check_timing(c, origin);
  if (const std::string e = task_limits_error(c.task, c); !e.empty()) throw ConfigError(origin + ": " + e);
  return c;
}

std::string task_limits_error(const TaskConfig& t, const Config& c) {
  if (t.type != TaskConfig::Type::Path) return "";
  if (t.reverse && !(c.v_mps[0] < 0.0))
    return "task.reverse: true needs limits.v_mps[0] < 0 (it is " + show(json(c.v_mps[0])) +
           "): the path is driven backwards";
  if (!t.reverse && !(c.v_mps[1] > 0.0))
    return "task: a path needs limits.v_mps[1] > 0 (it is " + show(json(c.v_mps[1])) + ")";
  const double vmax = t.reverse ? -c.v_mps[0] : c.v_mps[1];
  for (std::size_t i = 0; i < t.speeds.size(); ++i)
    if (t.speeds[i] > vmax)
      return (i < t.speed_names.size() ? t.speed_names[i] : "task.speeds[" + std::to_string(i) + "]") + " = " +
             show(json(t.speeds[i])) + " is above the speed limit (" + (t.reverse ? "-limits.v_mps[0]" : "limits.v_mps[1]") +
             " = " + show(json(vmax)) + ")";
  return "";
}

std::string drive_model_warning(const Config& c) {
  std::string missing;
  auto add = [&](bool unset, const char* key) {
    if (unset) missing += (missing.empty() ? "" : ", ") + std::string(key);
  };
  add(c.accel_v_mps2 <= 0.0, "limits.accel_v_mps2");
  add(c.accel_omega_radps2 <= 0.0, "limits.accel_omega_radps2");
  add(c.robot.dead_time_s <= 0.0, "robot.dead_time_s");
  if (missing.empty()) return "";
  return c.file + ": " + missing + " not set: the plan assumes the drive follows every command at once, "
         "and near obstacles (which the control API can set at any time) it can clip one; "
         "set them to the drive's values (config/seekur-jr.json has the Seekur Jr.'s)";
}

std::string soft_weight_warning(const Config& c) {
  if (!(c.soft_obstacle_weight > 0.0 && c.soft_obstacle_weight < 1e4)) return "";
  return c.file + ": clearance.soft_weight = " + show(json(c.soft_obstacle_weight)) +
         " is below 1e4: while a path task's way is blocked, plans can enter the obstacle margin or the robot "
         "brakes in front of the obstacle and stalls; keep it at 1e4 or more (default 1e8), or 0 for hard rows";
}

std::vector<std::string> config_warnings(const Config& c) {
  std::vector<std::string> all;
  for (std::string w : {drive_model_warning(c), soft_weight_warning(c)})
    if (!w.empty()) all.push_back(std::move(w));
  return all;
}

Config load_file(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw ConfigError(path + ": cannot open config file");
  std::stringstream ss;
  ss << in.rdbuf();
  const std::size_t slash = path.find_last_of('/');
  return load_text(ss.str(), path, slash == std::string::npos ? "." : path.substr(0, slash));
}

}  // namespace nmpc::config
