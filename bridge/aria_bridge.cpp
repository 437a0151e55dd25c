// nmpc-aria-bridge: protocol v1 for nmpcd on one side, an ARIA ArRobot (a Seekur Jr. on its
// serial port, or a simulator over TCP) on the other. The real-robot sibling of
// nmpc-fake-robot: the same wire behaviour (bridge/link.*).
//
//   ARIA robot thread, every SIP (100 ms on a Seekur Jr.):
//     pose (odometry, or the simulator's true pose), measured v, ω -> StatusSchedule -> Link::publish
//     with --laser and nmpcd subscribed: the laser's newest sweep -> SCAN (Link::publish_scan),
//       before the STATUS, stamped with the robot time and pose of the SIP the sweep belongs to
//     CSV rows: odometry and, in simulation, the true pose (SIMSTAT) beside it
//   io thread (Asio): Link; CMD -> ArRobot::setVel / setRotVel, STOP / missed reply /
//     command expired / disconnect -> velocity 0
//
// ARIA's own safety stays on: ArRobot's connection timeout, and the robot firmware's motion
// watchdog (it stops the robot when ARIA's command packets stop arriving).
#include <Aria/Aria.h>
#include <boost/asio.hpp>
#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <deque>
#include <fstream>
#include <limits>
#include <mutex>
#include <string>
#include <vector>

#include "bridge/link.hpp"
#include "bridge/period.hpp"
#include "bridge/simstat.hpp"
#include "config/config.hpp"

namespace asio = boost::asio;
using json = nlohmann::json;
using namespace nmpc;

namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180.0;

const char* kUsage =
    "usage: nmpc-aria-bridge --config FILE [options] [ARIA options]\n"
    "\n"
    "The protocol-v1 robot bridge for nmpcd on an ARIA robot (Seekur Jr.). nmpcd connects to it.\n"
    "Settings come from FILE's `bridge` section (see README, \"Running beside a Seekur Jr.\"),\n"
    "and from the flags below, which override it; dt, the velocity bounds, the obstacles and\n"
    "sim.start come from the same file as nmpcd reads.\n"
    "\n"
    "  --listen HOST:PORT     where nmpcd connects (default robot.host:robot.port of FILE)\n"
    "  --period S             STATUS period (default horizon.dt_s). Sent on the SIP that is due;\n"
    "                         where S is not a multiple of the SIP cycle the gaps alternate\n"
    "                         between neighbouring multiples (mean S), each STATUS carrying its SIP's time\n"
    "  --sip-cycle S          the robot's SIP cycle (default 0.1 s, Seekur Jr. and AMRISim); robot time\n"
    "                         t in STATUS and the logs = SIPs received x S\n"
    "  --reply-timeout S      a STATUS unanswered this long stops the robot (default = period)\n"
    "  --hold S               a CMD acts at most this long without a newer one (default 3 periods)\n"
    "  --pose-source odometry|simulator   pose in STATUS: ARIA's odometry (default), or the\n"
    "                         simulator's true pose (SIMSTAT: 1 mm, 1 degree; simulation only)\n"
    "  --sim-start            simulation: move the robot to sim.start of FILE (SIM_SET_POSE, whole\n"
    "                         mm and degrees) and align the odometry frame to it\n"
    "  --sim-truth            simulation: log the true pose (SIMSTAT) beside the odometry\n"
    "  --laser                connect the robot's laser (ArLaserConnector; AMRISim's simulated one) and\n"
    "                         send its scans to an nmpcd that asks (SUBSCRIBE scan; protocol.md)\n"
    "  --duration S           stop the robot and exit 0 after S of robot time (default: run for ever)\n"
    "  --truth-csv FILE       per SIP: t,x,y,theta,v,omega,cmd_v,cmd_omega,answer,wall (true pose with\n"
    "                         --sim-truth, else odometry); --odom-csv FILE: the same with odometry\n"
    "  --summary-json FILE    at exit: counts, final pose, min clearance (true and odometry)\n"
    "  --help\n"
    "\n"
    "ARIA options (passed to ArRobotConnector), e.g. -robotPort /dev/ttyS0 (serial, on the\n"
    "robot), -remoteHost HOST -remoteRobotTcpPort 8101 (a simulator); -help lists them all.\n"
    "Resolution: ARIA's rotational command is whole deg/s at the wire (RVEL), so the robot gets\n"
    "omega rounded to 1 deg/s = 0.01745 rad/s; v goes as whole mm/s.\n";

