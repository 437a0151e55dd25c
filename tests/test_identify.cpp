// nmpc-identify on logs of the project's own simulated drive (sim/plant.hpp)
// with known dead time, lags and acceleration limits: the real controller
// tracks the shipped excitation task (config/identify-excitation.json) in
// lockstep, and nmpcd's own telemetry writer logs every tick. The estimates
// must come back within 15 % of the plant's values; logs without excitation
// and bad files must be refused, naming what is missing.
//
// The last case runs the real nmpcd and fake robot on loopback, and the
// nmpc-identify binary on the telemetry file nmpcd wrote.
//
// Each case prints one markdown row (true vs identified) for docs/identify.md:
//   build/tests/nmpc_identify_tests "[table]"
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <random>
#include <optional>
#include <sstream>
#include <string>
#include <thread>

#include <csignal>
#include <unistd.h>

#include <nlohmann/json.hpp>

#include "app/setup.hpp"
#include "config/config.hpp"
#include "daemon/telemetry.hpp"
#include "integration/harness.hpp"
#include "sim/closed_loop.hpp"
#include "sim/identify.hpp"
#include "sim/sim_setup.hpp"

using namespace nmpc;

namespace {

std::string temp_path(const std::string& name) {
  const char* dir = std::getenv("TMPDIR");
  return std::string(dir && *dir ? dir : "/tmp") + "/nmpc_identify_" + name + "_" + std::to_string(::getpid()) + ".csv";
}

config::Config excitation() {
  config::Config c = config::load_file(std::string(NMPC_SOURCE_DIR) + "/config/identify-excitation.json");
  c.robot.clock = "lockstep";  // the same result on any machine: no wall-clock budget
  c.telemetry_csv.clear();
  return c;
}

struct Drive {
  std::string name;
  sim::PlantSettings plant;
  double encoder_sigma[2] = {0.0, 0.0};  // noise added to the logged v, omega
};

// Runs the task on the plant and logs it as nmpcd does; returns the file.
std::string record(const config::Config& c, const Drive& d, const std::string& name) {
  const std::string path = temp_path(name);
  std::remove(path.c_str());
  auto mpc = make_controller(c);
  sim::Plant plant(d.plant, c.sim.start[0], c.sim.start[1], c.sim.start[2]);
  // The trajectory's length and 2 s more (the stop at its end); a point task 60 s.
  const double duration =
      c.task.type == config::TaskConfig::Type::Trajectory ? read_trajectory_csv(c.task.file).back().t + 2.0 : 60.0;
  const sim::RunLog log = sim::run_closed_loop(*mpc, plant, duration);
  REQUIRE(log.commands_in_bounds);
  std::mt19937 rng(7);
  std::normal_distribution<double> n01(0.0, 1.0);
  {
    Telemetry t(path, 0.0);
    for (const sim::TickRow& r : log.ticks) {
      const sim::PlantState& m = r.measured;
      const double measured[6] = {m.t, m.x, m.y, m.theta, m.v + d.encoder_sigma[0] * n01(rng),
                                  m.omega + d.encoder_sigma[1] * n01(rng)};
      t.row(measured, r.result, "cmd");
    }
  }  // the destructor writes what is queued
  return path;
}

struct Truth {
  double d, tau_v, tau_w, a_v, a_w;
  double b_v = std::nan(""), b_w = std::nan("");  // the braking limits (NaN: the acceleration limits)
  double brake_v() const { return std::isnan(b_v) ? a_v : b_v; }
  double brake_w() const { return std::isnan(b_w) ? a_w : b_w; }
};

void table_row(const std::string& name, const Truth& t, const identify::Result& r) {
  static bool header = false;
  if (!header)
    std::printf("| drive | dead time s | tau_v s | tau_omega s | accel v m/s² | accel omega rad/s² | brake v m/s² | "
                "brake omega rad/s² | rms v / omega |\n"
                "|---|---|---|---|---|---|---|---|---|\n");
  header = true;
  auto cell = [](double truth, const identify::Estimate& e) {
    char b[96];
    std::snprintf(b, sizeof b, "%.3g / %.3g ± %.2g", truth, e.value, 2.0 * e.se);
    return std::string(b);
  };
  auto brake = [&](double truth, const identify::Estimate& e, bool harder, bool softer) {
    return cell(truth, e) + (harder ? "" : softer ? " (softer: written as accel)" : " (=accel)");
  };
  std::printf("| %s | %s | %s | %s | %s | %s | %s | %s | %.3g / %.3g |\n", name.c_str(), cell(t.d, r.dead_time_s).c_str(),
              cell(t.tau_v, r.tau_v_s).c_str(), cell(t.tau_w, r.tau_omega_s).c_str(),
              cell(t.a_v, r.accel_v_mps2).c_str(), cell(t.a_w, r.accel_omega_radps2).c_str(),
              brake(t.brake_v(), r.brake_v_mps2, r.brakes_harder_v(), r.brakes_softer_v()).c_str(),
              brake(t.brake_w(), r.brake_omega_radps2, r.brakes_harder_omega(), r.brakes_softer_omega()).c_str(),
              r.rms_v, r.rms_omega);
  std::fflush(stdout);
}

// Within 15 % of the truth; a time constant of 0 must come back below
// Options::min_tau_s (reported as none: the kinematic model).
void check(const Truth& t, const identify::Result& r) {
  auto near = [](double truth, double got) {
    INFO("true " << truth << ", identified " << got);
    CHECK(std::fabs(got - truth) <= 0.15 * truth);
  };
  near(t.d, r.dead_time_s.value);
  near(t.a_v, r.accel_v_mps2.value);
  near(t.a_w, r.accel_omega_radps2.value);
  near(t.brake_v(), r.brake_v_mps2.value);
  near(t.brake_w(), r.brake_omega_radps2.value);
  // A braking limit is written into the config only where the drive brakes harder (never a false claim).
  if (r.brakes_harder_v()) CHECK(t.brake_v() > 1.3 * t.a_v);
  if (r.brakes_harder_omega()) CHECK(t.brake_w() > 1.3 * t.a_w);
  for (auto [truth, e] : {std::pair{t.tau_v, r.tau_v_s}, std::pair{t.tau_w, r.tau_omega_s}}) {
    if (truth > 0.0) {
      near(truth, e.value);
    } else {
      INFO("no lag, identified " << e.value);
      CHECK(e.value < identify::Options{}.min_tau_s);
    }
  }
  // The confidence is a number, and the estimate lies inside its interval.
  for (const identify::Estimate* e : {&r.dead_time_s, &r.tau_v_s, &r.tau_omega_s, &r.accel_v_mps2, &r.accel_omega_radps2,
                                      &r.brake_v_mps2, &r.brake_omega_radps2}) {
    CHECK(std::isfinite(e->se));
    CHECK(e->lo() <= e->value);
    CHECK(e->value <= e->hi());
  }
}

identify::Result identify_case(const Drive& d, const std::string& file_name) {
  const std::string path = record(excitation(), d, file_name);
  const identify::Log log = identify::read_log(path);
  CHECK(log.format == "telemetry");
  CHECK(log.runs.size() == 1);
  const identify::Result r = identify::identify(log);
  std::remove(path.c_str());
  return r;
}

// The plant's own dead time, lags and limits.
Truth truth_of(const sim::PlantSettings& p) {
  return {p.dead_time_s, p.tau_v_s, p.tau_omega_s, p.accel_v_mps2, p.accel_omega_radps2, p.brake_v_mps2,
          p.brake_omega_radps2};
}

// Identifies d from its log (file_name), prints its table row and checks it against t.
identify::Result identify_and_check(const Drive& d, const std::string& file_name, const std::string& row, const Truth& t) {
  const identify::Result r = identify_case(d, file_name);
  table_row(row, t, r);
  check(t, r);
  return r;
}

}  // namespace

