// Receding-horizon controller: heading unwrap, warm start, fallback and
// braking, budget, and serialized solves across threads.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <condition_variable>
#include <memory>
#include <mutex>
#include <cstdio>
#include <fstream>
#include <limits>
#include <random>
#include <thread>
#include <unistd.h>

#include "solver/mpc.hpp"
#include "tests/helpers.hpp"

using namespace nmpc;

namespace {
using test::mocap_settings;  // no wall-clock budget: the same results on any machine
bool in_bounds(const MpcController& m, const Command& c) {
  const auto& s = m.settings().ocp;
  return std::isfinite(c.v) && std::isfinite(c.omega) && c.v >= s.u_min[0] && c.v <= s.u_max[0] &&
         c.omega >= s.u_min[1] && c.omega <= s.u_max[1];
}
}  // namespace

TEST_CASE("Goal heading is unwrapped against the measured heading") {
  // Goal at theta = -3.0 seen from theta = 3.0, same position: a 0.28 rad turn
  // counter-clockwise through pi, not 6 rad clockwise.
  MpcController mpc(mocap_settings(), std::make_shared<GoalReference>(1.0, 2.0, -3.0));
  const double pose[3] = {1.0, 2.0, 3.0};
  const TickResult r = mpc.tick(0.0, pose);
  REQUIRE(r.status == TickStatus::Solved);
  CHECK(r.reference.theta == Approx(2 * kPi - 3.0));
  CHECK(r.error[2] == Approx(2 * kPi - 6.0));
  CHECK(r.command.omega > 0.0);
  const double final_heading = mpc.plan_state(20)[2];
  CHECK(final_heading == Approx(2 * kPi - 3.0).margin(0.01));
  // Same pose reported with heading wrapped the other way round: same command.
  MpcController mpc2(mocap_settings(), std::make_shared<GoalReference>(1.0, 2.0, -3.0));
  const double pose2[3] = {1.0, 2.0, 3.0 - 2 * kPi};
  const TickResult r2 = mpc2.tick(0.0, pose2);
  CHECK(r2.command.omega == Approx(r.command.omega).margin(1e-6));
  CHECK(r2.command.v == Approx(r.command.v).margin(1e-6));
}

TEST_CASE("Warm start from the shifted plan cuts Ipopt iterations from a disturbed pose") {
  // The robot is not where the plan predicted (3 cm, 2 cm and 0.05 rad off,
  // a pose the plan never contained): the shifted plan is a start to repair,
  // not a solution. The warm-started second tick must still need far fewer
  // Ipopt iterations than a cold solve of the very same problem.
  const std::vector<Obstacle> obs{{2.5, 0.0, 0.3}};
  MpcController mpc(mocap_settings(), std::make_shared<GoalReference>(3.8, -2.0, -1.5), obs);
  double pose[3] = {1.15, 1.55, 0.02};
  const TickResult first = mpc.tick(0.0, pose);
  REQUIRE(first.status == TickStatus::Solved);
  const double* x1 = mpc.plan_state(1);
  pose[0] = x1[0] + 0.03;
  pose[1] = x1[1] - 0.02;
  pose[2] = x1[2] + 0.05;
  const TickResult warm = mpc.tick(0.25, pose);
  REQUIRE(warm.status == TickStatus::Solved);
  // The same problem (pose, goal, obstacles; a point goal does not depend on
  // task time), solved cold by a controller that has no plan, from the guess
  // held at x_0 (the rollout guess, far closer, is measured in test_converge.cpp).
  MpcSettings held = mocap_settings();
  held.cold_guess = ColdGuess::Hold;
  MpcController fresh(held, std::make_shared<GoalReference>(3.8, -2.0, -1.5), obs);
  const TickResult cold = fresh.tick(0.25, pose);
  REQUIRE(cold.status == TickStatus::Solved);
  INFO("iterations: first " << first.solve.iterations << ", warm " << warm.solve.iterations << ", cold "
                            << cold.solve.iterations);
  CHECK(warm.solve.cost == Approx(cold.solve.cost).epsilon(1e-6));  // one optimum, two starts
  CHECK(warm.command.v == Approx(cold.command.v).margin(1e-5));
  CHECK(warm.command.omega == Approx(cold.command.omega).margin(1e-5));
  CHECK(warm.solve.iterations * 2 <= cold.solve.iterations);
}

