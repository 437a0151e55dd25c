#include "daemon/service.hpp"

#include <spdlog/spdlog.h>

#include <cmath>
#include <csignal>

#include "config/control_request.hpp"
#include "daemon/setup.hpp"

namespace nmpc {

using nlohmann::json;

namespace {

json task_to_json(const config::TaskConfig& t) {
  using T = config::TaskConfig::Type;
  switch (t.type) {
    case T::Point: return {{"type", "point"}, {"goal", t.goal}};
    case T::Circle: return {{"type", "circle"}, {"center", t.center}, {"radius", t.radius_m}, {"w0", t.w0_radps}};
    case T::Trajectory: return {{"type", "trajectory"}, {"file", t.file}};
  }
  return nullptr;
}

json obstacles_to_json(const std::vector<Obstacle>& obs) {
  json a = json::array();
  for (const auto& o : obs) a.push_back({{"x", o.x}, {"y", o.y}, {"r", o.r}});
  return a;
}

json error(const std::string& what) { return {{"ok", false}, {"error", what}}; }

std::string folder_of(const std::string& path) {
  const auto slash = path.find_last_of('/');
  return slash == std::string::npos ? "." : path.substr(0, slash);
}

}  // namespace

Service::Service(boost::asio::io_context& io, config::Config cfg)
    : io_(io),
      cfg_(std::move(cfg)),
      base_dir_(folder_of(cfg_.file)),
      mpc_(make_controller(cfg_)),
      task_(cfg_.task),
      telemetry_(cfg_.telemetry_csv.empty() ? nullptr : std::make_unique<Telemetry>(cfg_.telemetry_csv)),
      link_(io, cfg_.robot.host, cfg_.robot.port, cfg_.robot.status_timeout_s,
            [this](const protocol::Status& s) { return on_status(s); }),
      control_(io, cfg_.control.host, cfg_.control.port, [this](const std::string& r) { return on_control(r); }),
      signals_(io, SIGINT, SIGTERM) {
  warn_if_goal_blocked();
}

void Service::start() {
  spdlog::info("nmpcd {} starting: config {}, Ipopt {}, robot bridge {}:{}, control API {}:{}, telemetry {}",
               NMPCD_VERSION, cfg_.file, ipopt_version(), cfg_.robot.host, cfg_.robot.port,
               cfg_.control.host, control_.port(), cfg_.telemetry_csv.empty() ? "off" : cfg_.telemetry_csv);
  spdlog::info("task: {}; {} obstacle(s); N = {}, dt = {} s, budget {} s", mpc_->reference().describe(),
               mpc_->obstacles().size(), cfg_.steps, cfg_.dt_s, cfg_.budget_s);
  signals_.async_wait([this](boost::system::error_code ec, int sig) {
    if (!ec) shutdown(sig);
  });
  link_.start();
}

void Service::shutdown(int sig) {
  spdlog::info("nmpcd: signal {} received: stopping the robot and exiting", sig);
  link_.shutdown("shutdown");
  control_.stop();
  io_.stop();
}

std::string Service::on_status(const protocol::Status& s) {
  const double measured[6] = {s.t, s.x, s.y, s.theta, s.v, s.omega};
  last_status_ = s;
  if (operator_stop_) {
    last_sent_ = "STOP operator";
    return protocol::format_stop("operator");
  }
  const double pose[3] = {s.x, s.y, wrap_angle(s.theta)};
  last_ = mpc_->tick(s.t, pose);
  have_tick_ = true;
  ++ticks_;
  if (last_.status == TickStatus::Fallback) ++fallbacks_;
  if (last_.status == TickStatus::Failed) ++brakes_;
  const Command& c = last_.command;
  std::string reply;
  if (!std::isfinite(c.v) || !std::isfinite(c.omega)) {  // cannot happen: clip() replaces NaN
    reply = protocol::format_stop("internal");
  } else {
    reply = protocol::format_cmd(s.t_text, c.v, c.omega);
    log_transitions(s);
  }
  last_sent_ = reply.substr(0, reply.size() - 1);
  if (telemetry_) telemetry_->row(measured, last_, last_.status == TickStatus::Failed ? "brake" : "cmd");
  return reply;
}

// One log line when the controller degrades or the robot enters an obstacle,
// and one when it recovers, not one per tick.
void Service::log_transitions(const protocol::Status& s) {
  const bool degraded = last_.status == TickStatus::Fallback || last_.status == TickStatus::Failed;
  if (degraded && !degraded_)
    spdlog::warn("t={}: solve {} ({}): {} command v={:.3f} omega={:.3f}, until a solve succeeds", s.t_text,
                 to_string(last_.solve.status), last_.solve.iterations,
                 last_.status == TickStatus::Fallback ? "fallback to the last plan" : "braking", last_.command.v,
                 last_.command.omega);
  else if (!degraded && degraded_)
    spdlog::info("t={}: solving again ({})", s.t_text, to_string(last_.solve.status));
  degraded_ = degraded;
  const bool inside = last_.min_clearance_m < 0.0;
  if (inside && !inside_obstacle_)
    spdlog::warn("t={}: robot at ({:.3f}, {:.3f}) is inside an obstacle (clearance {:.3f} m)", s.t_text, s.x, s.y,
                 last_.min_clearance_m);
  else if (!inside && inside_obstacle_)
    spdlog::info("t={}: robot is clear of all obstacles again", s.t_text);
  inside_obstacle_ = inside;
}

// A point goal inside an obstacle cannot be reached: the robot will stop at
// the obstacle's edge. Say so once, when the task or the obstacles are set.
void Service::warn_if_goal_blocked() const {
  if (task_.type != config::TaskConfig::Type::Point) return;
  for (const Obstacle& o : mpc_->obstacles()) {
    const double d = std::hypot(task_.goal[0] - o.x, task_.goal[1] - o.y);
    if (d < o.r)
      spdlog::warn("goal ({:.3f}, {:.3f}) lies inside the obstacle at ({:.3f}, {:.3f}) r {:.3f}: "
                   "the robot will stop short of it",
                   task_.goal[0], task_.goal[1], o.x, o.y, o.r);
  }
}

json Service::state() const {
  json j = {{"ok", true},
            {"connected", link_.connected()},
            {"connections", link_.connections()},
            {"operator_stop", operator_stop_},
            {"task", task_to_json(task_)},
            {"obstacles", obstacles_to_json(mpc_->obstacles())},
            {"last_sent", last_sent_},
            {"ticks", ticks_},
            {"fallbacks", fallbacks_},
            {"brakes", brakes_}};
  const protocol::Status& s = last_status_;
  j["pose"] = {{"t", s.t}, {"x", s.x}, {"y", s.y}, {"theta", s.theta}, {"v", s.v}, {"omega", s.omega}};
  if (have_tick_) {
    j["command"] = {{"v", last_.command.v}, {"omega", last_.command.omega}};
    j["status"] = to_string(last_.status);
    j["solver_status"] = to_string(last_.solve.status);
    j["iterations"] = last_.solve.iterations;
    j["solve_ms"] = 1e3 * last_.solve.time_s;
    j["error"] = {last_.error[0], last_.error[1], last_.error[2]};
    j["min_clearance_m"] = std::isfinite(last_.min_clearance_m) ? json(last_.min_clearance_m) : json(nullptr);
  }
  json plan = json::array();
  if (mpc_->has_plan()) {
    const int N = mpc_->ocp().layout().N;
    for (int k = 0; k <= N; ++k) {
      const double* x = mpc_->plan_state(k);
      json p = {x[0], x[1], x[2]};
      if (k < N) {
        p.push_back(mpc_->plan_control(k)[0]);
        p.push_back(mpc_->plan_control(k)[1]);
      }
      plan.push_back(p);
    }
  }
  j["plan"] = plan;
  j["plan_t"] = mpc_->plan_time();
  return j;
}

std::string Service::on_control(const std::string& request) {
  using Kind = config::ControlRequest::Kind;
  json reply = {{"ok", true}};
  try {
    const config::ControlRequest r = config::parse_control_request(request, cfg_.control.token, base_dir_);
    switch (r.kind) {
      case Kind::State: reply = state(); break;
      case Kind::SetTask:
        mpc_->set_reference(make_reference(r.task));
        task_ = r.task;
        spdlog::info("control: new task: {}", mpc_->reference().describe());
        warn_if_goal_blocked();
        reply["task"] = task_to_json(task_);
        break;
      case Kind::SetObstacles:
        mpc_->set_obstacles(make_obstacles(r.obstacles));
        spdlog::info("control: {} obstacle(s) set", r.obstacles.size());
        warn_if_goal_blocked();
        reply["obstacles"] = obstacles_to_json(mpc_->obstacles());
        break;
      case Kind::Stop:
        operator_stop_ = true;
        spdlog::info("control: operator stop");
        break;
      case Kind::Resume:
        operator_stop_ = false;
        spdlog::info("control: resume");
        break;
    }
  } catch (const std::exception& e) {
    reply = error(e.what());
  }
  return reply.dump();
}

}  // namespace nmpc
