// The protocol-v1 side of a robot bridge, without ARIA: a TCP server for nmpcd
// that sends STATUS and applies what comes back to a Drive.
//
//   listen ──accept──> session (a newer connection replaces the older one)
//   session:  publish(sample) ─> "STATUS t x y θ v ω" (only while connected)
//             read loop: bytes -> protocol::LineBuffer -> on_line
//               CMD t v ω         answers STATUS t: drive.command (clipped to the bounds)
//               SKIP t            answers STATUS t: no new command, the last one goes on
//               STOP superseded   (protocol before SKIP) same as SKIP for the oldest open STATUS
//               STOP <other> t    drive.stop; answers STATUS t (and older open ones)
//               STOP <other>      unsolicited: drive.stop, answers no STATUS
//             reply timer: a STATUS not answered within reply_timeout_s -> drive.stop
//             hold timer:  the last CMD is applied for at most hold_s (SKIP does not renew it)
//             EOF / error  -> drive.stop, wait for the next connection
//
// One thread (the io_context's) runs everything; publish() may be called from
// any thread (it posts). Every handler starts with `if (closed_) return;`.
#pragma once

#include <boost/asio.hpp>

#include <array>
#include <atomic>
#include <deque>
#include <functional>
#include <string>

#include "protocol/robot_link.hpp"

namespace nmpc::bridge {

// One measurement of the robot: robot time (s), pose (m, rad), measured v (m/s), ω (rad/s).
struct Sample {
  double t, x, y, theta, v, omega;
};

// What the link does to the robot. Called on the io thread.
class Drive {
 public:
  virtual ~Drive() = default;
  virtual void command(double v_mps, double omega_radps) = 0;
  virtual void stop(const std::string& why) = 0;
};

struct LinkSettings {
  std::string host = "127.0.0.1";
  int port = 7272;               // 0: any free port (tests)
  double reply_timeout_s = 0.25; // a STATUS unanswered this long: stop (protocol v1: by dt at the latest)
  double hold_s = 0.75;          // the last CMD acts at most this long without a newer one
  std::array<double, 2> v_mps{-0.3, 0.6}, omega_radps{-0.7, 0.7};  // commands are clipped to these
  bool scans = false;            // a laser: SUBSCRIBE scan is honoured (protocol.md, "Scans")
};

// What happened on the link, for logs, scoring and tests.
struct LinkCounters {
  long connections = 0, disconnects = 0, statuses = 0, cmds = 0, skips = 0, stops = 0, missed_replies = 0,
       hold_expired = 0, late_or_unknown = 0, out_of_bounds = 0, bad_lines = 0, scans = 0;
  std::string last_stop_reason;
};

class Link {
 public:
  // Why the drive was last told something: "cmd", "skip", "stop", "missed", "hold", "disconnect".
  using Event = std::function<void(const std::string& what, double v_mps, double omega_radps)>;

  Link(boost::asio::io_context& io, LinkSettings s, Drive& drive, Event on_event = {});
  ~Link();

  int port() const { return port_; }
  bool connected() const { return connected_; }  // any thread
  const LinkCounters& counters() const { return n_; }

  // Thread-safe: sends STATUS for this sample if nmpcd is connected (t must increase).
  void publish(const Sample& s);
  // Thread-safe: sends this SCAN if nmpcd asked for scans on this connection
  // (SUBSCRIBE scan); publish it before the STATUS of the same cycle.
  void publish_scan(const protocol::Scan& s);
  bool scans_wanted() const { return scans_wanted_; }  // any thread
  // Stops the drive, closes everything (io thread or before io.run()).
  void close(const std::string& why);

 private:
  void accept();
  void read(int session);
  void on_line(const std::string& line);
  void send_status(const Sample& s);
  void answered(double t, const char* what);
  bool answer_oldest();
  void arm_reply_timer();
  void arm_hold_timer();
  void apply(double v, double omega);
  void stop_drive(const std::string& why, const char* event);
  void disconnect(const std::string& why);

  boost::asio::io_context& io_;
  LinkSettings s_;
  Drive& drive_;
  Event on_event_;
  boost::asio::ip::tcp::acceptor acceptor_;
  boost::asio::ip::tcp::socket socket_;
  boost::asio::steady_timer reply_timer_, hold_timer_;
  int port_ = 0, session_ = 0;
  bool closed_ = false, moving_ = false;
  std::atomic<bool> connected_{false};
  std::atomic<bool> scans_wanted_{false};  // SUBSCRIBE scan on this connection
  struct Open {
    double t;
    boost::asio::steady_timer::time_point sent;
  };
  std::deque<Open> open_;  // STATUS lines sent and not yet answered, oldest first (bounded)
  protocol::LineBuffer lines_;
  char buf_[4096];
  LinkCounters n_;
};

}  // namespace nmpc::bridge