struct Options {
  std::string config, listen, pose_source = "odometry", truth_csv, odom_csv, summary_json;
  double period_s = 0, reply_timeout_s = 0, hold_s = 0, duration_s = 0, sip_s = 0.1;
  bool sim_start = false, sim_truth = false, laser = false;
  std::vector<std::string> aria_args;  // -robotPort etc., for ArArgumentParser
};

// The `bridge` section of the config file: same names as the flags.
void read_bridge_section(const std::string& file, Options& o, bool (&given)[8]) {
  std::ifstream in(file);
  json j = json::parse(in, nullptr, true, true);
  if (!j.contains("bridge")) return;
  const json& b = j.at("bridge");
  if (!b.is_object()) throw std::runtime_error(file + ": bridge: must be an object");
  static const std::vector<std::string> keys = {"listen", "period_s", "reply_timeout_s", "hold_s", "pose_source",
                                                "sim_start", "sim_truth", "laser", "robotPort", "remoteHost",
                                                "remoteRobotTcpPort"};
  for (auto it = b.begin(); it != b.end(); ++it) {
    if (std::find(keys.begin(), keys.end(), it.key()) == keys.end()) {
      std::string list;
      for (const auto& k : keys) list += (list.empty() ? "" : ", ") + k;
      throw std::runtime_error(file + ": bridge." + it.key() + ": unknown key; allowed here: " + list);
    }
  }
  auto num = [&](const char* k, double& v, int i) {
    if (b.contains(k) && !given[i]) {
      if (!b[k].is_number() || !(b[k].get<double>() > 0))
        throw std::runtime_error(file + ": bridge." + k + ": " + b[k].dump() + " is not allowed; expected a number > 0");
      v = b[k].get<double>();
    }
  };
  num("period_s", o.period_s, 1);
  num("reply_timeout_s", o.reply_timeout_s, 2);
  num("hold_s", o.hold_s, 3);
  if (b.contains("listen") && !given[0]) o.listen = b["listen"].get<std::string>();
  if (b.contains("pose_source") && !given[4]) o.pose_source = b["pose_source"].get<std::string>();
  if (b.contains("sim_start") && !given[5]) o.sim_start = b["sim_start"].get<bool>();
  if (b.contains("sim_truth") && !given[6]) o.sim_truth = b["sim_truth"].get<bool>();
  if (b.contains("laser") && !given[7]) o.laser = b["laser"].get<bool>();
  // ARIA's own options, unless given on the command line.
  for (const char* k : {"robotPort", "remoteHost", "remoteRobotTcpPort"}) {
    if (!b.contains(k)) continue;
    const std::string flag = std::string("-") + k;
    if (std::find(o.aria_args.begin(), o.aria_args.end(), flag) != o.aria_args.end()) continue;
    o.aria_args.push_back(flag);
    o.aria_args.push_back(b[k].is_string() ? b[k].get<std::string>() : b[k].dump());
  }
}

struct Truth {  // the simulator's true pose, from the latest SIMSTAT
  bool valid = false;
  double x = 0, y = 0, theta = 0;  // m, m, rad (whole degrees at the wire)
  long packets = 0;
};

class AriaDrive : public bridge::Drive {
 public:
  explicit AriaDrive(ArRobot& r) : robot_(r) {}
  void command(double v, double omega) override {
    robot_.lock();
    robot_.setVel(v * 1000.0);          // mm/s
    robot_.setRotVel(omega / kDeg);     // deg/s, rounded to whole deg/s by ARIA at the wire
    robot_.unlock();
    v_ = v, w_ = omega;
  }
  void stop(const std::string& why) override {
    robot_.lock();
    robot_.setVel(0);
    robot_.setRotVel(0);
    robot_.unlock();
    if (v_ != 0 || w_ != 0) spdlog::info("bridge: robot stopped ({})", why);
    v_ = w_ = 0;
  }
  std::atomic<double> v_{0}, w_{0};  // what the robot was told last (read by the robot thread)

