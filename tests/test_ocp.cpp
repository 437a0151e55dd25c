// The transcription: every derivative block against finite differences,
// Ipopt's own second-order derivative checker, a problem with a known optimum,
// and the between-node clearance bound.
#include <catch2/catch.hpp>

#include <Eigen/Dense>
#include <cmath>
#include <limits>
#include <random>
#include <tuple>

#include "solver/ipopt_solver.hpp"
#include "solver/ocp.hpp"
#include "tests/helpers.hpp"

using namespace nmpc;

namespace {

OcpSettings small_settings() { return test::small_ocp_settings(); }

// A point away from any symmetry: states and controls all non-zero.
std::vector<double> test_point(const Ocp& ocp, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> d(-1.0, 1.0);
  const OcpLayout& L = ocp.layout();
  std::vector<double> z(L.n_vars());
  for (double& v : z) v = d(rng);
  for (int k = 0; k <= L.N; ++k) z[L.x(k) + 2] = 2.5 + 0.3 * d(rng);
  std::copy(ocp.initial_state(), ocp.initial_state() + L.nx, z.begin());  // x_0 as fixed
  return z;
}

// actuated: the lag model (5 states) with acceleration-limit rows. moving:
// the obstacles move (node k's rows use the centres at t0 + k dt). brake:
// brake-aware rows with finite limits (the kinematic model gets the
// actuated one's acceleration rows, and a harder brake), stop node 3.
Ocp make_ocp(OcpSettings s, bool actuated = false, bool moving = false, bool brake = false) {
  std::shared_ptr<const DiscreteModel> model;
  if (brake) {
    s.brake_aware = true;
    s.stop_node = 3;
    s.accel = {0.3, 1.7};
    s.brake = {0.5, 2.0};
  }
  if (actuated) {
    model = std::make_shared<ActuatedUnicycleModel>(s.dt_s, 2, ActuatedUnicycleDynamics{0.3, 0.2});
    s.accel = {0.3, 1.7};
  } else {
    model = std::make_shared<UnicycleModel>(s.dt_s, 2);
  }
  std::vector<Obstacle> obs{{0.2, 0.1, 0.3}, {-0.5, 0.4, 0.2}};
  if (moving) {
    obs[0].vx = 0.4, obs[0].vy = -0.3, obs[0].t = 1.0, obs[0].id = 7;
    obs[1].vx = -0.2, obs[1].vy = 0.5, obs[1].t = 1.5;
  }
  Ocp ocp(model, s, obs);
  if (moving) ocp.set_time(1.7);
  const CircleReference circle(0.1, -0.2, 1.5, 0.15);
  for (int k = 0; k <= s.steps; ++k) ocp.refs()[k] = circle.at(2.0 + k * s.dt_s);
  const double x0[5] = {0.1, 0.2, 2.6, 0.3, -0.1};
  ocp.set_initial_state(x0);
  return ocp;
}

// Dense Lagrangian Hessian from the sparse lower triangle.
Eigen::MatrixXd dense_hessian(Ocp& ocp, const std::vector<double>& z, double sigma,
                              const std::vector<double>& lambda) {
  const OcpLayout& L = ocp.layout();
  std::vector<int> r(L.nnz_hess()), c(L.nnz_hess());
  std::vector<double> v(L.nnz_hess());
  ocp.hessian_structure(r.data(), c.data());
  ocp.invalidate();
  ocp.hessian_values(z.data(), sigma, lambda.data(), v.data());
  Eigen::MatrixXd H = Eigen::MatrixXd::Zero(L.n_vars(), L.n_vars());
  for (int i = 0; i < L.nnz_hess(); ++i) {
    REQUIRE(r[i] >= c[i]);  // lower triangle only
    H(r[i], c[i]) += v[i];
    if (r[i] != c[i]) H(c[i], r[i]) += v[i];
  }
  return H;
}

Eigen::MatrixXd dense_jacobian(Ocp& ocp, const std::vector<double>& z) {
  const OcpLayout& L = ocp.layout();
  std::vector<int> r(L.nnz_jac()), c(L.nnz_jac());
  std::vector<double> v(L.nnz_jac());
  ocp.jacobian_structure(r.data(), c.data());
  ocp.invalidate();
  ocp.jacobian_values(z.data(), v.data());
  Eigen::MatrixXd J = Eigen::MatrixXd::Zero(L.n_cons(), L.n_vars());
  for (int i = 0; i < L.nnz_jac(); ++i) J(r[i], c[i]) += v[i];
  return J;
}

Eigen::VectorXd lagrangian_gradient(Ocp& ocp, const std::vector<double>& z, double sigma,
                                    const std::vector<double>& lambda) {
  const OcpLayout& L = ocp.layout();
  std::vector<double> g(L.n_vars());
  ocp.gradient(z.data(), g.data());
  const Eigen::VectorXd lam = Eigen::Map<const Eigen::VectorXd>(lambda.data(), L.n_cons());
  return sigma * Eigen::Map<Eigen::VectorXd>(g.data(), L.n_vars()) +
         dense_jacobian(ocp, z).transpose() * lam;
}

}  // namespace

