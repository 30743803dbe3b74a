// How far ahead the disparity tracker predicts: the measured time from a
// measurement to the first set aligned with the maps it asked for.
#include <gtest/gtest.h>

#include "daemon/align/disparity_tracker.h"

namespace alignd {
namespace {

constexpr std::int64_t kMs = 1'000'000;

DisparityTracker makeTracker(double predictIntervals) {
  TrackerOptions o;
  o.predictIntervals = predictIntervals;
  Result<DisparityTracker> t =
      DisparityTracker::create(o, cv::Size(640, 512), CV_8UC1, {1.0, 0.0}, 10.0);
  EXPECT_TRUE(t) << t.message();
  return std::move(t.value());
}

TEST(SwapLatency, NoneObservedMeansHalfAnIntervalPlusTheConfiguredIntervals) {
  DisparityTracker t = makeTracker(0.5);
  EXPECT_LT(t.swapLatencyS(), 0.0);
  // No measurement yet: no interval either, so no prediction at all.
  EXPECT_DOUBLE_EQ(t.horizonS(), 0.0);

  // Two measurements 400 ms apart (every 2nd set: a set is 200 ms). With no
  // latency observed the maps are taken to come one set after their
  // measurement: 0.2 s + 0.5 x (0.4 s - 0.2 s).
  cv::Mat texture(512, 640, CV_8UC1);
  cv::RNG rng(17);
  rng.fill(texture, cv::RNG::UNIFORM, 0, 256);
  const cv::Rect overlap(0, 0, texture.cols, texture.rows);
  for (std::int64_t ms : {1000, 1400}) {
    const DisparityTracker::Update u = t.update(texture, texture, overlap, 10.0, ms * kMs);
    ASSERT_TRUE(u.measurement.valid) << "at " << ms << " ms";
  }
  EXPECT_LT(t.swapLatencyS(), 0.0);
  EXPECT_NEAR(t.horizonS(), 0.2 + 0.5 * (0.4 - 0.2), 1e-9);
  // Once a latency is observed it replaces the one set.
  t.observeSwapLatency(600 * kMs);
  EXPECT_NEAR(t.horizonS(), 0.6 + 0.5 * (0.4 - 0.2), 1e-9);
}

TEST(SwapLatency, TheMedianOfTheLastLatenciesIsPredictedOverAndOneOutlierDoesNotMoveIt) {
  DisparityTracker t = makeTracker(0.0);
  for (std::int64_t ms : {600, 650, 5000, 600, 620}) t.observeSwapLatency(ms * kMs);
  EXPECT_NEAR(t.swapLatencyS(), 0.62, 1e-12);
  EXPECT_NEAR(t.horizonS(), 0.62, 1e-12);
  // A backlog builds up: the latency follows it within the window.
  for (std::int64_t ms : {1400, 1500, 1600}) t.observeSwapLatency(ms * kMs);
  EXPECT_NEAR(t.swapLatencyS(), 1.4, 1e-12);
  t.observeSwapLatency(-5 * kMs);  // a set older than its measurement: ignored
  EXPECT_NEAR(t.swapLatencyS(), 1.4, 1e-12);
}

}  // namespace
}  // namespace alignd
