// The RK4 model against the exact unicycle solution, and its derivatives
// against central finite differences.
#include <catch2/catch.hpp>

#include <cmath>
#include <random>

#include "solver/model.hpp"

using namespace nmpc;

namespace {
// Exact flow of the unicycle under constant (v, omega) over time h.
void exact_arc(const double* x, const double* u, double h, double* out) {
  const double th1 = x[2] + u[1] * h;
  if (std::fabs(u[1]) < 1e-12) {
    out[0] = x[0] + u[0] * h * std::cos(x[2]);
    out[1] = x[1] + u[0] * h * std::sin(x[2]);
  } else {
    out[0] = x[0] + u[0] / u[1] * (std::sin(th1) - std::sin(x[2]));
    out[1] = x[1] - u[0] / u[1] * (std::cos(th1) - std::cos(x[2]));
  }
  out[2] = th1;
}
double step_error(int substeps) {
  const UnicycleModel m(0.3, substeps);
  const double x[3] = {1.0, -2.0, 0.4}, u[2] = {0.6, 0.7};
  double a[3], b[3];
  m.step(x, u, a);
  exact_arc(x, u, 0.3, b);
  return std::hypot(a[0] - b[0], a[1] - b[1]) + std::fabs(a[2] - b[2]);
}
}  // namespace

TEST_CASE("RK4 step matches the exact arc with fourth-order convergence") {
  const double e1 = step_error(1), e2 = step_error(2), e4 = step_error(4);
  CHECK(e1 < 1e-5);
  CHECK(e4 < 1e-7);
  // Halving the substep divides the error by about 2^4 = 16.
  CHECK(e1 / e2 == Approx(16.0).epsilon(0.15));
  CHECK(e2 / e4 == Approx(16.0).epsilon(0.15));
}

TEST_CASE("RK4 Jacobian and Hessians match central finite differences") {
  const UnicycleModel m(0.25, 3);
  const double z[5] = {0.3, -1.2, 2.9, 0.45, -0.6};
  double next[3], jac[15], hess[75];
  m.step_derivatives(z, z + 3, next, jac, hess);
  double plain[3];
  m.step(z, z + 3, plain);
  for (int i = 0; i < 3; ++i) CHECK(next[i] == Approx(plain[i]).epsilon(1e-15));

  const double h = 1e-5;
  for (int c = 0; c < 5; ++c) {
    double zp[5], zm[5], fp[3], fm[3], jp[15], jm[15], hp[75], hm[75];
    std::copy(z, z + 5, zp);
    std::copy(z, z + 5, zm);
    zp[c] += h;
    zm[c] -= h;
    m.step_derivatives(zp, zp + 3, fp, jp, hp);
    m.step_derivatives(zm, zm + 3, fm, jm, hm);
    for (int i = 0; i < 3; ++i) {
      INFO("output " << i << " column " << c);
      CHECK(jac[i * 5 + c] == Approx((fp[i] - fm[i]) / (2 * h)).margin(1e-8));
      // Hessian column c of output i from differences of the exact Jacobian.
      for (int r = 0; r < 5; ++r)
        CHECK(hess[i * 25 + r * 5 + c] == Approx((jp[i * 5 + r] - jm[i * 5 + r]) / (2 * h)).margin(1e-7));
    }
  }
}