TEST_CASE("nmpc-identify recovers the lagged plant's dead time, lags and limits", "[identify][table]") {
  SECTION("lagged profile, no noise") {
    Drive d{"lagged", sim::lagged_profile()};
    identify_and_check(d, "lagged", "lagged (0 noise)", truth_of(d.plant));
  }
  SECTION("lagged profile, pose noise 3 mm / 2 mrad and encoder noise 1 cm/s / 0.02 rad/s") {
    Drive d{"lagged-noise", sim::lagged_profile(), {0.01, 0.02}};
    d.plant.noise_xy_m = 0.003;
    d.plant.noise_theta_rad = 0.002;
    identify_and_check(d, "lagged_noise", "lagged + noise", truth_of(d.plant));
  }
  SECTION("another drive: AMRISim's limits, 0.35 s dead time, tau 0.15 / 0.25 s, pose noise 5 mm / 5 mrad") {
    Drive d{"other", sim::lagged_profile()};
    d.plant.dead_time_s = 0.35;
    d.plant.tau_v_s = 0.15;
    d.plant.tau_omega_s = 0.25;
    d.plant.accel_v_mps2 = 0.5;
    d.plant.accel_omega_radps2 = 2.0;
    d.plant.noise_xy_m = 0.005;
    d.plant.noise_theta_rad = 0.005;
    identify_and_check(d, "other", "0.35 s, 0.15/0.25 s, 0.5/2.0 + noise", truth_of(d.plant));
  }
  SECTION("mobilesim profile: dead time and limits, no lag") {
    Drive d{"mobilesim", sim::mobilesim_profile()};
    d.plant.noise_xy_m = 0.003;
    d.plant.noise_theta_rad = 0.002;
    const Truth no_lag{d.plant.dead_time_s, 0.0, 0.0, d.plant.accel_v_mps2, d.plant.accel_omega_radps2};
    const identify::Result r = identify_and_check(d, "mobilesim", "mobilesim + noise", no_lag);
    CHECK(identify::config_section(r).find("\"kinematic\"") != std::string::npos);
    CHECK(identify::config_section(r).find("brake") == std::string::npos);  // it brakes as it accelerates
  }
#ifndef NMPC_SANITIZED  // numerics only, ~10x slower there (30 s of fits in Release)
  SECTION("mobilesim profile braking harder than it accelerates (0.6 m/s^2, 2.6 rad/s^2), pose noise") {
    Drive d{"mobilesim-brake", sim::mobilesim_profile()};
    d.plant.brake_v_mps2 = 0.6;
    d.plant.brake_omega_radps2 = 2.6;
    d.plant.noise_xy_m = 0.003;
    d.plant.noise_theta_rad = 0.002;
    Truth t{d.plant.dead_time_s, 0.0, 0.0, d.plant.accel_v_mps2, d.plant.accel_omega_radps2, 0.6, 2.6};
    const identify::Result r = identify_and_check(d, "mobilesim_brake", "mobilesim, brakes 2x / 1.5x + noise", t);
    const std::string section = identify::config_section(r);
    INFO(section);
    // v: 2x, separated beyond both intervals, and written. omega's 1.5x comes back
    // within 15 %, but the excitation's omega steps are too few for the intervals
    // to separate it from the acceleration limit: not written (the safe side).
    CHECK(r.brakes_harder_v());
    CHECK(section.find("\"brake_v_mps2\"") != std::string::npos);
    // Written: the low end of the interval, never above the truth by more than the fit's spread.
    CHECK(r.written_brake(0) <= r.brake_v_mps2.value);
  }
  SECTION("mobilesim profile braking SOFTER than it accelerates (0.2 m/s^2 against 0.3), pose noise") {
    Drive d{"mobilesim-soft", sim::mobilesim_profile()};
    d.plant.brake_v_mps2 = 0.2;
    d.plant.noise_xy_m = 0.003;
    d.plant.noise_theta_rad = 0.002;
    Truth t{d.plant.dead_time_s, 0.0, 0.0, d.plant.accel_v_mps2, d.plant.accel_omega_radps2, 0.2, std::nan("")};
    const identify::Result r = identify_and_check(d, "mobilesim_soft", "mobilesim, brakes 0.67x + noise", t);
    const std::string section = identify::config_section(r);
    INFO(section << identify::report(identify::Log{}, r));
    // The config cannot hold a brake below its accel: the acceleration key is
    // written as the braking limit, so that the check never brakes harder than the drive.
    CHECK(r.brakes_softer_v());
    CHECK(section.find("brake_v_mps2") == std::string::npos);
    CHECK(r.written_accel(0) <= 0.2 * 1.02);
    CHECK(identify::report(identify::Log{}, r).find("SOFTER") != std::string::npos);
  }
#endif
}

