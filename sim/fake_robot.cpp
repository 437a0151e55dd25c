// nmpc-fake-robot: a robot bridge speaking protocol v1 around the simulated
// plant, so nmpcd can run without a robot.
//
//   nmpc-fake-robot --config SCENARIO.json [--host H] [--port P]
//                   [--clock lockstep|realtime] [--plant perfect|mobilesim|lagged]
//                   [--duration S] [--trajectory-csv FILE] [--summary-json FILE]
//                   [--walkers-csv FILE] [--laser on|off]
//
// The clock defaults to the config's robot.clock, which nmpcd reads too.
// lockstep: after HELLO it sends STATUS; every CMD (or STOP) is applied and the
//           plant advances dt of simulated time before the next STATUS.
// realtime: plant time is wall time since start; a STATUS every dt; a command
//           acts from the moment it arrives (so solve latency reaches the
//           plant); without a CMD it keeps the last one, and brakes after 2 s
//           without one (as ARIA's watchdog does).
// The plant outlives connections: a reconnecting nmpcd finds the robot where
// it left it. After --duration of robot time it writes its files and exits 0.
//
// Moving obstacles (sim.obstacles): the fake robot moves them (constant
// velocity; a walker turns by a random angle every turn_every_s, which nobody
// is told) and, as a sensor would, feeds them to nmpcd's control API before
// every STATUS: set_obstacles with the config's obstacles and the moving ones
// at their true positions at the previous STATUS's time (plus sim.feed.noise_m
// of position noise), stamped with that time. The reported min_clearance_m is
// the true one, against every obstacle at its true position.
//
// Walkers (sim.walkers, sim/crowd.hpp): people who turn without telling and
// do not avoid the robot, moved with every fine plant step exactly as the
// lockstep closed loop moves them (the same code and seed). The tracker
// (sim.tracker) sights them at every STATUS time (id, noise, velocity from
// the last two sightings, r = walker r + robot radius) and that sighting goes
// out with the set before the next STATUS, stamped with its STATUS's time.
// --walkers-csv: every walker's true position at every tick; the summary
// counts contacts with a walker's disc (and those begun at > 0.05 m/s).
//
// Blocks (sim.blocks, sim/plant.hpp): discs nobody is told about that stop
// the robot dead when it drives into one (a box, a wall); the summary gives
// the first time one did (first_blocked_t) and the time spent against one.
// The laser (sim.laser, --laser on|off; sim/laser.hpp): when nmpcd asked for
// scans (SUBSCRIBE scan), a SCAN line goes out just before every STATUS, taken
// at that STATUS's time from the true pose, against every disc of the world
// (config obstacles, moving ones, sim.hidden_obstacles, walkers), and reported
// with the measured pose (as a bridge reports its odometry). Hidden obstacles
// are never fed; sim.feed.enabled false feeds nothing (the laser alone sees).
#include <boost/asio.hpp>
#include <spdlog/spdlog.h>

#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <limits>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "config/config.hpp"
#include "app/setup.hpp"
#include "sim/crowd.hpp"
#include "sim/laser.hpp"
#include "sim/score.hpp"
#include "sim/sim_setup.hpp"
#include "protocol/robot_link.hpp"
#include "sim/plant.hpp"

namespace asio = boost::asio;
using asio::ip::tcp;
using namespace nmpc;

