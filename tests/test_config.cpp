// Config loading: every shipped scenario loads; bad input names file, key, value.
#include <catch2/catch.hpp>

#include "config/config.hpp"
#include "config/control_request.hpp"
#include "app/setup.hpp"

using namespace nmpc;
using config::ConfigError;

namespace {
const std::string kDir = std::string(NMPC_SOURCE_DIR) + "/config/scenarios/";
config::Config text(const std::string& t) { return config::load_text(t, "test.json", "/base"); }
}  // namespace

TEST_CASE("Every thesis scenario file loads and builds a controller") {
  for (const char* id : {"ps-map", "ps-mocap", "ps-dgps", "ps-obst", "tt-map", "tt-mocap", "tt-dgps", "tt-obst"}) {
    INFO(id);
    const config::Config c = config::load_file(kDir + id + ".json");
    CHECK(c.file == kDir + id + ".json");
    CHECK_NOTHROW(make_controller(c));
  }
  CHECK_NOTHROW(make_controller(config::load_file(std::string(NMPC_SOURCE_DIR) + "/config/seekur-jr.json")));
  const config::Config c = config::load_file(kDir + "ps-obst.json");
  CHECK(c.steps == 20);
  CHECK(c.dt_s == 0.25);
  CHECK(c.obstacles.size() == 3);
  CHECK(c.robot.status_timeout_s == Approx(0.75));  // default 3 dt
  CHECK(c.robot.reply_deadline_s == Approx(0.2));   // default 0.8 dt
  CHECK(c.robot.clock == "lockstep");               // the scenarios are simulations
  CHECK(c.fallback_intervals == 2);
  CHECK(config::load_file(std::string(NMPC_SOURCE_DIR) + "/config/seekur-jr.json").robot.clock == "realtime");
  CHECK(c.sim.start[0] == Approx(0.9782));
}

TEST_CASE("Config errors name the file, the key path, the value and what is allowed") {
  CHECK_THROWS_WITH(text(R"({"horizon": {"dt_s": 0.25, "stepz": 3}})"),
                    Catch::Contains("test.json") && Catch::Contains("horizon.stepz") &&
                        Catch::Contains("unknown key") && Catch::Contains("steps"));
  CHECK_THROWS_WITH(text(R"({"horizon": {"steps": "twenty"}})"),
                    Catch::Contains("horizon.steps") && Catch::Contains("\"twenty\"") &&
                        Catch::Contains("an integer in [1, 1000]"));
  CHECK_THROWS_WITH(text(R"({"limits": {"v_mps": [0.2, 0.6]}})"),
                    Catch::Contains("limits.v_mps") && Catch::Contains("lo <= 0 <= hi"));
  CHECK_THROWS_WITH(text(R"({"obstacles": [{"x": 1, "y": 2, "r": -1}]})"),
                    Catch::Contains("obstacles[0].r") && Catch::Contains("-1"));
  CHECK_THROWS_WITH(text(R"({"task": {"type": "spiral"}})"),
                    Catch::Contains("task.type") && Catch::Contains("point | circle | trajectory"));
  CHECK_THROWS_WITH(text(R"({"task": {"type": "point"}})"), Catch::Contains("task.goal: missing"));
  CHECK_THROWS_WITH(text(R"({"robot": {"port": 70000}})"), Catch::Contains("robot.port"));
  CHECK_THROWS_WITH(text(R"({"control": {"host": "localhost"}})"), Catch::Contains("control.host") && Catch::Contains("numeric"));
  CHECK_NOTHROW(text(R"({"control": {"host": "::1"}})"));
  CHECK_THROWS_WITH(text("{\"weights\": {\"R\": [0, 1]}}"), Catch::Contains("weights.R"));
  CHECK_THROWS_WITH(text("{ not json"), Catch::Contains("test.json: not valid JSON"));
  // Found by fuzz_config: a number too large for a double is an out_of_range, not a parse_error.
  CHECK_THROWS_AS(text("8000000000000044168516685e321046"), ConfigError);
  CHECK_THROWS_WITH(text(R"({"solver": {"ipopt": {"mu_init": [1]}}})"), Catch::Contains("solver.ipopt.mu_init"));
  CHECK_THROWS_WITH(text(R"({"solver": {"linear_solver": "ma27"}})"),
                    Catch::Contains("solver.linear_solver") && Catch::Contains("mumps | nmpc"));
  CHECK_THROWS_WITH(config::load_file("/nonexistent/x.json"), Catch::Contains("/nonexistent/x.json: cannot open"));
}