TEST_CASE("nmpc-identify skips the commands of telemetry rows that never went out (sent not_sent)", "[identify]") {
  // The lagged drive's log, where every 6th reply is marked not_sent (its
  // connection was gone) with a command the drive never got: full reverse.
  Drive d{"lagged-notsent", sim::lagged_profile()};
  const std::string path = record(excitation(), d, "lagged_notsent");
  std::ifstream in(path);
  std::string header, line, out;
  std::getline(in, header);
  std::vector<std::string> names;
  {
    std::stringstream h(header);
    for (std::string n; std::getline(h, n, ',');) names.push_back(n);
  }
  const auto index = [&](const std::string& n) { return std::find(names.begin(), names.end(), n) - names.begin(); };
  const long sent = index("sent"), cmd_v = index("cmd_v");
  out = header + "\n";
  int k = 0, marked = 0;
  while (std::getline(in, line)) {
    std::vector<std::string> c;
    std::stringstream ls(line);
    for (std::string cell; std::getline(ls, cell, ',');) c.push_back(cell);
    if (++k % 6 == 0) c[sent] = "not_sent", c[cmd_v] = "-0.3", ++marked;
    for (std::size_t i = 0; i < c.size(); ++i) out += (i ? "," : "") + c[i];
    out += "\n";
  }
  REQUIRE(marked > 50);
  const identify::Result r = identify::identify(identify::parse_log(out, "lagged_notsent"));
  std::remove(path.c_str());
  check(truth_of(d.plant), r);
}