TEST_CASE("OCP gradient and constraint Jacobian match central differences") {
  const bool actuated = GENERATE(false, true);
  const bool moving = GENERATE(false, true);
  const bool brake = GENERATE(false, true);
  INFO((moving ? "moving obstacles" : "static obstacles") << (brake ? ", brake-aware" : ""));
  // Also at the shipped weights (terminal factor 1e4, soft rows 1e8 per m^2),
  // with the slacks at 0 so that f stays ~1e5; the tolerance is then the
  // differences' rounding bound, 10 eps |f| / h.
  const bool shipped = GENERATE(false, true);
  INFO((actuated ? "actuated model with acceleration rows" : "kinematic model")
       << (shipped ? ", shipped weights" : ", moderate weights"));
  OcpSettings s = small_settings();
  if (shipped) {
    s.terminal_factor = OcpSettings{}.terminal_factor;
    s.soft_obstacle_weight = OcpSettings{}.soft_obstacle_weight;
  }
  Ocp ocp = make_ocp(s, actuated, moving, brake);
  const OcpLayout& L = ocp.layout();
  CHECK((L.stop > 0) == brake);
  std::vector<double> z = test_point(ocp, 7);
  if (shipped) std::fill(z.end() - L.n_slacks(), z.end(), 0.0);
  std::vector<double> grad(L.n_vars());
  ocp.gradient(z.data(), grad.data());
  const Eigen::MatrixXd J = dense_jacobian(ocp, z);
  const double h = 1e-6;
  const double tol = std::max(1e-6, 10.0 * 2.2e-16 * std::fabs(ocp.objective(z.data())) / h);
  if (shipped) CHECK(tol < 1e-2);  // still a test: gradients here are O(1) to O(1e4)
  for (int c = 0; c < L.n_vars(); ++c) {
    std::vector<double> zp = z, zm = z;
    zp[c] += h;
    zm[c] -= h;
    INFO("variable " << c);
    CHECK(grad[c] == Approx((ocp.objective(zp.data()) - ocp.objective(zm.data())) / (2 * h)).margin(tol));
    std::vector<double> gp(L.n_cons()), gm(L.n_cons());
    ocp.constraints(zp.data(), gp.data());
    ocp.constraints(zm.data(), gm.data());
    for (int r = 0; r < L.n_cons(); ++r) CHECK(J(r, c) == Approx((gp[r] - gm[r]) / (2 * h)).margin(1e-6));
  }
}

TEST_CASE("OCP Lagrangian Hessian matches differences of the exact gradient") {
  const bool actuated = GENERATE(false, true);
  const bool moving = GENERATE(false, true);
  const bool brake = GENERATE(false, true);
  INFO((actuated ? "actuated model with acceleration rows" : "kinematic model")
       << (moving ? ", moving obstacles" : ", static obstacles") << (brake ? ", brake-aware" : ""));
  Ocp ocp = make_ocp(small_settings(), actuated, moving, brake);
  const OcpLayout& L = ocp.layout();
  const std::vector<double> z = test_point(ocp, 11);
  std::vector<double> lambda(L.n_cons());
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> d(-2.0, 2.0);
  for (double& l : lambda) l = d(rng);
  const double sigma = 0.7;
  const Eigen::MatrixXd H = dense_hessian(ocp, z, sigma, lambda);
  const double h = 1e-6;
  double worst = 0.0;
  for (int c = 0; c < L.n_vars(); ++c) {
    std::vector<double> zp = z, zm = z;
    zp[c] += h;
    zm[c] -= h;
    const Eigen::VectorXd col =
        (lagrangian_gradient(ocp, zp, sigma, lambda) - lagrangian_gradient(ocp, zm, sigma, lambda)) / (2 * h);
    worst = std::max(worst, (H.col(c) - col).cwiseAbs().maxCoeff());
  }
  CHECK(worst < 1e-6);
  CHECK(H.norm() > 1.0);  // the check is not vacuous
}

TEST_CASE("Ipopt's second-order derivative checker finds no error") {
  const bool actuated = GENERATE(false, true);
  const bool moving = GENERATE(false, true);
  const bool brake = GENERATE(false, true);
  INFO((actuated ? "actuated model with acceleration rows" : "kinematic model")
       << (moving ? ", moving obstacles" : ", static obstacles") << (brake ? ", brake-aware" : ""));
  OcpSettings s = small_settings();
  Ocp ocp = make_ocp(s, actuated, moving, brake);
  IpoptSolver solver(ocp, SolverSettings{});
  const std::vector<double> z = test_point(ocp, 5);
  std::copy(z.begin(), z.end(), solver.z().begin());
  // x_0 must sit at its fixed value for Ipopt to accept the point as given.
  std::copy(ocp.initial_state(), ocp.initial_state() + ocp.layout().nx, solver.z().begin());
  const std::string report = solver.derivative_test(1e-7, 1e-5);
  INFO(report);
  REQUIRE(report.find("Starting derivative checker for second derivatives") != std::string::npos);
  CHECK(report.find("No errors detected by derivative checker.") != std::string::npos);
}

