// One tick (daemon/tick_frame.hpp) as JSON messages on Foxglove's well-known
// schemas, for the MCAP recording (daemon/telemetry.cpp):
//   /nmpcd/scene  foxglove.SceneUpdate: robot footprint, accepted plan, task,
//                 obstacles (disc now, predicted track and reach over the horizon), outcome text
//   /nmpcd/pose   foxglove.PoseInFrame: the measured pose
//   /nmpcd/tick   nmpcd.Tick: the telemetry row's columns by name (for plots)
// Frame "map"; timestamps are controller time. The schemas are JSON Schema
// (encoding "jsonschema") of the fields written, which Foxglove recognises by name.
#pragma once

#include <cstdint>
#include <string>

#include "daemon/tick_frame.hpp"

namespace nmpc::foxglove {

std::uint64_t log_time_ns(const TickFrame& f);  // controller time in ns (0 before 0)
std::string scene_update(const TickFrame& f);
std::string pose_in_frame(const TickFrame& f);
std::string tick_record(const TickFrame& f);  // the CSV row's columns, numbers as numbers

std::string scene_update_schema();
std::string pose_in_frame_schema();
std::string tick_record_schema();  // from Telemetry::kHeader

}  // namespace nmpc::foxglove
