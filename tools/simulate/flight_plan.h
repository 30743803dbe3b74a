#pragma once

#include <cstdint>
#include <vector>

#include "tools/simulate/ray_caster.h"

namespace alignd::sim {

// What a synthetic flight looks like: a straight line along world y at a
// constant speed, at a constant altitude or climbing and descending smoothly
// between two altitudes, with optional per-frame attitude jitter of the
// whole rig (gimbal jitter; the cameras stay rigidly together).
struct FlightOptions {
  int frames = 50;
  double fps = 5.0;
  double altitudeM = 80.0;
  bool climb = false;  // when true, altitude varies between climbMinM and climbMaxM
  double climbMinM = 60.0;
  double climbMaxM = 120.0;
  double speedMps = 10.0;
  double jitterDeg = 0.0;  // standard deviation per axis
  std::uint64_t seed = 1;
  // First timestamp: 2026-01-01T00:00:00Z in UTC nanoseconds.
  std::int64_t startNs = 1'767'225'600'000'000'000;
};

struct FlightFrame {
  int frame = 0;
  std::int64_t timestampNs = 0;
  double altitudeM = 0.0;  // camera 0's height above the ground
  double rollDeg = 0.0;
  double pitchDeg = 0.0;
  double yawDeg = 0.0;
  RigPose pose;
};

// The poses of every frame. The climb profile runs high -> low -> high -> low
// over the flight, with the time axis warped so that some stretches change
// altitude faster than others. Deterministic from options.seed.
std::vector<FlightFrame> planFlight(const FlightOptions& options);

}  // namespace alignd::sim