TEST_CASE("nmpc-identify on the bridge's log: the drive's own dead time, from the commands in force at each SIP",
          "[identify][table]") {
  // As nmpc-aria-bridge logs it: a row every SIP (0.05 s here, a divisor of
  // dt) with the measured velocities and the command in force; each CMD
  // arrives 20 ms after its STATUS. The dead time found is the drive's alone
  // (from the command's arrival), within half a SIP.
  const config::Config c = excitation();
  sim::PlantSettings p = sim::lagged_profile();
  p.noise_xy_m = 0.003;
  p.noise_theta_rad = 0.002;
  auto mpc = make_controller(c);
  sim::Plant plant(p, 0, 0, 0);
  const double sip = 0.05, latency = 0.02;
  const int per_tick = static_cast<int>(std::lround(c.dt_s / sip));
  const int ticks = static_cast<int>(std::lround((read_trajectory_csv(c.task.file).back().t + 2.0) / c.dt_s));
  std::string text = "t,x,y,theta,v,omega,cmd_v,cmd_omega,answer\n";
  Command applied{0.0, 0.0};
  auto row = [&](const sim::PlantState& s) {
    char b[200];
    std::snprintf(b, sizeof b, "%.4f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,sip\n", s.t, s.x, s.y, s.theta, s.v, s.omega,
                  applied.v, applied.omega);
    text += b;
  };
  for (int k = 0; k < ticks; ++k) {
    const sim::PlantState m = plant.measured();
    TickInput in;
    in.t_s = m.t;
    in.pose[kPoseX] = m.x;
    in.pose[kPoseY] = m.y;
    in.pose[kPoseTheta] = m.theta;
    in.v = m.v;
    in.omega = m.omega;
    const TickResult r = mpc->tick(in);
    row(plant.truth());  // this SIP's row: the CMD has not arrived yet
    plant.advance(latency);
    plant.command(r.command.v, r.command.omega);
    applied = r.command;
    plant.advance(sip - latency);
    for (int i = 1; i < per_tick; ++i) {
      row(plant.truth());
      plant.advance(sip);
    }
  }
  const identify::Log log = identify::parse_log(text, "bridge.csv");
  REQUIRE(log.format == "bridge");
  CHECK(log.period_s == Approx(sip));
  const identify::Result r = identify::identify(log);
  const Truth t = truth_of(p);
  table_row("lagged + pose noise, bridge log (SIP 0.05 s)", t, r);
  check(t, r);
  CHECK(std::fabs(r.dead_time_s.value - p.dead_time_s) <= 0.5 * sip);
  CHECK(identify::report(log, r).find("the drive's alone") != std::string::npos);
}

