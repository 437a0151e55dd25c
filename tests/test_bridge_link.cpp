// The bridge's protocol side (bridge/link.*) against a scripted nmpcd over real TCP:
// STATUS out, CMD / SKIP / STOP in, the reply timeout, the hold time, disconnects.
// No ARIA: the drive is a recorder.
#include <catch2/catch.hpp>

#include <boost/asio.hpp>

#include <future>
#include <mutex>
#include <thread>

#include "bridge/link.hpp"
#include "bridge/period.hpp"
#include "tests/integration/harness.hpp"

using namespace nmpc;
using namespace std::chrono_literals;
using it::Conn;

namespace {

struct Recorder : bridge::Drive {
  std::mutex m;
  std::vector<std::string> log;  // "cmd v w" / "stop why"
  double v = 0, w = 0;
  void command(double v_mps, double omega) override {
    std::lock_guard<std::mutex> l(m);
    v = v_mps, w = omega;
    log.push_back("cmd " + std::to_string(v_mps) + " " + std::to_string(omega));
  }
  void stop(const std::string& why) override {
    std::lock_guard<std::mutex> l(m);
    v = w = 0;
    log.push_back("stop " + why);
  }
  std::string last() {
    std::lock_guard<std::mutex> l(m);
    return log.empty() ? "" : log.back();
  }
  std::size_t size() {
    std::lock_guard<std::mutex> l(m);
    return log.size();
  }
  // Waits until the log has more than n entries; returns the newest.
  std::string after(std::size_t n, std::chrono::milliseconds timeout = 2s) {
    const auto end = std::chrono::steady_clock::now() + timeout;
    while (size() <= n && std::chrono::steady_clock::now() < end) std::this_thread::sleep_for(2ms);
    return last();
  }
};

// The link on its own io thread, a recorder as drive, and nmpcd's side as a scripted client.
struct Rig {
  boost::asio::io_context io;
  Recorder drive;
  std::unique_ptr<bridge::Link> link;
  std::thread thread;
  Conn nmpcd;

  explicit Rig(double reply_timeout_s = 0.2, double hold_s = 0.6, bool scans = false) {
    bridge::LinkSettings s;
    s.port = 0;
    s.scans = scans;
    s.reply_timeout_s = reply_timeout_s;
    s.hold_s = hold_s;
    link = std::make_unique<bridge::Link>(io, s, drive);
    thread = std::thread([this] {
      auto guard = boost::asio::make_work_guard(io);
      io.run();
    });
    nmpcd = Conn::connect(link->port(), 2s);
    REQUIRE(nmpcd.ok());
    nmpcd.send("HELLO nmpcd 1\n");
    wait_connected();
  }
  ~Rig() {
    boost::asio::post(io, [this] { link->close("test over"); });
    io.stop();
    thread.join();
  }
  void wait_connected() {
    for (int i = 0; i < 500 && counters().connections == 0; ++i) std::this_thread::sleep_for(2ms);
  }
  bridge::LinkCounters counters() {
    std::promise<bridge::LinkCounters> p;
    boost::asio::post(io, [&] { p.set_value(link->counters()); });
    return p.get_future().get();
  }
  // Publishes a sample and returns the STATUS line nmpcd read.
  std::optional<std::string> status(double t, double x = 1, double v = 0.1) {
    link->publish({t, x, 2, 0.5, v, -0.2});
    return nmpcd.line(1s);
  }
  // One exchange: the STATUS at t goes out (required), nmpcd answers `reply`;
  // returns the drive's newest entry once it has more than `seen`.
  std::string exchange(double t, const std::string& reply, std::size_t seen) {
    REQUIRE(status(t));
    nmpcd.send(reply + "\n");
    return drive.after(seen);
  }
};

}  // namespace

TEST_CASE("Bridge link: STATUS goes out, CMD comes back and drives the robot") {
  Rig r;
  const auto l = r.status(0.1, 1.25, 0.3);
  REQUIRE(l);
  const auto msg = protocol::parse_bridge_line(*l);
  const auto* s = std::get_if<protocol::Status>(&msg);
  REQUIRE(s);
  CHECK(s->t == Approx(0.1));
  CHECK(s->x == Approx(1.25));
  CHECK(s->y == Approx(2));
  CHECK(s->theta == Approx(0.5));
  CHECK(s->v == Approx(0.3));
  CHECK(s->omega == Approx(-0.2));
  r.nmpcd.send("CMD " + s->t_text + " 0.25 -0.5\n");
  CHECK(r.drive.after(0) == "cmd 0.250000 -0.500000");
  // A CMD for a STATUS never sent is not applied.
  r.nmpcd.send("CMD 99 0.5 0.5\n");
  CHECK(r.exchange(0.2, "CMD 0.2 0.1 0", 1) == "cmd 0.100000 0.000000");
  const auto c = r.counters();
  CHECK(c.statuses == 2);
  CHECK(c.cmds == 2);
  CHECK(c.late_or_unknown == 1);
  CHECK(c.missed_replies == 0);
  CHECK(c.out_of_bounds == 0);
}

