// One CSV row per tick (README, "Telemetry").
#pragma once

#include <cstdio>
#include <string>

#include "solver/mpc.hpp"

namespace nmpc {

class Telemetry {
 public:
  explicit Telemetry(const std::string& path);  // throws std::runtime_error
  ~Telemetry();
  Telemetry(const Telemetry&) = delete;
  Telemetry& operator=(const Telemetry&) = delete;

  // measured: t, x, y, theta, v, omega as received.
  void row(const double measured[6], const TickResult& r, const char* sent);

 private:
  std::FILE* f_ = nullptr;
};

}  // namespace nmpc
