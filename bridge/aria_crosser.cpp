// nmpc-aria-crosser: a second robot for AMRISim runs, driven across nmpcd's route. No nmpcd, no
// protocol: an ARIA client of one simulated robot that is placed at --from, waits for SIGUSR1
// (scripts/amrisim_launch.sh sends it a set time after nmpcd starts), then drives straight to
// --to at --speed and stops there. It yields as a person or a robot with its own safety would:
// while its laser or sonar sees something in its lane within --yield-m ahead of its front, it stands
// (state yielding) and drives on when the lane is clear; it drives into nothing that stands in its
// way (its laser, AMRISim's p3dx's SICK, and its sonar), so a contact with it is the other robot's doing.
// With --yield-to-truth FILE it also yields to the other robot's TRUE pose, read from the bridge's
// --truth-csv as it is written (a test prop's shortcut, not perception: on AMRISim the p3dx's laser
// and sonar missed the Seekur Jr.'s rear standing in its lane, and it drove into it): while that
// robot's body (--yield-size, grown by 0.1 m) reaches into its lane within --yield-m of its front,
// or comes within 0.25 m of its own body, it stands. It logs the simulator's true pose (SIMSTAT, as the bridge's
// --sim-truth) on every SIP with the wall clock, so a checker can put it beside the bridge's
// truth.csv (its `wall` column).
//
//   nmpc-aria-crosser --from X,Y --to X,Y --speed V --truth-csv FILE [--yield-m M] [--duration S]
//                     [--yield-to-truth FILE [--yield-size L,W]] [ARIA options]
#include <Aria/Aria.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdint>
#include <cstdio>
#include <mutex>
#include <stdexcept>
#include <string>
#include <vector>

#include "simstat.hpp"

namespace {

constexpr double kDeg = 3.14159265358979323846 / 180.0;

const char* kUsage =
    "usage: nmpc-aria-crosser --from X,Y --to X,Y --speed V --truth-csv FILE [--yield-m M] [--duration S]\n"
    "                         [--yield-to-truth FILE [--yield-size L,W]] [ARIA options]\n"
    "\n"
    "A simulated robot (AMRISim) driven across a route: placed at --from (m) facing --to\n"
    "(SIM_SET_POSE), it waits for SIGUSR1, then drives straight to --to at --speed (m/s, 0 < V <= 1)\n"
    "and stops. While its laser or sonar sees something in its lane (its width + 0.16 m) within\n"
    "--yield-m (default 0.8 m: it brakes in ~0.25 m from 0.35 m/s) of its front, it stands and waits. Every SIP: wall,x,y,theta,v,omega,state to\n"
    "FILE (wall: Unix time in s; x, y, theta: the simulator's true pose, SIMSTAT; state: placed,\n"
    "waiting, driving, yielding, arrived). --yield-to-truth FILE: also stand while the other robot,\n"
    "at the true pose in the last row of FILE (nmpc-aria-bridge's --truth-csv: t,x,y,theta,...), its\n"
    "body --yield-size L,W (default 1.2,0.8, a Seekur Jr.) grown by 0.1 m, reaches into that lane\n"
    "or within 0.25 m of its own body (a test prop reading the simulator's truth, not a sensor). Exits\n"
    "after --duration S of wall time (default: when killed). ARIA options: -remoteHost HOST\n"
    "-remoteRobotTcpPort PORT (the simulator's port for this robot).\n";

enum { kPlaced, kWaiting, kDriving, kYielding, kArrived };
const char* const kStates[] = {"placed", "waiting", "driving", "yielding", "arrived"};
constexpr double kHalfLength = 0.2555, kHalfWidth = 0.2;  // AMRISim's p3dx: size 0.511 x 0.4 m

std::atomic<bool> go{false};
void on_usr1(int) { go = true; }

double wall_now() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

std::vector<double> pair(const std::string& flag, const std::string& v) {
  const auto comma = v.find(',');
  std::size_t a = 0, b = 0;
  std::vector<double> out;
  try {
    if (comma == std::string::npos) throw std::invalid_argument("");
    out = {std::stod(v.substr(0, comma), &a), std::stod(v.substr(comma + 1), &b)};
  } catch (const std::exception&) {
    throw std::runtime_error(flag + " " + v + ": expected X,Y in metres");
  }
  if (a != comma || b != v.size() - comma - 1 || !std::isfinite(out[0]) || !std::isfinite(out[1]))
    throw std::runtime_error(flag + " " + v + ": expected X,Y in metres");
  return out;
}

// The other robot's true pose from the last complete row of a CSV another process is writing
// (nmpc-aria-bridge's --truth-csv: t,x,y,theta,...); the file may not exist yet.
class TruthTail {
 public:
  explicit TruthTail(std::string path) : path_(std::move(path)) {}
  ~TruthTail() {
    if (f_) std::fclose(f_);
  }
  // Reads what was appended since the last call; true once a pose has been read.
  bool poll(double& x, double& y, double& th) {
    if (!f_) f_ = std::fopen(path_.c_str(), "r");
    if (f_) {
      char buf[4096];
      std::size_t n;
      while ((n = std::fread(buf, 1, sizeof buf, f_)) > 0) pending_.append(buf, n);
      std::clearerr(f_);
      std::size_t nl;
      while ((nl = pending_.find('\n')) != std::string::npos) {
        double t, a, b, c;
        if (std::sscanf(pending_.c_str(), "%lf,%lf,%lf,%lf", &t, &a, &b, &c) == 4 && std::isfinite(a) &&
            std::isfinite(b) && std::isfinite(c))
          x_ = a, y_ = b, th_ = c, valid_ = true;
        pending_.erase(0, nl + 1);
      }
    }
    x = x_, y = y_, th = th_;
    return valid_;
  }

