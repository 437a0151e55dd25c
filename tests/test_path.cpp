// Path following: the curve (arc length, exact derivatives), the task's
// validation, the OCP's derivatives with the progress state, and closed loops.
#include <catch2/catch.hpp>

#include <Eigen/Dense>
#include <unistd.h>
#include <cmath>
#include <fstream>
#include <random>

#include <nlohmann/json.hpp>

#include "app/setup.hpp"
#include "config/config.hpp"
#include "sim/closed_loop.hpp"
#include "sim/sim_setup.hpp"
#include "solver/ipopt_solver.hpp"
#include "solver/ocp.hpp"
#include "solver/path.hpp"
#include "tests/helpers.hpp"
#include "tests/path_fixtures.hpp"

using namespace nmpc;
using namespace nmpc::test;

TEST_CASE("path: the spline passes through the points, in (nearly) arc length, C^2, periodic when closed") {
  const bool closed = GENERATE(false, true);
  const Pts pts = closed ? figure8_points() : corner_route();
  const Path p(pts, closed);
  INFO((closed ? "figure-eight" : "corner route") << ", length " << p.length());
  double worst_point = 0.0;
  for (const auto& q : pts) worst_point = std::max(worst_point, p.distance(q[0], q[1]));
  CHECK(worst_point < 1e-3);
  // |dC/ds| - 1 over the whole path, and continuity of C, C', C'' at the knots.
  double worst_speed = 0.0, worst_jump = 0.0;
  for (double s = 0.0; s <= p.length(); s += 0.001) {
    double a[2], da[2], dda[2];
    p.eval(s, a, da, dda);
    worst_speed = std::max(worst_speed, std::fabs(std::hypot(da[0], da[1]) - 1.0));
  }
  for (int i = 1; i * Path::kMaxKnotSpacing < p.length(); ++i) {
    const double knot = p.length() * i / std::ceil(p.length() / Path::kMaxKnotSpacing);
    double a[2], da[2], dda[2], b[2], db[2], ddb[2];
    p.eval(knot - 1e-9, a, da, dda);
    p.eval(knot + 1e-9, b, db, ddb);
    for (int c = 0; c < 2; ++c)
      worst_jump = std::max({worst_jump, std::fabs(a[c] - b[c]), std::fabs(da[c] - db[c]), std::fabs(dda[c] - ddb[c]) * 1e-3});
  }
  INFO("max | |C'| - 1 | = " << worst_speed << ", max jump " << worst_jump);
  CHECK(worst_speed < 2e-3);
  CHECK(worst_jump < 1e-6);
  if (closed) {
    double a[2], da[2], dda[2], b[2], db[2], ddb[2];
    p.eval(0.0, a, da, dda);
    p.eval(p.length() * (1 - 1e-12), b, db, ddb);
    for (int c = 0; c < 2; ++c) {
      CHECK(a[c] == Approx(b[c]).margin(1e-9));
      CHECK(da[c] == Approx(db[c]).margin(1e-6));
      CHECK(dda[c] == Approx(ddb[c]).margin(1e-3));
    }
    // A second lap is the first again.
    double c1[2], dc1[2], ddc1[2];
    p.eval(p.length() + 1.234, c1, dc1, ddc1);
    p.eval(1.234, a, da, dda);
    CHECK(c1[0] == Approx(a[0]).margin(1e-9));
    CHECK(c1[1] == Approx(a[1]).margin(1e-9));
  }
  // The Jet evaluation's derivatives are the spline's: against differences of C.
  const double s = 0.37 * p.length(), h = 1e-6;
  const Jet<1> js = Jet<1>::variable(s, 0);
  Jet<1> jp[2], jd[2], jdd[2];
  p.eval(js, jp, jd, jdd);
  double pp[2], pm[2], d[2], dd[2];
  p.eval(s + h, pp, d, dd);
  p.eval(s - h, pm, d, dd);
  for (int c = 0; c < 2; ++c) CHECK(jp[c].g[0] == Approx((pp[c] - pm[c]) / (2 * h)).margin(1e-7));
}

TEST_CASE("path: nearest point, the figure-eight's crossing decided by the heading") {
  const Path p(figure8_points(), true);
  // The crossing of the lemniscate at the origin: both branches pass it; the
  // one taken is the one the robot faces along.
  for (double heading : {0.785398, 2.356194}) {
    const double s = p.nearest(0.0, 0.0, heading);
    const Path::Pose q = p.pose(s);
    INFO("heading " << heading << ": s " << s << ", tangent " << q.theta);
    CHECK(std::hypot(q.x, q.y) < 1e-3);
    CHECK(std::cos(q.theta - heading) > 0.99);
  }
}

