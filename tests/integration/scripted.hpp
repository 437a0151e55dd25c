// Shared pieces of the integration tests: nmpcd against a bridge the test scripts.
#pragma once

#include <catch2/catch.hpp>

#include <signal.h>

#include <fstream>
#include <memory>
#include <sstream>

#include "protocol/robot_link.hpp"
#include "sim/plant.hpp"
#include "tests/integration/harness.hpp"

namespace nmpc::it {

using json = nlohmann::json;
using Clock = std::chrono::steady_clock;
using namespace std::chrono_literals;

inline double ms_since(Clock::time_point t0) { return std::chrono::duration<double, std::milli>(Clock::now() - t0).count(); }

inline std::vector<std::vector<std::string>> read_csv(const std::string& path) {
  std::ifstream in(path);
  std::vector<std::vector<std::string>> rows;
  std::string line;
  std::getline(in, line);  // header
  while (std::getline(in, line)) {
    std::vector<std::string> cells;
    std::stringstream ss(line);
    std::string c;
    while (std::getline(ss, c, ',')) cells.push_back(c);
    rows.push_back(cells);
  }
  return rows;
}

inline std::string slurp(const std::string& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// One control-API request (a JSON line) and nmpcd's reply to it, parsed; no reply is a failure.
inline json ask(Conn& api, const std::string& request, std::chrono::milliseconds timeout = 10s) {
  api.send(request + "\n");
  const auto reply = api.line(timeout);
  REQUIRE(reply);
  return json::parse(*reply);
}

// The control API's `state`.
inline json api_state(Conn& api) { return ask(api, R"({"cmd": "state"})"); }

// nmpcd connected to a scripted bridge the test controls.
struct Scripted {
  TempDir dir;
  int robot_port = free_port(), control_port = free_port();
  Listener bridge{robot_port};
  std::string cfg;
  std::unique_ptr<Process> nmpcd;
  Conn link;

  explicit Scripted(const json& patch = json::object(), const std::string& scenario = "ps-mocap") {
    cfg = write_config(dir.path, "nmpcd.json", scenario, robot_port, control_port, patch);
    nmpcd = std::make_unique<Process>(std::vector<std::string>{binary("nmpcd"), "--config", cfg}, dir.path + "/nmpcd.log");
    link = bridge.accept(10s);
    REQUIRE(link.ok());
    REQUIRE(link.line(5s) == std::optional<std::string>("HELLO nmpcd 1"));
  }
  std::string log() { return slurp(dir.path + "/nmpcd.log"); }
  // Kills nmpcd without a chance to clean up (kill -9), starts it again on the
  // same config (its log to nmpcd-2.log), and takes the new robot connection.
  void crash_and_restart() {
    nmpcd->signal(SIGKILL);
    REQUIRE(nmpcd->wait(10s) == std::optional<int>(128 + SIGKILL));
    nmpcd = std::make_unique<Process>(std::vector<std::string>{binary("nmpcd"), "--config", cfg}, dir.path + "/nmpcd-2.log");
    link = bridge.accept(10s);
    REQUIRE(link.ok());
    REQUIRE(link.line(5s) == std::optional<std::string>("HELLO nmpcd 1"));
  }
};

inline bool is_cmd_for(const std::optional<std::string>& l, const std::string& t) {
  return l && l->rfind("CMD " + t + " ", 0) == 0;
}

// The STATUS line of the plant's state at robot time t (t printed with t_format).
inline std::string status_line(double t, const sim::PlantState& m, const char* t_format = "%.3f") {
  char t_text[64], line[192];
  std::snprintf(t_text, sizeof t_text, t_format, t);
  std::snprintf(line, sizeof line, "STATUS %s %.9f %.9f %.9f %.6f %.6f\n", t_text, m.x, m.y, m.theta, m.v, m.omega);
  return line;
}

// The plant's STATUS at t sent, and the reply within timeout, which must be a CMD.
inline protocol::Cmd exchange(Conn& link, const sim::PlantState& m, double t, std::chrono::milliseconds timeout,
                              const char* t_format = "%.3f") {
  link.send(status_line(t, m, t_format));
  const auto reply = link.line(timeout);
  REQUIRE(reply);
  const auto msg = protocol::parse_nmpcd_line(*reply);
  const auto* c = std::get_if<protocol::Cmd>(&msg);
  INFO("reply: " << *reply);
  REQUIRE(c);
  return *c;
}

// One tick of the plant against nmpcd (the STATUS -> CMD loop of the wire
// tests): exchange(), the CMD applied, then dt of motion. Returns the CMD.
inline protocol::Cmd drive_tick(Conn& link, sim::Plant& plant, double t, std::chrono::milliseconds timeout,
                                double dt = 0.25, const char* t_format = "%.3f") {
  const protocol::Cmd c = exchange(link, plant.truth(), t, timeout, t_format);
  plant.command(c.v, c.omega);
  plant.advance(dt);
  return c;
}

}  // namespace nmpc::it
