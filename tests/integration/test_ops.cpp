// Operations: config reload on SIGHUP, telemetry files that survive restarts.
// The real nmpcd against a scripted bridge over loopback TCP.
#include <catch2/catch.hpp>

#include <signal.h>

#include <cmath>
#include <fstream>
#include <cstdlib>
#include <sstream>
#include <thread>

#include "protocol/robot_link.hpp"
#include "tests/integration/scripted.hpp"

using namespace nmpc;
using namespace nmpc::it;
using namespace std::chrono_literals;

namespace {

// Polls state until pred holds (at most 10 s of wall time).
template <class Pred>
json wait_state(Conn& api, Pred pred) {
  json st;
  for (int i = 0; i < 200; ++i) {
    st = api_state(api);
    if (pred(st)) break;
    std::this_thread::sleep_for(50ms);
  }
  return st;
}

double cmd_v(const std::optional<std::string>& line) {
  REQUIRE(line);
  const auto m = protocol::parse_nmpcd_line(*line);
  REQUIRE(std::holds_alternative<protocol::Cmd>(m));
  return std::get<protocol::Cmd>(m).v;
}

}  // namespace

TEST_CASE("SIGHUP reload: a bad file is ignored, a good one takes effect on the live link") {
  Scripted s(json::object(), "ps-mocap");
  Conn api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  // ps-mocap's goal is 4 m away: the first command is fast.
  s.link.send("STATUS 1 1.1508 1.5571 0.0195 0 0\n");
  const double v1 = cmd_v(s.link.line(30s));
  REQUIRE(v1 > 0.15);

  // A bad file: logged, ignored, the running config stays and the link is served.
  write_config(s.dir.path, "nmpcd.json", "ps-mocap", s.robot_port, s.control_port, {{"horizon", {{"stepz", 5}}}});
  s.nmpcd->signal(SIGHUP);
  json st = wait_state(api, [](const json& j) { return j.contains("reload_error") && !j["reload_error"].is_null(); });
  INFO(st.dump());
  CHECK(st["reload_error"].get<std::string>().find("horizon.stepz: unknown key") != std::string::npos);
  CHECK(st["reloads"] == 0);
  s.link.send("STATUS 1.25 1.1508 1.5571 0.0195 0 0\n");
  CHECK(cmd_v(s.link.line(30s)) > 0.15);

  // A good file with a lower speed limit and another control port (which takes a restart).
  write_config(s.dir.path, "nmpcd.json", "ps-mocap", s.robot_port, s.control_port + 1,
               {{"limits", {{"v_mps", {-0.1, 0.1}}}}});
  s.nmpcd->signal(SIGHUP);
  st = wait_state(api, [](const json& j) { return j["reloads"] == 1; });
  INFO(st.dump());
  REQUIRE(st["reloads"] == 1);
  CHECK(st["reload_error"].is_null());
  CHECK(st["connections"] == 1);  // the robot link was not dropped
  // The next commands obey the new limit (the running control port still answers: we are on it).
  for (int k = 2; k <= 4; ++k) {
    s.link.send("STATUS " + std::to_string(1 + 0.25 * k) + " 1.1508 1.5571 0.0195 0 0\n");
    const double v = cmd_v(s.link.line(30s));
    CHECK(v <= 0.1 + 1e-9);
    CHECK(v >= -0.1 - 1e-9);
  }
  CHECK(s.nmpcd->running());
}

TEST_CASE("SIGHUP reload: a task set over the control API survives a reload that did not touch the task") {
  Scripted s(json::object(), "ps-mocap");
  Conn api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  api.send(R"({"cmd": "set_task", "task": {"type": "point", "goal": [1.0, 1.0, 0.0]}})" "\n");
  REQUIRE(json::parse(api.line(5s).value_or("{}"))["ok"] == true);
  CHECK(api_state(api)["config_warnings"].size() == 1);  // ps-mocap does not tell the drive's limits
  // The reloaded file also sets a soft weight too low for a blocked path: warned in the log and in state.
  write_config(s.dir.path, "nmpcd.json", "ps-mocap", s.robot_port, s.control_port,
               {{"weights", {{"R", {60, 40}}}}, {"clearance", {{"soft_weight", 500}}}});
  s.nmpcd->signal(SIGHUP);
  json st = wait_state(api, [](const json& j) { return j["reloads"] == 1; });
  INFO(st.dump());
  REQUIRE(st["reloads"] == 1);
  CHECK(st["task"]["goal"][0] == 1.0);
  REQUIRE(st["config_warnings"].size() == 2);
  CHECK(st["config_warnings"][1].get<std::string>().find("clearance.soft_weight = 500.0 is below 1e4") != std::string::npos);
  CHECK(s.log().find("clearance.soft_weight = 500.0 is below 1e4") != std::string::npos);
  // A reload that changes the task in the file takes the file's.
  write_config(s.dir.path, "nmpcd.json", "ps-mocap", s.robot_port, s.control_port,
               {{"task", {{"type", "point"}, {"goal", {2.0, 0.0, 0.0}}}}});
  s.nmpcd->signal(SIGHUP);
  st = wait_state(api, [](const json& j) { return j["reloads"] == 2; });
  REQUIRE(st["reloads"] == 2);
  CHECK(st["task"]["goal"][0] == 2.0);
  CHECK(st["config_warnings"].size() == 1);  // the soft weight is back to its default
}

