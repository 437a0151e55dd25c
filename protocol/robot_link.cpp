#include "protocol/robot_link.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <limits>
#include <vector>

namespace nmpc::protocol {
namespace {

std::vector<std::string_view> split(std::string_view line) {
  std::vector<std::string_view> out;
  std::size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && line[i] == ' ') ++i;
    const std::size_t start = i;
    while (i < line.size() && line[i] != ' ') ++i;
    if (i > start) out.push_back(line.substr(start, i - start));
  }
  return out;
}

bool printable_ascii(std::string_view line) {
  for (unsigned char c : line)
    if (c < 0x20 || c > 0x7e) return false;
  return true;
}

std::string clip_text(std::string_view s) {
  std::string out(s.substr(0, 40));
  for (char& c : out)
    if (static_cast<unsigned char>(c) < 0x20 || static_cast<unsigned char>(c) > 0x7e) c = '?';
  return out;
}

bool is_word(std::string_view w) {
  if (w.empty()) return false;
  for (char c : w)
    if (!((c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_'))
      return false;
  return true;
}

}  // namespace

namespace {

BridgeMessage parse_scan(const std::vector<std::string_view>& f) {
  static const char* names[10] = {"t", "x", "y", "theta", "lx", "ly", "ltheta", "a0", "da", "n"};
  if (f.size() < 11)
    return Invalid{"scan_fields", "SCAN needs t x y theta lx ly ltheta a0 da n and n ranges, got " +
                                      std::to_string(f.size() - 1) + " fields"};
  double v[10];
  for (int i = 0; i < 10; ++i) {
    const auto n = parse_number(f[i + 1]);
    if (!n) return Invalid{"scan_number", std::string("SCAN: bad number for ") + names[i] + ": '" + clip_text(f[i + 1]) + "'"};
    v[i] = *n;
  }
  if (!(v[9] >= 1 && v[9] <= kMaxScanRays && v[9] == std::floor(v[9])))
    return Invalid{"scan_fields", "SCAN: n = " + clip_text(f[10]) + " must be a whole number in [1, " +
                                      std::to_string(kMaxScanRays) + "]"};
  const std::size_t n = static_cast<std::size_t>(v[9]);
  if (f.size() != 11 + n)
    return Invalid{"scan_fields", "SCAN: n = " + std::to_string(n) + " but " + std::to_string(f.size() - 11) + " ranges"};
  if (!(std::fabs(v[8]) > 0.0 && std::fabs(v[8]) * static_cast<double>(n - 1) <= 2.0 * M_PI + 1e-6))
    return Invalid{"scan_fields", "SCAN: da = " + clip_text(f[9]) + " must be non-zero, (n - 1) |da| at most 2 pi"};
  Scan s{v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7], v[8], {}};
  s.ranges.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    const std::string_view r = f[11 + i];
    if (r == "-") {
      s.ranges[i] = std::numeric_limits<double>::quiet_NaN();
      continue;
    }
    const auto x = parse_number(r);
    if (!x || *x < 0.0)
      return Invalid{"scan_range", "SCAN: range " + std::to_string(i + 1) + " '" + clip_text(r) +
                                       "' is not a number >= 0 or '-'"};
    s.ranges[i] = *x;
  }
  return s;
}

}  // namespace

std::optional<double> parse_number(std::string_view f) {
  // Grammar: [+-] digits [. digits] | [+-] . digits, then optional [eE] [+-] digits.
  std::size_t i = 0;
  if (i < f.size() && (f[i] == '+' || f[i] == '-')) ++i;
  std::size_t int_digits = 0, frac_digits = 0;
  while (i < f.size() && f[i] >= '0' && f[i] <= '9') ++i, ++int_digits;
  if (i < f.size() && f[i] == '.') {
    ++i;
    while (i < f.size() && f[i] >= '0' && f[i] <= '9') ++i, ++frac_digits;
  }
  if (int_digits + frac_digits == 0) return std::nullopt;
  if (i < f.size() && (f[i] == 'e' || f[i] == 'E')) {
    ++i;
    if (i < f.size() && (f[i] == '+' || f[i] == '-')) ++i;
    std::size_t exp_digits = 0;
    while (i < f.size() && f[i] >= '0' && f[i] <= '9') ++i, ++exp_digits;
    if (exp_digits == 0) return std::nullopt;
  }
  if (i != f.size() || f.size() > 64) return std::nullopt;
  char buf[72];
  std::copy(f.begin(), f.end(), buf);
  buf[f.size()] = '\0';
  // The grammar above admits only C-locale decimal/exponent text, so strtod's
  // locale dependence (decimal comma) cannot bite: nmpcd never calls setlocale.
  const double v = std::strtod(buf, nullptr);
  if (!std::isfinite(v)) return std::nullopt;  // overflow, e.g. 1e999
  return v;
}

