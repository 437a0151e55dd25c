#include "config/control_request.hpp"

#include <nlohmann/json.hpp>

namespace nmpc::config {

// Compares in time that depends only on the expected secret's length, not on
// where the first difference is (no timing oracle for guessing it byte by byte).
bool same_secret(const std::string& given, const std::string& expected) {
  unsigned char diff = given.size() == expected.size() ? 0 : 1;
  for (std::size_t i = 0; i < expected.size(); ++i)
    diff |= static_cast<unsigned char>(expected[i] ^ (i < given.size() ? given[i] : 0));
  return diff == 0;
}

ControlRequest parse_control_request(const std::string& line, const std::string& token,
                                     const std::string& base_dir) {
  using json = nlohmann::json;
  json req;
  try {
    req = json::parse(line);
  } catch (const json::exception& e) {
    throw ConfigError(std::string("bad JSON: ") + e.what());
  }
  if (!req.is_object() || !req.contains("cmd") || !req["cmd"].is_string())
    throw ConfigError("request must be a JSON object with a string \"cmd\"");
  if (!token.empty() && !(req.contains("token") && req["token"].is_string() &&
                           same_secret(req["token"].get_ref<const std::string&>(), token)))
    throw TokenError("missing or wrong \"token\"");
  const std::string cmd = req["cmd"];
  ControlRequest r;
  if (cmd == "state") {
    r.kind = ControlRequest::Kind::State;
  } else if (cmd == "set_task") {
    if (!req.contains("task")) throw ConfigError("set_task needs \"task\"");
    r.kind = ControlRequest::Kind::SetTask;
    r.task = parse_task(req["task"], "control", base_dir);
  } else if (cmd == "set_obstacles") {
    if (!req.contains("obstacles")) throw ConfigError("set_obstacles needs \"obstacles\"");
    r.kind = ControlRequest::Kind::SetObstacles;
    r.obstacles = parse_obstacles(req["obstacles"], "control");
  } else if (cmd == "stop") {
    r.kind = ControlRequest::Kind::Stop;
  } else if (cmd == "resume") {
    r.kind = ControlRequest::Kind::Resume;
  } else {
    throw ConfigError("unknown cmd '" + cmd.substr(0, 40) +
                      "'; known: state, set_task, set_obstacles, stop, resume");
  }
  return r;
}

}  // namespace nmpc::config
