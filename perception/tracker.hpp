// Tracks of blobs (small clusters) from scan to scan: gated nearest-neighbour
// association and a constant-velocity Kalman filter per track.
//
//   predict every track to the scan's t (F = [I dt I; 0 I], white-noise
//   acceleration of accel_noise_mps2) -> pairs (track, blob) closer than
//   gate_m + 3 sigma of the track's predicted position, taken nearest first
//   (each track and blob once) -> update the paired tracks with the blob's
//   centre -> a blob left over starts a tentative track -> a track unseen for
//   drop_after_s where the scan should have seen it is dropped (a standing
//   one out of the scan's view: after keep_out_of_view_s); one seen
//   confirm_sightings times is confirmed.
//
// Ids count up from 0 and are never reused.
#pragma once

#include <Eigen/Dense>

#include <functional>
#include <vector>

#include "perception/settings.hpp"

namespace nmpc::perception {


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
  // in_view: whether the scan should have seen a track (empty: always).
  // covered: whether a standing confirmed track no blob went to is still seen, as part of a wider
  // cluster (a row: the box and another thing behind or beside it, seen as one): it counts as
  // seen at t (not updated), so it is neither dropped as missing nor forgotten out of view.
  void update(double t, const std::vector<Blob>& blobs, const std::function<bool(const Track&)>& in_view = {},
              const std::function<bool(const Track&)>& covered = {});
  const std::vector<Track>& tracks() const { return tracks_; }
  // The track each blob of the last update went to (index into tracks()).
  const std::vector<int>& assignment() const { return assignment_; }
  const TrackerSettings& settings() const { return s_; }
  void reset() {
    tracks_.clear();
    assignment_.clear();
  }

 private:
  bool keep(const Track& k, double t, const std::function<bool(const Track&)>& in_view) const;
  TrackerSettings s_;
  std::vector<Track> tracks_;
  std::vector<int> assignment_;
  long next_id_ = 0;
};

}  // namespace nmpc::perception