namespace {

struct Options {
  std::string config, host, clock, plant, trajectory_csv, summary_json, walkers_csv, laser;
  int port = 0;
  double duration_s = 0.0;
};

class FakeRobot {
 public:
  FakeRobot(asio::io_context& io, const config::Config& cfg, const Options& opt)
      : io_(io),
        cfg_(cfg),
        opt_(opt),
        plant_(sim::plant_settings(cfg.sim), cfg.sim.start[0], cfg.sim.start[1], cfg.sim.start[2]),
        acceptor_(io),
        socket_(io),
        timer_(io),
        dt_(cfg.dt_s),
        ticks_total_(static_cast<long>(std::lround(opt.duration_s / cfg.dt_s))),
        realtime_(opt.clock == "realtime"),
        api_(io),
        rng_(cfg.sim.seed + 7919),
        crowd_(sim::walker_specs(cfg.sim.walkers), cfg.sim.seed),
        tracker_(tracker_settings(cfg)),
        laser_(laser_settings(cfg)),
        laser_on_(opt.laser.empty() ? cfg.sim.laser : opt.laser == "on") {
    for (const auto& o : cfg.sim.obstacles) movers_.push_back({o.x, o.y, 0.0, o.vx, o.vy, o.r, o.turn_every_s});
    walker_inside_.assign(crowd_.size(), false);
    const tcp::endpoint ep(asio::ip::make_address(opt.host), static_cast<unsigned short>(opt.port));
    acceptor_.open(ep.protocol());
    acceptor_.set_option(tcp::acceptor::reuse_address(true));
    acceptor_.bind(ep);
    acceptor_.listen();
    if (!opt.trajectory_csv.empty()) {
      csv_.open(opt.trajectory_csv);
      if (!csv_) throw std::runtime_error(opt.trajectory_csv + ": cannot open for writing");
      csv_ << "t,x,y,theta,v,omega,cmd_v,cmd_omega,answer\n";
    }
    if (!opt.walkers_csv.empty() && crowd_.size() > 0) {
      walkers_csv_.open(opt.walkers_csv);
      if (!walkers_csv_) throw std::runtime_error(opt.walkers_csv + ": cannot open for writing");
      walkers_csv_ << "t,id,x,y,r,heading,speed,visible\n";
    }
    min_clearance_ = clearance(plant_.truth());
    spdlog::info("fake robot: listening on {}:{}, {} clock, plant {}, dt {} s, {} s of robot time",
                 opt.host, acceptor_.local_endpoint().port(), opt.clock, cfg.sim.plant, dt_, opt.duration_s);
    accept();
    if (realtime_) arm_timer();
  }

 private:
  // A moving obstacle of the simulated world: at (x0, y0) at time t0, moving
  // at (vx, vy) since; a walker starts a new segment every turn_every_s.
  struct Mover {
    double x0, y0, t0, vx, vy, r, turn_every_s;
    double x_at(double t) const { return x0 + vx * (t - t0); }
    double y_at(double t) const { return y0 + vy * (t - t0); }
  };

  // The walkers' turns up to time t (never backwards).
  void move_obstacles(double t) {
    std::uniform_real_distribution<double> turn(-M_PI, M_PI);
    for (Mover& m : movers_) {
      while (m.turn_every_s > 0.0 && t >= m.t0 + m.turn_every_s) {
        const double t1 = m.t0 + m.turn_every_s, speed = std::hypot(m.vx, m.vy);
        const double heading = std::atan2(m.vy, m.vx) + turn(rng_);
        m.x0 = m.x_at(t1);
        m.y0 = m.y_at(t1);
        m.t0 = t1;
        m.vx = speed * std::cos(heading);
        m.vy = speed * std::sin(heading);
        ++turns_;
      }
    }
  }

  static sim::LaserSettings laser_settings(const config::Config& cfg) {
    sim::LaserSettings l;
    l.rays = cfg.sim.laser_rays;
    l.fov_deg = cfg.sim.laser_fov_deg;
    l.range_max_m = cfg.sim.laser_range_max_m;
    l.noise_m = cfg.sim.laser_noise_m;
    l.x = cfg.sim.laser_pose[0];
    l.y = cfg.sim.laser_pose[1];
    l.theta = cfg.sim.laser_pose[2];
    l.seed = cfg.sim.seed + 104729;
    return l;
  }

