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
void for_each_run(F&& f) {
  const config::Config templ = config::load_file(std::string(NMPC_SOURCE_DIR) + "/config/seekur-jr.json");
  for (const char* scene : {"walker", "circle"})
    for (const char* plant : {"perfect", "lagged"})
      for (unsigned seed = 1; seed <= 3; ++seed) {
        const sim::CrowdResult r = sim::run_crowd(templ, sim::make_crowd_scene(scene, seed), plant, seed);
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

// Not yet (issue 30): the robot on the lagged drive stands or crawls among people, and walkers
// aimed at it walk into it where it stands.
TEST_CASE("Crowd: never deeper, and the goal is reached (turning walker, circle crossing)", "[crowd][!mayfail]") {
  for_each_run([](const sim::CrowdResult& r) {
    CHECK(r.closing_s == 0.0);  // never deeper: inside a disc the robot does not drive at its centre
    CHECK(r.reached);
  });
}
