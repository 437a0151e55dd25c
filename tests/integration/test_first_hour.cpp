// What a new user hits in the first hour beside a robot, and the reload races
// of issue 31: the real nmpcd against a scripted bridge over loopback TCP.
#include <catch2/catch.hpp>

#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <string>
#include <thread>

#include "protocol/robot_link.hpp"
#include "tests/integration/scripted.hpp"

using namespace nmpc;
using namespace nmpc::it;
using namespace std::chrono_literals;

namespace {

std::size_t count(const std::string& text, const std::string& what) {
  std::size_t n = 0;
  for (std::size_t at = text.find(what); at != std::string::npos; at = text.find(what, at + what.size())) ++n;
  return n;
}

// Polls until pred holds (at most 10 s).
template <class Pred>
bool eventually(Pred pred) {
  for (int i = 0; i < 400; ++i) {
    if (pred()) return true;
    std::this_thread::sleep_for(25ms);
  }
  return pred();
}

}  // namespace

TEST_CASE("Goal inside an obstacle: one warning per change of verdict, not one per set_obstacles") {
  // ps-mocap: a point goal at (1, 3); a sensor streams the obstacle over it, with jitter.
  Scripted s(json::object(), "ps-mocap");
  Conn api = Conn::connect(s.control_port, 5s);
  REQUIRE(api.ok());
  const json st0 = api_state(api);
  const double gx = st0["task"]["goal"][0], gy = st0["task"]["goal"][1];
  auto set = [&](double x, double y, int id) {
    json o = {{"x", x}, {"y", y}, {"r", 0.5}};
    if (id >= 0) o["id"] = id;
    const json reply = ask(api, json({{"cmd", "set_obstacles"}, {"obstacles", {o}}}).dump());
    REQUIRE(reply["ok"] == true);
  };
  const std::string warning = "lies inside the obstacle";
  for (int k = 0; k < 10; ++k) set(gx + 0.01 * (k % 3), gy - 0.01 * (k % 2), -1);  // ten ticks of one obstacle
  CHECK(count(s.log(), warning) == 1);
  for (int k = 0; k < 5; ++k) set(gx + 3.0, gy, -1);  // moved away: the goal is clear
  CHECK(count(s.log(), "is no longer inside an obstacle") == 1);
  CHECK(count(s.log(), warning) == 1);
  for (int k = 0; k < 5; ++k) set(gx, gy + 0.01 * k, 7);  // another obstacle (a track) over the goal
  for (int k = 0; k < 5; ++k) set(gx, gy + 0.01 * k, 8);  // and another track
  CHECK(count(s.log(), warning) == 3);
  CHECK(count(s.log(), "(id 7)") == 1);
  CHECK(count(s.log(), "(id 8)") == 1);
}