TEST_CASE("nmpc-identify refuses a log without excitation, naming what is missing", "[identify]") {
  // Point stabilization at the start pose: the robot stands, the commands stay at 0.
  config::Config c = excitation();
  c.task = config::TaskConfig{};
  c.task.type = config::TaskConfig::Type::Point;
  c.task.goal = {0.0, 0.0, 0.0};
  Drive d{"still", sim::lagged_profile()};
  d.plant.noise_xy_m = 0.0;
  d.plant.noise_theta_rad = 0.0;
  const std::string path = record(c, d, "still");
  const identify::Log log = identify::read_log(path);
  std::remove(path.c_str());
  try {
    identify::identify(log);
    FAIL("a log without excitation was accepted");
  } catch (const identify::IdentifyError& e) {
    const std::string what = e.what();
    INFO(what);
    CHECK(what.find("too little excitation") != std::string::npos);
    CHECK(what.find("cmd_v") != std::string::npos);
    CHECK(what.find("cmd_omega") != std::string::npos);
    CHECK(what.find("identify-excitation.json") != std::string::npos);
  }
}

TEST_CASE("nmpc-identify refuses steps too small to reach the acceleration limit", "[identify]") {
  // Steps of 0.06 m/s and 0.12 rad/s every 2 s on a lagged drive: above the
  // excitation threshold, but |u - v| never exceeds a tau (0.09 m/s, 0.35 rad/s),
  // so the limit is never reached and cannot be told.
  sim::PlantSettings p = sim::lagged_profile();
  std::string text = std::string(Telemetry::kHeader);
  sim::Plant plant(p, 0, 0, 0);
  for (int k = 0; k < 240; ++k) {
    const double t = 0.25 * k;
    const int phase = (k / 8) % 2;
    const double cv = 0.3 + 0.06 * phase, cw = 0.12 * phase;
    char b[256];
    const sim::PlantState& s = plant.truth();
    std::snprintf(b, sizeof b, "%.6f,%g,%g,%g,%.6g,%.6g,0,0,0,0,0,0,0,0,%.6g,%.6g,cmd,ok,ok,5,1.0,-1,0\n", t, s.x, s.y,
                  s.theta, s.v, s.omega, cv, cw);
    text += b;
    plant.command(cv, cw);
    plant.advance(0.25);
  }
  const identify::Log log = identify::parse_log(text, "small-steps.csv");
  REQUIRE_THROWS_WITH(identify::identify(log), Catch::Contains("limits.accel_v_mps2") &&
                                                   Catch::Contains("acceleration limit"));
}

TEST_CASE("nmpc-identify reads the bridge's log and names bad input", "[identify]") {
  SECTION("missing columns are named") {
    REQUIRE_THROWS_WITH(identify::parse_log("t,x,y,theta,v,omega,sent\n", "a.csv"),
                        Catch::Contains("a.csv:1") && Catch::Contains("missing column(s) cmd_v, cmd_omega"));
    REQUIRE_THROWS_WITH(identify::parse_log("t,v,omega,cmd_v,cmd_omega\n", "b.csv"),
                        Catch::Contains("sent (nmpcd) or answer (bridge)"));
  }
  SECTION("a bad cell is named by line and column") {
    std::string text = "t,x,y,theta,v,omega,cmd_v,cmd_omega,answer\n";
    for (int i = 0; i < 30; ++i) text += std::to_string(0.1 * i) + ",0,0,0,0,0,0,0,sip\n";
    text += "3.0,0,0,0,fast,0,0,0,sip\n";
    REQUIRE_THROWS_WITH(identify::parse_log(text, "c.csv"),
                        Catch::Contains("c.csv:32") && Catch::Contains("column v: 'fast'"));
  }
  SECTION("too short, empty, absent") {
    REQUIRE_THROWS_WITH(identify::parse_log("t,x,y,theta,v,omega,cmd_v,cmd_omega,answer\n0,0,0,0,0,0,0,0,sip\n", "d.csv"),
                        Catch::Contains("1 data rows"));
    REQUIRE_THROWS_WITH(identify::parse_log("", "e.csv"), Catch::Contains("empty file"));
    REQUIRE_THROWS_WITH(identify::read_log("/nonexistent/f.csv"), Catch::Contains("cannot open"));
  }
  SECTION("the bridge's log: a command change between two SIPs is taken halfway; a restart starts a new run") {
    std::string text = "t,x,y,theta,v,omega,cmd_v,cmd_omega,answer\n";
    for (int i = 0; i < 30; ++i)
      text += std::to_string(0.1 * i) + ",0,0,0,0,0," + (i >= 10 ? "0.3" : "0") + ",0,sip\n";
    for (int i = 0; i < 30; ++i) text += std::to_string(0.1 * i) + ",0,0,0,0,0,0,0,sip\n";
    const identify::Log log = identify::parse_log(text, "f.csv");
    CHECK(log.format == "bridge");
    REQUIRE(log.runs.size() == 2);
    REQUIRE(log.runs[0].commands.size() == 2);
    CHECK(log.runs[0].commands[1].t == Approx(0.95));
    CHECK(log.runs[0].commands[1].v == Approx(0.3));
    CHECK(log.period_s == Approx(0.1));
  }
}