  // The laser's scan at the plant's time (the walkers and movers are there).
  void send_scan() {
    if (!laser_on_ || !scans_wanted_) return;
    const sim::PlantState& truth = plant_.truth();
    const sim::PlantState m = plant_.measured();
    std::vector<sim::LaserDisc> discs;
    for (const auto& o : cfg_.obstacles) discs.push_back({o.x, o.y, o.r});
    for (const auto& o : cfg_.sim.hidden_obstacles) discs.push_back({o.x, o.y, o.r});
    move_obstacles(truth.t);
    for (const Mover& k : movers_) discs.push_back({k.x_at(truth.t), k.y_at(truth.t), k.r});
    crowd_.advance_to(truth.t, truth.x, truth.y);
    for (std::size_t i = 0; i < crowd_.size(); ++i) discs.push_back({crowd_.state(i).x, crowd_.state(i).y, crowd_.spec(i).r});
    const perception::Scan sc = laser_.scan(truth.t, truth.x, truth.y, truth.theta, discs);
    const std::string line = protocol::format_scan(
        {m.t, m.x, m.y, m.theta, sc.lx, sc.ly, sc.ltheta, sc.a0, sc.da, sc.ranges});
    boost::system::error_code ec;
    asio::write(socket_, asio::buffer(line), ec);
    if (!ec) ++scans_sent_;
  }

  static sim::TrackerSettings tracker_settings(const config::Config& cfg) {
    sim::TrackerSettings t;
    t.noise_m = cfg.sim.tracker_noise_m;
    t.robot_radius_m = cfg.sim.robot_radius_m;
    t.first_id = static_cast<long>(cfg.obstacles.size() + cfg.sim.obstacles.size());  // after the others' ids
    t.seed = cfg.sim.seed;
    return t;
  }

  // The true clearance: every obstacle at its true position at s.t (a
  // walker's disc: its radius + the robot's). Walkers move to s.t first.
  double clearance(const sim::PlantState& s) {
    double c = std::numeric_limits<double>::infinity();
    for (const auto& o : cfg_.obstacles) c = std::min(c, std::hypot(s.x - o.x, s.y - o.y) - o.r);
    for (const auto& o : cfg_.sim.hidden_obstacles) c = std::min(c, std::hypot(s.x - o.x, s.y - o.y) - o.r);
    move_obstacles(s.t);
    for (const Mover& m : movers_) c = std::min(c, std::hypot(s.x - m.x_at(s.t), s.y - m.y_at(s.t)) - m.r);
    crowd_.advance_to(s.t, s.x, s.y);
    for (std::size_t i = 0; i < crowd_.size(); ++i) {
      const sim::WalkerState& w = crowd_.state(i);
      const double d = std::hypot(s.x - w.x, s.y - w.y) - crowd_.spec(i).r - cfg_.sim.robot_radius_m;
      c = std::min(c, d);
      if (d < 0.0 && !walker_inside_[i]) {
        ++walker_contacts_;
        if (std::fabs(s.v) > 0.05) ++walker_moving_contacts_;
      }
      if (d < 0.0) walker_deepest_ = std::max(walker_deepest_, -d);
      walker_inside_[i] = d < 0.0;
    }
    return c;
  }

