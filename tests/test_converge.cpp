// Every tick converges (lockstep, real Ipopt, an iteration budget per tick
// through solver.max_iter instead of a wall-clock one, so the results are the
// same on any machine): from standstill a long horizon with many obstacles
// moves at once, and a solve cut short converges when continued over a few
// ticks. The standstill start is nmpc-bench's standstill-* case: a point goal
// 9.5 m straight ahead, obstacles off the route (centres 0.9-3.5 m to either
// side, r 0.3).
#include <catch2/catch.hpp>

#include <cmath>
#include <limits>
#include <memory>
#include <random>
#include <string>

#include "app/setup.hpp"
#include "config/config.hpp"
#include "sim/closed_loop.hpp"
#include "sim/score.hpp"
#include "sim/sim_setup.hpp"
#include "solver/initial_guess.hpp"

using namespace nmpc;

namespace {

config::Config standstill(int N, int n_obs, int max_iter) {
  config::Config c = config::load_file(std::string(NMPC_SOURCE_DIR) + "/config/scenarios/ps-obst.json");
  c.steps = N;
  c.max_iter = max_iter;  // lockstep: the per-tick budget
  c.sim.start = {0.0, 0.0, 0.0};
  c.task.goal = {9.5, 0.0, 0.0};
  c.obstacles.clear();
  std::mt19937 rng(static_cast<unsigned>(N * 100 + n_obs));  // nmpc-bench's draw
  std::uniform_real_distribution<double> ux(1.0, 10.0), uy(0.9, 3.5);
  for (int i = 0; i < n_obs; ++i) c.obstacles.push_back({ux(rng), (i % 2 ? -1.0 : 1.0) * uy(rng), 0.3});
  return c;
}

struct Run {
  sim::RunLog log;
  int first_move = -1;  // first tick commanding a non-zero velocity
};

Run run(const config::Config& c, double duration_s, ColdGuess guess = ColdGuess::Rollout) {
  MpcSettings s = mpc_settings(c);
  s.cold_guess = guess;
  MpcController mpc(s, make_reference(c.task), make_obstacles(c.obstacles));
  sim::Plant plant(sim::plant_settings(c.sim), c.sim.start[0], c.sim.start[1], c.sim.start[2]);
  Run r;
  r.log = sim::run_closed_loop(mpc, plant, duration_s);
  for (std::size_t i = 0; i < r.log.ticks.size() && r.first_move < 0; ++i) {
    const Command& u = r.log.ticks[i].result.command;
    if (std::fabs(u.v) > 1e-6 || std::fabs(u.omega) > 1e-6) r.first_move = static_cast<int>(i);
  }
  return r;
}

}  // namespace

TEST_CASE("From standstill a long horizon with many obstacles moves within 2 ticks and reaches the goal",
          "[converge]") {
  // 30 Ipopt iterations per tick: what a 0.15 s budget holds at N = 160 with
  // 30 obstacles on this machine. From every node held at x_0 (the cold
  // start before the rollout) the same problem braked for 8 ticks (N = 160)
  // and 12 ticks (N = 80) before its first move (nmpc-bench --cold-guess hold).
  for (const auto& [N, n_obs] : {std::pair{160, 30}, std::pair{80, 12}}) {
    const config::Config c = standstill(N, n_obs, 30);
    const Run r = run(c, 30.0);
    const sim::PointScore e = sim::score_point(r.log, c.task.goal[0], c.task.goal[1], c.task.goal[2]);
    INFO("N " << N << ", " << n_obs << " obstacles: first move at tick " << r.first_move << ", cold solve "
              << r.log.ticks.front().result.solve.iterations << " iterations ("
              << to_string(r.log.ticks.front().result.solve.status) << "), final error "
              << std::hypot(e.err_x, e.err_y) << " m, " << e.err_theta << " rad");
    CHECK(r.first_move >= 0);
    CHECK(r.first_move <= 1);  // a non-zero command within 2 ticks
    CHECK(r.log.ticks.front().result.solve.status == SolveStatus::Converged);
    CHECK(std::hypot(e.err_x, e.err_y) <= 0.005);  // the thesis scenarios' accuracy (test_scenarios.cpp)
    CHECK(e.err_theta <= 0.01);
    CHECK(r.log.commands_in_bounds);
    CHECK(r.log.min_clearance_m >= 0.0);
    CHECK(sim::score_timing(r.log, 0).fallbacks == 0);
  }
}

