// DriveFault (solver/drive_fault.hpp) on its own: the template's drive told
// (kinematic, 0.3 m/s^2, 1.745 rad/s^2, dead time 0.3 s, dt 0.25 s), the
// commands recorded in the check's record of commands in flight as nmpcd
// records them, the measurements from a simulated drive or given outright.
#include <catch2/catch.hpp>

#include <algorithm>
#include <cmath>
#include <functional>

#include "app/setup.hpp"
#include "config/config.hpp"
#include "sim/plant.hpp"
#include "solver/drive_fault.hpp"

using namespace nmpc;

namespace {

MpcSettings template_settings() {
  return mpc_settings(config::load_file(std::string(NMPC_SOURCE_DIR) + "/config/seekur-jr.json"));
}

// One run: every dt a STATUS (measured by `measure` from the plant), observed
// before reconcile, then the command `command(t)` (rate-limited as nmpcd's
// are) recorded and applied. Returns the time of the first fault (NaN: none).
struct Run {
  MpcSettings s = template_settings();
  CommandCheck check{s};
  DriveFault fault{s.drive_fault};
  sim::PlantSettings ps = [] {
    sim::PlantSettings p = sim::mobilesim_profile();
    p.dead_time_s = 0.3;
    return p;
  }();
  double raised = std::numeric_limits<double>::quiet_NaN();
  Command last{0, 0};

  double go(double duration, const std::function<Command(double)>& command,
            const std::function<Command(double, const sim::PlantState&)>& measure = nullptr,
            const std::function<bool(double)>& stop = nullptr) {
    sim::Plant plant(ps, 0, 0, 0);
    const double dt = s.ocp.dt_s;
    for (double t = 0.0; t < duration - 1e-9; t += dt) {
      const sim::PlantState p = plant.truth();
      const Command m = measure ? measure(t, p) : Command{p.v, p.omega};
      if (fault.observe(check, t, m) && std::isnan(raised)) raised = t;
      check.reconcile({t, {p.x, p.y, p.theta}, m.v, m.omega});
      if (stop && stop(t)) {
        check.record_sent(t, {0, 0}, 0.0, true);
        plant.command(0, 0);  // the drive's own brake (at its limit)
        last = {0, 0};
      } else {
        const Command u = rate_limit(s.ocp, command(t), &last);
        check.record_sent(t, u);
        plant.command(u.v, u.omega);
        last = u;
      }
      plant.advance(dt);
    }
    return raised;
  }
};

}  // namespace

TEST_CASE("Drive fault: none for ramps, dead time, a reversal, a STOP in flight, turning on the spot", "[drive_fault]") {
  Run r;
  // Up to 0.6 m/s, a turn, reverse to -0.3 m/s, a turn on the spot, zero.
  r.go(30.0, [](double t) {
    if (t < 8) return Command{0.6, t > 5 ? 0.7 : 0.0};
    if (t < 14) return Command{-0.3, 0.0};
    if (t < 20) return Command{0.0, t < 17 ? 0.7 : -0.7};
    return Command{0.0, 0.0};
  });
  INFO("peak shortfall " << r.fault.peak_shortfall(0) << " m/s, " << r.fault.peak_shortfall(1) << " rad/s");
  CHECK(std::isnan(r.raised));
  CHECK(r.fault.peak_shortfall(0) < 0.01);  // the told drive is predicted as it is
  CHECK(r.fault.longest_short_s() == 0.0);
  // At 0.6 m/s, then a STOP line: the drive brakes by itself; then 0.6 again.
  Run s;
  s.go(20.0, [](double) { return Command{0.6, 0.0}; }, nullptr, [](double t) { return t >= 6 && t < 9; });
  CHECK(std::isnan(s.raised));
  CHECK(s.fault.longest_short_s() == 0.0);
}