TEST_CASE("From a disturbed pose primal-dual warm start beats primal-only and cold start by Ipopt iterations") {
  // The solver interface the controller uses: solve(budget, warm) takes z as
  // the primal start always; warm = true also starts from the multipliers
  // (and a small barrier), warm = false lets Ipopt initialize them. Solve at
  // one pose, shift the solution by one interval as the controller does,
  // then solve from a disturbed pose three ways.
  const MpcSettings s = mocap_settings();
  const std::vector<Obstacle> obs{{2.5, 0.0, 0.3}};
  const GoalReference goal(3.8, -2.0, -1.5);
  auto model = std::make_shared<UnicycleModel>(s.ocp.dt_s, s.substeps);
  struct Start {
    std::vector<double> z, lambda, zl, zu;
  };
  Ocp ocp(model, s.ocp, obs);
  const OcpLayout& L = ocp.layout();
  for (int k = 0; k <= L.N; ++k) ocp.refs()[k] = goal.at(0.25 * k);
  auto cold_z = [&](const double* x0) {
    std::vector<double> z(L.n_vars(), 0.0);
    for (int k = 0; k <= L.N; ++k) std::copy(x0, x0 + L.nx, &z[L.x(k)]);
    ocp.init_slacks(z.data());
    return z;
  };
  const double p0[3] = {1.15, 1.55, 0.02};
  Start solved;
  {
    IpoptSolver solver(ocp, s.solver);
    ocp.set_initial_state(p0);
    solver.z() = cold_z(p0);
    REQUIRE(solver.solve(std::numeric_limits<double>::infinity(), false).status == SolveStatus::Converged);
    solved = {solver.z(), solver.lambda(), solver.z_lower(), solver.z_upper()};
  }
  // Shift by one interval (as MpcController::warm_start does, which is
  // private): node k <- node k+1 (the last node propagated with
  // the last control), multipliers with their rows.
  Start shifted = solved;
  for (int k = 0; k < L.N; ++k) {
    const int src = k + 1;
    std::copy(&solved.z[L.x(src)], &solved.z[L.x(src)] + L.nx, &shifted.z[L.x(k)]);
    std::copy(&solved.zl[L.x(src)], &solved.zl[L.x(src)] + L.nx, &shifted.zl[L.x(k)]);
    std::copy(&solved.zu[L.x(src)], &solved.zu[L.x(src)] + L.nx, &shifted.zu[L.x(k)]);
    const int usrc = std::min(src, L.N - 1);
    std::copy(&solved.z[L.u(usrc)], &solved.z[L.u(usrc)] + L.nu, &shifted.z[L.u(k)]);
    std::copy(&solved.zl[L.u(usrc)], &solved.zl[L.u(usrc)] + L.nu, &shifted.zl[L.u(k)]);
    std::copy(&solved.zu[L.u(usrc)], &solved.zu[L.u(usrc)] + L.nu, &shifted.zu[L.u(k)]);
    std::copy(&solved.lambda[L.g_dyn(usrc)], &solved.lambda[L.g_dyn(usrc)] + L.nx, &shifted.lambda[L.g_dyn(k)]);
    if (k >= 1)
      for (int j = 0; j < L.n_obstacles; ++j) {
        shifted.lambda[L.g_obs(k, j)] = solved.lambda[L.g_obs(src, j)];
        if (L.slacks) {
          shifted.zl[L.s(k, j)] = solved.zl[L.s(src, j)];
          shifted.zu[L.s(k, j)] = solved.zu[L.s(src, j)];
        }
      }
  }
  model->step(&shifted.z[L.x(L.N - 1)], &shifted.z[L.u(L.N - 1)], &shifted.z[L.x(L.N)]);
  // Disturbed: 3 cm, 2 cm and 0.05 rad off where the plan put the robot.
  const double p1[3] = {solved.z[L.x(1)] + 0.03, solved.z[L.x(1) + 1] - 0.02, solved.z[L.x(1) + 2] + 0.05};
  std::copy(p1, p1 + 3, &shifted.z[L.x(0)]);
  ocp.init_slacks(shifted.z.data());

  auto solve_from = [&](const Start& start, bool warm) {
    IpoptSolver solver(ocp, s.solver);
    ocp.set_initial_state(p1);
    solver.z() = start.z;
    if (warm) {
      solver.lambda() = start.lambda;
      solver.z_lower() = start.zl;
      solver.z_upper() = start.zu;
    }
    return solver.solve(std::numeric_limits<double>::infinity(), warm);
  };
  const Start cold{cold_z(p1), {}, {}, {}};
  const SolveReport c = solve_from(cold, false), primal = solve_from(shifted, false), dual = solve_from(shifted, true);
  INFO("iterations: cold " << c.iterations << ", primal-only " << primal.iterations << ", primal-dual "
                           << dual.iterations);
  REQUIRE(c.status == SolveStatus::Converged);
  REQUIRE(primal.status == SolveStatus::Converged);
  REQUIRE(dual.status == SolveStatus::Converged);
  CHECK(primal.cost == Approx(c.cost).epsilon(1e-6));
  CHECK(dual.cost == Approx(c.cost).epsilon(1e-6));
  // Measured: cold 29, primal-only 13, primal-dual 9 (no budget: the same on
  // any machine). The multipliers are worth something beyond the primal point,
  // and the primal point beyond a cold start.
  CHECK(dual.iterations < primal.iterations);
  CHECK(primal.iterations < c.iterations);
  CHECK(dual.iterations * 2 <= c.iterations);
}

TEST_CASE("A failed solve is never applied: checked replay of the plan, else brake") {
  // Hard obstacle rows, so that a robot inside an obstacle makes the solve
  // infeasible (with soft rows it is solved: see the next test).
  MpcSettings s = mocap_settings();
  s.ocp.soft_obstacle_weight = 0.0;
  MpcController mpc(s, std::make_shared<GoalReference>(3.0, 0.0, 0.0));
  const double pose[3] = {0.0, 0.0, 0.0};
  REQUIRE(mpc.tick(0.0, pose).status == TickStatus::Solved);
  const Command planned = mpc.plan().u[1];
  REQUIRE(planned.v > 0.1);  // the plan drives off along +x

  // The robot is inside an obstacle behind it: no node can be feasible
  // (it cannot leave in one interval), but replaying the plan drives it out.
  mpc.set_obstacles({{-0.3, 0.0, 0.5}});
  const TickResult fb = mpc.tick(0.25, pose);
  CHECK(fb.solve.status == SolveStatus::Infeasible);
  CHECK(fb.status == TickStatus::Fallback);
  CHECK(fb.command.v == Approx(planned.v));
  CHECK(fb.command.omega == Approx(planned.omega));
  CHECK(in_bounds(mpc, fb.command));
  CHECK(fb.min_clearance_m < 0.0);

  // Inside an obstacle whose centre is ahead: replaying would go deeper: brake.
  mpc.set_obstacles({{0.05, 0.0, 2.0}});
  const TickResult deeper = mpc.tick(0.5, pose);
  CHECK(deeper.status == TickStatus::Braking);
  CHECK(std::string(deeper.brake_reason) == "plan goes deeper into an obstacle");
  CHECK(deeper.command.v == 0.0);
  CHECK(deeper.command.omega == 0.0);

  // A new task has no plan: the command is braking, inside the bounds.
  mpc.set_reference(std::make_shared<GoalReference>(-3.0, 0.0, 0.0));
  const TickResult br = mpc.tick(0.75, pose);
  CHECK(br.status == TickStatus::Braking);
  CHECK(std::string(br.brake_reason) == "no plan");
  CHECK(br.command.v == 0.0);
  CHECK(br.command.omega == 0.0);

  // Once the obstacle is gone the very next tick is solved (no budget: the
  // same on any machine).
  mpc.set_obstacles({});
  const TickResult gone = mpc.tick(1.0, pose);
  INFO("solver " << to_string(gone.solve.status) << " after " << gone.solve.iterations << " iterations");
  CHECK(gone.status == TickStatus::Solved);
}

