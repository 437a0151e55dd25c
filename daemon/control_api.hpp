// Control API: JSON lines over TCP, one reply line per request line.
//
//   accept ──> session: read line (<= 64 KiB) ──> handler ──> write reply ──> read ...
//
// A line over the limit gets an error reply and is skipped; at most
// kMaxSessions clients at once (more are answered with an error and closed).
#pragma once

#include <boost/asio.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <deque>
#include <functional>
#include <memory>
#include <string>

namespace nmpc {

class ControlServer {
 public:
  struct Reply {
    std::string text;      // one JSON line, without the LF
    bool refused = false;  // the request had a wrong or missing token
  };
  using Handler = std::function<Reply(const std::string& request)>;
  static constexpr std::size_t kMaxLine = 64 * 1024;
  static constexpr int kMaxSessions = 64;
  // Guessing the token costs time: a refused reply (wrong token) waits
  // 0.1 s x 2^(k-1), at most 2 s, k = refusals on all connections in the last
  // 60 s; a connection is closed after kMaxRefused refusals. Accepted requests
  // (the operator's stop) are never delayed.
  static constexpr int kMaxRefused = 8;
  static double refusal_delay_s(int recent) { return std::min(2.0, 0.1 * std::pow(2.0, recent - 1)); }

  ControlServer(boost::asio::io_context& io, const std::string& host, int port, Handler handler);
  void stop();
  unsigned short port() const { return acceptor_.local_endpoint().port(); }

 private:
  class Session;
  void accept();

  boost::asio::ip::tcp::acceptor acceptor_;
  boost::asio::steady_timer retry_;  // after an accept error
  Handler handler_;
  bool stopped_ = false;
  std::shared_ptr<int> sessions_ = std::make_shared<int>(0);  // live session count
  // Times of refused requests in the last 60 s, over all sessions.
  std::shared_ptr<std::deque<std::chrono::steady_clock::time_point>> refusals_ =
      std::make_shared<std::deque<std::chrono::steady_clock::time_point>>();
};

}  // namespace nmpc
