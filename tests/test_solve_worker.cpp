// daemon/SolveWorker: stop() against a controller being replaced (config
// reload) on the worker thread. The ThreadSanitizer stage (scripts/test.sh)
// runs these: a stop() that touched the controller outside the worker's lock
// while a reload swapped it is a data race that build reports and fails on.
#include <catch2/catch.hpp>

#include <boost/asio.hpp>

#include <chrono>
#include <cmath>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "daemon/solve_worker.hpp"
#include "tests/helpers.hpp"

using namespace nmpc;
using namespace std::chrono_literals;

namespace {

MpcSettings light() { return test::mocap_settings(); }  // a solve of milliseconds

// A cold solve of seconds (N = 160, 30 obstacles beside the route, no budget).
MpcSettings heavy() {
  MpcSettings s = light();
  s.ocp.steps = 160;
  s.solver.max_iter = 3000;
  return s;
}
std::vector<Obstacle> obstacles() {
  std::vector<Obstacle> obs;
  for (int j = 0; j < 30; ++j) {
    Obstacle o;
    o.x = 5.0 + 0.5 * (j % 6);
    o.y = 2.0 + 0.5 * (j / 6);
    o.r = 0.1;
    obs.push_back(o);
  }
  return obs;
}

struct Results {
  std::vector<TickResult> ticks;
  std::vector<std::string> reconfigured;
};

SolveWorker::Job job(long seq) {
  SolveWorker::Job j;
  j.seq = seq;
  j.input.t_s = 0.25 * seq;
  j.input.pose[0] = 1.15;
  j.input.pose[1] = 1.55;
  j.input.pose[2] = 0.02;
  return j;
}

bool in_bounds(const Command& c) {
  return std::isfinite(c.v) && std::isfinite(c.omega) && c.v >= -0.3 && c.v <= 0.6 && std::fabs(c.omega) <= 0.7;
}

}  // namespace

TEST_CASE("SolveWorker: stop() ends a long solve of the controller a reload put in place") {
  boost::asio::io_context io;
  Results res;
  const auto goal = std::make_shared<GoalReference>(8.0, 4.0, 0.0);
  SolveWorker w(io, std::make_unique<MpcController>(light(), goal),
                [&](long, const TickResult& r, std::shared_ptr<const Plan>) { res.ticks.push_back(r); });
  w.reconfigure(heavy(), goal, std::make_shared<const World>(World{1, obstacles()}), false, [&](const std::string& e) { res.reconfigured.push_back(e); });
  {
    auto guard = boost::asio::make_work_guard(io);  // wait for the post, not return at once
    for (int i = 0; i < 6000 && res.reconfigured.empty(); ++i) io.run_one_for(10ms);
  }
  REQUIRE(res.reconfigured == std::vector<std::string>{""});
  w.submit(job(1));
  std::this_thread::sleep_for(100ms);  // the cold N = 160 solve is under way
  w.stop();                            // must reach the new controller's solve
  io.restart();
  io.poll();
  REQUIRE(res.ticks.size() <= 1);
  if (!res.ticks.empty()) {
    const TickResult& r = res.ticks[0];
    INFO("solve " << to_string(r.solve.status) << " after " << r.solve.iterations << " iterations");
    CHECK(r.solve.iterations < 3000);
    CHECK(r.solve.status != SolveStatus::Converged);  // ended by the abort, not by itself
    CHECK(in_bounds(r.command));
  }
}

TEST_CASE("SolveWorker: stop() while a reload builds the new controller, many times over") {
  const auto goal = std::make_shared<GoalReference>(2.0, 0.0, 1.0);
  for (int round = 0; round < 8; ++round) {
    boost::asio::io_context io;
    Results res;
    SolveWorker w(io, std::make_unique<MpcController>(light(), goal),
                  [&](long, const TickResult& r, std::shared_ptr<const Plan>) { res.ticks.push_back(r); });
    w.submit(job(1));
    MpcSettings s = light();
    s.ocp.steps = 20 + 10 * round;
    w.reconfigure(s, goal, std::make_shared<const World>(), true, [&](const std::string& e) { res.reconfigured.push_back(e); });
    w.submit(job(2));
    if (round % 2) std::this_thread::sleep_for(std::chrono::milliseconds(round));
    w.stop();
    io.poll();
    INFO("round " << round);
    for (const std::string& e : res.reconfigured) CHECK(e.empty());
    for (const TickResult& r : res.ticks) CHECK(in_bounds(r.command));
    // stop() again (the destructor does) is harmless.
    w.stop();
  }
}

TEST_CASE("SolveWorker: a tick whose command did not go out is not shifted: the next solve starts from it as it was") {
  // The robot stands at rest at (0, 0, 0), the goal 2 m ahead. Its first
  // tick's plan did not go out (the Service braked instead: a refusal, a
  // deadline replay, a STOP), so at the next STATUS the robot is where it was,
  // at rest: the same problem as the first tick's. Told so (unsent_t_s), the
  // controller starts from that tick's optimum unshifted; not told, it shifts
  // the iterate one interval, to where the robot did not go.
  const auto goal = std::make_shared<GoalReference>(2.0, 0.0, 0.0);
  auto second_solve = [&](bool told) {
    boost::asio::io_context io;
    std::vector<TickResult> ticks;
    SolveWorker w(io, std::make_unique<MpcController>(light(), goal),
                  [&](long, const TickResult& r, std::shared_ptr<const Plan>) { ticks.push_back(r); });
    auto run = [&](const SolveWorker::Job& j) {
      const std::size_t before = ticks.size();
      w.submit(j);
      io.restart();  // the previous guard's end stopped it
      auto guard = boost::asio::make_work_guard(io);
      for (int i = 0; i < 6000 && ticks.size() == before; ++i) io.run_one_for(10ms);
      REQUIRE(ticks.size() == before + 1);
    };
    SolveWorker::Job j1;
    j1.seq = 1;
    j1.input.t_s = 0.0;
    run(j1);
    REQUIRE(ticks[0].status == TickStatus::Solved);
    REQUIRE(ticks[0].command.v > 0.0);  // it would have driven off
    SolveWorker::Job j2 = j1;
    j2.seq = 2;
    j2.input.t_s = 0.25;
    j2.input.has_previous = true;  // what went out for t = 0: the brake
    j2.input.previous_t_s = 0.0;
    j2.input.previous = Command{0.0, 0.0};
    if (told) j2.unsent_t_s = 0.0;
    run(j2);
    return ticks[1];
  };
  const TickResult told = second_solve(true), shifted = second_solve(false);
  INFO("second solve: " << told.solve.iterations << " iterations from the unshifted iterate, "
                        << shifted.solve.iterations << " from the shifted one");
  CHECK(told.status == TickStatus::Solved);
  CHECK(shifted.status == TickStatus::Solved);
  CHECK(!told.cold);
  CHECK(!shifted.cold);
  // From the optimum of the same problem the solve has almost nothing to do.
  CHECK(told.solve.iterations < shifted.solve.iterations);
  CHECK(told.command.v == Approx(shifted.command.v).margin(1e-4));  // the same optimum either way
}
