// Protocol v1 codec: what is a valid STATUS, and the bounded line splitter.
#include <catch2/catch.hpp>

#include <cmath>
#include <limits>

#include "protocol/robot_link.hpp"

using namespace nmpc::protocol;

namespace {
std::string reason_of(const std::string& line) {
  const BridgeMessage m = parse_bridge_line(line);
  if (const auto* i = std::get_if<Invalid>(&m)) return i->reason;
  return std::holds_alternative<Status>(m) ? "status" : "empty";
}
}  // namespace

TEST_CASE("A valid STATUS parses to its six numbers and keeps t's text") {
  const BridgeMessage m = parse_bridge_line("STATUS 12.5 -2.5 1e-3 3.3 +0.25 -.5");
  REQUIRE(std::holds_alternative<Status>(m));
  const Status& s = std::get<Status>(m);
  CHECK(s.t == 12.5);
  CHECK(s.x == -2.5);
  CHECK(s.y == 1e-3);
  CHECK(s.theta == 3.3);
  CHECK(s.v == 0.25);
  CHECK(s.omega == -0.5);
  CHECK(s.t_text == "12.5");
  CHECK(format_cmd(s.t_text, 0.3, -0.1) == "CMD 12.5 0.3 -0.1\n");
  CHECK(reason_of("STATUS  1   2 3 4 5 6 ") == "status");  // repeated spaces are separators
}

TEST_CASE("Every malformed-line class is rejected with its reason") {
  CHECK(reason_of("") == "empty");
  CHECK(reason_of("   ") == "empty");
  CHECK(reason_of("HELLO 1 2") == "unknown");
  CHECK(reason_of("status 1 2 3 4 5 6") == "unknown");  // case matters
  CHECK(reason_of("STATUS 1 2 3 4 5") == "fields");
  CHECK(reason_of("STATUS 1 2 3 4 5 6 7") == "fields");
  for (const char* bad : {"nan", "NaN", "inf", "-Inf", "0x1p3", "1.0abc", "1,5", "1e", "--1", ".", "1e999", "+", "1..2"})
    CHECK(reason_of(std::string("STATUS 1 2 3 4 5 ") + bad) == "number");
  CHECK(reason_of("STATUS 1 2 3 4 5 6\x01") == "binary");
  CHECK(reason_of("STATUS 1 2 3 4 5 \xff") == "binary");
  CHECK(reason_of("STATUS\t1 2 3 4 5 6") == "binary");  // only spaces separate fields
}

TEST_CASE("parse_number accepts C-locale decimal and exponent forms only") {
  CHECK(parse_number("-2.5") == -2.5);
  CHECK(parse_number("1e-3") == 1e-3);
  CHECK(parse_number("5.") == 5.0);
  CHECK(parse_number("1E+2") == 100.0);
  CHECK(!parse_number(""));
  CHECK(!parse_number(" 1"));
  CHECK(!parse_number("1 "));
  CHECK(!parse_number(std::string(70, '1')));
}

TEST_CASE("LineBuffer splits lines, drops CR, and bounds line length") {
  LineBuffer b;
  std::vector<LineBuffer::Line> got;
  auto collect = [&](const LineBuffer::Line& l) { got.push_back(l); };
  const std::string in = "STATUS 1 2 3 4 5 6\r\nSTA";
  b.feed(in.data(), in.size(), collect);
  REQUIRE(got.size() == 1);
  CHECK(got[0].text == "STATUS 1 2 3 4 5 6");
  CHECK(b.pending() == 3);
  const std::string rest = "TUS 2 2 3 4 5 6\n";
  b.feed(rest.data(), rest.size(), collect);
  REQUIRE(got.size() == 2);
  CHECK(got[1].text == "STATUS 2 2 3 4 5 6");

  // 255 bytes + LF is the longest line; 256 + LF is too long, reported once,
  // and the bytes up to its LF are skipped.
  got.clear();
  const std::string ok(255, 'a'), too(1000000, 'b');
  const std::string s = ok + "\n" + too + "\nSTATUS 3 1 1 1 1 1\n";
  b.feed(s.data(), s.size(), collect);
  REQUIRE(got.size() == 3);
  CHECK(got[0].text == ok);
  CHECK(got[1].too_long);
  CHECK(got[2].text == "STATUS 3 1 1 1 1 1");
  CHECK(b.pending() == 0);
}