 private:
  std::string path_;
  FILE* f_ = nullptr;
  std::string pending_;
  double x_ = 0, y_ = 0, th_ = 0;
  bool valid_ = false;
};

// Whether two convex polygons overlap (separating axes).
bool overlap(const std::vector<std::array<double, 2>>& a, const std::vector<std::array<double, 2>>& b) {
  for (const auto* p : {&a, &b}) {
    const auto& q = *p;
    for (std::size_t i = 0; i < q.size(); ++i) {
      const auto& u = q[i];
      const auto& v = q[(i + 1) % q.size()];
      const double nx = v[1] - u[1], ny = u[0] - v[0];
      double amin = 1e300, amax = -1e300, bmin = 1e300, bmax = -1e300;
      for (const auto& c : a) amin = std::min(amin, nx * c[0] + ny * c[1]), amax = std::max(amax, nx * c[0] + ny * c[1]);
      for (const auto& c : b) bmin = std::min(bmin, nx * c[0] + ny * c[1]), bmax = std::max(bmax, nx * c[0] + ny * c[1]);
      if (amax < bmin || bmax < amin) return false;
    }
  }
  return true;
}

std::vector<std::array<double, 2>> rectangle(double x, double y, double th, double hl, double hw) {
  const double c = std::cos(th), s = std::sin(th);
  std::vector<std::array<double, 2>> out;
  for (const auto& [bx, by] : {std::array<double, 2>{-hl, hw}, {hl, hw}, {hl, -hw}, {-hl, -hw}})
    out.push_back({x + c * bx - s * by, y + s * bx + c * by});
  return out;
}

class Crosser {
 public:
  Crosser(ArRobot& r, std::vector<double> from, std::vector<double> to, double speed, double yield_m, FILE* csv,
          TruthTail* other, std::vector<double> other_size)
      : robot_(r), from_(from), to_(to), speed_(speed), yield_m_(yield_m), csv_(csv), other_(other),
        other_size_(other_size), simstat_(this, &Crosser::on_packet),
        sip_(this, &Crosser::on_sip) {
    heading_ = std::atan2(to_[1] - from_[1], to_[0] - from_[0]);
    length_ = std::hypot(to_[1] - from_[1], to_[0] - from_[0]);
    robot_.addPacketHandler(&simstat_, ArListPos::FIRST);
  }

  void place() {
    robot_.comInt(ArCommands::SIM_STAT, 2);
    ArRobotPacket pkt;
    pkt.setID(ArCommands::SIM_SET_POSE);
    pkt.uByteToBuf(0);
    pkt.byte4ToBuf(static_cast<std::int32_t>(std::lround(from_[0] * 1000.0)));
    pkt.byte4ToBuf(static_cast<std::int32_t>(std::lround(from_[1] * 1000.0)));
    pkt.byte4ToBuf(static_cast<std::int32_t>(std::lround(heading_ / kDeg)));
    pkt.finalizePacket();
    robot_.getDeviceConnection()->write(pkt.getBuf(), pkt.getLength());
    robot_.lock();
    robot_.addSensorInterpTask("nmpc-crosser", 10, &sip_);
    robot_.unlock();
  }