TEST_CASE("OCP with a known optimum: one interval, terminal cost, straight ahead") {
  // Start at the origin facing +x, goal (g, 0, 0), N = 1. By symmetry omega = 0
  // and x_1 = (v dt, 0, 0), so J(v) = Q0 g^2 + R0 v^2 + P0 (g - v dt)^2 with
  // minimiser v* = P0 g dt / (R0 + P0 dt^2).
  OcpSettings s;
  s.steps = 1;
  s.dt_s = 0.5;
  s.Q = {1, 1, 1};
  s.R = {2, 3};
  s.terminal_factor = 4.0;
  s.u_min = {-1.0, -1.0};
  s.u_max = {1.0, 1.0};
  auto model = std::make_shared<UnicycleModel>(s.dt_s, 1);
  const double g = 0.8;
  const double P0 = 4.0, R0 = 2.0, dt = 0.5;
  const double v_star = P0 * g * dt / (R0 + P0 * dt * dt);

  Ocp ocp(model, s, {});
  ocp.refs()[0] = ocp.refs()[1] = {g, 0.0, 0.0, 0.0, 0.0};
  const double x0[3] = {0, 0, 0};
  ocp.set_initial_state(x0);
  IpoptSolver solver(ocp, SolverSettings{});
  const SolveReport r = solver.solve(10.0, false);
  REQUIRE(r.status == SolveStatus::Converged);
  const OcpLayout& L = ocp.layout();
  CHECK(solver.z()[L.u(0)] == Approx(v_star).epsilon(1e-7));
  CHECK(std::fabs(solver.z()[L.u(0) + 1]) < 1e-8);
  CHECK(r.cost == Approx(g * g + R0 * v_star * v_star + P0 * std::pow(g - v_star * dt, 2)).epsilon(1e-8));

  // With an active bound the optimum sits on it, with a positive bound multiplier.
  s.u_max = {0.3, 1.0};
  Ocp bounded(model, s, {});
  bounded.refs()[0] = bounded.refs()[1] = {g, 0.0, 0.0, 0.0, 0.0};
  bounded.set_initial_state(x0);
  IpoptSolver solver2(bounded, SolverSettings{});
  REQUIRE(solver2.solve(10.0, false).status == SolveStatus::Converged);
  CHECK(solver2.z()[L.u(0)] == Approx(0.3).epsilon(1e-6));
  CHECK(solver2.z_upper()[L.u(0)] > 1e-3);
}

TEST_CASE("Ipopt reads nmpcd's clock for its timing, not getrusage") {
  // nmpcd's Ipopt::CpuTime() takes the place of libipopt's (ipopt_solver.cpp):
  // Ipopt times its tasks on every iteration, so a solve of a few iterations
  // reads it many times. Zero reads would mean libipopt binds its own clock
  // (e.g. linked -Bsymbolic) and every tick pays ~770 getrusage calls again.
  OcpSettings s;
  s.steps = 5;
  s.dt_s = 0.2;
  s.u_min = {-1.0, -1.0};
  s.u_max = {1.0, 1.0};
  auto model = std::make_shared<UnicycleModel>(s.dt_s, 1);
  Ocp ocp(model, s, {});
  for (auto& r : ocp.refs()) r = {1.0, 0.5, 0.3, 0.0, 0.0};
  const double x0[3] = {0, 0, 0};
  ocp.set_initial_state(x0);
  IpoptSolver solver(ocp, SolverSettings{});
  const std::int64_t before = ipopt_clock_reads();
  const SolveReport r = solver.solve(10.0, false);
  REQUIRE(r.status == SolveStatus::Converged);
  REQUIRE(r.iterations >= 3);
  CHECK(ipopt_clock_reads() - before >= 4 * r.iterations);
}

