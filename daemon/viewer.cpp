#include "daemon/viewer.hpp"

#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/websocket.hpp>
#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include <cmath>
#include <deque>

#include "viewer_page.hpp"  // generated from daemon/viewer_page.html (CMakeLists.txt)

namespace nmpc {

namespace asio = boost::asio;
namespace beast = boost::beast;
namespace http = beast::http;
namespace websocket = beast::websocket;
using asio::ip::tcp;
using nlohmann::json;

const char* Viewer::page() { return kViewerPage; }

std::string Viewer::frame_json(const TickFrame& f) {
  json j = {{"tick", f.tick},
            {"t", f.t_s},
            {"pose", {f.measured[1], f.measured[2], f.measured[3]}},
            {"v", f.measured[4]},
            {"omega", f.measured[5]},
            {"cmd", {f.r.command.v, f.r.command.omega}},
            {"sent", f.sent},
            {"status", to_string(f.r.status)},
            {"solver_status", to_string(f.r.solve.status)},
            {"brake_reason", f.r.brake_reason},
            {"iterations", f.r.solve.iterations},
            {"solve_ms", 1e3 * f.r.solve.time_s},
            {"clearance", std::isfinite(f.r.min_clearance_m) ? json(f.r.min_clearance_m) : json(nullptr)},
            {"operator_stop", f.operator_stop},
            {"footprint", {kFootprintLength_m, kFootprintWidth_m}},
            {"horizon_s", f.horizon_s}};
  json plan = json::array();
  for (const auto& p : f.plan) plan.push_back({p[0], p[1]});
  j["plan"] = std::move(plan);
  json obs = json::array();
  if (f.world)
    for (const Obstacle& o : f.world->obstacles) {
      const double end = f.t_s + f.horizon_s;
      obs.push_back({{"x", o.x_at(f.t_s)}, {"y", o.y_at(f.t_s)}, {"r", o.r}, {"kind", to_string(o.kind)},
                     {"id", o.id}, {"moving", o.moving()}, {"px", o.x_at(end)}, {"py", o.y_at(end)},
                     // Where it may be at the horizon's end (its reach), when it has motion bounds.
                     {"reach", o.bounded() ? json(o.r + o.accel_reach(end)) : json(nullptr)}});
    }
  j["obstacles"] = std::move(obs);
  json line = json::array();
  if (f.task_line) {
    const std::size_t n = f.task_line->size(), step = std::max<std::size_t>(1, n / 120);
    for (std::size_t k = 0; k < n; k += step) line.push_back({(*f.task_line)[k][0], (*f.task_line)[k][1]});
    if (n > 1 && (n - 1) % step) line.push_back({f.task_line->back()[0], f.task_line->back()[1]});
  }
  j["task"] = {{"type", f.task_type}, {"line", std::move(line)}};
  return j.dump();
}

namespace {

std::string url_decode(const std::string& s) {
  std::string out;
  for (std::size_t i = 0; i < s.size(); ++i) {
    if (s[i] == '%' && i + 2 < s.size() && std::isxdigit(static_cast<unsigned char>(s[i + 1])) &&
        std::isxdigit(static_cast<unsigned char>(s[i + 2]))) {
      out += static_cast<char>(std::stoi(s.substr(i + 1, 2), nullptr, 16));
      i += 2;
    } else {
      out += s[i] == '+' ? ' ' : s[i];
    }
  }
  return out;
}

// The value of `key` in a target's query ("/ws?token=abc"), decoded; "" when absent.
std::string query_value(const std::string& target, const std::string& key) {
  const std::size_t q = target.find('?');
  if (q == std::string::npos) return "";
  std::size_t at = q + 1;
  while (at <= target.size()) {
    const std::size_t amp = std::min(target.find('&', at), target.size());
    const std::string kv = target.substr(at, amp - at);
    if (kv.compare(0, key.size() + 1, key + "=") == 0) return url_decode(kv.substr(key.size() + 1));
    at = amp + 1;
  }
  return "";
}

// The same time whatever the first difference (a token is not guessed by timing).
bool same_token(const std::string& a, const std::string& b) {
  unsigned char d = a.size() != b.size();
  for (std::size_t i = 0; i < a.size(); ++i) d |= static_cast<unsigned char>(a[i] ^ b[i % std::max<std::size_t>(1, b.size())]);
  return d == 0;
}

}  // namespace

class Viewer::Session : public std::enable_shared_from_this<Viewer::Session> {
 public:
  Session(tcp::socket s, Viewer& v) : stream_(std::move(s)), viewer_(v), counts_(v.counts_) {}
  ~Session() {
    if (ws_) {
      --counts_->clients;
      if (dropped_ > 0) spdlog::info("viewer: a client left; {} frame(s) dropped for it (it read too slowly)", dropped_);
    }
  }

