#include "sim/score.hpp"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <limits>
#include <sstream>
#include <stdexcept>

#include "app/setup.hpp"

namespace nmpc::sim {

double scoring_duration_s(const config::Config& c) {
  if (c.sim.duration_s > 0) return c.sim.duration_s;
  using T = config::TaskConfig::Type;
  switch (c.task.type) {
    case T::Point: return 120.0;
    case T::Circle: return 2.0 * 2.0 * kPi / std::fabs(c.task.w0_radps);
    case T::Trajectory: return read_trajectory_csv(c.task.file).back().t + 10.0;
    case T::Path: {  // an open path's length at the task speed and 10 s to stop; a closed one: two laps
      const Path p(c.task.points, c.task.closed);
      return p.length() / c.task.speed_mps * (c.task.closed ? 2.0 : 1.0) + (c.task.closed ? 0.0 : 10.0);
    }
  }
  return 120.0;
}

double tracking_from_s(const config::Config& c) {
  if (c.task.type == config::TaskConfig::Type::Path && c.task.closed)  // the second lap, at the task speed
    return Path(c.task.points, true).length() / c.task.speed_mps;
  return c.task.type == config::TaskConfig::Type::Circle ? 2.0 * kPi / std::fabs(c.task.w0_radps) : 0.0;
}

PathScore score_path(const std::vector<PathSample>& path, const config::TaskConfig& task, double from_s) {
  const Path p(task.points, task.closed);
  PathScore s{0, 0, 0, 0, 0};
  double sum = 0.0;
  const double t0 = path.empty() ? 0.0 : path.front().t;
  for (const PathSample& q : path) {
    if (q.t - t0 < from_s) continue;
    const double d = p.distance(q.x, q.y);
    sum += d * d;
    s.max_contour_m = std::max(s.max_contour_m, d);
    ++s.samples;
  }
  s.rms_contour_m = s.samples > 0 ? std::sqrt(sum / s.samples) : 0.0;
  if (!task.closed && !path.empty()) {
    const Path::Pose end = p.pose(p.length());
    const double th = end.theta + (task.reverse ? kPi : 0.0);
    s.end_err_m = std::hypot(path.back().x - end.x, path.back().y - end.y);
    s.end_err_theta = std::fabs(wrap_angle(path.back().theta - th));
  }
  return s;
}

PointScore score_point(const PathSample& f, double gx, double gy, double gtheta) {
  return {std::fabs(f.x - gx), std::fabs(f.y - gy), std::fabs(wrap_angle(f.theta - gtheta))};
}

TrackScore score_tracking(const std::vector<PathSample>& path, const Reference& ref, double from_s) {
  double s[5] = {0, 0, 0, 0, 0};
  int n = 0;
  const double t0 = path.empty() ? 0.0 : path.front().t;
  for (const PathSample& p : path) {
    const double tau = p.t - t0;
    if (tau < from_s - 1e-9) continue;
    const RefPoint r = ref.at(tau);
    const double dx = r.x - p.x, dy = r.y - p.y;
    const double c = std::cos(p.theta), sn = std::sin(p.theta);
    const double e[5] = {c * dx + sn * dy, -sn * dx + c * dy, wrap_angle(r.theta - p.theta), p.v - r.v,
                         p.omega - r.omega};
    for (int i = 0; i < 5; ++i) s[i] += e[i] * e[i];
    ++n;
  }
  auto rms = [n](double v) { return n ? std::sqrt(v / n) : 0.0; };
  return {rms(s[0]), rms(s[1]), rms(s[2]), rms(s[3]), rms(s[4]), n};
}

TimingScore score_timing(const std::vector<TickSample>& ticks, int skip_first) {
  std::vector<double> ms;
  std::vector<int> it;
  double solve = 0, cb = 0, ls = 0;
  TimingScore t;
  for (std::size_t i = 0; i < ticks.size(); ++i) {
    const TickSample& k = ticks[i];
    if (k.status == "fallback" || k.status == "braking" || k.status == "failed") ++t.fallbacks;  // "failed": telemetry before the rename
    if (k.status == "holding") ++t.holding_ticks;
    if (static_cast<int>(i) < skip_first || k.status == "holding") continue;  // no solve
    ms.push_back(k.solve_ms);
    it.push_back(k.iterations);
    solve += k.solve_ms;
    cb += k.callback_ms;
    ls += k.linear_solver_ms;
  }
  if (ms.empty()) return t;
  std::sort(ms.begin(), ms.end());
  std::sort(it.begin(), it.end());
  auto q = [&](double p) { return ms[std::min(ms.size() - 1, static_cast<std::size_t>(p * ms.size()))]; };
  t.median_ms = q(0.5);
  t.p90_ms = q(0.9);
  t.p99_ms = q(0.99);
  t.max_ms = ms.back();
  t.iters_median = it[it.size() / 2];
  t.iters_max = it.back();
  t.callback_share = solve > 0 ? cb / solve : 0.0;
  t.linear_solver_share = solve > 0 ? ls / solve : 0.0;
  return t;
}

RunScore score_run(const config::Config& c, const std::vector<PathSample>& path, const PathSample& final_state,
                   const std::vector<TickSample>& ticks, std::optional<double> min_clearance_m, int out_of_bounds) {
  RunScore s;
  s.plant = c.sim.plant;
  s.ticks = static_cast<int>(ticks.size());
  if (c.task.type == config::TaskConfig::Type::Point) {
    s.kind = "point";
    s.point = score_point(final_state, c.task.goal[0], c.task.goal[1], c.task.goal[2]);
  } else if (c.task.type == config::TaskConfig::Type::Path) {
    s.kind = "path";
    s.path = score_path(path, c.task, tracking_from_s(c));
  } else {
    s.kind = "tracking";
    s.tracking = score_tracking(path, *make_reference(c.task), tracking_from_s(c));
  }
  if (!c.obstacles.empty()) s.min_clearance_m = min_clearance_m;
  s.commands_in_bounds = out_of_bounds == 0;
  for (const TickSample& k : ticks)
    if (!(k.cmd_v >= c.v_mps[0] && k.cmd_v <= c.v_mps[1] && k.cmd_omega >= c.omega_radps[0] &&
          k.cmd_omega <= c.omega_radps[1]))
      s.commands_in_bounds = false;
  s.timing = score_timing(ticks);
  return s;
}

nlohmann::json to_json(const RunScore& s) {
  nlohmann::json j = {{"kind", s.kind}, {"plant", s.plant}, {"ticks", s.ticks},
                      {"commands_in_bounds", s.commands_in_bounds}};
  j["min_clearance_m"] = s.min_clearance_m ? nlohmann::json(*s.min_clearance_m) : nlohmann::json(nullptr);
  if (s.point) j.update({{"err_x", s.point->err_x}, {"err_y", s.point->err_y}, {"err_theta", s.point->err_theta}});
  if (s.tracking)
    j.update({{"rms_x", s.tracking->rms_x}, {"rms_y", s.tracking->rms_y}, {"rms_theta", s.tracking->rms_theta},
              {"rms_v", s.tracking->rms_v}, {"rms_omega", s.tracking->rms_omega},
              {"samples", s.tracking->samples}});
  if (s.path)
    j.update({{"rms_contour", s.path->rms_contour_m}, {"max_contour", s.path->max_contour_m},
              {"end_err", s.path->end_err_m}, {"end_err_theta", s.path->end_err_theta}, {"samples", s.path->samples}});
  const TimingScore& t = s.timing;
  j.update({{"fallbacks", t.fallbacks}, {"holding_ticks", t.holding_ticks}, {"median_ms", t.median_ms},
            {"p90_ms", t.p90_ms}, {"p99_ms", t.p99_ms}, {"max_ms", t.max_ms}, {"iters_median", t.iters_median},
            {"iters_max", t.iters_max}});
  return j;
}

namespace {

// A CSV file with a header row, as a table of named columns.
struct Csv {
  std::vector<std::string> header;
  std::vector<std::vector<std::string>> rows;