TEST_CASE("Timing keys that cannot run together are refused, naming both keys") {
  // dt 0.25: deadline 0.2, budget 0.1, status timeout 0.75 by default.
  CHECK_NOTHROW(text(R"({"horizon": {"dt_s": 0.25}})"));
  CHECK_THROWS_WITH(text(R"({"solver": {"budget_s": 5}})"),
                    Catch::Contains("solver.budget_s (5)") && Catch::Contains("robot.reply_deadline_s (0.2)"));
  CHECK_THROWS_WITH(text(R"({"robot": {"reply_deadline_s": 0.25}})"),
                    Catch::Contains("robot.reply_deadline_s (0.25)") && Catch::Contains("horizon.dt_s (0.25)"));
  CHECK_THROWS_WITH(text(R"({"robot": {"status_timeout_s": 0.2}})"),
                    Catch::Contains("robot.status_timeout_s (0.2)") && Catch::Contains("horizon.dt_s"));
  CHECK_THROWS_WITH(text(R"({"solver": {"budget_s": 0.15, "first_budget_s": 0.1}})"),
                    Catch::Contains("solver.first_budget_s (0.1)") && Catch::Contains("solver.budget_s (0.15)"));
  // A shorter period with the default budget: the budget must shrink with it.
  CHECK_THROWS_WITH(text(R"({"horizon": {"dt_s": 0.1}})"), Catch::Contains("solver.budget_s (0.1)"));
  CHECK_NOTHROW(text(R"({"horizon": {"dt_s": 0.1}, "solver": {"budget_s": 0.05}})"));
  CHECK_THROWS_WITH(text(R"({"robot": {"clock": "sundial"}})"), Catch::Contains("robot.clock") && Catch::Contains("realtime | lockstep"));
  CHECK_THROWS_WITH(text(R"({"solver": {"fallback_intervals": -1}})"), Catch::Contains("solver.fallback_intervals"));
  CHECK_THROWS_WITH(text(R"({"solver": {"obstacles_capacity": -1}})"), Catch::Contains("solver.obstacles_capacity"));
  CHECK_THROWS_WITH(text(R"({"solver": {"prune_obstacles": 1}})"), Catch::Contains("solver.prune_obstacles"));
  const config::Config slots = text(R"({"solver": {"obstacles_capacity": 12, "prune_obstacles": false}})");
  CHECK(mpc_settings(slots).obstacle_capacity == 12);
  CHECK_FALSE(mpc_settings(slots).prune_obstacles);
}

TEST_CASE("Goal tolerance and obstacle margin keys reach the controller, bad values are named") {
  const config::Config c = text(R"({"task": {"type": "point", "goal": [1, 2, 0], "tolerance": [0.01, 0.02]},
                                     "obstacles": [{"x": 5, "y": 5, "r": 0.5}],
                                     "clearance": {"margin_m": 0.03, "soft_weight": 1e6}})");
  const GoalTolerance tol = make_reference(c.task)->tolerance();
  CHECK(tol.xy_m == 0.01);
  CHECK(tol.theta_rad == 0.02);
  const MpcSettings s = mpc_settings(c);
  CHECK(s.ocp.obstacle_margin_m == 0.03);
  CHECK(s.ocp.soft_obstacle_weight == 1e6);
  CHECK(obstacle_node_radius(0.5, make_controller(c)->settings().ocp) > 0.53);  // margin in the plan
  // Defaults: no tolerance (keep regulating, as the thesis), soft rows, no margin.
  const config::Config d = text(R"({"task": {"type": "point", "goal": [1, 2, 0]}})");
  CHECK(!make_reference(d.task)->tolerance().active());
  CHECK(mpc_settings(d).ocp.soft_obstacle_weight > 0.0);
  CHECK(mpc_settings(d).ocp.obstacle_margin_m == 0.0);
  CHECK_THROWS_WITH(text(R"({"task": {"type": "point", "goal": [1, 2, 0], "tolerance": [0.01, 0]}})"),
                    Catch::Contains("task.tolerance") && Catch::Contains("both > 0"));
  CHECK_THROWS_WITH(text(R"({"task": {"type": "point", "goal": [1, 2, 0], "tolerance": [-1, 0.1]}})"),
                    Catch::Contains("task.tolerance"));
  CHECK_THROWS_WITH(text(R"({"task": {"type": "circle", "center": [0, 0], "tolerance": [0.01, 0.02]}})"),
                    Catch::Contains("tolerance"));
  CHECK_THROWS_WITH(text(R"({"clearance": {"margin_m": -0.1}})"), Catch::Contains("clearance.margin_m"));
  CHECK_THROWS_WITH(text(R"({"clearance": {"soft_weight": "big"}})"), Catch::Contains("clearance.soft_weight"));
  // The reach: off by default, the key reaches the plan's radii, bad values named.
  CHECK(mpc_settings(d).ocp.reach_cap_m == 0.0);
  CHECK(mpc_settings(text(R"({"clearance": {"reach_cap_m": 0.8}})")).ocp.reach_cap_m == 0.8);
  CHECK_THROWS_WITH(text(R"({"clearance": {"reach_cap_m": -0.1}})"), Catch::Contains("clearance.reach_cap_m"));
  CHECK_THROWS_WITH(text(R"({"clearance": {"reach_cap_m": 11}})"), Catch::Contains("clearance.reach_cap_m"));
  // Plans that know the brake: on by default and in the template (the safe side), off by the key, bad values named.
  CHECK(mpc_settings(d).ocp.brake_aware);
  CHECK(mpc_settings(config::load_file(std::string(NMPC_SOURCE_DIR) + "/config/seekur-jr.json")).ocp.brake_aware);
  CHECK_FALSE(mpc_settings(text(R"({"clearance": {"brake_aware": false}})")).ocp.brake_aware);
  CHECK_THROWS_WITH(text(R"({"clearance": {"brake_aware": 1}})"), Catch::Contains("clearance.brake_aware"));
  CHECK_THROWS_WITH(text(R"({"clearance": {"brake_aware": "yes"}})"), Catch::Contains("clearance.brake_aware"));
}

