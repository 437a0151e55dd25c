#include "app/periodic_pool.hpp"

#include <condition_variable>
#include <exception>
#include <mutex>
#include <stdexcept>
#include <thread>

namespace nmpc {

PeriodicPool::PeriodicPool(int jobs, int workers, Clock::duration period)
    : jobs_(jobs), workers_(workers), period_(period) {
  if (jobs < 1 || workers < 1 || period <= Clock::duration::zero())
    throw std::invalid_argument("PeriodicPool: jobs, workers and period must be positive");
}

PeriodicPool::Clock::time_point PeriodicPool::release(Clock::time_point t0, long i) const {
  const long round = i / jobs_, job = i % jobs_;
  return t0 + round * period_ + job * period_ / jobs_;
}

std::vector<PeriodicPool::Tick> PeriodicPool::run(long rounds, const Fn& fn, Clock::time_point t0) {
  const long total = rounds * jobs_;
  std::vector<Tick> ticks(static_cast<std::size_t>(total));
  std::vector<long> done(jobs_, 0);  // rounds finished, per job
  std::mutex m;
  std::condition_variable cv;
  long next = 0;  // the earliest-released tick not yet taken
  bool stop = false;
  std::exception_ptr error;

  auto worker = [&] {
    for (;;) {
      long i;
      {
        std::lock_guard<std::mutex> lk(m);
        if (stop || next >= total) return;
        i = next++;
      }
      Tick& t = ticks[i];
      t.job = static_cast<int>(i % jobs_);
      t.round = i / jobs_;
      t.release = release(t0, i);
      std::this_thread::sleep_until(t.release);
      {
        std::unique_lock<std::mutex> lk(m);  // this job's previous round first
        cv.wait(lk, [&] { return stop || done[t.job] == t.round; });
        if (stop) return;
      }
      t.start = Clock::now();
      try {
        fn(t.job, t.round);
      } catch (...) {
        std::lock_guard<std::mutex> lk(m);
        if (!error) error = std::current_exception();
        stop = true;
        cv.notify_all();
        return;
      }
      t.finish = Clock::now();
      {
        std::lock_guard<std::mutex> lk(m);
        ++done[t.job];
      }
      cv.notify_all();
    }
  };

  std::vector<std::thread> pool;
  for (int w = 0; w < workers_; ++w) pool.emplace_back(worker);
  for (std::thread& th : pool) th.join();
  if (error) std::rethrow_exception(error);
  return ticks;
}

}  // namespace nmpc