TEST_CASE("path task: parsed from points and from a CSV file, refused with the key and the value") {
  using nlohmann::json;
  auto parse = [](const json& j) { return config::parse_task(j, "t.json", NMPC_SOURCE_DIR); };
  const config::TaskConfig t = parse(json::parse(R"({"type":"path","points":[[0,0],[1,0],[2,1]],"speed":0.25})"));
  CHECK(t.type == config::TaskConfig::Type::Path);
  CHECK(t.points.size() == 3);
  CHECK(t.speed_mps == 0.25);
  CHECK_FALSE(t.closed);
  CHECK_FALSE(t.reverse);
  auto refused = [&](const char* text, const char* what) {
    INFO(text);
    try {
      parse(json::parse(text));
      FAIL("accepted");
    } catch (const config::ConfigError& e) {
      INFO(e.what());
      CHECK(std::string(e.what()).find(what) != std::string::npos);
    }
  };
  refused(R"({"type":"path","points":[[0,0]]})", "task.points: has 1 distinct points; an open path needs at least 2");
  refused(R"({"type":"path","points":[[0,0],[1,0]],"closed":true})", "a closed path needs at least 3");
  refused(R"({"type":"path","points":[[0,0],[1,0],[1,0],[2,0]]})", "task.points[2] repeats points[1]");
  refused(R"({"type":"path","points":[[0,0],[1,"a"]]})", "task.points[1]: [1,\"a\"] is not allowed");
  refused(R"({"type":"path","points":[[0,0],[1e300,0]]})", "task.points[1]");
  refused(R"({"type":"path","points":[[0,0],[1,0],[0,0.01]]})", "task.points[1] is a cusp");
  refused(R"({"type":"path","points":[[0,0],[1,0]],"speed":0})", "task.speed: 0 is not allowed");
  refused(R"({"type":"path"})", "give exactly one of points and file");
  refused(R"({"type":"path","points":[[0,0],[1,0]],"speeed":1})", "task.speeed: unknown key");
  refused(R"({"type":"path","file":"no-such-route.csv"})", "no-such-route.csv: cannot open file");
  // A bad file: the error names the key, the file and its line (the reader
  // shared with the trajectory files, solver/csv_rows.hpp).
  char bad_name[] = "/tmp/nmpc-route-XXXXXX";
  const int fd = mkstemp(bad_name);
  REQUIRE(fd >= 0);
  close(fd);
  const std::string bad = bad_name;
  auto refused_file = [&](const char* text, const std::string& what) {
    std::ofstream(bad) << text;
    refused(json{{"type", "path"}, {"file", bad}}.dump().c_str(), what.c_str());
  };
  refused_file("x,y\r\n0,0\r\n\n1,zero\n", "task.file: " + bad + ":4: bad number 'zero' in column 2");
  refused_file("x,y,z\n0,0,0\n", bad + ":1: header must be 'x,y' or 'x,y,speed', got 'x,y,z'");
  // Per-point speeds: x,y,speed, each in (0, 10] m/s and within the speed limit.
  refused_file("x,y,speed\n0,0,0.2\n1,0,-0.1\n", bad + ":3: speed = -0.1 in column 3 is not allowed");
  refused_file("x,y,speed\n0,0,0.2\n1,0,nan\n", bad + ":3: bad number 'nan' in column 3");
  refused_file("x,y,speed\n0,0,0.2\n1,0\n", bad + ":3: expected 3 columns (x,y,speed)");
  {
    std::ofstream(bad) << "x,y,speed\n0,0,0.2\n1,0,0.4\n2,0,0.1\n";
    const config::TaskConfig sp = parse(json{{"type", "path"}, {"file", bad}});
    CHECK(sp.speeds == std::vector<double>{0.2, 0.4, 0.1});
    const json cfg = {{"limits", {{"v_mps", {-0.3, 0.35}}}}, {"task", {{"type", "path"}, {"file", bad}}}};
    CHECK_THROWS_WITH(config::load_text(cfg.dump(), "s.json", NMPC_SOURCE_DIR),
                      Catch::Contains(bad + ":3: speed (column 3) = 0.4 is above the speed limit (limits.v_mps[1] = 0.35)"));
    const PathTask task = make_path_task(sp.points, false, 0.3, false, sp.speeds);
    CHECK(task.speed == 0.4);
    CHECK(task.speed_at(0.0) == Approx(0.2));
    CHECK(task.speed_at(task.path->point_s()[1]) == Approx(0.4));
    CHECK(task.speed_at(0.5 * (task.path->point_s()[1] + task.path->point_s()[2])) == Approx(0.25));
    CHECK(task.speed_at(task.path->length() + 1.0) == Approx(0.1));
  }
  refused(R"({"type":"path","points":[[0,0],[1,0]],"speeds":[0.2]})", "task.speeds: [0.2] is not allowed");
  refused(R"({"type":"path","points":[[0,0],[1,0]],"speeds":[0.2,0]})", "task.speeds[1]: 0 is not allowed");
  CHECK(parse(json::parse(R"({"type":"path","points":[[0,0],[1,0]],"speeds":[0.2,0.3]})")).speeds.size() == 2);
  refused_file("x,y\n0,0\n1,0,2\n", bad + ":3: expected 2 columns (x,y)");
  refused_file("x,y\n0,0\n2e6,0\n", bad + ":3: x = 2000000.0 is beyond 1e6 m");
  refused_file("", bad + ": empty file");
  std::remove(bad.c_str());
  // A file: header x,y.
  const std::string csv = std::string(NMPC_SOURCE_DIR) + "/config/scenarios/pf-corner.csv";
  const config::TaskConfig f = parse(json{{"type", "path"}, {"file", csv}});
  CHECK(f.points.size() > 10);
  // A reverse path needs a negative lower speed limit: refused with the keys
  // when the config is loaded (the control API checks set_task the same way).
  const std::string reverse_cfg =
      R"({"limits": {"v_mps": [0, 0.6], "omega_radps": [-0.7, 0.7]},)"
      R"( "task": {"type": "path", "points": [[0, 0], [2, 0]], "reverse": true}})";
  CHECK_THROWS_WITH(config::load_text(reverse_cfg, "r.json", NMPC_SOURCE_DIR),
                    Catch::Contains("task.reverse: true needs limits.v_mps[0] < 0 (it is 0.0)"));
  config::Config ok = config::load_text(R"({"task": {"type": "path", "points": [[0, 0], [2, 0]], "reverse": true}})",
                                        "r.json", NMPC_SOURCE_DIR);
  CHECK(config::task_limits_error(ok.task, ok).empty());  // the default limits reverse at 0.3 m/s
}