TEST_CASE("One line splitter, any bound: the control API's 64 KiB and a tiny one hold at most their bound") {
  for (const std::size_t bound : {std::size_t{8}, std::size_t{64 * 1024}}) {
    LineBuffer b(bound);
    CHECK(b.max_line() == bound);
    std::vector<LineBuffer::Line> got;
    const std::string ok(bound - 2, 'a'), too(bound, 'b');  // ok + CR + LF is bound bytes
    const std::string s = ok + "\r\n" + too + "\n" + too + too + "\nend\n";
    std::size_t most = 0;
    for (char c : s) {  // byte by byte: the worst segmentation
      b.feed(&c, 1, [&](const LineBuffer::Line& l) { got.push_back(l); });
      most = std::max(most, b.pending());
    }
    INFO("bound " << bound);
    CHECK(most < bound);
    REQUIRE(got.size() == 4);
    CHECK(got[0].text == ok);  // CR dropped
    CHECK(got[1].too_long);
    CHECK(got[2].too_long);
    CHECK(got[3].text == "end");
  }
}

TEST_CASE("Replies are well-formed single lines") {
  CHECK(format_stop("stale") == "STOP stale\n");
  const std::string e = format_err("number", std::string(500, 'x') + "\x01");
  CHECK(e.size() <= kMaxLine);
  CHECK(e.back() == '\n');
  CHECK(e.rfind("ERR number ", 0) == 0);
  CHECK(e.find('\x01') == std::string::npos);
  const NmpcdMessage m = parse_nmpcd_line("CMD 12.5 0.3 -0.1");
  REQUIRE(std::holds_alternative<Cmd>(m));
  CHECK(std::get<Cmd>(m).omega == -0.1);
  CHECK(std::holds_alternative<Stop>(parse_nmpcd_line("STOP bad_status")));
  CHECK_FALSE(std::get<Stop>(parse_nmpcd_line("STOP bad_status")).t);
}

TEST_CASE("A STOP says which STATUS it answers: its t, echoed verbatim (an unsolicited one has none)") {
  CHECK(format_stop("operator", "12.250000") == "STOP operator 12.250000\n");
  CHECK(format_stop("operator") == "STOP operator\n");
  const NmpcdMessage answer = parse_nmpcd_line("STOP operator 12.250000");
  REQUIRE(std::holds_alternative<Stop>(answer));
  CHECK(std::get<Stop>(answer).reason == "operator");
  REQUIRE(std::get<Stop>(answer).t);
  CHECK(*std::get<Stop>(answer).t == 12.25);
  const NmpcdMessage unasked = parse_nmpcd_line("STOP stale");
  REQUIRE(std::holds_alternative<Stop>(unasked));
  CHECK_FALSE(std::get<Stop>(unasked).t);
  // The t follows the number grammar; nothing after it.
  for (const char* bad : {"STOP operator nan", "STOP operator 1 2", "STOP operator 0x10", "STOP 12.5"})
    CHECK(std::holds_alternative<Invalid>(parse_nmpcd_line(bad)));
  // A bridge that reads only the first two words still sees STOP and the reason.
  const std::string line = format_stop("operator", "12.250000");
  CHECK(line.rfind("STOP operator ", 0) == 0);
  CHECK(line.find(' ', 5) == std::string("STOP operator").size());
  // SKIP answers an overtaken STATUS: its t echoed verbatim, and it is not a Stop.
  CHECK(format_skip("12.50") == "SKIP 12.50\n");
  const NmpcdMessage skip = parse_nmpcd_line("SKIP 12.50");
  REQUIRE(std::holds_alternative<Skip>(skip));
  CHECK(std::get<Skip>(skip).t == 12.5);
  CHECK(std::holds_alternative<Invalid>(parse_nmpcd_line("SKIP")));
  CHECK(std::holds_alternative<Invalid>(parse_nmpcd_line("SKIP nan")));
  CHECK(std::holds_alternative<Hello>(parse_nmpcd_line("HELLO nmpcd 1")));
  CHECK(std::get<Hello>(parse_nmpcd_line("HELLO nmpcd 12")).version == 12);
  // The version is a whole number: no double cast (1e300 to int is undefined behaviour).
  for (const char* bad : {"HELLO nmpcd 1e300", "HELLO nmpcd 1.5", "HELLO nmpcd -1", "HELLO nmpcd 1234567890"})
    CHECK(std::holds_alternative<Invalid>(parse_nmpcd_line(bad)));
}

