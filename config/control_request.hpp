// Control-API requests: one JSON object per line, validated like the config
// (README, "Control API"). Pure parsing, no sockets, no controller.
#pragma once

#include <string>
#include <vector>

#include "config/config.hpp"

namespace nmpc::config {

struct ControlRequest {
  enum class Kind { State, SetTask, SetObstacles, Stop, Resume } kind = Kind::State;
  TaskConfig task;                       // SetTask
  std::vector<ObstacleConfig> obstacles; // SetObstacles
};

// A request without the right token (the control server slows such a client down).
struct TokenError : ConfigError {
  using ConfigError::ConfigError;
};

// Throws ConfigError with the text for the error reply: bad JSON, no "cmd",
// wrong or missing token (TokenError, when `token` is not empty), unknown cmd, bad task
// or obstacles. Relative trajectory files resolve against base_dir.
ControlRequest parse_control_request(const std::string& line, const std::string& token,
                                     const std::string& base_dir);

// True when given == expected, in time independent of where they differ.
bool same_secret(const std::string& given, const std::string& expected);

}  // namespace nmpc::config
