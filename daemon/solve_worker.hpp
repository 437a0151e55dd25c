// The controller's own thread: every solve runs here, off the I/O thread, so
// that replies at the deadline, operator stops, the watchdog, the control API
// and signals never wait for Ipopt.
//
//   I/O thread                         worker thread
//   submit(job) ──────────────────────▶ apply queued task / world
//   set_task / set_world (queued)       MpcController::tick(job)
//   plan() (copy of the last accepted)  publish plan, post done(seq, result, plan)
//   stop(): abort the solve, join       ──────────────────────▶ I/O thread
//
// At most one job waits: a newer submit replaces it (the replaced STATUS has
// already been answered SKIP by the I/O thread, when the newer one arrived). The MpcController is touched
// only by the worker thread (the I/O thread sees copies), except abort(),
// which stop() calls holding m_; the worker replaces mpc_ only holding m_.
#pragma once

#include <boost/asio.hpp>

#include <chrono>
#include <condition_variable>
#include <functional>
#include <limits>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "solver/mpc.hpp"

namespace nmpc {

class SolveWorker {
 public:
  using Clock = std::chrono::steady_clock;
  struct Job {
    long seq = 0;
    TickInput input;  // controller time, measured state, command sent for the previous STATUS
    // Controller time of a STATUS whose tick's command did not go out (the
    // Service sent a replay, a brake, a SKIP or a STOP instead; NaN: none):
    // the controller does not shift that tick's iterate (MpcController::command_not_sent).
    double unsent_t_s = std::numeric_limits<double>::quiet_NaN();
    Clock::time_point deadline = Clock::time_point::max();  // reply due (max: lockstep)
  };
  // Called on the I/O thread (posted to io) with every finished tick and, when
  // it solved (Solved, Truncated), the plan whose first control it reports.
  using Done = std::function<void(long seq, const TickResult& result, std::shared_ptr<const Plan> plan)>;

  SolveWorker(boost::asio::io_context& io, std::unique_ptr<MpcController> mpc, Done done);
  ~SolveWorker();  // stop()
  SolveWorker(const SolveWorker&) = delete;
  SolveWorker& operator=(const SolveWorker&) = delete;

  void submit(const Job& job);
  // Applied on the worker thread before the next solve. A new task also
  // drops the plan shown by plan() (it was for the old task).
  void set_task(std::shared_ptr<const Reference> reference);
  // The world the next solve is made against: the Service's own pointer
  // (World is immutable), not a copy.
  void set_world(WorldPtr world);
  // Replaces the controller (config reload): built on the worker thread
  // between solves (never blocking the I/O thread on Ipopt), it inherits the
  // old one's command history and, with same_task, its task time. done is
  // posted to the I/O thread with "" once it took over, or with the error that
  // kept the old controller in place.
  using Reconfigured = std::function<void(const std::string& error)>;
  void reconfigure(const MpcSettings& settings, std::shared_ptr<const Reference> reference,
                   WorldPtr world, bool same_task, Reconfigured done);
  // Ends a running solve at its next Ipopt iteration and joins the thread.
  void stop();

  // SCHED_FIFO at this priority for the worker thread; "" or why not (errno text).
  std::string set_realtime_priority(int priority);

  Plan plan() const;   // the last accepted plan (copy)
  bool busy() const;   // a solve is running or waiting

 private:
  void run();

  boost::asio::io_context& io_;
  std::unique_ptr<MpcController> mpc_;
  Done done_;
  mutable std::mutex m_;
  std::condition_variable cv_;
  bool stop_ = false, solving_ = false;
  // Results posted to the I/O thread and not yet handed to done: busy() stays
  // true until then, so a state that says "not solving" has the solve's result.
  int undelivered_ = 0;
  std::optional<Job> job_;
  std::vector<std::pair<double, Command>> unrecorded_;  // commands of jobs replaced before they ran
  std::vector<double> unsent_;  // unsent_t_s of jobs replaced before they ran
  std::shared_ptr<const Reference> new_reference_;
  WorldPtr new_world_;  // set, not yet applied
  struct Reconfigure {
    MpcSettings settings;
    std::shared_ptr<const Reference> reference;
    WorldPtr world;
    bool same_task;
    Reconfigured done;
  };
  std::optional<Reconfigure> reconfigure_;
  Plan plan_;
  std::thread thread_;  // last: starts once everything above exists
};

}  // namespace nmpc
