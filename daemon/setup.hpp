// From a validated Config to the solver's and the simulator's settings.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "config/config.hpp"
#include "sim/plant.hpp"
#include "solver/mpc.hpp"

namespace nmpc {

MpcSettings mpc_settings(const config::Config& c);
// Throws config::ConfigError (e.g. a bad trajectory file).
std::shared_ptr<const Reference> make_reference(const config::TaskConfig& t);
std::vector<Obstacle> make_obstacles(const std::vector<config::ObstacleConfig>& obs);
sim::PlantSettings plant_settings(const config::SimConfig& s);
// Robot time a scenario runs for when scored (SCENARIOS.md): 120 s for a point,
// two laps for a circle, the trajectory's last
// time plus 10 s for a trajectory.
double scoring_duration_s(const config::Config& c);
// The whole controller, as nmpcd builds it; Ipopt option errors surface here.
std::unique_ptr<MpcController> make_controller(const config::Config& c);
// Builds the controller and runs one solve (from 10 cm beside the task's
// start); returns what went wrong, or "" when the solve ran.
std::string check_one_solve(const config::Config& c);

}  // namespace nmpc
