#pragma once

#include <cstdint>

#include "daemon/telemetry/pose_history.h"

namespace alignd {

// Where a height above the ground came from, in the order it is preferred.
enum class HeightSource : std::uint8_t {
  kNone,
  kRangefinder,       // downward DISTANCE_SENSOR, corrected for roll and pitch
  kBottomClearance,   // ALTITUDE.bottom_clearance
  kTerrain,           // TERRAIN_REPORT.current_height
  kRelativeAltitude,  // GLOBAL_POSITION_INT.relative_alt: flat ground at home height
};

// "rangefinder", "bottom_clearance", "terrain", "relative_alt", "none": the
// names a set's `disparity_source` would carry.
const char* heightSourceName(HeightSource source);

struct GroundHeight {
  HeightSource source = HeightSource::kNone;
  double heightM = 0;      // above the ground, along the vertical
  std::int64_t ageNs = 0;  // of the sample it came from, at the pose's time
};

// The height of the vehicle above the ground at a pose, from the freshest
// source that is not stale: the first of rangefinder, bottom clearance,
// terrain report, height above home whose sample is at most staleAfterNs old
// and positive. The rangefinder's range along the body's down axis becomes a
// vertical height over flat ground: r cos(roll) cos(pitch), without an
// attitude sample (or when that is stale) it is not used. kNone when nothing
// qualifies: the caller falls back (the tracker, the last value).
//
// A pure function of the pose: any thread.
GroundHeight groundHeight(const Pose& pose, std::int64_t staleAfterNs = 2'000'000'000);

}  // namespace alignd