namespace {

OcpSettings path_settings() {
  OcpSettings s = test::small_ocp_settings();
  s.progress_weight = 2.0;
  return s;
}

Ocp make_path_ocp(const PathTask& task, bool actuated) {
  OcpSettings s = path_settings();
  std::shared_ptr<const DiscreteModel> model;
  if (actuated) {
    model = std::make_shared<ActuatedUnicycleModel>(s.dt_s, 2, ActuatedUnicycleDynamics{0.3, 0.2});
    s.accel = {0.3, 1.7};
  } else {
    model = std::make_shared<UnicycleModel>(s.dt_s, 2);
  }
  Ocp ocp(model, s, {{0.8, 0.3, 0.3}, {1.5, -0.2, 0.2, 0.1, 0.2, 0.0, 4}}, 0, &task);
  const double x0[5] = {0.9, 0.1, 0.4, 0.3, -0.1};
  ocp.set_initial_state(x0);
  // A closed path: across s = L; an open one: near its end, the last nodes
  // pinned to it (s_0 + k dt speed >= L from k = 4).
  ocp.set_progress_start(task.path->length() - (task.path->closed() ? 0.1 : 0.3));
  return ocp;
}

std::vector<double> path_point(const Ocp& ocp, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> d(-1.0, 1.0);
  const OcpLayout& L = ocp.layout();
  std::vector<double> z(L.n_vars());
  for (double& v : z) v = 0.5 * d(rng);
  for (int k = 0; k <= L.N; ++k) {
    z[L.x(k)] = 0.9 + 0.2 * k + 0.1 * d(rng);
    z[L.x(k) + 1] = 0.1 + 0.1 * d(rng);
    z[L.x(k) + 2] = 0.4 + 0.3 * d(rng);
    z[L.ps(k)] = ocp.progress_start() + 0.05 * k + 0.01 * d(rng);
    if (k < L.N) z[L.pv(k)] = 0.3 + 0.1 * d(rng);
  }
  // Mid-way between knots: the third derivative of the curve jumps at a knot,
  // so the Hessian is exact on each piece, and a difference straddling a knot is not.
  const double knot = ocp.path()->length() / std::ceil(ocp.path()->length() / Path::kMaxKnotSpacing);
  for (int k = 1; k <= L.N; ++k) z[L.ps(k)] = (std::floor(z[L.ps(k)] / knot) + 0.5) * knot;
  std::copy(ocp.initial_state(), ocp.initial_state() + L.nx, z.begin());
  z[L.ps(0)] = ocp.progress_start();
  return z;
}

}  // namespace