TEST_CASE("A solve cut short converges when continued over a few ticks, and the ticks are counted",
          "[converge]") {
  // 3 iterations per tick: no solve of these problems converges in one tick.
  // Each cut-short iterate seeds the next tick's solve, which resumes at the
  // barrier it had reached, unshifted when its first control was not sent
  // (the robot braked and is still at its x_0). Measured: converged at tick 3
  // (N = 80, no obstacles) to tick 5 (30 obstacles).
  for (const auto& [N, n_obs] : {std::pair{80, 0}, std::pair{80, 30}, std::pair{160, 30}}) {
    const Run r = run(standstill(N, n_obs, 3), 10.0);
    int converged = -1;
    for (std::size_t i = 0; i < r.log.ticks.size() && converged < 0; ++i)
      if (r.log.ticks[i].result.solve.status == SolveStatus::Converged) converged = static_cast<int>(i);
    INFO("N " << N << ", " << n_obs << " obstacles: first converged tick " << converged);
    REQUIRE(converged >= 1);
    CHECK(converged <= 6);  // within a few ticks
    // Every tick before it was cut at max_iter and continued into the next:
    // the count says so, 0 at the cold start, then 1, 2, ...
    for (int i = 0; i <= converged; ++i) {
      const TickResult& k = r.log.ticks[i].result;
      INFO("tick " << i << ": " << to_string(k.solve.status) << ", continued " << k.continued_ticks);
      CHECK(k.continued_ticks == i);
      if (i < converged) CHECK(k.solve.status == SolveStatus::MaxIterations);
    }
    // Converged once, later solves start from a converged one: 0.
    CHECK(r.log.ticks[converged + 1].result.continued_ticks == 0);
    CHECK(r.log.commands_in_bounds);
  }
}

TEST_CASE("After a jump of the pose the solve starts cold, from the rollout, and converges", "[converge]") {
  // The robot follows its plan exactly for 8 ticks (warm starts), then is
  // re-localised 1 m to its left and 1 rad round: the shifted iterate is no
  // start for that pose; the rollout from it is.
  const config::Config c = standstill(80, 12, 30);
  MpcSettings s = mpc_settings(c);
  MpcController mpc(s, make_reference(c.task), make_obstacles(c.obstacles));
  double pose[3] = {0.0, 0.0, 0.0};
  for (int i = 0; i < 8; ++i) {
    const TickResult r = mpc.tick(0.25 * i, pose);
    INFO("tick " << i << ": " << to_string(r.solve.status));
    CHECK(r.cold == (i == 0));
    CHECK(r.solve.status == SolveStatus::Converged);
    std::copy(mpc.plan_state(1), mpc.plan_state(1) + 3, pose);
  }
  const double small[3] = {pose[0] + 0.05, pose[1], pose[2] + 0.05};  // within kJumpM, kJumpRad: warm
  const TickResult warm = mpc.tick(2.0, small);
  CHECK(!warm.cold);
  std::copy(mpc.plan_state(1), mpc.plan_state(1) + 3, pose);
  pose[1] += 1.0;
  pose[2] += 1.0;
  const TickResult jump = mpc.tick(2.25, pose);
  INFO("after the jump: " << to_string(jump.solve.status) << " in " << jump.solve.iterations << " iterations");
  CHECK(jump.cold);
  CHECK(jump.continued_ticks == 0);
  CHECK(jump.solve.status == SolveStatus::Converged);
  CHECK(jump.status == TickStatus::Solved);
}