TEST_CASE("Drive fault: a drive slower than told, one pushed or moving while told to stand, is none", "[drive_fault]") {
  Run slow;
  slow.ps.accel_v_mps2 = 0.15;  // half what the template tells
  slow.ps.accel_omega_radps2 = 0.9;
  slow.go(20.0, [](double t) { return t < 10 ? Command{0.6, 0.0} : Command{0.0, 0.7}; });
  INFO("slow drive: longest short " << slow.fault.longest_short_s() << " s, peak " << slow.fault.peak_shortfall(0));
  CHECK(std::isnan(slow.raised));
  CHECK(slow.fault.peak_shortfall(0) > 0.15);  // it falls short, and keeps gaining
  // Told to stand, measured moving (pushed by hand): no fault.
  Run pushed;
  pushed.go(10.0, [](double) { return Command{0.0, 0.0}; }, [](double, const sim::PlantState&) { return Command{0.3, 0.5}; });
  CHECK(std::isnan(pushed.raised));
  // Told 0.3 m/s, measured faster (downhill): no fault.
  Run faster;
  faster.go(10.0, [](double) { return Command{0.3, 0.0}; },
            [](double, const sim::PlantState& p) { return Command{p.v + 0.2, p.omega}; });
  CHECK(std::isnan(faster.raised));
}

TEST_CASE("Drive fault: an e-stop at 0.6 m/s is raised within the window and a period, only a motion away clears it",
          "[drive_fault]") {
  Run r;
  // At 5 s the drive reports 0 (an e-stop, a wall) while 0.6 m/s is commanded on.
  r.go(10.0, [](double) { return Command{0.6, 0.0}; },
       [](double t, const sim::PlantState& p) { return t >= 5.0 ? Command{0.0, 0.0} : Command{p.v, p.omega}; });
  INFO("raised at " << r.raised);
  REQUIRE(r.fault.active());
  CHECK(r.raised >= 5.0 + r.s.drive_fault.window_s - 1e-9);
  CHECK(r.raised <= 5.0 + r.s.drive_fault.window_s + r.s.ocp.dt_s + 1e-9);
  const DriveFault::Fault& f = r.fault.fault();
  CHECK(f.blocked[0] == 1);
  CHECK(f.blocked[1] == 0);
  CHECK(f.expected[0] == Approx(0.6));
  CHECK(f.measured[0] == 0.0);
  CHECK(f.reason.find("v 0.000 m/s measured against 0.600 expected") != std::string::npos);
  // Away: reversing; not away: standing, turning on the spot, forward.
  CHECK(r.fault.away({-0.05, 0.0}));
  CHECK(r.fault.away({-0.02, 0.7}));
  CHECK(!r.fault.away({0.0, 0.7}));
  CHECK(!r.fault.away({0.05, 0.0}));
  CHECK(!r.fault.away({-0.01, 0.0}));  // a tenth of the threshold at least
  // The reaction: a plan forward becomes the brake (zero, which the drive brakes from) ...
  Outgoing out;
  out.what = Outgoing::What::Plan;
  out.command = {0.6, 0.0};
  CHECK(!r.fault.react(r.check, out));
  CHECK(out.drive_brakes);  // zero, recorded like a STOP
  CHECK(out.what == Outgoing::What::Brake);
  CHECK(out.command.v == 0.0);
  CHECK(std::string(out.sent) == kSentDriveFault);
  // ... a checked plan reversing goes out and clears it.
  out.what = Outgoing::What::Plan;
  out.command = {-0.075, 0.0};
  CHECK(r.fault.react(r.check, out));
  CHECK(out.command.v == -0.075);
  CHECK(!r.fault.active());
  // A new connection keeps a standing fault; off, nothing is raised.
  Run e;
  e.s.drive_fault.enabled = false;
  e.fault.configure(e.s.drive_fault);
  e.go(10.0, [](double) { return Command{0.6, 0.0}; },
       [](double t, const sim::PlantState& p) { return t >= 5.0 ? Command{0.0, 0.0} : Command{p.v, p.omega}; });
  CHECK(std::isnan(e.raised));
}

TEST_CASE("Drive fault: a new connection restarts the prediction from what is measured, a standing fault stays",
          "[drive_fault]") {
  Run r;
  r.go(10.0, [](double) { return Command{0.6, 0.0}; },
       [](double t, const sim::PlantState& p) { return t >= 5.0 ? Command{0.0, 0.0} : Command{p.v, p.omega}; });
  REQUIRE(r.fault.active());
  r.check.reset();
  r.fault.restart();
  CHECK(!r.fault.observe(r.check, 10.25, {0.0, 0.0}));
  CHECK(r.fault.active());
  // A bridge restart while moving (the bridge stopped the robot): nothing in flight, no fault.
  Run b;
  b.go(5.0, [](double) { return Command{0.6, 0.0}; });
  b.check.reset();
  b.fault.restart();
  for (double t = 5.25; t < 8.0; t += 0.25) CHECK(!b.fault.observe(b.check, t, {0.0, 0.0}));
  CHECK(!b.fault.active());
}
