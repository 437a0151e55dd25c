#include "daemon/control_api.hpp"

#include "protocol/robot_link.hpp"

#include <spdlog/spdlog.h>

namespace nmpc {

namespace asio = boost::asio;
using asio::ip::tcp;

class ControlServer::Session : public std::enable_shared_from_this<ControlServer::Session> {
 public:
  Session(tcp::socket s, Handler& h, std::shared_ptr<int> count)
      : socket_(std::move(s)), handler_(h), count_(std::move(count)) {
    ++*count_;
  }
  ~Session() { --*count_; }

  void start() { read(); }

 private:
  void read() {
    auto self = shared_from_this();
    socket_.async_read_some(asio::buffer(buf_), [this, self](boost::system::error_code ec, std::size_t n) {
      if (ec) return;  // closed: the session ends with its last handler
      lines_.feed(buf_, n, [this](const protocol::LineBuffer::Line& l) {
        if (l.too_long)
          reply_ += R"({"ok": false, "error": "request longer than 65535 bytes"})" "\n";
        else if (!l.text.empty())
          reply_ += handler_(l.text) + "\n";
      });
      if (reply_.empty()) {
        read();
        return;
      }
      // One write at a time, then read again: a client that does not read its
      // replies stops being read, so its replies cannot pile up.
      out_.swap(reply_);
      reply_.clear();
      asio::async_write(socket_, asio::buffer(out_), [this, self](boost::system::error_code ec2, std::size_t) {
        if (!ec2) read();
      });
    });
  }

  tcp::socket socket_;
  Handler& handler_;
  std::shared_ptr<int> count_;
  char buf_[4096];
  protocol::LineBuffer lines_{kMaxLine};
  std::string reply_, out_;
};

ControlServer::ControlServer(asio::io_context& io, const std::string& host, int port, Handler handler)
    : acceptor_(io), retry_(io), handler_(std::move(handler)) {
  const tcp::endpoint ep(asio::ip::make_address(host), static_cast<unsigned short>(port));
  acceptor_.open(ep.protocol());
  acceptor_.set_option(tcp::acceptor::reuse_address(true));
  acceptor_.bind(ep);
  acceptor_.listen();
  accept();
}

void ControlServer::accept() {
  acceptor_.async_accept([this](boost::system::error_code ec, tcp::socket s) {
    if (stopped_) return;
    if (!ec) {
      if (*sessions_ >= kMaxSessions) {
        const std::string msg = R"({"ok": false, "error": "too many control clients"})" "\n";
        boost::system::error_code ignored;
        s.non_blocking(true, ignored);
        asio::write(s, asio::buffer(msg), ignored);
        s.close(ignored);
      } else {
        std::make_shared<Session>(std::move(s), handler_, sessions_)->start();
      }
    } else {
      // Keep accepting after errors (EMFILE, ECONNABORTED, ...), but not in a
      // tight loop: a persistent one would otherwise spin the control thread.
      spdlog::warn("control: accept failed: {}; retrying in 100 ms", ec.message());
      retry_.expires_after(std::chrono::milliseconds(100));
      retry_.async_wait([this](boost::system::error_code e) {
        if (!e && !stopped_) accept();
      });
      return;
    }
    accept();
  });
}

void ControlServer::stop() {
  stopped_ = true;
  boost::system::error_code ec;
  acceptor_.close(ec);
  retry_.cancel();
}

}  // namespace nmpc