TEST_CASE("solver.cold_guess: rollout by default, hold on request, anything else refused naming the key",
          "[converge][config]") {
  const config::Config def = config::load_text("{}", "t.json", NMPC_SOURCE_DIR);
  CHECK(def.cold_guess == "rollout");
  CHECK(mpc_settings(def).cold_guess == ColdGuess::Rollout);
  CHECK(MpcSettings{}.cold_guess == ColdGuess::Rollout);
  const config::Config hold = config::load_text(R"({"solver": {"cold_guess": "hold"}})", "t.json", NMPC_SOURCE_DIR);
  CHECK(mpc_settings(hold).cold_guess == ColdGuess::Hold);
  const config::Config roll = config::load_text(R"({"solver": {"cold_guess": "rollout"}})", "t.json", NMPC_SOURCE_DIR);
  CHECK(mpc_settings(roll).cold_guess == ColdGuess::Rollout);
  using Catch::Matchers::Contains;
  CHECK_THROWS_WITH(config::load_text(R"({"solver": {"cold_guess": "zero"}})", "t.json", NMPC_SOURCE_DIR),
                    Contains("solver.cold_guess") && Contains("\"zero\"") && Contains("rollout | hold"));
  CHECK_THROWS_WITH(config::load_text(R"({"solver": {"cold_guess": 1}})", "t.json", NMPC_SOURCE_DIR),
                    Contains("solver.cold_guess"));
}

namespace {

// nmpc-bench's sweep-N<N>-obs0: ps-obst without its obstacles, 2 mm / 2 mrad
// of pose noise, 60 s (most of it at the goal, where the noise keeps every
// warm start slightly off its plan).
config::Config noisy_goal(int N) {
  config::Config c = config::load_file(std::string(NMPC_SOURCE_DIR) + "/config/scenarios/ps-obst.json");
  c.steps = N;
  c.obstacles.clear();
  c.sim.noise_xy_m = 0.002;
  c.sim.noise_theta_rad = 0.002;
  return c;
}

struct Crawl {
  int max_iter = 0, fallbacks = 0, ticks = 0;
  double err = 0.0;
};

Crawl crawl(const config::Config& c, const SolverSettings* solver = nullptr) {
  MpcSettings s = mpc_settings(c);
  if (solver) s.solver = *solver;
  MpcController mpc(s, make_reference(c.task), make_obstacles(c.obstacles));
  sim::Plant plant(sim::plant_settings(c.sim), c.sim.start[0], c.sim.start[1], c.sim.start[2]);
  const sim::RunLog log = sim::run_closed_loop(mpc, plant, 60.0);
  Crawl k;
  for (std::size_t i = 1; i < log.ticks.size(); ++i) {  // the warm ticks
    const TickResult& r = log.ticks[i].result;
    k.max_iter += r.solve.status == SolveStatus::MaxIterations;
    k.fallbacks += r.status == TickStatus::Fallback || r.status == TickStatus::Braking;
    ++k.ticks;
  }
  const sim::PointScore e = sim::score_point(log, c.task.goal[0], c.task.goal[1], c.task.goal[2]);
  k.err = std::hypot(e.err_x, e.err_y);
  return k;
}

// The two capsule cases below: a 40-node problem (dt 0.25 s) toward a point
// goal, and its rollout guess from rest at the origin.
OcpSettings capsule_settings() {
  OcpSettings s;
  s.steps = 40;
  s.dt_s = 0.25;
  return s;
}

std::vector<double> rollout_from_origin(const Ocp& ocp) {
  std::vector<double> z(ocp.layout().n_vars(), 0.0);
  const double x0[3] = {0.0, 0.0, 0.0};
  rollout_guess(ocp, x0, Command{0.0, 0.0}, z.data());
  return z;
}

// The least clearance of any node of the guess from disc j's node radius.
double least_node_clearance(const Ocp& ocp, const std::vector<double>& z, int j) {
  const OcpLayout& L = ocp.layout();
  double least = std::numeric_limits<double>::infinity();
  for (int k = 0; k <= L.N; ++k)
    least = std::min(least, std::hypot(z[L.x(k)] - ocp.centre_x(j, k), z[L.x(k) + 1] - ocp.centre_y(j, k)) -
                                ocp.node_radius(j, k));
  return least;
}

}  // namespace