  void start() {
    stream_.expires_after(std::chrono::seconds(10));  // a client that sends no request is let go
    http::async_read(stream_, buf_, req_, [self = shared_from_this()](beast::error_code ec, std::size_t) {
      if (!ec) self->on_request();
    });
  }

  // Viewer thread: a frame for this client, unless it has kMaxQueued waiting.
  void push(const std::shared_ptr<const std::string>& frame) {
    if (!open_) return;
    if (queue_.size() >= kMaxQueued) {
      if (dropped_++ == 0) spdlog::warn("viewer: a client reads slower than the ticks come: dropping its frames (counted)");
      ++counts_->dropped;
      return;
    }
    queue_.push_back(frame);
    write();
  }
  void reply(const std::string& text) {
    if (!open_ || queue_.size() >= 4 * kMaxQueued) return;  // a client that sends but never reads
    queue_.push_back(std::make_shared<const std::string>(R"({"reply": )" + text + "}"));
    write();
  }
  bool open() const { return open_; }

 private:
  void on_request() {
    const std::string target(req_.target());
    const std::string path = target.substr(0, target.find('?'));
    if (websocket::is_upgrade(req_)) {
      if (path != "/ws") return respond(http::status::not_found, "text/plain", "not found\n");
      // A browser says which page opens the socket: only the live view's own may
      // (any other page open on this host would otherwise reach it: browsers let
      // a page open a WebSocket to 127.0.0.1). A client that is not a browser sends none.
      const std::string origin(req_[http::field::origin]);
      if (!origin.empty() && origin != "http://" + std::string(req_[http::field::host])) {
        spdlog::warn("viewer: a WebSocket from another page's origin ({}) refused", origin);
        return respond(http::status::forbidden, "text/plain", "only the live view's own page may open its socket\n");
      }
      if (!viewer_.token_.empty() && !same_token(query_value(target, "token"), viewer_.token_)) {
        spdlog::warn("viewer: a client with a wrong or missing token refused");
        return respond(http::status::unauthorized, "text/plain", "wrong or missing token (the control API's)\n");
      }
      if (counts_->clients.load() >= kMaxSessions)
        return respond(http::status::service_unavailable, "text/plain", "too many viewers\n");
      stream_.expires_never();
      ws_ = std::make_unique<websocket::stream<beast::tcp_stream>>(std::move(stream_));
      ++counts_->clients;
      ws_->set_option(websocket::stream_base::timeout::suggested(beast::role_type::server));
      ws_->read_message_max(ControlServer::kMaxLine);
      ws_->async_accept(req_, [self = shared_from_this()](beast::error_code ec) {
        if (ec) return;
        self->open_ = true;
        self->viewer_.sessions_.push_back(self);
        self->read();
      });
      return;
    }
    if (req_.method() != http::verb::get) return respond(http::status::method_not_allowed, "text/plain", "GET only\n");
    if (path == "/" || path == "/index.html") return respond(http::status::ok, "text/html; charset=utf-8", kViewerPage);
    respond(http::status::not_found, "text/plain", "not found\n");
  }

  void respond(http::status status, const char* type, std::string body) {
    auto res = std::make_shared<http::response<http::string_body>>(status, req_.version());
    res->set(http::field::content_type, type);
    res->set(http::field::cache_control, "no-store");
    res->keep_alive(false);
    res->body() = std::move(body);
    res->prepare_payload();
    http::async_write(stream_, *res, [self = shared_from_this(), res](beast::error_code, std::size_t) {
      beast::error_code ignored;
      self->stream_.socket().shutdown(tcp::socket::shutdown_send, ignored);
    });
  }

  // Requests from the page: the control API's own handler, on the I/O thread; the reply comes back here.
  void read() {
    ws_->async_read(in_, [self = shared_from_this()](beast::error_code ec, std::size_t) {
      if (ec) {
        self->open_ = false;
        return;
      }
      std::string text = beast::buffers_to_string(self->in_.data());
      self->in_.consume(self->in_.size());
      // The page's buttons: state, stop and resume; the rest is the control port's.
      const nlohmann::json j = nlohmann::json::parse(text, nullptr, false);
      const std::string cmd = j.is_object() && j.contains("cmd") && j["cmd"].is_string() ? j["cmd"].get<std::string>() : "";
      if (cmd != "state" && cmd != "stop" && cmd != "resume") {
        self->reply(R"({"ok": false, "error": "the live view takes {\"cmd\": \"state\"}, \"stop\" and \"resume\" only; )"
                    R"(the control port takes the rest"})");
        return self->read();
      }
      // One request in flight per client: the next is read once this one's reply is back,
      // so a client that floods requests never queues work ahead of the robot's replies.
      std::weak_ptr<Session> weak = self;
      asio::post(self->viewer_.control_io_, [weak, text = std::move(text), &v = self->viewer_] {
        const ControlServer::Reply r = v.control_(text);
        asio::post(v.io_, [weak, r] {
          if (auto s = weak.lock()) {
            s->reply(r.text);
            if (r.refused) return s->close();  // it was let in with the right token: a wrong one now ends it
            if (s->open_) s->read();
          }
        });
      });
    });
  }

