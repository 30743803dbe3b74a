#pragma once

#include <atomic>
#include <cstdint>

#include "daemon/telemetry/boot_clock.h"
#include "daemon/telemetry/seqlock_ring.h"
#include "drivers/mavlink/mavlink_parser.h"

namespace alignd {

// The vehicle's pose at one host time, interpolated from the telemetry.
// Each part has its own validity and age: the query time minus the time of
// the newest sample at or before it (a query past the newest sample holds
// that sample; nothing is extrapolated).
struct Pose {
  std::int64_t hostNs = 0;  // the query time (CLOCK_MONOTONIC, or UTC for a log)

  bool hasPosition = false;
  double latDeg = 0, lonDeg = 0;
  double altMslM = 0;       // GLOBAL_POSITION_INT.alt
  double altRelativeM = 0;  // above home (GLOBAL_POSITION_INT.relative_alt)
  double velocityNorthMs = 0, velocityEastMs = 0, velocityDownMs = 0;
  std::int64_t positionAgeNs = 0;

  bool hasAttitude = false;
  double rollRad = 0, pitchRad = 0, yawRad = 0;
  std::int64_t attitudeAgeNs = 0;

  // Heights above the ground, each from its own source (the disparity planner
  // chooses among them).
  bool hasRangefinder = false;  // downward DISTANCE_SENSOR, along the sensor axis
  double rangefinderM = 0;
  std::int64_t rangefinderAgeNs = 0;
  bool hasBottomClearance = false;  // ALTITUDE.bottom_clearance
  double bottomClearanceM = 0;
  std::int64_t bottomClearanceAgeNs = 0;
  bool hasTerrainHeight = false;  // TERRAIN_REPORT.current_height
  double terrainHeightM = 0;
  std::int64_t terrainHeightAgeNs = 0;
};

// The autopilot's UTC from SYSTEM_TIME, and how far it is from the host's.
struct AutopilotUtc {
  bool valid = false;
  std::int64_t utcUs = 0;        // the autopilot's UNIX time ...
  std::int64_t bootNs = 0;       // ... at this boot time
  std::int64_t minusHostUs = 0;  // autopilot UTC − host UTC at that moment
};

// Counters of the pose history (one writer, read from any thread).
struct PoseHistoryStats {
  std::atomic<std::uint64_t> positions{0}, attitudes{0}, rangefinder{0}, bottomClearance{0},
      terrain{0};
  std::atomic<std::uint64_t> rangefinderOutOfRange{0};  // outside the sensor's min..max
  std::atomic<std::uint64_t> notDownward{0};            // DISTANCE_SENSOR of another orientation
  // ALTITUDE in UTC before any SYSTEM_TIME or a day from it; a UTC past 5138.
  std::atomic<std::uint64_t> untimed{0};
  std::atomic<std::uint64_t> clockResets{0};
  std::atomic<std::int64_t> clockOffsetNs{0};  // host − boot, the current estimate
  std::atomic<std::int64_t> newestBootNs{0};   // the newest position or attitude sample
};

// The recent telemetry of the followed autopilot, time-stamped on the host
// clock, for the frame path to read at a set's capture time.
//
// Samples are kept by their own boot time (time_boot_ms); a query's host time
// is mapped to boot time by BootClock's estimate, never by the receipt time of
// a packet. TERRAIN_REPORT has no time of its own: it is placed at its receipt
// mapped to boot time (the latest it can have been). ALTITUDE's time_usec is
// taken as boot time below 10^15 µs, as UTC otherwise (placed through
// SYSTEM_TIME, dropped before one came).
//
// Fixed capacity: kCapacity samples per quantity (at 50 Hz, 5 s), held in
// seqlock rings; nothing is allocated after construction.
//
// Thread safety: onMessage() from one thread (the telemetry transport's);
// poseAt(), utc(), lastSampleAgeNs(), stats() from any threads, lock-free:
// they never block the writer or each other and allocate nothing.
class PoseHistory final : public mavlink::MessageSink {
 public:
  static constexpr std::size_t kCapacity = 256;

  struct Options {
    std::int64_t clockWindowNs = 20'000'000'000;
    // Receipt times are UTC (a .tlog) rather than CLOCK_MONOTONIC: the
    // autopilot's UTC is then compared with them directly.
    bool receiptIsUtc = false;
  };

  PoseHistory() : PoseHistory(Options{}) {}
  explicit PoseHistory(const Options& options);

  void onMessage(const mavlink::Message& message) override;

  Pose poseAt(std::int64_t hostNs) const;
  AutopilotUtc utc() const;
  // How old the newest position or attitude sample is at host time `nowNs`;
  // -1 before the first.
  std::int64_t lastSampleAgeNs(std::int64_t nowNs) const;
  const PoseHistoryStats& stats() const { return stats_; }

 private:
  struct PositionSample {
    std::int64_t bootNs;
    double latDeg, lonDeg, altMslM, altRelativeM;
    float vn, ve, vd, unused;
  };
  struct AttitudeSample {
    std::int64_t bootNs;
    float roll, pitch, yaw, unused;
  };
  struct ScalarSample {
    std::int64_t bootNs;
    double value;
  };
  struct UtcSample {
    std::int64_t bootNs, utcUs, minusHostUs;
  };

  void observeBoot(std::int64_t receiptNs, std::int64_t bootNs);
  std::int64_t hostToBoot(std::int64_t hostNs) const {
    return hostNs - stats_.clockOffsetNs.load(std::memory_order_relaxed);
  }

  Options options_;
  BootClock clock_;  // writer only
  PoseHistoryStats stats_;
  SeqlockRing<PositionSample, kCapacity> positions_;
  SeqlockRing<AttitudeSample, kCapacity> attitudes_;
  SeqlockRing<ScalarSample, kCapacity> rangefinder_;
  SeqlockRing<ScalarSample, kCapacity> bottomClearance_;
  SeqlockRing<ScalarSample, kCapacity> terrain_;
  SeqlockRing<UtcSample, 4> utc_;
};

}  // namespace alignd
