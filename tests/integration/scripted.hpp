// Shared pieces of the integration tests: nmpcd against a bridge the test scripts.
#pragma once

#include <catch2/catch.hpp>

#include <fstream>
#include <memory>
#include <sstream>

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
};

inline bool is_cmd_for(const std::optional<std::string>& l, const std::string& t) {
  return l && l->rfind("CMD " + t + " ", 0) == 0;
}


}  // namespace nmpc::it
