#include "daemon/robot_link.hpp"

#include "solver/world.hpp"

#include <spdlog/spdlog.h>

#include <chrono>
#include <cmath>

#include "protocol/seconds.hpp"

namespace nmpc {

namespace asio = boost::asio;
using asio::ip::tcp;

namespace {
constexpr double kBackoffMin_s = 0.2, kBackoffMax_s = 5.0;
constexpr std::size_t kMaxQueuedBytes = 64 * 1024;  // a bridge that does not read is dropped
// Real time: a robot's clock runs at the wall clock's rate, so its t may run
// ahead of the wall time since the previous STATUS only by the jitter of its
// sending (a batch that waited in a buffer). A larger jump (a corrupt t such as
// 1e300) is refused: accepted, it would make every later STATUS "not after" it.
// A clock that really stepped (or a bridge that dropped the lines of a stall)
// goes on from the new time: kJumpConfirm refused lines in a row that agree
// with each other (each within the lead of the one before) are its new time,
// and the link takes it from the last of them.
// The same rule lets a connection recover from a corrupt t that was accepted
// (its first STATUS, or any in lockstep, where no lead is checked): the lines
// after it are "not increasing" until kJumpConfirm of them agree.
constexpr int kJumpConfirm = 3;
// No robot clock reads more than kMaxTime_s (world.hpp: the one range of
// every time key, obstacle stamps included): beyond it a t (1e300) is corrupt.
constexpr double kMaxRobotTime_s = kMaxTime_s;
}  // namespace

RobotLink::RobotLink(asio::io_context& io, std::string host, int port, double status_timeout_s, bool lockstep,
                     StatusHandler on_status)
    : io_(io),
      host_(std::move(host)),
      port_(port),
      status_timeout_s_(status_timeout_s),
      lockstep_(lockstep),
      on_status_(std::move(on_status)),
      socket_(io),
      resolver_(io),
      reconnect_timer_(io),
      watchdog_(io) {}

void RobotLink::start() { connect(); }

void RobotLink::connect() {
  if (stopped_) return;
  resolver_.async_resolve(host_, std::to_string(port_), [this](boost::system::error_code ec, tcp::resolver::results_type eps) {
    if (stopped_) return;
    if (ec) {
      spdlog::warn("robot link: cannot resolve {}:{}: {}", host_, port_, ec.message());
      schedule_reconnect();
      return;
    }
    asio::async_connect(socket_, eps, [this](boost::system::error_code ec2, const tcp::endpoint&) {
      if (stopped_) return;
      if (ec2) {
        spdlog::debug("robot link: connect to {}:{} failed: {}", host_, port_, ec2.message());
        boost::system::error_code ignored;
        socket_.close(ignored);
        schedule_reconnect();
        return;
      }
      on_connected();
    });
  });
}

void RobotLink::schedule_reconnect() {
  if (stopped_) return;
  reconnect_timer_.expires_after(seconds(backoff_s_));
  backoff_s_ = std::min(2.0 * backoff_s_, kBackoffMax_s);
  reconnect_timer_.async_wait([this](boost::system::error_code ec) {
    if (stopped_ || ec) return;
    connect();
  });
}

void RobotLink::on_connected() {
  // On loopback, connecting to a free port in the ephemeral range can pick that
  // same port locally and connect the socket to itself (TCP simultaneous open).
  boost::system::error_code le, re;
  if (socket_.local_endpoint(le) == socket_.remote_endpoint(re) && !le && !re) {
    spdlog::debug("robot link: self-connection to {}:{} discarded", host_, port_);
    socket_.close(le);
    schedule_reconnect();
    return;
  }
  connected_ = true;
  ++connections_;
  backoff_s_ = kBackoffMin_s;
  have_t_ = false;  // a reconnected robot may have restarted its clock
  jumps_ = 0;
  stale_sent_ = false;
  lines_.clear();
  pending_ = false;
  boost::system::error_code ec;
  socket_.set_option(tcp::no_delay(true), ec);
  spdlog::info("robot link: connected to {}:{}", host_, port_);
  send(protocol::kHello);
  if (on_scan_) send(protocol::kSubscribeScan);
  arm_watchdog();
  read();
}

void RobotLink::read() {
  socket_.async_read_some(asio::buffer(read_buf_), [this](boost::system::error_code ec, std::size_t n) {
    if (stopped_) return;
    if (ec) {
      drop(ec == asio::error::eof ? "bridge closed the connection" : ec.message());
      return;
    }
    lines_.feed(read_buf_, n, [this](const protocol::LineBuffer::Line& l) { on_line(l); });
    // Solve only for the newest STATUS of what arrived together: the older
    // ones were answered "SKIP <t>" as they were overtaken.
    if (pending_ && connected_) {
      pending_ = false;
      on_status_(pending_status_);
    }
    if (connected_) read();
  });
}

void RobotLink::on_line(const protocol::LineBuffer::Line& line) {
  if (!connected_) return;
  auto reject = [this](const std::string& reason, const std::string& text) {
    spdlog::warn("robot link: rejected line: {} ({})", reason, text);
    send(protocol::format_err(reason, text));
    send_own_stop("bad_status");
  };
  if (line.too_long) {
    reject("too_long", "line longer than 8192 bytes (a SCAN; any other line: 256)");
    return;
  }
  const protocol::BridgeMessage m = protocol::parse_bridge_line(line.text);
  if (std::holds_alternative<protocol::Empty>(m)) return;
  if (const auto* bad = std::get_if<protocol::Invalid>(&m)) {
    if (bad->reason.rfind("scan_", 0) == 0) refuse_scan(bad->reason, bad->text);
    else reject(bad->reason, bad->text);
    return;
  }
  if (const auto* scan = std::get_if<protocol::Scan>(&m)) {
    if (!on_scan_) {
      refuse_scan("scan_unasked", "SCAN without SUBSCRIBE scan (this nmpcd has no perception section)");
    } else if (!(std::fabs(scan->t) <= kMaxRobotTime_s)) {
      refuse_scan("scan_t", fmt::format("SCAN t {} is beyond {:g} s: not a robot clock", scan->t, kMaxRobotTime_s));
    } else if (!(std::fabs(scan->x) <= kMaxCoordinate_m && std::fabs(scan->y) <= kMaxCoordinate_m &&
                 std::fabs(scan->lx) <= 100.0 && std::fabs(scan->ly) <= 100.0 && std::fabs(scan->theta) <= 1e3 &&
                 std::fabs(scan->ltheta) <= 1e3 && std::fabs(scan->a0) <= 1e3)) {
      refuse_scan("scan_pose", fmt::format("SCAN pose ({}, {}, {}) / laser ({}, {}, {}) / a0 {} out of range", scan->x,
                                           scan->y, scan->theta, scan->lx, scan->ly, scan->ltheta, scan->a0));
    } else {
      on_scan_(*scan);
    }
    return;
  }
  const protocol::Status& s = std::get<protocol::Status>(m);
  const auto now = std::chrono::steady_clock::now();
  auto lead_ok = [&](double t_before, std::chrono::steady_clock::time_point arrived) {
    return s.t - t_before <= std::chrono::duration<double>(now - arrived).count() + RobotLink::kMaxClockLead_s;
  };
  // A t refused for its time alone: true (refused) until it is the
  // kJumpConfirm-th in a row that agrees with the one before (after it, and
  // in real time within the lead of it): then the clock stepped, and the
  // link goes on from this t. To go back to a t before the newest, lines in
  // real time must also have come at the pace of their clock (at least half
  // as fast, measured from the first line of the run, so that a bridge that
  // writes two lines at a time still agrees): a bridge that re-sends a buffer
  // of old lines sends them in a burst, and old poses are never taken as the
  // newest.
  auto refuse_time = [&](const char* reason, const std::string& text) {
    const bool back = s.t <= last_t_;
    const double wall = std::chrono::duration<double>(now - run_arrival_).count();
    const bool agrees = jumps_ > 0 && s.t > jump_t_ &&
                        (lockstep_ || (lead_ok(jump_t_, jump_arrival_) && (!back || wall >= 0.5 * (s.t - run_t_))));
    jumps_ = agrees ? jumps_ + 1 : 1;
    if (!agrees) {
      run_t_ = s.t;
      run_arrival_ = now;
    }
    jump_t_ = s.t;
    jump_arrival_ = now;
    if (jumps_ < kJumpConfirm) {
      reject(reason, text);
      return true;
    }
    spdlog::warn("robot link: the robot's clock stepped from t {} to {} ({} statuses in a row agree): going on from t {}",
                 last_t_, s.t_text, kJumpConfirm, s.t_text);
    return false;
  };
  if (have_t_ && !(s.t > last_t_)) {
    if (refuse_time("t_not_increasing", "t " + s.t_text + " is not after the previous status")) return;
  } else if (have_t_ && !lockstep_ && !lead_ok(last_t_, last_t_arrival_)) {
    if (refuse_time("t_jump", fmt::format("t {} is {:.3g} s after the previous status, which arrived {:.3f} s ago",
                                          s.t_text, s.t - last_t_,
                                          std::chrono::duration<double>(now - last_t_arrival_).count())))
      return;
  }
  // A connection's first t, or any in lockstep (no lead is checked), so large
  // that it cannot be the robot's clock, is never taken as the newest.
  if (!(std::fabs(s.t) <= kMaxRobotTime_s)) {
    reject("t_range", fmt::format("t {} is beyond {:g} s: not a robot clock", s.t_text, kMaxRobotTime_s));
    return;
  }
  // A measured velocity far beyond what the robot is ever commanded is a
  // corrupt line: it would be the start of the check's prediction and of the
  // next command's rate limit (a brake ramped down from 1e6 m/s is no brake).
  if (!(std::fabs(s.v) <= max_v_ && std::fabs(s.omega) <= max_omega_)) {
    reject("v_range", fmt::format("v {} / omega {} beyond {:g} m/s / {:g} rad/s: not this robot's velocity",
                                  s.v, s.omega, max_v_, max_omega_));
    return;
  }
  jumps_ = 0;
  have_t_ = true;
  last_t_ = s.t;
  last_t_arrival_ = now;
  stale_sent_ = false;
  if (!lockstep_) arm_watchdog();  // lockstep: nmpcd owes the reply; armed again when it is sent
  if (on_arrival_) on_arrival_();  // the owner's older STATUS is answered first
  if (pending_) send(protocol::format_skip(pending_status_.t_text));
  pending_status_ = s;
  pending_ = true;
}

void RobotLink::refuse_scan(const std::string& reason, const std::string& text) {
  ++scans_refused_;
  last_scan_error_ = reason + ": " + text;
  // The first, then every 100th: a broken laser does not flood the log.
  if (scans_refused_ == 1 || scans_refused_ % 100 == 0)
    spdlog::warn("robot link: refused scan ({} so far): {} ({})", scans_refused_, reason, text);
  send(protocol::format_err(reason, text));
}

void RobotLink::arm_watchdog() {
  watchdog_.expires_after(seconds(status_timeout_s_));
  watchdog_.async_wait([this](boost::system::error_code ec) {
    if (stopped_ || ec || !connected_ || stale_sent_) return;
    stale_sent_ = true;
    spdlog::warn("robot link: no valid STATUS for {:.3f} s: sent STOP stale", status_timeout_s_);
    send_own_stop("stale");
  });
}

void RobotLink::send_own_stop(const char* reason) {
  if (!connected_) return;
  const std::string line = protocol::format_stop(reason);
  send(line);
  if (on_own_stop_ && connected_) on_own_stop_(line);
}

void RobotLink::awaiting_reply() {
  if (lockstep_) watchdog_.cancel();
}

void RobotLink::reply(std::string line) {
  send(std::move(line));
  if (lockstep_ && connected_) arm_watchdog();
}

void RobotLink::send(std::string line) {
  if (!connected_) return;
  queued_bytes_ += line.size();
  write_queue_.push_back(std::move(line));
  if (queued_bytes_ > kMaxQueuedBytes) {
    drop("bridge is not reading (write queue over 64 KiB)");
    return;
  }
  if (!writing_) write_next();
}

void RobotLink::write_next() {
  if (write_queue_.empty() || !connected_) {
    writing_ = false;
    return;
  }
  writing_ = true;
  asio::async_write(socket_, asio::buffer(write_queue_.front()), [this](boost::system::error_code ec, std::size_t) {
    if (stopped_) return;
    if (ec) {
      writing_ = false;
      drop("write failed: " + ec.message());
      return;
    }
    if (!write_queue_.empty()) {
      queued_bytes_ -= write_queue_.front().size();
      write_queue_.pop_front();
    }
    write_next();
  });
}

void RobotLink::drop(const std::string& why) {
  if (!connected_) return;
  spdlog::warn("robot link: connection to {}:{} lost: {}; reconnecting", host_, port_, why);
  connected_ = false;
  boost::system::error_code ec;
  socket_.close(ec);
  watchdog_.cancel();
  write_queue_.clear();
  queued_bytes_ = 0;
  writing_ = false;  // the pending write completes with operation_aborted
  schedule_reconnect();
}

void RobotLink::shutdown(const std::string& reason) {
  if (stopped_) return;
  if (connected_) {
    // Immediate write of the final STOP. The socket is put in non-blocking
    // mode, so a bridge that does not read cannot hold the shutdown: the line
    // is then lost and the log says so.
    const std::string line = protocol::format_stop(reason);
    boost::system::error_code ec;
    socket_.non_blocking(true, ec);
    asio::write(socket_, asio::buffer(line), ec);
    if (ec) spdlog::warn("robot link: could not send STOP {}: {}", reason, ec.message());
    else spdlog::info("robot link: sent STOP {}", reason);
  }
  stopped_ = true;
  connected_ = false;
  boost::system::error_code ec;
  socket_.close(ec);
  reconnect_timer_.cancel();
  watchdog_.cancel();
  resolver_.cancel();
}

}  // namespace nmpc
