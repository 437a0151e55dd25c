// The crowd scenes in closed loop (lockstep, the real controller from the
// shipped template, real Ipopt solves): a few seeds of two scenes of
// docs/crowd.md on the perfect and the lagged plant. Asserted, per run: no
// contact with a walker while the robot moves (> 0.05 m/s), and the goal is
// reached within the scene's time limit. build/bench/nmpc-crowd runs the
// same over 50 seeds and every scene.
//
// [!mayfail]: today's controller fails it (docs/crowd.md's "before" table;
// issue 30's passive-safety work is to make it pass).
#include <catch2/catch.hpp>

#include <string>

#include "config/config.hpp"
#include "sim/crowd_scenes.hpp"

using namespace nmpc;

TEST_CASE("Crowd: no contact while the robot moves, and the goal is reached (turning walker, circle crossing)",
          "[crowd][!mayfail]") {
  const config::Config templ = config::load_file(std::string(NMPC_SOURCE_DIR) + "/config/seekur-jr.json");
  for (const char* scene : {"walker", "circle"})
    for (const char* plant : {"perfect", "lagged"})
      for (unsigned seed = 1; seed <= 3; ++seed) {
        const sim::CrowdResult r = sim::run_crowd(templ, sim::make_crowd_scene(scene, seed), plant, seed);
        INFO(scene << ", " << plant << " plant, seed " << seed << ": " << r.contacts << " contacts, deepest "
                   << r.deepest_m << " m, max speed in contact " << r.max_contact_speed << " m/s, goal "
                   << (r.reached ? "at " + std::to_string(r.time_to_goal_s) + " s" : std::string("not reached")));
        CHECK(r.moving_entries == 0);
        CHECK(r.moving_contact_s == 0.0);
        CHECK(r.reached);
      }
}
