// What one tick looked like, for the pictures: the recording (telemetry.mcap)
// and the live view (daemon/viewer.hpp). Built on the I/O thread once the
// tick's line went out (Service::answer_cmd), then only read, on other
// threads, through a shared_ptr: it shares nothing mutable with the tick.
#pragma once

#include <array>
#include <memory>
#include <string>
#include <vector>

#include "solver/mpc.hpp"
#include "solver/world.hpp"

namespace nmpc {

// Seekur Jr.'s outline (m), for drawing only: the controller plans for a
// point, and each obstacle's r includes the robot (solver/world.hpp).
constexpr double kFootprintLength_m = 1.05, kFootprintWidth_m = 0.84;

struct TickFrame {
  long tick = 0;              // ticks answered so far (state's "ticks")
  double t_s = 0.0;           // controller time
  double measured[6] = {};    // robot t, x, y, theta, v, omega as received
  TickResult r;               // as sent (command and status: what went out)
  std::string sent;           // telemetry's `sent`
  std::string csv_line;       // the telemetry row (with its LF): the tick record's fields
  std::vector<std::array<double, 3>> plan;  // the accepted plan's states (empty: none)
  double plan_t_s = 0.0;
  WorldPtr world;             // the obstacles this tick was checked against
  // The task drawn: a polyline (goal: one point), shared until the task changes.
  std::shared_ptr<const std::vector<std::array<double, 2>>> task_line;
  std::string task_type;      // point | circle | trajectory | path
  double horizon_s = 0.0;     // steps * dt: how far the obstacles' motion is drawn
  bool operator_stop = false;
};
using FramePtr = std::shared_ptr<const TickFrame>;

}  // namespace nmpc
