// The live view: one page (daemon/viewer_page.html, built in) and a WebSocket
// of frames, served over HTTP with Boost.Beast on a thread and io_context of
// its own (viewer.host:viewer.port; off by default).
//
//   I/O thread: publish(frame) -- post --> viewer thread: frame -> JSON once,
//                                          queued to every session (<= kMaxQueued each)
//   browser: GET /            the page
//            GET /ws?token=T  WebSocket: frames out; {"cmd": "stop" | "resume", "token": T} in,
//                             handed to the control API's own handler on the I/O thread
//
// The tick never waits for a viewer: publish() only posts (and drops the frame
// when the viewer thread is kMaxPending frames behind); a session whose
// client reads slower than the ticks come drops frames (counted: dropped(),
// state's viewer.dropped_frames, one log line per session). A wrong token is
// refused (HTTP 401) before the upgrade; a request that is not HTTP, a
// message over 64 KiB or a client that goes away ends only its own session.
#pragma once

#include <boost/asio.hpp>

#include <atomic>
#include <functional>
#include <memory>
#include <string>
#include <thread>

#include "daemon/control_api.hpp"
#include "daemon/tick_frame.hpp"

namespace nmpc {

class Viewer {
 public:
  static constexpr std::size_t kMaxQueued = 8;   // frames waiting for one client
  static constexpr int kMaxPending = 64;         // frames posted to the viewer thread, not yet queued
  static constexpr int kMaxSessions = 16;
  static constexpr int kSendBuffer = 64 * 1024;  // SO_SNDBUF of a client's socket
  // control: the control API's handler, run on `control_io` (the I/O thread).
  // token: the control API's (empty: none required). Throws when it cannot bind.
  Viewer(const std::string& host, int port, std::string token, boost::asio::io_context& control_io,
         ControlServer::Handler control);
  ~Viewer();  // stops the thread
  Viewer(const Viewer&) = delete;
  Viewer& operator=(const Viewer&) = delete;

  void publish(FramePtr frame);  // any thread; never blocks
  void stop();
  unsigned short port() const { return port_; }
  int clients() const { return counts_->clients.load(); }
  long frames() const { return counts_->frames.load(); }    // frames handed to clients' sockets
  long dropped() const { return counts_->dropped.load(); }  // frames a client (or the viewer thread) did not take

  static std::string frame_json(const TickFrame& f);  // what the page draws
  static const char* page();

 private:
  class Session;
  struct Counts {  // shared with the sessions (one may outlive the Viewer inside io_'s queue)
    std::atomic<int> clients{0};
    std::atomic<long> frames{0}, dropped{0};
  };
  void accept();
  void broadcast(const FramePtr& f);

  boost::asio::io_context io_;
  boost::asio::ip::tcp::acceptor acceptor_;
  unsigned short port_ = 0;
  const std::string token_;
  boost::asio::io_context& control_io_;
  ControlServer::Handler control_;
  std::vector<std::weak_ptr<Session>> sessions_;  // viewer thread only
  boost::asio::steady_timer retry_;  // after an accept error
  std::shared_ptr<Counts> counts_ = std::make_shared<Counts>();
  std::atomic<int> pending_{0};
  boost::asio::executor_work_guard<boost::asio::io_context::executor_type> work_;
  std::thread thread_;  // last: starts once everything above exists
};

}  // namespace nmpc
