#pragma once

#include <cstdint>

#include "daemon/core/pose_lookup.h"
#include "daemon/telemetry/pose_history.h"

namespace alignd {

// A set's pose from the telemetry's pose history: position, altitude above
// sea level, attitude in degrees (yaw 0..360 from north, clockwise), the
// height above the ground from groundHeight() (its freshest source), and the
// telemetry's age at the set's time (the older of the position and attitude
// samples used). A part whose sample is older than staleAfterNs is unknown.
//
// Thread safety: poseAt() is lock-free and allocation-free (PoseHistory's
// readers), from any thread. Ownership: borrows the history, which must
// outlive it.
class TelemetryPoseLookup final : public PoseLookup {
 public:
  explicit TelemetryPoseLookup(const PoseHistory& history,
                               std::int64_t staleAfterNs = 2'000'000'000)
      : history_(history), staleAfterNs_(staleAfterNs) {}
  SetPose poseAt(std::int64_t captureNs) const override;
  // The conversion itself (tests, tools).
  static SetPose fromPose(const Pose& pose, std::int64_t staleAfterNs);

 private:
  const PoseHistory& history_;
  std::int64_t staleAfterNs_;
};

}  // namespace alignd
