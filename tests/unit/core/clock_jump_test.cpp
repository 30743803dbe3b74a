#include "daemon/core/clock_jump.h"

#include <gtest/gtest.h>

#include <cstdint>

namespace alignd {
namespace {

constexpr std::int64_t kMs = 1'000'000;
constexpr std::int64_t kPeriod = 200 * kMs;

TEST(ClockJump, ReceiveJitterBelowTheThresholdIsNoJump) {
  ClockJumpDetector d(500 * kMs);
  std::int64_t device = 123'456 * kMs;  // the camera's own epoch
  std::int64_t host = 9'000'000 * kMs;
  for (int i = 0; i < 50; ++i) {
    const std::int64_t jitter = (i % 7) * 30 * kMs;  // up to 180 ms late
    EXPECT_EQ(d.observe(device, host + jitter), 0) << "frame " << i;
    device += kPeriod;
    host += kPeriod;
  }
  EXPECT_EQ(d.jumps(), 0u);
}

TEST(ClockJump, ForwardAndBackwardStepsAreCountedWithTheirSize) {
  ClockJumpDetector d(500 * kMs);
  std::int64_t device = 1'000 * kMs;
  std::int64_t host = 5'000'000 * kMs;
  auto step = [&](std::int64_t deviceStep) {
    device += kPeriod + deviceStep;
    host += kPeriod;
    return d.observe(device, host);
  };
  EXPECT_EQ(d.observe(device, host), 0);  // the first frame is the reference
  EXPECT_EQ(step(0), 0);
  EXPECT_EQ(step(800 * kMs), 800 * kMs);
  EXPECT_EQ(step(0), 0);  // the new offset holds: one jump, not one per frame
  EXPECT_EQ(step(-3'600'000 * kMs), -3'600'000 * kMs);
  EXPECT_EQ(step(0), 0);
  EXPECT_EQ(d.jumps(), 2u);
  EXPECT_EQ(d.backward(), 1u);
  EXPECT_EQ(d.lastJumpNs(), -3'600'000 * kMs);
  // Just above and at the threshold.
  EXPECT_EQ(step(501 * kMs), 501 * kMs);
  EXPECT_EQ(step(500 * kMs), 0);
  EXPECT_EQ(d.jumps(), 3u);
}

TEST(ClockJump, ARestartedStreamIsANewReferenceAndNoTimestampIsNoJump) {
  ClockJumpDetector d(500 * kMs);
  EXPECT_EQ(d.observe(10 * kMs, 1'000 * kMs), 0);
  d.restart();  // reconnected: the camera's clock starts again near zero
  EXPECT_EQ(d.observe(kMs, 90'000 * kMs), 0);
  EXPECT_EQ(d.observe(0, 90'200 * kMs), 0);  // no device timestamp: skipped
  EXPECT_EQ(d.observe(kMs + kPeriod, 90'200 * kMs), 0);
  EXPECT_EQ(d.jumps(), 0u);
}

TEST(ClockJump, ThresholdZeroWatchesNothing) {
  ClockJumpDetector d(0);
  EXPECT_EQ(d.observe(kMs, kMs), 0);
  EXPECT_EQ(d.observe(100'000 * kMs, 2 * kMs), 0);
  EXPECT_EQ(d.jumps(), 0u);
}

}  // namespace
}  // namespace alignd
