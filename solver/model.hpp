// Robot models for the optimal control problem.
//
// The transcription (ocp.hpp) only sees DiscreteModel: x_{k+1} = F(x_k, u_k)
// over one interval, with its exact Jacobian and the exact Hessian of every
// output. A model is a continuous-time Dynamics struct plugged into Rk4Model;
// nothing in the transcription changes. Two are here: the kinematic unicycle
// (thesis eq. 3.1) and the unicycle with first-order actuator lag, whose
// states include the achieved (v, omega) and whose controls are the commanded
// ones. The state always starts with the pose (x, y, theta).
#pragma once

#include <algorithm>
#include <cmath>
#include <memory>
#include <stdexcept>
#include <string>

#include "solver/jet.hpp"

namespace nmpc {

// The state always starts with the pose (x, y, theta): the names of its indices.
constexpr int kPoseX = 0, kPoseY = 1, kPoseTheta = 2, kPoseSize = 3;
// The largest state a model may have: the controller's and the fallback
// check's stack workspaces are this big (MpcController refuses bigger models;
// the transcription's workspaces are sized from the model).
constexpr int kMaxStates = 8;

class DiscreteModel {
 public:
  virtual ~DiscreteModel() = default;
  virtual int nx() const = 0;
  virtual int nu() const = 0;
  virtual std::string name() const = 0;
  // Index of the heading in the state (kPoseTheta: the pose comes first).
  virtual int heading_index() const { return kPoseTheta; }
  // > 0: the state kPoseSize + i is the achieved value of control i, which
  // follows the commanded one with this first-order time constant (s); 0: the
  // control acts at once (no such state).
  virtual double lag_tau(int /*control*/) const { return 0.0; }

  // x_next = F(x, u) over one interval.
  virtual void step(const double* x, const double* u, double* x_next) const = 0;
  // The same flow over any duration h >= 0 (dead-time prediction, estimator).
  virtual void advance(const double* x, const double* u, double h, double* x_next) const = 0;
  // ... and its Jacobian d x_next / d x (nx by nx, row-major).
  virtual void advance_jacobian(const double* x, const double* u, double h, double* x_next,
                                double* jac_x) const = 0;

  // x_next, the Jacobian dF/d(x,u) (nx rows, nx+nu columns, row-major) and, for
  // every output i, the Hessian d2F_i/d(x,u)^2 stored at hess + i*nz*nz
  // (row-major, nz = nx+nu).
  virtual void step_derivatives(const double* x, const double* u, double* x_next, double* jac,
                                double* hess) const = 0;
};

// Unicycle kinematics, thesis eq. (3.1). State (x, y, theta), control (v, omega).
struct UnicycleDynamics {
  static constexpr int nx = 3;
  static constexpr int nu = 2;
  static constexpr const char* name = "unicycle";
  // The states f reads (Rk4Model::step_derivatives): the flow does not depend on the position.
  static constexpr bool reads_state[nx] = {false, false, true};
  template <class T>
  void f(const T* x, const T* u, T* xdot) const {
    xdot[0] = u[0] * cos(x[2]);
    xdot[1] = u[0] * sin(x[2]);
    xdot[2] = u[1];
  }
  double lag_tau(int) const { return 0.0; }
};

// Unicycle with first-order actuator lag. State (x, y, theta, v, omega), v and
// omega as achieved; control (v_c, omega_c) as commanded:
//   v' = (v_c - v) / tau_v,  omega' = (omega_c - omega) / tau_omega.
struct ActuatedUnicycleDynamics {
  static constexpr int nx = 5;
  static constexpr int nu = 2;
  static constexpr const char* name = "actuated";
  static constexpr bool reads_state[nx] = {false, false, true, true, true};
  double tau_v_s = 0.3, tau_omega_s = 0.3;
  template <class T>
  void f(const T* x, const T* u, T* xdot) const {
    xdot[0] = x[3] * cos(x[2]);
    xdot[1] = x[3] * sin(x[2]);
    xdot[2] = x[4];
    xdot[3] = (u[0] - x[3]) * (1.0 / tau_v_s);
    xdot[4] = (u[1] - x[4]) * (1.0 / tau_omega_s);
  }
  double lag_tau(int i) const { return i == 0 ? tau_v_s : tau_omega_s; }
};

// Explicit RK4 with a fixed number of substeps per interval, templated on the
// scalar so that the same code yields values (double) and exact derivatives (Jet).
template <class Dynamics>
class Rk4Model final : public DiscreteModel {
 public:
  static constexpr int NX = Dynamics::nx;
  static constexpr int NU = Dynamics::nu;
  static constexpr int NZ = NX + NU;
  // The variables f reads: the controls and the states Dynamics::reads_state marks.
  static constexpr int count_read() {
    int n = NU;
    for (int i = 0; i < NX; ++i) n += Dynamics::reads_state[i] ? 1 : 0;
    return n;
  }
  static constexpr int NA = count_read();

