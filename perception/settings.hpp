// The perception section of the config, as plain data (config/ reads it,
// perception/ runs on it): docs/configuration.md, "perception".
#pragma once

namespace nmpc::perception {

struct TrackerSettings {
  double gate_m = 0.5;              // a blob further than this (+ 3 sigma) from a track is not it
  double accel_noise_mps2 = 0.5;    // process noise (1 sigma of the acceleration): smooth velocities; a walker's harder turns are in velocity_error
  double measurement_noise_m = 0.05;  // a blob centre's noise (1 sigma): a small blob's centre jitters by cm
  double initial_speed_mps = 1.5;   // a new track's velocity sigma: any walking speed
  int confirm_sightings = 3;        // sightings before a track has a velocity
  double drop_after_s = 0.6;        // unseen this long where the laser looks: dropped
  double keep_out_of_view_s = 10.0; // a standing track out of the laser's view: kept this long
  double keep_moving_out_of_view_s = 0.0;  // a moving one: kept this long on its line (0: dropped after drop_after_s)
  double moving_speed_mps = 0.15;   // slower (confirmed) tracks are reported standing
  double velocity_sigmas = 3.0;     // velocity_error = this x the velocity's sigma
  double shrink_mps = 0.1;          // a track's disc shrinks to its blob's at most this fast (m/s)
};

// The perception section of the config (docs/configuration.md, "perception").
struct Settings {
  bool enabled = false;
  double range_min_m = 0.05;        // returns nearer than this are the robot itself or dust
  double range_max_m = 8.0;         // returns beyond are ignored: the planning horizon's reach
  double noise_m = 0.01;            // the laser's range noise (1 sigma): the breakpoint's 3 sigma
  double lambda_deg = 10.0;         // the breakpoint's incidence angle (adaptive breakpoint detector)
  double min_gap_m = 0.05;          // the breakpoint is never below this
  int min_points = 2;               // a cluster of fewer points is not an obstacle (a mixed pixel)
  double blob_width_m = 1.2;        // a cluster no wider is one thing (a box, a cart, a person, a robot): one disc, tracked
  double max_disc_radius_m = 0.4;   // a wider one (a wall) is a row of discs of at most this radius
  double inflate_m = 0.55;          // added to every disc: the robot's radius plus a margin
  double scan_timeout_s = 1.0;      // no valid scan for this long (robot time): STOP laser (0: never)
  double reverse_mps = 0.0;         // backing up no faster than this (limits.v_mps[0] raised to -it): a front laser does not see behind
  TrackerSettings tracker;
};

inline bool operator==(const TrackerSettings& a, const TrackerSettings& b) {
  return a.gate_m == b.gate_m && a.accel_noise_mps2 == b.accel_noise_mps2 &&
         a.measurement_noise_m == b.measurement_noise_m && a.initial_speed_mps == b.initial_speed_mps &&
         a.confirm_sightings == b.confirm_sightings && a.drop_after_s == b.drop_after_s &&
         a.keep_out_of_view_s == b.keep_out_of_view_s &&
         a.keep_moving_out_of_view_s == b.keep_moving_out_of_view_s && a.moving_speed_mps == b.moving_speed_mps &&
         a.velocity_sigmas == b.velocity_sigmas && a.shrink_mps == b.shrink_mps;
}
inline bool operator==(const Settings& a, const Settings& b) {
  return a.enabled == b.enabled && a.range_min_m == b.range_min_m && a.range_max_m == b.range_max_m &&
         a.noise_m == b.noise_m && a.lambda_deg == b.lambda_deg && a.min_gap_m == b.min_gap_m &&
         a.min_points == b.min_points && a.blob_width_m == b.blob_width_m &&
         a.max_disc_radius_m == b.max_disc_radius_m && a.inflate_m == b.inflate_m &&
         a.scan_timeout_s == b.scan_timeout_s && a.reverse_mps == b.reverse_mps && a.tracker == b.tracker;
}

}  // namespace nmpc::perception
