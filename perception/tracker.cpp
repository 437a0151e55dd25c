#include "perception/tracker.hpp"

#include <algorithm>
#include <cmath>
#include <functional>
#include <tuple>

namespace nmpc::perception {

double Track::velocity_sigma() const {
  const Eigen::Matrix2d Pv = P.bottomRightCorner<2, 2>();
  return std::sqrt(std::max(0.0, Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d>(Pv).eigenvalues().maxCoeff()));
}

// Unseen for drop_after_s where the laser should have seen it: gone. Out of
// its view (behind the robot, beyond its range, hidden behind something
// nearer), a standing confirmed track is kept for keep_out_of_view_s: the box
// the robot turned away from is still there. A moving confirmed one is kept
// for keep_moving_out_of_view_s, predicted on its line with the filter's
// growing velocity error (its reach from a stale sighting would soon cover the
// whole room, so not for long): a robot that may back up does not back into
// the thing that just walked behind it.
bool Tracker::keep(const Track& k, double t, const std::function<bool(const Track&)>& in_view) const {
  const double unseen = t - k.seen_t;
  if (unseen <= s_.drop_after_s) return true;
  if (!k.confirmed(s_) || !in_view || in_view(k)) return false;
  return unseen <= (k.speed() < s_.moving_speed_mps ? s_.keep_out_of_view_s : s_.keep_moving_out_of_view_s);
}

void Tracker::update(double t, const std::vector<Blob>& blobs, const std::function<bool(const Track&)>& in_view,
                     const std::function<bool(const Track&)>& covered) {
  // Predict every track to t.
  const double q = s_.accel_noise_mps2 * s_.accel_noise_mps2;
  for (Track& k : tracks_) {
    const double dt = std::max(0.0, t - k.t);
    Eigen::Matrix4d F = Eigen::Matrix4d::Identity();
    // A standing track not seen in the last scan stands where it was seen: its small velocity
    // (below moving_speed_mps, the filter's noise) does not carry it on. Out of view it is kept
    // for keep_out_of_view_s, and 1-2 cm/s over a minute would move a box a metre (on AMRISim
    // such a disc drifted over the robot standing beside it, which braked for 48 s).
    const bool hold = !k.seen && k.confirmed(s_) && k.speed() < s_.moving_speed_mps;
    F(0, 2) = F(1, 3) = hold ? 0.0 : dt;
    Eigen::Matrix4d Q = Eigen::Matrix4d::Zero();
    const double d4 = 0.25 * dt * dt * dt * dt, d3 = 0.5 * dt * dt * dt, d2 = dt * dt;
    Q(0, 0) = Q(1, 1) = d4 * q;
    Q(0, 2) = Q(2, 0) = Q(1, 3) = Q(3, 1) = d3 * q;
    Q(2, 2) = Q(3, 3) = d2 * q;
    k.s = F * k.s;
    k.P = F * k.P * F.transpose() + Q;
    k.t = t;
    k.seen = false;
  }
  // Gated pairs, nearest first.
  std::vector<std::tuple<double, int, int>> pairs;  // distance, track, blob
  for (int i = 0; i < static_cast<int>(tracks_.size()); ++i) {
    const Track& k = tracks_[i];
    const double sigma = std::sqrt(std::max(k.P(0, 0), k.P(1, 1)));
    const double gate = s_.gate_m + 3.0 * sigma;
    for (int j = 0; j < static_cast<int>(blobs.size()); ++j) {
      const double d = std::hypot(blobs[j].x - k.s(0), blobs[j].y - k.s(1));
      if (d <= gate) pairs.emplace_back(d, i, j);
    }
  }
  std::sort(pairs.begin(), pairs.end());
  assignment_.assign(blobs.size(), -1);
  std::vector<char> track_used(tracks_.size(), 0);
  const double rm = s_.measurement_noise_m * s_.measurement_noise_m;
  for (const auto& [d, i, j] : pairs) {
    if (track_used[i] || assignment_[j] >= 0) continue;
    track_used[i] = 1;
    assignment_[j] = i;
    Track& k = tracks_[i];
    // Position measurement: H = [I 0].
    const Eigen::Matrix2d S = k.P.topLeftCorner<2, 2>() + rm * Eigen::Matrix2d::Identity();
    const Eigen::Matrix<double, 4, 2> K = k.P.leftCols<2>() * S.inverse();
    const Eigen::Vector2d innovation(blobs[j].x - k.s(0), blobs[j].y - k.s(1));
    k.s += K * innovation;
    Eigen::Matrix<double, 2, 4> H = Eigen::Matrix<double, 2, 4>::Zero();
    H(0, 0) = H(1, 1) = 1.0;
    k.P = (Eigen::Matrix4d::Identity() - K * H) * k.P;
    k.P = 0.5 * (k.P + k.P.transpose());
    // The disc at the filtered centre covers the blob's returns; it shrinks
    // back by at most shrink_mps x dt, so a standing blob's disc holds still
    // while the side of it the laser sees changes.
    const double need = blobs[j].r + std::hypot(blobs[j].x - k.s(0), blobs[j].y - k.s(1));
    k.r = std::max(need, k.r - s_.shrink_mps * (t - k.seen_t));
    k.seen_t = t;
    k.seen = true;
    ++k.sightings;
  }
  // A standing track inside a row of this scan: still there, merged with something else.
  if (covered)
    for (std::size_t i = 0; i < tracks_.size(); ++i) {
      Track& k = tracks_[i];
      if (!track_used[i] && k.confirmed(s_) && k.speed() < s_.moving_speed_mps && covered(k)) k.seen_t = t;
    }
  // Tracks unseen too long are dropped (the assignment's indices are remapped).
  std::vector<int> index(tracks_.size(), -1);
  std::vector<Track> kept;
  for (std::size_t i = 0; i < tracks_.size(); ++i)
    if (keep(tracks_[i], t, in_view)) {
      index[i] = static_cast<int>(kept.size());
      kept.push_back(tracks_[i]);
    }
  tracks_ = std::move(kept);
  for (int& a : assignment_)
    if (a >= 0) a = index[a];
  // A blob left over: a new, tentative track.
  for (std::size_t j = 0; j < blobs.size(); ++j) {
    if (assignment_[j] >= 0) continue;
    Track k;
    k.id = next_id_++;
    k.s << blobs[j].x, blobs[j].y, 0.0, 0.0;
    const double v0 = s_.initial_speed_mps * s_.initial_speed_mps;
    k.P.diagonal() << rm, rm, v0, v0;
    k.r = blobs[j].r;
    k.t = k.seen_t = t;
    k.seen = true;
    k.sightings = 1;
    assignment_[j] = static_cast<int>(tracks_.size());
    tracks_.push_back(k);
  }
}

}  // namespace nmpc::perception