TEST_CASE("Telemetry: a restart appends under one header, and a full file rotates to .1") {
  const double max_bytes = 3500;  // a row is ~140 bytes: ~23 rows per file, so 35 rows rotate once
  Scripted s(json{{"telemetry", {{"csv", "telemetry.csv"}, {"max_bytes", max_bytes}}}}, "ps-mocap");
  const std::string csv = s.dir.path + "/telemetry.csv";
  int t = 0;
  auto drive = [&](Conn& link, int n) {
    for (int i = 0; i < n; ++i) {
      ++t;
      link.send("STATUS " + std::to_string(t) + " 1.1508 1.5571 0.0195 0 0\n");
      REQUIRE(is_cmd_for(link.line(30s), std::to_string(t)));
    }
  };
  drive(s.link, 5);
  s.nmpcd->signal(SIGTERM);
  REQUIRE(s.nmpcd->wait(10s) == std::optional<int>(0));
  CHECK(read_csv(csv).size() == 5);

  // As systemd would: the same config again. The rows of the first run stay.
  Process again({binary("nmpcd"), "--config", s.cfg}, s.dir.path + "/nmpcd2.log");
  Conn link = s.bridge.accept(10s);
  REQUIRE(link.ok());
  REQUIRE(link.line(5s) == std::optional<std::string>("HELLO nmpcd 1"));
  drive(link, 30);
  again.signal(SIGTERM);
  REQUIRE(again.wait(10s) == std::optional<int>(0));

  const std::string old_text = slurp(csv + ".1"), new_text = slurp(csv);
  REQUIRE(!old_text.empty());
  const std::string header = old_text.substr(0, old_text.find('\n'));
  CHECK(header.rfind("t,x,y,theta,", 0) == 0);
  CHECK(new_text.rfind(header + "\n", 0) == 0);  // the new file starts with the header too
  auto count = [&](const std::string& text) {  // header lines, and data rows
    int headers = 0, rows = 0;
    std::stringstream ss(text);
    for (std::string l; std::getline(ss, l);) (l == header ? headers : rows)++;
    return std::make_pair(headers, rows);
  };
  CHECK(count(old_text) == std::make_pair(1, static_cast<int>(read_csv(csv + ".1").size())));
  CHECK(count(new_text).first == 1);
  CHECK(read_csv(csv + ".1").size() + read_csv(csv).size() == 35);  // nothing lost at the restart or rotation
  CHECK(std::stod(read_csv(csv + ".1").front()[0]) == 1.0);          // the first run's rows, kept
  CHECK(old_text.size() <= max_bytes);
  CHECK(new_text.size() <= max_bytes);
}

// An upgrade that adds columns: the old file is moved aside whole, to a name
// that is not the rotation's, so its rotated rows in .1 stay too.
TEST_CASE("Telemetry: a file with another header is moved aside whole and the rotated .1 is kept") {
  Scripted s(json{{"telemetry", {{"csv", "telemetry.csv"}}}}, "ps-mocap");
  s.nmpcd->signal(SIGTERM);
  REQUIRE(s.nmpcd->wait(10s) == std::optional<int>(0));
  const std::string csv = s.dir.path + "/telemetry.csv";
  const std::string old_rows = "t,x,y\n1,2,3\n", rotated = "t,x,y\n0,1,2\n";
  for (const auto& [path, text] : {std::pair{csv, old_rows}, std::pair{csv + ".1", rotated}, std::pair{csv + ".old-header", old_rows}}) {
    std::ofstream out(path);
    out << text;
  }
  Process again({binary("nmpcd"), "--config", s.cfg}, s.dir.path + "/nmpcd2.log");
  Conn link = s.bridge.accept(10s);
  REQUIRE(link.ok());
  REQUIRE(link.line(5s) == std::optional<std::string>("HELLO nmpcd 1"));
  link.send("STATUS 1 1.1508 1.5571 0.0195 0 0\n");
  REQUIRE(is_cmd_for(link.line(30s), "1"));
  again.signal(SIGTERM);
  REQUIRE(again.wait(10s) == std::optional<int>(0));
  CHECK(slurp(csv + ".1") == rotated);                // the rotation's file, untouched
  CHECK(slurp(csv + ".old-header") == old_rows);      // an earlier upgrade's, untouched
  CHECK(slurp(csv + ".old-header.2") == old_rows);    // this one's, whole
  CHECK(slurp(csv).rfind("t,x,y,theta,", 0) == 0);    // the new file under the new header
  CHECK(read_csv(csv).size() == 1);
  CHECK(slurp(s.dir.path + "/nmpcd2.log").find("moved to " + csv + ".old-header.2") != std::string::npos);
}

TEST_CASE("nmpcd --version names the git revision it was built from") {
  TempDir dir;
  Process v({binary("nmpcd"), "--version"}, dir.path + "/v.log");
  REQUIRE(v.wait(10s) == std::optional<int>(0));
  const std::string out = slurp(dir.path + "/v.log");
  INFO(out);
  const std::string rev_file = dir.path + "/rev";
  const std::string cmd = "git -C '" + std::string(NMPC_SOURCE_DIR) + "' rev-parse --short=12 HEAD > '" + rev_file + "' 2>/dev/null";
  if (std::system(cmd.c_str()) != 0) {
    CHECK(out.find("git unknown") != std::string::npos);  // not a checkout: says so
    return;
  }
  std::string rev = slurp(rev_file);
  rev.erase(rev.find_last_not_of("\n") + 1);
  REQUIRE(rev.size() == 12);
  CHECK(out.find("(git ") != std::string::npos);
  CHECK(out.find(rev) != std::string::npos);  // the hash, whether or not a tag precedes it
}