TEST_CASE("path OCP: gradient, Jacobian and Hessian against differences, and Ipopt's derivative checker") {
  const bool closed = GENERATE(false, true);
  const bool actuated = GENERATE(false, true);
  const bool reverse = GENERATE(false, true);
  INFO((closed ? "closed" : "open") << (actuated ? ", actuated" : ", kinematic") << (reverse ? ", reverse" : ""));
  const PathTask task{std::make_shared<Path>(closed ? rounded_rectangle() : corner_route(), closed), 0.3, reverse, {}};
  Ocp ocp = make_path_ocp(task, actuated);
  const OcpLayout& L = ocp.layout();
  REQUIRE(L.progress);
  CHECK(ocp.pinned(4) == !closed);
  CHECK_FALSE(ocp.pinned(3));
  const std::vector<double> z = path_point(ocp, 3);
  ocp.set_curvatures(z.data());
  if (closed) CHECK(std::fabs(ocp.curvature(2)) + std::fabs(ocp.curvature(4)) > 0.1);  // in a bend (the open end is straight)
  // Gradient and Jacobian.
  std::vector<double> grad(L.n_vars());
  ocp.gradient(z.data(), grad.data());
  std::vector<int> jr(L.nnz_jac()), jc(L.nnz_jac());
  std::vector<double> jv(L.nnz_jac());
  ocp.jacobian_structure(jr.data(), jc.data());
  ocp.invalidate();
  ocp.jacobian_values(z.data(), jv.data());
  Eigen::MatrixXd J = Eigen::MatrixXd::Zero(L.n_cons(), L.n_vars());
  for (int i = 0; i < L.nnz_jac(); ++i) J(jr[i], jc[i]) += jv[i];
  const double h = 1e-6;
  auto lag_grad = [&](const std::vector<double>& zz, const Eigen::VectorXd& lam, double sigma) {
    std::vector<double> g(L.n_vars());
    ocp.gradient(zz.data(), g.data());
    std::vector<int> r(L.nnz_jac()), c(L.nnz_jac());
    std::vector<double> v(L.nnz_jac());
    ocp.jacobian_structure(r.data(), c.data());
    ocp.invalidate();
    ocp.jacobian_values(zz.data(), v.data());
    Eigen::VectorXd out = sigma * Eigen::Map<Eigen::VectorXd>(g.data(), L.n_vars());
    for (int i = 0; i < L.nnz_jac(); ++i) out[c[i]] += v[i] * lam[r[i]];
    return out;
  };
  double worst_g = 0.0, worst_j = 0.0;
  for (int c = 0; c < L.n_vars(); ++c) {
    std::vector<double> zp = z, zm = z;
    zp[c] += h;
    zm[c] -= h;
    worst_g = std::max(worst_g, std::fabs(grad[c] - (ocp.objective(zp.data()) - ocp.objective(zm.data())) / (2 * h)));
    std::vector<double> gp(L.n_cons()), gm(L.n_cons());
    ocp.constraints(zp.data(), gp.data());
    ocp.constraints(zm.data(), gm.data());
    for (int r = 0; r < L.n_cons(); ++r) worst_j = std::max(worst_j, std::fabs(J(r, c) - (gp[r] - gm[r]) / (2 * h)));
  }
  CHECK(worst_g < 1e-5);
  CHECK(worst_j < 1e-6);
  // The progress variables carry cost: the check covers them.
  CHECK(std::fabs(grad[L.ps(2)]) + std::fabs(grad[L.pv(2)]) > 1e-3);
  // Hessian of the Lagrangian.
  Eigen::VectorXd lam(L.n_cons());
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> d(-2.0, 2.0);
  for (int i = 0; i < L.n_cons(); ++i) lam[i] = d(rng);
  const double sigma = 0.7;
  std::vector<int> hr(L.nnz_hess()), hc(L.nnz_hess());
  std::vector<double> hv(L.nnz_hess());
  ocp.hessian_structure(hr.data(), hc.data());
  ocp.invalidate();
  ocp.hessian_values(z.data(), sigma, lam.data(), hv.data());
  Eigen::MatrixXd H = Eigen::MatrixXd::Zero(L.n_vars(), L.n_vars());
  for (int i = 0; i < L.nnz_hess(); ++i) {
    REQUIRE(hr[i] >= hc[i]);
    H(hr[i], hc[i]) += hv[i];
    if (hr[i] != hc[i]) H(hc[i], hr[i]) += hv[i];
  }
  double worst_h = 0.0;
  for (int c = 0; c < L.n_vars(); ++c) {
    std::vector<double> zp = z, zm = z;
    zp[c] += h;
    zm[c] -= h;
    const Eigen::VectorXd col = (lag_grad(zp, lam, sigma) - lag_grad(zm, lam, sigma)) / (2 * h);
    worst_h = std::max(worst_h, (H.col(c) - col).cwiseAbs().maxCoeff());
  }
  INFO("worst gradient " << worst_g << ", Jacobian " << worst_j << ", Hessian " << worst_h);
  CHECK(worst_h < 1e-5);
  CHECK(std::fabs(H(L.ps(2), L.x(2))) + std::fabs(H(L.ps(2), L.ps(2))) > 1e-3);  // curve curvature terms present
  // Ipopt's own second-order checker at the same point. It takes forward
  // differences: their error, h/2 times the third derivative, is what limits
  // the perturbation (the rounded rectangle's curvature climbs from 0 to 2/m
  // within a few knots, and the cost's third derivative in s is ~1e3 there).
  IpoptSolver solver(ocp, SolverSettings{});
  std::copy(z.begin(), z.end(), solver.z().begin());
  const std::string report = solver.derivative_test(1e-8, 1e-5);
  INFO(report);
  REQUIRE(report.find("Starting derivative checker for second derivatives") != std::string::npos);
  CHECK(report.find("No errors detected by derivative checker.") != std::string::npos);
}

