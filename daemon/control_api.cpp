#include "daemon/control_api.hpp"

#include "protocol/robot_link.hpp"

#include <spdlog/spdlog.h>

namespace nmpc {

namespace asio = boost::asio;
using asio::ip::tcp;

class ControlServer::Session : public std::enable_shared_from_this<ControlServer::Session> {
 public:
  using Refusals = std::deque<std::chrono::steady_clock::time_point>;
  Session(tcp::socket s, Handler& h, std::shared_ptr<int> count, std::shared_ptr<Refusals> refusals)
      : socket_(std::move(s)),
        delay_(socket_.get_executor()),
        handler_(h),
        count_(std::move(count)),
        refusals_(std::move(refusals)) {
    ++*count_;
  }
  ~Session() { --*count_; }

  void start() { read(); }

 private:
  void read() {
    auto self = shared_from_this();
    socket_.async_read_some(asio::buffer(buf_), [this, self](boost::system::error_code ec, std::size_t n) {
      if (ec) return;  // closed: the session ends with its last handler
      const int refused_before = refused_;
      lines_.feed(buf_, n, [this](const protocol::LineBuffer::Line& l) {
        if (l.too_long) {
          reply_ += R"({"ok": false, "error": "request longer than 65535 bytes"})" "\n";
        } else if (!l.text.empty() && refused_ < kMaxRefused) {
          Reply r = handler_(l.text);
          reply_ += r.text + "\n";
          if (r.refused) {
            ++refused_;
            refusals_->push_back(std::chrono::steady_clock::now());
          }
        }
      });
      if (reply_.empty()) {
        read();
        return;
      }
      if (refused_ == refused_before) {
        write();
        return;
      }
      // Wrong tokens: answer late, and hang up after kMaxRefused (guessing costs time).
      if (refused_ >= kMaxRefused) spdlog::warn("control: {} requests with a wrong token: disconnecting the client", refused_);
      const auto now = std::chrono::steady_clock::now();
      while (!refusals_->empty() && now - refusals_->front() > std::chrono::seconds(60)) refusals_->pop_front();
      const double s = refusal_delay_s(static_cast<int>(refusals_->size()));
      delay_.expires_after(std::chrono::duration_cast<asio::steady_timer::duration>(std::chrono::duration<double>(s)));
      delay_.async_wait([this, self](boost::system::error_code e) {
        if (!e) write();
      });
    });
  }

  // One write at a time, then read again: a client that does not read its
  // replies stops being read, so its replies cannot pile up.
  void write() {
    auto self = shared_from_this();
    out_.swap(reply_);
    reply_.clear();
    asio::async_write(socket_, asio::buffer(out_), [this, self](boost::system::error_code ec, std::size_t) {
      if (ec) return;
      if (refused_ >= kMaxRefused) {
        boost::system::error_code ignored;
        socket_.shutdown(tcp::socket::shutdown_both, ignored);
        socket_.close(ignored);
        return;
      }
      read();
    });
  }

  tcp::socket socket_;
  asio::steady_timer delay_;
  Handler& handler_;
  std::shared_ptr<int> count_;
  std::shared_ptr<Refusals> refusals_;
  char buf_[4096];
  protocol::LineBuffer lines_{kMaxLine};
  std::string reply_, out_;
  int refused_ = 0;  // requests with a wrong token on this connection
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
        std::make_shared<Session>(std::move(s), handler_, sessions_, refusals_)->start();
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