TEST_CASE("Under pose noise the warm solves at the goal stop at the noise's level, not at max_iter",
          "[converge][crawl]") {
  // With Ipopt's own acceptable stop (tol 1e-6 for 15 iterates, violation
  // 1e-2) some warm ticks at the goal crawled to max_iter (100): watchdog
  // steps, then tens of filter trials at alpha ~4e-4, mu 1e-6, inf_pr stuck
  // near 3e-6, and at N = 160 the robot braked on 4 of them. The acceptable
  // stop fitted to the noise (SolverSettings) takes such a point instead.
  for (const int N : {80, 160}) {
    const config::Config c = noisy_goal(N);
    SolverSettings ipopt_default = mpc_settings(c).solver;
    ipopt_default.acceptable_tol = 1e-6;
    ipopt_default.acceptable_iter = 15;
    ipopt_default.acceptable_violation = 1e-2;
    // and Ipopt's own multipliers' step, which fresh warm starts no longer take: with
    // it alone (min-dual-infeas) N = 80 no longer crawls either.
    ipopt_default.options.push_back({"alpha_for_y", std::string("primal")});
    const Crawl before = crawl(c, &ipopt_default);
    const Crawl after = crawl(c);
    INFO("N " << N << ": max_iter ticks " << before.max_iter << " -> " << after.max_iter << ", fallbacks "
              << before.fallbacks << " -> " << after.fallbacks << " of " << after.ticks << "; final error "
              << before.err << " -> " << after.err << " m");
    CHECK(before.max_iter >= 1);  // the crawl this guards against is there without the fit
    CHECK(after.max_iter == 0);
    CHECK(after.fallbacks == 0);
    CHECK(after.err <= 0.01);  // at the goal to the noise's level (2 mm a sample)
  }
}

TEST_CASE("The rollout guess goes round two obstacles whose node radii close the gap between them",
          "[converge]") {
  // Two discs 1 cm apart across the straight way to the goal: their node
  // radii overlap, so the gap is closed. Pushed away from each centre
  // separately, the guess ran straight into the gap (the pushes cancel
  // there), and the solve converged to a plan wedged in it, at rest (a
  // lagged-plant random field of test_lag stalled so). As one capsule, they
  // send the guess round the pair.
  const OcpSettings s = capsule_settings();
  auto model = std::make_shared<UnicycleModel>(s.dt_s, 2);
  Obstacle up, down;
  up.x = down.x = 2.0;
  up.y = 0.335;
  down.y = -0.335;
  up.r = down.r = 0.33;
  Ocp ocp(model, s, {up, down});
  for (auto& r : ocp.refs()) r = {4.0, 0.0, 0.0, 0.0, 0.0};
  REQUIRE(ocp.base_node_radius(0) + ocp.base_node_radius(1) > 0.67);  // the gap is closed
  const std::vector<double> z = rollout_from_origin(ocp);
  const double least = std::min(least_node_clearance(ocp, z, 0), least_node_clearance(ocp, z, 1));
  const double* end = &z[ocp.layout().x(ocp.layout().N)];
  INFO("least clearance of a node " << least << " m; last node (" << end[0] << ", " << end[1] << ")");
  CHECK(least >= 0.0);
  CHECK(end[0] > 2.5);                                    // past the pair
  CHECK(std::hypot(end[0] - 4.0, end[1]) < 1.0);          // and on to the goal
}