  // The sensor: the whole set (it replaces nmpcd's), measured at robot time
  // t (a STATUS nmpcd has already been sent, so the stamp is never ahead of it).
  void feed_obstacles(double t) {
    if (!cfg_.sim.feed_enabled || (movers_.empty() && crowd_.size() == 0)) return;
    if (!api_.is_open()) {
      boost::system::error_code ec;
      api_.connect(tcp::endpoint(asio::ip::make_address(cfg_.control.host),
                                 static_cast<unsigned short>(cfg_.control.port)), ec);
      if (ec) {
        api_.close(ec);
        if (feed_failures_++ == 0) spdlog::warn("fake robot: control API not reachable yet; retrying every tick");
        return;
      }
      read_api();
    }
    move_obstacles(t);
    std::normal_distribution<double> noise(0.0, cfg_.sim.feed_noise_m);
    auto jitter = [&] { return cfg_.sim.feed_noise_m > 0.0 ? noise(rng_) : 0.0; };
    std::string req = R"({"cmd": "set_obstacles", )";
    if (!cfg_.control.token.empty()) req += "\"token\": \"" + cfg_.control.token + "\", ";
    req += R"("obstacles": [)";
    char b[256];
    long id = 0;
    for (const auto& o : cfg_.obstacles) {
      std::snprintf(b, sizeof b, R"(%s{"id": %ld, "x": %.9g, "y": %.9g, "r": %.9g})", id ? ", " : "", id, o.x,
                    o.y, o.r);
      req += b;
      ++id;
    }
    for (const Mover& m : movers_) {
      std::snprintf(b, sizeof b, R"(%s{"id": %ld, "x": %.9g, "y": %.9g, "r": %.9g, "vx": %.9g, "vy": %.9g, "t": %.6f})",
                    id ? ", " : "", id, m.x_at(t) + jitter(), m.y_at(t) + jitter(), m.r, m.vx, m.vy, t);
      req += b;
      ++id;
    }
    if (!sighting_.empty()) req += (id ? ", " : "") + sim::persons_json(sighting_);
    req += "]}\n";
    boost::system::error_code ec;
    asio::write(api_, asio::buffer(req), ec);
    if (ec) {
      api_.close(ec);
      return;
    }
    ++sets_sent_;
  }

  void read_api() {
    api_.async_read_some(asio::buffer(api_buf_), [this](boost::system::error_code ec, std::size_t n) {
      if (done_) return;
      if (ec) {
        api_.close(ec);
        return;
      }
      api_lines_.feed(api_buf_, n, [this](const protocol::LineBuffer::Line& l) {
        if (l.text.find("\"ok\": false") == std::string::npos && l.text.find("\"ok\":false") == std::string::npos) return;
        if (sets_refused_++ == 0) spdlog::warn("fake robot: nmpcd refused an obstacle set: {}", l.text);
      });
      read_api();
    });
  }

  void accept() {
    acceptor_.async_accept([this](boost::system::error_code ec, tcp::socket s) {
      if (done_) return;
      if (!ec) {
        if (socket_.is_open()) {
          spdlog::info("fake robot: new connection replaces the old one");
          boost::system::error_code ignored;
          socket_.close(ignored);
        }
        socket_ = std::move(s);
        socket_.set_option(tcp::no_delay(true), ec);
        lines_.clear();
        awaiting_answer_ = false;
        scans_wanted_ = false;  // each connection asks anew
        ++session_;
        spdlog::info("fake robot: nmpcd connected");
        read(session_);
      }
      accept();
    });
  }

  void read(int session) {
    socket_.async_read_some(asio::buffer(buf_), [this, session](boost::system::error_code ec, std::size_t n) {
      if (done_ || session != session_) return;
      if (ec) {
        spdlog::info("fake robot: nmpcd disconnected ({})", ec.message());
        boost::system::error_code ignored;
        socket_.close(ignored);
        return;
      }
      lines_.feed(buf_, n, [this](const protocol::LineBuffer::Line& l) { on_line(l); });
      if (!done_ && socket_.is_open()) read(session);
    });
  }

