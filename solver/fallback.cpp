#include "solver/fallback.hpp"

#include <algorithm>
#include <cmath>

namespace nmpc {

Command clip_command(const OcpSettings& s, Command c) {
  if (!std::isfinite(c.v)) c.v = 0.0;
  if (!std::isfinite(c.omega)) c.omega = 0.0;
  c.v = std::clamp(c.v, s.u_min[0], s.u_max[0]);
  c.omega = std::clamp(c.omega, s.u_min[1], s.u_max[1]);
  return c;
}

Command brake_command(const OcpSettings& s, const Command* last) {
  Command c = clip_command(s, {0.0, 0.0});
  if (!last) return c;
  const double d[2] = {s.brake_limit(0) * s.dt_s, s.brake_limit(1) * s.dt_s};
  if (std::isfinite(d[0])) c.v = std::clamp(c.v, last->v - d[0], last->v + d[0]);
  if (std::isfinite(d[1])) c.omega = std::clamp(c.omega, last->omega - d[1], last->omega + d[1]);
  return clip_command(s, c);
}

Command rate_limit(const OcpSettings& s, Command c, const Command* last) {
  c = clip_command(s, c);
  if (!last) return c;
  const double d[2] = {s.accel[0] * s.dt_s, s.accel[1] * s.dt_s};
  if (std::isfinite(d[0])) c.v = std::clamp(c.v, last->v - d[0], last->v + d[0]);
  if (std::isfinite(d[1])) c.omega = std::clamp(c.omega, last->omega - d[1], last->omega + d[1]);
  return clip_command(s, c);
}

void unicycle_arc(const double p[3], double v, double omega, double h, double out[3]) {
  const double th1 = p[2] + omega * h;
  if (std::fabs(omega * h) < 1e-9) {
    out[0] = p[0] + v * h * std::cos(p[2] + 0.5 * omega * h);
    out[1] = p[1] + v * h * std::sin(p[2] + 0.5 * omega * h);
  } else {
    out[0] = p[0] + v / omega * (std::sin(th1) - std::sin(p[2]));
    out[1] = p[1] - v / omega * (std::cos(th1) - std::cos(p[2]));
  }
  out[2] = th1;
}

FallbackDecision checked_fallback(const Plan& plan, double t_s, const double pose[3],
                                  const std::vector<Obstacle>& obstacles, int max_intervals,
                                  const OcpSettings& limits, const Command* last, double lead_s,
                                  FallbackModel m, double start_t_s) {
  FallbackDecision d;
  d.command = brake_command(limits, last);
  if (plan.empty()) {
    d.reason = "no plan";
    return d;
  }
  const int N = static_cast<int>(plan.u.size());
  const long k = std::lround((t_s - plan.t_s) / plan.dt_s);
  if (k < 0 || k > max_intervals || k >= N) {
    d.reason = "plan too old";
    return d;
  }
  constexpr int kSamples = 16;
  // The centre at the start tells "outside" from "inside".
  const double t_start = std::isnan(start_t_s) ? t_s : start_t_s;
  double tau = t_start;  // the time of the simulated state p
  // The simulated state: the pose (x, y, theta), then the model's further states.
  const int nx = m.model ? m.model->nx() : 3;
  double p[kMaxStates] = {pose[kPoseX], pose[kPoseY], pose[kPoseTheta]};
  if (m.model) std::copy(m.state, m.state + nx, p);
  const double start[2] = {p[0], p[1]};
  // A model with lag states: the robot moves while they do, whatever is commanded.
  const bool lag = m.model && nx >= kPoseSize + 2;
  // A drive that rate-limits: its velocities va slew toward each command.
  DriveSlew slew;
  for (int i = 0; i < 2; ++i) {
    slew.accel[i] = std::isfinite(limits.accel[i]) ? limits.accel[i] : 1e300;
    slew.brake[i] = std::isfinite(limits.brake_limit(i)) ? limits.brake_limit(i) : 1e300;
  }
  const bool slewing = !lag && slew.active();
  const Command va0 = m.achieved ? *m.achieved : last ? *last : plan.u[std::clamp<long>(k, 0, N - 1)];
  double va[2] = {va0.v, va0.omega}, va_next[2];
  auto at_rest = [&](const double* x, const double* a, const Command& u) {
    const bool still = lag ? std::fabs(x[kPoseSize]) < kRestSpeed && std::fabs(x[kPoseSize + 1]) < kRestTurnRate
                           : !slewing || (a[0] == 0.0 && a[1] == 0.0);
    return still && u.v == 0.0 && u.omega == 0.0;
  };
  // Inside or outside each obstacle, decided once at the start (against its
  // centre at t_start): its distance then, negative when outside.
  // Inside: a static obstacle's margin band counts (the robot may move out
  // along it); a person's does not: within it, the person may be at the robot
  // at once, so the robot stays at rest until it is really inside (a contact
  // at rest), and only then seeks the way out.
  thread_local std::vector<double> inside_by;  // no allocation on the tick path once it has grown
  inside_by.resize(obstacles.size());
  for (std::size_t i = 0; i < obstacles.size(); ++i) {
    const Obstacle& o = obstacles[i];
    const double d0 = std::hypot(start[0] - o.x_at(t_start), start[1] - o.y_at(t_start));
    inside_by[i] = d0 < (o.bounded() ? o.r : o.r + limits.obstacle_margin_m) ? d0 : -1.0;
  }
  // Drives u for h seconds from p; false if that may end in a contact while the robot moves.
  auto drive = [&](const Command& u, double h) {
    for (int s = 0; s < kSamples; ++s) {
      const double tq = tau + h / kSamples;
      double q[kMaxStates];
      double uu[2] = {u.v, u.omega};
      va_next[0] = va[0], va_next[1] = va[1];
      if (slewing) slew.step(va_next, uu, h / kSamples, uu);  // driven at the sample's mean velocities
      if (m.model) {
        m.model->advance(p, uu, h / kSamples, q);
      } else {
        unicycle_arc(p, uu[0], uu[1], h / kSamples, q);
      }
      // At rest at the end of the sample (and through it: the model's
      // velocities are monotone while braking), a contact is the obstacle's.
      if (!at_rest(q, va_next, u) || !at_rest(p, va, u)) {
        for (std::size_t i = 0; i < obstacles.size(); ++i) {
          const Obstacle& o = obstacles[i];
          const double r = o.r + limits.obstacle_margin_m;  // the plan's margin for model error
          if (const double d0 = inside_by[i]; d0 >= 0.0) {
            // Inside (a late detection, a person stepped in): never deeper.
            const double cx = o.x_at(tq) - q[0], cy = o.y_at(tq) - q[1], dq = std::hypot(cx, cy);
            if (dq < d0 - 1e-9) {
              d.reason = "plan goes deeper into an obstacle";
              return false;
            }
            // A mover (a person walking away faster than the robot follows:
            // the distance grows) is not driven at either while the robot is
            // still inside it: the robot's own motion never points at its centre.
            if (o.bounded() && dq < o.r && dq > 1e-9 &&
                ((q[0] - p[0]) * cx + (q[1] - p[1]) * cy) / dq > kRestSpeed * (h / kSamples)) {
              d.reason = "plan drives at an obstacle it is inside of";
              return false;
            }
          } else if (o.may_cover(q[0], q[1], tq, limits.obstacle_margin_m)) {
            // (between two samples, dt / 16 apart, a person at 1.5 m/s moves 2.3 cm at dt 0.25 s:
            // clearance.margin_m is the room for that too, docs/safety.md)
            // Passive safety: wherever the obstacle may be within its bounds.
            d.reason = std::hypot(q[0] - o.x_at(tq), q[1] - o.y_at(tq)) < r
                           ? "plan hits an obstacle"
                           : "plan may meet an obstacle before it is at rest";
            return false;
          }
        }
      }
      std::copy(q, q + nx, p);
      va[0] = va_next[0], va[1] = va_next[1];
      tau = tq;
    }
    return true;
  };
  Command prev = last ? *last : plan.u[k];
  if (last && lead_s > 0.0 && !drive(*last, lead_s)) return d;  // what is in flight
  const Command first = rate_limit(limits, plan.u[k], last);
  const int end = static_cast<int>(std::min<long>(max_intervals, N - 1));
  for (long j = k; j <= end; ++j) {
    prev = j == k ? first : rate_limit(limits, plan.u[j], &prev);
    if (!drive(prev, plan.dt_s)) return d;
  }
  // Then to rest as fast as the drive brakes, checked until the robot is at
  // rest (not a fixed number of intervals).
  for (int j = 0; j < 4000 && !at_rest(p, va, prev); ++j) {
    const Command next = brake_command(limits, &prev);
    if (next.v == prev.v && next.omega == prev.omega && (next.v != 0.0 || next.omega != 0.0))
      break;  // zero is outside the bounds
    prev = next;
    if (!drive(prev, plan.dt_s)) return d;
  }
  d.replay = true;
  d.command = first;
  d.reason = "";
  return d;
}

}  // namespace nmpc
