// nmpcd: the controller between a robot link and a control API.
//
//   RobotLink --STATUS--> on_status --job--> SolveWorker (own thread)
//                            |                   | MpcController::tick
//                            |  deadline timer   v
//                            +--> on_deadline    on_solved <--posted--+
//                 (checked fallback)   \\          /  (the first of the two
//                                   CMD / STOP --> RobotLink   answers the STATUS)
//   ControlServer --JSON--> on_control: state | set_task | set_obstacles | stop | resume
//   signal_set (SIGINT, SIGTERM) --> STOP shutdown, worker stopped, io.stop()
//
// Everything here runs on the I/O thread; only SolveWorker has a thread of its own.
#pragma once

#include <boost/asio.hpp>
#include <nlohmann/json.hpp>

#include <array>
#include <chrono>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "config/config.hpp"
#include "daemon/control_api.hpp"
#include "daemon/persist.hpp"
#include "daemon/robot_link.hpp"
#include "daemon/solve_worker.hpp"
#include "daemon/telemetry.hpp"
#include "daemon/viewer.hpp"
#include "perception/perception.hpp"
#include "solver/command_check.hpp"
#include "solver/drive_fault.hpp"
#include "solver/mpc.hpp"
#include "solver/world.hpp"

namespace nmpc {

class Service {
 public:
  // Throws config::ConfigError / std::exception when the config cannot run.
  Service(boost::asio::io_context& io, config::Config cfg);
  void start();

 private:
  using Clock = std::chrono::steady_clock;
  // A STATUS that has not been answered yet.
  struct Outstanding {
    long seq = 0;
    int connection = 0;
    protocol::Status status;
    double t_s = 0.0;  // controller time
    double pose[3] = {0, 0, 0};
  };

  void on_status(const protocol::Status& s);
  void on_solved(long seq, const TickResult& r, std::shared_ptr<const Plan> plan);
  void on_deadline(long seq);
  // Answers the outstanding STATUS with `line`; `acting`: the command the robot
  // acts on after it (null: a SKIP, the last one goes on).
  // own_plan: the line is the first control of the controller's own plan for
  // it (otherwise the controller is told that its command was not sent).
  // Returns whether it went out (false: the STATUS's connection is gone).
  // brakes: the CMD is the brake (zero), recorded like a STOP (CommandCheck's Outgoing::drive_brakes).
  bool answer(const std::string& line, const Command* acting, bool own_plan = false, bool brakes = false);
  bool can_answer() const;  // the outstanding STATUS's connection is the live one
  // THE place a CMD is written: the proposal goes through the one check
  // (CommandCheck::decide) against the newest world; what went out is logged
  // and written to telemetry. r: the tick's figures (command and status are
  // replaced by what went out).
  void answer_cmd(const Outstanding& o, const Proposal& p, TickResult r);
  // The tick for the pictures (recording, live view): what went out, the accepted plan, the world.
  FramePtr make_frame(const Outstanding& o, const TickResult& r, const char* sent, const std::string& line);
  std::shared_ptr<const std::vector<std::array<double, 2>>> task_line();
  // THE record of what reached the robot, in the order the lines went out:
  // `line` as state's last_sent, and `acting`, which the robot acts on from
  // the STATUS at t_s, into the check's record of commands in flight (the one
  // that the next tick's previous command and every rate limit read).
  void record_sent(const std::string& line, double t_s, const Command* acting, bool brakes = false);
  double since_arrival() const;
  // The world: validation of a set at run time, and publishing a new one.
  std::string refuse_stamps(const std::vector<config::ObstacleConfig>& obs) const;
  void publish_world(const std::vector<config::ObstacleConfig>& obs);
  void stamp_pending(double t_s);
  // Scans (perception/): the tracked set beside the told one (docs/perception.md).
  void on_scan(const protocol::Scan& s);
  void publish_seen();  // world_ = its told part + seen_, a new generation
  bool scan_stale(double t_s);  // no valid scan for perception.scan_timeout_s (logged once per episode)
  double controller_time(const protocol::Status& s);
  void restamp_after_outage(double skipped_s);
  void watch_period(double period_s);
  ControlServer::Reply on_control(const std::string& request);
  void operator_stop();
  void save_state();  // operator stop and API task to cfg_.state_file
  void realtime_priority();  // process.realtime_priority, at start
  nlohmann::json state() const;
  void log_transitions(const std::string& t_text, const TickResult& r, bool late);
  // A point goal inside an obstacle: one warning when that verdict or the
  // blocking obstacle changes (not one per set_obstacles of a streaming sensor).
  void warn_if_goal_blocked();
  void shutdown(int signal);
  void wait_for_hup();
  void reload();
  // A reload read and built, waiting for the worker to take it over.
  struct Reload {
    config::Config c;
    std::shared_ptr<const Reference> reference;
    MpcSettings settings;
    WorldPtr base, world;  // the world when it was read, and the one the file gives
    bool task_changed = false, obstacles_changed = false;
    long task_sets = 0, obstacle_sets = 0;  // task_sets_, obstacle_sets_ when it was read
  };
  void keep_restart_values(config::Config& c) const;
  void set_velocity_limits();
  void apply_reload(const Reload& r);