 private:
  ArRobot& robot_;
};

class Bridge {
 public:
  Bridge(ArRobot& robot, const config::Config& cfg, const Options& o, asio::io_context& io)
      : robot_(robot),
        cfg_(cfg),
        o_(o),
        io_(io),
        drive_(robot),
        schedule_(o.period_s, o.sip_s),
        simstat_(this, &Bridge::on_packet),
        sip_(this, &Bridge::on_sip) {
    bridge::LinkSettings s;
    const auto colon = o.listen.rfind(':');
    s.host = o.listen.substr(0, colon);
    s.port = std::stoi(o.listen.substr(colon + 1));
    s.reply_timeout_s = o.reply_timeout_s;
    s.hold_s = o.hold_s;
    s.v_mps = cfg.v_mps;
    s.omega_radps = cfg.omega_radps;
    s.scans = o.laser;
    link_ = std::make_unique<bridge::Link>(io, s, drive_, [this](const std::string& what, double, double) {
      std::lock_guard<std::mutex> l(m_);
      last_answer_ = what;
    });
    open_csv(o.truth_csv, truth_csv_);
    open_csv(o.odom_csv, odom_csv_);
    robot_.addPacketHandler(&simstat_, ArListPos::FIRST);
    spdlog::info("bridge: listening on {} for nmpcd; STATUS every {} s, reply timeout {} s, hold {} s, pose {}",
                 o.listen, o.period_s, o.reply_timeout_s, o.hold_s, o.pose_source);
  }

  // Before robot.runAsync(): SIMSTAT on every SIP, and the start pose.
  void simulation_setup() {
    if (o_.sim_truth || o_.sim_start || o_.pose_source == "simulator") robot_.comInt(ArCommands::SIM_STAT, 2);
    if (o_.sim_start) {
      const auto& p = cfg_.sim.start;
      ArRobotPacket pkt;
      pkt.setID(ArCommands::SIM_SET_POSE);
      pkt.uByteToBuf(0);  // argument type, ignored
      pkt.byte4ToBuf(static_cast<std::int32_t>(std::lround(p[0] * 1000.0)));
      pkt.byte4ToBuf(static_cast<std::int32_t>(std::lround(p[1] * 1000.0)));
      pkt.byte4ToBuf(static_cast<std::int32_t>(std::lround(p[2] / kDeg)));
      pkt.finalizePacket();
      robot_.getDeviceConnection()->write(pkt.getBuf(), pkt.getLength());
      spdlog::info("bridge: SIM_SET_POSE {} mm, {} mm, {} deg", std::lround(p[0] * 1000.0),
                   std::lround(p[1] * 1000.0), std::lround(p[2] / kDeg));
    }
  }

  // After runAsync(): wait for the simulator to report the start pose, then make the odometry
  // frame coincide with it (ArRobot::moveTo), so odometry and truth start equal.
  bool align_to_start() {
    if (!o_.sim_start) return true;
    const auto& p = cfg_.sim.start;
    for (int i = 0; i < 100; ++i) {  // 10 s
      ArUtil::sleep(100);
      Truth tr;
      {
        std::lock_guard<std::mutex> l(m_);  // never held while taking the robot's lock (the robot
        tr = truth_;                         // thread takes them the other way round)
      }
      if (tr.valid && std::hypot(tr.x - p[0], tr.y - p[1]) < 0.002 &&
          std::abs(std::remainder(tr.theta - p[2], 2 * kPi)) < 0.6 * kDeg) {
        robot_.lock();
        robot_.moveTo(ArPose(tr.x * 1000.0, tr.y * 1000.0, tr.theta / kDeg));
        robot_.unlock();
        spdlog::info("bridge: at the start pose ({:.3f}, {:.3f}, {:.4f}); odometry aligned to it", tr.x, tr.y,
                     tr.theta);
        return true;
      }
    }
    spdlog::error("bridge: the simulator did not report the start pose within 10 s (SIM_SET_POSE / SIMSTAT)");
    return false;
  }

