// From a validated Config to the controller: the wiring shared by nmpcd, the fake
// robot, the tests and the benchmarks. Depends on config/ and solver/ only.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "config/config.hpp"
#include "solver/mpc.hpp"

namespace nmpc {

MpcSettings mpc_settings(const config::Config& c);
// Throws config::ConfigError (e.g. a bad trajectory file).
std::shared_ptr<const Reference> make_reference(const config::TaskConfig& t);
std::vector<Obstacle> make_obstacles(const std::vector<config::ObstacleConfig>& obs);
// The whole controller, as nmpcd builds it; Ipopt option errors surface here.
std::unique_ptr<MpcController> make_controller(const config::Config& c);
// Builds the controller and runs one solve (from 10 cm beside the task's
// start); returns what went wrong, or "" when the solve ran.
std::string check_one_solve(const config::Config& c);

}  // namespace nmpc