TEST_CASE("Lag rows keep every command within accel tau of the achieved velocity, and stay feasible") {
  OcpSettings s;
  s.steps = 10;
  s.dt_s = 0.25;
  s.accel = {0.3, 1.7};
  const double tau[2] = {0.3, 0.2};
  auto model = std::make_shared<ActuatedUnicycleModel>(s.dt_s, 2, ActuatedUnicycleDynamics{tau[0], tau[1]});
  // Far goal ahead and to the left: the plan wants full speed and turn at once.
  auto solve_from = [&](const double v0, const double u_prev_v) {
    Ocp ocp(model, s, {});
    for (auto& r : ocp.refs()) r = {3.0, 1.0, 0.5, 0.0, 0.0};
    const double x0[5] = {0, 0, 0, v0, 0};
    ocp.set_initial_state(x0);
    const double u_prev[2] = {u_prev_v, 0.0};
    ocp.set_previous_control(u_prev);
    IpoptSolver solver(ocp, SolverSettings{});
    const SolveReport r = solver.solve(10.0, false);
    const OcpLayout& L = ocp.layout();
    REQUIRE(L.lag_rows);
    CHECK(r.status == SolveStatus::Converged);
    double worst[2] = {0, 0};
    for (int k = 0; k < L.N; ++k)
      for (int i = 0; i < 2; ++i)
        worst[i] = std::max(worst[i], std::fabs(solver.z()[L.u(k) + i] - solver.z()[L.x(k) + kPoseSize + i]));
    return std::make_tuple(ocp.lag_bound(0), ocp.lag_bound(1), worst[0], worst[1]);
  };
  // At rest: the bound is accel tau, and the plan uses it (it is the binding limit).
  auto [b_v, b_w, w_v, w_w] = solve_from(0.0, 0.0);
  CHECK(b_v == Approx(0.3 * 0.3));
  CHECK(b_w == Approx(1.7 * 0.2));
  CHECK(w_v <= b_v + 1e-6);
  CHECK(w_w <= b_w + 1e-6);
  CHECK(w_v >= 0.9 * b_v);  // active: without the rows the first steps would be larger
  // The drive reports 0.5 m/s while the last command was 0 (a wheel that ran
  // away, an estimate off): u_0 may be at most accel dt = 0.075 from 0, which
  // is 0.425 from v0. The bound widens by that gap; the problem stays feasible.
  auto [b2_v, b2_w, w2_v, w2_w] = solve_from(0.5, 0.0);
  CHECK(b2_v == Approx(0.09 + (0.5 - 0.075)));
  CHECK(b2_w == Approx(1.7 * 0.2));
  CHECK(w2_v <= b2_v + 1e-6);
}

TEST_CASE("Obstacle node radius keeps every arc between feasible nodes clear") {
  const OcpSettings s = test::seekur_bounds();
  const double r = 0.5;
  const double R = obstacle_node_radius(r, s);
  CHECK(R > r);
  CHECK(R - r < 0.01);  // a few mm, not a crude inflation
  std::mt19937 rng(42);
  std::uniform_real_distribution<double> uv(s.u_min[0], s.u_max[0]), uw(s.u_min[1], s.u_max[1]),
      ang(-kPi, kPi);
  double closest = 1e9;
  int tried = 0;
  for (int n = 0; n < 200000; ++n) {
    // Start on or just outside the node circle, heading anywhere.
    const double a = ang(rng), th = ang(rng), v = uv(rng), w = uw(rng);
    const double x0 = R * std::cos(a), y0 = R * std::sin(a);
    // End node of the arc.
    const double t1 = th + w * s.dt_s;
    const double ex = std::fabs(w) < 1e-9 ? x0 + v * s.dt_s * std::cos(th) : x0 + v / w * (std::sin(t1) - std::sin(th));
    const double ey = std::fabs(w) < 1e-9 ? y0 + v * s.dt_s * std::sin(th) : y0 - v / w * (std::cos(t1) - std::cos(th));
    if (std::hypot(ex, ey) < R) continue;  // end node infeasible: not a case the bound covers
    ++tried;
    for (int i = 1; i < 50; ++i) {
      const double t = s.dt_s * i / 50.0, ti = th + w * t;
      const double px = std::fabs(w) < 1e-9 ? x0 + v * t * std::cos(th) : x0 + v / w * (std::sin(ti) - std::sin(th));
      const double py = std::fabs(w) < 1e-9 ? y0 + v * t * std::sin(th) : y0 - v / w * (std::cos(ti) - std::cos(th));
      closest = std::min(closest, std::hypot(px, py));
    }
  }
  CHECK(tried > 10000);
  CHECK(closest >= r);
  CHECK(closest < r + 0.003);  // and the bound is nearly tight
}