TEST_CASE("Relative paths resolve against the config file's folder") {
  const config::Config c = text(R"({"task": {"type": "trajectory", "file": "ref.csv"}, "telemetry": {"csv": "run.csv"}})");
  CHECK(c.task.file == "/base/ref.csv");
  CHECK(c.telemetry_csv == "/base/run.csv");
}

TEST_CASE("Ipopt options from the config reach the solver and are checked there") {
  config::Config c = config::load_file(kDir + "ps-mocap.json");
  c.ipopt = {{"bogus_option", 3}};
  CHECK_THROWS_WITH(make_controller(c), Catch::Contains("bogus_option"));
  c.ipopt.clear();
  CHECK(check_one_solve(c).empty());
  c.linear_solver = "nmpc";  // nmpcd's LDL' under Ipopt's ma27
  CHECK(check_one_solve(c).empty());
  c.linear_solver = "mumps";
  // A linear solver this Ipopt does not have: the controller builds, every
  // solve fails; the one test solve of --check-config says so.
  c.ipopt = {{"linear_solver", std::string("ma57")}};
  CHECK_NOTHROW(make_controller(c));
  CHECK_THAT(check_one_solve(c), Catch::Contains("one test solve failed") && Catch::Contains("linear_solver"));
}

TEST_CASE("A bridge section is the robot bridge's: nmpcd accepts it and ignores its contents") {
  const config::Config plain = text(R"({"horizon": {"dt_s": 0.2}})");
  const config::Config c =
      text(R"({"horizon": {"dt_s": 0.2}, "bridge": {"listen_port": 7272, "robotPort": "/dev/ttyS0", "anything": [1, {}]}})");
  CHECK(c.dt_s == plain.dt_s);
  CHECK(c.robot.port == plain.robot.port);
  // Still strict everywhere else, and a misspelt section is still refused.
  CHECK_THROWS_WITH(text(R"({"bridgE": {}})"), Catch::Contains("bridgE") && Catch::Contains("bridge"));
}