// step_derivatives carries Jets over the variables f reads only; the same
// flow carried over all of (x, u) must give the same derivatives.
template <class Model>
void check_against_full_jets(const Model& m, unsigned seed) {
  constexpr int NX = Model::NX, NU = Model::NU, NZ = NX + NU;
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> d(-1.5, 1.5);
  for (int trial = 0; trial < 20; ++trial) {
    double z[NZ];
    for (double& v : z) v = d(rng);
    double next[NX], jac[NX * NZ], hess[NX * NZ * NZ];
    m.step_derivatives(z, z + NX, next, jac, hess);
    using J = Jet<NZ>;
    J xj[NX], uj[NU], out[NX];
    for (int i = 0; i < NX; ++i) xj[i] = J::variable(z[i], i);
    for (int i = 0; i < NU; ++i) uj[i] = J::variable(z[NX + i], NX + i);
    m.integrate(xj, uj, out);
    for (int i = 0; i < NX; ++i) {
      CHECK(next[i] == out[i].v);
      // Bit for bit: the same arithmetic on every entry the dynamics read, and
      // exact zeros and ones (the position enters only additively) elsewhere.
      for (int k = 0; k < NZ; ++k) CHECK(jac[i * NZ + k] == out[i].g[k]);
      for (int k = 0; k < NZ * NZ; ++k) CHECK(hess[i * NZ * NZ + k] == out[i].h[k]);
    }
  }
}

TEST_CASE("RK4 derivatives over the variables the dynamics read equal those over all of (x, u)") {
  check_against_full_jets(UnicycleModel(0.25, 3), 1);
  check_against_full_jets(ActuatedUnicycleModel(0.25, 4, ActuatedUnicycleDynamics{0.3, 0.2}), 2);
}

TEST_CASE("Unicycle model keeps the non-holonomic constraint") {
  // Lateral displacement in the start frame over a straight step is zero.
  const UnicycleModel m(0.5, 2);
  const double x[3] = {2.0, 1.0, 0.8}, u[2] = {0.5, 0.0};
  double out[3];
  m.step(x, u, out);
  const double lateral = -std::sin(x[2]) * (out[0] - x[0]) + std::cos(x[2]) * (out[1] - x[1]);
  CHECK(std::fabs(lateral) < 1e-15);
  CHECK(std::hypot(out[0] - x[0], out[1] - x[1]) == Approx(0.25));
}

TEST_CASE("Model rejects bad construction parameters") {
  CHECK_THROWS_AS(UnicycleModel(0.0, 1), std::invalid_argument);
  CHECK_THROWS_AS(UnicycleModel(0.1, 0), std::invalid_argument);
}

TEST_CASE("Actuated model: first-order lag toward the command, exact derivatives") {
  const ActuatedUnicycleModel m(0.25, 4, ActuatedUnicycleDynamics{0.3, 0.2});
  // Straight ahead from rest: v(t) = v_c (1 - exp(-t / tau)).
  const double x[5] = {0, 0, 0, 0, 0}, u[2] = {0.5, 0.0};
  double out[5];
  m.advance(x, u, 0.9, out);
  CHECK(out[3] == Approx(0.5 * (1 - std::exp(-0.9 / 0.3))).epsilon(1e-5));
  CHECK(out[0] == Approx(0.5 * (0.9 - 0.3 * (1 - std::exp(-0.9 / 0.3)))).epsilon(1e-5));
  CHECK(out[4] == 0.0);
  // advance over a whole interval is step.
  double a[5];
  m.step(x, u, a);
  m.advance(x, u, 0.25, out);
  for (int i = 0; i < 5; ++i) CHECK(out[i] == Approx(a[i]).margin(1e-14));
  // advance_jacobian against central differences.
  const double p[5] = {0.3, -0.2, 0.7, 0.4, -0.3}, w[2] = {0.6, 0.5};
  double nx[5], J[25];
  m.advance_jacobian(p, w, 0.37, nx, J);
  for (int c = 0; c < 5; ++c) {
    double pp[5], pm[5], op[5], om[5];
    std::copy(p, p + 5, pp);
    std::copy(p, p + 5, pm);
    pp[c] += 1e-6;
    pm[c] -= 1e-6;
    m.advance(pp, w, 0.37, op);
    m.advance(pm, w, 0.37, om);
    for (int r = 0; r < 5; ++r) CHECK(J[r * 5 + c] == Approx((op[r] - om[r]) / 2e-6).margin(1e-7));
  }
}