  void on_line(const protocol::LineBuffer::Line& l) {
    const protocol::NmpcdMessage m = protocol::parse_nmpcd_line(l.text);
    if (const auto* sub = std::get_if<protocol::Subscribe>(&m)) {
      if (sub->what == "scan" && laser_on_) {
        scans_wanted_ = true;
        spdlog::info("fake robot: nmpcd asked for scans: a SCAN before every STATUS");
      } else {
        spdlog::warn("fake robot: SUBSCRIBE {} ignored ({})", sub->what, laser_on_ ? "unknown stream" : "the laser is off");
      }
    } else if (std::holds_alternative<protocol::Hello>(m)) {
      if (!realtime_) send_status();  // lockstep: the first STATUS answers HELLO
    } else if (const auto* c = std::get_if<protocol::Cmd>(&m)) {
      if (!std::isfinite(c->v) || !std::isfinite(c->omega) || c->v < cfg_.v_mps[0] || c->v > cfg_.v_mps[1] ||
          c->omega < cfg_.omega_radps[0] || c->omega > cfg_.omega_radps[1]) {
        ++out_of_bounds_;
        spdlog::error("fake robot: command out of bounds: v={} omega={}", c->v, c->omega);
      }
      ++cmds_;
      apply(c->v, c->omega, "cmd");
    } else if (std::holds_alternative<protocol::Skip>(m)) {
      ++skips_;
      apply(cmd_v_, cmd_omega_, "skip");  // answered, no new command: the last one stays
    } else if (const auto* s = std::get_if<protocol::Stop>(&m)) {
      spdlog::info("fake robot: STOP {}{}", s->reason, s->t ? "" : " (unsolicited)");
      ++stops_;
      apply(0.0, 0.0, "stop", s->t.has_value());  // only a STOP with t answers the STATUS
    } else if (const auto* e = std::get_if<protocol::Invalid>(&m)) {
      spdlog::warn("fake robot: nmpcd said ERR/unknown: {} {}", e->reason, e->text);
    }
  }

  void apply(double v, double omega, const char* answer, bool answers_status = true) {
    if (realtime_) catch_up(wall_time());
    plant_.command(v, omega);
    cmd_v_ = v;
    cmd_omega_ = omega;
    last_cmd_t_ = plant_.truth().t;
    if (realtime_ || !awaiting_answer_ || !answers_status) return;
    awaiting_answer_ = false;
    record(answer);
    advance();
    if (!finished()) send_status();
  }

  void advance() {
    catch_up((ticks_ + 1) * dt_);
    ++ticks_;
  }

  // Integrates the plant up to robot time t (never backwards).
  void catch_up(double t) {
    const double h = t - plant_.truth().t;
    if (h <= 0.0) return;
    plant_.advance(h, [this](const sim::PlantState& s) { min_clearance_ = std::min(min_clearance_, clearance(s)); });
  }

  double wall_time() const {
    return std::chrono::duration<double>(asio::steady_timer::clock_type::now() - start_).count();
  }

  bool finished() {
    if (ticks_ < ticks_total_) return false;
    finish();
    return true;
  }

  void send_status() {
    if (!socket_.is_open()) return;
    const sim::PlantState m = plant_.measured();
    if (have_status_t_) feed_obstacles(last_status_t_);  // measured at the previous STATUS, which nmpcd has
    // The tracker's sighting at this STATUS's time (the walkers are there
    // now), sent with the set before the next STATUS.
    sighting_.clear();
    tracker_.sense(crowd_, m.t, sighting_);
    last_status_t_ = m.t;
    have_status_t_ = true;
    const std::string line = protocol::format_status({m.t, m.x, m.y, m.theta, m.v, m.omega, ""});
    send_scan();
    awaiting_answer_ = true;
    ++statuses_;
    boost::system::error_code ec;
    asio::write(socket_, asio::buffer(line), ec);  // tiny line to a local peer
    if (ec) spdlog::warn("fake robot: write failed: {}", ec.message());
  }

  void record(const char* answer) {
    if (!csv_) return;
    const sim::PlantState& s = plant_.truth();
    char b[256];
    std::snprintf(b, sizeof b, "%.4f,%.9f,%.9f,%.9f,%.6f,%.6f,%.6f,%.6f,%s\n", s.t, s.x, s.y, s.theta, s.v,
                  s.omega, cmd_v_, cmd_omega_, answer);
    csv_ << b;
    if (!walkers_csv_) return;
    for (std::size_t i = 0; i < crowd_.size(); ++i) {
      const sim::WalkerState& w = crowd_.state(i);
      std::snprintf(b, sizeof b, "%.4f,%ld,%.6f,%.6f,%.4f,%.6f,%.4f,%d\n", s.t, tracker_.settings().first_id + static_cast<long>(i),
                    w.x, w.y, crowd_.spec(i).r, w.heading, w.speed, crowd_.visible(i) ? 1 : 0);
      walkers_csv_ << b;
    }
  }

