// Control API: JSON lines over TCP, one reply line per request line.
//
//   accept ──> session: read line (<= 64 KiB) ──> handler ──> write reply ──> read ...
//
// A line over the limit gets an error reply and is skipped; at most
// kMaxSessions clients at once (more are answered with an error and closed).
#pragma once

#include <boost/asio.hpp>

#include <functional>
#include <memory>
#include <string>

namespace nmpc {

class ControlServer {
 public:
  using Handler = std::function<std::string(const std::string& request)>;
  static constexpr std::size_t kMaxLine = 64 * 1024;
  static constexpr int kMaxSessions = 64;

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
};

}  // namespace nmpc