TEST_CASE("Moving obstacles: node k's row is against the centre predicted at t0 + k dt, with the relative-motion radius") {
  OcpSettings s = small_settings();
  Ocp ocp = make_ocp(s, false, true);
  const OcpLayout& L = ocp.layout();
  REQUIRE(L.slacks);
  std::vector<double> z = test_point(ocp, 3);
  std::fill(z.end() - L.n_slacks(), z.end(), 0.0);
  std::vector<double> g(L.n_cons());
  ocp.constraints(z.data(), g.data());
  double moved = 0.0;
  for (int j = 0; j < 2; ++j) {
    const Obstacle& o = ocp.slot(j);
    CHECK(ocp.base_node_radius(j) == Approx(obstacle_node_radius(o.r, s, o.speed())));
    CHECK(ocp.base_node_radius(j) > obstacle_node_radius(o.r, s));  // the obstacle's motion lengthens the chord
    for (int k = 1; k <= L.N; ++k) {
      const double t = 1.7 + k * s.dt_s;
      const double cx = o.x + o.vx * (t - o.t), cy = o.y + o.vy * (t - o.t);
      const double R = ocp.node_radius(j, k);
      CHECK(g[L.g_obs(k, j)] ==
            Approx(std::pow(z[L.x(k)] - cx, 2) + std::pow(z[L.x(k) + 1] - cy, 2) - R * R).margin(1e-12));
      moved = std::max(moved, std::fabs(g[L.g_obs(k, j)] - (std::pow(z[L.x(k)] - o.x, 2) +
                                                             std::pow(z[L.x(k) + 1] - o.y, 2) - R * R)));
    }
  }
  CHECK(moved > 0.1);  // the check is not vacuous: the static centre gives other rows
}

TEST_CASE("A bounded obstacle's rows keep its reach from its stamp, capped, and a static obstacle's rows are unchanged") {
  OcpSettings s = small_settings();
  s.reach_cap_m = 1.0;
  Ocp ocp = make_ocp(s, false, true);  // t0 = 1.7; stamps 1.0 and 1.5; moving, kind unknown: a person's bounds
  const OcpLayout& L = ocp.layout();
  std::vector<double> z = test_point(ocp, 3);
  std::fill(z.end() - L.n_slacks(), z.end(), 0.0);
  std::vector<double> g(L.n_cons());
  ocp.constraints(z.data(), g.data());
  int grown = 0, capped = 0;
  for (int j = 0; j < 2; ++j) {
    const Obstacle& o = ocp.slot(j);
    REQUIRE(o.bounds().accel == 1.5);
    for (int k = 1; k <= L.N; ++k) {
      // Between nodes: the reach at the end of the interval after the node.
      const double since = 1.7 + k * s.dt_s + s.dt_s - o.t;
      const double reach = std::min(1.0, 0.5 * 1.5 * since * since + o.bounds().velocity_error * since);
      CHECK(ocp.node_radius(j, k) == Approx(ocp.base_node_radius(j) + reach).margin(1e-15));
      // The row uses it: |p_k - c_j(t_k)|^2 - R_k^2.
      const double R = ocp.node_radius(j, k);
      CHECK(g[L.g_obs(k, j)] == Approx(std::pow(z[L.x(k)] - ocp.centre_x(j, k), 2) +
                                       std::pow(z[L.x(k) + 1] - ocp.centre_y(j, k), 2) - R * R)
                                    .margin(1e-12));
      grown += reach > 0.01 && reach < 1.0;
      capped += reach == 1.0;
    }
  }
  CHECK(grown > 0);   // the check is not vacuous: some rows grow,
  CHECK(capped > 0);  // and some are capped
  // A new time moves every radius with it.
  ocp.set_time(1.0);
  const double ve = ocp.slot(0).bounds().velocity_error;  // a person's reported velocity may be off by this
  CHECK(ocp.node_radius(0, 1) == Approx(ocp.base_node_radius(0) + 0.5 * 1.5 * 0.6 * 0.6 + ve * 0.6));
  // Without between-nodes clearance: at the node's own time.
  s.continuous_clearance = false;
  Ocp at_nodes = make_ocp(s, false, true);
  const double since = 1.7 + s.dt_s - at_nodes.slot(0).t;
  CHECK(at_nodes.node_radius(0, 1) == Approx(at_nodes.base_node_radius(0) + std::min(1.0, 0.75 * since * since + ve * since)));
  // Static (no bounds): every node exactly the base radius, at any time.
  s.continuous_clearance = true;
  Ocp still = make_ocp(s, false, false);
  still.set_time(100.0);
  for (int j = 0; j < 2; ++j)
    for (int k = 0; k <= L.N; ++k) CHECK(still.node_radius(j, k) == still.base_node_radius(j));
  // Off: the same for moving obstacles.
  s.reach_cap_m = 0.0;
  Ocp off = make_ocp(s, false, true);
  for (int k = 0; k <= L.N; ++k) CHECK(off.node_radius(0, k) == off.base_node_radius(0));
}