  void start() {
    robot_.lock();
    robot_.addSensorInterpTask("nmpc-bridge", 10, &sip_);
    robot_.unlock();
  }

  bridge::Link& link() { return *link_; }

  void finish(const char* why) {
    if (finished_.exchange(true)) return;
    link_->close(why);
    std::lock_guard<std::mutex> l(m_);
    if (truth_csv_) truth_csv_.close();
    if (odom_csv_) odom_csv_.close();
    const auto& n = link_->counters();
    json s = {{"ticks", n.statuses}, {"t", t_last_}, {"statuses", n.statuses}, {"cmds", n.cmds}, {"skips", n.skips},
              {"stops", n.stops}, {"last_stop_reason", n.last_stop_reason}, {"missed_replies", n.missed_replies},
              {"hold_expired", n.hold_expired}, {"disconnects", n.disconnects}, {"connections", n.connections},
              {"late_or_unknown", n.late_or_unknown}, {"out_of_bounds", n.out_of_bounds},
              {"bad_lines", n.bad_lines}, {"scans", n.scans},
              {"scan_stamps", {{"sent", scan_stats_.sent}, {"unplaced", scan_stats_.unplaced},
                               {"rays_moved", scan_stats_.rays_moved}, {"rays_old", scan_stats_.rays_old},
                               {"age_max_s", scan_stats_.age_max_s},
                               {"age_mean_s", scan_stats_.sent ? scan_stats_.age_sum_s / scan_stats_.sent : 0.0}}}, {"pose_source", o_.pose_source}, {"truth", o_.sim_truth},
              {"rot_resolution_radps", kDeg}, {"simstat_packets", truth_.packets}, {"end", why}};
    auto pose = [&](const Track& k) {
      return json{{"x", k.x}, {"y", k.y}, {"theta", k.theta},
                  {"min_clearance_m", std::isfinite(k.min_clearance) ? json(k.min_clearance) : json(nullptr)}};
    };
    const json truth = pose(o_.sim_truth ? true_ : odom_);
    s.update(truth);
    s["odom"] = pose(odom_);
    if (!o_.summary_json.empty()) std::ofstream(o_.summary_json) << s.dump(2) << "\n";
    std::printf("%s\n", s.dump().c_str());
    std::fflush(stdout);
  }

 private:
  struct Track {
    double x = 0, y = 0, theta = 0, min_clearance = std::numeric_limits<double>::infinity();
  };

  static void open_csv(const std::string& path, std::ofstream& f) {
    if (path.empty()) return;
    f.open(path);
    if (!f) throw std::runtime_error(path + ": cannot open for writing");
    f << "t,x,y,theta,v,omega,cmd_v,cmd_omega,answer,wall\n";  // wall: Unix time at the SIP (s)
  }

  double clearance(double x, double y) const {
    double c = std::numeric_limits<double>::infinity();
    for (const auto& ob : cfg_.obstacles) c = std::min(c, std::hypot(x - ob.x, y - ob.y) - ob.r);
    return c;
  }

  // SIMSTAT: the simulator's true pose (read_simstat, bridge/simstat.hpp).
  bool on_packet(ArRobotPacket* p) {
    if ((p->getID() & 0xf0) == 0x30) {  // a SIP (ARIA's motor packet test): count it, ARIA processes it
      sip_received_ = p->getTimeReceived();
      ++sips_;
      return false;
    }
    bridge::SimPose sp;
    if (!bridge::read_simstat(p, sp)) return false;
    std::lock_guard<std::mutex> l(m_);
    truth_.x = sp.x_m;
    truth_.y = sp.y_m;
    truth_.theta = sp.theta_deg * kDeg;
    truth_.valid = true;
    ++truth_.packets;
    return true;
  }

