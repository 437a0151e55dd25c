#include "sim/identify.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <fstream>
#include <limits>
#include <map>
#include <sstream>
#include <tuple>

namespace nmpc::identify {

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

std::string num(double v, const char* fmt = "%.3g") {
  char b[40];
  std::snprintf(b, sizeof b, fmt, v);
  return b;
}

std::vector<std::string> split(const std::string& line) {
  std::vector<std::string> out;
  std::string cell;
  std::istringstream in(line);
  while (std::getline(in, cell, ',')) out.push_back(cell);
  if (!line.empty() && line.back() == ',') out.emplace_back();
  return out;
}

// ---- the model: one channel, integrated exactly ----------------------------

struct Params {
  double tau = 0.0;
  double inv_a = 0.0;   // 1 / acceleration limit (0: none); bounded, unlike a
  double ratio = 1.0;   // braking limit / acceleration limit, used while |x| falls
  double brake_inv() const { return inv_a / ratio; }
};

constexpr double kMaxTau = 3.0, kMaxInvA = 20.0;  // a >= 0.05
constexpr double kMaxRatio = 8.0;                 // a drive braking 8 times harder (or softer) than it accelerates

Params clamp(Params p) {
  p.tau = std::clamp(p.tau, 0.0, kMaxTau);
  p.inv_a = std::clamp(p.inv_a, 0.0, kMaxInvA);
  p.ratio = std::clamp(p.ratio, 1.0 / kMaxRatio, kMaxRatio);
  return p;
}

// The time spent at each limit (s).
struct Limited {
  double accel = 0.0, brake = 0.0;
};

// dx/dt = clamp((u - x) / tau, -lim, lim) over h seconds, lim the braking
// limit while |x| falls (x and u - x of opposite signs) and the acceleration
// limit otherwise. Exact with tau = 0 (ramps); with a lag, the exponential
// once within the band is not cut again where x crosses zero.
double advance(double x, double u, const Params& p, double h, Limited& limited) {
  for (int phase = 0; phase < 3 && h > 0.0; ++phase) {
    const double e = u - x;
    const double s = e > 0.0 ? 1.0 : -1.0;
    const bool braking = x * e < 0.0;
    const double inv = braking ? p.brake_inv() : p.inv_a;
    const double a = inv > 0.0 ? 1.0 / inv : kInf;
    const double band = a * p.tau;  // within it the lag is slower than the limit
    if (!(std::fabs(e) > band)) break;
    double ramp = (std::fabs(e) - band) / a;  // time to reach the band
    // Braking, the rate changes where x reaches zero (before the band: the target is beyond it).
    const bool to_zero = braking && std::fabs(x) < std::fabs(e) - band;
    if (to_zero) ramp = std::fabs(x) / a;
    double& at = braking ? limited.brake : limited.accel;
    if (h <= ramp) {
      at += h;
      return x + s * a * h;
    }
    at += ramp;
    x = to_zero ? 0.0 : u - s * band;
    h -= ramp;
    if (!to_zero) break;
  }
  if (h <= 0.0) return x;
  return p.tau > 0.0 ? u + (x - u) * std::exp(-h / p.tau) : u;
}

enum Channel { kV = 0, kOmega = 1 };

double measured(const Run& r, Channel c, std::size_t k) { return c == kV ? r.v[k] : r.omega[k]; }
double command(const Run::Command& u, Channel c) { return c == kV ? u.v : u.omega; }

struct Fit {
  double sse = 0.0;
  double limited_s = 0.0;        // at a limit (accelerating or braking)
  double brake_limited_s = 0.0;  // of it at the braking limit
  int n = 0;
};

// `skip[block]`: samples of that block do not count (jackknife).
struct Data {
  const Log* log;
  std::vector<std::vector<int>> block;  // per run, per sample
  int skip = -1;
};

Fit simulate(const Data& data, Channel c, double d, const Params& p) {
  Fit f;
  Limited lim;
  for (std::size_t ri = 0; ri < data.log->runs.size(); ++ri) {
    const Run& r = data.log->runs[ri];
    double t = r.t[0], x = measured(r, c, 0);
    double u = x;  // before the first command acts the drive is taken to hold its speed
    std::size_t e = 0;
    for (std::size_t k = 1; k < r.t.size(); ++k) {
      while (e < r.commands.size() && r.commands[e].t + d <= r.t[k]) {
        const double te = std::max(t, r.commands[e].t + d);
        x = advance(x, u, p, te - t, lim);
        t = te;
        u = command(r.commands[e], c);
        ++e;
      }
      x = advance(x, u, p, r.t[k] - t, lim);
      t = r.t[k];
      if (data.block[ri][k] == data.skip) continue;
      const double res = measured(r, c, k) - x;
      f.sse += res * res;
      ++f.n;
    }
  }
  f.limited_s = lim.accel + lim.brake;
  f.brake_limited_s = lim.brake;
  return f;
}

// Nelder-Mead over (tau, 1/a) inside the bounds, from the best of a coarse grid.
// ratio: the braking limit over the acceleration limit, held.
std::pair<Params, Fit> fit_channel(const Data& data, Channel c, double d, double ratio = 1.0) {
  auto with_ratio = [&](Params p) {
    p.ratio = ratio;
    return clamp(p);
  };
  auto cost = [&](const Params& p) { return simulate(data, c, d, with_ratio(p)).sse; };
  const double taus[] = {0.0, 0.05, 0.1, 0.2, 0.35, 0.5, 0.8, 1.2};
  const double accels[] = {0.1, 0.2, 0.35, 0.5, 0.8, 1.2, 2.0, 3.5, 6.0, kInf};
  Params best;
  double best_cost = kInf;
  for (double tau : taus)
    for (double a : accels) {
      const Params p{tau, std::isfinite(a) ? 1.0 / a : 0.0};
      const double j = cost(p);
      if (j < best_cost) best_cost = j, best = p;
    }
  std::array<Params, 3> s{best, clamp({best.tau + 0.05, best.inv_a}),
                          clamp({best.tau, best.inv_a > 0 ? best.inv_a * 1.3 : 0.1})};
  std::array<double, 3> j{best_cost, cost(s[1]), cost(s[2])};
  for (int it = 0; it < 300; ++it) {
    std::array<int, 3> o{0, 1, 2};
    std::sort(o.begin(), o.end(), [&](int a, int b) { return j[a] < j[b]; });
    const Params& lo = s[o[0]];
    const Params& mid = s[o[1]];
    const Params hi = s[o[2]];
    if (std::fabs(j[o[2]] - j[o[0]]) <= 1e-12 * (1.0 + j[o[0]]) &&
        std::fabs(hi.tau - lo.tau) + std::fabs(hi.inv_a - lo.inv_a) < 1e-6)
      break;
    const Params cen{0.5 * (lo.tau + mid.tau), 0.5 * (lo.inv_a + mid.inv_a)};
    auto along = [&](double k) { return clamp({cen.tau + k * (hi.tau - cen.tau), cen.inv_a + k * (hi.inv_a - cen.inv_a)}); };
    const Params r = along(-1.0);
    const double jr = cost(r);
    if (jr < j[o[0]]) {
      const Params ex = along(-2.0);
      const double je = cost(ex);
      s[o[2]] = je < jr ? ex : r;
      j[o[2]] = std::min(je, jr);
    } else if (jr < j[o[1]]) {
      s[o[2]] = r, j[o[2]] = jr;
    } else {
      const Params ct = along(jr < j[o[2]] ? -0.5 : 0.5);
      const double jc = cost(ct);
      if (jc < std::min(jr, j[o[2]])) {
        s[o[2]] = ct, j[o[2]] = jc;
      } else {  // shrink toward the best
        for (int q : {o[1], o[2]}) {
          s[q] = clamp({0.5 * (s[q].tau + lo.tau), 0.5 * (s[q].inv_a + lo.inv_a)});
          j[q] = cost(s[q]);
        }
      }
    }
  }
  const int b = static_cast<int>(std::min_element(j.begin(), j.end()) - j.begin());
  const Params p = with_ratio(s[b]);
  return {p, simulate(data, c, d, p)};
}

// The braking limit: the lag and the acceleration limit fitted with it tied
// (ratio 1), then a golden section over the ratio b / a in [1/kMaxRatio,
// kMaxRatio] (on its logarithm: a drive may brake softer than it accelerates),
// the lag and the acceleration limit again with that ratio held, and the
// ratio, in turn until the ratio settles (a braking limit fitted as tied is
// absorbed by the lag and the dead time: the fit with the ratio is another optimum).
std::pair<Params, Fit> fit_brake(const Data& data, Channel c, double d) {
  auto [p, f] = fit_channel(data, c, d);
  if (!(p.inv_a > 0.0)) return {p, f};  // no limit: nothing to brake at
  auto golden_ratio = [&](const Params& base) {
    auto cost = [&](double log_r) {
      Params q = base;
      q.ratio = std::exp(log_r);
      return simulate(data, c, d, clamp(q)).sse;
    };
    const double g = 0.5 * (std::sqrt(5.0) - 1.0);
    double a = -std::log(kMaxRatio), b = std::log(kMaxRatio);
    double x1 = b - g * (b - a), x2 = a + g * (b - a), j1 = cost(x1), j2 = cost(x2);
    for (int it = 0; it < 36; ++it) {
      if (j1 < j2) b = x2, x2 = x1, j2 = j1, x1 = b - g * (b - a), j1 = cost(x1);
      else a = x1, x1 = x2, j1 = j2, x2 = a + g * (b - a), j2 = cost(x2);
    }
    const double best = j1 < j2 ? x1 : x2, jb = std::min(j1, j2);
    return cost(0.0) <= jb ? 1.0 : std::exp(best);  // tied, unless another ratio fits better
  };
  double r = golden_ratio(p);
  if (r == 1.0) return {p, f};
  // Coordinate descent: (lag, acceleration limit) with the ratio held, then the ratio.
  for (int round = 0; round < 6; ++round) {
    std::tie(p, f) = fit_channel(data, c, d, r);
    const double next = golden_ratio(p);
    const bool settled = std::fabs(next - r) <= 0.005 * r;
    r = next;
    if (settled) break;
  }
  p.ratio = r;
  p = clamp(p);
  return {p, simulate(data, c, d, p)};
}

struct Full {
  double d;
  Params p[2];
  Fit f[2];
};

// Dead time: a grid, then golden section around its best point; each channel
// weighted by its measured variance, so that m/s and rad/s add up.
Full fit_all(const Data& data, const Options& o, const double scale[2]) {
  auto eval = [&](double d) {
    Full r{d, {}, {}};
    for (Channel c : {kV, kOmega}) {
      std::tie(r.p[c], r.f[c]) = fit_brake(data, c, d);
    }
    return r;
  };
  auto total = [&](const Full& r) { return r.f[kV].sse / scale[kV] + r.f[kOmega].sse / scale[kOmega]; };
  const double step = 0.025;
  Full best = eval(0.0);
  for (double d = step; d <= o.max_dead_time_s + 1e-9; d += step) {
    Full r = eval(d);
    if (total(r) < total(best)) best = r;
  }
  double a = std::max(0.0, best.d - step), b = std::min(o.max_dead_time_s, best.d + step);
  const double g = 0.5 * (std::sqrt(5.0) - 1.0);
  Full x1 = eval(b - g * (b - a)), x2 = eval(a + g * (b - a));
  for (int it = 0; it < 14; ++it) {
    if (total(x1) < total(x2)) {
      b = x2.d, x2 = x1, x1 = eval(b - g * (b - a));
    } else {
      a = x1.d, x1 = x2, x2 = eval(a + g * (b - a));
    }
  }
  for (const Full* r : {&x1, &x2})
    if (total(*r) < total(best)) best = *r;
  return best;
}

void check_excitation(const Log& log, const Options& o) {
  int steps[2] = {0, 0};
  for (const Run& r : log.runs)
    for (std::size_t i = 1; i < r.commands.size(); ++i) {
      if (std::fabs(r.commands[i].v - r.commands[i - 1].v) >= o.step_v) ++steps[kV];
      if (std::fabs(r.commands[i].omega - r.commands[i - 1].omega) >= o.step_omega) ++steps[kOmega];
    }
  std::string missing;
  if (steps[kV] < o.min_steps)
    missing += "cmd_v changes by >= " + num(o.step_v) + " m/s from one command to the next " +
               std::to_string(steps[kV]) + " times (need >= " + std::to_string(o.min_steps) + ")";
  if (steps[kOmega] < o.min_steps)
    missing += std::string(missing.empty() ? "" : "; ") + "cmd_omega changes by >= " + num(o.step_omega) +
               " rad/s " + std::to_string(steps[kOmega]) + " times (need >= " + std::to_string(o.min_steps) + ")";
  if (!missing.empty())
    throw IdentifyError(log.file + ": too little excitation: " + missing +
                        ". Record a log of steps and ramps in v and omega (config/identify-excitation.json)");
}

}  // namespace

