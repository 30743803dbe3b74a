#include "daemon/pipeline/planner/disparity_planner.h"

#include <chrono>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>

#include "tests/unit/align/test_rig.h"

namespace alignd {
namespace {

using namespace std::chrono_literals;

class DisparityPlannerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    auto a = RigAligner::create(test::makeRig(2));
    ASSERT_TRUE(a) << a.message();
    aligner_ = std::make_unique<RigAligner>(std::move(a).value());
    for (int c = 0; c < 2; ++c) {
      frames_[c].image = cv::Mat(512, 640, CV_8UC1, cv::Scalar(0));
      frames_[c].info.camera = c;
    }
  }
  std::unique_ptr<DisparityPlanner> make(PlannerOptions o, double startPx,
                                         DisparitySource source = DisparitySource::kFixed) {
    auto p = DisparityPlanner::create(std::move(o), *aligner_, aligner_->buildMaps(startPx), source,
                                      aligner_->outputSize(), CV_8UC1);
    EXPECT_TRUE(p) << p.message();
    return p ? std::move(p).value() : nullptr;
  }
  FrameSet set(std::uint64_t sequence) {
    FrameSet s;
    s.cameras = 2;
    s.seq = sequence;
    for (int c = 0; c < 2; ++c) {
      frames_[c].info.sequence = sequence;
      s.frames[c] = &frames_[c];
    }
    return s;
  }
  std::unique_ptr<RigAligner> aligner_;
  Frame frames_[2];
};

// A request is built off the calling thread; a set planned before the swap
// keeps its maps, the next set gets the new ones with the request's source.
TEST_F(DisparityPlannerTest, RequestSwapsInBetweenSetsAndEarlierSetsKeepTheirMaps) {
  auto p = make({}, 10.0);
  ASSERT_TRUE(p);
  p->start();
  FrameSet s0 = set(0);
  SetPlan first;
  std::string why;
  ASSERT_TRUE(p->plan(s0, first, &why));
  EXPECT_EQ(first.mapsDisparityPx, 10.0);
  EXPECT_EQ(first.offsetPx, 0.0);
  EXPECT_EQ(first.disparityPx(), 10.0);
  EXPECT_EQ(first.source, DisparitySource::kFixed);
  ASSERT_TRUE(p->request(12.5, DisparitySource::kControl));
  SetPlan later;
  for (int i = 0; i < 500 && later.mapsDisparityPx != 12.5; ++i) {
    std::this_thread::sleep_for(5ms);
    FrameSet s = set(1);
    ASSERT_TRUE(p->plan(s, later, &why));
  }
  EXPECT_EQ(later.mapsDisparityPx, 12.5);
  EXPECT_EQ(later.source, DisparitySource::kControl);
  EXPECT_EQ(later.maps->disparityPx, 12.5);
  // The first set still holds the maps it was planned with.
  EXPECT_EQ(first.maps->disparityPx, 10.0);
  EXPECT_EQ(first.maps->maps.size(), 2u);
  const PlannerStats st = p->stats();
  EXPECT_EQ(st.mapSwaps, 1u);
  EXPECT_EQ(st.disparityPx, 12.5);
  EXPECT_EQ(st.disparitySource, DisparitySource::kControl);
  EXPECT_FALSE(p->request(1e9, DisparitySource::kControl));
  p->stop();
}

// Re-alignment: every set gets maps for exactly its recorded maps' disparity,
// the recorded offset on top, its recorded seq and source, the maps built by
// the builder ahead of time.
TEST_F(DisparityPlannerTest, RecordedSetsGetTheirRecordedDisparity) {
  PlannerOptions o;
  const std::vector<double> px = {10.0, 10.0, 10.25, 10.25, 11.0, 10.0, 10.25};
  // The offset on top of each set's maps, as recorded (SetPlan::offsetPx).
  const std::vector<double> offset = {0.0, 0.375, -0.5, 0.0, 1.125, 0.0, 0.0625};
  for (std::size_t k = 0; k < px.size(); ++k) {
    o.recordedSets.push_back(
        {100 + k, px[k], k == 0 ? DisparitySource::kFixed : DisparitySource::kTracked, offset[k]});
  }
  auto p = make(o, 10.0);
  ASSERT_TRUE(p);
  p->start();
  for (std::size_t k = 0; k < px.size(); ++k) {
    FrameSet s = set(k);
    SetPlan plan;
    std::string why;
    ASSERT_TRUE(p->plan(s, plan, &why)) << why;
    EXPECT_EQ(plan.mapsDisparityPx, px[k]) << k;
    EXPECT_EQ(plan.maps->disparityPx, px[k]) << k;
    EXPECT_EQ(plan.offsetPx, offset[k]) << k;
    EXPECT_EQ(s.seq, 100 + k);
    EXPECT_EQ(plan.source, k == 0 ? DisparitySource::kFixed : DisparitySource::kTracked);
  }
  EXPECT_EQ(p->stats().mapSwaps, 4u);
  EXPECT_FALSE(p->request(12.0, DisparitySource::kControl)) << "recorded disparities only";
  p->stop();
}

TEST_F(DisparityPlannerTest, RecordedSetsRejectMismatchedAndMissingRows) {
  PlannerOptions o;
  o.recordedSets = {{0, 10.0, DisparitySource::kFixed}, {1, 10.0, DisparitySource::kFixed}};
  auto p = make(o, 10.0);
  ASSERT_TRUE(p);
  p->start();
  std::string why;
  SetPlan plan;
  FrameSet s = set(1);
  frames_[1].info.sequence = 0;
  EXPECT_FALSE(p->plan(s, plan, &why));
  EXPECT_NE(why.find("paired with frame 0 of camera 1"), std::string::npos) << why;
  FrameSet beyond = set(2);
  EXPECT_FALSE(p->plan(beyond, plan, &why));
  EXPECT_NE(why.find("has no recorded set"), std::string::npos) << why;
  p->stop();
}

TEST_F(DisparityPlannerTest, RecordedSetsExcludeTracking) {
  PlannerOptions o;
  o.trackDisparity = true;
  o.recordedSets = {{0, 10.0, DisparitySource::kFixed}};
  auto p = DisparityPlanner::create(o, *aligner_, aligner_->buildMaps(10.0),
                                    DisparitySource::kFixed, aligner_->outputSize(), CV_8UC1);
  ASSERT_FALSE(p);
  EXPECT_NE(p.message().find("exclude each other"), std::string::npos) << p.message();
}

// Who wins: only a disparity that did not come from the trackers re-seeds them.
TEST(DisparityPlannerPolicy, NonTrackedSourcesReseedTheTrackers) {
  EXPECT_TRUE(DisparityPlanner::reseedsTrackers(DisparitySource::kFixed));
  EXPECT_TRUE(DisparityPlanner::reseedsTrackers(DisparitySource::kAltitude));
  EXPECT_TRUE(DisparityPlanner::reseedsTrackers(DisparitySource::kControl));
  EXPECT_FALSE(DisparityPlanner::reseedsTrackers(DisparitySource::kTracked));
}

}  // namespace
}  // namespace alignd
