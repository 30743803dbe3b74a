#include "daemon/telemetry/set_pose_lookup.h"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

namespace alignd {
namespace {

constexpr std::int64_t kMs = 1'000'000;
constexpr double kDeg = 180.0 / std::numbers::pi;

Pose sample() {
  Pose p;
  p.hasPosition = true;
  p.latDeg = 47.3977419;
  p.lonDeg = 8.5455938;
  p.altMslM = 488.25;
  p.altRelativeM = 80.0;
  p.positionAgeNs = 12 * kMs;
  p.hasAttitude = true;
  p.rollRad = 0.05;
  p.pitchRad = -0.1;
  p.yawRad = -0.5;  // ATTITUDE's -pi..pi
  p.attitudeAgeNs = 30 * kMs;
  return p;
}

TEST(TelemetryPoseLookup, DegreesYawFromNorthAndTheOlderAge) {
  const SetPose s = TelemetryPoseLookup::fromPose(sample(), 2000 * kMs);
  EXPECT_DOUBLE_EQ(s.latDeg, 47.3977419);
  EXPECT_DOUBLE_EQ(s.lonDeg, 8.5455938);
  EXPECT_DOUBLE_EQ(s.altMslM, 488.25);
  EXPECT_DOUBLE_EQ(s.altAglM, 80.0);  // relative_alt: the only height source here
  EXPECT_NEAR(s.rollDeg, 0.05 * kDeg, 1e-12);
  EXPECT_NEAR(s.pitchDeg, -0.1 * kDeg, 1e-12);
  EXPECT_NEAR(s.yawDeg, 360.0 - 0.5 * kDeg, 1e-9);
  EXPECT_DOUBLE_EQ(s.telemetryAgeMs, 30.0);
  EXPECT_TRUE(s.hasPosition());
  EXPECT_TRUE(s.hasAttitude());
}

TEST(TelemetryPoseLookup, TheRangefinderWinsTheHeightAboveGround) {
  Pose p = sample();
  p.hasRangefinder = true;
  p.rangefinderM = 70.0;
  p.rangefinderAgeNs = 5 * kMs;
  const SetPose s = TelemetryPoseLookup::fromPose(p, 2000 * kMs);
  EXPECT_NEAR(s.altAglM, 70.0 * std::cos(0.05) * std::cos(0.1), 1e-12);
}

TEST(TelemetryPoseLookup, StalePartsAreUnknown) {
  Pose p = sample();
  p.attitudeAgeNs = 2500 * kMs;
  SetPose s = TelemetryPoseLookup::fromPose(p, 2000 * kMs);
  EXPECT_TRUE(s.hasPosition());
  EXPECT_FALSE(s.hasAttitude());
  EXPECT_TRUE(std::isnan(s.rollDeg));
  EXPECT_DOUBLE_EQ(s.telemetryAgeMs, 12.0);
  p.positionAgeNs = 2500 * kMs;
  s = TelemetryPoseLookup::fromPose(p, 2000 * kMs);
  EXPECT_FALSE(s.hasPosition());
  EXPECT_TRUE(std::isnan(s.altMslM));
  EXPECT_TRUE(std::isnan(s.altAglM));
  EXPECT_TRUE(std::isnan(s.telemetryAgeMs));
  s = TelemetryPoseLookup::fromPose(Pose{}, 2000 * kMs);
  EXPECT_FALSE(s.hasPosition());
  EXPECT_FALSE(s.hasAttitude());
}

TEST(TelemetryPoseLookup, LooksUpTheHistoryAtTheCaptureTime) {
  // Two positions 100 ms apart (boot time = host time - 1 s); a set captured
  // half way between them gets the interpolated position.
  PoseHistory history;
  auto position = [](std::int64_t receiptNs, std::uint32_t bootMs, double lat) {
    mavlink::GlobalPositionInt p;
    p.timeBootMs = bootMs;
    p.lat = static_cast<std::int32_t>(std::lround(lat * 1e7));
    p.lon = 85455938;
    p.alt = 488000;
    p.relativeAlt = 80000;
    mavlink::Message m;
    m.receiptNs = receiptNs;
    m.payload = p;
    return m;
  };
  history.onMessage(position(1000 * kMs + 1000 * kMs, 1000, 47.0));
  history.onMessage(position(1100 * kMs + 1000 * kMs, 1100, 47.001));
  const TelemetryPoseLookup lookup(history);
  const SetPose s = lookup.poseAt(2050 * kMs);
  EXPECT_NEAR(s.latDeg, 47.0005, 1e-9);
  EXPECT_NEAR(s.lonDeg, 8.5455938, 1e-9);
  EXPECT_NEAR(s.altMslM, 488.0, 1e-9);
  EXPECT_NEAR(s.telemetryAgeMs, 50.0, 1e-9);
}

}  // namespace
}  // namespace alignd