TEST_CASE("Moving obstacles: id, velocity and stamp are read, and implausible values are refused naming key and value") {
  const config::Config c = text(R"({"obstacles": [{"id": 7, "x": 1, "y": 2, "r": 0.5, "vx": 0.4, "vy": -0.3, "t": 12.5},
                                                   {"x": 3, "y": 4, "r": 0.2}]})");
  REQUIRE(c.obstacles.size() == 2);
  CHECK(c.obstacles[0].id == 7);
  CHECK(c.obstacles[0].vx == 0.4);
  CHECK(c.obstacles[0].vy == -0.3);
  CHECK(c.obstacles[0].has_t);
  CHECK(c.obstacles[0].t == 12.5);
  // Defaults: static, no track id, no stamp (nmpcd stamps it at the next STATUS).
  CHECK(c.obstacles[1].id == -1);
  CHECK(c.obstacles[1].vx == 0.0);
  CHECK(c.obstacles[1].vy == 0.0);
  CHECK_FALSE(c.obstacles[1].has_t);
  const std::vector<Obstacle> obs = make_obstacles(c.obstacles);
  CHECK(obs[0].id == 7);
  CHECK(obs[0].x_at(obs[0].t + 2.0) == Approx(1.8));
  CHECK(obs[0].y_at(obs[0].t + 2.0) == Approx(1.4));
  CHECK(obs[1].id == -1);

  CHECK_THROWS_WITH(text(R"({"obstacles": [{"x": 1, "y": 2, "r": 0.5, "vx": 11}]})"),
                    Catch::Contains("obstacles[0].vx") && Catch::Contains("11"));
  // Each component plausible, the speed not: 8 and 8 is 11.3 m/s.
  CHECK_THROWS_WITH(text(R"({"obstacles": [{"x": 1, "y": 2, "r": 0.5, "vx": 8, "vy": 8}]})"),
                    Catch::Contains("obstacles[0].vx") && Catch::Contains("[8.0,8.0]") && Catch::Contains("10 m/s"));
  CHECK_THROWS_WITH(text(R"({"obstacles": [{"x": 1, "y": 2, "r": 0}]})"),
                    Catch::Contains("obstacles[0].r") && Catch::Contains("0"));
  CHECK_THROWS_WITH(text(R"({"obstacles": [{"id": 3, "x": 1, "y": 2, "r": 0.5}, {"id": 3, "x": 5, "y": 2, "r": 0.5}]})"),
                    Catch::Contains("obstacles[1].id") && Catch::Contains("3") && Catch::Contains("obstacles[0]"));
  CHECK_THROWS_WITH(text(R"({"obstacles": [{"id": -2, "x": 1, "y": 2, "r": 0.5}]})"),
                    Catch::Contains("obstacles[0].id") && Catch::Contains("-2"));
  CHECK_THROWS_WITH(text(R"({"obstacles": [{"id": 1.5, "x": 1, "y": 2, "r": 0.5}]})"),
                    Catch::Contains("obstacles[0].id") && Catch::Contains("1.5"));
  CHECK_THROWS_WITH(text(R"({"obstacles": [{"x": 1, "y": 2, "r": 0.5, "t": "now"}]})"),
                    Catch::Contains("obstacles[0].t") && Catch::Contains("now"));
  CHECK_THROWS_WITH(text(R"({"obstacles": [{"x": 1, "y": 2, "r": 0.5, "vz": 1}]})"),
                    Catch::Contains("obstacles[0].vz") && Catch::Contains("unknown key"));
}

TEST_CASE("set_obstacles is parsed like the config: a bad set is refused whole, naming the key and the value") {
  const config::ControlRequest r = config::parse_control_request(
      R"({"cmd": "set_obstacles", "obstacles": [{"id": 1, "x": 1, "y": 0, "r": 0.3, "vx": -0.5, "t": 3.25}]})", "", "/base");
  REQUIRE(r.obstacles.size() == 1);
  CHECK(r.obstacles[0].vx == -0.5);
  CHECK(r.obstacles[0].t == 3.25);
  // One bad obstacle among good ones: the whole request is refused.
  CHECK_THROWS_WITH(config::parse_control_request(
                        R"({"cmd": "set_obstacles", "obstacles": [{"x": 1, "y": 0, "r": 0.3}, {"x": 2, "y": 0, "r": 0.3, "vy": -12}]})",
                        "", "/base"),
                    Catch::Contains("obstacles[1].vy") && Catch::Contains("-12"));
  // JSON has no NaN or infinity; a number too large for a double is refused as bad JSON.
  CHECK_THROWS_AS(config::parse_control_request(
                      R"({"cmd": "set_obstacles", "obstacles": [{"x": 1e999, "y": 0, "r": 0.3}]})", "", "/base"),
                  ConfigError);
}

