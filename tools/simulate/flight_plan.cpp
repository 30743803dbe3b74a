#include "tools/simulate/flight_plan.h"

#include <cmath>
#include <random>

namespace alignd::sim {

std::vector<FlightFrame> planFlight(const FlightOptions& options) {
  std::vector<FlightFrame> frames;
  frames.reserve(static_cast<std::size_t>(std::max(options.frames, 0)));
  std::mt19937_64 rng(options.seed * 104729u + 3u);
  std::normal_distribution<double> jitter(0.0, 1.0);
  const double periodS = 1.0 / options.fps;
  for (int i = 0; i < options.frames; ++i) {
    FlightFrame f;
    f.frame = i;
    f.timestampNs = options.startNs + static_cast<std::int64_t>(std::llround(i * periodS * 1e9));
    const double timeS = i * periodS;
    if (options.climb) {
      const double s = options.frames > 1 ? static_cast<double>(i) / (options.frames - 1) : 0.0;
      // Warped time: the profile runs faster in some stretches than in others.
      const double warped = s + 0.07 * std::sin(2.0 * CV_PI * s) * std::cos(CV_PI * s);
      const double p = 0.5 + 0.5 * std::cos(3.0 * CV_PI * warped);
      f.altitudeM = options.climbMinM + (options.climbMaxM - options.climbMinM) * p;
    } else {
      f.altitudeM = options.altitudeM;
    }
    if (options.jitterDeg > 0.0) {
      f.rollDeg = options.jitterDeg * jitter(rng);
      f.pitchDeg = options.jitterDeg * jitter(rng);
      f.yawDeg = options.jitterDeg * jitter(rng);
    }
    f.pose =
        RigPose::nadir(0.0, options.speedMps * timeS, f.altitudeM, f.rollDeg, f.pitchDeg, f.yawDeg);
    frames.push_back(f);
  }
  return frames;
}

}  // namespace alignd::sim