TEST_CASE("Soft obstacle rows: from inside an obstacle the solve succeeds with a plan that leaves it") {
  MpcController mpc(mocap_settings(), std::make_shared<GoalReference>(3.0, 0.0, 0.0));
  mpc.set_obstacles({{-0.3, 0.0, 0.5}});  // the robot at the origin is 0.2 m inside its rim
  const double pose[3] = {0.0, 0.0, 0.0};
  const TickResult r = mpc.tick(0.0, pose);
  INFO("solver " << to_string(r.solve.status) << " after " << r.solve.iterations << " iterations; " << r.brake_reason);
  REQUIRE(r.status == TickStatus::Solved);
  CHECK(r.min_clearance_m < 0.0);
  CHECK(r.plan_slack > 0.0);
  // Out by the shortest way (ahead, the way to the goal), and clear after.
  const Obstacle& o = mpc.obstacles()[0];
  double last = -1.0;
  for (int k = 1; k <= mpc.ocp().layout().N; ++k) {
    const double d = std::hypot(mpc.plan_state(k)[0] - o.x, mpc.plan_state(k)[1] - o.y);
    CHECK(d >= last);
    last = d;
  }
  CHECK(last > mpc.ocp().base_node_radius(0));
  CHECK(r.command.v > 0.0);

  // With hard rows the same problem has no solution (and falls back).
  MpcSettings hard = mocap_settings();
  hard.ocp.soft_obstacle_weight = 0.0;
  MpcController h(hard, std::make_shared<GoalReference>(3.0, 0.0, 0.0), {{-0.3, 0.0, 0.5}});
  CHECK(h.tick(0.0, pose).solve.status == SolveStatus::Infeasible);
}

TEST_CASE("Goal tolerance: held once braking ends inside it, kept through noise, released by a push or a new task") {
  MpcSettings s = mocap_settings();
  s.ocp.accel = {0.3, 1.7};
  const GoalTolerance tol{0.01, 0.02};
  MpcController mpc(s, std::make_shared<GoalReference>(2.0, 0.0, 0.0, tol));
  // Far from the goal: solved, and the robot is commanded to drive.
  double pose[3] = {1.0, 0.0, 0.0};
  TickResult r = mpc.tick(0.0, pose);
  REQUIRE(r.status == TickStatus::Solved);
  double t = 0.0;
  for (int i = 0; i < 6; ++i) r = mpc.tick(t += 0.25, pose);
  REQUIRE(r.command.v > 0.2);
  // At the goal, but at this speed braking (0.3 m/s^2) would end beyond it: not held.
  pose[0] = 2.0;
  r = mpc.tick(t += 0.25, pose);
  CHECK(r.status == TickStatus::Solved);
  CHECK(!mpc.holding());
  // Slowed down by the solves, inside the tolerance: held, braking.
  pose[0] = 1.997;
  pose[2] = 0.01;
  int ticks = 0;
  while (!mpc.holding() && ticks++ < 40) r = mpc.tick(t += 0.25, pose);
  REQUIRE(mpc.holding());
  CHECK(r.status == TickStatus::Holding);
  CHECK(std::fabs(r.command.v) < 0.2);
  for (int i = 0; i < 10; ++i) r = mpc.tick(t += 0.25, pose);
  CHECK(r.command.v == 0.0);
  CHECK(r.command.omega == 0.0);
  // Noise within twice the tolerance, and single outliers beyond it: still held.
  std::mt19937 rng(4);
  std::normal_distribution<double> n(0.0, 0.004);
  for (int i = 0; i < 50; ++i) {
    double noisy[3] = {1.997 + n(rng), n(rng), 0.01 + n(rng)};
    if (i % 10 == 5) noisy[0] += 0.05;  // one tick outside 2 x tol
    r = mpc.tick(t += 0.25, noisy);
    CHECK(r.status == TickStatus::Holding);
  }
  // Pushed 5 cm off: held for kReleaseTicks - 1 ticks, then solved again.
  pose[0] = 1.95;
  for (int i = 1; i < MpcController::kReleaseTicks; ++i) CHECK(mpc.tick(t += 0.25, pose).status == TickStatus::Holding);
  r = mpc.tick(t += 0.25, pose);
  CHECK(r.status == TickStatus::Solved);
  CHECK(r.command.v > 0.0);
  // Without a tolerance the goal is never held.
  MpcController plain(s, std::make_shared<GoalReference>(2.0, 0.0, 0.0));
  const double at_goal[3] = {2.0, 0.0, 0.0};
  for (int i = 0; i < 5; ++i) CHECK(plain.tick(0.25 * i, at_goal).status == TickStatus::Solved);
  // A new task ends the hold.
  pose[0] = 1.997;
  for (int i = 0; i < 5; ++i) mpc.tick(t += 0.25, pose);
  REQUIRE(mpc.holding());
  mpc.set_reference(std::make_shared<GoalReference>(0.0, 0.0, 0.0, tol));
  CHECK(!mpc.holding());
  CHECK(mpc.tick(t += 0.25, pose).status == TickStatus::Solved);
}

