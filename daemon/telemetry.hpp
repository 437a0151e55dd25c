// One CSV row per tick (README, "Telemetry"), written off the control path.
//
//   I/O thread: row() formats the line and queues it (never touches the disk)
//   writer thread: appends, flushes each row, rotates by size
//
// The file is opened for appending: a restart (systemd) keeps the rows before
// it, and the header is written only on a new or empty file (an existing file
// with another header is first moved aside to <path>.1). Beyond max_bytes the
// file moves to <path>.1 (replacing the older one) and a new one starts. When
// the disk cannot keep up, rows beyond kMaxQueued are dropped and counted.
//
// telemetry.mcap (optional): the same ticks as an MCAP recording
// (daemon/mcap.hpp, messages: daemon/foxglove.hpp), written by the same
// thread from the tick's frame, with the same queue and the same drop count.
// A file already there is moved to <mcap>.1 at start; beyond max_bytes the
// recording is finished (summary and footer), moved to <mcap>.1 and a new one
// starts. Chunks close every second of controller time: a kill loses at most
// the last second.
#pragma once

#include <condition_variable>
#include <cstdio>
#include <deque>
#include <memory>
#include <mutex>
#include <string>
#include <thread>

#include "daemon/mcap.hpp"
#include "daemon/tick_frame.hpp"
#include "solver/mpc.hpp"

namespace nmpc {

class Telemetry {
 public:
  static constexpr const char* kHeader =
      "t,x,y,theta,v,omega,ref_x,ref_y,ref_theta,ref_v,ref_omega,err_x,err_y,err_theta,"
      "cmd_v,cmd_omega,sent,status,solver_status,iterations,solve_ms,min_clearance_m,plan_slack,"
      "progress_s,progress_fraction,contouring_m,lag_m,"  // path following (nan otherwise)
      "continued_ticks,cold_start,"  // ticks a cut-short solve has been carried; 1: the solve started cold
      "stalled,stalled_s,"           // 1: at rest without progress for solver.stall_window_s; seconds so
      "drive_fault\n";               // 1: a drive fault stands (the robot does not move as commanded: braking)
  static constexpr std::size_t kMaxQueued = 10000;

  // max_bytes 0: never rotate. path or mcap_path empty: that file is not
  // written. Throws std::runtime_error if a file cannot be opened.
  Telemetry(const std::string& path, double max_bytes, const std::string& mcap_path = "");
  ~Telemetry();  // writes what is queued, then closes (the MCAP file finished)
  Telemetry(const Telemetry&) = delete;
  Telemetry& operator=(const Telemetry&) = delete;

  // measured: t, x, y, theta, v, omega as received. The line, with its LF.
  static std::string format_row(const double measured[6], const TickResult& r, const char* sent);
  void row(const double measured[6], const TickResult& r, const char* sent);
  // line: format_row's; frame: the tick for the MCAP recording (ignored without one).
  void write(std::string line, FramePtr frame);
  bool recording() const { return !mcap_path_.empty(); }
  long dropped() const;

 private:
  struct Item {
    std::string line;
    FramePtr frame;
  };
  void open_file();  // writer side: opens path_ for appending, header if new
  void open_mcap();  // writer side: a new recording at mcap_path_ (an old one moved to .1)
  void close_mcap();
  void record(const TickFrame& f);
  void run();

  const std::string path_;
  const double max_bytes_;
  const std::string mcap_path_;
  std::FILE* f_ = nullptr;
  long size_ = 0;
  std::FILE* mcap_file_ = nullptr;
  std::unique_ptr<McapWriter> mcap_;
  std::uint16_t scene_ch_ = 0, pose_ch_ = 0, tick_ch_ = 0;
  mutable std::mutex m_;
  std::condition_variable cv_;
  std::deque<Item> queue_;
  bool stop_ = false;
  long dropped_ = 0;
  bool write_failing_ = false;  // the writer thread's: the last flush failed (logged once)
  std::thread thread_;  // last: starts once everything above exists
};

}  // namespace nmpc
