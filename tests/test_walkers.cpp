// Walkers (sim/crowd.hpp) and their config keys (sim.walkers, sim.tracker):
// the motion bounds, the seed, goals, triggers, aimed turns, the tracker's
// sightings. Fast: no solves.
#include <catch2/catch.hpp>

#include <cmath>

#include "config/config.hpp"
#include "sim/crowd.hpp"
#include "sim/crowd_scenes.hpp"

using namespace nmpc;

namespace {
config::Config text(const std::string& t) { return config::load_text(t, "test.json", "/base"); }
constexpr double kPi = 3.14159265358979323846;
}  // namespace

TEST_CASE("Walkers: turn at a bounded rate, accelerate at a bounded rate, the same from the same seed") {
  sim::WalkerSpec w;
  w.speed_mps = 0.5;
  w.turn_every_s = {2, 4};
  w.turn_deg = {45, 135};
  w.aimed = 0.5;
  auto run = [&](unsigned seed, std::vector<sim::WalkerState>& path) {
    sim::Crowd c({w}, seed);
    for (int k = 0; k < 30000; ++k) {  // 30 s at 1 ms, the robot standing at (3, 3)
      c.step(1e-3, 3.0, 3.0);
      path.push_back(c.state(0));
    }
    return c.turns();
  };
  std::vector<sim::WalkerState> a, b, other;
  const long turns = run(5, a);
  run(5, b);
  run(6, other);
  CHECK(turns >= 7);   // 30 s / at most 4 s
  CHECK(turns <= 15);  // 30 s / at least 2 s
  double max_rate = 0, max_accel = 0, max_speed = 0, max_turn = 0, differs = 0, same = 0;
  for (std::size_t k = 1; k < a.size(); ++k) {
    same = std::max(same, std::hypot(a[k].x - b[k].x, a[k].y - b[k].y));
    differs = std::max(differs, std::hypot(a[k].x - other[k].x, a[k].y - other[k].y));
    const double dh = std::remainder(a[k].heading - a[k - 1].heading, 2 * kPi) / 1e-3;
    max_rate = std::max(max_rate, std::fabs(dh));
    max_accel = std::max(max_accel, std::fabs(a[k].speed - a[k - 1].speed) / 1e-3);
    max_speed = std::max(max_speed, a[k].speed);
    max_turn = std::max(max_turn, std::fabs(dh) * a[k].speed);  // centripetal
  }
  CHECK(max_rate <= 3.0 + 1e-6);
  CHECK(max_rate > 2.9);  // it does turn at its bound
  CHECK(max_accel <= 1.5 + 1e-6);
  CHECK(max_turn <= 1.5 + 1e-6);
  CHECK(max_speed == Approx(0.5));
  CHECK(same == 0.0);     // the same seed, the same walk, bit for bit
  CHECK(differs > 0.5);  // another seed, another walk
}

TEST_CASE("Walkers: aimed turns head at the robot, a goal is reached and held, a trigger waits (hidden)") {
  SECTION("always aimed") {
    sim::WalkerSpec w;
    w.x = 0;
    w.y = 0;
    w.heading_rad = kPi;  // away from the robot
    w.speed_mps = 0.5;
    w.turn_every_s = {1, 1};
    w.aimed = 1.0;
    sim::Crowd c({w}, 1);
    c.advance_to(2.5, 5.0, 0.0);  // the robot at (5, 0): after its turns the walker heads at it
    const sim::WalkerState& s = c.state(0);
    CHECK(std::fabs(std::remainder(s.heading - std::atan2(-s.y, 5.0 - s.x), 2 * kPi)) < 0.05);
    CHECK(c.turns() == 2);
  }
  SECTION("goal, stop") {
    sim::WalkerSpec w;
    w.speed_mps = 1.0;
    w.has_goal = true;
    w.goal = {3, 4};
    sim::Crowd c({w}, 1);
    c.advance_to(10.0, 100, 100);
    CHECK(c.state(0).at_goal);
    CHECK(std::hypot(c.state(0).x - 3, c.state(0).y - 4) < 0.03);
    CHECK(c.state(0).speed == Approx(0.0).margin(1e-9));
  }
  SECTION("trigger and hidden") {
    sim::WalkerSpec w;
    w.x = 4;
    w.y = 2;
    w.heading_rad = -kPi / 2;
    w.speed_mps = 1.0;
    w.trigger_m = 2.5;
    w.hidden_until_start = true;
    sim::Crowd c({w}, 1);
    sim::TrackerSettings ts;
    sim::Tracker tr(ts);
    std::vector<Obstacle> seen;
    c.advance_to(1.0, 0.0, 0.0);  // robot 4.5 m away: stands, unseen
    tr.sense(c, 1.0, seen);
    CHECK(seen.empty());
    CHECK(c.state(0).y == 2.0);
    c.advance_to(2.0, 3.0, 0.0);  // robot 2.24 m away: sets off, from rest at 1.5 m/s^2
    CHECK(c.state(0).started);
    CHECK(c.state(0).speed == Approx(1.0));  // 1 s at 1.5 m/s^2 reaches 1 m/s
    tr.sense(c, 2.0, seen);
    CHECK(seen.size() == 1);
  }
}

