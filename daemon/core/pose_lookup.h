#pragma once

#include <cstdint>

#include "daemon/core/set_item.h"

namespace alignd {

// Where the pipeline finds a set's pose: looked up once per set, at its
// capture time (SetRecord::captureNs), on the quality thread. The pipeline
// knows nothing of where poses come from (telemetry: TelemetryPoseLookup,
// daemon/telemetry/set_pose_lookup.h).
//
// Thread safety: poseAt() is called from the quality thread while the
// implementation's own writer runs; it must not block, allocate or throw.
class PoseLookup {
 public:
  virtual ~PoseLookup() = default;
  virtual SetPose poseAt(std::int64_t captureNs) const = 0;
};

}  // namespace alignd
