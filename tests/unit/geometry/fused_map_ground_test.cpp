// The fused maps of the reference rig against the simulator's geometry: the
// ground point each aligned pixel shows is worked out from the true rig (the
// ray caster's model), not from the maps' own construction.

#include <cmath>
#include <memory>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "daemon/align/rig_aligner.h"
#include "tools/eval/ground_epe.h"
#include "tools/eval/ssim.h"
#include "tools/simulate/ground_scene.h"
#include "tools/simulate/ground_truth.h"
#include "tools/simulate/ray_caster.h"
#include "tools/simulate/reference_rig.h"

namespace alignd {
namespace {

RigAligner referenceAligner(cv::Size size = {1280, 1024}) {
  Result<RigAligner> a = RigAligner::create(sim::referenceRig(size));
  EXPECT_TRUE(a) << a.message();
  return std::move(a).value();
}

eval::EpeStats epeAt(const RigAligner& a, const sim::GroundPlane& plane, double disparityPx) {
  std::unique_ptr<MapSet> maps = a.buildMaps(disparityPx);
  EXPECT_TRUE(maps);
  if (!maps) return {};
  EXPECT_GT(maps->validOverlap.area(), a.outputSize().area() / 2);
  return eval::groundEndPointError(a.calibration(), a, *maps, 1, plane, maps->validOverlap, 4);
}

// Flat ground straight below, across the flight envelope, and tilted by
// gimbal jitter: at the true disparity every aligned pixel of camera 1 shows
// the ground point the reference shows, to the maps' 1/32 px resolution.
TEST(FusedMapGround, TrueDisparityAlignsGroundWithinBudget) {
  const RigAligner a = referenceAligner();
  struct Case {
    double altitude, roll, pitch;
  };
  for (const Case& c :
       {Case{60.0, 0.0, 0.0}, Case{90.0, 0.0, 0.0}, Case{120.0, 0.0, 0.0}, Case{80.0, 1.0, -1.5}}) {
    SCOPED_TRACE("altitude " + std::to_string(c.altitude) + " roll " + std::to_string(c.roll));
    const sim::GroundPlane plane =
        sim::groundPlaneInCam0(sim::RigPose::nadir(0.0, 0.0, c.altitude, c.roll, c.pitch));
    const double d = sim::trueDisparity(a, plane);
    // f·B/Z for the nadir cases, within the rectified focal length's rounding.
    if (c.roll == 0.0) {
      EXPECT_NEAR(d, a.disparityForAltitude(c.altitude), 0.02);
    }
    const eval::EpeStats e = epeAt(a, plane, d);
    ::testing::Test::RecordProperty("epe_mean_" + std::to_string(static_cast<int>(c.altitude)),
                                    std::to_string(e.mean));
    EXPECT_GT(e.samples, 30000u);
    EXPECT_LT(e.mean, 0.3);
    EXPECT_LT(e.p95, 0.3);
  }
}

// The check can fail: a map for the wrong disparity leaves the error the
// disparity is off by, and so does the right disparity for the wrong height.
TEST(FusedMapGround, WrongDisparityGivesLargerError) {
  const RigAligner a = referenceAligner();
  const sim::GroundPlane plane = sim::groundPlaneInCam0(sim::RigPose::nadir(0.0, 0.0, 80.0));
  const double d = sim::trueDisparity(a, plane);
  const double right = epeAt(a, plane, d).mean;
  const eval::EpeStats off = epeAt(a, plane, d + 1.0);
  ::testing::Test::RecordProperty("epe_right", std::to_string(right));
  ::testing::Test::RecordProperty("epe_off_by_1px", std::to_string(off.mean));
  EXPECT_NEAR(off.mean, 1.0, 0.1);
  EXPECT_GT(off.mean, 5.0 * right);
  // Flying at 60 m with the maps of 120 m: half the disparity missing.
  const sim::GroundPlane low = sim::groundPlaneInCam0(sim::RigPose::nadir(0.0, 0.0, 60.0));
  const eval::EpeStats stale = epeAt(a, low, a.disparityForAltitude(120.0));
  EXPECT_NEAR(stale.mean, sim::trueDisparity(a, low) - a.disparityForAltitude(120.0), 0.1);
  EXPECT_GT(stale.mean, 5.0);
}

// The geometry above and the rendered pixels agree: the ray-cast views of the
// reference rig (cropped to 640x512 to keep the test short), aligned with the
// true disparity, leave no residual shift; with a wrong one they leave it.
TEST(FusedMapGround, RenderedViewsAlignAtTrueDisparity) {
  const cv::Size size(640, 512);
  const RigAligner a = referenceAligner(size);
  const sim::RayCaster caster(a.calibration(), 1);
  const sim::GroundScene scene(3);
  const sim::RigPose pose = sim::RigPose::nadir(2.0, -5.0, 70.0);
  sim::RenderSettings settings;
  const cv::Mat raw0 = caster.renderGround(0, pose, scene, settings, 0);
  const cv::Mat raw1 = caster.renderGround(1, pose, scene, settings, 0);
  const double d = sim::trueDisparity(a, sim::groundPlaneInCam0(pose));

  auto residual = [&](double disparity, double* ssimAfter) {
    std::unique_ptr<MapSet> maps = a.buildMaps(disparity);
    EXPECT_TRUE(maps);
    cv::Mat out0(size, raw0.type()), out1(size, raw1.type());
    EXPECT_TRUE(maps->maps[0].apply(raw0, out0));
    EXPECT_TRUE(maps->maps[1].apply(raw1, out1));
    const cv::Rect r = maps->validOverlap;
    *ssimAfter = eval::ssim(out0, out1, r);
    cv::Mat f0, f1;
    out0(r).convertTo(f0, CV_64F);
    out1(r).convertTo(f1, CV_64F);
    cv::Mat window;
    cv::createHanningWindow(window, f0.size(), CV_64F);
    // How far image 1 must move to match image 0.
    return cv::phaseCorrelate(f1, f0, window);
  };
  double ssimRight = 0.0, ssimWrong = 0.0;
  const cv::Point2d right = residual(d, &ssimRight);
  EXPECT_LT(std::abs(right.x), 0.1);
  EXPECT_LT(std::abs(right.y), 0.1);
  const cv::Point2d wrong = residual(d + 2.0, &ssimWrong);
  ::testing::Test::RecordProperty("residual_true_x", std::to_string(right.x));
  ::testing::Test::RecordProperty("residual_wrong_x", std::to_string(wrong.x));
  ::testing::Test::RecordProperty("ssim_true", std::to_string(ssimRight));
  ::testing::Test::RecordProperty("ssim_wrong", std::to_string(ssimWrong));
  EXPECT_NEAR(std::abs(wrong.x), 2.0, 0.2);
  EXPECT_GT(ssimRight, 0.9);
  EXPECT_GT(ssimRight, ssimWrong + 0.2);
  // Before alignment the views are far apart.
  EXPECT_LT(eval::ssim(raw0, raw1, cv::Rect(cv::Point(), size)), ssimRight - 0.2);
}

TEST(Ssim, IdenticalIsOneAndDisagreementLowersIt) {
  cv::Mat a(200, 240, CV_8U);
  cv::RNG rng(5);
  rng.fill(a, cv::RNG::UNIFORM, 0, 256);
  cv::GaussianBlur(a, a, cv::Size(0, 0), 1.5);
  const cv::Rect all(0, 0, a.cols, a.rows);
  EXPECT_NEAR(eval::ssim(a, a, all), 1.0, 1e-12);
  cv::Mat shifted;
  cv::warpAffine(a, shifted, cv::Matx23d(1, 0, 1.5, 0, 1, 0), a.size());
  const double s = eval::ssim(a, shifted, cv::Rect(10, 10, 200, 180));
  EXPECT_LT(s, 0.8);
  EXPECT_GT(s, -1.0);
  // Only the roi counts: garbage outside it changes nothing.
  cv::Mat b = a.clone();
  b(cv::Rect(0, 0, 20, a.rows)).setTo(0);
  EXPECT_NEAR(eval::ssim(a, b, cv::Rect(20, 0, 220, 200)), 1.0, 1e-12);
  EXPECT_LT(eval::ssim(a, b, all), 0.99);
  // Bad input is NaN, not a number that looks like a score.
  EXPECT_TRUE(std::isnan(eval::ssim(a, cv::Mat(10, 10, CV_8U), all)));
  EXPECT_TRUE(std::isnan(eval::ssim(a, a, cv::Rect(0, 0, 5, 5))));
  cv::Mat a16;
  a.convertTo(a16, CV_16U, 257.0);
  EXPECT_NEAR(eval::ssim(a16, a16, all), 1.0, 1e-12);
}

}  // namespace
}  // namespace alignd
