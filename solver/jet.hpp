// Second-order forward-mode automatic differentiation.
//
// A Jet<n> carries a value, its gradient and its (symmetric) Hessian with
// respect to n seed variables. Propagating Jets through a function gives the
// exact first and second derivatives of that function in one pass, with no
// finite differences. The models and stage costs are written once as
// templates over the scalar type and evaluated with double (values only) or
// Jet<n> (values + derivatives).
#pragma once

#include <array>
#include <cmath>

namespace nmpc {

template <int n>
struct Jet {
  double v = 0.0;
  std::array<double, n> g{};      // dv/dz_i
  std::array<double, n * n> h{};  // d2v/dz_i dz_j, row-major, symmetric

  Jet() = default;
  Jet(double value) : v(value) {}  // NOLINT: constants promote implicitly

  static Jet variable(double value, int i) {
    Jet j(value);
    j.g[i] = 1.0;
    return j;
  }
  double hess(int i, int k) const { return h[i * n + k]; }
};

// Chain rule for a scalar function phi applied to a: value f0, slope f1, curvature f2.
template <int n>
inline Jet<n> chain(const Jet<n>& a, double f0, double f1, double f2) {
  Jet<n> r(f0);
  for (int i = 0; i < n; ++i) r.g[i] = f1 * a.g[i];
  for (int i = 0; i < n; ++i)
    for (int k = 0; k < n; ++k) r.h[i * n + k] = f1 * a.h[i * n + k] + f2 * a.g[i] * a.g[k];
  return r;
}

template <int n>
inline Jet<n> operator+(const Jet<n>& a, const Jet<n>& b) {
  Jet<n> r(a.v + b.v);
  for (int i = 0; i < n; ++i) r.g[i] = a.g[i] + b.g[i];
  for (int i = 0; i < n * n; ++i) r.h[i] = a.h[i] + b.h[i];
  return r;
}
template <int n>
inline Jet<n> operator-(const Jet<n>& a, const Jet<n>& b) {
  Jet<n> r(a.v - b.v);
  for (int i = 0; i < n; ++i) r.g[i] = a.g[i] - b.g[i];
  for (int i = 0; i < n * n; ++i) r.h[i] = a.h[i] - b.h[i];
  return r;
}
template <int n>
inline Jet<n> operator-(const Jet<n>& a) {
  return chain(a, -a.v, -1.0, 0.0);
}
template <int n>
inline Jet<n> operator*(const Jet<n>& a, const Jet<n>& b) {
  Jet<n> r(a.v * b.v);
  for (int i = 0; i < n; ++i) r.g[i] = a.v * b.g[i] + b.v * a.g[i];
  for (int i = 0; i < n; ++i)
    for (int k = 0; k < n; ++k)
      r.h[i * n + k] = a.v * b.h[i * n + k] + b.v * a.h[i * n + k] + a.g[i] * b.g[k] +
                       a.g[k] * b.g[i];
  return r;
}
template <int n>
inline Jet<n> operator*(double s, const Jet<n>& a) {
  Jet<n> r(s * a.v);
  for (int i = 0; i < n; ++i) r.g[i] = s * a.g[i];
  for (int i = 0; i < n * n; ++i) r.h[i] = s * a.h[i];
  return r;
}
template <int n>
inline Jet<n> operator*(const Jet<n>& a, double s) {
  return s * a;
}
template <int n>
inline Jet<n> operator+(const Jet<n>& a, double s) {
  Jet<n> r = a;
  r.v += s;
  return r;
}
template <int n>
inline Jet<n> operator+(double s, const Jet<n>& a) {
  return a + s;
}
template <int n>
inline Jet<n> operator-(const Jet<n>& a, double s) {
  return a + (-s);
}
template <int n>
inline Jet<n> operator-(double s, const Jet<n>& a) {
  return chain(a, s - a.v, -1.0, 0.0);
}

template <int n>
inline Jet<n> sin(const Jet<n>& a) {
  const double s = std::sin(a.v);
  return chain(a, s, std::cos(a.v), -s);
}
template <int n>
inline Jet<n> cos(const Jet<n>& a) {
  const double c = std::cos(a.v);
  return chain(a, c, -std::sin(a.v), -c);
}
template <int n>
inline Jet<n> sqrt(const Jet<n>& a) {
  const double s = std::sqrt(a.v);
  return chain(a, s, 0.5 / s, -0.25 / (s * a.v));
}

// Scalar overloads so templated code reads the same for double and Jet.
using std::cos;
using std::sin;
using std::sqrt;

inline double value_of(double x) { return x; }
template <int n>
inline double value_of(const Jet<n>& x) {
  return x.v;
}

}  // namespace nmpc