  // Main thread: wait for the start signal, drive, stop at the end of the line.
  void run(double duration_s, double t0) {
    while (!go && (duration_s <= 0 || wall_now() - t0 < duration_s)) ArUtil::sleep(20);
    if (go) {
      std::printf("nmpc-aria-crosser: go\n");
      std::fflush(stdout);
      state_ = kDriving;
    }
    while (duration_s <= 0 || wall_now() - t0 < duration_s) {
      double along, mx, my, mth;
      {
        std::lock_guard<std::mutex> l(m_);
        along = (x_ - from_[0]) * std::cos(heading_) + (y_ - from_[1]) * std::sin(heading_);
        mx = x_, my = y_, mth = th_;
      }
      // The other robot's true body (grown by 0.1 m) in its lane, from its centre to yield_m
      // beyond its front, its width + 8 cm a side, or within 0.25 m of its own body: it stands
      // (it does not drive on past a robot that close, which may move into its side).
      double ox, oy, oth;
      bool in_lane = false;
      if (other_ && other_->poll(ox, oy, oth)) {
        const double c = std::cos(mth), s = std::sin(mth), hw = kHalfWidth + 0.08, l = 0.5 * (kHalfLength + yield_m_);
        const auto them = rectangle(ox, oy, oth, 0.5 * other_size_[0] + 0.1, 0.5 * other_size_[1] + 0.1);
        in_lane = overlap(rectangle(mx + c * l, my + s * l, mth, l, hw), them) ||
                  overlap(rectangle(mx, my, mth, kHalfLength + 0.15, kHalfWidth + 0.15), them);
      }
      const int st = state_;
      if ((st == kDriving || st == kYielding) && along >= length_) {
        robot_.lock();
        robot_.setVel(0);
        robot_.unlock();
        state_ = kArrived;
        std::printf("nmpc-aria-crosser: arrived (%.3f m along)\n", along);
        std::fflush(stdout);
      } else if (st == kDriving || st == kYielding) {
        // Its lane ahead (robot frame, mm): from its front to yield_m beyond, its width + 8 cm a side.
        robot_.lock();
        const double near = robot_.checkRangeDevicesCurrentBox(kHalfLength * 1000.0, -(kHalfWidth + 0.08) * 1000.0,
                                                               (kHalfLength + yield_m_) * 1000.0,
                                                               (kHalfWidth + 0.08) * 1000.0);
        const bool blocked = in_lane || near < (kHalfLength + yield_m_) * 1000.0;
        robot_.setRotVel(0);
        robot_.setVel(blocked ? 0.0 : speed_ * 1000.0);
        robot_.unlock();
        if (blocked != (st == kYielding)) {
          state_ = blocked ? kYielding : kDriving;
          std::printf("nmpc-aria-crosser: %s (%.3f m along%s)\n", blocked ? "yielding" : "driving on", along,
                      in_lane ? ", the other robot's true body in its lane" : "");
          std::fflush(stdout);
        }
      }
      if (!robot_.isRunning()) return;
      ArUtil::sleep(20);
    }
  }

 private:
  bool on_packet(ArRobotPacket* p) {
    nmpc::bridge::SimPose sp;
    if (!nmpc::bridge::read_simstat(p, sp)) return false;
    std::lock_guard<std::mutex> l(m_);
    x_ = sp.x_m, y_ = sp.y_m, th_ = sp.theta_deg * kDeg, valid_ = true;
    return true;
  }

  void on_sip() {  // robot thread, every SIP
    std::lock_guard<std::mutex> l(m_);
    if (!valid_) return;
    if (state_ == kPlaced && std::hypot(x_ - from_[0], y_ - from_[1]) < 0.01) state_ = kWaiting;
    std::fprintf(csv_, "%.3f,%.4f,%.4f,%.4f,%.4f,%.4f,%s\n", wall_now(), x_, y_, th_, robot_.getVel() / 1000.0,
                 robot_.getRotVel() * kDeg, kStates[state_.load()]);
    std::fflush(csv_);
  }

  ArRobot& robot_;
  std::vector<double> from_, to_;
  double speed_, yield_m_, heading_ = 0, length_ = 0;
  FILE* csv_;
  TruthTail* other_;
  std::vector<double> other_size_;
  ArRetFunctor1C<bool, Crosser, ArRobotPacket*> simstat_;
  ArFunctorC<Crosser> sip_;
  std::mutex m_;
  double x_ = 0, y_ = 0, th_ = 0;
  bool valid_ = false;
  std::atomic<int> state_{kPlaced};
};

}  // namespace