  // The laser's newest sweep as a SCAN (robot thread, robot locked), stamped with the SIP the
  // sweep belongs to, not the SIP that is being answered: every reading carries the time its
  // packet came (getTimeTaken) and the odometry pose it was taken at (getPoseTaken). The sweep's
  // SIP is the newest one received no later than its newest reading (AMRISim sends a sweep right
  // after its SIP, and ARIA reads it in the next cycle, so it is one SIP, 0.1 s, older than the
  // STATUS that follows). The SCAN carries that SIP's robot time and pose (odometry, or the
  // simulator's true pose at that SIP); a reading taken at another pose (a real laser's sweep
  // spans its own motion) is moved from its own pose into the scan's (its point is the same in
  // the world) and put on the ray nearest its new bearing; a reading more than a SIP older than
  // the newest is from an earlier sweep and is left out. A sweep already sent is not sent again.
  // ARIA gives each reading its angle on the robot (the laser's heading plus the beam's); an
  // ignored reading or one at the laser's maximum range is no return.
  void send_scan() {
    ArLaser* laser = robot_.findLaser(1);
    if (!laser) return;
    struct Ray {
      double th_deg, range_mm, local_x, local_y;
      bool none;
      ArPose taken;
      ArTime time;
    };
    std::vector<Ray> rays;
    protocol::Scan sc{0, 0, 0, 0, 0, 0, 0, 0, 0, {}};
    laser->lockDevice();
    sc.lx = laser->getSensorPositionX() / 1000.0;
    sc.ly = laser->getSensorPositionY() / 1000.0;
    sc.ltheta = laser->getSensorPositionTh() * kDeg;
    const double max_mm = laser->getMaxRange();
    if (const std::list<ArSensorReading*>* raw = laser->getRawReadings()) {
      for (const ArSensorReading* r : *raw) {
        const bool none = r->getIgnoreThisReading() || r->getRange() <= 0 || r->getRange() >= max_mm;
        rays.push_back({r->getSensorTh(), static_cast<double>(r->getRange()), r->getLocalX(), r->getLocalY(), none,
                        r->getPoseTaken(), r->getTimeTaken()});
      }
    }
    laser->unlockDevice();
    const std::size_t n = rays.size();
    if (n < 2 || n > protocol::kMaxScanRays) return;
    const double first = rays.front().th_deg, step = (rays.back().th_deg - first) / static_cast<double>(n - 1);
    if (step == 0.0) return;
    auto ms = [](const ArTime& from, const ArTime& to) { return from.mSecSinceLL(to); };  // to - from
    ArTime newest = rays.front().time;
    for (const Ray& r : rays)
      if (ms(newest, r.time) > 0) newest = r.time;
    const Sip* ref = nullptr;
    for (auto it = recent_.rbegin(); it != recent_.rend() && !ref; ++it)
      if (ms(it->received, newest) >= 0) ref = &*it;
    if (!ref) {
      std::lock_guard<std::mutex> l(m_);
      ++scan_stats_.unplaced;
      return;
    }
    const double t = ref->now - epoch_;
    if (t < 0 || t <= last_scan_t_) return;  // before the first STATUS, or this sweep went out already
    if (o_.pose_source == "simulator") {
      if (!ref->truth.valid) return;
      sc.x = ref->truth.x, sc.y = ref->truth.y, sc.theta = ref->truth.theta;
    } else {
      sc.x = ref->odom.getX() / 1000.0, sc.y = ref->odom.getY() / 1000.0, sc.theta = ref->odom.getTh() * kDeg;
    }
    sc.t = t;
    sc.a0 = first * kDeg - sc.ltheta;
    sc.da = step * kDeg;
    sc.ranges.assign(n, std::numeric_limits<double>::quiet_NaN());
    const double lx_mm = sc.lx * 1000.0, ly_mm = sc.ly * 1000.0;
    const double rc = std::cos(ref->odom.getTh() * kDeg), rs = std::sin(ref->odom.getTh() * kDeg);
    long old = 0, moved = 0;
    for (std::size_t i = 0; i < n; ++i) {
      const Ray& r = rays[i];
      if (static_cast<double>(ms(r.time, newest)) > o_.sip_s * 1000.0) {
        ++old;
        continue;
      }
      if (r.none) continue;
      if (r.taken.getX() == ref->odom.getX() && r.taken.getY() == ref->odom.getY() &&
          r.taken.getTh() == ref->odom.getTh()) {
        sc.ranges[i] = r.range_mm / 1000.0;
        continue;
      }
      // Its point in the odometry frame, then in the robot's frame at the scan's pose.
      ++moved;
      const double c = std::cos(r.taken.getTh() * kDeg), s = std::sin(r.taken.getTh() * kDeg);
      const double wx = r.taken.getX() + c * r.local_x - s * r.local_y;
      const double wy = r.taken.getY() + s * r.local_x + c * r.local_y;
      const double dx = wx - ref->odom.getX(), dy = wy - ref->odom.getY();
      const double qx = rc * dx + rs * dy - lx_mm, qy = -rs * dx + rc * dy - ly_mm;
      const double k = (std::atan2(qy, qx) / kDeg - first) / step;
      const long j = std::lround(k);
      if (j < 0 || j >= static_cast<long>(n)) continue;  // moved out of the laser's view
      const double range = std::hypot(qx, qy) / 1000.0;
      if (!(sc.ranges[j] <= range)) sc.ranges[j] = range;  // NaN or farther: the nearer return
    }
    last_scan_t_ = t;
    {
      std::lock_guard<std::mutex> l(m_);
      scan_stats_.rays_old += old, scan_stats_.rays_moved += moved;
      scan_stats_.age_max_s = std::max(scan_stats_.age_max_s, recent_.back().now - ref->now);
      scan_stats_.age_sum_s += recent_.back().now - ref->now;
      ++scan_stats_.sent;
    }
    link_->publish_scan(sc);
  }

