// Periodic jobs on a pool of worker threads: the shape of a process that runs
// several controllers, each ticking at its own fixed rate.
//
// Job k (0 <= k < jobs) is released at t0 + n * period + k * period / jobs for
// rounds n = 0, 1, ..., rounds - 1 (the phases staggered evenly over the
// period). Ticks are taken in release order: a free worker takes the
// earliest-released tick not yet taken (sleeping until its release if it is
// not due yet). One job never runs twice at once: round n of a job starts only
// after its round n - 1 has finished (a controller is not thread-safe, and
// its plant advances in lockstep), so an overloaded job queues, it does not
// skip. No tick is dropped: every (job, round) runs exactly once.
//
// The first exception a job throws stops the pool: ticks not yet started are
// not run, and run() rethrows it once every worker has stopped.
#pragma once

#include <chrono>
#include <functional>
#include <vector>

namespace nmpc {

class PeriodicPool {
 public:
  using Clock = std::chrono::steady_clock;
  struct Tick {
    int job = 0;
    long round = 0;
    Clock::time_point release, start, finish;
  };
  // fn(job, round) runs one tick; it is never called for one job from two
  // threads at once.
  using Fn = std::function<void(int job, long round)>;

  PeriodicPool(int jobs, int workers, Clock::duration period);
  // Runs every job for `rounds` rounds from t0 (default: now); returns the
  // ticks that ran, in release order (job-major within a round).
  std::vector<Tick> run(long rounds, const Fn& fn, Clock::time_point t0 = Clock::now());

  // Release time of tick i = round * jobs + job (release order) from t0.
  Clock::time_point release(Clock::time_point t0, long i) const;

 private:
  int jobs_, workers_;
  Clock::duration period_;
};

}  // namespace nmpc
