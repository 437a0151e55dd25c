// A path task set over the control API of the real nmpcd, driven by a
// scripted bridge over loopback TCP (lockstep): refused with the key when
// invalid, followed when valid, its progress reported by the state request.
#include <catch2/catch.hpp>

#include <cmath>

#include "solver/path.hpp"
#include "tests/integration/scripted.hpp"

using namespace nmpc;
using namespace nmpc::it;
using namespace std::chrono_literals;

TEST_CASE("Control API: a reverse path on a robot that cannot reverse is refused with the keys and nmpcd keeps serving") {
  Scripted s(json{{"limits", {{"v_mps", {0.0, 0.6}}}}});
  Conn api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  api.send(R"({"cmd": "set_task", "task": {"type": "path", "points": [[0, 0], [5, 0]], "reverse": true}})" "\n");
  const json r = json::parse(api.line(5s).value_or("{}"));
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
  auto request = [&](const std::string& r) {
    api.send(r + "\n");
    const auto l = api.line(5s);
    REQUIRE(l);
    return json::parse(*l);
  };
  CHECK(request(R"({"cmd": "set_task", "task": {"type": "path", "points": [[0, 0], [1, 0], [1, 0]]}})")["error"]
            .get<std::string>()
            .find("task.points[2] repeats points[1]") != std::string::npos);
  CHECK(request(R"({"cmd": "set_task", "task": {"type": "path", "points": [[0, 0]]}})")["error"]
            .get<std::string>()
            .find("task.points") != std::string::npos);
  // An L-shaped route from beside the robot, rounded at its corner, with a tolerance at its end.
  const char* task =
      R"({"type": "path", "points": [[0, 0], [0.5, 0], [1, 0], [1.35, 0.15], [1.5, 0.5], [1.5, 1], [1.5, 1.5]],)"
      R"( "speed": 0.25, "tolerance": [0.005, 0.01]})";
  REQUIRE(request(std::string(R"({"cmd": "set_task", "task": )") + task + "}")["ok"] == true);
  const Path path({{0, 0}, {0.5, 0}, {1, 0}, {1.35, 0.15}, {1.5, 0.5}, {1.5, 1}, {1.5, 1.5}}, false);
  sim::Plant plant({}, 0.3, -0.05, 0.0);  // beside the route, 0.3 m along it
  const double dt = 0.25;
  double worst = 0.0, first_progress = -1.0;
  for (int k = 0; k < 160; ++k) {  // 40 s: the route is ~2.7 m at 0.25 m/s
    drive_tick(s.link, plant, k * dt, 30s, dt, "%.2f");
    if (k == 0) {
      const json st = request(R"({"cmd": "state"})");
      REQUIRE(st.contains("path"));
      first_progress = st["path"]["progress_s"].get<double>();
    }
    if (k > 12) worst = std::max(worst, path.distance(plant.truth().x, plant.truth().y));
  }
  const sim::PlantState f = plant.truth();
  const Path::Pose end = path.pose(path.length());
  const json st = request(R"({"cmd": "state"})");
  INFO("first progress " << first_progress << ", worst contouring " << worst << ", final " << f.x << ", " << f.y);
  CHECK(std::fabs(first_progress - 0.3) < 0.03);  // joined at the nearest point, not the first
  CHECK(worst < 0.03);
  CHECK(std::hypot(f.x - end.x, f.y - end.y) <= 0.005);
  CHECK(st["task"]["type"] == "path");
  CHECK(st["path"]["progress_fraction"].get<double>() > 0.99);
  CHECK(st["status"] == "holding");
}