  // Robot thread, every SIP, with the robot locked.
  // Robot time is the SIP count times the SIP cycle: the robot's (simulator's) own clock. The
  // host's receipt times jitter by tens of ms on a loaded machine, which at 0.2 m/s is
  // millimetres of apparent tracking error. Cycles without a new SIP are skipped.
  void on_sip() {
    if (finished_) return;
    const long sips = sips_;
    if (sips == sips_seen_) return;
    sips_seen_ = sips;
    const double now = sips * o_.sip_s;
    const double wall =
        std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
    const ArPose p = robot_.getPose();
    const double v = robot_.getVel() / 1000.0, w = robot_.getRotVel() * kDeg;
    const double ox = p.getX() / 1000.0, oy = p.getY() / 1000.0, oth = p.getTh() * kDeg;
    Truth tr;
    {
      std::lock_guard<std::mutex> l(m_);
      tr = truth_;
    }
    recent_.push_back({sip_received_, now, p, tr});
    if (recent_.size() > 50) recent_.pop_front();
    if (o_.pose_source == "simulator" && !tr.valid) return;
    const bool send = link_->connected() && schedule_.due(now);
    if (send && !std::isfinite(epoch_)) epoch_ = now;  // robot time 0 = the first STATUS
    if (!std::isfinite(epoch_)) return;
    const double t = now - epoch_;
    if (send && o_.laser && link_->scans_wanted()) send_scan();
    if (send) {
      if (o_.pose_source == "simulator")
        link_->publish({t, tr.x, tr.y, tr.theta, v, w});
      else
        link_->publish({t, ox, oy, oth, v, w});
    }
    std::lock_guard<std::mutex> l(m_);
    t_last_ = t;
    auto row = [&](std::ofstream& f, Track& k, double x, double y, double th) {
      k.x = x, k.y = y, k.theta = th;
      k.min_clearance = std::min(k.min_clearance, clearance(x, y));
      if (!f) return;
      char b[320];
      std::snprintf(b, sizeof b, "%.4f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%s,%.3f\n", t, x, y, th, v, w,
                    drive_.v_.load(), drive_.w_.load(), send ? last_answer_.c_str() : "sip", wall);
      f << b << std::flush;  // whole rows as they happen: a test prop (nmpc-aria-crosser) reads truth.csv live
    };
    row(odom_csv_, odom_, ox, oy, oth);
    if (o_.sim_truth && tr.valid)
      row(truth_csv_, true_, tr.x, tr.y, tr.theta);
    else if (!o_.sim_truth)
      row(truth_csv_, true_, ox, oy, oth);
    if (o_.duration_s > 0 && t >= o_.duration_s)
      asio::post(io_, [this] {
        finish("duration");
        io_.stop();
      });
  }