TEST_CASE("Bridge link: a command outside the bounds is clipped and counted") {
  Rig r;
  CHECK(r.exchange(1, "CMD 1 5 -3", 0) == "cmd 0.600000 -0.700000");
  CHECK(r.counters().out_of_bounds == 1);
}

TEST_CASE("Bridge link: STOP stops the robot, the next CMD drives again") {
  Rig r;
  r.exchange(1, "CMD 1 0.3 0", 0);
  CHECK(r.exchange(2, "STOP operator 2", 1) == "stop STOP operator");
  CHECK(r.exchange(3, "CMD 3 0.2 0", 2) == "cmd 0.200000 0.000000");
  // Unsolicited STOP (stale, shutdown): stop at once too.
  r.nmpcd.send("STOP stale\n");
  CHECK(r.drive.after(3) == "stop STOP stale");
  const auto c = r.counters();
  CHECK(c.stops == 2);
  CHECK(c.last_stop_reason == "stale");
  CHECK(c.missed_replies == 0);
}

TEST_CASE("Bridge link: SKIP and the old STOP superseded keep the last command, within the hold time") {
  Rig r(0.2, 0.5);
  r.exchange(1, "CMD 1 0.3 0.1", 0);
  REQUIRE(r.status(2));
  r.nmpcd.send("SKIP 2\n");
  REQUIRE(r.status(3));
  r.nmpcd.send("STOP superseded\n");
  std::this_thread::sleep_for(250ms);  // past the reply timeout of both: they were answered
  CHECK(r.drive.size() == 1);
  CHECK(r.drive.v == 0.3);
  auto c = r.counters();
  CHECK(c.skips == 2);
  CHECK(c.stops == 0);
  CHECK(c.missed_replies == 0);
  // No new CMD: the last one ends after the hold time.
  CHECK(r.drive.after(1, 1s) == "stop command expired");
  CHECK(r.counters().hold_expired == 1);
}

TEST_CASE("Bridge link: a STATUS not answered by the reply timeout stops the robot") {
  Rig r(0.15, 5.0);
  r.exchange(1, "CMD 1 0.3 0", 0);
  const auto t0 = std::chrono::steady_clock::now();
  REQUIRE(r.status(2));  // nmpcd says nothing
  CHECK(r.drive.after(1, 1s) == "stop missed reply");
  const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  CHECK(ms >= 140);
  CHECK(ms < 1000);  // loose: a sanitizer build on a loaded machine
  CHECK(r.counters().missed_replies == 1);
  // The late CMD is not applied; the next STATUS is served normally.
  r.nmpcd.send("CMD 2 0.3 0\n");
  CHECK(r.exchange(3, "CMD 3 0.1 0", 2) == "cmd 0.100000 0.000000");
  CHECK(r.counters().late_or_unknown == 1);
}

TEST_CASE("Bridge link: nmpcd disconnecting stops the robot, a reconnect is served") {
  Rig r;
  r.exchange(1, "CMD 1 0.3 0", 0);
  r.nmpcd.close();
  CHECK(r.drive.after(1) == "stop nmpcd disconnected");
  // While nobody is connected, no STATUS is sent.
  r.link->publish({1.5, 0, 0, 0, 0, 0});
  r.nmpcd = Conn::connect(r.link->port(), 2s);
  REQUIRE(r.nmpcd.ok());
  for (int i = 0; i < 500 && r.counters().connections < 2; ++i) std::this_thread::sleep_for(2ms);
  const auto l = r.status(2);
  REQUIRE(l);
  CHECK(l->rfind("STATUS 2 ", 0) == 0);
  r.nmpcd.send("CMD 2 0.2 0\n");
  CHECK(r.drive.after(2) == "cmd 0.200000 0.000000");
  const auto c = r.counters();
  CHECK(c.disconnects == 1);
  CHECK(c.statuses == 2);
}

TEST_CASE("Bridge link: garbage from nmpcd is ignored and counted") {
  Rig r;
  r.nmpcd.send("ERR number bad\n" + std::string(600, 'x') + "\nCMD\nSKIP a\n");
  CHECK(r.exchange(1, "CMD 1 0.2 0", 0) == "cmd 0.200000 0.000000");
  CHECK(r.counters().bad_lines == 4);
}

TEST_CASE("Bridge STATUS schedule: every k-th SIP where dt is a multiple, the right mean otherwise") {
  auto gaps = [](double period, double sip, int sips) {
    bridge::StatusSchedule s(period, sip);
    std::vector<double> out;
    double last = -1;
    for (int i = 0; i < sips; ++i) {
      const double t = i * sip;
      if (s.due(t)) {
        if (last >= 0) out.push_back(t - last);
        last = t;
      }
    }
    return out;
  };
  for (double g : gaps(0.2, 0.1, 100)) CHECK(g == Approx(0.2));
  for (double g : gaps(0.3, 0.1, 100)) CHECK(g == Approx(0.3));
  for (double period : {0.25, 0.22}) {
    const auto g = gaps(period, 0.1, 1001);
    double sum = 0;
    for (double x : g) {
      CHECK((x == Approx(0.2) || x == Approx(0.3)));
      sum += x;
    }
    CHECK(sum / g.size() == Approx(period).epsilon(0.01));
  }
  // A stall restarts the schedule: one STATUS, not a burst.
  bridge::StatusSchedule s(0.2, 0.1);
  CHECK(s.due(0.0));
  CHECK(s.due(2.0));
  CHECK_FALSE(s.due(2.1));
  CHECK(s.due(2.2));
}