// An obstacle across the path ahead: the progress weight rises and node N's
// terminal weight drops only while the path at the nominal progress is
// blocked (see Ocp::kBlockedProgressFactor); the cost's derivatives stay
// exact with those constants (Ipopt's checker).
TEST_CASE("path OCP: an obstacle across the path ahead changes the progress and terminal weights, only then") {
  const PathTask task{std::make_shared<Path>(rounded_rectangle(), true), 0.3, false, {}};
  OcpSettings s = path_settings();
  s.terminal_factor = 1e4;
  auto model = std::make_shared<UnicycleModel>(s.dt_s, 2);
  const OcpLayout probe = Ocp(model, s, {}, 0, &task).layout();
  // The path at node N's nominal progress (s_0 = 0.2), and a point 1 m off it.
  const double sN = 0.2 + probe.N * s.dt_s * task.speed;
  const Path::Pose at = task.path->pose(sN);
  const bool blocked = GENERATE(false, true);
  INFO((blocked ? "obstacle on the path at node N" : "obstacle 1 m off the path"));
  const Obstacle o = blocked ? Obstacle{at.x, at.y, 0.1} : Obstacle{at.x - std::sin(at.theta), at.y + std::cos(at.theta), 0.1};
  Ocp ocp(model, s, {o}, 0, &task);
  // x_0 on the path, along it: the cost's gradient in the fixed x_0 is 0
  // (Ipopt's checker does not perturb fixed variables and expects 0 there).
  const Path::Pose p0 = task.path->pose(0.2);
  const double x0[3] = {p0.x, p0.y, p0.theta};
  ocp.set_initial_state(x0);
  ocp.set_progress_start(0.2);
  std::vector<double> z = path_point(ocp, 7);
  for (int k = 1; k <= probe.N; ++k) {  // near the path (the checker's forward differences need a moderate cost)
    const Path::Pose q = task.path->pose(z[probe.ps(k)]);
    z[probe.x(k)] = q.x + 0.02 * std::cos(k);
    z[probe.x(k) + 1] = q.y + 0.02 * std::sin(k);
    z[probe.x(k) + 2] = q.theta + 0.05 * std::cos(3 * k);
  }
  ocp.set_curvatures(z.data());
  const double w = blocked ? Ocp::kBlockedProgressFactor * s.progress_weight : s.progress_weight;
  const double f = blocked ? Ocp::kBlockedTerminalFactor : s.terminal_factor;
  for (int k = 0; k < probe.N; ++k) CHECK(ocp.path_node(k).progress_weight == Approx(w));
  for (int i = 0; i < 3; ++i) CHECK(ocp.path_terminal_weights()[i] == Approx(f * s.Q[i]));
  IpoptSolver solver(ocp, SolverSettings{});
  ocp.init_slacks(z.data());
  std::copy(z.begin(), z.end(), solver.z().begin());
  const std::string report = solver.derivative_test(1e-7, 1e-5);
  INFO(report);
  CHECK(report.find("No errors detected by derivative checker.") != std::string::npos);
}
