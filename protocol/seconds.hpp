// Seconds (as the config and the protocol give them) as a steady_clock
// duration, for the timers of the daemon and the bridge.
#pragma once

#include <chrono>

namespace nmpc {

inline std::chrono::steady_clock::duration seconds(double s) {
  return std::chrono::duration_cast<std::chrono::steady_clock::duration>(std::chrono::duration<double>(s));
}

}  // namespace nmpc
