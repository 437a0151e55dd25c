#include "sim/sim_setup.hpp"

namespace nmpc::sim {

PlantSettings plant_settings(const config::SimConfig& s) {
  sim::PlantSettings p = s.plant == "mobilesim" ? mobilesim_profile()
                         : s.plant == "lagged"  ? lagged_profile()
                                                : PlantSettings{};
  if (s.plant != "perfect") {
    // Localization noise of the order the thesis saw indoors.
    p.noise_xy_m = 0.005;
    p.noise_theta_rad = 0.005;
  }
  auto set = [](double& field, double v) {
    if (v >= 0) field = v;
  };
  set(p.noise_xy_m, s.noise_xy_m);
  set(p.noise_theta_rad, s.noise_theta_rad);
  set(p.dead_time_s, s.dead_time_s);
  set(p.tau_v_s, s.tau_v_s);
  set(p.tau_omega_s, s.tau_omega_s);
  if (s.accel_v_mps2 > 0) p.accel_v_mps2 = s.accel_v_mps2;
  if (s.accel_omega_radps2 > 0) p.accel_omega_radps2 = s.accel_omega_radps2;
  p.seed = s.seed;
  for (const config::SimObstacle& b : s.blocks) p.blocks.push_back({b.x, b.y, b.r});
  return p;
}

}  // namespace nmpc::sim