TEST_CASE("Bridge link: a second nmpcd connection replaces the first, which stops the robot") {
  Rig r;
  r.exchange(1, "CMD 1 0.3 0", 0);
  Conn second = Conn::connect(r.link->port(), 2s);
  REQUIRE(second.ok());
  CHECK(r.drive.after(1) == "stop nmpcd disconnected");
  CHECK(r.nmpcd.closed(2s));
  r.link->publish({2, 0, 0, 0, 0, 0});
  const auto l = second.line(1s);
  REQUIRE(l);
  CHECK(l->rfind("STATUS 2 ", 0) == 0);
  second.send("CMD 2 0.1 0\n");
  CHECK(r.drive.after(2) == "cmd 0.100000 0.000000");
}

TEST_CASE("Bridge link: a STOP with t answers that STATUS, and a CMD for it afterwards is late") {
  Rig r(0.15, 5.0);
  CHECK(r.exchange(1, "STOP operator 1", 0) == "stop STOP operator");
  std::this_thread::sleep_for(300ms);  // past the reply timeout: STATUS 1 was answered
  auto c = r.counters();
  CHECK(c.missed_replies == 0);
  CHECK(c.stops == 1);
  r.nmpcd.send("CMD 1 0.2 0\n");
  REQUIRE(r.status(2));  // the CMD was read before this STATUS went out
  r.nmpcd.send("CMD 2 0.1 0\n");
  CHECK(r.drive.after(1) == "cmd 0.100000 0.000000");
  c = r.counters();
  CHECK(c.late_or_unknown == 1);
  CHECK(c.cmds == 1);
}

TEST_CASE("Bridge link: an unsolicited STOP does not cost the next CMD") {
  Rig r(0.5, 5.0);
  r.exchange(1, "CMD 1 0.3 0", 0);
  // STATUS 2 is open when nmpcd stops of its own accord (no t), then answers STATUS 2.
  CHECK(r.exchange(2, "STOP operator", 1) == "stop STOP operator");
  r.nmpcd.send("CMD 2 0.2 0\n");
  CHECK(r.drive.after(2) == "cmd 0.200000 0.000000");
  const auto c = r.counters();
  CHECK(c.late_or_unknown == 0);  // before: the STOP took STATUS 2's place and its CMD was late
  CHECK(c.cmds == 2);
  CHECK(c.stops == 1);
  CHECK(c.missed_replies == 0);
}

TEST_CASE("Bridge link: a SCAN goes out only after SUBSCRIBE scan, before the STATUS, without a laser SUBSCRIBE is ignored") {
  const protocol::Scan scan{0.5, 1, 2, 0.5, 0.2, 0, 0, -1.5707963, 0.017453293, std::vector<double>(181, 3.0)};
  Rig r(0.2, 0.6, true);
  r.link->publish_scan(scan);  // not asked for yet: nothing
  auto l = r.status(0.5);
  REQUIRE(l);
  CHECK(l->rfind("STATUS 0.5 ", 0) == 0);
  r.nmpcd.send("SUBSCRIBE scan\n");
  for (int i = 0; i < 500 && !r.link->scans_wanted(); ++i) std::this_thread::sleep_for(2ms);
  REQUIRE(r.link->scans_wanted());
  r.link->publish_scan({1.0, 1, 2, 0.5, 0.2, 0, 0, -1.5707963, 0.017453293, std::vector<double>(181, 3.0)});
  l = r.status(1.0);
  REQUIRE(l);
  const auto m = protocol::parse_bridge_line(*l);
  const auto* sc = std::get_if<protocol::Scan>(&m);
  REQUIRE(sc);
  CHECK(sc->t == 1.0);
  CHECK(sc->ranges.size() == 181);
  CHECK(r.nmpcd.line(1s)->rfind("STATUS 1 ", 0) == 0);
  CHECK(r.counters().scans == 1);
  CHECK(r.counters().bad_lines == 0);

  Rig none;  // no laser: SUBSCRIBE is logged and ignored, no scan ever goes out
  none.nmpcd.send("SUBSCRIBE scan\n");
  std::this_thread::sleep_for(50ms);
  CHECK_FALSE(none.link->scans_wanted());
  none.link->publish_scan(scan);
  const auto s2 = none.status(0.7);
  REQUIRE(s2);
  CHECK(s2->rfind("STATUS 0.7", 0) == 0);
}
