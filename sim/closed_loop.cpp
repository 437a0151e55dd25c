#include "sim/closed_loop.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

namespace nmpc::sim {

ClosedLoop::ClosedLoop(MpcController& mpc, Plant& plant, int expected_ticks, ObstacleField* field,
                       SensorSettings sensor, bool check)
    : mpc_(mpc), plant_(plant), field_(field), sensor_(sensor) {
  check_commands(check);
  log_.ticks.reserve(std::max(0, expected_ticks));
  log_.min_clearance_m = clearance(plant_.truth());
  inside_ = log_.min_clearance_m < 0.0;
}

void ClosedLoop::check_commands(bool on) {
  check_ = on ? std::make_unique<CommandCheck>(mpc_.settings()) : nullptr;
  accepted_.reset();
  drive_fault_ = DriveFault(mpc_.settings().drive_fault);
}

void ClosedLoop::set_crowd(Crowd* crowd, Tracker* tracker, std::vector<Obstacle> statics) {
  crowd_ = crowd;
  tracker_ = tracker;
  statics_ = std::move(statics);
  log_.min_clearance_m = clearance(plant_.truth());
  inside_ = log_.min_clearance_m < 0.0;
}

double ClosedLoop::clearance(const PlantState& s) const {
  if (crowd_) {
    double c = field_ ? field_->clearance(s.x, s.y, s.t) : std::numeric_limits<double>::infinity();
    for (const Obstacle& o : statics_) c = std::min(c, std::hypot(s.x - o.x, s.y - o.y) - o.r);
    const double rr = tracker_ ? tracker_->settings().robot_radius_m : 0.0;
    for (std::size_t i = 0; i < crowd_->size(); ++i)
      c = std::min(c, std::hypot(s.x - crowd_->state(i).x, s.y - crowd_->state(i).y) - crowd_->spec(i).r - rr);
    return c;
  }
  if (field_) return field_->clearance(s.x, s.y, s.t);
  double c = std::numeric_limits<double>::infinity();
  for (const Obstacle& o : mpc_.obstacles())
    c = std::min(c, std::hypot(s.x - o.x_at(s.t), s.y - o.y_at(s.t)) - o.r);
  return c;
}

void ClosedLoop::track(const PlantState& s) {
  const double c = clearance(s);
  log_.min_clearance_m = std::min(log_.min_clearance_m, c);
  if (c < 0.0) {
    log_.violated_s += plant_.settings().step_s;
    if (!inside_) ++log_.violations;
  }
  inside_ = c < 0.0;
}

const TickRow& ClosedLoop::step() {
  const auto& lo = mpc_.settings().ocp.u_min;
  const auto& hi = mpc_.settings().ocp.u_max;
  TickRow row;
  row.truth = plant_.truth();
  row.measured = plant_.measured();
  if (field_ || crowd_) {  // the sensor's view at the status time, fed as a new set
    sensed_.clear();
    if (field_) field_->sense(row.measured.t, sensor_, sensed_);
    if (crowd_) {
      sensed_.insert(sensed_.end(), statics_.begin(), statics_.end());
      if (tracker_) tracker_->sense(*crowd_, row.measured.t, sensed_);
    }
    auto world = std::make_shared<World>();
    world->generation = mpc_.world_generation() + 1;
    world->obstacles = sensed_;
    mpc_.set_world(std::move(world));
  }
  // What a bridge's STATUS carries: the pose as localized, the velocities as
  // the drive reports them (with lag, not the command).
  TickInput in;
  in.t_s = row.measured.t;
  in.pose[kPoseX] = row.measured.x;
  in.pose[kPoseY] = row.measured.y;
  in.pose[kPoseTheta] = row.measured.theta;
  in.v = row.measured.v;
  in.omega = row.measured.omega;
  Measured m{in.t_s, {in.pose[0], in.pose[1], in.pose[2]}, in.v, in.omega};
  if (check_) {  // as Service::on_status
    if (drive_fault_.observe(*check_, in.t_s, {in.v, in.omega}) && log_.drive_faults++ == 0)
      log_.first_drive_fault_t = in.t_s;
    check_->reconcile(m);
    in.in_flight = std::make_shared<const InFlight>(check_->in_flight());
    if (!std::isnan(unsent_t_)) mpc_.command_not_sent(unsent_t_);
    unsent_t_ = std::numeric_limits<double>::quiet_NaN();
  }
  row.result = mpc_.tick(in);
  if (check_) {  // as Service::on_solved and answer_cmd
    TickResult& r = row.result;
    Proposal p;
    p.world_generation = r.world_generation;
    std::shared_ptr<const Plan> plan;
    if (r.status == TickStatus::Solved || r.status == TickStatus::Truncated) {
      plan = std::make_shared<const Plan>(mpc_.plan());
      p.kind = Proposal::Kind::Plan;
      p.plan = plan.get();
    } else if (r.status == TickStatus::Fallback) {
      p.kind = Proposal::Kind::Replay;
    }
    Outgoing out = check_->decide(p, accepted_ ? *accepted_ : Plan{}, m, *mpc_.world());
    drive_fault_.react(*check_, out);
    r.drive_fault = drive_fault_.active();
    r.command = out.command;
    if (out.what == Outgoing::What::Replay) r.status = TickStatus::Fallback;
    if (out.what == Outgoing::What::Brake && r.status != TickStatus::Holding) r.status = TickStatus::Braking;
    if (*out.reason) r.brake_reason = out.reason;
    row.sent = out.sent;
    row.brakes = out.drive_brakes;
    if (out.what == Outgoing::What::Plan && plan) {  // replayed, if need be, as far as it was checked
      auto accepted = std::make_shared<Plan>(*plan);
      accepted->certified_intervals = out.certified;
      accepted_ = std::move(accepted);
    }
    if (!(p.kind == Proposal::Kind::Plan && out.what == Outgoing::What::Plan)) unsent_t_ = in.t_s;
    check_->record_sent(in.t_s, r.command, 0.0, out.drive_brakes);  // the brake: like a STOP
  }
  const Command& c = row.result.command;
  if (!(c.v >= lo[0] && c.v <= hi[0] && c.omega >= lo[1] && c.omega <= hi[1])) log_.commands_in_bounds = false;
  plant_.command(c.v, c.omega);
  plant_.advance(mpc_.settings().ocp.dt_s, [&](const PlantState& s) {
    if (crowd_) crowd_->advance_to(s.t, s.x, s.y);
    track(s);
    if (on_step) on_step(s);
  });
  log_.ticks.push_back(row);
  return log_.ticks.back();
}

void ClosedLoop::coast(const Command& u) {
  plant_.command(u.v, u.omega);
  plant_.advance(mpc_.settings().ocp.dt_s, [&](const PlantState& s) {
    if (crowd_) crowd_->advance_to(s.t, s.x, s.y);
    track(s);
    if (on_step) on_step(s);
  });
}

RunLog ClosedLoop::finish() {
  log_.final_state = plant_.truth();
  log_.accel_limited_s = plant_.accel_limited_s();
  log_.drive_short_longest_s = drive_fault_.longest_short_s();
  for (int k = 0; k < 2; ++k) log_.drive_shortfall_peak[k] = drive_fault_.peak_shortfall(k);
  return log_;
}

RunLog run_closed_loop(MpcController& mpc, Plant& plant, double duration_s, ObstacleField* field,
                       SensorSettings sensor, bool check) {
  const int ticks = static_cast<int>(std::lround(duration_s / mpc.settings().ocp.dt_s));
  ClosedLoop loop(mpc, plant, ticks, field, sensor, check);
  for (int i = 0; i < ticks; ++i) loop.step();
  return loop.finish();
}

std::vector<PathSample> true_path(const RunLog& log) {
  std::vector<PathSample> out;
  out.reserve(log.ticks.size());
  for (const TickRow& r : log.ticks) out.push_back({r.truth.t, r.truth.x, r.truth.y, r.truth.theta, r.truth.v, r.truth.omega});
  return out;
}

std::vector<TickSample> tick_samples(const RunLog& log) {
  std::vector<TickSample> out;
  out.reserve(log.ticks.size());
  for (const TickRow& r : log.ticks) {
    const TickResult& k = r.result;
    out.push_back({r.measured.t, k.command.v, k.command.omega, to_string(k.status), 1e3 * k.solve.time_s,
                   1e3 * k.solve.callback_time_s, 1e3 * k.solve.linear_solver_time_s, k.solve.iterations});
  }
  return out;
}

PointScore score_point(const RunLog& log, double gx, double gy, double gtheta) {
  const PlantState& f = log.final_state;
  return score_point(PathSample{f.t, f.x, f.y, f.theta, f.v, f.omega}, gx, gy, gtheta);
}

TrackScore score_tracking(const RunLog& log, const Reference& ref, double from_s) {
  return score_tracking(true_path(log), ref, from_s);
}

TimingScore score_timing(const RunLog& log, int skip_first) { return score_timing(tick_samples(log), skip_first); }

}  // namespace nmpc::sim