  std::size_t column(const std::string& name, const std::string& file) const {
    const auto it = std::find(header.begin(), header.end(), name);
    if (it == header.end()) throw std::runtime_error(file + ": no column '" + name + "'");
    return static_cast<std::size_t>(it - header.begin());
  }
};

std::vector<std::string> split(const std::string& line) {
  std::vector<std::string> out;
  std::stringstream ss(line);
  std::string f;
  while (std::getline(ss, f, ',')) out.push_back(f);
  return out;
}

Csv read_csv(const std::string& file) {
  std::ifstream in(file);
  if (!in) throw std::runtime_error(file + ": cannot open");
  Csv c;
  std::string line;
  if (!std::getline(in, line)) throw std::runtime_error(file + ": empty (no header)");
  c.header = split(line);
  while (std::getline(in, line))
    if (!line.empty()) c.rows.push_back(split(line));
  return c;
}

double number(const std::vector<std::string>& row, std::size_t i, const std::string& file, std::size_t line) {
  if (i < row.size()) {
    try {
      std::size_t used = 0;
      const double v = std::stod(row[i], &used);
      if (used == row[i].size()) return v;
    } catch (const std::exception&) {
    }
  }
  throw std::runtime_error(file + ": line " + std::to_string(line + 2) + ", field " + std::to_string(i + 1) +
                           ": not a number");
}

}  // namespace

RunScore score_run_dir(const std::string& dir) {
  const config::Config c = config::load_file(dir + "/config.json");
  const std::string truth_file = dir + "/truth.csv", tel_file = dir + "/telemetry.csv", robot_file = dir + "/robot.json";
  const Csv truth = read_csv(truth_file), tel = read_csv(tel_file);
  std::vector<PathSample> path;
  {
    std::size_t k[6];
    const char* names[6] = {"t", "x", "y", "theta", "v", "omega"};
    for (int i = 0; i < 6; ++i) k[i] = truth.column(names[i], truth_file);
    for (std::size_t r = 0; r < truth.rows.size(); ++r) {
      double v[6];
      for (int i = 0; i < 6; ++i) v[i] = number(truth.rows[r], k[i], truth_file, r);
      path.push_back({v[0], v[1], v[2], v[3], v[4], v[5]});
    }
  }
  std::vector<TickSample> ticks;
  {
    const std::size_t t = tel.column("t", tel_file), cv = tel.column("cmd_v", tel_file),
                      cw = tel.column("cmd_omega", tel_file), st = tel.column("status", tel_file),
                      ms = tel.column("solve_ms", tel_file), it = tel.column("iterations", tel_file);
    for (std::size_t r = 0; r < tel.rows.size(); ++r) {
      const auto& row = tel.rows[r];
      TickSample k;
      k.t = number(row, t, tel_file, r);
      k.cmd_v = number(row, cv, tel_file, r);
      k.cmd_omega = number(row, cw, tel_file, r);
      if (st >= row.size()) throw std::runtime_error(tel_file + ": line " + std::to_string(r + 2) + ": no status");
      k.status = row[st];
      k.solve_ms = number(row, ms, tel_file, r);
      k.iterations = static_cast<int>(number(row, it, tel_file, r));
      ticks.push_back(k);
    }
  }
  std::ifstream rin(robot_file);
  if (!rin) throw std::runtime_error(robot_file + ": cannot open");
  nlohmann::json robot;
  try {
    rin >> robot;
  } catch (const std::exception& e) {
    throw std::runtime_error(robot_file + ": " + e.what());
  }
  PathSample final_state{0, 0, 0, 0, 0, 0};
  std::optional<double> clearance;
  int out_of_bounds = 0;
  try {
    final_state = {robot.at("t").get<double>(), robot.at("x").get<double>(), robot.at("y").get<double>(),
                   robot.at("theta").get<double>(), 0, 0};
    if (!robot.at("min_clearance_m").is_null()) clearance = robot.at("min_clearance_m").get<double>();
    out_of_bounds = robot.at("out_of_bounds").get<int>();
  } catch (const std::exception& e) {
    throw std::runtime_error(robot_file + ": " + e.what());
  }
  return score_run(c, path, final_state, ticks, clearance, out_of_bounds);
}

std::vector<PathSample> sample_reference(const Reference& ref, const std::vector<PathSample>& path) {
  std::vector<PathSample> out;
  const double t0 = path.empty() ? 0.0 : path.front().t;
  for (const PathSample& p : path) {
    const RefPoint r = ref.at(p.t - t0);
    out.push_back({p.t, r.x, r.y, r.theta, r.v, r.omega});
  }
  return out;
}

}  // namespace nmpc::sim