TEST_CASE("Checked fallback: replays only a young plan that keeps clear of the obstacles as they are now") {
  // A plan straight along +x at 0.4 m/s from the origin, made at t = 0.
  Plan plan;
  plan.t_s = 0.0;
  plan.dt_s = 0.25;
  for (int k = 0; k <= 20; ++k) plan.x.push_back({0.1 * k, 0.0, 0.0});
  for (int k = 0; k < 20; ++k) plan.u.push_back({0.4, 0.0});
  const OcpSettings brake = mocap_settings().ocp;  // bounds; no acceleration limits
  const double pose[3] = {0.1, 0.0, 0.0};  // where the plan said it would be at t = 0.25

  // Clear road: the control for this interval is replayed.
  FallbackDecision d = checked_fallback(plan, 0.25, pose, {}, 2, brake);
  CHECK(d.replay);
  CHECK(d.command.v == 0.4);
  // Too old: three intervals on, with fallback_intervals = 2.
  d = checked_fallback(plan, 0.75, pose, {}, 2, brake);
  CHECK(!d.replay);
  CHECK(std::string(d.reason) == "plan too old");
  CHECK(checked_fallback(plan, 0.75, pose, {}, 3, brake).replay);
  // An obstacle set after the plan was made, 0.35 m ahead of the robot with
  // r = 0.2: the two intervals still to replay (0.2 m) reach it: brake.
  const std::vector<Obstacle> ahead{{0.1 + 0.35, 0.0, 0.2}};
  d = checked_fallback(plan, 0.25, pose, ahead, 2, brake);
  CHECK(!d.replay);
  CHECK(std::string(d.reason) == "plan hits an obstacle");
  CHECK(d.command.v == 0.0);
  // The same obstacle, but only one interval may be replayed (0.1 m): clear.
  CHECK(checked_fallback(plan, 0.25, pose, ahead, 1, brake).replay);
  // Beside the path: clear.
  CHECK(checked_fallback(plan, 0.25, pose, {{0.4, 0.5, 0.3}}, 2, brake).replay);
  // Inside an obstacle behind the robot: replaying drives it out: allowed.
  CHECK(checked_fallback(plan, 0.25, pose, {{0.0, 0.0, 0.3}}, 2, brake).replay);
  // Inside one whose centre is ahead: deeper: brake.
  d = checked_fallback(plan, 0.25, pose, {{0.3, 0.0, 0.5}}, 2, brake);
  CHECK(!d.replay);
  CHECK(std::string(d.reason) == "plan goes deeper into an obstacle");
  // No plan at all.
  CHECK(std::string(checked_fallback(Plan{}, 0.25, pose, {}, 2, brake).reason) == "no plan");

  // With acceleration limits (0.4 m/s^2: 0.1 m/s per interval) what is checked
  // is what would be sent and the ramp down after it: the two replayed
  // intervals end at x = 0.3, and from 0.4 m/s the ramp (0.3, 0.2, 0.1, 0 m/s,
  // each reached at the end of its interval by a drive that slews at 0.4 m/s^2)
  // takes it 0.4^2 / (2 * 0.4) = 0.2 m further, to x = 0.5.
  OcpSettings limited = brake;
  limited.accel = {0.4, 1.0};
  const Command last{0.4, 0.0};
  const std::vector<Obstacle> far{{0.63, 0.0, 0.1}};  // edge at 0.53: past the stop point
  d = checked_fallback(plan, 0.25, pose, far, 2, limited, &last);
  CHECK(d.replay);
  const std::vector<Obstacle> near{{0.53, 0.0, 0.05}};  // edge at 0.48: inside the ramp-down (past 0.45)
  d = checked_fallback(plan, 0.25, pose, near, 2, limited, &last);
  CHECK(!d.replay);
  CHECK(d.command.v == Approx(0.3));  // braking as fast as allowed
  // Without the limits the same obstacle is beyond the stop point: replayed.
  CHECK(checked_fallback(plan, 0.25, pose, near, 2, brake, &last).replay);
  // The dead time: the command in flight drives first (0.4 m/s for 0.5 s = 0.2 m).
  const std::vector<Obstacle> lead_hit{{0.1 + 0.15, 0.0, 0.05}};
  CHECK(checked_fallback(plan, 0.25, pose, lead_hit, 2, brake, &last, 0.5).reason ==
        std::string("plan hits an obstacle"));
}

TEST_CASE("unicycle_arc is the exact solution of the unicycle for constant controls") {
  const UnicycleModel fine(0.7, 400);  // RK4, tiny steps: the reference
  for (const double w : {0.0, 1e-12, 0.3, -1.1}) {
    const double p[3] = {0.3, -0.2, 0.8}, u[2] = {0.5, w};
    double a[3], b[3];
    unicycle_arc(p, u[0], u[1], 0.7, a);
    fine.step(p, u, b);
    for (int i = 0; i < 3; ++i) CHECK(a[i] == Approx(b[i]).margin(1e-10));
  }
}

TEST_CASE("Commands are clipped to the bounds and never NaN") {
  MpcSettings s = mocap_settings();
  s.ocp.u_min = {0.1, -0.2};  // zero outside the box: braking clips to it
  s.ocp.u_max = {0.5, 0.2};
  MpcController mpc(s, std::make_shared<GoalReference>(0, 0, 0));
  const Command b = mpc.brake();
  CHECK(b.v == 0.1);
  CHECK(b.omega == 0.0);
  const Command c = mpc.clip({std::nan(""), 5.0});
  CHECK(c.v == 0.1);
  CHECK(c.omega == 0.2);
}

TEST_CASE("The wall-clock budget stops a long solve near the budget and the command stays safe") {
  // A cold N = 160 problem with 30 obstacles, run unbudgeted to max_iter:
  // its time T and mean time per iteration m are this machine's, measured
  // now. With a budget of T / 3 (a budget that a third of the iterations fit
  // in, whatever the machine's speed) the solve must stop near it: the rule
  // is "stop when the next iteration, predicted to take as long as the last,
  // would end past the budget", so at most about one iteration past it. The
  // bound allows four mean iterations and 50 ms (a loaded machine's
  // variation); a budget ignored or checked late would run on towards T,
  // three budgets.
  MpcSettings s = mocap_settings();
  s.ocp.steps = 160;
  s.solver.max_iter = 24;
  s.cold_guess = ColdGuess::Hold;  // a long solve: the rollout guess converges within max_iter
  std::vector<Obstacle> obs;
  for (int j = 0; j < 30; ++j) obs.push_back({5.0 + 0.5 * (j % 6), 2.0 + 0.5 * (j / 6), 0.1});  // off the route
  const double pose[3] = {1.15, 1.55, 0.02};
  MpcController free(s, std::make_shared<GoalReference>(3.8, -2.0, -1.5), obs);
  const TickResult f = free.tick(0.0, pose);
  INFO("unbudgeted: " << 1e3 * f.solve.time_s << " ms, " << f.solve.iterations << " iterations");
  REQUIRE(f.solve.status == SolveStatus::MaxIterations);
  REQUIRE(f.solve.iterations == s.solver.max_iter);
  const double per_iteration = f.solve.time_s / f.solve.iterations;
  const double budget = f.solve.time_s / 3.0;

  s.budget_s = s.first_budget_s = budget;
  MpcController mpc(s, std::make_shared<GoalReference>(3.8, -2.0, -1.5), obs);
  const TickResult r = mpc.tick(0.0, pose);
  INFO("budget " << 1e3 * budget << " ms (mean iteration " << 1e3 * per_iteration << " ms): solve "
                 << 1e3 * r.solve.time_s << " ms, " << r.solve.iterations << " iterations");
  CHECK(r.solve.status == SolveStatus::BudgetExceeded);
  CHECK(r.solve.time_s <= budget + 4.0 * per_iteration + 0.05);
  CHECK(r.solve.iterations < f.solve.iterations);  // the budget, not max_iter, ended it
  CHECK(in_bounds(mpc, r.command));
  CHECK((r.status == TickStatus::Braking || r.status == TickStatus::Truncated));
}