TEST_CASE("End to end: nmpcd's own telemetry of the fake robot's lagged drive, identified by nmpc-identify",
          "[identify][integration]") {
  using namespace std::chrono_literals;
  // The shipped excitation task, as a user would run it, with only the ports,
  // the clock (lockstep: the same log on any machine), the telemetry file and
  // the fake robot's drive replaced. The lagged profile's pose noise (5 mm /
  // 5 mrad) is on.
  it::TempDir dir;
  const int rp = it::free_port(), cp = it::free_port();
  nlohmann::json j = nlohmann::json::parse(std::ifstream(it::source_dir() + "/config/identify-excitation.json"));
  j["robot"]["port"] = rp;
  j["robot"]["clock"] = "lockstep";
  j["control"]["port"] = cp;
  j["task"]["file"] = it::source_dir() + "/config/identify-excitation.csv";
  j["telemetry"]["csv"] = dir.path + "/telemetry.csv";
  j["sim"] = {{"plant", "lagged"}, {"seed", 3}};
  const std::string cfg = dir.path + "/config.json";
  std::ofstream(cfg) << j.dump(2);
  const double duration = read_trajectory_csv(it::source_dir() + "/config/identify-excitation.csv").back().t + 2.0;
  it::FakeRobotRun run(dir.path, cfg, {"--duration", std::to_string(duration)});
  REQUIRE(run.robot.wait(300s) == std::optional<int>(0));
  run.nmpcd.signal(SIGTERM);
  REQUIRE(run.nmpcd.wait(10s) == std::optional<int>(0));  // the telemetry is written out at exit

  it::Process identify({it::binary("nmpc-identify"), dir.path + "/telemetry.csv"}, dir.path + "/identify.log");
  REQUIRE(identify.wait(120s) == std::optional<int>(0));
  std::stringstream out;
  out << std::ifstream(dir.path + "/identify.log").rdbuf();
  INFO(out.str());
  const std::string text = out.str();
  const std::size_t brace = text.find("{\n");
  REQUIRE(brace != std::string::npos);
  const nlohmann::json keys = nlohmann::json::parse(text.substr(brace));
  const sim::PlantSettings p = sim::lagged_profile();
  auto near = [](double truth, double got) {
    INFO("true " << truth << ", identified " << got);
    CHECK(std::fabs(got - truth) <= 0.15 * truth);
  };
  near(p.dead_time_s, keys["robot"]["dead_time_s"].get<double>());
  CHECK(keys["model"]["type"] == "actuated");
  near(p.tau_v_s, keys["model"]["tau_v_s"].get<double>());
  near(p.tau_omega_s, keys["model"]["tau_omega_s"].get<double>());
  near(p.accel_v_mps2, keys["limits"]["accel_v_mps2"].get<double>());
  near(p.accel_omega_radps2, keys["limits"]["accel_omega_radps2"].get<double>());
  // What it prints is what nmpcd accepts: merged into the excitation config, it loads.
  nlohmann::json merged = j;
  merged.merge_patch(keys);
  std::ofstream(dir.path + "/merged.json") << merged.dump(2);
  CHECK_NOTHROW(config::load_file(dir.path + "/merged.json"));

  // And a log without excitation: exit 1, the reason on stderr.
  std::string still = Telemetry::kHeader;
  for (int k = 0; k < 100; ++k) still += std::to_string(0.25 * k) + ",0,0,0,0,0,0,0,0,0,0,0,0,0,0,0,cmd,ok,ok,3,1.0,-1,0\n";
  std::ofstream(dir.path + "/still.csv") << still;
  it::Process refused({it::binary("nmpc-identify"), dir.path + "/still.csv"}, dir.path + "/still.log");
  CHECK(refused.wait(60s) == std::optional<int>(1));
  std::stringstream err;
  err << std::ifstream(dir.path + "/still.log").rdbuf();
  CHECK_THAT(err.str(), Catch::Contains("too little excitation") && Catch::Contains("cmd_v"));
}
