#include "daemon/telemetry/ground_height.h"

#include <cmath>

namespace alignd {

const char* heightSourceName(HeightSource source) {
  switch (source) {
    case HeightSource::kRangefinder:
      return "rangefinder";
    case HeightSource::kBottomClearance:
      return "bottom_clearance";
    case HeightSource::kTerrain:
      return "terrain";
    case HeightSource::kRelativeAltitude:
      return "relative_alt";
    case HeightSource::kNone:
      break;
  }
  return "none";
}

GroundHeight groundHeight(const Pose& pose, std::int64_t staleAfterNs) {
  const auto fresh = [&](bool has, double value, std::int64_t age) {
    return has && age <= staleAfterNs && std::isfinite(value) && value > 0;
  };
  if (fresh(pose.hasRangefinder, pose.rangefinderM, pose.rangefinderAgeNs) && pose.hasAttitude &&
      pose.attitudeAgeNs <= staleAfterNs) {
    const double vertical = pose.rangefinderM * std::cos(pose.rollRad) * std::cos(pose.pitchRad);
    if (vertical > 0) {
      return {
          HeightSource::kRangefinder, vertical,
          pose.rangefinderAgeNs > pose.attitudeAgeNs ? pose.rangefinderAgeNs : pose.attitudeAgeNs};
    }
  }
  if (fresh(pose.hasBottomClearance, pose.bottomClearanceM, pose.bottomClearanceAgeNs)) {
    return {HeightSource::kBottomClearance, pose.bottomClearanceM, pose.bottomClearanceAgeNs};
  }
  if (fresh(pose.hasTerrainHeight, pose.terrainHeightM, pose.terrainHeightAgeNs)) {
    return {HeightSource::kTerrain, pose.terrainHeightM, pose.terrainHeightAgeNs};
  }
  if (fresh(pose.hasPosition, pose.altRelativeM, pose.positionAgeNs)) {
    return {HeightSource::kRelativeAltitude, pose.altRelativeM, pose.positionAgeNs};
  }
  return {};
}

}  // namespace alignd