TEST_CASE("The rollout guess goes round a disc paired with one whose node radius holds the goal",
          "[converge]") {
  // Disc B stands across the way, its node radius overlapping that of disc A,
  // whose node radius holds the goal (the goal is 1 cm outside A itself). A
  // pushes nothing (the goal is in it); paired into a capsule with A, B
  // pushed nothing either, and the guess ran straight through B.
  const OcpSettings s = capsule_settings();
  auto model = std::make_shared<UnicycleModel>(s.dt_s, 2);
  Obstacle a, b;
  a.x = 4.0, a.y = 0.31, a.r = 0.3;
  b.x = 3.5, b.y = 0.0, b.r = 0.3;
  Ocp ocp(model, s, {a, b});
  for (auto& r : ocp.refs()) r = {4.0, 0.0, 0.0, 0.0, 0.0};
  REQUIRE(std::hypot(4.0 - a.x, 0.0 - a.y) < ocp.base_node_radius(0));               // A's node radius holds the goal
  REQUIRE(std::hypot(a.x - b.x, a.y - b.y) < ocp.base_node_radius(0) + ocp.base_node_radius(1));  // a capsule pair
  const double least = least_node_clearance(ocp, rollout_from_origin(ocp), 1);  // from B
  // The cold solve of the same start, through the controller.
  config::Config c = standstill(40, 0, 100);
  c.task.goal = {4.0, 0.0, 0.0};
  c.obstacles = {{a.x, a.y, a.r}, {b.x, b.y, b.r}};
  MpcController mpc(mpc_settings(c), make_reference(c.task), make_obstacles(c.obstacles));
  const double pose[3] = {0.0, 0.0, 0.0};
  const TickResult r = mpc.tick(0.0, pose);
  INFO("least clearance of a guess node from B " << least << " m; cold solve " << r.solve.iterations
                                                  << " iterations, " << to_string(r.solve.status));
  // Measured: 0.345 m and 36 iterations; without B's own push the guess
  // scraped along B at 0.008 m (the rollout's extreme-control escape), 41.
  CHECK(least >= 0.1);
  CHECK(r.status == TickStatus::Solved);
}

TEST_CASE("No stall is reported on the eight thesis scenarios (perfect plant), holding at the goal included",
          "[converge][stall]") {
  for (const char* id : {"ps-map", "ps-mocap", "ps-dgps", "ps-obst", "tt-map", "tt-mocap", "tt-dgps", "tt-obst"}) {
    const config::Config c = config::load_file(std::string(NMPC_SOURCE_DIR) + "/config/scenarios/" + id + ".json");
    auto mpc = make_controller(c);
    sim::Plant plant(sim::plant_settings(c.sim), c.sim.start[0], c.sim.start[1], c.sim.start[2]);
    const sim::RunLog log = sim::run_closed_loop(*mpc, plant, sim::scoring_duration_s(c));
    int stalled = 0;
    double longest = 0.0;
    for (const sim::TickRow& t : log.ticks) {
      stalled += t.result.stalled;
      longest = std::max(longest, t.result.stalled_s);
    }
    INFO(id << ": " << log.ticks.size() << " ticks, longest time without progress " << longest << " s");
    CHECK(stalled == 0);
  }
}

// An operator stop (or an outage) leaves the controller without ticks while
// controller time goes on: the first tick after it is not "stalled" for the
// length of the stop. ps-mocap's robot, 10 s without a tick, then the same pose.
TEST_CASE("No stall is reported on the first tick after a gap in the ticks (an operator stop)", "[converge][stall]") {
  const config::Config c = config::load_file(std::string(NMPC_SOURCE_DIR) + "/config/scenarios/ps-mocap.json");
  auto mpc = make_controller(c);
  TickInput in;
  in.pose[0] = c.sim.start[0];
  in.pose[1] = c.sim.start[1];
  in.pose[2] = c.sim.start[2];
  in.t_s = 0.0;
  const TickResult first = mpc->tick(in);
  REQUIRE(first.command.v != 0.0);  // the robot is far from its goal: a stop is a stop, not an arrival
  in.t_s = 10.0;                    // longer than the stall window, the robot where it was
  const TickResult after = mpc->tick(in);
  INFO("stalled_s after the gap " << after.stalled_s);
  CHECK_FALSE(after.stalled);
  CHECK(after.stalled_s < c.stall_window_s);
}

