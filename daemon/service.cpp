#include "daemon/service.hpp"

#include <spdlog/spdlog.h>

#include <pthread.h>
#include <sched.h>
#include <sys/mman.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <csignal>
#include <cstring>
#include <limits>

#include "config/control_request.hpp"
#include "app/setup.hpp"
#include "protocol/seconds.hpp"

namespace nmpc {

using nlohmann::json;

namespace {

json task_to_json(const config::TaskConfig& t) {
  using T = config::TaskConfig::Type;
  switch (t.type) {
    case T::Point:
      if (t.tolerance[0] > 0.0) return {{"type", "point"}, {"goal", t.goal}, {"tolerance", t.tolerance}};
      return {{"type", "point"}, {"goal", t.goal}};
    case T::Circle: return {{"type", "circle"}, {"center", t.center}, {"radius", t.radius_m}, {"w0", t.w0_radps}};
    case T::Trajectory: return {{"type", "trajectory"}, {"file", t.file}};
    case T::Path: {
      json j = {{"type", "path"}, {"points", t.points}, {"speed", t.speed_mps}, {"closed", t.closed}, {"reverse", t.reverse}};
      if (t.tolerance[0] > 0.0) j["tolerance"] = t.tolerance;
      if (!t.speeds.empty()) j["speeds"] = t.speeds;
      return j;
    }
  }
  return nullptr;
}

// Centres at their stamp t (controller time), as set.
json obstacles_to_json(const std::vector<Obstacle>& obs) {
  json a = json::array();
  for (const auto& o : obs) {
    json j = {{"x", o.x}, {"y", o.y}, {"r", o.r}, {"vx", o.vx}, {"vy", o.vy}, {"t", o.t}};
    if (o.id >= 0) j["id"] = o.id;
    if (o.kind != ObstacleKind::Unknown) j["kind"] = to_string(o.kind);
    if (!std::isnan(o.max_speed)) j["max_speed"] = o.max_speed;
    if (!std::isnan(o.max_accel)) j["max_accel"] = o.max_accel;
    if (!std::isnan(o.velocity_error)) j["velocity_error"] = o.velocity_error;
    a.push_back(j);
  }
  return a;
}

std::vector<char> unstamped(const std::vector<config::ObstacleConfig>& obs) {
  std::vector<char> u;
  for (const auto& o : obs) u.push_back(!o.has_t);
  return u;
}

json error(const std::string& what) { return {{"ok", false}, {"error", what}}; }

// Telemetry's `sent` for a tick whose STATUS's connection was gone when its answer was due.
constexpr const char* kNotSent = "not_sent";

// What a STOP leaves the robot doing: braking to rest by itself, from what it
// was doing (in_flight.hpp: the next command ramps from the measured velocities).
constexpr Command kBraking{0.0, 0.0};

}  // namespace

Service::Service(boost::asio::io_context& io, config::Config cfg)
    : io_(io),
      cfg_(std::move(cfg)),
      lockstep_(cfg_.robot.clock == "lockstep"),
      base_dir_(folder_of(cfg_.file)),
      saved_(cfg_.state_file.empty() ? SavedState{} : load_state(cfg_.state_file, base_dir_)),
      task_(saved_.task && saved_.config_task == task_to_json(cfg_.task) ? *saved_.task : cfg_.task),
      api_task_(saved_.task && saved_.config_task == task_to_json(cfg_.task)),
      reference_(make_reference(task_)),
      world_(std::make_shared<const World>(World{0, make_obstacles(cfg_.obstacles)})),
      unstamped_(unstamped(cfg_.obstacles)),
      check_(mpc_settings(cfg_)),
      drive_fault_(mpc_settings(cfg_).drive_fault),
      telemetry_(cfg_.telemetry_csv.empty() && cfg_.telemetry_mcap.empty()
                     ? nullptr
                     : std::make_unique<Telemetry>(cfg_.telemetry_csv, cfg_.telemetry_max_bytes, cfg_.telemetry_mcap)),
      worker_(io, std::make_unique<MpcController>(mpc_settings(cfg_), reference_, world_->obstacles),
              [this](long seq, const TickResult& r, std::shared_ptr<const Plan> plan) {
                on_solved(seq, r, std::move(plan));
              }),
      link_(io, cfg_.robot.host, cfg_.robot.port, cfg_.robot.status_timeout_s, lockstep_,
            [this](const protocol::Status& s) { on_status(s); }),
      control_(io, cfg_.control.host, cfg_.control.port, [this](const std::string& r) { return on_control(r); }),
      signals_(io, SIGINT, SIGTERM),
      hup_(io, SIGHUP),
      deadline_timer_(io) {
  // One reply per STATUS, in order: one still unanswered is overtaken by a newer one.
  link_.on_arrival([this] {
    if (link_state_.outstanding) answer(protocol::format_skip(link_state_.outstanding->status.t_text), nullptr);
  });
  // A STOP the link sent by itself (stale, bad_status): the robot brakes from
  // then on, until the next line to it. Recorded as it goes out, in the order
  // of the lines: a CMD for the same STATUS sent after it is what the robot runs.
  link_.on_own_stop([this](const std::string& line) { record_sent(line, link_state_.ctrl_t, &kBraking); });
  told_n_ = world_->obstacles.size();
  if (cfg_.perception.enabled) {
    perception_ = std::make_unique<perception::Perception>(cfg_.perception);
    link_.on_scan([this](const protocol::Scan& s) { on_scan(s); });
    spdlog::info("perception: on: scans asked of the bridge (SUBSCRIBE scan); ranges {}-{} m, discs <= {} m + {} m, "
                 "STOP laser after {} s without a scan", cfg_.perception.range_min_m, cfg_.perception.range_max_m,
                 cfg_.perception.max_disc_radius_m, cfg_.perception.inflate_m, cfg_.perception.scan_timeout_s);
  }
  set_velocity_limits();
  if (cfg_.viewer.port != 0)
    viewer_ = std::make_unique<Viewer>(cfg_.viewer.host, cfg_.viewer.port, cfg_.control.token, io_,
                                       [this](const std::string& r) { return on_control(r); });
  for (const std::string& w : config::config_warnings(cfg_)) spdlog::warn("{}", w);
  // Restored from the state file: a crash and restart do not undo an operator stop.
  operator_stop_ = saved_.operator_stop;
  if (cfg_.state_file.empty())
    spdlog::warn("state_file is off: an operator stop and a task set over the control API do not survive a restart");
  else if (operator_stop_)
    spdlog::warn("state file {}: operator stop restored: the robot gets STOP operator until resume",
                 cfg_.state_file);
  if (saved_.task && !api_task_)
    spdlog::info("state file {}: the config's task changed since the saved one was set: the config's task runs",
                 cfg_.state_file);
  else if (api_task_)
    spdlog::info("state file {}: task restored (set over the control API before the restart)", cfg_.state_file);
  warn_if_goal_blocked();
}

// process.realtime_priority: the I/O thread (this one) and the solver's run
// SCHED_FIFO, memory locked so that a page fault does not stall a reply. What
// the process may not do is one warning, and it runs on as it is.
void Service::realtime_priority() {
  const int prio = cfg_.realtime_priority;
  std::string failed;
  if (::mlockall(MCL_CURRENT | MCL_FUTURE) != 0)
    failed += fmt::format("mlockall: {} (needs CAP_IPC_LOCK or LimitMEMLOCK=infinity); ", std::strerror(errno));
  sched_param p{};
  p.sched_priority = prio;
  if (const int e = pthread_setschedparam(pthread_self(), SCHED_FIFO, &p); e != 0)
    failed += fmt::format("SCHED_FIFO for the I/O thread: {}; ", std::strerror(e));
  if (const std::string e = worker_.set_realtime_priority(prio); !e.empty())
    failed += fmt::format("SCHED_FIFO for the solver thread: {}; ", e);
  if (failed.empty())
    spdlog::info("process: realtime priority {} (SCHED_FIFO, I/O and solver threads), memory locked", prio);
  else
    spdlog::warn("process.realtime_priority {}: {}running on without it (needs CAP_SYS_NICE or LimitRTPRIO={})", prio,
                 failed, prio);
}

// A failed write does not undo the stop or the task (they act now); it is
// logged and reported by state until a write succeeds.
void Service::save_state() {
  if (cfg_.state_file.empty()) return;
  try {
    nmpc::save_state(cfg_.state_file, operator_stop_, api_task_ ? task_to_json(task_) : json(nullptr),
                     task_to_json(cfg_.task));
    state_error_.clear();
  } catch (const std::exception& e) {
    state_error_ = e.what();
    spdlog::error("{}: an operator stop or task set now would not survive a restart", state_error_);
  }
}

void Service::start() {
  spdlog::info("nmpcd {} starting: config {}, Ipopt {}, robot bridge {}:{}, control API {}:{}, telemetry {}",
               NMPCD_VERSION, cfg_.file, ipopt_version(), cfg_.robot.host, cfg_.robot.port,
               cfg_.control.host, control_.port(), cfg_.telemetry_csv.empty() ? "off" : cfg_.telemetry_csv);
  spdlog::info("task: {}; {} obstacle(s); N = {}, dt = {} s; {}", reference_->describe(), world_->obstacles.size(),
               cfg_.steps, cfg_.dt_s,
               lockstep_ ? std::string("LOCKSTEP clock: no reply deadline, no solve budget (simulation only)")
                         : fmt::format("reply deadline {} s, solve budget {} s", cfg_.robot.reply_deadline_s,
                                       cfg_.budget_s));
  if (viewer_)
    spdlog::info("viewer: the live view at http://{}:{}/{}", cfg_.viewer.host, viewer_->port(),
                 cfg_.control.token.empty() ? "" : "?token=<control.token>");
  if (cfg_.realtime_priority > 0) realtime_priority();
  signals_.async_wait([this](boost::system::error_code ec, int sig) {
    if (!ec) shutdown(sig);
  });
  wait_for_hup();
  link_.start();
}

void Service::wait_for_hup() {
  hup_.async_wait([this](boost::system::error_code ec, int) {
    if (ec) return;
    reload();
    wait_for_hup();
  });
}

// SIGHUP: read the config file again. A file that does not load is logged and
// ignored. What cannot change without a restart (the endpoints, the clock, the
// watchdog, the telemetry file) keeps its running value, logged. Task and
// obstacles: the file's take effect only where they changed in the file (a task
// or obstacle set given over the control API survives a reload that did not
// touch them). The new controller is built on the worker thread and takes over
// between two ticks; the robot link stays up.
void Service::reload() {
  Reload r;
  try {
    r.c = config::load_file(cfg_.file);
  } catch (const std::exception& e) {
    reload_error_ = e.what();
    spdlog::error("reload: {}; the running config stays", reload_error_);
    return;
  }
  keep_restart_values(r.c);
  r.task_changed = task_to_json(r.c.task) != task_to_json(cfg_.task);
  r.obstacles_changed =
      obstacles_to_json(make_obstacles(r.c.obstacles)) != obstacles_to_json(make_obstacles(cfg_.obstacles));
  try {
    r.reference = r.task_changed ? make_reference(r.c.task) : reference_;
    r.settings = mpc_settings(r.c);
  } catch (const std::exception& e) {
    reload_error_ = e.what();
    spdlog::error("reload: {}; the running config stays", reload_error_);
    return;
  }
  // A changed set is a new world (a generation of its own); stamped like a set_obstacles.
  r.base = world_;
  r.world = world_;
  r.task_sets = task_sets_;
  r.obstacle_sets = obstacle_sets_;
  if (r.obstacles_changed) {
    World w{new_generation(), make_obstacles(r.c.obstacles)};
    for (std::size_t i = 0; i < w.obstacles.size(); ++i)  // a config's t is controller time
      w.obstacles[i].t = r.c.obstacles[i].has_t ? r.c.obstacles[i].t : link_state_.ctrl_t;
    r.world = std::make_shared<const World>(std::move(w));
  }
  spdlog::info("reload: {} read{}; the controller takes it over between two solves", cfg_.file,
               r.obstacles_changed ? fmt::format(" (its obstacles: world {})", r.world->generation) : "");
  worker_.reconfigure(r.settings, r.reference, r.world, !r.task_changed, [this, r](const std::string& error) {
    if (!error.empty()) {
      reload_error_ = error;
      spdlog::error("reload: the controller refused the new config: {}; the running one stays", error);
      return;
    }
    apply_reload(r);
  });
}

// What takes a restart keeps its running value in c, with a warning for each
// key the file changed.
void Service::keep_restart_values(config::Config& c) const {
  auto keep = [](auto& field, const auto& running, const char* key) {
    if (field == running) return;
    spdlog::warn("reload: {} changed in the file: it takes a restart; running with the old value", key);
    field = running;
  };
  keep(c.robot.host, cfg_.robot.host, "robot.host");
  keep(c.robot.port, cfg_.robot.port, "robot.port");
  keep(c.robot.clock, cfg_.robot.clock, "robot.clock");
  keep(c.robot.status_timeout_s, cfg_.robot.status_timeout_s, "robot.status_timeout_s");
  keep(c.control.host, cfg_.control.host, "control.host");
  keep(c.control.port, cfg_.control.port, "control.port");
  keep(c.viewer.host, cfg_.viewer.host, "viewer.host");
  keep(c.viewer.port, cfg_.viewer.port, "viewer.port");
  keep(c.telemetry_csv, cfg_.telemetry_csv, "telemetry.csv");
  keep(c.telemetry_max_bytes, cfg_.telemetry_max_bytes, "telemetry.max_bytes");
  keep(c.telemetry_mcap, cfg_.telemetry_mcap, "telemetry.mcap");
  keep(c.state_file, cfg_.state_file, "state_file");
  keep(c.realtime_priority, cfg_.realtime_priority, "process.realtime_priority");
  keep(c.perception, cfg_.perception, "perception");
}

// On the I/O thread, once the worker runs the new controller.
// A robot commanded within the bounds does not report twice their magnitude
// and more (a STATUS that does is refused as corrupt: its v would start the
// check's prediction and the next command's rate limit).
void Service::set_velocity_limits() {
  const auto mag = [](const std::array<double, 2>& b) { return std::max(std::fabs(b[0]), std::fabs(b[1])); };
  link_.set_velocity_limits(2.0 * mag(cfg_.v_mps) + 0.5, 2.0 * mag(cfg_.omega_radps) + 1.0);
}

// A set_task or set_obstacles that came between the SIGHUP and now is newer
// than the file: it stays (the worker applies it after the new controller
// took over, so the controller has it too).
void Service::apply_reload(const Reload& r) {
  const bool take_task = r.task_changed && task_sets_ == r.task_sets;
  const bool api_obstacles = obstacle_sets_ != r.obstacle_sets;
  cfg_ = r.c;
  if (take_task) {
    task_ = r.c.task;
    api_task_ = false;
    reference_ = r.reference;
  }
  save_state();  // the config's task as it is now
  check_.configure(r.settings);
  drive_fault_.configure(r.settings.drive_fault);
  set_velocity_limits();
  accepted_.reset();  // the old plan was for the old problem
  if (r.obstacles_changed && !api_obstacles) {
    if (world_ == r.base) {
      world_ = r.world;  // the world the new controller was built with
    } else {  // the old set was re-stamped meanwhile (stamp_pending, restamp_after_outage): the file's replaces it
      world_ = std::make_shared<const World>(World{new_generation(), r.world->obstacles});
      worker_.set_world(world_);
    }
    unstamped_ = unstamped(r.c.obstacles);
    told_n_ = world_->obstacles.size();
    if (!seen_.empty()) publish_seen();  // the laser's obstacles stay
  }
  if (take_task) {
    have_task_t0_ = false;
    task_seq_ = link_state_.seq;
  }
  ++reloads_;
  reload_error_.clear();
  const std::string task_text = take_task       ? "from the file: " + reference_->describe()
                                : r.task_changed ? "kept: a set_task during the reload is newer than the file's"
                                                 : "kept";
  spdlog::info("reload: {} applied (task {}, {} obstacle(s){})", cfg_.file, task_text, world_->obstacles.size(),
               r.obstacles_changed && api_obstacles ? ": a set_obstacles during the reload is newer than the file's"
                                                    : "");
  for (const std::string& w : config::config_warnings(cfg_)) spdlog::warn("{}", w);
  warn_if_goal_blocked();
}

void Service::shutdown(int sig) {
  spdlog::info("nmpcd: signal {} received: stopping the robot and exiting", sig);
  link_.shutdown("shutdown");  // on the wire first, whatever the solver is doing
  control_.stop();
  if (viewer_) viewer_->stop();
  deadline_timer_.cancel();
  worker_.stop();  // the running solve ends at its next iteration
  io_.stop();
}

// Robot time plus an offset. On a new connection the controller clock goes on
// one period after where it stopped, whatever the robot's clock says (a
// restarted bridge starts again near 0): the reference does not jump and a
// time-varying task keeps its phase; the outage itself is not counted.
double Service::controller_time(const protocol::Status& s) {
  const Clock::time_point arrival = Clock::now();
  if (link_.connections() != link_state_.clock_connection) {
    link_state_.clock_connection = link_.connections();
    const double offset = link_state_.have_ctrl_t ? link_state_.ctrl_t + cfg_.dt_s - s.t : 0.0;
    if (link_state_.have_ctrl_t) {
      spdlog::info("robot link: new connection, robot time {}: controller time continues at {:.3f} s", s.t_text,
                   s.t + offset);
      // The controller clock skipped the outage; the obstacles did not.
      if (!lockstep_) restamp_after_outage(std::chrono::duration<double>(arrival - link_state_.arrival).count() - cfg_.dt_s);
    }
    link_state_.clock_offset = offset;
    link_state_.period_s = 0.0;  // unknown until the second STATUS of this connection
  } else if (const double step = s.t + link_state_.clock_offset - link_state_.ctrl_t,
             wall = std::chrono::duration<double>(arrival - link_state_.arrival).count();
             step <= 0.0 || (!lockstep_ && step > wall + RobotLink::kMaxClockLead_s)) {
    // The link went on from a robot t before the newest, or (real time) one
    // further ahead than the wall clock went: the robot's clock stepped, or
    // the t it had accepted was corrupt. The controller clock never runs back
    // and never jumps: it goes on by the wall time since the previous STATUS
    // (one period in lockstep), so that the moving obstacles, stamped in
    // controller time, are predicted where they are.
    link_state_.clock_offset = link_state_.ctrl_t + (lockstep_ ? cfg_.dt_s : std::max(wall, 1e-3)) - s.t;
    spdlog::info("robot link: robot time {} stepped {} the previous: controller time continues at {:.3f} s", s.t_text,
                 step <= 0.0 ? "before" : "ahead of", s.t + link_state_.clock_offset);
    link_state_.period_s = 0.0;
  } else {
    watch_period(s.t + link_state_.clock_offset - link_state_.ctrl_t);
  }
  link_state_.ctrl_t = s.t + link_state_.clock_offset;
  link_state_.have_ctrl_t = true;
  link_state_.arrival = arrival;
  return link_state_.ctrl_t;
}

// An outage of the link is not counted by the controller clock (it goes on one
// dt after the last STATUS), but a moving obstacle went on moving for all of
// it: its stamp moves back by the time the clock skipped (the wall time of the
// outage less dt), so that it is predicted where it is now. A new world.
void Service::restamp_after_outage(double skipped_s) {
  const auto& obs = world_->obstacles;
  // Moving ones went on; a bounded one's reach grew all the while (a standing
  // person may have walked anywhere within it); a set stamped at its arrival
  // during the outage was stamped on the wall clock, ahead of where the
  // controller clock now goes on.
  if (!(skipped_s > 0.0) ||
      std::none_of(obs.begin(), obs.end(), [](const Obstacle& o) { return o.moving() || o.bounded(); }))
    return;
  World w{new_generation(), obs};
  for (Obstacle& o : w.obstacles) o.t -= skipped_s;
  world_ = std::make_shared<const World>(std::move(w));
  worker_.set_world(world_);
  spdlog::info("robot link: moving obstacles advanced by the {:.3f} s the controller clock skipped (world {})",
               skipped_s, world_->generation);
}

// The bridge should send a STATUS every dt; say so once when it does not.
void Service::watch_period(double period_s) {
  link_state_.period_s = period_s;
  const bool off = period_s < 0.5 * cfg_.dt_s || period_s > 1.5 * cfg_.dt_s;
  if (off && !link_state_.period_off)
    spdlog::warn("robot link: STATUS period {:.3f} s is outside [0.5, 1.5] x dt = {} s (until it is back)", period_s,
                 cfg_.dt_s);
  else if (!off && link_state_.period_off)
    spdlog::info("robot link: STATUS period back to {:.3f} s", period_s);
  link_state_.period_off = off;
}

void Service::on_status(const protocol::Status& s) {
  link_state_.status = s;
  const bool new_connection = link_.connections() != link_state_.clock_connection;
  const double t = controller_time(s);
  if (new_connection) {
    // The robot may have stopped or been moved: nothing sent before is in
    // flight, and no plan made before the link dropped is ever replayed
    // (the controller clock goes on one dt, so it would look one interval old).
    check_.reset();
    accepted_.reset();
    drive_fault_.restart();
    link_state_.connection_t0 = t;
  }
  stamp_pending(t);
  // Before reconcile: the record still holds every command that acted since the previous STATUS.
  if (drive_fault_.observe(check_, t, {s.v, s.omega})) {
    ++drive_faults_;
    spdlog::warn("t={}: drive fault: the robot does not move as commanded ({}): braking, until a new task, the "
                 "control API's resume or a checked motion away",
                 s.t_text, drive_fault_.fault().reason);
  }
  // What the robot does beats what was sent (a STOP that acted, a stop nmpcd never heard of).
  const bool off = check_.reconcile({t, {0, 0, 0}, s.v, s.omega});
  if (off && !link_state_.drive_off)
    spdlog::info("robot link: t={}: the robot reports v={:.3f} omega={:.3f}, not what was sent: the next commands "
                 "start from what it does (until it follows them again)", s.t_text, s.v, s.omega);
  link_state_.drive_off = off || (link_state_.drive_off && check_.in_flight().last() == nullptr);
  // Answered on arrival (above); kept for a STATUS handed over without one.
  if (link_state_.outstanding) answer(protocol::format_skip(link_state_.outstanding->status.t_text), nullptr);
  Outstanding o;
  o.seq = ++link_state_.seq;
  o.connection = link_.connections();
  o.status = s;
  o.t_s = t;
  o.pose[0] = s.x;
  o.pose[1] = s.y;
  o.pose[2] = wrap_angle(s.theta);
  link_state_.outstanding = o;
  link_.awaiting_reply();
  if (operator_stop_) {
    answer(protocol::format_stop("operator", s.t_text), &kBraking);
    if (viewer_) viewer_->publish(make_frame(o, TickResult{}, "operator_stop", ""));  // no tick: the view goes on
    return;
  }
  if (scan_stale(t)) {
    answer(protocol::format_stop("laser", s.t_text), &kBraking);
    return;
  }
  SolveWorker::Job job;
  job.seq = o.seq;
  job.input.t_s = t;
  std::copy(o.pose, o.pose + 3, job.input.pose);
  job.input.v = s.v;
  job.input.omega = s.omega;
  job.input.reset = new_connection;
  job.unsent_t_s = link_state_.unsent_t;  // the controller learns it before this tick
  link_state_.unsent_t = std::numeric_limits<double>::quiet_NaN();
  // The one record of what went out, as the check of this STATUS's reply will read it.
  job.input.in_flight = std::make_shared<const InFlight>(check_.in_flight());
  if (!lockstep_) {
    job.deadline = Clock::now() + seconds(cfg_.robot.reply_deadline_s);
    deadline_timer_.expires_at(job.deadline);
    deadline_timer_.async_wait([this, seq = o.seq](boost::system::error_code ec) {
      if (!ec) on_deadline(seq);
    });
  }
  worker_.submit(job);
}

// Sends the answer to the outstanding STATUS, on the connection it came on.
// After a STOP or the brake the drive brakes by itself: the next command ramps from the measured velocities.
bool Service::can_answer() const {
  return link_state_.outstanding && link_state_.outstanding->connection == link_.connections() && link_.connected();
}

bool Service::answer(const std::string& line, const Command* acting, bool own_plan, bool brakes) {
  const bool sent = can_answer();
  if (sent) {
    link_.reply(line);
    record_sent(line, link_state_.outstanding->t_s, acting, brakes);
  }
  // Anything but the controller's own plan for this STATUS (a SKIP, a STOP, a
  // refusal, a deadline replay): its solve's command did not go out.
  if (link_state_.outstanding && !(sent && own_plan)) link_state_.unsent_t = link_state_.outstanding->t_s;
  link_state_.outstanding.reset();
  deadline_timer_.cancel();
  return sent;
}

void Service::record_sent(const std::string& line, double t_s, const Command* acting, bool brakes) {
  if (!line.empty()) link_state_.sent_line = line.substr(0, line.size() - 1);
  // It acts as much later as it went out after its STATUS arrived; a STOP and
  // the brake are the drive's own brake.
  if (acting) check_.record_sent(t_s, *acting, since_arrival(), brakes || line.rfind("STOP", 0) == 0);
}

// Wall time since the newest STATUS arrived (0 in lockstep): how much later
// than a prompt reply a line sent now acts.
double Service::since_arrival() const {
  if (lockstep_ || !link_state_.have_ctrl_t) return 0.0;
  return std::max(0.0, std::chrono::duration<double>(Clock::now() - link_state_.arrival).count());
}

void Service::answer_cmd(const Outstanding& o, const Proposal& p, TickResult r) {
  Measured m{o.t_s, {o.pose[0], o.pose[1], o.pose[2]}, o.status.v, o.status.omega};
  m.late_s = since_arrival();  // a deadline reply acts that much later than a prompt one
  Outgoing out = check_.decide(p, accepted_ ? *accepted_ : Plan{}, m, *world_);
  if (drive_fault_.react(check_, out))
    spdlog::info("t={}: drive fault cleared: a checked motion away from it (v={:.3f} omega={:.3f})", o.status.t_text,
                 out.command.v, out.command.omega);
  r.drive_fault = drive_fault_.active();
  r.command = out.command;
  if (out.what == Outgoing::What::Replay) r.status = TickStatus::Fallback;
  if (out.what == Outgoing::What::Brake && r.status != TickStatus::Holding) r.status = TickStatus::Braking;
  if (*out.reason) r.brake_reason = out.reason;
  // The connection it came on is gone: nothing goes out, and nothing is counted as sent.
  const bool sent = can_answer();
  ticks_ += sent;
  if (sent && std::string(out.sent) == kSentYield) ++yields_;
  if (sent && p.late) ++late_replies_;
  if (sent && r.status == TickStatus::Fallback) ++fallbacks_;
  if (sent && r.status == TickStatus::Braking && out.what != Outgoing::What::Yield) ++brakes_;  // a yield is not a brake
  if (out.refused) {
    refused_ += sent;
    spdlog::debug("t={}: {} (world {} vs {}): {}; sent {} v={:.3f} omega={:.3f}", o.status.t_text, out.sent,
                  p.world_generation, world_->generation, out.reason,
                  out.what == Outgoing::What::Replay ? "the replay" : "the brake", r.command.v, r.command.omega);
  }
  if (out.what == Outgoing::What::Plan && held_plan_ && p.plan == held_plan_.get()) {
    auto accepted = std::make_shared<Plan>(*held_plan_);  // the check says how far it may be replayed
    accepted->certified_intervals = out.certified;
    accepted_ = std::move(accepted);
  }
  answer(protocol::format_cmd(o.status.t_text, r.command.v, r.command.omega), &r.command,
         p.kind == Proposal::Kind::Plan && out.what == Outgoing::What::Plan, out.drive_brakes);
  log_transitions(o.status.t_text, r, p.late);
  const double measured[6] = {o.status.t, o.status.x, o.status.y, o.status.theta, o.status.v, o.status.omega};
  const char* what = sent ? out.sent : kNotSent;
  if (!telemetry_ && !viewer_) return;
  std::string line = Telemetry::format_row(measured, r, what);
  FramePtr frame = (telemetry_ && telemetry_->recording()) || viewer_ ? make_frame(o, r, what, line) : nullptr;
  if (viewer_) viewer_->publish(frame);
  if (telemetry_) telemetry_->write(std::move(line), std::move(frame));
}

// The task as drawn: its goal, its path's points, its circle, or a
// trajectory sampled over two minutes of task time. Made again only when the
// reference changes.
std::shared_ptr<const std::vector<std::array<double, 2>>> Service::task_line() {
  if (task_line_ && task_line_for_ == reference_) return task_line_;
  auto pts = std::make_shared<std::vector<std::array<double, 2>>>();
  using T = config::TaskConfig::Type;
  if (task_.type == T::Point) {
    pts->push_back({task_.goal[0], task_.goal[1]});
  } else if (task_.type == T::Path) {
    for (const auto& p : task_.points) pts->push_back(p);
    if (task_.closed && !pts->empty()) pts->push_back(pts->front());
  } else if (task_.type == T::Circle) {
    for (int k = 0; k <= 72; ++k)
      pts->push_back({task_.center[0] + task_.radius_m * std::cos(k * kPi / 36), task_.center[1] + task_.radius_m * std::sin(k * kPi / 36)});
  } else {
    for (int k = 0; k <= 240; ++k) {
      const RefPoint p = reference_->at(0.5 * k);
      pts->push_back({p.x, p.y});
    }
  }
  task_line_ = std::move(pts);
  task_line_for_ = reference_;
  return task_line_;
}

FramePtr Service::make_frame(const Outstanding& o, const TickResult& r, const char* sent, const std::string& line) {
  auto f = std::make_shared<TickFrame>();
  f->tick = ticks_;
  f->t_s = o.t_s;
  const double m[6] = {o.status.t, o.pose[0], o.pose[1], o.pose[2], o.status.v, o.status.omega};
  std::copy(m, m + 6, f->measured);
  f->r = r;
  f->sent = sent;
  f->csv_line = line;
  if (accepted_) {
    f->plan = accepted_->x;
    f->plan_t_s = accepted_->t_s;
  }
  f->world = world_;
  f->task_line = task_line();
  using T = config::TaskConfig::Type;
  f->task_type = task_.type == T::Point ? "point" : task_.type == T::Circle ? "circle" : task_.type == T::Path ? "path" : "trajectory";
  f->horizon_s = cfg_.steps * cfg_.dt_s;
  f->operator_stop = operator_stop_;
  return f;
}

void Service::on_solved(long seq, const TickResult& r, std::shared_ptr<const Plan> plan) {
  last_tick_ = r;
  have_tick_ = true;
  if (seq > task_seq_) {  // a tick of the current task
    task_t0_ = r.t_s - r.task_time_s;
    have_task_t0_ = true;
  }
  // A plan made on this connection for the current task may be replayed.
  const bool replayable = plan && seq > task_seq_ && plan->t_s >= link_state_.connection_t0 - 1e-9;
  if (!link_state_.outstanding || link_state_.outstanding->seq != seq) {  // answered at its deadline: the result seeds the next tick
    if (replayable) accepted_ = plan;  // (a replay of it is checked against the newest world)
    return;
  }
  const Outstanding o = *link_state_.outstanding;
  Proposal p;
  p.world_generation = r.world_generation;
  if (plan) {
    p.kind = Proposal::Kind::Plan;
    p.plan = plan.get();
    if (replayable) held_plan_ = plan;  // accepted_ becomes it if it passes
  } else if (r.status == TickStatus::Fallback) {
    p.kind = Proposal::Kind::Replay;
  } else {
    p.kind = Proposal::Kind::Brake;
  }
  answer_cmd(o, p, r);
  held_plan_.reset();
}

// The solve is not done and the reply is due: the replay of the last accepted
// plan, through the same check as every command.
void Service::on_deadline(long seq) {
  if (!link_state_.outstanding || link_state_.outstanding->seq != seq) return;
  const Outstanding o = *link_state_.outstanding;
  TickResult r;
  r.t_s = o.t_s;
  describe_tick(*reference_, have_task_t0_ ? o.t_s - task_t0_ : 0.0, o.pose, world_->obstacles, r);
  r.late = true;
  r.world_generation = world_->generation;
  Proposal p;
  p.kind = Proposal::Kind::Replay;
  p.late = true;
  p.world_generation = world_->generation;
  answer_cmd(o, p, r);
}

// One log line when the controller degrades, misses its deadline or the robot
// enters an obstacle, and one when it recovers, not one per tick.
void Service::log_transitions(const std::string& t_text, const TickResult& r, bool late) {
  if (late && !late_)
    spdlog::warn("t={}: reply deadline ({} s) came before the solve: {} v={:.3f} omega={:.3f}{}{} (until on time again)",
                 t_text, cfg_.robot.reply_deadline_s, r.status == TickStatus::Fallback ? "replayed the plan" : "braking",
                 r.command.v, r.command.omega, *r.brake_reason ? ": " : "", r.brake_reason);
  else if (!late && late_)
    spdlog::info("t={}: replies on time again", t_text);
  late_ = late;
  // (A drive fault's brake is said by its own line, on_status.)
  const bool degraded = !late && !r.drive_fault && (r.status == TickStatus::Fallback || r.status == TickStatus::Braking);
  if (degraded && !degraded_)
    spdlog::warn("t={}: solve {} ({}): {} command v={:.3f} omega={:.3f}{}{}, until a solve succeeds", t_text,
                 to_string(r.solve.status), r.solve.iterations,
                 r.status == TickStatus::Fallback ? "fallback to the last plan" : "braking", r.command.v,
                 r.command.omega, *r.brake_reason ? ": " : "", r.brake_reason);
  else if (!degraded && degraded_ && !late)
    spdlog::info("t={}: solving again ({})", t_text, to_string(r.solve.status));
  if (!late) degraded_ = degraded;
  const bool inside = r.min_clearance_m < 0.0;
  if (inside && !inside_obstacle_)
    spdlog::warn("t={}: robot at ({:.3f}, {:.3f}) is inside an obstacle (clearance {:.3f} m)", t_text,
                 link_state_.status.x, link_state_.status.y, r.min_clearance_m);
  else if (!inside && inside_obstacle_)
    spdlog::info("t={}: robot is clear of all obstacles again", t_text);
  inside_obstacle_ = inside;
  // The controller's stall signal (a late reply carries no tick of its own).
  if (!late && r.stalled && !stalled_)
    spdlog::warn("t={}: stalled: at ({:.3f}, {:.3f}) for {:.1f} s without progress toward the task (error {:.3f} m); "
                 "commanding v={:.3f} omega={:.3f}",
                 t_text, link_state_.status.x, link_state_.status.y, r.stalled_s, std::hypot(r.error[0], r.error[1]),
                 r.command.v, r.command.omega);
  else if (!late && !r.stalled && stalled_)
    spdlog::info("t={}: no longer stalled", t_text);
  if (!late) stalled_ = r.stalled;
}

// A point goal inside an obstacle cannot be reached: the robot will stop at
// the obstacle's edge. Said when the task or the obstacles are set, and only
// when the verdict changes: the goal became blocked, is blocked by another
// obstacle (another track id; without ids, one whose centre is not inside the
// old disc: a sensor's jitter is the same obstacle), or is clear again.
void Service::warn_if_goal_blocked() {
  std::vector<Obstacle> blocking;
  if (task_.type == config::TaskConfig::Type::Point)
    for (const Obstacle& o : world_->obstacles)
      if (std::hypot(task_.goal[0] - o.x, task_.goal[1] - o.y) < o.r) blocking.push_back(o);
  const auto same = [](const Obstacle& a, const Obstacle& b) {
    if (a.id >= 0 || b.id >= 0) return a.id == b.id;
    return std::hypot(b.x - a.x, b.y - a.y) < a.r;
  };
  const bool goal_moved = blocked_goal_[0] != task_.goal[0] || blocked_goal_[1] != task_.goal[1];
  const bool changed = blocking.size() != blocking_.size() || (!blocking.empty() && goal_moved) ||
                       !std::equal(blocking.begin(), blocking.end(), blocking_.begin(), same);
  if (!changed) return;
  if (blocking.empty())
    spdlog::info("goal ({:.3f}, {:.3f}) is no longer inside an obstacle", blocked_goal_[0], blocked_goal_[1]);
  for (const Obstacle& o : blocking)
    spdlog::warn("goal ({:.3f}, {:.3f}) lies inside the obstacle at ({:.3f}, {:.3f}) r {:.3f}{}: "
                 "the robot will stop short of it (said again only when this changes)",
                 task_.goal[0], task_.goal[1], o.x, o.y, o.r, o.id >= 0 ? fmt::format(" (id {})", o.id) : "");
  blocking_ = std::move(blocking);
  blocked_goal_ = {task_.goal[0], task_.goal[1]};
}

json Service::state() const {
  json j = {{"ok", true},
            {"connected", link_.connected()},
            {"connections", link_.connections()},
            {"clock", cfg_.robot.clock},
            {"reply_deadline_s", lockstep_ ? json(nullptr) : json(cfg_.robot.reply_deadline_s)},
            {"operator_stop", operator_stop_},
            {"state_file", cfg_.state_file.empty() ? json(nullptr) : json(cfg_.state_file)},
            {"state_file_error", state_error_.empty() ? json(nullptr) : json(state_error_)},
            {"drive_model_warning", config::drive_model_warning(cfg_).empty() ? json(nullptr)
                                                                              : json(config::drive_model_warning(cfg_))},
            {"config_warnings", config::config_warnings(cfg_)},  // every warning of the running config
            {"task", task_to_json(task_)},
            {"obstacles", obstacles_to_json(world_->obstacles)},
            {"world_generation", world_->generation},
            {"refused", refused_},
            {"last_sent", link_state_.sent_line},
            {"ticks", ticks_},
            {"fallbacks", fallbacks_},
            {"brakes", brakes_},
            {"yields", yields_},
            {"late_replies", late_replies_},
            {"drive_faults", drive_faults_},
            // How close the drive came to a fault: the largest shortfalls (m/s, rad/s), the longest over the threshold (s).
            {"drive_shortfall_peak", {drive_fault_.peak_shortfall(0), drive_fault_.peak_shortfall(1)}},
            {"drive_short_longest_s", drive_fault_.longest_short_s()},
            {"solving", worker_.busy()},
            {"controller_t", link_state_.ctrl_t},
            {"status_period_s", link_state_.period_s > 0.0 ? json(link_state_.period_s) : json(nullptr)},
            {"status_period_ok", !link_state_.period_off},
            {"reloads", reloads_},
            {"reload_error", reload_error_.empty() ? json(nullptr) : json(reload_error_)}};
  // The live view: its clients, and the frames they were sent or dropped (a client that reads too slowly).
  j["viewer"] = viewer_ ? json{{"port", viewer_->port()}, {"clients", viewer_->clients()},
                               {"frames", viewer_->frames()}, {"dropped_frames", viewer_->dropped()}}
                        : json(nullptr);
  j["telemetry_dropped"] = telemetry_ ? json(telemetry_->dropped()) : json(nullptr);
  if (perception_)
    j["perception"] = {{"scans", scans_},
                       {"scans_dropped", scans_dropped_},
                       {"scans_refused", link_.scans_refused()},
                       {"last_scan_error", link_.last_scan_error().empty() ? json(nullptr) : json(link_.last_scan_error())},
                       {"scan_stale", scan_stale_},
                       {"seen", seen_.size()},
                       {"told", told_n_},
                       {"tracks", perception_->tracker().tracks().size()},
                       {"ms_last", perception_ms_last_},
                       {"ms_max", perception_ms_max_}};
  const protocol::Status& s = link_state_.status;
  j["pose"] = {{"t", s.t}, {"x", s.x}, {"y", s.y}, {"theta", s.theta}, {"v", s.v}, {"omega", s.omega}};
  if (have_tick_) {
    // The fields below describe the last tick the controller ran, at tick_t:
    // during an operator stop (or a gap in the link) none runs, so they keep
    // their values while controller_t moves on; last_sent is what went out.
    j["tick_t"] = last_tick_.t_s;
    j["command"] = {{"v", last_tick_.command.v}, {"omega", last_tick_.command.omega}};
    j["status"] = to_string(last_tick_.status);
    j["solver_status"] = to_string(last_tick_.solve.status);
    j["iterations"] = last_tick_.solve.iterations;
    j["continued_ticks"] = last_tick_.continued_ticks;  // ticks this cut-short solve has been carried
    j["cold_start"] = last_tick_.cold;
    j["stalled"] = last_tick_.stalled;  // at rest without progress for solver.stall_window_s
    j["stalled_s"] = last_tick_.stalled_s;
    j["solve_ms"] = 1e3 * last_tick_.solve.time_s;
    j["task_time_s"] = last_tick_.task_time_s;
    j["error"] = {last_tick_.error[0], last_tick_.error[1], last_tick_.error[2]};
    j["min_clearance_m"] = std::isfinite(last_tick_.min_clearance_m) ? json(last_tick_.min_clearance_m) : json(nullptr);
    if (std::isfinite(last_tick_.progress_s))  // path following
      j["path"] = {{"progress_s", last_tick_.progress_s}, {"progress_fraction", last_tick_.progress_fraction},
                   {"contouring_m", last_tick_.contouring_m}, {"lag_m", last_tick_.lag_m}};
  }
  json plan = json::array();
  const Plan p = worker_.plan();
  for (std::size_t k = 0; k < p.x.size(); ++k) {
    json row = {p.x[k][0], p.x[k][1], p.x[k][2]};
    if (k < p.u.size()) {
      row.push_back(p.u[k].v);
      row.push_back(p.u[k].omega);
    }
    plan.push_back(row);
  }
  j["plan"] = plan;
  j["plan_t"] = p.t_s;
  j["drive_fault"] = nullptr;
  if (drive_fault_.active()) {
    const DriveFault::Fault& f = drive_fault_.fault();
    j["drive_fault"] = {{"reason", f.reason},
                        {"since", f.since_s},  // controller time (as controller_t) of the STATUS it was raised at
                        {"commanded", {{"v", f.expected[0]}, {"omega", f.expected[1]}}},
                        {"measured", {{"v", f.measured[0]}, {"omega", f.measured[1]}}},
                        {"blocked", {f.blocked[0], f.blocked[1]}}};
  }
  return j;
}

void Service::clear_drive_fault(const char* why) {
  if (drive_fault_.active()) spdlog::info("drive fault cleared by {}", why);
  drive_fault_.clear();
}

// At once, whatever the solver is doing: the outstanding STATUS (if any) is
// answered STOP operator <its t>, otherwise the STOP goes out unasked, without
// a t, so that the bridge does not take it for the answer to its next STATUS.
void Service::operator_stop() {
  operator_stop_ = true;
  spdlog::info("control: operator stop");
  if (link_state_.outstanding) {
    answer(protocol::format_stop("operator", link_state_.outstanding->status.t_text), &kBraking);
  } else if (link_.connected()) {
    const std::string stop = protocol::format_stop("operator");
    link_.send(stop);
    record_sent(stop, link_state_.ctrl_t, &kBraking);
  }
  save_state();  // after the STOP went out: the robot brakes first, the disk follows
}

// A stamp says when the sensor saw the obstacle, in robot time: it must lie
// between the newest STATUS and one horizon before it (a later one is from
// the future, an older one predicted too far to mean anything).
std::string Service::refuse_stamps(const std::vector<config::ObstacleConfig>& obs) const {
  const double horizon = cfg_.steps * cfg_.dt_s;
  for (std::size_t i = 0; i < obs.size(); ++i) {
    if (!obs[i].has_t) continue;
    const std::string key = "obstacles[" + std::to_string(i) + "].t";
    const std::string value = fmt::format("{}", obs[i].t);
    if (!link_state_.have_ctrl_t)
      return key + ": " + value + " is not allowed: no STATUS yet, so no robot time to relate it to (leave t out)";
    const double newest = link_state_.status.t;
    if (obs[i].t > newest + 1e-9)
      return fmt::format("{}: {} is not allowed: later than the newest STATUS (robot time {})", key, value,
                         link_state_.status.t_text);
    if (obs[i].t < newest - horizon - 1e-9)
      return fmt::format("{}: {} is not allowed: older than the horizon ({} s before the newest STATUS at {})", key,
                         value, horizon, link_state_.status.t_text);
  }
  return "";
}

// A new World (new_generation) for an accepted set: stamps in controller time
// (robot time plus the clock offset of the current connection). An obstacle
// without a stamp is taken to have been seen when the set arrived: the newest
// STATUS's controller time plus the wall time since it arrived (0 in
// lockstep). Stamped at the newest STATUS instead, a set that arrives well
// after it (a gap, an outage) was predicted ahead of where it is; stamped at
// the next STATUS, up to a period behind. Before any STATUS the first one
// stamps it.
void Service::publish_world(const std::vector<config::ObstacleConfig>& obs) {
  World w{new_generation(), make_obstacles(obs)};
  const double now = link_state_.ctrl_t + since_arrival();
  for (std::size_t i = 0; i < obs.size(); ++i) w.obstacles[i].t = obs[i].has_t ? obs[i].t + link_state_.clock_offset : now;
  unstamped_ = link_state_.have_ctrl_t ? std::vector<char>{} : unstamped(obs);
  told_n_ = w.obstacles.size();
  w.obstacles.insert(w.obstacles.end(), seen_.begin(), seen_.end());  // the laser's obstacles stay
  world_ = std::make_shared<const World>(std::move(w));
  worker_.set_world(world_);
}

// A scan: perception on it, then the world is its told part and the scan's
// obstacles. Its t is robot time, related to the controller clock by the
// current connection's offset, so a scan before the connection's first STATUS
// is dropped; so is one older than a horizon before the newest STATUS (its
// obstacles would mean nothing by now) and one out of order.
void Service::on_scan(const protocol::Scan& s) {
  if (!link_state_.have_ctrl_t || link_.connections() != link_state_.clock_connection ||
      s.t < link_state_.status.t - cfg_.steps * cfg_.dt_s || s.t > link_state_.status.t + RobotLink::kMaxClockLead_s) {
    if (scans_dropped_++ == 0)
      spdlog::warn("perception: scan t {} dropped: {} (said once)", s.t,
                   !link_state_.have_ctrl_t || link_.connections() != link_state_.clock_connection
                       ? "no STATUS on this connection yet"
                       : "more than a horizon before or 1 s after the newest STATUS");
    return;
  }
  if (scan_connection_ != link_.connections()) {  // tracks of another connection (its clock) are not continued
    perception_->reset();
    scan_connection_ = link_.connections();
  }
  perception::Scan p{s.t, s.x, s.y, s.theta, s.lx, s.ly, s.ltheta, s.a0, s.da, s.ranges};
  const auto start = Clock::now();
  if (!perception_->update(p)) {
    ++scans_dropped_;
    return;
  }
  std::vector<Obstacle> seen = perception_->obstacles(link_state_.clock_offset, kSeenIdBase);
  perception_ms_last_ = std::chrono::duration<double, std::milli>(Clock::now() - start).count();
  perception_ms_max_ = std::max(perception_ms_max_, perception_ms_last_);
  seen_.clear();
  for (const Obstacle& o : seen)
    if (why_invalid(o).empty()) seen_.push_back(o);
  ++scans_;
  scan_ctrl_t_ = s.t + link_state_.clock_offset;
  publish_seen();
}

void Service::publish_seen() {
  World w{new_generation(), std::vector<Obstacle>(world_->obstacles.begin(), world_->obstacles.begin() + told_n_)};
  w.obstacles.insert(w.obstacles.end(), seen_.begin(), seen_.end());
  world_ = std::make_shared<const World>(std::move(w));
  worker_.set_world(world_);
}

// With perception on, a robot whose laser went quiet is driving blind among
// the obstacles only the laser sees: no valid scan for scan_timeout_s (since
// the newest one, or since the connection's first STATUS) and it is stopped.
bool Service::scan_stale(double t_s) {
  if (!perception_ || !(cfg_.perception.scan_timeout_s > 0.0)) return false;
  const double since = t_s - std::max(scan_ctrl_t_, link_state_.connection_t0);
  const bool stale = since > cfg_.perception.scan_timeout_s;
  if (stale && !scan_stale_)
    spdlog::warn("perception: no valid scan for {:.2f} s (perception.scan_timeout_s {}): STOP laser until one comes",
                 since, cfg_.perception.scan_timeout_s);
  else if (!stale && scan_stale_)
    spdlog::info("perception: scans again: driving on");
  scan_stale_ = stale;
  return stale;
}

// The first STATUS after a set stamps its obstacles given without t. Only a
// moving one's position depends on it: the world is republished (same
// generation: the same set) only then.
void Service::stamp_pending(double t_s) {
  bool moving = false;
  for (std::size_t i = 0; i < unstamped_.size(); ++i) moving = moving || (unstamped_[i] && world_->obstacles[i].moving());
  if (moving) {
    World w = *world_;
    for (std::size_t i = 0; i < unstamped_.size(); ++i)
      if (unstamped_[i]) w.obstacles[i].t = t_s;
    world_ = std::make_shared<const World>(std::move(w));
    worker_.set_world(world_);
  }
  unstamped_.clear();
}

ControlServer::Reply Service::on_control(const std::string& request) {
  using Kind = config::ControlRequest::Kind;
  json reply = {{"ok", true}};
  bool refused = false;
  try {
    const config::ControlRequest r = config::parse_control_request(request, cfg_.control.token, base_dir_);
    switch (r.kind) {
      case Kind::State: reply = state(); break;
      case Kind::SetTask:
        if (const std::string e = config::task_limits_error(r.task, cfg_); !e.empty()) throw std::invalid_argument(e);
        reference_ = make_reference(r.task);
        worker_.set_task(reference_);
        accepted_.reset();  // a plan for the old task is not replayed for the new one
        task_ = r.task;
        api_task_ = true;
        ++task_sets_;
        save_state();
        have_task_t0_ = false;
        task_seq_ = link_state_.seq;
        spdlog::info("control: new task: {}", reference_->describe());
        clear_drive_fault("a new task");
        warn_if_goal_blocked();
        reply["task"] = task_to_json(task_);
        break;
      case Kind::SetObstacles: {
        // Refused whole: the previous set stays in force.
        const std::string bad = refuse_stamps(r.obstacles);
        if (!bad.empty()) {
          reply = error(bad);
          break;
        }
        publish_world(r.obstacles);
        ++obstacle_sets_;
        spdlog::debug("control: {} obstacle(s) set (world {})", r.obstacles.size(), world_->generation);
        warn_if_goal_blocked();
        reply["obstacles"] = obstacles_to_json(world_->obstacles);
        reply["world_generation"] = world_->generation;
        // The STATUS still waiting for its reply: that reply is the first checked against this set.
        reply["pending_status_t"] = link_state_.outstanding ? json(link_state_.outstanding->status.t_text) : json(nullptr);
        break;
      }
      case Kind::Stop: operator_stop(); break;
      case Kind::Resume:
        operator_stop_ = false;
        save_state();
        spdlog::info("control: resume");
        clear_drive_fault("the operator's resume");
        break;
    }
  } catch (const config::TokenError& e) {
    refused = true;
    reply = error(e.what());
  } catch (const std::exception& e) {
    reply = error(e.what());
  }
  return {reply.dump(), refused};
}

}  // namespace nmpc