  // Real-time clock: a STATUS every dt of wall time, whatever nmpcd does.
  void arm_timer() {
    if (next_ == asio::steady_timer::time_point{}) next_ = start_ = asio::steady_timer::clock_type::now();
    next_ += std::chrono::duration_cast<asio::steady_timer::duration>(std::chrono::duration<double>(dt_));
    timer_.expires_at(next_);
    timer_.async_wait([this](boost::system::error_code ec) {
      if (ec || done_) return;
      advance();  // to this STATUS's time; commands that arrived since act from their arrival
      if (plant_.truth().t - last_cmd_t_ > 2.0 && (cmd_v_ != 0.0 || cmd_omega_ != 0.0)) {
        spdlog::warn("fake robot: no command for 2 s: braking");
        plant_.command(0.0, 0.0);
        cmd_v_ = cmd_omega_ = 0.0;
      }
      record("tick");  // the state at this STATUS's time and the command acting then
      if (finished()) return;
      send_status();
      arm_timer();
    });
  }

  void finish() {
    done_ = true;
    const sim::PlantState& s = plant_.truth();
    if (csv_) csv_.close();
    if (walkers_csv_) walkers_csv_.close();
    char b[1024];
    const double blocked_t = plant_.first_blocked_t();
    std::snprintf(b, sizeof b,
                  "{\"ticks\": %ld, \"t\": %.4f, \"x\": %.9f, \"y\": %.9f, \"theta\": %.9f, "
                  "\"min_clearance_m\": %s, \"out_of_bounds\": %d, \"stops\": %d, \"skips\": %d, "
                  "\"statuses\": %ld, \"cmds\": %ld, \"obstacle_sets\": %ld, \"obstacle_sets_refused\": %ld, "
                  "\"walker_turns\": %ld, \"walkers\": %zu, \"walker_contacts\": %ld, "
                  "\"walker_moving_contacts\": %ld, \"walker_deepest_m\": %.4f, "
                  "\"first_blocked_t\": %s, \"blocked_s\": %.3f, \"scans\": %ld}\n",
                  ticks_, s.t, s.x, s.y, s.theta,
                  std::isfinite(min_clearance_) ? std::to_string(min_clearance_).c_str() : "null", out_of_bounds_,
                  stops_, skips_, statuses_, cmds_, sets_sent_, sets_refused_, turns_ + crowd_.turns(), crowd_.size(),
                  walker_contacts_, walker_moving_contacts_, walker_deepest_,
                  std::isnan(blocked_t) ? "null" : std::to_string(blocked_t).c_str(), plant_.blocked_s(), scans_sent_);
    std::fputs(b, stdout);
    std::fflush(stdout);
    if (!opt_.summary_json.empty()) std::ofstream(opt_.summary_json) << b;
    boost::system::error_code ec;
    socket_.close(ec);
    api_.close(ec);
    acceptor_.close(ec);
    timer_.cancel();
    io_.stop();
  }

