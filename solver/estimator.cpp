#include "solver/estimator.hpp"

#include <cmath>

#include "solver/reference.hpp"

namespace nmpc {

Ekf::Ekf(std::shared_ptr<const DiscreteModel> model, const EstimatorSettings& s)
    : model_(std::move(model)), s_(s), n_(model_->nx()) {
  if (n_ > kMax) throw std::invalid_argument("Ekf: model state too large");
  x_ = Vec::Zero(n_);
  P_ = Mat::Zero(n_, n_);
}

void Ekf::reset(double t_s, const double* z) {
  for (int i = 0; i < n_; ++i) x_[i] = z[i];
  P_ = Mat::Zero(n_, n_);
  P_(0, 0) = P_(1, 1) = s_.pose_sigma_m * s_.pose_sigma_m;
  P_(2, 2) = s_.heading_sigma_rad * s_.heading_sigma_rad;
  for (int i = 3; i < n_; ++i) {
    const double sv = s_.velocity_sigma[i - 3] > 0 ? s_.velocity_sigma[i - 3] : 0.1;
    P_(i, i) = sv * sv;
  }
  t_ = t_s;
  init_ = true;
}

void Ekf::predict(const double u[2], double h) {
  if (!(h > 0.0)) return;
  double next[kMax], jac[kMax * kMax];
  model_->advance_jacobian(x_.data(), u, h, next, jac);
  Mat F(n_, n_);  // bounded size: no allocation
  for (int i = 0; i < n_; ++i)
    for (int k = 0; k < n_; ++k) F(i, k) = jac[i * n_ + k];
  for (int i = 0; i < n_; ++i) x_[i] = next[i];
  Mat Q = Mat::Zero(n_, n_);
  Q(0, 0) = Q(1, 1) = s_.process_pos * s_.process_pos * h;
  Q(2, 2) = s_.process_heading * s_.process_heading * h;
  for (int i = 3; i < n_; ++i) Q(i, i) = s_.process_vel[i - 3] * s_.process_vel[i - 3] * h;
  P_ = F * P_ * F.transpose() + Q;
  t_ += h;
}

bool Ekf::update(double t_s, const double* z) {
  // Measured components: the pose, and the actuator states when their sigma is set.
  int idx[kMax], m = 0;
  for (int i = 0; i < 3; ++i) idx[m++] = i;
  for (int i = 3; i < n_; ++i)
    if (s_.velocity_sigma[i - 3] > 0) idx[m++] = i;
  Vec y(m);
  Mat H = Mat::Zero(m, n_), R = Mat::Zero(m, m);
  for (int r = 0; r < m; ++r) {
    const int i = idx[r];
    y[r] = z[i] - x_[i];
    H(r, i) = 1.0;
    const double sd = i < 2 ? s_.pose_sigma_m : i == 2 ? s_.heading_sigma_rad : s_.velocity_sigma[i - 3];
    R(r, r) = sd * sd;
  }
  y[2] = wrap_angle(y[2]);  // the heading innovation, wrapped
  const Mat S = H * P_ * H.transpose() + R;
  const Eigen::LDLT<Mat> ldlt(S);
  const double nis = y.dot(ldlt.solve(y));
  if (!(nis <= s_.reset_gate)) {
    reset(t_s, z);
    return false;
  }
  const Mat K = P_ * H.transpose() * ldlt.solve(Mat::Identity(m, m));
  x_ += K * y;
  const Mat I = Mat::Identity(n_, n_);
  P_ = (I - K * H) * P_ * (I - K * H).transpose() + K * R * K.transpose();  // Joseph form
  t_ = t_s;
  return true;
}

}  // namespace nmpc
