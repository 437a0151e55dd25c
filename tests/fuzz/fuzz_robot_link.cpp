// libFuzzer target: arbitrary bytes from a robot bridge through the line
// splitter and the protocol-v1 parsers. Invariants: a parsed STATUS has six
// finite numbers; a parsed SCAN finite header numbers, n ranges (NaN or >= 0);
// every reply nmpcd would write is one line of at most 256 bytes.
#include <cmath>
#include <cstdint>
#include <cstdlib>

#include "protocol/robot_link.hpp"

using namespace nmpc::protocol;

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  LineBuffer lines(kMaxScanLine);  // as nmpcd's link reads (a SCAN's bound)
  // Feed in two pieces so that the split point is exercised too.
  const size_t cut = size ? data[0] % (size + 1) : 0;
  auto check = [](const LineBuffer::Line& l) {
    if (l.text.size() >= kMaxScanLine) std::abort();
    const BridgeMessage m = parse_bridge_line(l.text);
    if (const auto* s = std::get_if<Status>(&m)) {
      for (double v : {s->t, s->x, s->y, s->theta, s->v, s->omega})
        if (!std::isfinite(v)) std::abort();
      const std::string cmd = format_cmd(s->t_text, 0.1, -0.1);
      if (cmd.size() > kMaxLine || cmd.find('\n') != cmd.size() - 1) std::abort();
    } else if (const auto* sc = std::get_if<Scan>(&m)) {
      for (double v : {sc->t, sc->x, sc->y, sc->theta, sc->lx, sc->ly, sc->ltheta, sc->a0, sc->da})
        if (!std::isfinite(v)) std::abort();
      if (sc->ranges.empty() || sc->ranges.size() > kMaxScanRays) std::abort();
      for (double r : sc->ranges)
        if (!(std::isnan(r) || (std::isfinite(r) && r >= 0.0))) std::abort();
    } else if (const auto* bad = std::get_if<Invalid>(&m)) {
      const std::string err = format_err(bad->reason, bad->text);
      if (err.size() > kMaxLine || err.find('\n') != err.size() - 1) std::abort();
    }
    parse_nmpcd_line(l.text);
  };
  lines.feed(reinterpret_cast<const char*>(data), cut, check);
  lines.feed(reinterpret_cast<const char*>(data) + cut, size - cut, check);
  if (lines.pending() >= kMaxScanLine) std::abort();
  return 0;
}
