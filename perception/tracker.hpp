// Tracks of blobs (small clusters) from scan to scan: gated nearest-neighbour
// association and a constant-velocity Kalman filter per track.
//
//   predict every track to the scan's t (F = [I dt I; 0 I], white-noise
//   acceleration of accel_noise_mps2) -> pairs (track, blob) closer than
//   gate_m + 3 sigma of the track's predicted position, taken nearest first
//   (each track and blob once) -> update the paired tracks with the blob's
//   centre -> a blob left over starts a tentative track -> a track unseen for
//   drop_after_s is dropped; one seen confirm_sightings times is confirmed.
//
// Ids count up from 0 and are never reused.
#pragma once

#include <Eigen/Dense>

#include <vector>

namespace nmpc::perception {

struct TrackerSettings {
  double gate_m = 0.5;              // a blob further than this (+ 3 sigma) from a track is not it
  double accel_noise_mps2 = 0.5;    // process noise (1 sigma of the acceleration): smooth velocities; a walker's harder turns are in velocity_error
  double measurement_noise_m = 0.05;  // a blob centre's noise (1 sigma): a small blob's centre jitters by cm
  double initial_speed_mps = 1.5;   // a new track's velocity sigma: any walking speed
  int confirm_sightings = 3;        // sightings before a track has a velocity
  double drop_after_s = 0.6;        // unseen this long: dropped
  double moving_speed_mps = 0.15;   // slower (confirmed) tracks are reported standing
  double velocity_sigmas = 3.0;     // velocity_error = this x the velocity's sigma
};

struct Blob {
  double x, y, r;
};

struct Track {
  long id = 0;
  Eigen::Vector4d s = Eigen::Vector4d::Zero();  // x, y, vx, vy
  Eigen::Matrix4d P = Eigen::Matrix4d::Zero();
  double r = 0;           // the newest blob's covering radius
  double t = 0;           // the state's time (robot time of the last update)
  double seen_t = 0;      // last sighting
  int sightings = 0;
  bool seen = false;      // in the newest scan
  bool confirmed(const TrackerSettings& ts) const { return sightings >= ts.confirm_sightings; }
  double speed() const { return s.tail<2>().norm(); }
  // sigma of the velocity along its worst direction (m/s)
  double velocity_sigma() const;
};

class Tracker {
 public:
  explicit Tracker(const TrackerSettings& s) : s_(s) {}
  // The blobs of one scan at robot time t (after every earlier scan).
  void update(double t, const std::vector<Blob>& blobs);
  const std::vector<Track>& tracks() const { return tracks_; }
  // The track each blob of the last update went to (index into tracks()).
  const std::vector<int>& assignment() const { return assignment_; }
  const TrackerSettings& settings() const { return s_; }
  void reset() {
    tracks_.clear();
    assignment_.clear();
  }

 private:
  TrackerSettings s_;
  std::vector<Track> tracks_;
  std::vector<int> assignment_;
  long next_id_ = 0;
};

}  // namespace nmpc::perception