  Rk4Model(double dt_s, int substeps, Dynamics dyn = {}) : dt_(dt_s), substeps_(substeps), dyn_(dyn) {
    if (!(dt_s > 0.0)) throw std::invalid_argument("Rk4Model: dt_s must be > 0");
    if (substeps < 1) throw std::invalid_argument("Rk4Model: substeps must be >= 1");
  }

  int nx() const override { return NX; }
  int nu() const override { return NU; }
  std::string name() const override { return Dynamics::name; }
  double lag_tau(int i) const override { return dyn_.lag_tau(i); }
  double dt() const { return dt_; }
  int substeps() const { return substeps_; }

  // RK4 over `duration` in `substeps` equal steps.
  template <class T>
  void integrate(const T* x, const T* u, T* out, double duration, int substeps) const {
    const double h = duration / substeps;
    T s[NX], k1[NX], k2[NX], k3[NX], k4[NX], tmp[NX];
    for (int i = 0; i < NX; ++i) s[i] = x[i];
    for (int step = 0; step < substeps; ++step) {
      dyn_.f(s, u, k1);
      for (int i = 0; i < NX; ++i) tmp[i] = s[i] + (0.5 * h) * k1[i];
      dyn_.f(tmp, u, k2);
      for (int i = 0; i < NX; ++i) tmp[i] = s[i] + (0.5 * h) * k2[i];
      dyn_.f(tmp, u, k3);
      for (int i = 0; i < NX; ++i) tmp[i] = s[i] + h * k3[i];
      dyn_.f(tmp, u, k4);
      for (int i = 0; i < NX; ++i) s[i] = s[i] + (h / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    for (int i = 0; i < NX; ++i) out[i] = s[i];
  }
  template <class T>
  void integrate(const T* x, const T* u, T* out) const {
    integrate(x, u, out, dt_, substeps_);
  }

  void step(const double* x, const double* u, double* x_next) const override {
    integrate(x, u, x_next);
  }

  // At most the interval's substep length per RK4 step.
  int substeps_for(double h) const {
    return std::max(1, static_cast<int>(std::ceil(h / (dt_ / substeps_) - 1e-9)));
  }
  void advance(const double* x, const double* u, double h, double* x_next) const override {
    if (!(h > 0.0)) {
      for (int i = 0; i < NX; ++i) x_next[i] = x[i];
      return;
    }
    integrate(x, u, x_next, h, substeps_for(h));
  }
  void advance_jacobian(const double* x, const double* u, double h, double* x_next,
                        double* jac_x) const override {
    using J = Jet<NX>;
    J xj[NX], uj[NU], out[NX];
    for (int i = 0; i < NX; ++i) xj[i] = J::variable(x[i], i);
    for (int i = 0; i < NU; ++i) uj[i] = J(u[i]);
    if (h > 0.0) integrate(xj, uj, out, h, substeps_for(h));
    else for (int i = 0; i < NX; ++i) out[i] = xj[i];
    for (int i = 0; i < NX; ++i) {
      x_next[i] = out[i].v;
      for (int k = 0; k < NX; ++k) jac_x[i * NX + k] = out[i].g[k];
    }
  }

  // A state that f never reads (the position) enters every RK4 stage as
  // x_i + (a function of the variables f reads), and so does every output:
  // d out_j / d x_i = delta_ij, and every second derivative with x_i is 0.
  // So the Jets carry only the variables f reads, Jet<NA> instead of Jet<NZ>
  // (the unicycle: 3 instead of 5, Hessians of 9 entries instead of 25), and
  // the unread states' columns are filled in here. The same arithmetic on the
  // entries that remain: the derivatives are exactly those of Jet<NZ>.
  void step_derivatives(const double* x, const double* u, double* x_next, double* jac,
                        double* hess) const override {
    using J = Jet<NA>;
    J xj[NX], uj[NU], out[NX];
    int column[NA];  // the (x, u) index of Jet variable a
    int a = 0;
    for (int i = 0; i < NX; ++i) {
      if (Dynamics::reads_state[i]) {
        column[a] = i;
        xj[i] = J::variable(x[i], a++);
      } else {
        xj[i] = J(x[i]);
      }
    }
    for (int i = 0; i < NU; ++i) {
      column[a] = NX + i;
      uj[i] = J::variable(u[i], a++);
    }
    integrate(xj, uj, out);
    std::fill(jac, jac + NX * NZ, 0.0);
    std::fill(hess, hess + NX * NZ * NZ, 0.0);
    for (int i = 0; i < NX; ++i) {
      x_next[i] = out[i].v;
      if (!Dynamics::reads_state[i]) jac[i * NZ + i] = 1.0;
      for (int p = 0; p < NA; ++p) {
        jac[i * NZ + column[p]] = out[i].g[p];
        for (int q = 0; q < NA; ++q) hess[i * NZ * NZ + column[p] * NZ + column[q]] = out[i].h[p * NA + q];
      }
    }
  }

 private:
  double dt_;
  int substeps_;
  Dynamics dyn_;
};

// A drive that rate-limits its velocities (a trapezoid, no first-order lag:
// AMRISim's Seekur Jr., ARIA's own velocity ramps): each velocity slews toward
// its command at the acceleration limit, or at the braking limit while its
// magnitude falls. A command rate-limited to accel * dt is reached at the end
// of its interval, not at its start: braking from 0.6 m/s at 0.3 m/s^2 runs
// 0.600 m, where commands taken as reached at once run 0.525 m.
// The kinematic model's commands are driven through this wherever a limit is
// finite (the commands in flight, the check of every outgoing command).
struct DriveSlew {
  double accel[2] = {1e300, 1e300};  // m/s^2, rad/s^2 (1e300: none)
  double brake[2] = {1e300, 1e300};
  bool active() const { return accel[0] < 1e299 || accel[1] < 1e299 || brake[0] < 1e299 || brake[1] < 1e299; }
  // From the achieved velocities va toward the command u for h seconds: va
  // becomes the achieved velocities then, mean the mean velocities over h.
  void step(double va[2], const double u[2], double h, double mean[2]) const {
    for (int k = 0; k < 2; ++k) {
      double v = va[k], t = 0.0, area = 0.0;
      for (int phase = 0; phase < 3 && t < h && v != u[k]; ++phase) {
        // Through zero: braking to it first, then accelerating away.
        const double target = v * u[k] < 0.0 ? 0.0 : u[k];
        const double rate = v * (target - v) < 0.0 ? brake[k] : accel[k];
        const double need = std::fabs(target - v) / rate;
        const double tt = std::min(h - t, need);
        const double vn = tt < need ? v + std::copysign(rate * tt, target - v) : target;
        area += 0.5 * (v + vn) * tt;
        t += tt;
        v = vn;
      }
      area += v * (h - t);
      mean[k] = h > 0.0 ? area / h : v;
      va[k] = v;
    }
  }
};

using UnicycleModel = Rk4Model<UnicycleDynamics>;
using ActuatedUnicycleModel = Rk4Model<ActuatedUnicycleDynamics>;

}  // namespace nmpc