  void write() {
    if (writing_ || queue_.empty()) return;
    writing_ = true;
    ws_->text(true);
    ws_->async_write(asio::buffer(*queue_.front()), [self = shared_from_this()](beast::error_code ec, std::size_t) {
      self->writing_ = false;
      if (ec) {
        self->open_ = false;
        self->queue_.clear();
        return;
      }
      self->queue_.pop_front();
      ++self->counts_->frames;
      self->write();
    });
  }

  void close() {
    open_ = false;
    beast::error_code ignored;
    beast::get_lowest_layer(*ws_).socket().shutdown(tcp::socket::shutdown_both, ignored);
  }

  beast::tcp_stream stream_;
  std::unique_ptr<websocket::stream<beast::tcp_stream>> ws_;
  Viewer& viewer_;  // used by handlers that run (io_ runs only while the Viewer lives), not by ~Session
  std::shared_ptr<Counts> counts_;
  beast::flat_buffer buf_, in_;
  http::request<http::string_body> req_;
  std::deque<std::shared_ptr<const std::string>> queue_;
  bool writing_ = false, open_ = false;
  long dropped_ = 0;
};

Viewer::Viewer(const std::string& host, int port, std::string token, asio::io_context& control_io,
               ControlServer::Handler control)
    : acceptor_(io_), token_(std::move(token)), control_io_(control_io), control_(std::move(control)),
      retry_(io_), work_(asio::make_work_guard(io_)) {
  const tcp::endpoint ep(asio::ip::make_address(host), static_cast<unsigned short>(port));
  acceptor_.open(ep.protocol());
  acceptor_.set_option(tcp::acceptor::reuse_address(true));
  acceptor_.bind(ep);
  acceptor_.listen();
  port_ = acceptor_.local_endpoint().port();
  accept();
  thread_ = std::thread([this] { io_.run(); });
}

Viewer::~Viewer() {
  stop();
  if (thread_.joinable()) thread_.join();
}

void Viewer::stop() {
  asio::post(io_, [this] {
    boost::system::error_code ignored;
    acceptor_.close(ignored);
    retry_.cancel();
    work_.reset();
    io_.stop();
  });
}

void Viewer::accept() {
  acceptor_.async_accept([this](boost::system::error_code ec, tcp::socket s) {
    if (ec == asio::error::operation_aborted) return;
    if (!ec) {
      // A client that stops reading holds ~20 frames in the kernel, not minutes of them
      // (loopback's send buffer grows to MBs): after that its frames are dropped, counted.
      boost::system::error_code ignored;
      s.set_option(asio::socket_base::send_buffer_size(kSendBuffer), ignored);
      std::make_shared<Session>(std::move(s), *this)->start();
      accept();
      return;
    }
    spdlog::warn("viewer: accept failed: {}; retrying in 100 ms", ec.message());  // EMFILE: not in a tight loop
    retry_.expires_after(std::chrono::milliseconds(100));
    retry_.async_wait([this](boost::system::error_code e) {
      if (!e) accept();
    });
  });
}

void Viewer::publish(FramePtr frame) {
  if (pending_.fetch_add(1) >= kMaxPending) {  // the viewer thread is that far behind: this frame is not drawn
    --pending_;
    ++counts_->dropped;
    return;
  }
  asio::post(io_, [this, frame = std::move(frame)] {
    --pending_;
    broadcast(frame);
  });
}

void Viewer::broadcast(const FramePtr& f) {
  std::shared_ptr<const std::string> text;
  for (auto it = sessions_.begin(); it != sessions_.end();) {
    auto s = it->lock();
    if (!s || !s->open()) {
      it = sessions_.erase(it);
      continue;
    }
    if (!text) text = std::make_shared<const std::string>(frame_json(*f));  // once, for every client
    s->push(text);
    ++it;
  }
}

}  // namespace nmpc