TEST_CASE("A SCAN parses to its header and ranges, '-' as no return, format_scan writes what parses back") {
  const BridgeMessage m = parse_bridge_line("SCAN 3.5 1 -2 0.5 0.2 0 0 -1.5707963 0.017453293 4 1.25 - 0 7.5");
  REQUIRE(std::holds_alternative<Scan>(m));
  const Scan& s = std::get<Scan>(m);
  CHECK(s.t == 3.5);
  CHECK(s.x == 1);
  CHECK(s.y == -2);
  CHECK(s.theta == 0.5);
  CHECK(s.lx == 0.2);
  CHECK(s.a0 == Approx(-M_PI / 2));
  REQUIRE(s.ranges.size() == 4);
  CHECK(s.ranges[0] == 1.25);
  CHECK(std::isnan(s.ranges[1]));
  CHECK(s.ranges[2] == 0.0);
  CHECK(s.ranges[3] == 7.5);
  Scan big{12.25, 1, 2, 3, 0.2, 0, 0, -M_PI / 2, M_PI / 180, std::vector<double>(181, 9.999)};
  big.ranges[5] = std::numeric_limits<double>::quiet_NaN();
  big.ranges[6] = std::numeric_limits<double>::infinity();
  big.ranges[7] = -1.0;
  const std::string line = format_scan(big);
  CHECK(line.size() > kMaxLine);  // 181 rays do not fit the STATUS limit
  CHECK(line.size() < kMaxScanLine);
  const BridgeMessage back = parse_bridge_line(line.substr(0, line.size() - 1));
  REQUIRE(std::holds_alternative<Scan>(back));
  const Scan& b = std::get<Scan>(back);
  REQUIRE(b.ranges.size() == 181);
  CHECK(b.ranges[0] == Approx(9.999));
  CHECK(std::isnan(b.ranges[5]));
  CHECK(std::isnan(b.ranges[6]));
  CHECK(std::isnan(b.ranges[7]));
  CHECK(b.da == Approx(M_PI / 180));
}

TEST_CASE("A bad SCAN names its fault, a long line that is not a SCAN is too long, SUBSCRIBE parses") {
  CHECK(reason_of("SCAN 1 0 0 0 0 0 0 -1 0.01 2 1 nan") == "scan_range");
  CHECK(reason_of("SCAN 1 0 0 0 0 0 0 -1 0.01 2 1 -0.5") == "scan_range");
  CHECK(reason_of("SCAN 1 0 0 0 0 0 0 -1 0.01 2 1 1e999") == "scan_range");
  CHECK(reason_of("SCAN 1 0 0 0 0 0 0 -1 0.01 3 1 1") == "scan_fields");
  CHECK(reason_of("SCAN 1 0 0 0 0 0 0 -1 0.01 0") == "scan_fields");
  CHECK(reason_of("SCAN 1 0 0 0 0 0 0 -1 0.01 1.5 1 1") == "scan_fields");
  CHECK(reason_of("SCAN 1 0 0 0 0 0 0 -1 0.01 99999 1") == "scan_fields");
  CHECK(reason_of("SCAN 1 0 0 0 0 0 0 -1 0 2 1 1") == "scan_fields");
  CHECK(reason_of("SCAN 1 0 0 0 0 0 0 -1 7 2 1 1") == "scan_fields");  // (n - 1) da beyond 2 pi
  CHECK(reason_of("SCAN 1 0 0 0") == "scan_fields");
  CHECK(reason_of("SCAN nan 0 0 0 0 0 0 -1 0.01 2 1 1") == "scan_number");
  CHECK(reason_of("STATUS 1 2 3 4 5 " + std::string(300, '6')) == "too_long");
  CHECK(reason_of("FOO " + std::string(300, '6')) == "too_long");
  const NmpcdMessage sub = parse_nmpcd_line("SUBSCRIBE scan");
  REQUIRE(std::holds_alternative<Subscribe>(sub));
  CHECK(std::get<Subscribe>(sub).what == "scan");
  CHECK(std::string(kSubscribeScan) == "SUBSCRIBE scan\n");
  CHECK(std::holds_alternative<Invalid>(parse_nmpcd_line("SUBSCRIBE")));
}
