// Second-order forward mode against derivatives worked out by hand.
#include <catch2/catch.hpp>

#include <cmath>

#include "solver/jet.hpp"

using nmpc::Jet;

TEST_CASE("Jet gives exact gradient and Hessian of a composite function") {
  // f(a, b) = sin(a) * b^2 + sqrt(a + b) - cos(a * b)
  const double a = 0.7, b = -1.3 + 3.0;
  using J = Jet<2>;
  const J A = J::variable(a, 0), B = J::variable(b, 1);
  const J f = sin(A) * (B * B) + sqrt(A + B) - cos(A * B);

  const double s = std::sqrt(a + b);
  CHECK(f.v == Approx(std::sin(a) * b * b + s - std::cos(a * b)).epsilon(1e-14));
  // df/da = cos(a) b^2 + 1/(2 s) + b sin(ab); df/db = 2 b sin(a) + 1/(2 s) + a sin(ab)
  CHECK(f.g[0] == Approx(std::cos(a) * b * b + 0.5 / s + b * std::sin(a * b)).epsilon(1e-13));
  CHECK(f.g[1] == Approx(2 * b * std::sin(a) + 0.5 / s + a * std::sin(a * b)).epsilon(1e-13));
  const double q = -0.25 / (s * s * s);
  const double haa = -std::sin(a) * b * b + q + b * b * std::cos(a * b);
  const double hab = 2 * b * std::cos(a) + q + std::sin(a * b) + a * b * std::cos(a * b);
  const double hbb = 2 * std::sin(a) + q + a * a * std::cos(a * b);
  CHECK(f.hess(0, 0) == Approx(haa).epsilon(1e-12));
  CHECK(f.hess(0, 1) == Approx(hab).epsilon(1e-12));
  CHECK(f.hess(1, 0) == Approx(hab).epsilon(1e-12));
  CHECK(f.hess(1, 1) == Approx(hbb).epsilon(1e-12));
}

TEST_CASE("Jet scalar operations keep constants out of the derivatives") {
  using J = Jet<1>;
  const J x = J::variable(2.0, 0);
  const J f = 3.0 - 2.0 * x + x * 0.5 + (x - 1.0) * (1.0 + x);  // 3 - 1.5 x + x^2 - 1
  CHECK(f.v == Approx(3.0 - 3.0 + 4.0 - 1.0));
  CHECK(f.g[0] == Approx(-1.5 + 4.0));
  CHECK(f.hess(0, 0) == Approx(2.0));
}
