// A path task set over the control API of the real nmpcd, driven by a
// scripted bridge over loopback TCP (lockstep): refused with the key when
// invalid, followed when valid, its progress reported by the state request,
// and restored with its per-point speeds after a crash and restart.
#include <catch2/catch.hpp>

#include <signal.h>

#include <cmath>
#include <cstdio>

#include "solver/path.hpp"
#include "tests/integration/scripted.hpp"

using namespace nmpc;
using namespace nmpc::it;
using namespace std::chrono_literals;

TEST_CASE("Control API: a reverse path on a robot that cannot reverse is refused with the keys and nmpcd keeps serving") {
  Scripted s(json{{"limits", {{"v_mps", {0.0, 0.6}}}}});
  Conn api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  const json r = ask(api, R"({"cmd": "set_task", "task": {"type": "path", "points": [[0, 0], [5, 0]], "reverse": true}})");
  CHECK(r["ok"] == false);
  CHECK(r["error"].get<std::string>().find("task.reverse: true needs limits.v_mps[0] < 0") != std::string::npos);
  s.link.send("STATUS 1 1.15 1.55 0.02 0 0\n");  // the old task is served
  CHECK(is_cmd_for(s.link.line(10s), "1"));
  CHECK(s.nmpcd->running());
}

TEST_CASE("Control API: set_task path is validated, followed to its end, and its progress reported") {
  Scripted s;  // ps-mocap's config (lockstep)
  Conn api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  CHECK(ask(api, R"({"cmd": "set_task", "task": {"type": "path", "points": [[0, 0], [1, 0], [1, 0]]}})")["error"]
            .get<std::string>()
            .find("task.points[2] repeats points[1]") != std::string::npos);
  CHECK(ask(api, R"({"cmd": "set_task", "task": {"type": "path", "points": [[0, 0]]}})")["error"]
            .get<std::string>()
            .find("task.points") != std::string::npos);
  // An L-shaped route from beside the robot, rounded at its corner, with a tolerance at its end.
  const char* task =
      R"({"type": "path", "points": [[0, 0], [0.5, 0], [1, 0], [1.35, 0.15], [1.5, 0.5], [1.5, 1], [1.5, 1.5]],)"
      R"( "speed": 0.25, "tolerance": [0.005, 0.01]})";
  REQUIRE(ask(api, std::string(R"({"cmd": "set_task", "task": )") + task + "}")["ok"] == true);
  const Path path({{0, 0}, {0.5, 0}, {1, 0}, {1.35, 0.15}, {1.5, 0.5}, {1.5, 1}, {1.5, 1.5}}, false);
  sim::Plant plant({}, 0.3, -0.05, 0.0);  // beside the route, 0.3 m along it
  const double dt = 0.25;
  double worst = 0.0, first_progress = -1.0;
  for (int k = 0; k < 160; ++k) {  // 40 s: the route is ~2.7 m at 0.25 m/s
    drive_tick(s.link, plant, k * dt, 30s, dt, "%.2f");
    if (k == 0) {
      const json st = api_state(api);
      REQUIRE(st.contains("path"));
      first_progress = st["path"]["progress_s"].get<double>();
    }
    if (k > 12) worst = std::max(worst, path.distance(plant.truth().x, plant.truth().y));
  }
  const sim::PlantState f = plant.truth();
  const Path::Pose end = path.pose(path.length());
  const json st = api_state(api);
  INFO("first progress " << first_progress << ", worst contouring " << worst << ", final " << f.x << ", " << f.y);
  CHECK(std::fabs(first_progress - 0.3) < 0.03);  // joined at the nearest point, not the first
  CHECK(worst < 0.03);
  CHECK(std::hypot(f.x - end.x, f.y - end.y) <= 0.005);
  CHECK(st["task"]["type"] == "path");
  CHECK(st["path"]["progress_fraction"].get<double>() > 0.99);
  CHECK(st["status"] == "holding");
}

// A path task with per-point speeds, set over the control API, survives kill
// -9 and a restart of nmpcd (the state file): the restored task reports its
// speeds, and the robot drives them: a 3 m straight route at 0.25 m/s for its
// first 1.5 m, then 0.1 m/s. Its `speed` is 0.25, so a restored task that lost
// its speeds would drive the slow stretch at 0.25.
TEST_CASE("Control API: a path task with per-point speeds survives a restart and drives at its speeds") {
  Scripted s(json{{"state_file", "state.json"}});
  Conn api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  json points = json::array(), speeds = json::array();
  for (int i = 0; i <= 12; ++i) {
    points.push_back({0.25 * i, 0.0});
    speeds.push_back(i <= 6 ? 0.25 : 0.1);
  }
  const json task = {{"type", "path"}, {"points", points},         {"speeds", speeds},
                     {"speed", 0.25},  {"tolerance", {0.005, 0.01}}};
  REQUIRE(ask(api, json{{"cmd", "set_task"}, {"task", task}}.dump())["ok"] == true);

  // kill -9, and the same config again.
  s.crash_and_restart();
  api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  const json restored = api_state(api)["task"];
  CHECK(restored["type"] == "path");
  CHECK(restored["speeds"] == speeds);

  sim::Plant plant({}, 0.0, 0.0, 0.0);  // at the route's start
  const double dt = 0.25;
  double fast = 0.0, slow = 0.0;
  int nf = 0, ns = 0;
  for (int k = 0; k < 160; ++k) {  // 40 s: 1.5 m at 0.25 m/s, 1.5 m at 0.1 m/s, the stop at the end
    const double x = plant.truth().x;
    const protocol::Cmd c = drive_tick(s.link, plant, k * dt, 30s, dt, "%.2f");
    if (x > 0.5 && x < 1.1) fast += c.v, ++nf;
    if (x > 1.9 && x < 2.6) slow += c.v, ++ns;
  }
  REQUIRE(nf > 0);
  REQUIRE(ns > 0);
  const sim::PlantState f = plant.truth();
  std::printf("{\"case\": \"per-point speeds after a restart\", \"fast_mean_v\": %.3f, \"slow_mean_v\": %.3f, "
              "\"final_mm\": %.2f}\n",
              fast / nf, slow / ns, 1e3 * std::hypot(f.x - 3.0, f.y));
  INFO("mean v " << fast / nf << " on the 0.25 m/s stretch, " << slow / ns << " on the 0.1 m/s one; final " << f.x
                 << ", " << f.y);
  CHECK(fast / nf == Approx(0.25).margin(0.03));
  CHECK(slow / ns == Approx(0.1).margin(0.015));
  CHECK(std::hypot(f.x - 3.0, f.y) <= 0.005);
  CHECK(slurp(s.dir.path + "/nmpcd-2.log").find("task restored") != std::string::npos);
}
