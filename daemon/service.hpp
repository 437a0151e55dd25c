// nmpcd: the controller between a robot link and a control API.
//
//   RobotLink --STATUS--> on_status: MpcController::tick -> CMD / STOP --> RobotLink
//   ControlServer --JSON--> on_control: state | set_task | set_obstacles | stop | resume
//   signal_set (SIGINT, SIGTERM) --> STOP shutdown, close, io.stop()
#pragma once

#include <boost/asio.hpp>
#include <nlohmann/json.hpp>

#include <memory>
#include <string>

#include "config/config.hpp"
#include "daemon/control_api.hpp"
#include "daemon/robot_link.hpp"
#include "daemon/telemetry.hpp"
#include "solver/mpc.hpp"

namespace nmpc {

class Service {
 public:
  // Throws config::ConfigError / std::exception when the config cannot run.
  Service(boost::asio::io_context& io, config::Config cfg);
  void start();

 private:
  std::string on_status(const protocol::Status& s);
  std::string on_control(const std::string& request);
  nlohmann::json state() const;
  void log_transitions(const protocol::Status& s);
  void warn_if_goal_blocked() const;
  void shutdown(int signal);

  boost::asio::io_context& io_;
  config::Config cfg_;
  std::string base_dir_;  // for relative trajectory files in set_task
  std::unique_ptr<MpcController> mpc_;
  config::TaskConfig task_;  // the current task, as set (config or control API)
  std::unique_ptr<Telemetry> telemetry_;  // null: telemetry off
  RobotLink link_;
  ControlServer control_;
  boost::asio::signal_set signals_;

  bool operator_stop_ = false;
  bool degraded_ = false, inside_obstacle_ = false;  // for log_transitions
  long ticks_ = 0, fallbacks_ = 0, brakes_ = 0;      // counters reported by "state"

  bool have_tick_ = false;
  protocol::Status last_status_{};
  TickResult last_;
  std::string last_sent_ = "none";
};

}  // namespace nmpc
