// Receding-horizon controller: heading unwrap, warm start, fallback and
// braking, budget, and serialized solves across threads.
#include <catch2/catch.hpp>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <thread>
#include <unistd.h>

#include "solver/mpc.hpp"

using namespace nmpc;

namespace {
MpcSettings mocap_settings() {
  MpcSettings s;
  s.ocp.steps = 20;
  s.ocp.dt_s = 0.25;
  s.ocp.Q = {3, 2, 0.5};
  s.ocp.R = {4, 5};
  s.ocp.u_min = {-0.3, -0.7};
  s.ocp.u_max = {0.6, 0.7};
  return s;
}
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

TEST_CASE("Warm start from the shifted plan cuts Ipopt iterations") {
  MpcController mpc(mocap_settings(), std::make_shared<GoalReference>(3.8, -2.0, -1.5));
  double pose[3] = {1.15, 1.55, 0.02};
  const TickResult first = mpc.tick(0.0, pose);
  REQUIRE(first.status == TickStatus::Solved);
  // Move the robot to where the plan predicted and tick one interval later.
  const double* x1 = mpc.plan_state(1);
  pose[0] = x1[0];
  pose[1] = x1[1];
  pose[2] = x1[2];
  const TickResult second = mpc.tick(0.25, pose);
  REQUIRE(second.status == TickStatus::Solved);
  CHECK(second.solve.iterations * 2 <= first.solve.iterations);
}

TEST_CASE("A failed solve is never applied: fallback to the plan, then brake") {
  MpcSettings s = mocap_settings();
  MpcController mpc(s, std::make_shared<GoalReference>(3.0, 0.0, 0.0));
  const double pose[3] = {0.0, 0.0, 0.0};
  REQUIRE(mpc.tick(0.0, pose).status == TickStatus::Solved);
  const Command planned{mpc.plan_control(1)[0], mpc.plan_control(1)[1]};

  // An obstacle right on the robot makes every node infeasible.
  mpc.set_obstacles({{0.05, 0.0, 2.0}});
  const TickResult fb = mpc.tick(0.25, pose);
  CHECK(fb.status == TickStatus::Fallback);
  CHECK(fb.command.v == Approx(planned.v));
  CHECK(fb.command.omega == Approx(planned.omega));
  CHECK(in_bounds(mpc, fb.command));
  CHECK(fb.min_clearance_m < 0.0);

  // A new task has no plan: the command is braking, inside the bounds.
  mpc.set_reference(std::make_shared<GoalReference>(-3.0, 0.0, 0.0));
  const TickResult br = mpc.tick(0.5, pose);
  CHECK(br.status == TickStatus::Failed);
  CHECK(br.command.v == 0.0);
  CHECK(br.command.omega == 0.0);

  // Once the obstacle is gone the controller solves again: at once on a fast
  // build; a slow (sanitizer) build may need a tick or two, each within budget.
  mpc.set_obstacles({});
  int ticks = 0;
  TickStatus st = TickStatus::Failed;
  while (st != TickStatus::Solved && ticks < 5) st = mpc.tick(0.75 + 0.25 * ticks++, pose).status;
  CHECK(st == TickStatus::Solved);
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

TEST_CASE("A tiny wall-clock budget stops Ipopt and the command stays safe") {
  MpcSettings s = mocap_settings();
  s.budget_s = 1e-6;
  s.first_budget_s = 1e-6;
  MpcController mpc(s, std::make_shared<GoalReference>(3.8, -2.0, -1.5));
  const double pose[3] = {1.15, 1.55, 0.02};
  const TickResult r = mpc.tick(0.0, pose);
  CHECK(r.solve.status == SolveStatus::BudgetExceeded);
  CHECK(r.solve.iterations <= 1);
  CHECK(in_bounds(mpc, r.command));
  CHECK((r.status == TickStatus::Failed || r.status == TickStatus::Truncated));
}

TEST_CASE("Solves from two threads are serialized and agree with one thread") {
  auto run = [](double gx, Command& out) {
    MpcController mpc(mocap_settings(), std::make_shared<GoalReference>(gx, -2.0, -1.5));
    double pose[3] = {1.15, 1.55, 0.02};
    for (int k = 0; k < 30; ++k) {
      const TickResult r = mpc.tick(0.25 * k, pose);
      const double* x1 = mpc.plan_state(1);
      pose[0] = x1[0];
      pose[1] = x1[1];
      pose[2] = x1[2];
      out = r.command;
    }
  };
  Command seq_a, seq_b, par_a, par_b;
  run(3.8, seq_a);
  run(2.5, seq_b);
  std::thread ta(run, 3.8, std::ref(par_a)), tb(run, 2.5, std::ref(par_b));
  ta.join();
  tb.join();
  CHECK(par_a.v == Approx(seq_a.v).margin(1e-9));
  CHECK(par_a.omega == Approx(seq_a.omega).margin(1e-9));
  CHECK(par_b.v == Approx(seq_b.v).margin(1e-9));
  CHECK(par_b.omega == Approx(seq_b.omega).margin(1e-9));
}

TEST_CASE("Unknown Ipopt option and hessian_approximation are rejected at construction") {
  MpcSettings s = mocap_settings();
  s.solver.options = {{"no_such_option", 1}};
  CHECK_THROWS_WITH(MpcController(s, std::make_shared<GoalReference>(0, 0, 0)),
                    Catch::Contains("no_such_option"));
  s.solver.options = {{"hessian_approximation", std::string("limited-memory")}};
  CHECK_THROWS_WITH(MpcController(s, std::make_shared<GoalReference>(0, 0, 0)),
                    Catch::Contains("exact Hessian"));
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
