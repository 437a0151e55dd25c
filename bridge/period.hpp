// When to send a STATUS, given robot data every SIP cycle (ARIA: 100 ms on a Seekur Jr.).
//
// A STATUS goes out at the first SIP at or after (due − sip/2), then due += period. Where the
// period is a multiple of the SIP cycle (dt 0.2, 0.3 s) that is every k-th SIP, evenly spaced;
// otherwise the gaps alternate between neighbouring multiples with the period as their mean
// (dt 0.25 s: 0.2, 0.3, 0.2, …; dt 0.22 s: 0.2, 0.2, 0.3, 0.2, 0.2, …), and each STATUS carries
// the time its SIP was taken, so nmpcd sees the true gap. A gap of more than two periods (the
// robot stalled) restarts the schedule instead of sending a burst.
#pragma once

namespace nmpc::bridge {

class StatusSchedule {
 public:
  StatusSchedule(double period_s, double sip_s) : period_(period_s), half_sip_(0.5 * sip_s) {}
  // Called at every SIP with its time; true: send a STATUS for it.
  bool due(double t) {
    if (!started_ || t - due_ > 2.0 * period_) {
      started_ = true;
      due_ = t + period_;
      return true;
    }
    if (t + 1e-9 < due_ - half_sip_) return false;
    due_ += period_;
    return true;
  }

 private:
  double period_, half_sip_, due_ = 0.0;
  bool started_ = false;
};

}  // namespace nmpc::bridge