TEST_CASE("solver.stall_window_s: 8 s by default, a positive number of seconds, anything else refused naming the key",
          "[converge][stall]") {
  using Catch::Matchers::Contains;
  const config::Config def = config::load_text("{}", "t.json", NMPC_SOURCE_DIR);
  CHECK(mpc_settings(def).stall_window_s == 8.0);
  CHECK(MpcSettings{}.stall_window_s == 8.0);
  const config::Config three = config::load_text(R"({"solver": {"stall_window_s": 3}})", "t.json", NMPC_SOURCE_DIR);
  CHECK(mpc_settings(three).stall_window_s == 3.0);
  for (const char* bad : {"0", "-1", "\"5\"", "7200"})
    CHECK_THROWS_WITH(config::load_text(std::string(R"({"solver": {"stall_window_s": )") + bad + "}}", "t.json",
                                        NMPC_SOURCE_DIR),
                      Contains("solver.stall_window_s") && Contains(bad));
}

namespace {

// ps-obst on the perfect plant, driven tick by tick for `ticks` ticks; then
// the command of the last tick goes out (Sent), or does not and the robot runs
// on with the command before (a SKIP, RanOn) or stops (a STOP, Stood). Returns
// the iterations of the solve after that.
enum class Unsent { Sent, RanOn, Stood };
int next_iterations(Unsent what, int ticks) {
  const config::Config c = config::load_file(std::string(NMPC_SOURCE_DIR) + "/config/scenarios/ps-obst.json");
  MpcController mpc(mpc_settings(c), make_reference(c.task), make_obstacles(c.obstacles));
  sim::Plant plant(sim::plant_settings(c.sim), c.sim.start[0], c.sim.start[1], c.sim.start[2]);
  Command before{0.0, 0.0};
  TickInput in;
  for (int k = 0; k <= ticks; ++k) {
    const sim::PlantState m = plant.truth();
    in.t_s = k * c.dt_s;
    in.pose[0] = m.x, in.pose[1] = m.y, in.pose[2] = m.theta;
    in.v = m.v, in.omega = m.omega;
    const TickResult r = mpc.tick(in);
    if (k == ticks) return r.solve.iterations;
    Command sent = r.command;
    in.has_previous = false;
    if (k == ticks - 1 && what != Unsent::Sent) {
      mpc.command_not_sent(in.t_s);
      sent = what == Unsent::RanOn ? before : Command{0.0, 0.0};
      in.has_previous = true;
      in.previous_t_s = in.t_s;
      in.previous = sent;
    }
    before = sent;
    plant.command(sent.v, sent.omega);
    plant.advance(c.dt_s);
  }
  return -1;
}

}  // namespace

TEST_CASE("After a command that did not go out, the warm start fits where the robot went", "[converge][unsent]") {
  // Not shifting the plan fits only a robot that stood: one that ran on with
  // the command before (a SKIP, a deadline reply) is an interval further,
  // and the warm start then opens a gap at x_0.
  // Measured (sent / ran on / stood, after ticks 7, 15, 23): 11 / 11 / 2,
  // 9 / 9 / 3, 5 / 5 / 5; with the plan left unshifted the robot that ran on
  // took 13, 11 and 6.
  int sent_sum = 0, ran_on_sum = 0;
  for (const int ticks : {8, 16, 24}) {
    const int sent = next_iterations(Unsent::Sent, ticks);
    const int ran_on = next_iterations(Unsent::RanOn, ticks);
    const int stood = next_iterations(Unsent::Stood, ticks);
    INFO("after tick " << ticks - 1 << ": next solve " << sent << " iterations when sent, " << ran_on
                       << " when the robot ran on, " << stood << " when it stood");
    sent_sum += sent;
    ran_on_sum += ran_on;
    CHECK(stood <= sent + 3);  // a robot that stood still starts from the unshifted plan, as before
  }
  INFO("next solves, summed: " << sent_sum << " iterations when sent, " << ran_on_sum << " when the robot ran on");
  CHECK(ran_on_sum <= sent_sum + 1);  // as if the command had gone out (unshifted: 30 against 25)
}
