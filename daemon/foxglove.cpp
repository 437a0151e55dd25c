#include "daemon/foxglove.hpp"

#include <nlohmann/json.hpp>

#include <cmath>
#include <cstdlib>
#include <sstream>

#include "daemon/telemetry.hpp"

namespace nmpc::foxglove {

using nlohmann::json;

namespace {

json stamp(double t_s) {
  const std::uint64_t ns = static_cast<std::uint64_t>(std::max(0.0, t_s) * 1e9 + 0.5);
  return {{"sec", ns / 1000000000ull}, {"nsec", ns % 1000000000ull}};
}
json pose(double x, double y, double z, double theta) {
  return {{"position", {{"x", x}, {"y", y}, {"z", z}}},
          {"orientation", {{"x", 0.0}, {"y", 0.0}, {"z", std::sin(theta / 2)}, {"w", std::cos(theta / 2)}}}};
}
json color(double r, double g, double b, double a) { return {{"r", r}, {"g", g}, {"b", b}, {"a", a}}; }
// To 0.1 mm: the files stay small (JSON prints the shortest form that reads back).
double mm(double v) { return std::round(v * 1e4) / 1e4; }
json point(double x, double y, double z = 0.02) { return {{"x", mm(x)}, {"y", mm(y)}, {"z", z}}; }
json line(int type, json points, json c, double thickness) {
  return {{"type", type}, {"pose", pose(0, 0, 0, 0)}, {"thickness", thickness}, {"scale_invariant", false},
          {"points", std::move(points)}, {"color", std::move(c)}, {"colors", json::array()},
          {"indices", json::array()}};
}
json circle(double cx, double cy, double r, int n = 32) {
  json pts = json::array();
  for (int k = 0; k < n; ++k) pts.push_back(point(cx + r * std::cos(2 * M_PI * k / n), cy + r * std::sin(2 * M_PI * k / n)));
  return pts;
}
// Every field of a SceneEntity, so that a reader finds each array present.
json entity(const TickFrame& f, const std::string& id) {
  return {{"timestamp", stamp(f.t_s)}, {"frame_id", "map"}, {"id", id}, {"lifetime", {{"sec", 0}, {"nsec", 0}}},
          {"frame_locked", false}, {"metadata", json::array()}, {"arrows", json::array()}, {"cubes", json::array()},
          {"spheres", json::array()}, {"cylinders", json::array()}, {"lines", json::array()},
          {"triangles", json::array()}, {"texts", json::array()}, {"models", json::array()}};
}

}  // namespace

std::uint64_t log_time_ns(const TickFrame& f) {
  return static_cast<std::uint64_t>(std::max(0.0, f.t_s) * 1e9 + 0.5);
}

std::string scene_update(const TickFrame& f) {
  const double x = f.measured[1], y = f.measured[2], th = f.measured[3];
  json robot = entity(f, "robot");
  robot["cubes"].push_back({{"pose", pose(x, y, 0.25, th)},
                            {"size", {{"x", kFootprintLength_m}, {"y", kFootprintWidth_m}, {"z", 0.5}}},
                            {"color", color(0.2, 0.4, 0.9, 0.6)}});
  robot["texts"].push_back({{"pose", pose(x, y, 1.0, 0)}, {"billboard", true}, {"font_size", 14.0},
                            {"scale_invariant", true}, {"color", color(1, 1, 1, 1)},
                            {"text", f.sent + " (" + to_string(f.r.status) + ")"}});
  robot["metadata"].push_back({{"key", "sent"}, {"value", f.sent}});
  json plan = entity(f, "plan");
  json pts = json::array();
  for (const auto& p : f.plan) pts.push_back(point(p[0], p[1]));
  plan["metadata"].push_back({{"key", "plan_t"}, {"value", std::to_string(f.plan_t_s)}});
  plan["lines"].push_back(line(0, std::move(pts), color(0.1, 0.8, 0.2, 1), 0.04));
  json task = entity(f, "task");
  if (f.task_line && !f.task_line->empty()) {
    json tp = json::array();  // at most ~100 points of it
    const std::size_t n = f.task_line->size(), step = std::max<std::size_t>(1, n / 100);
    for (std::size_t k = 0; k < n; k += step) tp.push_back(point((*f.task_line)[k][0], (*f.task_line)[k][1], 0.01));
    if (n > 1 && (n - 1) % step) tp.push_back(point(f.task_line->back()[0], f.task_line->back()[1], 0.01));
    if (f.task_line->size() == 1)
      task["cylinders"].push_back({{"pose", pose((*f.task_line)[0][0], (*f.task_line)[0][1], 0.01, 0)},
                                   {"size", {{"x", 0.1}, {"y", 0.1}, {"z", 0.02}}}, {"bottom_scale", 1.0},
                                   {"top_scale", 1.0}, {"color", color(1, 0.8, 0, 1)}});
    else
      task["lines"].push_back(line(0, std::move(tp), color(1, 0.8, 0, 0.8), 0.02));
  }
  task["metadata"].push_back({{"key", "type"}, {"value", f.task_type}});
  json obs = entity(f, "obstacles");
  if (f.world)
    for (const Obstacle& o : f.world->obstacles) {
      const double ox = o.x_at(f.t_s), oy = o.y_at(f.t_s), end = f.t_s + f.horizon_s;
      obs["cylinders"].push_back({{"pose", pose(ox, oy, 0.25, 0)},
                                  {"size", {{"x", 2 * o.r}, {"y", 2 * o.r}, {"z", 0.5}}}, {"bottom_scale", 1.0},
                                  {"top_scale", 1.0}, {"color", color(0.9, 0.2, 0.2, 0.5)}});
      if (o.moving())  // the centre's predicted track over the horizon
        obs["lines"].push_back(line(0, json::array({point(ox, oy), point(o.x_at(end), o.y_at(end))}),
                                    color(0.9, 0.3, 0.3, 1), 0.03));
      if (o.bounded())  // where it may be at the horizon's end (its reach)
        obs["lines"].push_back(line(1, circle(o.x_at(end), o.y_at(end), o.r + o.accel_reach(end)),
                                    color(0.9, 0.5, 0.2, 0.6), 0.02));
    }
  return json({{"deletions", json::array()}, {"entities", {robot, plan, task, obs}}}).dump();
}

std::string pose_in_frame(const TickFrame& f) {
  return json({{"timestamp", stamp(f.t_s)}, {"frame_id", "map"}, {"pose", pose(f.measured[1], f.measured[2], 0, f.measured[3])}})
      .dump();
}

namespace {
std::vector<std::string> split(const std::string& s) {
  std::vector<std::string> out;
  std::string cur;
  for (char c : s) {
    if (c == ',' || c == '\n') {
      out.push_back(cur);
      cur.clear();
      if (c == '\n') break;
    } else {
      cur += c;
    }
  }
  if (!cur.empty()) out.push_back(cur);
  return out;
}
bool is_text_column(const std::string& name) { return name == "sent" || name == "status" || name == "solver_status"; }
}  // namespace

std::string tick_record(const TickFrame& f) {
  static const std::vector<std::string> names = split(Telemetry::kHeader);
  const std::vector<std::string> values = split(f.csv_line);
  json j = json::object();
  j["controller_t"] = f.t_s;
  for (std::size_t i = 0; i < names.size() && i < values.size(); ++i) {
    if (is_text_column(names[i])) {
      j[names[i]] = values[i];
    } else {
      char* end = nullptr;
      const double v = std::strtod(values[i].c_str(), &end);
      j[names[i]] = std::isfinite(v) ? json(v) : json(nullptr);  // nan: not a path task
    }
  }
  return j.dump();
}

std::string tick_record_schema() {
  json props = {{"controller_t", {{"type", "number"}, {"description", "controller time (s): the log time"}}}};
  for (const std::string& n : split(Telemetry::kHeader))
    props[n] = is_text_column(n) ? json{{"type", "string"}} : json{{"type", json::array({"number", "null"})}};
  return json({{"title", "nmpcd.Tick"}, {"description", "One telemetry row of nmpcd (README, Telemetry)"},
               {"type", "object"}, {"properties", props}})
      .dump();
}

namespace {
const json kTime = {{"type", "object"}, {"properties", {{"sec", {{"type", "integer"}}}, {"nsec", {{"type", "integer"}}}}}};
const json kVec3 = {{"type", "object"},
                    {"properties", {{"x", {{"type", "number"}}}, {"y", {{"type", "number"}}}, {"z", {{"type", "number"}}}}}};
json pose_schema() {
  json q = kVec3;
  q["properties"]["w"] = {{"type", "number"}};
  return {{"type", "object"}, {"properties", {{"position", kVec3}, {"orientation", q}}}};
}
json color_schema() {
  return {{"type", "object"},
          {"properties", {{"r", {{"type", "number"}}}, {"g", {{"type", "number"}}}, {"b", {{"type", "number"}}}, {"a", {{"type", "number"}}}}}};
}
json array_of(json items) { return {{"type", "array"}, {"items", std::move(items)}}; }
}  // namespace

std::string pose_in_frame_schema() {
  return json({{"title", "foxglove.PoseInFrame"}, {"description", "A timestamped pose in a named frame"},
               {"type", "object"},
               {"properties", {{"timestamp", kTime}, {"frame_id", {{"type", "string"}}}, {"pose", pose_schema()}}}})
      .dump();
}

std::string scene_update_schema() {
  const json line = {{"type", "object"},
                     {"properties",
                      {{"type", {{"type", "integer"}, {"description", "0 LINE_STRIP, 1 LINE_LOOP, 2 LINE_LIST"}}},
                       {"pose", pose_schema()}, {"thickness", {{"type", "number"}}},
                       {"scale_invariant", {{"type", "boolean"}}}, {"points", array_of(kVec3)},
                       {"color", color_schema()}, {"colors", array_of(color_schema())},
                       {"indices", array_of({{"type", "integer"}})}}}};
  const json shape = {{"type", "object"},
                      {"properties", {{"pose", pose_schema()}, {"size", kVec3}, {"color", color_schema()},
                                      {"bottom_scale", {{"type", "number"}}}, {"top_scale", {{"type", "number"}}}}}};
  const json text = {{"type", "object"},
                     {"properties", {{"pose", pose_schema()}, {"billboard", {{"type", "boolean"}}},
                                     {"font_size", {{"type", "number"}}}, {"scale_invariant", {{"type", "boolean"}}},
                                     {"color", color_schema()}, {"text", {{"type", "string"}}}}}};
  const json kv = {{"type", "object"}, {"properties", {{"key", {{"type", "string"}}}, {"value", {{"type", "string"}}}}}};
  const json ent = {{"type", "object"},
                    {"properties",
                     {{"timestamp", kTime}, {"frame_id", {{"type", "string"}}}, {"id", {{"type", "string"}}},
                      {"lifetime", kTime}, {"frame_locked", {{"type", "boolean"}}}, {"metadata", array_of(kv)},
                      {"arrows", array_of({{"type", "object"}})}, {"cubes", array_of(shape)},
                      {"spheres", array_of(shape)}, {"cylinders", array_of(shape)}, {"lines", array_of(line)},
                      {"triangles", array_of({{"type", "object"}})}, {"texts", array_of(text)},
                      {"models", array_of({{"type", "object"}})}}}};
  return json({{"title", "foxglove.SceneUpdate"},
               {"description", "An update to the entities displayed in a 3D scene (the fields nmpcd writes)"},
               {"type", "object"},
               {"properties", {{"deletions", array_of({{"type", "object"}})}, {"entities", array_of(ent)}}}})
      .dump();
}

}  // namespace nmpc::foxglove