TEST_CASE("Tracker: id, radius + robot radius, 1 cm noise, velocity from the last two sightings, stamped") {
  sim::WalkerSpec w;
  w.speed_mps = 0.8;
  w.heading_rad = 0;
  w.r = 0.3;
  sim::Crowd c({w, w}, 3);
  sim::TrackerSettings ts;  // defaults: 1 cm, robot 0.55 m, ids from 100
  sim::Tracker tr(ts);
  c.advance_to(1.0, 50, 50);  // at full speed (1.5 m/s^2 from rest: 0.53 s)
  std::vector<Obstacle> a, b;
  tr.sense(c, 1.0, a);
  c.advance_to(1.25, 50, 50);
  tr.sense(c, 1.25, b);
  REQUIRE(a.size() == 2);
  REQUIRE(b.size() == 2);
  CHECK(a[0].vx == 0.0);  // the first sighting has no velocity
  CHECK(b[0].id == 100);
  CHECK(b[1].id == 101);
  CHECK(b[0].r == Approx(0.85));
  CHECK(b[0].t == 1.25);
  CHECK(b[0].kind == ObstacleKind::Person);
  CHECK(sim::persons_json(b).find("\"kind\": \"person\"") != std::string::npos);
  CHECK(b[0].vx == Approx((b[0].x - a[0].x) / 0.25));
  CHECK(b[0].vx == Approx(0.8).margin(0.2));  // 1 cm noise over 0.25 s
  CHECK(std::fabs(b[0].x - c.state(0).x) < 0.05);
  CHECK(b[0].x != c.state(0).x);  // noisy
}