// ---- reading ----------------------------------------------------------------

Log parse_log(const std::string& text, const std::string& origin) {
  std::istringstream in(text);
  std::string line;
  int lineno = 0;
  std::string header;
  while (std::getline(in, line)) {
    ++lineno;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (!line.empty()) {
      header = line;
      break;
    }
  }
  if (header.empty()) throw IdentifyError(origin + ": empty file: expected nmpcd's telemetry CSV or the bridge's log");
  const std::vector<std::string> names = split(header);
  std::map<std::string, std::size_t> col;
  for (std::size_t i = 0; i < names.size(); ++i) col[names[i]] = i;
  Log log;
  log.file = origin;
  log.format = col.count("sent") ? "telemetry" : col.count("answer") ? "bridge" : "";
  std::string missing;
  for (const char* k : {"t", "v", "omega", "cmd_v", "cmd_omega"})
    if (!col.count(k)) missing += std::string(missing.empty() ? "" : ", ") + k;
  if (log.format.empty()) missing += std::string(missing.empty() ? "" : ", ") + "sent (nmpcd) or answer (bridge)";
  if (!missing.empty())
    throw IdentifyError(origin + ":1: missing column(s) " + missing +
                        "; expected nmpcd's telemetry (t,...,v,omega,...,cmd_v,cmd_omega,sent,...) or the bridge's "
                        "log (t,x,y,theta,v,omega,cmd_v,cmd_omega,answer)");
  const std::size_t need = std::max({col["t"], col["v"], col["omega"], col["cmd_v"], col["cmd_omega"]}) + 1;
  struct Row {
    double t, v, w, cv, cw;
    bool sent;  // telemetry: false for a reply that never went out (`sent` not_sent: its connection was gone)
  };
  std::vector<Row> rows;
  while (std::getline(in, line)) {
    ++lineno;
    if (!line.empty() && line.back() == '\r') line.pop_back();
    if (line.empty() || line == header) continue;  // a header again: files joined
    const std::vector<std::string> cells = split(line);
    const std::string where = origin + ":" + std::to_string(lineno) + ": ";
    if (cells.size() < need)
      throw IdentifyError(where + std::to_string(cells.size()) + " columns, the header has " +
                          std::to_string(names.size()));
    auto get = [&](const char* k) {
      const std::string& s = cells[col.at(k)];
      char* end = nullptr;
      const double v = std::strtod(s.c_str(), &end);
      if (s.empty() || *end != '\0' || !std::isfinite(v))
        throw IdentifyError(where + "column " + k + ": '" + s + "' is not a finite number");
      return v;
    };
    const bool sent = log.format != "telemetry" || cells[col.at("sent")] != "not_sent";
    rows.push_back({get("t"), get("v"), get("omega"), get("cmd_v"), get("cmd_omega"), sent});
  }
  log.rows = static_cast<int>(rows.size());
  if (rows.size() < 20)
    throw IdentifyError(origin + ": " + std::to_string(rows.size()) + " data rows: too short a log (need >= 20)");
  std::vector<double> periods;
  for (std::size_t i = 1; i < rows.size(); ++i)
    if (rows[i].t > rows[i - 1].t) periods.push_back(rows[i].t - rows[i - 1].t);
  if (periods.empty()) throw IdentifyError(origin + ": column t never increases");
  std::nth_element(periods.begin(), periods.begin() + periods.size() / 2, periods.end());
  log.period_s = periods[periods.size() / 2];
  // A restart (t going back) or a gap (rows missing: STOP answers, a lost
  // link) starts a new run: the drive's state there is what was measured.
  Run run;
  auto flush = [&] {
    if (run.t.size() >= 2) log.runs.push_back(run);
    run = Run{};
  };
  for (std::size_t i = 0; i < rows.size(); ++i) {
    const Row& r = rows[i];
    if (!run.t.empty() && (r.t <= run.t.back() || r.t - run.t.back() > 3.0 * log.period_s)) flush();
    if (log.format == "telemetry") {
      // The row's command answered the STATUS of its t (unless it never went out:
      // the drive went on with what it had).
      if (r.sent) run.commands.push_back({r.t, r.cv, r.cw});
    } else if (run.t.empty() || r.cv != rows[i - 1].cv || r.cw != rows[i - 1].cw) {
      // The bridge logs the command in force at each SIP: it came between the
      // last SIP and this one, taken as halfway.
      const double t = run.t.empty() ? r.t : 0.5 * (r.t + run.t.back());
      run.commands.push_back({t, r.cv, r.cw});
    }
    run.t.push_back(r.t);
    run.v.push_back(r.v);
    run.omega.push_back(r.w);
  }
  flush();
  if (log.runs.empty()) throw IdentifyError(origin + ": no two consecutive rows without a gap");
  return log;
}

