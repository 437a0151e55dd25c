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
#pragma once

#include <condition_variable>
#include <cstdio>
#include <deque>
#include <mutex>
#include <string>
#include <thread>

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

  // max_bytes 0: never rotate. Throws std::runtime_error if the file cannot be opened.
  Telemetry(const std::string& path, double max_bytes);
  ~Telemetry();  // writes what is queued, then closes
  Telemetry(const Telemetry&) = delete;
  Telemetry& operator=(const Telemetry&) = delete;

  // measured: t, x, y, theta, v, omega as received.
  void row(const double measured[6], const TickResult& r, const char* sent);
  long dropped() const;

 private:
  void open_file();  // writer side: opens path_ for appending, header if new
  void run();

  const std::string path_;
  const double max_bytes_;
  std::FILE* f_ = nullptr;
  long size_ = 0;
  mutable std::mutex m_;
  std::condition_variable cv_;
  std::deque<std::string> queue_;
  bool stop_ = false;
  long dropped_ = 0;
  std::thread thread_;  // last: starts once everything above exists
};

}  // namespace nmpc