namespace {
// All threads wait at each phase until every one is there: constructions,
// solves and destructions of the workers' controllers overlap.
class Barrier {
 public:
  explicit Barrier(int n) : n_(n) {}
  void wait() {
    std::unique_lock<std::mutex> lock(m_);
    const int gen = gen_;
    if (++count_ == n_) {
      count_ = 0;
      ++gen_;
      cv_.notify_all();
    } else {
      cv_.wait(lock, [&] { return gen != gen_; });
    }
  }

 private:
  std::mutex m_;
  std::condition_variable cv_;
  int n_, count_ = 0, gen_ = 0;
};

// One worker's script: four lives of a controller (built, ticked off the
// prediction with two rebuilds of the problem, destroyed). Returns every
// command, iteration count and cost, in order. With a barrier, the workers
// build their controllers together and solve together; lives of different
// lengths (by worker and life) make one worker's destruction and next
// construction fall during the others' solves.
std::vector<double> worker_trace(int worker, Barrier* barrier) {
  auto sync = [&] {
    if (barrier) barrier->wait();
  };
  std::vector<double> trace;
  const double gx = 2.0 + 0.6 * worker, gy = -2.0 + 0.3 * worker;
  for (int life = 0; life < 4; ++life) {
    sync();  // construction, concurrently
    auto mpc = std::make_unique<MpcController>(mocap_settings(), std::make_shared<GoalReference>(gx, gy, -1.5));
    sync();
    double pose[3] = {1.15 - 0.1 * worker, 1.55, 0.02 + 0.1 * life};
    const int ticks = 9 + 3 * ((worker + life) % 4);
    for (int k = 0; k < ticks; ++k) {
      if (k == 4) mpc->set_obstacles({{2.5, 0.0, 0.3}});                     // rebuild
      if (k == 8) mpc->set_obstacles({{2.5, 0.0, 0.3}, {3.0, -1.0, 0.2}});  // rebuild again
      const TickResult r = mpc->tick(0.25 * k, pose);
      trace.insert(trace.end(), {r.command.v, r.command.omega, static_cast<double>(r.solve.iterations),
                                 r.solve.cost, static_cast<double>(r.status)});
      const double* x1 = mpc->plan_state(1);
      pose[0] = x1[0] + 0.01;  // off the prediction: real work every tick
      pose[1] = x1[1];
      pose[2] = x1[2];
    }
    mpc.reset();  // destruction, while others solve or are destroyed
  }
  return trace;
}
}  // namespace

TEST_CASE("Controllers built, rebuilt, solved and destroyed in four threads at once give bitwise what each gives alone") {
  // Every Ipopt object is made, used and freed under the solver mutex (MUMPS
  // keeps global state): four controllers in four threads, whose
  // constructions, solves and destructions start together, must give exactly
  // (bitwise) what each gives alone, tick by tick.
  constexpr int kWorkers = 4;
  std::vector<std::vector<double>> serial(kWorkers), parallel(kWorkers);
  for (int w = 0; w < kWorkers; ++w) serial[w] = worker_trace(w, nullptr);
  for (int round = 0; round < 3; ++round) {
    Barrier barrier(kWorkers);
    std::vector<std::thread> threads;
    for (int w = 0; w < kWorkers; ++w)
      threads.emplace_back([&, w] { parallel[w] = worker_trace(w, &barrier); });
    for (std::thread& t : threads) t.join();
    for (int w = 0; w < kWorkers; ++w) {
      INFO("round " << round << ", worker " << w);
      REQUIRE(parallel[w].size() == serial[w].size());
      int differ = 0;
      for (std::size_t i = 0; i < serial[w].size(); ++i) differ += !(parallel[w][i] == serial[w][i]);
      CHECK(differ == 0);
    }
  }
  // The workers' scripts do differ: the comparison is not between equal runs.
  CHECK(serial[0] != serial[1]);
}

TEST_CASE("Unknown Ipopt options, hessian_approximation and per-solve options are rejected at construction") {
  MpcSettings s = mocap_settings();
  s.solver.options = {{"no_such_option", 1}};
  CHECK_THROWS_WITH(MpcController(s, std::make_shared<GoalReference>(0, 0, 0)),
                    Catch::Contains("no_such_option"));
  s.solver.options = {{"hessian_approximation", std::string("limited-memory")}};
  CHECK_THROWS_WITH(MpcController(s, std::make_shared<GoalReference>(0, 0, 0)),
                    Catch::Contains("exact Hessian"));
  // With nmpcd's LDL' no solver mutex is taken: another Ipopt linear solver is refused.
  s.solver.linear_solver = LinearSolver::Nmpc;
  s.solver.options = {{"linear_solver", std::string("mumps")}};
  CHECK_THROWS_WITH(MpcController(s, std::make_shared<GoalReference>(0, 0, 0)),
                    Catch::Contains("linear_solver") && Catch::Contains("nmpc"));
  s.solver.linear_solver = LinearSolver::Mumps;
  // Options nmpcd sets before every solve would be overwritten: refused.
  s.solver.options = {{"mu_init", 0.01}};
  CHECK_THROWS_WITH(MpcController(s, std::make_shared<GoalReference>(0, 0, 0)),
                    Catch::Contains("nmpcd sets it before every solve"));
  // An integer JSON value for a Number-valued option is accepted...
  s.solver.options = {{"bound_push", 1}};
  CHECK_NOTHROW(MpcController(s, std::make_shared<GoalReference>(0, 0, 0)));
  // ... but not a fraction for an Integer-valued one.
  s.solver.options = {{"max_soc", 1.5}};
  CHECK_THROWS_WITH(MpcController(s, std::make_shared<GoalReference>(0, 0, 0)), Catch::Contains("max_soc"));
}