  ArRobot& robot_;
  const config::Config& cfg_;
  Options o_;
  asio::io_context& io_;
  AriaDrive drive_;
  bridge::StatusSchedule schedule_;
  std::unique_ptr<bridge::Link> link_;
  ArRetFunctor1C<bool, Bridge, ArRobotPacket*> simstat_;
  ArFunctorC<Bridge> sip_;
  std::mutex m_;  // truth_, tracks, CSVs, last_answer_, scan_stats_
  Truth truth_;
  Track true_, odom_;
  std::string last_answer_ = "none";
  std::ofstream truth_csv_, odom_csv_;
  double epoch_ = std::numeric_limits<double>::quiet_NaN(), t_last_ = 0;
  std::atomic<long> sips_{0};  // SIPs received (robot thread)
  struct Sip {                 // one SIP as on_sip saw it (robot thread)
    ArTime received;           // when its packet came
    double now;                // robot time (SIPs x cycle, before the epoch is taken off)
    ArPose odom;               // ARIA's odometry after it
    Truth truth;               // the SIMSTAT before it
  };
  std::deque<Sip> recent_;     // the last 50 SIPs: the sweeps' SIPs are looked up here
  ArTime sip_received_;
  double last_scan_t_ = -std::numeric_limits<double>::infinity();
  struct {
    long sent = 0, unplaced = 0, rays_moved = 0, rays_old = 0;
    double age_max_s = 0, age_sum_s = 0;  // the SIP answered minus the sweep's SIP
  } scan_stats_;
  long sips_seen_ = 0;
  std::atomic<bool> finished_{false};
};

}  // namespace

