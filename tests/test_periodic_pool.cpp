// app/periodic_pool: which ticks run, in what order, never overlapping within a
// job. Behaviour only: nothing here asserts how fast anything runs.
#include <catch2/catch.hpp>

#include <atomic>
#include <chrono>
#include <mutex>
#include <set>
#include <stdexcept>
#include <thread>
#include <utility>
#include <vector>

#include "app/periodic_pool.hpp"

using nmpc::PeriodicPool;
using namespace std::chrono_literals;

TEST_CASE("periodic pool: every tick once, released on its staggered phase, in release order") {
  const int jobs = 5, workers = 3;
  const long rounds = 6;
  const PeriodicPool::Clock::duration period = 2ms;  // job * period / jobs in ns, as the pool computes it
  PeriodicPool pool(jobs, workers, period);
  std::mutex m;
  std::multiset<std::pair<int, long>> ran;
  std::vector<std::atomic<int>> in_flight(jobs);
  std::atomic<int> overlaps{0};
  const auto t0 = PeriodicPool::Clock::now() + 1ms;
  const auto ticks = pool.run(
      rounds,
      [&](int job, long round) {
        if (in_flight[job]++ != 0) ++overlaps;
        std::this_thread::sleep_for(3ms);  // longer than the period: the job queues
        {
          std::lock_guard<std::mutex> lk(m);
          ran.insert({job, round});
        }
        --in_flight[job];
      },
      t0);
  REQUIRE(ticks.size() == static_cast<std::size_t>(jobs * rounds));
  REQUIRE(ran.size() == ticks.size());
  CHECK(overlaps == 0);
  for (int j = 0; j < jobs; ++j)
    for (long r = 0; r < rounds; ++r) CHECK(ran.count({j, r}) == 1);
  for (std::size_t i = 0; i < ticks.size(); ++i) {
    const PeriodicPool::Tick& t = ticks[i];
    CHECK(t.job == static_cast<int>(i % jobs));
    CHECK(t.round == static_cast<long>(i / jobs));
    // Phases staggered evenly: job j of round r at t0 + r * period + j * period / jobs.
    CHECK(t.release == t0 + t.round * period + t.job * period / jobs);
    CHECK(t.release == pool.release(t0, static_cast<long>(i)));
    CHECK(t.start >= t.release);
    CHECK(t.finish >= t.start);
    if (i > 0) CHECK(t.release > ticks[i - 1].release);
    // A job's round starts after its previous round finished.
    if (t.round > 0) CHECK(t.start >= ticks[i - jobs].finish);
  }
}

TEST_CASE("periodic pool: one worker runs the ticks in release order") {
  PeriodicPool pool(4, 1, 1ms);
  std::vector<std::pair<int, long>> order;
  pool.run(3, [&](int job, long round) { order.push_back({job, round}); });
  REQUIRE(order.size() == 12);
  for (std::size_t i = 0; i < order.size(); ++i) {
    CHECK(order[i].first == static_cast<int>(i % 4));
    CHECK(order[i].second == static_cast<long>(i / 4));
  }
}

TEST_CASE("periodic pool: a job that throws stops the pool and run() rethrows it") {
  PeriodicPool pool(3, 2, 10ms);
  std::atomic<long> last_round{0};
  auto fn = [&](int job, long round) {
    long seen = last_round.load();
    while (round > seen && !last_round.compare_exchange_weak(seen, round)) {
    }
    if (job == 1 && round == 2) throw std::runtime_error("robot 1 failed");
  };
  CHECK_THROWS_WITH(pool.run(50, fn), "robot 1 failed");
  // The pool stopped: ticks already taken by the other worker while the
  // exception unwound may still run (a window of microseconds, or one
  // descheduling), the remaining 40-odd rounds (0.4 s) do not.
  CHECK(last_round < 10);
}

TEST_CASE("periodic pool: no jobs, workers or period is refused") {
  CHECK_THROWS_AS(PeriodicPool(0, 1, 1ms), std::invalid_argument);
  CHECK_THROWS_AS(PeriodicPool(1, 0, 1ms), std::invalid_argument);
  CHECK_THROWS_AS(PeriodicPool(1, 1, 0ms), std::invalid_argument);
}