TEST_CASE("Config: sim.walkers and sim.tracker are read, every bad key is named") {
  const config::Config c = text(R"({"sim": {"walkers": [
      {"start": [1, 2], "speed": 0.5, "r": 0.25, "heading_deg": 90,
       "turn": {"every_s": [2, 4], "deg": [45, 135], "aimed": 0.5}, "turn_rate_radps": 3, "accel_mps2": 1.5},
      {"start": [0, 4], "speed": 0.7, "goal": [0, -4], "at_goal": "walk_on"},
      {"start": [4, 2], "speed": 1.0, "trigger_m": 2.5, "hidden_until_start": true}],
      "tracker": {"noise_m": 0.02, "robot_radius_m": 0.5}}})");
  REQUIRE(c.sim.walkers.size() == 3);
  CHECK(c.sim.walkers[0].start[1] == 2);
  CHECK(c.sim.walkers[0].turn_every_s[1] == 4);
  CHECK(c.sim.walkers[0].aimed == 0.5);
  CHECK(c.sim.walkers[1].has_goal);
  CHECK(c.sim.walkers[1].walk_on);
  CHECK(c.sim.walkers[2].hidden_until_start);
  CHECK(c.sim.tracker_noise_m == 0.02);
  CHECK(c.sim.robot_radius_m == 0.5);
  const auto specs = sim::walker_specs(c.sim.walkers);
  CHECK(specs[0].heading_rad == Approx(kPi / 2));

  using Catch::Contains;
  auto bad = [&](const std::string& walker, const std::string& key) {
    INFO(walker);
    CHECK_THROWS_WITH(text(R"({"sim": {"walkers": [)" + walker + "]}}"), Contains(key));
  };
  bad(R"({"speed": 0.5})", "sim.walkers[0].start: missing");
  bad(R"({"start": [0, 0]})", "sim.walkers[0].speed: missing");
  bad(R"({"start": [0, 0], "speed": -1})", "sim.walkers[0].speed");
  bad(R"({"start": [0, 0], "speed": 0.5, "spead": 1})", "sim.walkers[0].spead: unknown key");
  bad(R"({"start": [0, 0], "speed": 0.5, "r": 0})", "sim.walkers[0].r");
  bad(R"({"start": [0, 0], "speed": 0.5, "turn": {"deg": [1, 2]}})", "sim.walkers[0].turn.every_s: missing");
  bad(R"({"start": [0, 0], "speed": 0.5, "turn": {"every_s": [4, 2]}})", "sim.walkers[0].turn.every_s");
  bad(R"({"start": [0, 0], "speed": 0.5, "turn": {"every_s": [0, 2]}})", "sim.walkers[0].turn.every_s");
  bad(R"({"start": [0, 0], "speed": 0.5, "turn": {"every_s": [1, 2], "deg": [10, 200]}})", "sim.walkers[0].turn.deg");
  bad(R"({"start": [0, 0], "speed": 0.5, "turn": {"every_s": [1, 2], "aimed": 2}})", "sim.walkers[0].turn.aimed");
  bad(R"({"start": [0, 0], "speed": 0.5, "turn": {"every_s": [1, 2], "often": 2}})", "sim.walkers[0].turn.often: unknown key");
  bad(R"({"start": [0, 0], "speed": 0.5, "turn_rate_radps": 0})", "sim.walkers[0].turn_rate_radps");
  bad(R"({"start": [0, 0], "speed": 0.5, "accel_mps2": -1})", "sim.walkers[0].accel_mps2");
  bad(R"({"start": [0, 0], "speed": 0.5, "goal": [1]})", "sim.walkers[0].goal");
  bad(R"({"start": [0, 0], "speed": 0.5, "at_goal": "stop"})", "sim.walkers[0].at_goal");
  bad(R"({"start": [0, 0], "speed": 0.5, "goal": [1, 1], "at_goal": "run"})", "sim.walkers[0].at_goal");
  bad(R"({"start": [0, 0], "speed": 0.5, "trigger_m": 0})", "sim.walkers[0].trigger_m");
  bad(R"({"start": [0, 0], "speed": 0.5, "hidden_until_start": true})", "sim.walkers[0].hidden_until_start");
  bad(R"({"start": [0, 0], "speed": 0.5, "heading_deg": "north"})", "sim.walkers[0].heading_deg");
  CHECK_THROWS_WITH(text(R"({"sim": {"walkers": {}}})"), Contains("sim.walkers"));
  CHECK_THROWS_WITH(text(R"({"sim": {"tracker": {"noise_m": -0.1}}})"), Contains("sim.tracker.noise_m"));
  CHECK_THROWS_WITH(text(R"({"sim": {"tracker": {"noise": 0.1}}})"), Contains("sim.tracker.noise: unknown key"));
}

TEST_CASE("Crowd scenes: every scene is generated from its seed, an unknown one is refused") {
  for (const std::string& name : sim::crowd_scene_names()) {
    INFO(name);
    const sim::CrowdScene a = sim::make_crowd_scene(name, 4), b = sim::make_crowd_scene(name, 4),
                          other = sim::make_crowd_scene(name, 5);
    REQUIRE(!a.walkers.empty());
    CHECK(a.walkers.size() == b.walkers.size());
    CHECK(a.walkers[0].x == b.walkers[0].x);
    CHECK((a.walkers[0].x != other.walkers[0].x || a.walkers[0].y != other.walkers[0].y ||
           a.walkers[0].speed_mps != other.walkers[0].speed_mps));
  }
  CHECK(sim::make_crowd_scene("circle", 1).walkers.size() == 5);
  CHECK_THROWS_WITH(sim::make_crowd_scene("mall", 1), Catch::Contains("mall"));
}