int main(int argc, char** argv) {
  Options o;
  bool given[8] = {};  // listen, period, reply, hold, pose, sim_start, sim_truth
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= argc) throw std::runtime_error(a + " needs a value");
      return argv[++i];
    };
    try {
      if (a == "--help" || a == "-h") {
        std::fputs(kUsage, stdout);
        return 0;
      } else if (a == "--config") o.config = value();
      else if (a == "--listen") o.listen = value(), given[0] = true;
      else if (a == "--period") o.period_s = std::stod(value()), given[1] = true;
      else if (a == "--reply-timeout") o.reply_timeout_s = std::stod(value()), given[2] = true;
      else if (a == "--hold") o.hold_s = std::stod(value()), given[3] = true;
      else if (a == "--pose-source") o.pose_source = value(), given[4] = true;
      else if (a == "--sim-start") o.sim_start = given[5] = true;
      else if (a == "--sim-truth") o.sim_truth = given[6] = true;
      else if (a == "--laser") o.laser = given[7] = true;
      else if (a == "--duration") o.duration_s = std::stod(value());
      else if (a == "--sip-cycle") o.sip_s = std::stod(value());
      else if (a == "--truth-csv") o.truth_csv = value();
      else if (a == "--odom-csv") o.odom_csv = value();
      else if (a == "--summary-json") o.summary_json = value();
      else if (a.size() > 1 && a[0] == '-' && a[1] != '-') o.aria_args.push_back(a);  // ARIA's
      else if (!o.aria_args.empty() && a[0] != '-') o.aria_args.push_back(a);           // its value
      else throw std::runtime_error("unknown option " + a);
    } catch (const std::exception& e) {
      std::fprintf(stderr, "nmpc-aria-bridge: %s\n%s", e.what(), kUsage);
      return 2;
    }
  }
  if (o.config.empty()) {
    std::fputs(kUsage, stderr);
    return 2;
  }
  config::Config cfg;
  try {
    cfg = config::load_file(o.config);
    read_bridge_section(o.config, o, given);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "nmpc-aria-bridge: %s\n", e.what());
    return 2;
  }
  if (o.listen.empty()) o.listen = cfg.robot.host + ":" + std::to_string(cfg.robot.port);
  if (o.period_s <= 0) o.period_s = cfg.dt_s;
  if (o.reply_timeout_s <= 0) o.reply_timeout_s = o.period_s;
  if (o.hold_s <= 0) o.hold_s = 3 * o.period_s;
  if (o.pose_source != "odometry" && o.pose_source != "simulator") {
    std::fprintf(stderr, "nmpc-aria-bridge: --pose-source %s: expected odometry or simulator\n", o.pose_source.c_str());
    return 2;
  }
  if (o.listen.rfind(':') == std::string::npos) {
    std::fprintf(stderr, "nmpc-aria-bridge: --listen %s: expected HOST:PORT\n", o.listen.c_str());
    return 2;
  }

  // The laser is connected only when asked for (ArLaserConnector's -connectLaser); on AMRISim
  // ARIA then takes the simulator's laser in-band on the robot connection.
  if (o.laser && std::find(o.aria_args.begin(), o.aria_args.end(), "-connectLaser") == o.aria_args.end())
    o.aria_args.push_back("-connectLaser");
  Aria::init(Aria::SIGHANDLE_NONE);
  std::vector<char*> aargv{argv[0]};
  for (auto& s : o.aria_args) aargv.push_back(s.data());
  int aargc = static_cast<int>(aargv.size());
  ArArgumentParser parser(&aargc, aargv.data());
  parser.loadDefaultArguments();
  ArRobot robot;
  ArRobotConnector connector(&parser, &robot);
  ArLaserConnector laser_connector(&parser, &robot, &connector);
  if (!connector.connectRobot()) {
    std::string args;
    for (const auto& a : o.aria_args) args += " " + a;
    spdlog::error("bridge: could not connect to the robot (ARIA options:{})", args.empty() ? " none" : args);
    if (parser.checkHelpAndWarnUnparsed()) Aria::logOptions();
    Aria::exit(1);
  }
  if (!Aria::parseArgs() || !parser.checkHelpAndWarnUnparsed()) {
    Aria::logOptions();
    Aria::exit(2);
  }
  if (o.laser && !laser_connector.connectLasers()) {
    spdlog::error("bridge: --laser: could not connect the laser (ArLaserConnector; ARIA options -laserType, -laserPort)");
    Aria::exit(1);
  }
  int rc = 0;
  try {
    asio::io_context io;
    Bridge b(robot, cfg, o, io);
    robot.enableMotors();
    b.simulation_setup();
    robot.runAsync(true);  // true: the robot thread ends if the connection is lost
    if (!b.align_to_start()) {
      b.finish("no start pose");
      Aria::exit(1);
    }
    b.start();
    asio::signal_set signals(io, SIGINT, SIGTERM);
    signals.async_wait([&](boost::system::error_code ec, int sig) {
      if (ec) return;
      spdlog::info("bridge: signal {}: stopping the robot", sig);
      b.finish("signal");
      io.stop();
    });
    // The robot connection: ARIA ends its thread when it is lost; then stop serving nmpcd.
    asio::steady_timer watch(io);
    std::function<void()> check = [&] {
      watch.expires_after(std::chrono::milliseconds(200));
      watch.async_wait([&](boost::system::error_code ec) {
        if (ec) return;
        if (!robot.isRunning() || !robot.isConnected()) {
          spdlog::error("bridge: lost the robot connection");
          b.finish("robot connection lost");
          rc = 1;
          io.stop();
          return;
        }
        check();
      });
    };
    check();
    io.run();
    b.finish("exit");
    // Zero velocity out to the robot, then end the robot thread while b (its callbacks) lives.
    robot.lock();
    robot.setVel(0);
    robot.setRotVel(0);
    robot.unlock();
    ArUtil::sleep(300);
    robot.stopRunning();
    robot.waitForRunExit();
  } catch (const std::exception& e) {
    spdlog::error("bridge: {}", e.what());
    rc = 1;
  }
  Aria::exit(rc);
  return rc;
}
