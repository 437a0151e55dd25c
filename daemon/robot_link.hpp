// nmpcd's side of the robot link: a TCP client to the robot bridge.
//
//   connect ──ok──> send HELLO, read loop ──EOF/error──> close ──backoff──> connect
//      └─fail──> backoff (0.2 s doubling to 5 s) ──> connect
//   read loop: bytes -> LineBuffer -> on_line -> on_status (the newest valid
//              STATUS of what was read together; each older one is answered
//              "SKIP <t>"); the owner answers it later with reply()
//   writes:    bounded write queue
//   own STOPs: stale and bad_status, reported to the owner as they are queued
//   watchdog:  realtime: no valid STATUS for status_timeout_s -> "STOP stale"
//              once; lockstep: the time runs from nmpcd's last reply, since
//              the simulator waits for it
//
// Every handler starts with `if (stopped_) return;`. One thread (the
// io_context's) runs everything, so no locks.
#pragma once

#include <boost/asio.hpp>
#include <chrono>

#include <deque>
#include <limits>
#include <functional>
#include <string>

#include "protocol/robot_link.hpp"

namespace nmpc {

class RobotLink {
 public:
  // Takes one valid STATUS (t already checked increasing); the owner answers
  // it with exactly one reply() on the same connection.
  using StatusHandler = std::function<void(const protocol::Status&)>;
  // In real time a STATUS t may run ahead of the previous one by the wall
  // time between them plus this, before it is refused as t_jump.
  static constexpr double kMaxClockLead_s = 1.0;

  RobotLink(boost::asio::io_context& io, std::string host, int port, double status_timeout_s, bool lockstep,
            StatusHandler on_status);

  // Called for every valid STATUS as it arrives, before anything is sent for
  // it: the owner answers a STATUS it still holds (SKIP), so replies keep the
  // order of the STATUS lines.
  void on_arrival(std::function<void()> f) { on_arrival_ = std::move(f); }
  // Called with every STOP the link sends of its own accord (stale,
  // bad_status) as it is queued, so that the owner records it in the order
  // the lines go out (a CMD queued after it is what the robot runs).
  void on_own_stop(std::function<void(const std::string& line)> f) { on_own_stop_ = std::move(f); }
  // Scans (protocol.md, "Scans"): with a handler, every connection asks the
  // bridge for them (SUBSCRIBE scan after HELLO) and each SCAN line of sane
  // numbers goes to it as it is read. A malformed SCAN is answered ERR (no STOP:
  // the STATUS stream is not at fault) and counted.
  void on_scan(std::function<void(const protocol::Scan&)> f) { on_scan_ = std::move(f); }
  long scans_refused() const { return scans_refused_; }
  const std::string& last_scan_error() const { return last_scan_error_; }

  // STATUS lines whose |v| or |omega| is beyond these are refused as corrupt
  // (ERR v_range); the owner sets them from the robot's command bounds.
  void set_velocity_limits(double max_v, double max_omega) {
    max_v_ = max_v;
    max_omega_ = max_omega;
  }

  void start();
  // The answer to the last STATUS handed out (a CMD, SKIP or STOP line).
  void reply(std::string line);
  // A line nmpcd sends of its own accord (e.g. STOP operator).
  void send(std::string line);
  // A STATUS waits for its reply: with the lockstep clock the watchdog waits too.
  void awaiting_reply();
  // Sends "STOP <reason>" now (blocking, short timeout) if connected, then stops.
  void shutdown(const std::string& reason);

  bool connected() const { return connected_; }
  // Counts connections; a reply is for the connection its STATUS came on.
  int connections() const { return connections_; }

 private:
  void connect();
  void schedule_reconnect();
  void on_connected();
  void read();
  void on_line(const protocol::LineBuffer::Line& line);
  void write_next();
  void drop(const std::string& why);
  void arm_watchdog();
  void send_own_stop(const char* reason);

  boost::asio::io_context& io_;
  std::string host_;
  int port_;
  double status_timeout_s_;
  bool lockstep_;
  StatusHandler on_status_;
  std::function<void()> on_arrival_;
  std::function<void(const std::string&)> on_own_stop_;
  std::function<void(const protocol::Scan&)> on_scan_;
  long scans_refused_ = 0;
  std::string last_scan_error_;
  void refuse_scan(const std::string& reason, const std::string& text);

  boost::asio::ip::tcp::socket socket_;
  boost::asio::ip::tcp::resolver resolver_;
  boost::asio::steady_timer reconnect_timer_, watchdog_;
  double backoff_s_ = 0.2;
  bool stopped_ = false;
  bool connected_ = false;
  int connections_ = 0;
  bool stale_sent_ = false;
  double max_v_ = std::numeric_limits<double>::infinity(), max_omega_ = std::numeric_limits<double>::infinity();
  bool have_t_ = false;
  double last_t_ = 0.0;
  std::chrono::steady_clock::time_point last_t_arrival_;  // when the STATUS with last_t_ arrived
  int jumps_ = 0;  // refused t_jump / t_not_increasing lines in a row that agree with each other (a stepped clock)
  double jump_t_ = 0.0;  // the last of them, and when it arrived
  std::chrono::steady_clock::time_point jump_arrival_;
  double run_t_ = 0.0;  // the first of them, and when it arrived (the pace is measured from it)
  std::chrono::steady_clock::time_point run_arrival_;
  protocol::LineBuffer lines_{protocol::kMaxScanLine};  // a SCAN's bound; any other line: kMaxLine
  bool pending_ = false;  // a valid STATUS of the current read awaits its solve
  protocol::Status pending_status_;
  char read_buf_[4096];
  std::deque<std::string> write_queue_;
  std::size_t queued_bytes_ = 0;
  bool writing_ = false;
};

}  // namespace nmpc