TEST_CASE("sim.obstacles: moving obstacles and walkers of the fake robot's world, validated like the rest") {
  const config::Config c = text(R"({"sim": {"obstacles": [{"x": 1, "y": 2, "r": 0.3, "vy": -0.4},
                                                         {"x": 0, "y": 0, "r": 0.2, "vx": 0.5, "walker": {"turn_every_s": 4}}],
                                            "feed": {"noise_m": 0.01}}})");
  REQUIRE(c.sim.obstacles.size() == 2);
  CHECK(c.sim.obstacles[0].vy == -0.4);
  CHECK(c.sim.obstacles[0].turn_every_s == 0.0);
  CHECK(c.sim.obstacles[1].turn_every_s == 4.0);
  CHECK(c.sim.feed_noise_m == 0.01);
  CHECK(c.obstacles.empty());  // nmpcd is not told: the fake robot feeds them
  CHECK_THROWS_WITH(text(R"({"sim": {"obstacles": [{"x": 1, "y": 2, "r": 0.3, "walker": {"turn_every_s": 0}}]}})"),
                    Catch::Contains("sim.obstacles[0].walker.turn_every_s") && Catch::Contains("0"));
  CHECK_THROWS_WITH(text(R"({"sim": {"obstacles": [{"x": 1, "y": 2, "r": 0.3, "vx": -20}]}})"),
                    Catch::Contains("sim.obstacles[0].vx") && Catch::Contains("-20"));
  CHECK_THROWS_WITH(text(R"({"sim": {"feed": {"noise": 1}}})"), Catch::Contains("sim.feed.noise") && Catch::Contains("unknown key"));
}

TEST_CASE("drive_fault: on by default with its window and thresholds, the keys reach nmpcd, bad values are named") {
  const MpcSettings d = mpc_settings(text(R"({})"));
  CHECK(d.drive_fault.enabled);
  CHECK(d.drive_fault.window_s == 1.0);
  CHECK(d.drive_fault.shortfall[0] == 0.15);
  CHECK(d.drive_fault.shortfall[1] == 0.5);
  // The template's copy: the same safe defaults.
  const config::Config t = config::load_file(std::string(NMPC_SOURCE_DIR) + "/config/seekur-jr.json");
  CHECK(mpc_settings(t).drive_fault.enabled);
  CHECK(mpc_settings(t).drive_fault.window_s == 1.0);
  // A long dead time lengthens the default window: two periods and the dead time.
  CHECK(mpc_settings(text(R"({"robot": {"dead_time_s": 0.8}})")).drive_fault.window_s == Approx(1.3));
  const MpcSettings s = mpc_settings(
      text(R"({"drive_fault": {"enabled": false, "window_s": 2, "shortfall_v_mps": 0.2, "shortfall_omega_radps": 0.4}})"));
  CHECK(!s.drive_fault.enabled);
  CHECK(s.drive_fault.window_s == 2.0);
  CHECK(s.drive_fault.shortfall[0] == 0.2);
  CHECK(s.drive_fault.shortfall[1] == 0.4);
  CHECK_THROWS_WITH(text(R"({"robot": {"dead_time_s": 0.3}, "drive_fault": {"window_s": 0.5}})"),
                    Catch::Contains("drive_fault.window_s") && Catch::Contains("dt_s + robot.dead_time_s"));
  CHECK_THROWS_WITH(text(R"({"drive_fault": {"shortfall_v_mps": 0}})"), Catch::Contains("drive_fault.shortfall_v_mps"));
  CHECK_THROWS_WITH(text(R"({"drive_fault": {"window": 1}})"), Catch::Contains("drive_fault"));
  // sim.blocks: x, y, r only.
  CHECK(text(R"({"sim": {"blocks": [{"x": 1, "y": 2, "r": 0.5}]}})").sim.blocks.size() == 1);
  CHECK_THROWS_WITH(text(R"({"sim": {"blocks": [{"x": 1, "y": 2, "r": 0.5, "vx": 1}]}})"), Catch::Contains("sim.blocks[0]"));
}

TEST_CASE("telemetry.mcap: a path beside the CSV, resolved, and a bad value names the key") {
  const config::Config c = text(R"({"telemetry": {"csv": "run.csv", "mcap": "run.mcap"}})");
  CHECK(c.telemetry_mcap == "/base/run.mcap");
  CHECK(text("{}").telemetry_mcap.empty());  // off by default
  CHECK_THROWS_WITH(text(R"({"telemetry": {"mcap": 5}})"),
                    Catch::Contains("telemetry.mcap") && Catch::Contains("5"));
  CHECK_THROWS_WITH(text(R"({"telemetry": {"csv": "run.csv", "mcap": "run.csv"}})"),
                    Catch::Contains("telemetry.mcap") && Catch::Contains("a file other than telemetry.csv"));
  CHECK_THROWS_WITH(text(R"({"telemetry": {"mcaps": "x"}})"),
                    Catch::Contains("telemetry.mcaps") && Catch::Contains("unknown key"));
}