int main(int argc, char** argv) {
  std::vector<double> from, to;
  double speed = 0, duration = 0, yield_m = 0.8;
  std::string csv_path, other_csv;
  std::vector<double> other_size{1.2, 0.8};
  std::vector<std::string> aria_args;
  try {
    for (int i = 1; i < argc; ++i) {
      const std::string a = argv[i];
      auto value = [&]() -> std::string {
        if (i + 1 >= argc) throw std::runtime_error(a + " needs a value");
        return argv[++i];
      };
      if (a == "--help" || a == "-h") {
        std::fputs(kUsage, stdout);
        return 0;
      } else if (a == "--from") from = pair(a, value());
      else if (a == "--to") to = pair(a, value());
      else if (a == "--speed") speed = std::stod(value());
      else if (a == "--duration") duration = std::stod(value());
      else if (a == "--yield-m") yield_m = std::stod(value());
      else if (a == "--truth-csv") csv_path = value();
      else if (a == "--yield-to-truth") other_csv = value();
      else if (a == "--yield-size") other_size = pair(a, value());
      else if (a.size() > 1 && a[0] == '-' && a[1] != '-') aria_args.push_back(a);
      else if (!aria_args.empty() && a[0] != '-') aria_args.push_back(a);
      else throw std::runtime_error("unknown option " + a);
    }
    if (from.empty() || to.empty() || csv_path.empty()) throw std::runtime_error("--from, --to and --truth-csv are needed");
    if (!(speed > 0 && speed <= 1)) throw std::runtime_error("--speed: expected 0 < V <= 1 m/s");
    if (!(yield_m > 0 && yield_m <= 5)) throw std::runtime_error("--yield-m: expected 0 < M <= 5 m");
    if (!(other_size[0] > 0 && other_size[1] > 0)) throw std::runtime_error("--yield-size: expected L,W > 0");
    if (std::hypot(to[0] - from[0], to[1] - from[1]) < 0.1) throw std::runtime_error("--to is less than 0.1 m from --from");
  } catch (const std::exception& e) {
    std::fprintf(stderr, "nmpc-aria-crosser: %s\n%s", e.what(), kUsage);
    return 2;
  }
  FILE* csv = std::fopen(csv_path.c_str(), "w");
  if (!csv) {
    std::fprintf(stderr, "nmpc-aria-crosser: %s: cannot open for writing\n", csv_path.c_str());
    return 2;
  }
  std::fputs("wall,x,y,theta,v,omega,state\n", csv);
  std::signal(SIGUSR1, on_usr1);
  Aria::init(Aria::SIGHANDLE_NONE);
  if (std::find(aria_args.begin(), aria_args.end(), "-connectLaser") == aria_args.end())
    aria_args.push_back("-connectLaser");
  std::vector<char*> aargv{argv[0]};
  for (auto& s : aria_args) aargv.push_back(s.data());
  int aargc = static_cast<int>(aargv.size());
  ArArgumentParser parser(&aargc, aargv.data());
  ArRobot robot;
  ArSonarDevice sonar;  // what it yields to: its sonar and its laser (AMRISim's p3dx has a SICK)
  robot.addRangeDevice(&sonar);
  ArRobotConnector connector(&parser, &robot);
  ArLaserConnector laser_connector(&parser, &robot, &connector);
  if (!connector.connectRobot()) {
    std::fprintf(stderr, "nmpc-aria-crosser: could not connect to the robot\n");
    Aria::exit(1);
  }
  if (!Aria::parseArgs() || !parser.checkHelpAndWarnUnparsed()) Aria::exit(2);
  if (!laser_connector.connectLasers()) {
    std::fprintf(stderr, "nmpc-aria-crosser: could not connect the robot's laser (it yields to what its laser sees)\n");
    Aria::exit(1);
  }
  const double t0 = wall_now();
  TruthTail other(other_csv);
  Crosser c(robot, from, to, speed, yield_m, csv, other_csv.empty() ? nullptr : &other, other_size);
  robot.enableMotors();
  c.place();
  robot.runAsync(true);
  c.run(duration, t0);
  robot.lock();
  robot.setVel(0);
  robot.unlock();
  ArUtil::sleep(300);
  robot.stopRunning();
  robot.waitForRunExit();
  std::fclose(csv);
  Aria::exit(0);
  return 0;
}