TEST_CASE("Trajectory CSV: interpolated, heading unwrapped, bad rows named by file and line") {
  char path[] = "/tmp/nmpc-traj-XXXXXX";
  const int fd = mkstemp(path);
  REQUIRE(fd >= 0);
  close(fd);
  {
    std::ofstream f(path);
    f << "t,x,y,theta,v,omega\n";
    // A straight segment, then a turn whose heading crosses +pi (written wrapped).
    for (int i = 0; i <= 100; ++i) {
      const double t = 0.1 * i, th = i < 50 ? 3.0 : 3.0 + 0.02 * (i - 50);
      f << t << "," << 0.2 * t << "," << 0.0 << "," << wrap_angle(th) << ",0.2," << (i < 50 ? 0.0 : 0.2) << "\n";
    }
  }
  const TrajectoryReference ref(read_trajectory_csv(path));
  CHECK(ref.at(0.55).x == Approx(0.11));
  CHECK(ref.at(9.0).theta == Approx(3.0 + 0.02 * 40).margin(1e-9));  // continuous past pi
  CHECK(ref.at(20.0).v == 0.0);  // held at the end with zero velocity
  {
    std::ofstream f(path);
    f << "t,x,y,theta,v,omega\n0,0,0,0,0,0\n0.1,0,zero,0,0,0\n";
  }
  CHECK_THROWS_WITH(read_trajectory_csv(path), Catch::Contains(std::string(path) + ":3: bad number 'zero'"));
  {
    std::ofstream f(path);
    f << "t,x,y,theta,v,omega\n0,0,0,0,0,0\n0,1,0,0,0,0\n";
  }
  CHECK_THROWS_WITH(TrajectoryReference(read_trajectory_csv(path)), Catch::Contains("not strictly increasing"));
  std::remove(path);
}

TEST_CASE("A trajectory task is tracked closed-loop") {
  // Straight line at 0.2 m/s along +x, starting 10 cm to the side of it.
  std::vector<TrajectoryReference::Sample> s;
  for (int i = 0; i <= 300; ++i) s.push_back({0.1 * i, 0.02 * i, 0.0, 0.0, 0.2, 0.0});
  MpcController mpc(mocap_settings(), std::make_shared<TrajectoryReference>(s));
  double pose[3] = {0.0, 0.1, 0.0};
  const UnicycleModel plant(0.25, 50);
  for (int k = 0; k < 100; ++k) {  // 25 s
    const TickResult r = mpc.tick(0.25 * k, pose);
    REQUIRE(in_bounds(mpc, r.command));
    const double u[2] = {r.command.v, r.command.omega};
    double next[3];
    plant.step(pose, u, next);
    std::copy(next, next + 3, pose);
  }
  // The reference ended at x = 6 m at t = 30 s; by t = 25 s the robot is on the line.
  CHECK(std::fabs(pose[1]) < 1e-3);
  CHECK(pose[0] == Approx(0.2 * 25).margin(0.01));
}

TEST_CASE("EKF: averages pose noise on a robot at rest, follows a moving one, resets on a jump") {
  auto model = std::make_shared<UnicycleModel>(0.25, 2);
  EstimatorSettings es;
  es.pose_sigma_m = 0.005;
  es.heading_sigma_rad = 0.005;
  Ekf ekf(model, es);
  std::mt19937 rng(5);
  std::normal_distribution<double> n(0.0, 0.005);
  const double rest[3] = {1.0, 2.0, 0.5}, zero[2] = {0.0, 0.0};
  double z[3] = {rest[0] + n(rng), rest[1] + n(rng), rest[2] + n(rng)};
  ekf.reset(0.0, z);
  for (int k = 1; k <= 200; ++k) {
    ekf.predict(zero, 0.25);
    for (int i = 0; i < 3; ++i) z[i] = rest[i] + n(rng);
    REQUIRE(ekf.update(0.25 * k, z));
  }
  // 200 samples of 5 mm noise: the estimate is good to ~1 mm, far better than one sample.
  CHECK(std::hypot(ekf.state()[0] - rest[0], ekf.state()[1] - rest[1]) < 0.0015);
  CHECK(std::fabs(ekf.state()[2] - rest[2]) < 0.0015);
  // Driving at 0.4 m/s straight: the prediction carries it, the estimate stays on the truth.
  const double go[2] = {0.4, 0.0};
  double truth[3] = {rest[0], rest[1], rest[2]};
  for (int k = 201; k <= 240; ++k) {
    ekf.predict(go, 0.25);
    unicycle_arc(truth, 0.4, 0.0, 0.25, truth);
    for (int i = 0; i < 3; ++i) z[i] = truth[i] + n(rng);
    REQUIRE(ekf.update(0.25 * k, z));
  }
  CHECK(std::hypot(ekf.state()[0] - truth[0], ekf.state()[1] - truth[1]) < 0.004);
  // A relocalization 1 m away: not fused, the filter restarts from it.
  ekf.predict(go, 0.25);
  const double jump[3] = {truth[0] + 1.0, truth[1], truth[2]};
  CHECK(!ekf.update(0.25 * 241, jump));
  CHECK(ekf.state()[0] == jump[0]);
  // A heading reported wrapped across pi is a small innovation, not a jump.
  double w[3] = {0, 0, 3.13};
  ekf.reset(0.0, w);
  ekf.predict(zero, 0.25);
  w[2] = 3.15 - 2 * kPi;
  CHECK(ekf.update(0.25, w));
  CHECK(ekf.state()[2] == Approx(3.14).margin(0.01));
}