Log read_log(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw IdentifyError(path + ": cannot open");
  std::stringstream ss;
  ss << in.rdbuf();
  return parse_log(ss.str(), path);
}

// ---- identification ---------------------------------------------------------

bool Result::lag_v() const { return tau_v_s.value >= min_tau_s; }
// Seen (at the braking limit for half of Options::min_limited_s) and harder (softer) than the
// acceleration limit beyond both intervals; else the config's default (= accel) stands.
bool Result::brakes_harder_v() const {
  return brake_limited_v_s >= 0.5 * min_limited_s && brake_v_mps2.lo() > accel_v_mps2.hi();
}
bool Result::brakes_harder_omega() const {
  return brake_limited_omega_s >= 0.5 * min_limited_s && brake_omega_radps2.lo() > accel_omega_radps2.hi();
}
bool Result::brakes_softer_v() const {
  return brake_limited_v_s >= 0.5 * min_limited_s && brake_v_mps2.hi() < accel_v_mps2.lo();
}
bool Result::brakes_softer_omega() const {
  return brake_limited_omega_s >= 0.5 * min_limited_s && brake_omega_radps2.hi() < accel_omega_radps2.lo();
}
// What config_section() writes, each the low end of its interval (a limit told
// a little low costs a little speed; told high, the check passes stops the
// drive cannot make): limits.accel_* (the braking limit's, for a drive that
// brakes softer: the config's brake cannot be below its accel, and the check
// must not brake harder than the drive) and limits.brake_* (harder only).
double Result::written_accel(int c) const {
  const Estimate& a = c == 0 ? accel_v_mps2 : accel_omega_radps2;
  const Estimate& b = c == 0 ? brake_v_mps2 : brake_omega_radps2;
  const bool softer = c == 0 ? brakes_softer_v() : brakes_softer_omega();
  return softer ? b.lo() : a.lo();
}
double Result::written_brake(int c) const { return (c == 0 ? brake_v_mps2 : brake_omega_radps2).lo(); }
bool Result::lag_omega() const { return tau_omega_s.value >= min_tau_s; }

