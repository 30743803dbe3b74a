#pragma once

#include <cstdint>
#include <cstdlib>

namespace alignd {

// Watches one camera's own clock against the host's. Between two frames a
// camera's timestamp advances as much as the host's receive time of those
// frames did, give or take the receive jitter; when the two advances differ by
// more than `thresholdNs` the camera's clock jumped (a reset, a step of its
// PTP or NTP servo, a counter wrap) and whatever was derived from its clock
// (an offset, a last reference point) no longer holds. Jumps backwards and
// forwards count alike.
//
// The threshold has to exceed what the host alone can add: a receive thread
// held off for S makes one frame look |S| late. 0 turns the watch off.
//
// Not thread safe: one capture thread feeds it. Allocates nothing.
class ClockJumpDetector {
 public:
  explicit ClockJumpDetector(std::int64_t thresholdNs = 0) : thresholdNs_(thresholdNs) {}

  // Feeds one frame: the camera's timestamp and the host's receive time (one
  // clock for every call). Returns the jump, the camera's advance minus the
  // host's in ns, when this frame's clock jumped against the previous frame's,
  // else 0. A deviceNs of 0 (the camera gives none) is skipped.
  std::int64_t observe(std::int64_t deviceNs, std::int64_t hostNs) {
    if (thresholdNs_ <= 0 || deviceNs == 0) return 0;
    if (!have_) {
      have_ = true;
      lastDeviceNs_ = deviceNs;
      lastHostNs_ = hostNs;
      return 0;
    }
    const std::int64_t jump = (deviceNs - lastDeviceNs_) - (hostNs - lastHostNs_);
    lastDeviceNs_ = deviceNs;
    lastHostNs_ = hostNs;
    if (std::llabs(jump) <= thresholdNs_) return 0;
    ++jumps_;
    if (jump < 0) ++backward_;
    lastJumpNs_ = jump;
    return jump;
  }

  // A new stream (a reconnection): its first frame is a new reference, not a
  // jump. The counts stay.
  void restart() { have_ = false; }

  std::uint64_t jumps() const { return jumps_; }
  std::uint64_t backward() const { return backward_; }
  std::int64_t lastJumpNs() const { return lastJumpNs_; }
  std::int64_t thresholdNs() const { return thresholdNs_; }

 private:
  std::int64_t thresholdNs_;
  bool have_ = false;
  std::int64_t lastDeviceNs_ = 0;
  std::int64_t lastHostNs_ = 0;
  std::uint64_t jumps_ = 0;
  std::uint64_t backward_ = 0;
  std::int64_t lastJumpNs_ = 0;
};

}  // namespace alignd