TEST_CASE("Obstacle node radius with the relative motion keeps every arc clear of a moving obstacle") {
  const OcpSettings s = test::seekur_bounds();
  const double r = 0.5;
  // Closest approach to the moving centre of arcs whose two nodes keep the
  // radius from the centre at their own times; relative: the radius with the
  // relative chord, else the static one.
  auto closest_approach = [&](bool relative) {
    std::mt19937 rng(43);
    std::uniform_real_distribution<double> uv(s.u_min[0], s.u_max[0]), uw(s.u_min[1], s.u_max[1]),
        ang(-kPi, kPi), speed(0.0, 2.0);
    double closest = 1e9;
    int tried = 0;
    for (int n = 0; n < 200000; ++n) {
      const double vo = speed(rng), ao = ang(rng);
      const double ovx = vo * std::cos(ao), ovy = vo * std::sin(ao);
      const double R = relative ? obstacle_node_radius(r, s, vo) : obstacle_node_radius(r, s);
      const double a = ang(rng), th = ang(rng), v = uv(rng), w = uw(rng);
      const double x0 = R * std::cos(a), y0 = R * std::sin(a);  // on the node circle at t = 0
      auto at = [&](double t, double& px, double& py) {
        const double ti = th + w * t;
        px = std::fabs(w) < 1e-9 ? x0 + v * t * std::cos(th) : x0 + v / w * (std::sin(ti) - std::sin(th));
        py = std::fabs(w) < 1e-9 ? y0 + v * t * std::sin(th) : y0 - v / w * (std::cos(ti) - std::cos(th));
      };
      double ex, ey;
      at(s.dt_s, ex, ey);
      if (std::hypot(ex - ovx * s.dt_s, ey - ovy * s.dt_s) < R) continue;  // end node infeasible
      ++tried;
      for (int i = 1; i < 50; ++i) {
        const double t = s.dt_s * i / 50.0;
        double px, py;
        at(t, px, py);
        closest = std::min(closest, std::hypot(px - ovx * t, py - ovy * t));
      }
    }
    CHECK(tried > 10000);
    return closest;
  };
  const double with_relative = closest_approach(true);
  CHECK(with_relative >= r);
  CHECK(with_relative < r + 0.01);  // and the bound is nearly tight
  // The static radius does not cover an obstacle moving at up to 2 m/s: the
  // relative chord is what makes the bound hold.
  CHECK(closest_approach(false) < r - 0.01);
}

TEST_CASE("Cold, warm and continued solves in any order each get their own options back") {
  // IpoptSolver sets its per-solve options (warm start, mu_init, the acceptable
  // stop, the multipliers' step) only when they change: each kind of solve must
  // still get every one of its values, whatever ran before it. A cold solve
  // from the same point repeats the first bit for bit; a warm one from the
  // optimum, the pose moved 1 cm, repeats the first warm one (a cold start or
  // another barrier takes other iterations), compared bit for bit: the
  // multipliers' step (min-dual-infeas on a fresh warm solve, primal on cold
  // and continued ones) changes the iterates here, so a step left over from the
  // solve before shows in z.
  Ocp ocp = make_ocp(small_settings());
  IpoptSolver solver(ocp, SolverSettings{});
  const std::vector<double> z0 = test_point(ocp, 7);
  constexpr double kInf = std::numeric_limits<double>::infinity();
  const double x0[3] = {z0[0], z0[1], z0[2]}, moved[3] = {z0[0] + 0.01, z0[1], z0[2]};
  auto cold = [&] {
    ocp.set_initial_state(x0);
    std::copy(z0.begin(), z0.end(), solver.z().begin());
    std::fill(solver.lambda().begin(), solver.lambda().end(), 0.0);
    std::fill(solver.z_lower().begin(), solver.z_lower().end(), 0.0);
    std::fill(solver.z_upper().begin(), solver.z_upper().end(), 0.0);
    return solver.solve(kInf, false);
  };
  const SolveReport first = cold();
  REQUIRE(first.status == SolveStatus::Converged);
  REQUIRE(first.iterations > 3);
  const std::vector<double> z_opt = solver.z(), l_opt = solver.lambda(), zl_opt = solver.z_lower(),
                            zu_opt = solver.z_upper();
  auto warm = [&](double mu, bool multipliers = true) {
    ocp.set_initial_state(moved);
    solver.z() = z_opt, solver.lambda() = l_opt, solver.z_lower() = zl_opt, solver.z_upper() = zu_opt;
    if (!multipliers) {
      std::fill(solver.lambda().begin(), solver.lambda().end(), 0.0);
      std::fill(solver.z_lower().begin(), solver.z_lower().end(), 0.0);
      std::fill(solver.z_upper().begin(), solver.z_upper().end(), 0.0);
    }
    std::copy(moved, moved + 3, solver.z().begin());
    return solver.solve(kInf, true, mu);
  };
  const SolveReport w1 = warm(0.0);
  CHECK(w1.iterations < first.iterations);
  const std::vector<double> z_w1 = solver.z();
  warm(0.0, false);
  CHECK(solver.z() != z_w1);  // it is a warm start: the multipliers given are used (a cold one ignores them)
  const SolveReport again = cold();
  CHECK(again.iterations == first.iterations);
  CHECK(again.cost == first.cost);
  CHECK(solver.z() == z_opt);
  CHECK(warm(0.0).iterations == w1.iterations);  // warm again after a cold solve
  CHECK(solver.z() == z_w1);
  CHECK(warm(1e-2).iterations != w1.iterations);  // a continued solve starts at its own barrier
  CHECK(warm(0.0).iterations == w1.iterations);  // and the warm barrier and step are back
  CHECK(solver.z() == z_w1);
  CHECK(cold().iterations == first.iterations);
  CHECK(solver.z() == z_opt);
}

