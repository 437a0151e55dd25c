// AMRISim's SIMSTAT packet (0x62), the simulator's true pose, read the same
// way by the bridge (--sim-truth) and the crosser. Needs ARIA.
#pragma once

#include <Aria/Aria.h>

namespace nmpc::bridge {

struct SimPose {
  double x_m = 0.0, y_m = 0.0, theta_deg = 0.0;
};

// SIMSTAT: two empty strings, flags, three intervals, then the true x, y, z
// (mm) and theta (deg). False (nothing read) for any other packet.
inline bool read_simstat(ArRobotPacket* p, SimPose& out) {
  if (p->getID() != 0x62) return false;
  p->bufToByte();
  p->bufToByte();
  p->bufToUByte4();
  p->bufToUByte2();
  p->bufToUByte2();
  p->bufToUByte2();
  const double x = p->bufToByte4(), y = p->bufToByte4();
  p->bufToByte4();
  const double th = p->bufToByte4();
  out.x_m = x / 1000.0;
  out.y_m = y / 1000.0;
  out.theta_deg = th;
  return true;
}

}  // namespace nmpc::bridge