  asio::io_context& io_;
  const config::Config& cfg_;
  Options opt_;
  sim::Plant plant_;
  tcp::acceptor acceptor_;
  tcp::socket socket_;
  asio::steady_timer timer_;
  asio::steady_timer::time_point next_{}, start_{};
  double dt_;
  long ticks_total_, ticks_ = 0;
  bool realtime_;
  bool done_ = false, awaiting_answer_ = false;
  int session_ = 0, out_of_bounds_ = 0, stops_ = 0, skips_ = 0;
  long statuses_ = 0, cmds_ = 0;  // STATUS lines sent, CMD lines received
  double cmd_v_ = 0, cmd_omega_ = 0, last_cmd_t_ = 0;
  double min_clearance_;
  protocol::LineBuffer lines_;
  char buf_[4096];
  std::ofstream csv_;
  // The sensor feed (moving obstacles) over the control API.
  tcp::socket api_;
  protocol::LineBuffer api_lines_;
  char api_buf_[4096];
  std::mt19937 rng_;
  std::vector<Mover> movers_;
  long sets_sent_ = 0, sets_refused_ = 0, feed_failures_ = 0, turns_ = 0;
  bool have_status_t_ = false;
  double last_status_t_ = 0.0;
  // Walkers and the tracker that sees them.
  sim::Crowd crowd_;
  sim::Tracker tracker_;
  std::vector<Obstacle> sighting_;
  std::vector<bool> walker_inside_;
  long walker_contacts_ = 0, walker_moving_contacts_ = 0;
  double walker_deepest_ = 0.0;
  std::ofstream walkers_csv_;
  // The laser.
  sim::Laser laser_;
  bool laser_on_ = false, scans_wanted_ = false;
  long scans_sent_ = 0;
};

int usage() {
  std::fputs(
      "usage: nmpc-fake-robot --config SCENARIO.json [--host H] [--port P] [--clock lockstep|realtime]\n"
      "                       [--plant perfect|mobilesim|lagged] [--duration S] [--trajectory-csv FILE]\n"
      "                       [--summary-json FILE] [--walkers-csv FILE] [--laser on|off]\n",
      stderr);
  return 2;
}

}  // namespace

int main(int argc, char** argv) {
  Options opt;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--help" || a == "-h") {
      usage();
      return 0;
    }
    if (i + 1 >= argc) return usage();
    const std::string v = argv[++i];
    if (a == "--config") opt.config = v;
    else if (a == "--host") opt.host = v;
    else if (a == "--port") opt.port = std::atoi(v.c_str());
    else if (a == "--clock") opt.clock = v;
    else if (a == "--plant") opt.plant = v;
    else if (a == "--duration") opt.duration_s = std::atof(v.c_str());
    else if (a == "--trajectory-csv") opt.trajectory_csv = v;
    else if (a == "--summary-json") opt.summary_json = v;
    else if (a == "--walkers-csv") opt.walkers_csv = v;
    else if (a == "--laser" && (v == "on" || v == "off")) opt.laser = v;
    else return usage();
  }
  if (opt.config.empty()) return usage();
  try {
    config::Config cfg = config::load_file(opt.config);
    if (!opt.plant.empty()) {
      if (opt.plant != "perfect" && opt.plant != "mobilesim" && opt.plant != "lagged") return usage();
      cfg.sim.plant = opt.plant;
    }
    if (opt.clock.empty()) opt.clock = cfg.robot.clock;
    if (opt.clock != "lockstep" && opt.clock != "realtime") return usage();
    if (opt.clock != cfg.robot.clock)
      spdlog::warn("fake robot: --clock {} but the config's robot.clock (which nmpcd reads) is {}", opt.clock,
                   cfg.robot.clock);
    if (opt.host.empty()) opt.host = cfg.robot.host;
    if (opt.port == 0) opt.port = cfg.robot.port;
    if (opt.duration_s <= 0) opt.duration_s = sim::scoring_duration_s(cfg);
    if (opt.trajectory_csv.empty()) opt.trajectory_csv = cfg.sim.trajectory_csv;
    asio::io_context io;
    asio::signal_set signals(io, SIGINT, SIGTERM);
    signals.async_wait([&](boost::system::error_code, int) { io.stop(); });
    FakeRobot robot(io, cfg, opt);
    io.run();
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "nmpc-fake-robot: %s\n", e.what());
    return 1;
  }
}