TEST_CASE("Brake-aware rows: the stop node keeps the stopping distance and the reach while stopping, exact in v") {
  const bool actuated = GENERATE(false, true);
  INFO((actuated ? "actuated model: the lag state x_K's v" : "kinematic model: u_{K-1}'s v"));
  OcpSettings s = small_settings();
  Ocp ocp = make_ocp(s, actuated, true, true);  // t0 = 1.7, persons stamped at 1.0 and 1.5
  const OcpLayout& L = ocp.layout();
  REQUIRE(L.stop == 3);
  CHECK(L.stop_v == (actuated ? L.x(3) + kPoseSize : L.u(2)));
  const OcpSettings& st = ocp.settings();
  const double b = st.brake_limit(0);
  REQUIRE(b == 0.5);
  std::vector<double> z = test_point(ocp, 9);
  std::fill(z.end() - L.n_slacks(), z.end(), 0.0);
  for (double v : {-0.3, -0.01, 0.0, 0.02, 0.25, 0.6}) {
    z[L.stop_v] = v;
    std::vector<double> g(L.n_cons());
    ocp.constraints(z.data(), g.data());
    for (int j = 0; j < 2; ++j) {
      const Obstacle& o = ocp.slot(j);
      const MotionBounds mb = o.bounds();
      // The formula by hand: R + v^2 / 2b + |v_o| T + A(t_K + T - stamp), T = sqrt(v^2 + eps^2) / b.
      const double T = std::sqrt(v * v + OcpSettings::kStopSpeedEps * OcpSettings::kStopSpeedEps) / b;
      const double tau = 1.7 + 3 * s.dt_s + T - o.t;
      const double rho = ocp.base_node_radius(j) + v * v / (2 * b) + o.speed() * T + 0.5 * mb.accel * tau * tau +
                         mb.velocity_error * tau;
      INFO("v " << v << " obstacle " << j);
      CHECK(ocp.row_radius(j, 3, z.data()) == Approx(rho).epsilon(1e-12));
      CHECK(g[L.g_obs(3, j)] == Approx(std::pow(z[L.x(3)] - ocp.centre_x(j, 3), 2) +
                                       std::pow(z[L.x(3) + 1] - ocp.centre_y(j, 3), 2) - rho * rho)
                                    .margin(1e-12));
      // Nodes before the stop: the whole reach at the next node's time (between-nodes clearance), not capped.
      for (int k = 1; k < 3; ++k) {
        const double since = 1.7 + (k + 1) * s.dt_s - o.t;
        CHECK(ocp.node_radius(j, k) ==
              Approx(ocp.base_node_radius(j) + 0.5 * mb.accel * since * since + mb.velocity_error * since));
      }
      // After it: as before (reach off).
      for (int k = 4; k <= L.N; ++k) CHECK(ocp.node_radius(j, k) == ocp.base_node_radius(j));
      // Its own finite differences, first and second, in v.
      double d1 = 0.0, d2 = 0.0;
      const double t_K = 1.7 + 3 * s.dt_s;
      const double r0 = stop_radius(o, t_K, v, st, &d1, &d2);
      const double h = 1e-5;
      const double rp = stop_radius(o, t_K, v + h, st), rm = stop_radius(o, t_K, v - h, st);
      CHECK(d1 == Approx((rp - rm) / (2 * h)).margin(1e-7));
      CHECK(d2 == Approx((rp - 2 * r0 + rm) / (h * h)).margin(2e-3 * std::max(1.0, std::fabs(d2))));
    }
  }
  // The v entry of the Jacobian and the Hessian's v diagonal against differences of the rows.
  z[L.stop_v] = 0.37;
  const Eigen::MatrixXd J = dense_jacobian(ocp, z);
  std::vector<double> lambda(L.n_cons(), 0.0);
  lambda[L.g_obs(3, 0)] = 0.8, lambda[L.g_obs(3, 1)] = -1.3;
  const Eigen::MatrixXd H = dense_hessian(ocp, z, 0.0, lambda);
  const double h = 1e-6;
  std::vector<double> zp = z, zm = z, gp(L.n_cons()), gm(L.n_cons()), g0(L.n_cons());
  zp[L.stop_v] += h, zm[L.stop_v] -= h;
  ocp.constraints(zp.data(), gp.data());
  ocp.constraints(zm.data(), gm.data());
  ocp.constraints(z.data(), g0.data());
  double second = 0.0;
  for (int j = 0; j < 2; ++j) {
    const int r = L.g_obs(3, j);
    CHECK(J(r, L.stop_v) == Approx((gp[r] - gm[r]) / (2 * h)).margin(1e-6));
    CHECK(J(r, L.stop_v) < 0.0);  // more speed, more room needed
    second += lambda[r] * (gp[r] - 2 * g0[r] + gm[r]) / (h * h);
  }
  // The dynamics' multipliers are 0 here and the cost is off: the v diagonal is the rows' alone.
  CHECK(H(L.stop_v, L.stop_v) == Approx(second).epsilon(1e-3));
  // An old stamp (t0 = 4.0, stamps 1.0 and 1.5): the top-speed disc around the stamped position is
  // the smaller (1.5 m/s x s against 1/2 a s^2 + dv s), and the rows 1..3 use it, as may_cover does.
  CHECK_FALSE(ocp.stamp_disc(0));
  ocp.set_time(4.0);
  REQUIRE(ocp.stamp_disc(0));
  REQUIRE(ocp.stamp_disc(1));
  for (int j = 0; j < 2; ++j) {
    const Obstacle& o = ocp.slot(j);
    const double u = o.bounds().speed;
    CHECK(ocp.centre_x(j, 2) == o.x);
    CHECK(ocp.centre_y(j, 3) == o.y);
    CHECK(ocp.centre_x(j, 4) == o.x_at(4.0 + 4 * s.dt_s));  // after the stop node: as before
    CHECK(ocp.node_radius(j, 1) == Approx(ocp.base_node_radius(j) + u * (4.0 + 2 * s.dt_s - o.t)));
    const double v = 0.37;
    const double T = std::sqrt(v * v + OcpSettings::kStopSpeedEps * OcpSettings::kStopSpeedEps) / b;
    CHECK(ocp.row_radius(j, 3, z.data()) ==
          Approx(ocp.base_node_radius(j) + v * v / (2 * b) + u * (4.0 + 3 * s.dt_s - o.t + T)).epsilon(1e-12));
  }
  {
    const Eigen::MatrixXd J4 = dense_jacobian(ocp, z);
    const Eigen::MatrixXd H4 = dense_hessian(ocp, z, 0.0, lambda);
    std::vector<double> p4(L.n_cons()), m4(L.n_cons()), c4(L.n_cons());
    ocp.constraints(zp.data(), p4.data());
    ocp.constraints(zm.data(), m4.data());
    ocp.constraints(z.data(), c4.data());
    double sec4 = 0.0;
    for (int j = 0; j < 2; ++j) {
      const int r = L.g_obs(3, j);
      CHECK(J4(r, L.stop_v) == Approx((p4[r] - m4[r]) / (2 * h)).margin(1e-6));
      CHECK(J4(r, L.x(3)) == Approx(2 * (z[L.x(3)] - ocp.slot(j).x)));
      sec4 += lambda[r] * (p4[r] - 2 * c4[r] + m4[r]) / (h * h);
    }
    CHECK(H4(L.stop_v, L.stop_v) == Approx(sec4).epsilon(1e-3));
    // And Ipopt's second-order checker at this time.
    IpoptSolver solver(ocp, SolverSettings{});
    const std::vector<double> zt = test_point(ocp, 5);
    std::copy(zt.begin(), zt.end(), solver.z().begin());
    std::copy(ocp.initial_state(), ocp.initial_state() + L.nx, solver.z().begin());
    const std::string report = solver.derivative_test(1e-7, 1e-5);
    INFO(report);
    CHECK(report.find("No errors detected by derivative checker.") != std::string::npos);
  }
  // A static obstacle's rows are untouched: no dependence on v.
  Ocp still = make_ocp(s, actuated, false, true);
  std::vector<double> gs0(still.layout().n_cons()), gs1(still.layout().n_cons());
  std::vector<double> zs = test_point(still, 9);
  still.constraints(zs.data(), gs0.data());
  zs[still.layout().stop_v] += 0.2;
  still.constraints(zs.data(), gs1.data());
  for (int j = 0; j < 2; ++j) CHECK(gs0[still.layout().g_obs(3, j)] == gs1[still.layout().g_obs(3, j)]);
  // No braking limit (a perfect drive): no v entries; the stop node keeps the reach at its own time.
  OcpSettings inf = small_settings();
  inf.brake_aware = true;
  inf.stop_node = 3;
  Ocp perfect = make_ocp(inf, false, true, false);
  CHECK(perfect.layout().stop == 0);
  CHECK(perfect.layout().nnz_jac() == make_ocp(small_settings(), false, true, false).layout().nnz_jac());
  const Obstacle& o = perfect.slot(0);
  const double since = 1.7 + 3 * s.dt_s - o.t;
  CHECK(perfect.node_radius(0, 3) ==
        Approx(perfect.base_node_radius(0) + 0.75 * since * since + o.bounds().velocity_error * since));
}
