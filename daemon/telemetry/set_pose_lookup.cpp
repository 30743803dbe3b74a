#include "daemon/telemetry/set_pose_lookup.h"

#include <algorithm>
#include <cmath>

#include "daemon/telemetry/ground_height.h"

namespace alignd {

namespace {
constexpr double kDegPerRad = 180.0 / 3.14159265358979323846;
}  // namespace

SetPose TelemetryPoseLookup::fromPose(const Pose& pose, std::int64_t staleAfterNs) {
  SetPose p;
  std::int64_t ageNs = -1;
  if (pose.hasPosition && pose.positionAgeNs <= staleAfterNs) {
    p.latDeg = pose.latDeg;
    p.lonDeg = pose.lonDeg;
    p.altMslM = pose.altMslM;
    ageNs = std::max(ageNs, pose.positionAgeNs);
  }
  if (pose.hasAttitude && pose.attitudeAgeNs <= staleAfterNs) {
    p.rollDeg = pose.rollRad * kDegPerRad;
    p.pitchDeg = pose.pitchRad * kDegPerRad;
    double yaw = std::fmod(pose.yawRad * kDegPerRad, 360.0);
    if (yaw < 0.0) yaw += 360.0;
    p.yawDeg = yaw;
    ageNs = std::max(ageNs, pose.attitudeAgeNs);
  }
  const GroundHeight h = groundHeight(pose, staleAfterNs);
  if (h.source != HeightSource::kNone) p.altAglM = h.heightM;
  if (ageNs >= 0) p.telemetryAgeMs = static_cast<double>(ageNs) * 1e-6;
  return p;
}

SetPose TelemetryPoseLookup::poseAt(std::int64_t captureNs) const {
  return fromPose(history_.poseAt(captureNs), staleAfterNs_);
}

}  // namespace alignd
