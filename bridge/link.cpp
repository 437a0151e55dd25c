#include "bridge/link.hpp"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cmath>

#include "protocol/seconds.hpp"

namespace nmpc::bridge {
namespace asio = boost::asio;
using asio::ip::tcp;

namespace {

constexpr std::size_t kMaxOpen = 16;  // STATUS lines awaiting an answer; more means nmpcd is gone

}  // namespace

Link::Link(asio::io_context& io, LinkSettings s, Drive& drive, Event on_event)
    : io_(io),
      s_(std::move(s)),
      drive_(drive),
      on_event_(std::move(on_event)),
      acceptor_(io),
      socket_(io),
      reply_timer_(io),
      hold_timer_(io) {
  const tcp::endpoint ep(asio::ip::make_address(s_.host), static_cast<unsigned short>(s_.port));
  acceptor_.open(ep.protocol());
  acceptor_.set_option(tcp::acceptor::reuse_address(true));
  acceptor_.bind(ep);
  acceptor_.listen();
  port_ = acceptor_.local_endpoint().port();
  accept();
}

Link::~Link() {
  boost::system::error_code ec;
  socket_.close(ec);
  acceptor_.close(ec);
}

void Link::accept() {
  acceptor_.async_accept([this](boost::system::error_code ec, tcp::socket sock) {
    if (closed_) return;
    if (ec) {
      spdlog::warn("bridge: accept failed: {}", ec.message());
      if (ec != asio::error::operation_aborted) {  // e.g. out of descriptors: retry, do not spin
        auto t = std::make_shared<asio::steady_timer>(io_, seconds(0.1));
        t->async_wait([this, t](boost::system::error_code) {
          if (!closed_) accept();
        });
      }
      return;
    }
    if (socket_.is_open()) disconnect("a new connection replaces it");
    socket_ = std::move(sock);
    socket_.set_option(tcp::no_delay(true), ec);
    socket_.non_blocking(true, ec);  // writes never block the io thread: a peer that does not read is dropped
    lines_.clear();
    open_.clear();
    scans_wanted_ = false;  // each connection asks anew
    ++session_;
    ++n_.connections;
    connected_ = true;
    spdlog::info("bridge: nmpcd connected from {}", socket_.remote_endpoint(ec).address().to_string());
    read(session_);
    accept();
  });
}

void Link::read(int session) {
  socket_.async_read_some(asio::buffer(buf_), [this, session](boost::system::error_code ec, std::size_t n) {
    if (closed_ || session != session_) return;
    if (ec) {
      disconnect(ec == asio::error::eof ? "nmpcd closed the connection" : ec.message());
      return;
    }
    lines_.feed(buf_, n, [this, session](const protocol::LineBuffer::Line& l) {
      if (l.too_long) {
        ++n_.bad_lines;
        spdlog::warn("bridge: line from nmpcd too long, ignored");
      } else if (session == session_) {
        on_line(l.text);
      }
    });
    if (!closed_ && session == session_ && socket_.is_open()) read(session);
  });
}

void Link::publish(const Sample& s) {
  asio::post(io_, [this, s] {
    if (!closed_) send_status(s);
  });
}

void Link::publish_scan(const protocol::Scan& s) {
  if (!scans_wanted_) return;
  asio::post(io_, [this, line = protocol::format_scan(s)] {
    if (closed_ || !socket_.is_open() || !scans_wanted_) return;
    boost::system::error_code ec;
    const std::size_t written = socket_.write_some(asio::buffer(line), ec);
    if (ec || written != line.size()) {
      disconnect(ec ? "write failed: " + ec.message() : std::string("nmpcd is not reading"));
      return;
    }
    ++n_.scans;
  });
}

void Link::send_status(const Sample& s) {
  if (!socket_.is_open()) return;
  if (open_.size() >= kMaxOpen) open_.pop_front();
  const std::string line = protocol::format_status({s.t, s.x, s.y, s.theta, s.v, s.omega, ""});
  // The t nmpcd will echo, as it parses it back from this very line.
  const std::size_t a = line.find(' ') + 1, b = line.find(' ', a);
  const double t = protocol::parse_number(std::string_view(line).substr(a, b - a)).value_or(s.t);
  boost::system::error_code ec;
  const std::size_t written = socket_.write_some(asio::buffer(line), ec);
  if (ec || written != line.size()) {
    disconnect(ec ? "write failed: " + ec.message() : std::string("nmpcd is not reading"));
    return;
  }
  ++n_.statuses;
  open_.push_back({t, asio::steady_timer::clock_type::now()});
  if (open_.size() == 1) arm_reply_timer();
}

void Link::on_line(const std::string& line) {
  const protocol::NmpcdMessage m = protocol::parse_nmpcd_line(line);
  if (std::holds_alternative<protocol::Empty>(m) || std::holds_alternative<protocol::Hello>(m)) return;
  if (const auto* sub = std::get_if<protocol::Subscribe>(&m)) {
    if (sub->what == "scan" && s_.scans) {
      scans_wanted_ = true;
      spdlog::info("bridge: nmpcd asked for scans: a SCAN before every STATUS");
    } else {
      spdlog::warn("bridge: SUBSCRIBE {} ignored ({})", sub->what, s_.scans ? "unknown stream" : "no laser (--laser)");
    }
    return;
  }
  if (const auto* c = std::get_if<protocol::Cmd>(&m)) {
    const auto it = std::find_if(open_.begin(), open_.end(), [&](const Open& o) { return o.t == c->t; });
    if (it == open_.end()) {  // answered already, timed out, or never sent: not ours to apply
      ++n_.late_or_unknown;
      spdlog::warn("bridge: CMD for t={} that no open STATUS has (late?), ignored", c->t);
      return;
    }
    open_.erase(open_.begin(), it + 1);  // replies come in order: older open ones are moot
    arm_reply_timer();
    ++n_.cmds;
    double v = c->v, w = c->omega;
    if (!(v >= s_.v_mps[0] && v <= s_.v_mps[1] && w >= s_.omega_radps[0] && w <= s_.omega_radps[1])) {
      ++n_.out_of_bounds;
      spdlog::error("bridge: CMD out of bounds (v={} omega={}), clipped", v, w);
      v = std::isfinite(v) ? std::clamp(v, s_.v_mps[0], s_.v_mps[1]) : 0.0;
      w = std::isfinite(w) ? std::clamp(w, s_.omega_radps[0], s_.omega_radps[1]) : 0.0;
    }
    apply(v, w);
    if (on_event_) on_event_("cmd", v, w);
    return;
  }
  if (const auto* st = std::get_if<protocol::Stop>(&m)) {
    if (st->reason == "superseded") {  // protocol v1 before SKIP: the oldest open STATUS got its answer
      ++n_.skips;
      answer_oldest();
      if (on_event_) on_event_("skip", 0, 0);
      return;
    }
    ++n_.stops;
    n_.last_stop_reason = st->reason;
    spdlog::info("bridge: STOP {} from nmpcd{}", st->reason, st->t ? "" : " (unsolicited)");
    // Only a STOP with a t answers a STATUS (that one and any older open one).
    // One without answers none: the open STATUS still awaits its CMD, which
    // then is not late. The robot brakes either way.
    if (st->t) {
      const auto it = std::find_if(open_.begin(), open_.end(), [&](const Open& o) { return o.t == *st->t; });
      if (it != open_.end()) {
        open_.erase(open_.begin(), it + 1);
        arm_reply_timer();
      }
    }
    stop_drive("STOP " + st->reason, "stop");
    return;
  }
  if (const auto* skip = std::get_if<protocol::Skip>(&m)) {
    const auto it = std::find_if(open_.begin(), open_.end(), [&](const Open& o) { return o.t == skip->t; });
    if (it == open_.end()) {
      ++n_.late_or_unknown;
      return;
    }
    open_.erase(open_.begin(), it + 1);
    arm_reply_timer();
    ++n_.skips;
    if (on_event_) on_event_("skip", 0, 0);
    return;
  }
  const auto* e = std::get_if<protocol::Invalid>(&m);
  ++n_.bad_lines;
  spdlog::warn("bridge: from nmpcd: {} {}", e ? e->reason : "?", e ? e->text : line);
}

bool Link::answer_oldest() {
  if (open_.empty()) return false;
  open_.pop_front();
  arm_reply_timer();
  return true;
}

// The timer watches the oldest open STATUS.
void Link::arm_reply_timer() {
  reply_timer_.cancel();
  if (open_.empty()) return;
  reply_timer_.expires_at(open_.front().sent + seconds(s_.reply_timeout_s));
  const int session = session_;
  reply_timer_.async_wait([this, session](boost::system::error_code ec) {
    if (closed_ || ec || session != session_ || open_.empty()) return;
    if (asio::steady_timer::clock_type::now() < open_.front().sent + seconds(s_.reply_timeout_s)) return;
    ++n_.missed_replies;
    spdlog::warn("bridge: no reply to STATUS t={} within {} s: stopping the robot", open_.front().t,
                 s_.reply_timeout_s);
    open_.pop_front();
    stop_drive("missed reply", "missed");
    arm_reply_timer();
  });
}

void Link::arm_hold_timer() {
  hold_timer_.expires_after(seconds(s_.hold_s));
  hold_timer_.async_wait([this](boost::system::error_code ec) {
    if (closed_ || ec || !moving_) return;
    ++n_.hold_expired;
    spdlog::warn("bridge: no new CMD for {} s: stopping the robot", s_.hold_s);
    stop_drive("command expired", "hold");
  });
}

void Link::apply(double v, double omega) {
  drive_.command(v, omega);
  moving_ = v != 0.0 || omega != 0.0;
  hold_timer_.cancel();
  if (moving_) arm_hold_timer();
}

void Link::stop_drive(const std::string& why, const char* event) {
  hold_timer_.cancel();
  moving_ = false;
  drive_.stop(why);
  if (on_event_) on_event_(event, 0, 0);
}

void Link::disconnect(const std::string& why) {
  ++n_.disconnects;
  spdlog::warn("bridge: nmpcd disconnected ({}): stopping the robot", why);
  boost::system::error_code ec;
  socket_.close(ec);
  connected_ = false;
  ++session_;  // handlers of the old connection see a foreign session and return
  open_.clear();
  reply_timer_.cancel();
  lines_.clear();
  stop_drive("nmpcd disconnected", "disconnect");
}

void Link::close(const std::string& why) {
  if (closed_) return;
  closed_ = true;
  boost::system::error_code ec;
  reply_timer_.cancel();
  hold_timer_.cancel();
  socket_.close(ec);
  connected_ = false;
  acceptor_.close(ec);
  moving_ = false;
  drive_.stop(why);
}

}  // namespace nmpc::bridge