TEST_CASE("Dead time: the controller plans from the state its commands in flight will reach") {
  MpcSettings s = mocap_settings();
  s.dead_time_s = 0.25;
  MpcController mpc(s, std::make_shared<GoalReference>(3.0, 0.0, 0.0));
  // Told that 0.5 m/s straight ahead was sent for the STATUS 0.25 s ago: it
  // acts from t - 0.25 + 0.25 = t over the whole dead time: 0.125 m ahead.
  TickInput in;
  in.t_s = 1.0;
  in.v = 0.5;
  in.has_previous = true;
  in.previous_t_s = 0.75;
  in.previous = {0.5, 0.0};
  const TickResult r = mpc.tick(in);
  REQUIRE(r.status == TickStatus::Solved);
  CHECK(r.initial_state[0] == Approx(0.125).margin(1e-9));
  CHECK(r.initial_state[1] == Approx(0.0).margin(1e-12));
  CHECK(mpc.plan_state(0)[0] == Approx(0.125).margin(1e-9));  // x_0 of the OCP
  // No dead time: planned from the pose as measured.
  MpcController now(mocap_settings(), std::make_shared<GoalReference>(3.0, 0.0, 0.0));
  CHECK(now.tick(in).initial_state[0] == 0.0);
}

TEST_CASE("Acceleration limits: the plan ramps, the first control follows the last command sent, braking ramps down") {
  MpcSettings s = mocap_settings();
  s.ocp.accel = {0.3, 1.0};  // 0.075 m/s and 0.25 rad/s per 0.25 s interval
  MpcController mpc(s, std::make_shared<GoalReference>(3.0, 1.0, 0.0));
  TickInput in;
  in.has_previous = true;
  in.previous_t_s = -0.25;
  in.previous = {0.2, 0.0};  // driving at 0.2 m/s
  const TickResult r = mpc.tick(in);
  REQUIRE(r.status == TickStatus::Solved);
  CHECK(std::fabs(r.command.v - 0.2) <= 0.075 + 1e-9);
  CHECK(std::fabs(r.command.omega) <= 0.25 + 1e-9);
  const Plan& p = mpc.plan();
  double worst_v = 0, worst_w = 0;
  for (std::size_t k = 1; k < p.u.size(); ++k) {
    worst_v = std::max(worst_v, std::fabs(p.u[k].v - p.u[k - 1].v));
    worst_w = std::max(worst_w, std::fabs(p.u[k].omega - p.u[k - 1].omega));
  }
  CHECK(worst_v <= 0.075 + 1e-6);
  CHECK(worst_w <= 0.25 + 1e-6);
  CHECK(worst_v > 0.07);  // the limit is active: the plan accelerates as fast as allowed
  // Braking from 0.6 m/s: 0.525, not 0.
  const Command last{0.6, 0.5};
  const Command b = mpc.brake(&last);
  CHECK(b.v == Approx(0.525));
  CHECK(b.omega == Approx(0.25));
}

TEST_CASE("An Acceptable Ipopt result above accept_violation is not applied, within it it is") {
  // Ipopt's acceptable level made to trigger at the first iterate: a cold
  // start holding the measured 0.4 m/s with every node at x0 leaves shooting
  // gaps of 0.1 m, far above accept_violation.
  MpcSettings s = mocap_settings();
  s.solver.options = {{"acceptable_iter", 1},           {"acceptable_tol", 1e20},
                      {"acceptable_constr_viol_tol", 1.0}, {"acceptable_dual_inf_tol", 1e20},
                      {"acceptable_compl_inf_tol", 1e20}, {"acceptable_obj_change_tol", 1e20}};
  TickInput in;
  in.v = 0.5;
  in.omega = 0.6;
  for (const double accept : {1e-5, 1.0}) {
    s.accept_violation = accept;
    MpcController mpc(s, std::make_shared<GoalReference>(-1.0, 2.0, 2.5));
    const TickResult r = mpc.tick(in);
    INFO("accept_violation " << accept << ": solve " << to_string(r.solve.status) << ", violation "
                             << r.solve.max_violation << ", tick " << to_string(r.status));
    REQUIRE(r.solve.status == SolveStatus::Acceptable);
    REQUIRE(r.solve.max_violation > 1e-3);
    if (accept < r.solve.max_violation) {
      CHECK(r.status == TickStatus::Braking);  // no plan yet: brakes
      CHECK(!mpc.has_plan());
      CHECK(r.command.v < 0.4);
    } else {
      CHECK(r.status == TickStatus::Solved);  // the same result, allowed: applied
      CHECK(mpc.has_plan());
    }
  }
}

TEST_CASE("Checked fallback: each obstacle is checked where it will be at each sample's time") {
  Plan plan;
  plan.t_s = 0.0;
  plan.dt_s = 0.25;
  for (int k = 0; k <= 20; ++k) plan.x.push_back({0.1 * k, 0.0, 0.0});
  for (int k = 0; k < 20; ++k) plan.u.push_back({0.4, 0.0});
  OcpSettings brake;
  const double pose[3] = {0.1, 0.0, 0.0};
  // Far from the path now (1 m aside), but at 2 m/s it is on it at 0.75 s,
  // when the replayed plan has the robot at x = 0.3.
  Obstacle crossing{0.3, -1.0, 0.2};
  crossing.vy = 2.0;
  crossing.t = 0.25;
  crossing.max_speed = 0.0;  // on its line: no reach beyond it
  crossing.max_accel = 0.0;
  crossing.velocity_error = 0.0;
  Obstacle still = crossing;
  still.vy = 0.0;
  CHECK(checked_fallback(plan, 0.25, pose, {still}, 2, brake).replay);
  const FallbackDecision d = checked_fallback(plan, 0.25, pose, {crossing}, 2, brake);
  CHECK(!d.replay);
  CHECK(std::string(d.reason) == "plan hits an obstacle");
  // The start state's own time: the same pose 1 s later sees the obstacle
  // already past (centre at y = +1 at 1.25 s and moving on).
  CHECK(checked_fallback(plan, 0.25, pose, {crossing}, 2, brake, nullptr, 0.0, {}, 1.25).replay);
}