BridgeMessage parse_bridge_line(std::string_view line) {
  if (line.empty()) return Empty{};
  if (!printable_ascii(line)) return Invalid{"binary", "line has non-printable or non-ASCII bytes"};
  const auto f = split(line);
  if (f.empty()) return Empty{};
  if (f[0] == "SCAN") return parse_scan(f);
  if (line.size() >= kMaxLine) return Invalid{"too_long", "line longer than 256 bytes"};
  if (f[0] != "STATUS") return Invalid{"unknown", "unknown message '" + clip_text(f[0]) + "'"};
  if (f.size() != 7)
    return Invalid{"fields", "STATUS needs 6 numbers (t x y theta v omega), got " + std::to_string(f.size() - 1)};
  static const char* names[6] = {"t", "x", "y", "theta", "v", "omega"};
  double v[6];
  for (int i = 0; i < 6; ++i) {
    const auto n = parse_number(f[i + 1]);
    if (!n) return Invalid{"number", std::string("bad number for ") + names[i] + ": '" + clip_text(f[i + 1]) + "'"};
    v[i] = *n;
  }
  return Status{v[0], v[1], v[2], v[3], v[4], v[5], std::string(f[1])};
}

NmpcdMessage parse_nmpcd_line(std::string_view line) {
  if (line.empty()) return Empty{};
  if (!printable_ascii(line)) return Invalid{"binary", "non-printable bytes"};
  const auto f = split(line);
  if (f.empty()) return Empty{};
  if (f[0] == "HELLO" && f.size() == 3) {
    // The version is a whole number of at most 9 digits (no double cast: 1e300 is not a version).
    const std::string_view ver = f[2];
    if (!ver.empty() && ver.size() <= 9 && std::all_of(ver.begin(), ver.end(), [](char c) { return c >= '0' && c <= '9'; })) {
      int n = 0;
      for (char c : ver) n = 10 * n + (c - '0');
      return Hello{std::string(f[1]), n};
    }
  } else if (f[0] == "CMD" && f.size() == 4) {
    const auto t = parse_number(f[1]), v = parse_number(f[2]), w = parse_number(f[3]);
    if (t && v && w) return Cmd{*t, *v, *w};
  } else if (f[0] == "SKIP" && f.size() == 2) {
    if (const auto t = parse_number(f[1])) return Skip{*t};
  } else if (f[0] == "STOP" && (f.size() == 2 || f.size() == 3) && is_word(f[1])) {
    if (f.size() == 2) return Stop{std::string(f[1]), std::nullopt};
    if (const auto t = parse_number(f[2])) return Stop{std::string(f[1]), *t};
  } else if (f[0] == "SUBSCRIBE" && f.size() == 2 && is_word(f[1])) {
    return Subscribe{std::string(f[1])};
  } else if (f[0] == "ERR" && f.size() >= 2) {
    return Invalid{std::string(f[1]), std::string(line.substr(std::min(line.size(), line.find(f[1]) + f[1].size())))};
  }
  return Invalid{"unknown", "unexpected line '" + clip_text(line) + "'"};
}

std::string format_status(const Status& s) {
  char buf[kMaxLine];
  std::snprintf(buf, sizeof buf, "STATUS %.10g %.9g %.9g %.9g %.9g %.9g\n", s.t, s.x, s.y, s.theta, s.v, s.omega);
  return buf;
}

std::string format_cmd(std::string_view t_text, double v, double omega) {
  char buf[kMaxLine];
  std::snprintf(buf, sizeof buf, "CMD %.*s %.9g %.9g\n", static_cast<int>(t_text.size()), t_text.data(), v, omega);
  return buf;
}

std::string format_skip(std::string_view t_text) { return "SKIP " + std::string(t_text) + "\n"; }

std::string format_stop(std::string_view reason, std::string_view t_text) {
  std::string line = "STOP " + std::string(reason);
  if (!t_text.empty()) line += " " + std::string(t_text);
  return line + "\n";
}

std::string format_err(std::string_view reason, std::string_view text) {
  std::string line = "ERR " + std::string(reason) + " " + std::string(text.substr(0, kMaxLine));
  for (char& c : line)
    if (static_cast<unsigned char>(c) < 0x20 || static_cast<unsigned char>(c) > 0x7e) c = '?';
  if (line.size() > kMaxLine - 1) line.resize(kMaxLine - 1);
  return line + "\n";
}

std::string format_scan(const Scan& s) {
  char buf[192];
  std::snprintf(buf, sizeof buf, "SCAN %.10g %.9g %.9g %.9g %.6g %.6g %.6g %.9g %.9g %zu", s.t, s.x, s.y, s.theta, s.lx,
                s.ly, s.ltheta, s.a0, s.da, s.ranges.size());
  std::string line = buf;
  for (double r : s.ranges) {
    if (std::isfinite(r) && r >= 0.0) {
      std::snprintf(buf, sizeof buf, " %.3f", r);
      line += buf;
    } else {
      line += " -";
    }
  }
  return line + "\n";
}

}  // namespace nmpc::protocol
