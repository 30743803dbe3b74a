#include "daemon/align/rig_aligner.h"

#include <cmath>
#include <limits>
#include <memory>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "tests/unit/align/test_rig.h"

namespace alignd {
namespace {

using test::makeRig;

// The common frame is stereoRectify's, with one new camera for everyone.
TEST(RigAligner, UsesStereoRectifyFrame) {
  const RigCalibration cal = makeRig(3);
  Result<RigAligner> created = RigAligner::create(cal);
  ASSERT_TRUE(created) << created.message();
  const RigAligner& a = created.value();
  cv::Mat R1, R2, P1, P2, Q;
  cv::stereoRectify(cv::Mat(cal.cameras[0].K), cal.cameras[0].D, cv::Mat(cal.cameras[1].K),
                    cal.cameras[1].D, cal.imageSize, cv::Mat(cal.R[1]), cv::Mat(cal.T[1]), R1, R2,
                    P1, P2, Q, cv::CALIB_ZERO_DISPARITY, 0.0, cal.imageSize);
  EXPECT_EQ(a.cameraCount(), 3);
  EXPECT_EQ(a.outputSize(), cal.imageSize);
  EXPECT_LE(cv::norm(cv::Mat(a.rectRotation(0)), R1, cv::NORM_INF), 1e-12);
  EXPECT_LE(cv::norm(cv::Mat(a.rectRotation(1)), R2, cv::NORM_INF), 1e-9);  // R1·R^T == R2
  EXPECT_DOUBLE_EQ(a.rectifiedFocalPx(), P1.at<double>(0, 0));
  EXPECT_DOUBLE_EQ(a.baseline(), cv::norm(cal.T[1]));
  for (int i = 0; i < 3; ++i) {
    EXPECT_LE(cv::norm(cv::Mat(a.newCamera(i)), P1.colRange(0, 3), cv::NORM_INF), 1e-12);
    EXPECT_LE(cv::norm(cv::Mat(a.newCamera(i)), P2.colRange(0, 3), cv::NORM_INF), 1e-12);
  }
  EXPECT_EQ(a.shiftPerPixel(0), cv::Vec2d(0, 0));
  EXPECT_NEAR(a.shiftPerPixel(1)[0], 1.0, 1e-12);  // camera 1 is to the right
  EXPECT_NEAR(a.shiftPerPixel(1)[1], 0.0, 1e-12);
}

TEST(RigAligner, DisparityForAltitudeIsFocalTimesBaselineOverDistance) {
  Result<RigAligner> created = RigAligner::create(makeRig());
  ASSERT_TRUE(created);
  const RigAligner& a = created.value();
  const double fB = a.rectifiedFocalPx() * cv::norm(makeRig().T[1]);
  for (double z : {60.0, 80.0, 120.0}) {
    EXPECT_NEAR(a.disparityForAltitude(z), fB / z, 1e-12);
    EXPECT_NEAR(a.altitudeForDisparity(a.disparityForAltitude(z)), z, 1e-9);
  }
  // Plausible magnitude for a 12 cm, 800 px rig at 80 m: about 1.2 px.
  EXPECT_NEAR(a.disparityForAltitude(80.0), 1.2, 0.1);
}

// The heart of the method: ground at depth Z, aligned with d = f·B/Z, lands on
// the same output pixel in every camera. Checked through the real maps: the
// source position each camera's map reads at an output pixel must be where
// that camera really sees the ground point (projected with its own lens).
void expectGroundCoincides(const RigAligner& a, double z) {
  const RigCalibration& cal = a.calibration();
  const double d = a.disparityForAltitude(z);
  std::unique_ptr<MapSet> maps = a.buildMaps(d);
  ASSERT_TRUE(maps);
  const cv::Matx33d k = a.newCamera(0);
  const double f = k(0, 0), cx = k(0, 2), cy = k(1, 2);
  std::vector<cv::Point> pixels;
  for (int v = 120; v < cal.imageSize.height - 120; v += 70) {
    for (int u = 120; u < cal.imageSize.width - 120; u += 90) pixels.emplace_back(u, v);
  }
  for (int i = 0; i < a.cameraCount(); ++i) {
    SCOPED_TRACE("Z " + std::to_string(z) + " camera " + std::to_string(i));
    cv::Mat xy, unused;
    cv::convertMaps(maps->maps[i].xy(), maps->maps[i].fraction(), xy, unused, CV_32FC2);
    std::vector<cv::Point3d> world;  // in camera i's frame
    for (const cv::Point& p : pixels) {
      // The ground point camera 0's aligned image shows at p, at depth z.
      const cv::Vec3d rect((p.x - cx) * z / f, (p.y - cy) * z / f, z);
      const cv::Vec3d cam0 = a.rectRotation(0).t() * rect;
      const cv::Vec3d cami = cal.R[i] * cam0 + cal.T[i];
      world.emplace_back(cami[0], cami[1], cami[2]);
    }
    std::vector<cv::Point2d> seen;
    cv::projectPoints(world, cv::Vec3d(0, 0, 0), cv::Vec3d(0, 0, 0), cv::Mat(cal.cameras[i].K),
                      cal.cameras[i].D, seen);
    for (std::size_t j = 0; j < pixels.size(); ++j) {
      const cv::Vec2f read = xy.at<cv::Vec2f>(pixels[j]);
      EXPECT_NEAR(read[0], seen[j].x, 0.05) << pixels[j];
      EXPECT_NEAR(read[1], seen[j].y, 0.05) << pixels[j];
    }
  }
}

TEST(RigAligner, GroundPointLandsOnSamePixelInEveryCamera) {
  // A close, wide rig makes d large, so a wrong sign or scale shows.
  RigCalibration cal = makeRig(3);
  Result<RigAligner> created = RigAligner::create(cal);
  ASSERT_TRUE(created) << created.message();
  for (double z : {2.0, 5.0, 80.0}) expectGroundCoincides(created.value(), z);
}

// A map built for the wrong distance does not align: the check above can fail.
TEST(RigAligner, WrongDisparityMisaligns) {
  Result<RigAligner> created = RigAligner::create(makeRig());
  ASSERT_TRUE(created);
  const RigAligner& a = created.value();
  const double z = 2.0;
  std::unique_ptr<MapSet> right = a.buildMaps(a.disparityForAltitude(z));
  std::unique_ptr<MapSet> wrong = a.buildMaps(-a.disparityForAltitude(z));
  ASSERT_TRUE(right && wrong);
  cv::Mat r, w, unused;
  cv::convertMaps(right->maps[1].xy(), right->maps[1].fraction(), r, unused, CV_32FC2);
  cv::convertMaps(wrong->maps[1].xy(), wrong->maps[1].fraction(), w, unused, CV_32FC2);
  const cv::Point p(320, 256);
  // Opposite shift: the source column moves by about 2d.
  EXPECT_GT(std::abs(r.at<cv::Vec2f>(p)[0] - w.at<cv::Vec2f>(p)[0]),
            1.5 * a.disparityForAltitude(z));
}

TEST(RigAligner, CameraBelowReferenceShiftsAlongY) {
  Result<RigAligner> created = RigAligner::create(makeRig(3));
  ASSERT_TRUE(created);
  const RigAligner& a = created.value();
  const cv::Vec2d s = a.shiftPerPixel(2);
  // 9 cm below against a 12 cm horizontal baseline.
  EXPECT_NEAR(s[1], 0.09 / a.baseline(), 0.01);
  EXPECT_LT(std::abs(s[0]), 0.05);
  // The maps move along y: the row camera 2 reads at an output pixel changes
  // by about d·s_y between d = 0 and d = 40.
  std::unique_ptr<MapSet> m0 = a.buildMaps(0.0);
  std::unique_ptr<MapSet> m40 = a.buildMaps(40.0);
  ASSERT_TRUE(m0 && m40);
  cv::Mat f0, f40, unused;
  cv::convertMaps(m0->maps[2].xy(), m0->maps[2].fraction(), f0, unused, CV_32FC2);
  cv::convertMaps(m40->maps[2].xy(), m40->maps[2].fraction(), f40, unused, CV_32FC2);
  const cv::Point p(320, 256);
  const cv::Vec2f delta = f0.at<cv::Vec2f>(p) - f40.at<cv::Vec2f>(p);
  EXPECT_NEAR(delta[1], 40.0 * s[1], 2.0);  // source-to-rectified scale is ~1
  EXPECT_LT(std::abs(delta[0]), 3.0);
}

TEST(RigAligner, VerticalPairRectifiesAlongY) {
  // Camera 1 straight below camera 0: stereoRectify picks the vertical case.
  RigCalibration cal = makeRig();
  cal.T[1] = test::translationFor(cal.R[1], {0.001, 0.1, 0.0});
  Result<RigAligner> created = RigAligner::create(cal);
  ASSERT_TRUE(created) << created.message();
  EXPECT_NEAR(std::abs(created->shiftPerPixel(1)[1]), 1.0, 1e-9);
  EXPECT_NEAR(created->shiftPerPixel(1)[0], 0.0, 1e-9);
  expectGroundCoincides(created.value(), 3.0);
}

TEST(RigAligner, RejectsBadInput) {
  RigCalibration cal = makeRig();
  cal.cameras[1].K(0, 0) = -1.0;
  Result<RigAligner> bad = RigAligner::create(cal);
  ASSERT_FALSE(bad);
  EXPECT_NE(bad.message().find("field 'M2'"), std::string::npos) << bad.message();

  for (double alpha : {-0.5, 1.5, std::numeric_limits<double>::quiet_NaN()}) {
    Result<RigAligner> a = RigAligner::create(makeRig(), RectifyOptions{alpha});
    ASSERT_FALSE(a);
    EXPECT_NE(a.message().find("alpha"), std::string::npos) << a.message();
  }
  EXPECT_TRUE(RigAligner::create(makeRig(), RectifyOptions{-1.0}));

  Result<RigAligner> good = RigAligner::create(makeRig());
  ASSERT_TRUE(good);
  EXPECT_EQ(good->buildMaps(std::numeric_limits<double>::quiet_NaN()), nullptr);
  EXPECT_EQ(good->buildMaps(std::numeric_limits<double>::infinity()), nullptr);
  std::unique_ptr<MapSet> maps = good->buildMaps(3.5);
  ASSERT_TRUE(maps);
  EXPECT_EQ(maps->disparityPx, 3.5);
  EXPECT_EQ(maps->maps.size(), 2u);
}

}  // namespace
}  // namespace alignd
