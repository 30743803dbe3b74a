#include "daemon/telemetry/ground_height.h"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

namespace alignd {
namespace {

constexpr std::int64_t kMs = 1'000'000;

Pose everything() {
  Pose p;
  p.hasAttitude = true;
  p.rollRad = 0.1;
  p.pitchRad = -0.2;
  p.hasRangefinder = true;
  p.rangefinderM = 40.0;
  p.rangefinderAgeNs = 30 * kMs;
  p.hasBottomClearance = true;
  p.bottomClearanceM = 39.0;
  p.hasTerrainHeight = true;
  p.terrainHeightM = 38.0;
  p.hasPosition = true;
  p.altRelativeM = 45.0;
  return p;
}

TEST(GroundHeight, RangefinderFirstCorrectedForTheAttitude) {
  const GroundHeight h = groundHeight(everything());
  EXPECT_EQ(h.source, HeightSource::kRangefinder);
  EXPECT_STREQ(heightSourceName(h.source), "rangefinder");
  EXPECT_NEAR(h.heightM, 40.0 * std::cos(0.1) * std::cos(0.2), 1e-12);
  EXPECT_EQ(h.ageNs, 30 * kMs);
}

TEST(GroundHeight, EachSourceInTurnWhenTheOnesBeforeAreStaleOrMissing) {
  Pose p = everything();
  p.rangefinderAgeNs = 2500 * kMs;  // stale
  EXPECT_EQ(groundHeight(p).source, HeightSource::kBottomClearance);
  EXPECT_DOUBLE_EQ(groundHeight(p).heightM, 39.0);
  p.hasBottomClearance = false;
  EXPECT_EQ(groundHeight(p).source, HeightSource::kTerrain);
  p.terrainHeightM = std::nan("");
  EXPECT_EQ(groundHeight(p).source, HeightSource::kRelativeAltitude);
  EXPECT_STREQ(heightSourceName(groundHeight(p).source), "relative_alt");
  p.altRelativeM = -3.0;  // below home: no height above the ground
  EXPECT_EQ(groundHeight(p).source, HeightSource::kNone);
  EXPECT_STREQ(heightSourceName(HeightSource::kNone), "none");
  // A longer staleness limit takes the rangefinder again.
  EXPECT_EQ(groundHeight(p, 3000 * kMs).source, HeightSource::kRangefinder);
}

TEST(GroundHeight, NoRangefinderWithoutAFreshAttitude) {
  Pose p = everything();
  p.attitudeAgeNs = 2500 * kMs;
  EXPECT_EQ(groundHeight(p).source, HeightSource::kBottomClearance);
  p = everything();
  p.hasAttitude = false;
  EXPECT_EQ(groundHeight(p).source, HeightSource::kBottomClearance);
  p = everything();
  p.rollRad = std::numbers::pi / 2 + 0.1;  // upside down: the range is not a height
  EXPECT_EQ(groundHeight(p).source, HeightSource::kBottomClearance);
}

}  // namespace
}  // namespace alignd
