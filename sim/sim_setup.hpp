// From a validated Config to the simulated plant's settings.
#pragma once

#include "config/config.hpp"
#include "sim/plant.hpp"

namespace nmpc::sim {

PlantSettings plant_settings(const config::SimConfig& s);

}  // namespace nmpc::sim
