// Robot-link protocol v1: the line codec, without sockets (README, "Protocol v1").
//
//   bridge -> nmpcd   STATUS <t> <x> <y> <theta> <v> <omega>
//                     SCAN <t> <x> <y> <theta> <lx> <ly> <ltheta> <a0> <da> <n> <r1> ... <rn>
//                       (only after SUBSCRIBE scan on the connection)
//   nmpcd  -> bridge  HELLO nmpcd 1 | CMD <t> <v> <omega> | SKIP <t> | STOP <reason> [<t>] | ERR <reason> <text>
//                     SUBSCRIBE scan (after HELLO, by an nmpcd with a perception section)
//
// A STOP that answers a STATUS carries that STATUS's t; one nmpcd sends of its
// own accord (operator stop while idle, stale, bad status, shutdown) carries none.
//
// ASCII lines ending in LF (a CR before it is dropped), at most 256 bytes with
// the LF (a SCAN line: 8192), fields separated by spaces, C-locale numbers (no
// NaN, Inf, hex, junk); a SCAN range may be "-": no return.
#pragma once

#include <cstddef>
#include <optional>
#include <string>
#include <string_view>
#include <variant>
#include <vector>

namespace nmpc::protocol {

constexpr std::size_t kMaxLine = 256;  // bytes, including the LF
constexpr const char* kHello = "HELLO nmpcd 1\n";
// A SCAN line's bound (181 rays in mm-resolution metres need ~1.3 KB) and its rays'.
constexpr std::size_t kMaxScanLine = 8192;
constexpr std::size_t kMaxScanRays = 1081;
constexpr const char* kSubscribeScan = "SUBSCRIBE scan\n";

struct Status {
  double t, x, y, theta, v, omega;
  std::string t_text;  // t as sent, echoed verbatim in the CMD
};
struct Cmd {
  double t, v, omega;
};
// The reply to a STATUS overtaken by a newer one before it was answered: no new
// command for it (keep the last one under the bridge's own deadline); not a stop.
struct Skip {
  double t;
};
// t: the STATUS it answers; none: unsolicited (answers no STATUS, the robot brakes).
struct Stop {
  std::string reason;
  std::optional<double> t;
};
struct Hello {
  std::string peer;
  int version;
};
// Why a line was rejected: a one-word reason and a human-readable text.
struct Invalid {
  std::string reason, text;
};
struct Empty {};
// One laser scan: robot time t, the robot's pose at t (as STATUS), the laser's
// pose on the robot, the first ray's angle and the angle between rays (rad, in
// the laser's frame, counter-clockwise), ranges in m (NaN: no return, "-").
struct Scan {
  double t, x, y, theta, lx, ly, ltheta, a0, da;
  std::vector<double> ranges;
};
// nmpcd asks for a stream ("scan"): a bridge sends nothing of it unasked.
struct Subscribe {
  std::string what;
};

using BridgeMessage = std::variant<Empty, Status, Scan, Invalid>;
using NmpcdMessage = std::variant<Empty, Hello, Cmd, Skip, Stop, Subscribe, Invalid>;

// A line as read (without LF, CR dropped), bridge -> nmpcd.
BridgeMessage parse_bridge_line(std::string_view line);
// nmpcd -> bridge (used by the fake robot and the tests).
NmpcdMessage parse_nmpcd_line(std::string_view line);

// Strict C-locale number: optional sign, digits, optional fraction and exponent.
std::optional<double> parse_number(std::string_view field);

std::string format_status(const Status& s);
// CMD echoing the STATUS's t exactly as it was sent.
std::string format_cmd(std::string_view t_text, double v, double omega);
// SKIP echoing the overtaken STATUS's t exactly as it was sent.
std::string format_skip(std::string_view t_text);
// STOP answering the STATUS whose t was sent as t_text; empty t_text: unsolicited.
std::string format_stop(std::string_view reason, std::string_view t_text = {});
std::string format_err(std::string_view reason, std::string_view text);
// Ranges to the mm ("-" for NaN / inf / negative: no return).
std::string format_scan(const Scan& s);

// Splits a byte stream into lines, never holding more than max_line bytes
// (the LF included). A line longer than that is reported once as too long and
// skipped up to its LF. The one line splitter: the robot link (kMaxLine) and
// the control API (64 KiB) both use it.
class LineBuffer {
 public:
  explicit LineBuffer(std::size_t max_line = kMaxLine) : max_line_(max_line) {}
  std::size_t max_line() const { return max_line_; }
  struct Line {
    std::string text;       // without LF / CR
    bool too_long = false;  // the line exceeded kMaxLine; text is empty
  };
  // Feed bytes; complete lines are passed to on_line(const Line&).
  template <class F>
  void feed(const char* data, std::size_t n, F&& on_line) {
    for (std::size_t i = 0; i < n; ++i) {
      const char c = data[i];
      if (c == '\n') {
        if (discarding_) {
          discarding_ = false;
        } else {
          if (!buf_.empty() && buf_.back() == '\r') buf_.pop_back();
          line_.text = buf_;
          line_.too_long = false;
          on_line(static_cast<const Line&>(line_));
        }
        buf_.clear();
      } else if (!discarding_) {
        if (buf_.size() + 1 >= max_line_) {  // no room for this byte and the LF
          discarding_ = true;
          buf_.clear();
          line_.text.clear();
          line_.too_long = true;
          on_line(static_cast<const Line&>(line_));
        } else {
          buf_.push_back(c);
        }
      }
    }
  }
  std::size_t pending() const { return buf_.size(); }
  void clear() {
    buf_.clear();
    discarding_ = false;
  }

 private:
  std::size_t max_line_;
  std::string buf_;
  Line line_;
  bool discarding_ = false;
};

}  // namespace nmpc::protocol
