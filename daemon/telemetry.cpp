#include "daemon/telemetry.hpp"

#include <cmath>
#include <stdexcept>

namespace nmpc {

Telemetry::Telemetry(const std::string& path) {
  f_ = std::fopen(path.c_str(), "w");
  if (!f_) throw std::runtime_error(path + ": cannot open telemetry file for writing");
  std::fputs(
      "t,x,y,theta,v,omega,ref_x,ref_y,ref_theta,ref_v,ref_omega,err_x,err_y,err_theta,"
      "cmd_v,cmd_omega,sent,status,solver_status,iterations,solve_ms,min_clearance_m,plan_slack\n",
      f_);
  std::fflush(f_);
}

Telemetry::~Telemetry() {
  if (f_) std::fclose(f_);
}

void Telemetry::row(const double m[6], const TickResult& r, const char* sent) {
  std::fprintf(f_,
               "%.6f,%.9g,%.9g,%.9g,%.6g,%.6g,%.9g,%.9g,%.9g,%.6g,%.6g,%.6g,%.6g,%.6g,%.6g,%.6g,%s,%s,%s,%d,%.3f,%.6g,%.3g\n",
               m[0], m[1], m[2], m[3], m[4], m[5], r.reference.x, r.reference.y, r.reference.theta,
               r.reference.v, r.reference.omega, r.error[0], r.error[1], r.error[2], r.command.v,
               r.command.omega, sent, to_string(r.status), to_string(r.solve.status),
               r.solve.iterations, 1e3 * r.solve.time_s,
               std::isfinite(r.min_clearance_m) ? r.min_clearance_m : -1.0, r.plan_slack);
  std::fflush(f_);  // a crash must not lose the rows before it
}

}  // namespace nmpc