  boost::asio::io_context& io_;
  config::Config cfg_;
  const bool lockstep_;
  std::string base_dir_;  // for relative trajectory files in set_task
  SavedState saved_;      // read from cfg_.state_file at start (empty: none)
  config::TaskConfig task_;  // the current task, as set (config, control API or state file)
  bool api_task_ = false;    // task_ came from the control API (saved in the state file)
  std::string state_error_;  // the last state file write that failed (empty: none)
  std::shared_ptr<const Reference> reference_;  // immutable, shared with the worker
  // The world: one immutable set with its generation, shared with the worker
  // (the worker may lag a tick behind; every command is checked against this one).
  WorldPtr world_;
  // THE place a world's generation comes from (every new set, re-stamped set
  // and reload): no two sets ever share one. A set's stamps filled in at the
  // next STATUS (stamp_pending) keep its generation: the same set.
  long generations_ = 0;
  long new_generation() { return ++generations_; }
  // set_task / set_obstacles over the control API so far (a reload read before one does not undo it).
  long task_sets_ = 0, obstacle_sets_ = 0;
  // Obstacles of the newest set given without t: stamped at the next STATUS.
  std::vector<char> unstamped_;
  CommandCheck check_;
  // A drive that does not move as commanded: detected at every STATUS, braked
  // for in answer_cmd until a new task, a resume or a checked motion away.
  DriveFault drive_fault_;
  long drive_faults_ = 0;  // raised so far (state)
  void clear_drive_fault(const char* why);
  // Perception (null: no perception section). world_ holds the told set
  // (config, control API) first, told_n_ of them, then seen_ (the newest
  // scan's obstacles, stamped in controller time, ids from kSeenIdBase).
  static constexpr long kSeenIdBase = 1000000;
  std::unique_ptr<perception::Perception> perception_;
  std::size_t told_n_ = 0;
  std::vector<Obstacle> seen_;
  int scan_connection_ = 0;         // the connection perception_'s tracks are from
  double scan_ctrl_t_ = -1e300;     // controller time of the newest scan taken
  bool scan_stale_ = false;         // for the log: STOP laser sent until a scan comes again
  long scans_ = 0, scans_dropped_ = 0;  // taken; dropped (before a STATUS, out of order, stale)
  double perception_ms_last_ = 0, perception_ms_max_ = 0;
  // The last plan that went out (or finished after its STATUS was answered):
  // what a refused command or a deadline replays. Reset on a new connection.
  std::shared_ptr<const Plan> accepted_;
  std::shared_ptr<const Plan> held_plan_;  // the fresh plan being checked (answer_cmd)
  long refused_ = 0;  // commands the check refused (reported by "state")
  std::unique_ptr<Telemetry> telemetry_;  // null: telemetry off (no CSV, no MCAP)
  std::shared_ptr<const std::vector<std::array<double, 2>>> task_line_;  // task_line()'s, for task_line_for_
  std::shared_ptr<const Reference> task_line_for_;
  SolveWorker worker_;
  RobotLink link_;
  ControlServer control_;
  std::unique_ptr<Viewer> viewer_;  // null: the live view is off (viewer.port 0)
  boost::asio::signal_set signals_;
  boost::asio::signal_set hup_;  // SIGHUP: reload the config
  boost::asio::steady_timer deadline_timer_;

  // The robot link as the controller sees it: the STATUS stream, the
  // controller clock across connections, and what was sent (the commands
  // themselves are recorded in check_, see record_sent).
  struct LinkState {
    std::optional<Outstanding> outstanding;  // the STATUS not answered yet
    long seq = 0;                            // of the newest STATUS
    protocol::Status status{};               // the newest STATUS
    Clock::time_point arrival{};             // of the newest STATUS (wall clock: outages)
    bool drive_off = false;                  // logged: the robot is not doing what was sent
    std::string sent_line = "none";          // the last line sent (state's last_sent)
    // Controller time of the newest STATUS whose solve's command did not go
    // out (NaN: none since the last job); told to the controller with the next job.
    double unsent_t = std::numeric_limits<double>::quiet_NaN();
    // Controller clock: robot time plus an offset that keeps it continuous when
    // a reconnected robot restarted its clock.
    int clock_connection = 0;  // the connection the offset is for
    double clock_offset = 0.0;
    double ctrl_t = 0.0;  // controller time of the newest STATUS
    bool have_ctrl_t = false;
    double connection_t0 = 0.0;  // controller time of the current connection's first STATUS
    // STATUS period (robot time between two STATUS of one connection).
    double period_s = 0.0;
    bool period_off = false;
  };
  LinkState link_state_;

  long task_seq_ = 0;        // seq of the last STATUS before the current task was set
  bool operator_stop_ = false;
  bool degraded_ = false, inside_obstacle_ = false, late_ = false, stalled_ = false;  // for log_transitions
  long ticks_ = 0, fallbacks_ = 0, brakes_ = 0, late_replies_ = 0, yields_ = 0;  // counters reported by "state"

  // Task time of the newest finished tick, to place the reference at a deadline reply.
  double task_t0_ = 0.0;
  bool have_task_t0_ = false;

  // The goal and the obstacles it lay inside when warn_if_goal_blocked last spoke (none: not blocked).
  std::array<double, 2> blocked_goal_{};
  std::vector<Obstacle> blocking_;

  bool have_tick_ = false;
  TickResult last_tick_;  // the newest finished tick (state)
  long reloads_ = 0;         // reloads (SIGHUP) that took effect
  std::string reload_error_;                // why the last reload did not (empty: it did)
};

}  // namespace nmpc