Result identify(const Log& log, const Options& o) {
  check_excitation(log, o);
  Data data{&log, {}, -1};
  int total = 0;
  for (const Run& r : log.runs) total += static_cast<int>(r.t.size());
  const int blocks = std::max(2, o.blocks);
  int k = 0;
  double mean[2] = {0, 0}, sq[2] = {0, 0};
  for (const Run& r : log.runs) {
    data.block.emplace_back();
    for (std::size_t i = 0; i < r.t.size(); ++i, ++k) {
      data.block.back().push_back(k * blocks / total);
      mean[kV] += r.v[i], sq[kV] += r.v[i] * r.v[i];
      mean[kOmega] += r.omega[i], sq[kOmega] += r.omega[i] * r.omega[i];
    }
  }
  double scale[2];
  for (int c : {kV, kOmega}) scale[c] = std::max(sq[c] / total - std::pow(mean[c] / total, 2), 1e-8);

  const Full full = fit_all(data, o, scale);
  if (full.d > o.max_dead_time_s - 0.025)
    throw IdentifyError(log.file + ": the best dead time is at the search's bound (" + num(o.max_dead_time_s) +
                        " s): the commands and the velocities measured do not line up (a dead time that long, or "
                        "a log whose v, omega do not answer its cmd_v, cmd_omega)");
  Result res;
  res.min_tau_s = o.min_tau_s;
  res.min_limited_s = o.min_limited_s;
  res.samples = full.f[kV].n;
  res.rms_v = std::sqrt(full.f[kV].sse / std::max(1, full.f[kV].n));
  res.rms_omega = std::sqrt(full.f[kOmega].sse / std::max(1, full.f[kOmega].n));
  res.limited_v_s = full.f[kV].limited_s;
  res.limited_omega_s = full.f[kOmega].limited_s;
  res.brake_limited_v_s = full.f[kV].brake_limited_s;
  res.brake_limited_omega_s = full.f[kOmega].brake_limited_s;
  const char* key[2] = {"limits.accel_v_mps2", "limits.accel_omega_radps2"};
  const char* what[2] = {"v", "omega"};
  for (int c : {kV, kOmega})
    if (full.p[c].inv_a <= 0.0 || full.f[c].limited_s < o.min_limited_s)
      throw IdentifyError(log.file + ": too little excitation for " + key[c] + ": the fitted " + what[c] +
                          " response was at its acceleration limit for " + num(full.f[c].limited_s) +
                          " s (need >= " + num(o.min_limited_s) +
                          " s): command larger steps in " + what[c] + " (config/identify-excitation.json)");

  // Jackknife: the whole fit again without each block in turn.
  auto values = [](const Full& f) {
    return std::array<double, 7>{f.d, f.p[kV].tau, f.p[kOmega].tau, 1.0 / f.p[kV].inv_a, 1.0 / f.p[kOmega].inv_a,
                                 1.0 / f.p[kV].brake_inv(), 1.0 / f.p[kOmega].brake_inv()};
  };
  std::vector<std::array<double, 7>> jk;
  for (int b = 0; b < blocks; ++b) {
    data.skip = b;
    jk.push_back(values(fit_all(data, o, scale)));
  }
  const std::array<double, 7> v = values(full);
  Estimate* out[7] = {&res.dead_time_s,  &res.tau_v_s,        &res.tau_omega_s,       &res.accel_v_mps2,
                      &res.accel_omega_radps2, &res.brake_v_mps2, &res.brake_omega_radps2};
  for (int i = 0; i < 7; ++i) {
    double m = 0.0;
    for (const auto& j : jk) m += std::isfinite(j[i]) ? j[i] : 1e3;
    m /= blocks;
    double s = 0.0;
    for (const auto& j : jk) s += std::pow((std::isfinite(j[i]) ? j[i] : 1e3) - m, 2);
    out[i]->value = v[i];
    out[i]->se = std::sqrt((blocks - 1.0) / blocks * s);
  }
  return res;
}

