// The crowd scenes in closed loop (lockstep, the real controller from the
// shipped template, real Ipopt solves, every command through the one check
// as nmpcd sends it): a few seeds of two scenes of docs/crowd.md on the
// perfect and the lagged plant. Asserted, per run: no contact with a walker
// begun while the robot moved (> 0.05 m/s), no driving towards a walker's
// centre from inside its disc (driving out is allowed: the way out), and the
// goal reached within the scene's time limit. build/bench/nmpc-crowd runs the
// same over 50 seeds and every scene.
//
// The first case is a test; the second is [!mayfail]: today's controller
// does not reach the goal in every run (docs/crowd.md).
#include <catch2/catch.hpp>

#include <string>

#include "config/config.hpp"
#include "sim/crowd_scenes.hpp"

using namespace nmpc;

namespace {
template <class F>
void for_each_run(F&& f, const sim::CrowdSilence* silence = nullptr) {
  const config::Config templ = config::load_file(std::string(NMPC_SOURCE_DIR) + "/config/seekur-jr.json");
  for (const char* scene : {"walker", "circle"})
    for (const char* plant : {"perfect", "lagged"})
      for (unsigned seed = 1; seed <= 3; ++seed) {
        const sim::CrowdResult r =
            sim::run_crowd(templ, sim::make_crowd_scene(scene, seed), plant, seed, true, true, nullptr, silence);
        INFO(scene << ", " << plant << " plant, seed " << seed << ": " << r.contacts << " contacts, deepest "
                   << r.deepest_m << " m, max speed in contact " << r.max_contact_speed << " m/s, goal "
                   << (r.reached ? "at " + std::to_string(r.time_to_goal_s) + " s" : std::string("not reached")));
        f(r);
      }
}
}  // namespace

// Fails on the build before the passive-safety check (docs/crowd.md: 16 and 43 of 50 walker runs
// had a contact begun at speed).
TEST_CASE("Crowd: passive safety, no contact begun while the robot moves (turning walker, circle crossing)", "[crowd]") {
  for_each_run([](const sim::CrowdResult& r) {
    CHECK(r.moving_entries == 0);  // a contact begins only with the robot at rest
  });
}

// nmpcd falls silent at the first tick the robot moves with a walker within
// 1.5 m of contact; the bridge holds the last command 0.75 s (its hold_s) and
// then sends zero. The last command was checked as the plan's first three
// intervals and the stop; the brake goes out as zero (docs/safety.md, "nmpcd
// falling silent"). 50 seeds of every scene: docs/crowd.md.
TEST_CASE("Crowd: nmpcd falling silent near a walker, the bridge holding its last command: no contact begun while moving",
          "[crowd]") {
  sim::CrowdSilence silence;
  silence.hold_s = 0.75;
  int silenced = 0;
  for_each_run([&](const sim::CrowdResult& r) {
    silenced += r.silenced_at_s >= 0.0;
    CHECK(r.moving_entries == 0);
  }, &silence);
  CHECK(silenced >= 6);  // not vacuous: most runs come near a walker while moving
}

// Not yet (issue 30): the robot on the lagged drive stands or crawls among people, and walkers
// aimed at it walk into it where it stands.
TEST_CASE("Crowd: never deeper, and the goal is reached (turning walker, circle crossing)", "[crowd][!mayfail]") {
  for_each_run([](const sim::CrowdResult& r) {
    CHECK(r.closing_s == 0.0);  // never deeper: inside a disc the robot does not drive at its centre
    CHECK(r.reached);
  });
}

// Plans that know the brake (clearance.brake_aware, docs/controller.md): the
// robot passes a person standing beside its route (1.65 m and 3.15 m beyond
// contact) on the lagged drive (0.2 s dead time, 0.3 m/s^2), with the
// template's settings. Without the rows the plan keeps 0.6 m/s past the
// person, the check (which needs the stop at 0.3 m/s^2, 2 s and 0.6 m from
// that speed, clear of the person's reach) refuses it, and the robot brakes
// and stands; with them the plan slows down by itself there and passes.
// Measured, with and without (when written: 0 / 151 refused ticks and
// 26.5 s / not reached for 2.5 m; 0 / 83 and 20.2 / 30.5 s for 4 m): the rows
// at least halve the refused ticks, and the robot reaches the goal, no later.
// (Closer than ~1 m beyond contact the rule itself lets a robot on this drive
// move only in short stops: docs/crowd.md.)
TEST_CASE("Crowd: with brake-aware rows the plan passes the check beside a standing person (lagged drive)", "[crowd]") {
  const config::Config on = config::load_file(std::string(NMPC_SOURCE_DIR) + "/config/seekur-jr.json");
  REQUIRE(on.brake_aware);
  config::Config off = on;
  off.brake_aware = false;
  for (double y : {2.5, 4.0}) {
    sim::CrowdScene scene;
    scene.name = "pass";
    scene.goal = {8, 0, 0};
    sim::WalkerSpec w;
    w.x = 4.0, w.y = y, w.speed_mps = 0.0, w.r = 0.3;  // stands; contact at 0.85 m
    scene.walkers.push_back(w);
    scene.time_limit_s = 40;
    const sim::CrowdResult a = sim::run_crowd(on, scene, "lagged", 1);
    const sim::CrowdResult b = sim::run_crowd(off, scene, "lagged", 1);
    INFO("person " << y << " m off the route; brake-aware: " << a.refused_ticks << " refused of " << a.ticks
                   << " ticks, goal " << (a.reached ? std::to_string(a.time_to_goal_s) + " s" : std::string("not reached"))
                   << "; without: " << b.refused_ticks << " refused of " << b.ticks << ", goal "
                   << (b.reached ? std::to_string(b.time_to_goal_s) + " s" : std::string("not reached")));
    CHECK(b.refused_ticks > 0);  // not vacuous: without the rows the check refuses plans here
    CHECK(2 * a.refused_ticks <= b.refused_ticks);
    CHECK(a.contacts == 0);
    CHECK(a.reached);
    CHECK((!b.reached || a.time_to_goal_s <= b.time_to_goal_s));
  }
}