TEST_CASE("viewer: off by default, loopback, and a bad key or value names it") {
  CHECK(text("{}").viewer.port == 0);
  const config::Config c = text(R"({"viewer": {"port": 8080}})");
  CHECK(c.viewer.port == 8080);
  CHECK(c.viewer.host == "127.0.0.1");
  CHECK_THROWS_WITH(text(R"({"viewer": {"port": 70000}})"),
                    Catch::Contains("viewer.port") && Catch::Contains("70000"));
  CHECK_THROWS_WITH(text(R"({"viewer": {"host": "localhost", "port": 8080}})"),
                    Catch::Contains("viewer.host") && Catch::Contains("numeric"));
  CHECK_THROWS_WITH(text(R"({"viewer": {"prot": 8080}})"),
                    Catch::Contains("viewer.prot") && Catch::Contains("unknown key"));
  CHECK_THROWS_WITH(text(R"({"control": {"port": 7373}, "viewer": {"port": 7373}})"),
                    Catch::Contains("viewer.port") && Catch::Contains("other than control.port"));
}

TEST_CASE("Config: with perception on the robot backs up no faster than perception.reverse_mps (default 0: not at all)") {
  // A front laser does not see behind the robot: without a rule it backed into a robot passing
  // behind it on AMRISim (docs/perception.md).
  CHECK(text("{}").v_mps[0] == -0.3);
  CHECK(text(R"({"perception": {}})").v_mps[0] == 0.0);
  CHECK(text(R"({"perception": {"enabled": false}})").v_mps[0] == -0.3);
  CHECK(text(R"({"perception": {"reverse_mps": 0.1}})").v_mps[0] == -0.1);
  CHECK(text(R"({"limits": {"v_mps": [-0.05, 0.6]}, "perception": {"reverse_mps": 0.1}})").v_mps[0] == -0.05);
  CHECK_THROWS_WITH(text(R"({"perception": {"reverse_mps": -0.1}})"), Catch::Contains("perception.reverse_mps"));
  // A path driven backwards needs reverse: refused, naming the limit.
  CHECK_THROWS_WITH(text(R"({"perception": {}, "task": {"type": "path", "points": [[0, 0], [-1, 0]], "reverse": true}})"),
                    Catch::Contains("task.reverse"));
}

TEST_CASE("Config: perception is off without its section, on with it, its keys checked and named") {
  CHECK_FALSE(text("{}").perception.enabled);
  const config::Config c = text(R"({"perception": {"inflate_m": 0.3, "tracker": {"confirm_sightings": 4}}})");
  CHECK(c.perception.enabled);
  CHECK(c.perception.inflate_m == 0.3);
  CHECK(c.perception.tracker.confirm_sightings == 4);
  CHECK(c.perception.range_max_m == 8.0);
  CHECK_FALSE(text(R"({"perception": {"enabled": false}})").perception.enabled);
  CHECK_THROWS_WITH(text(R"({"perception": {"range_max": 8}})"),
                    Catch::Contains("perception.range_max") && Catch::Contains("unknown key") && Catch::Contains("range_max_m"));
  CHECK_THROWS_WITH(text(R"({"perception": {"range_min_m": 9}})"),
                    Catch::Contains("perception.range_min_m") && Catch::Contains("below perception.range_max_m"));
  CHECK_THROWS_WITH(text(R"({"perception": {"tracker": {"gate_m": 0}}})"),
                    Catch::Contains("perception.tracker.gate_m") && Catch::Contains("(0, 10]"));
  CHECK_THROWS_WITH(text(R"({"perception": {"noise_m": -1}})"), Catch::Contains("perception.noise_m"));
  CHECK_THROWS_WITH(text(R"({"perception": {"min_points": 0}})"), Catch::Contains("perception.min_points"));
  const config::Config s = text(R"({"sim": {"laser": {"rays": 361, "fov_deg": 270}, "hidden_obstacles": [{"x": 1, "y": 2, "r": 0.5}], "feed": {"enabled": false}}})");
  CHECK(s.sim.laser);
  CHECK(s.sim.laser_rays == 361);
  CHECK(s.sim.hidden_obstacles.size() == 1);
  CHECK_FALSE(s.sim.feed_enabled);
  CHECK_THROWS_WITH(text(R"({"sim": {"hidden_obstacles": [{"x": 1, "y": 2, "r": 0.5, "vx": 1}]}})"),
                    Catch::Contains("sim.hidden_obstacles[0].vx") && Catch::Contains("unknown key"));
}