TEST_CASE("Track ids: an obstacle keeps its slot and multipliers across sets in any order, without ids order decides") {
  MpcSettings s = mocap_settings();
  auto make = [](double dx, bool ids, bool rotated) {
    std::vector<Obstacle> v;
    const double xs[3] = {1.2, 2.0, 2.8}, ys[3] = {0.1, -0.15, 0.1};
    for (int i = 0; i < 3; ++i) {
      Obstacle o{xs[i] + dx, ys[i], 0.3};
      o.id = ids ? 100 + i : -1;
      v.push_back(o);
    }
    if (rotated) std::rotate(v.begin(), v.begin() + 1, v.end());  // every obstacle at another index
    return v;
  };
  // The same sensor sequence (every set moved 1 cm and its order rotated
  // against the one before) with and without ids; no budget, so deterministic.
  auto run = [&](bool ids, MpcController*& out) {
    static std::unique_ptr<MpcController> keep[2];
    keep[ids] = std::make_unique<MpcController>(s, std::make_shared<GoalReference>(4.0, 0.0, 0.0), make(0.0, ids, false));
    MpcController& mpc = *keep[ids];
    out = &mpc;
    double pose[3] = {0.0, 0.0, 0.0};
    int iterations = 0;
    for (int k = 0; k < 12; ++k) {
      if (k > 0) mpc.set_obstacles(make(0.01 * k, ids, k % 2 == 1));
      const TickResult r = mpc.tick(0.25 * k, pose);
      REQUIRE(r.status == TickStatus::Solved);
      if (k > 0) iterations += r.solve.iterations;
      pose[0] = mpc.plan_state(1)[0], pose[1] = mpc.plan_state(1)[1], pose[2] = mpc.plan_state(1)[2];
    }
    return iterations;
  };
  MpcController* with = nullptr;
  MpcController* without = nullptr;
  const int it_ids = run(true, with);
  const int it_none = run(false, without);
  // Without ids the active obstacle's multipliers land on another's rows
  // (measured: 92 iterations with ids, 121 without).
  INFO("Ipopt iterations over 11 re-ordered sensor updates: with ids " << it_ids << ", without " << it_none);
  CHECK(it_ids < it_none);
  // The slot of each id survives a reordered set.
  int slot_of[3] = {-1, -1, -1};
  for (int j = 0; j < with->ocp().capacity(); ++j)
    if (with->ocp().active(j)) slot_of[with->ocp().slot(j).id - 100] = j;
  for (int i = 0; i < 3; ++i) REQUIRE(slot_of[i] >= 0);
  with->set_obstacles(make(0.5, true, false));  // the last set was rotated: this one reorders
  for (int i = 0; i < 3; ++i) {
    CHECK(with->ocp().active(slot_of[i]));
    CHECK(with->ocp().slot(slot_of[i]).id == 100 + i);
    CHECK(with->ocp().slot(slot_of[i]).x == Approx(make(0.5, true, false)[i].x));  // moved
  }
  // Without ids a set of the same size is taken in order: the slot that held
  // the first obstacle now holds the last (the multipliers are another's).
  int first = -1;
  for (int j = 0; j < without->ocp().capacity(); ++j)
    if (without->ocp().active(j) && without->ocp().slot(j).x < 1.4) first = j;
  REQUIRE(first >= 0);
  without->set_obstacles(make(0.5, false, false));
  CHECK(without->ocp().slot(first).x == Approx(make(0.5, false, false)[2].x));
}

TEST_CASE("Invalid obstacles are refused with the key and the value, and the previous world stays") {
  MpcController mpc(mocap_settings(), std::make_shared<GoalReference>(3.0, 0.0, 0.0), {{1.0, 1.0, 0.3}});
  const long gen = mpc.world_generation();
  Obstacle fast{2.0, 0.0, 0.3};
  fast.vx = 12.0;
  CHECK_THROWS_WITH(mpc.set_obstacles({fast}), Catch::Contains("obstacles[0].|(vx, vy)|") && Catch::Contains("12"));
  Obstacle nan{2.0, 0.0, 0.3};
  nan.vy = std::nan("");
  CHECK_THROWS_WITH(mpc.set_obstacles({{1.0, 0.0, 0.3}, nan}), Catch::Contains("obstacles[1].vy"));
  CHECK_THROWS_WITH(mpc.set_obstacles({{1.0, 0.0, 0.0}}), Catch::Contains("obstacles[0].r"));
  Obstacle a{1.0, 0.0, 0.3}, b{2.0, 0.0, 0.3};
  a.id = b.id = 4;
  CHECK_THROWS_WITH(mpc.set_obstacles({a, b}), Catch::Contains("obstacles[1].id = 4: repeated"));
  REQUIRE(mpc.obstacles().size() == 1);
  CHECK(mpc.obstacles()[0].x == 1.0);
  CHECK(mpc.world_generation() == gen);
  CHECK(why_invalid(Obstacle{1.0, 2.0, 0.3}).empty());
}

TEST_CASE("Pruning counts a bounded obstacle's reach: a person standing just beyond the horizon's reach takes a slot, a box there does not") {
  MpcSettings s = mocap_settings();
  s.ocp.reach_cap_m = 0.3;
  const double vmax = std::max(std::fabs(s.ocp.u_min[0]), std::fabs(s.ocp.u_max[0]));
  const double horizon = (s.ocp.steps + 1) * s.ocp.dt_s;
  // Beyond the pruning distance without the reach, within it with the reach (capped: the horizon is long).
  const double d = obstacle_node_radius(0.3, s.ocp) + vmax * horizon + 0.5 * s.ocp.reach_cap_m;
  Obstacle person{0.0, d, 0.3};
  person.kind = ObstacleKind::Person;  // standing, but it may walk at 1.5 m/s
  person.id = 1;
  Obstacle box{0.0, -d, 0.3};
  box.kind = ObstacleKind::Static;
  box.id = 2;
  REQUIRE(obstacle_reach(person, horizon, s.ocp) == s.ocp.reach_cap_m);
  REQUIRE(obstacle_reach(box, horizon, s.ocp) == 0.0);
  MpcController mpc(s, std::make_shared<GoalReference>(5.0, 0.0, 0.0), {person, box});
  const double pose[3] = {0.0, 0.0, 0.0};
  const TickResult r = mpc.tick(0.0, pose);
  CHECK(r.status == TickStatus::Solved);
  const std::vector<Obstacle> in = mpc.ocp().obstacles();
  REQUIRE(in.size() == 1);
  CHECK(in[0].id == 1);
}