std::string config_section(const Result& r) {
  auto num = [](double v) { return identify::num(v, "%.4g"); };
  std::string s = "{\n";
  s += "  \"robot\": {\"dead_time_s\": " + num(r.dead_time_s.value) + "},\n";
  if (r.lag_v() || r.lag_omega())
    s += "  \"model\": {\"type\": \"actuated\", \"tau_v_s\": " + num(std::max(r.tau_v_s.value, r.min_tau_s)) +
         ", \"tau_omega_s\": " + num(std::max(r.tau_omega_s.value, r.min_tau_s)) + "},\n";
  else
    s += "  \"model\": {\"type\": \"kinematic\"},\n";
  s += "  \"limits\": {\"accel_v_mps2\": " + num(r.written_accel(0)) +
       ", \"accel_omega_radps2\": " + num(r.written_accel(1));
  if (r.brakes_harder_v()) s += ", \"brake_v_mps2\": " + num(r.written_brake(0));
  if (r.brakes_harder_omega()) s += ", \"brake_omega_radps2\": " + num(r.written_brake(1));
  s += "}\n}\n";
  return s;
}

std::string report(const Log& log, const Result& r) {
  std::string s = log.file + ": " + log.format + " log, " + std::to_string(log.rows) + " rows in " +
                  std::to_string(log.runs.size()) + " run(s), period " + num(log.period_s) + " s\n";
  char b[200];
  std::snprintf(b, sizeof b, "  %-26s %10s %10s   %s\n", "", "estimate", "std.err.", "95% interval (+-2 s.e.)");
  s += b;
  auto row = [&](const char* name, const Estimate& e, const char* unit) {
    std::snprintf(b, sizeof b, "  %-26s %10.4g %10.2g   [%.4g, %.4g] %s\n", name, e.value, e.se, e.lo(), e.hi(), unit);
    s += b;
  };
  row("dead time", r.dead_time_s, "s");
  row("tau_v", r.tau_v_s, "s");
  row("tau_omega", r.tau_omega_s, "s");
  row("acceleration limit v", r.accel_v_mps2, "m/s^2");
  row("acceleration limit omega", r.accel_omega_radps2, "rad/s^2");
  auto brake_note = [](bool harder, bool softer, const char* unit) {
    return std::string(unit) + (harder    ? ""
                                : softer ? " (SOFTER than it accelerates: accel_* is written as this, low end)"
                                         : " (not harder: the config's default, = accel)");
  };
  row("braking limit v", r.brake_v_mps2, brake_note(r.brakes_harder_v(), r.brakes_softer_v(), "m/s^2").c_str());
  row("braking limit omega", r.brake_omega_radps2,
      brake_note(r.brakes_harder_omega(), r.brakes_softer_omega(), "rad/s^2").c_str());
  s += "  written: the low end of each 95% interval (a limit told high lets the check pass stops the drive cannot make)\n";
  std::snprintf(b, sizeof b,
                "  residual rms: v %.3g m/s, omega %.3g rad/s over %d samples; at a limit: v %.3g s, "
                "omega %.3g s; of it braking: v %.3g s, omega %.3g s\n",
                r.rms_v, r.rms_omega, r.samples, r.limited_v_s, r.limited_omega_s, r.brake_limited_v_s,
                r.brake_limited_omega_s);
  s += b;
  if (log.format == "bridge")
    s += "  (bridge log: the dead time is the drive's alone; nmpcd's robot.dead_time_s also counts the reply "
         "latency: add it, or identify from nmpcd's telemetry)\n";
  return s;
}

}  // namespace nmpc::identify
