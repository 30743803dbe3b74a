#include "daemon/align/fused_map.h"

#include <cmath>
#include <memory>

#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "daemon/align/rig_aligner.h"
#include "tests/unit/align/test_rig.h"

namespace alignd {
namespace {

using test::makeRig;

// A band-limited random texture: every pixel differs from its neighbours, but
// smoothly enough that two bilinear resamplings agree to well under a grey
// level where they should.
cv::Mat texture(cv::Size size, int seed = 1) {
  cv::Mat noise(size, CV_8UC1);
  cv::RNG rng(static_cast<std::uint64_t>(seed));
  rng.fill(noise, cv::RNG::UNIFORM, 0, 256);
  cv::Mat smooth;
  cv::GaussianBlur(noise, smooth, cv::Size(0, 0), 3.0);
  cv::normalize(smooth, smooth, 0, 255, cv::NORM_MINMAX);
  return smooth;
}

RigAligner makeAligner(int cameras = 2) {
  Result<RigAligner> a = RigAligner::create(makeRig(cameras));
  EXPECT_TRUE(a) << a.message();
  return std::move(a).value();
}

// Source positions of a fused map as float (x, y), exactly ix + fx/32.
cv::Mat floatMap(const FusedRectifyMap& m) {
  cv::Mat xy;
  cv::Mat unused;
  cv::convertMaps(m.xy(), m.fraction(), xy, unused, CV_32FC2);
  return xy;
}

bool insideSource(const cv::Vec2f& p, cv::Size s) {
  return p[0] >= 0.0f && p[0] <= static_cast<float>(s.width - 1) && p[1] >= 0.0f &&
         p[1] <= static_cast<float>(s.height - 1);
}

// Bilinear sample of a CV_32FC2 map at a fractional position.
cv::Vec2f sampleBilinear(const cv::Mat& m, double x, double y) {
  const int x0 = static_cast<int>(std::floor(x)), y0 = static_cast<int>(std::floor(y));
  const float ax = static_cast<float>(x - x0), ay = static_cast<float>(y - y0);
  const cv::Vec2f a = m.at<cv::Vec2f>(y0, x0), b = m.at<cv::Vec2f>(y0, x0 + 1);
  const cv::Vec2f c = m.at<cv::Vec2f>(y0 + 1, x0), d = m.at<cv::Vec2f>(y0 + 1, x0 + 1);
  return (a * (1 - ax) + b * ax) * (1 - ay) + (c * (1 - ax) + d * ax) * ay;
}

// The fused map (undistort + rectify + shift in one fixed-point remap) gives
// the image the plain two-step OpenCV path gives: float maps, remap, then
// warpAffine by the shift.
TEST(FusedRectifyMap, MatchesFloatRemapFollowedByShift) {
  const RigAligner aligner = makeAligner(3);
  const RigCalibration& cal = aligner.calibration();
  const cv::Mat src = texture(cal.imageSize);
  for (double d : {0.0, 20.0, 12.4}) {
    std::unique_ptr<MapSet> maps = aligner.buildMaps(d);
    ASSERT_TRUE(maps);
    for (int i = 0; i < aligner.cameraCount(); ++i) {
      SCOPED_TRACE("d " + std::to_string(d) + " camera " + std::to_string(i));
      cv::Mat mx, my, rectified, plain;
      cv::initUndistortRectifyMap(cv::Mat(cal.cameras[i].K), cal.cameras[i].D,
                                  cv::Mat(aligner.rectRotation(i)), cv::Mat(aligner.newCamera(i)),
                                  aligner.outputSize(), CV_32FC1, mx, my);
      cv::remap(src, rectified, mx, my, cv::INTER_LINEAR, cv::BORDER_CONSTANT);
      const cv::Vec2d s = aligner.shiftPerPixel(i) * d;
      const cv::Matx23d shift(1, 0, s[0], 0, 1, s[1]);
      cv::warpAffine(rectified, plain, shift, rectified.size(), cv::INTER_LINEAR,
                     cv::BORDER_CONSTANT);

      cv::Mat fused(aligner.outputSize(), CV_8UC1);
      ASSERT_TRUE(maps->maps[i].apply(src, fused));
      // Compare where both paths have image content, away from its edge: the
      // fused map also fills pixels that the two-step path had cut off at the
      // rectified image's border before shifting.
      cv::Mat white(src.size(), CV_8UC1, cv::Scalar(255)), whiteRect, whitePlain;
      cv::remap(white, whiteRect, mx, my, cv::INTER_LINEAR, cv::BORDER_CONSTANT);
      cv::warpAffine(whiteRect, whitePlain, shift, whiteRect.size(), cv::INTER_LINEAR,
                     cv::BORDER_CONSTANT);
      cv::Mat mask = whitePlain == 255;
      cv::Mat inFused = cv::Mat::zeros(mask.size(), CV_8UC1);
      inFused(maps->maps[i].validRect()).setTo(255);
      mask &= inFused;
      cv::erode(mask, mask, cv::Mat::ones(5, 5, CV_8UC1));
      ASSERT_GT(cv::countNonZero(mask), static_cast<int>(src.total() / 2));
      cv::Mat diff;
      cv::absdiff(fused, plain, diff);
      diff.setTo(0, ~mask);
      EXPECT_LT(cv::sum(diff)[0] / cv::countNonZero(mask), 1.0);
      double worst = 0.0;
      cv::minMaxLoc(diff, nullptr, &worst);
      EXPECT_LE(worst, 8.0);
    }
  }
}

// Building at disparity d is the d = 0 map translated by d·shiftPerPixel.
TEST(FusedRectifyMap, ShiftedMapIsTranslatedZeroMap) {
  const RigAligner aligner = makeAligner(3);
  const cv::Size size = aligner.outputSize();
  const cv::Size source = aligner.calibration().imageSize;
  std::unique_ptr<MapSet> zero = aligner.buildMaps(0.0);
  ASSERT_TRUE(zero);

  // Camera 1, integer disparity: pixel for pixel. Both maps are rounded to
  // 1/32 px on their own, so they may differ by one step.
  ASSERT_NEAR(aligner.shiftPerPixel(1)[0], 1.0, 1e-9);
  ASSERT_NEAR(aligner.shiftPerPixel(1)[1], 0.0, 1e-9);
  constexpr int kD = 16;
  std::unique_ptr<MapSet> shifted = aligner.buildMaps(kD);
  ASSERT_TRUE(shifted);
  const cv::Mat m0 = floatMap(zero->maps[1]);
  const cv::Mat md = floatMap(shifted->maps[1]);
  int compared = 0;
  for (int y = 0; y < size.height; ++y) {
    for (int x = 0; x + kD < size.width; ++x) {
      const cv::Vec2f a = m0.at<cv::Vec2f>(y, x);
      if (!insideSource(a, source)) continue;
      const cv::Vec2f b = md.at<cv::Vec2f>(y, x + kD);
      ASSERT_LE(std::abs(a[0] - b[0]), 1.0 / 32 + 1e-3) << x << "," << y;
      ASSERT_LE(std::abs(a[1] - b[1]), 1.0 / 32 + 1e-3) << x << "," << y;
      ++compared;
    }
  }
  EXPECT_GT(compared, static_cast<int>(size.area() / 2));
  // The d map is the zero map moved right: column x of the zero map is at x + d.
  const cv::Vec2f far = md.at<cv::Vec2f>(size.height / 2, size.width / 2);
  const cv::Vec2f near = m0.at<cv::Vec2f>(size.height / 2, size.width / 2);
  EXPECT_GT(std::abs(far[0] - near[0]), kD / 2.0);

  // Every camera, fractional shifts: sample the shifted map bilinearly where
  // the zero map's pixel (x, y) moved to (the maps are smooth, so this is
  // exact to ~1e-3). The principal point moves by d·s; camera 2, which sits
  // off the rectified plane, is also scaled about it by f'/f.
  const double d = 13.7;
  std::unique_ptr<MapSet> frac = aligner.buildMaps(d);
  ASSERT_TRUE(frac);
  EXPECT_NE(aligner.focalPerPixel(2), 0.0);
  for (int i = 0; i < aligner.cameraCount(); ++i) {
    SCOPED_TRACE("camera " + std::to_string(i));
    const cv::Mat a = floatMap(zero->maps[i]);
    const cv::Mat b = floatMap(frac->maps[i]);
    const cv::Vec2d s = aligner.shiftPerPixel(i) * d;
    const cv::Matx33d k = aligner.newCamera(i);
    const double scale = (k(0, 0) + d * aligner.focalPerPixel(i)) / k(0, 0);
    for (int y = 24; y < size.height - 24; y += 8) {
      for (int x = 24; x < size.width - 24; x += 8) {
        const cv::Vec2f expected = a.at<cv::Vec2f>(y, x);
        if (!insideSource(expected, source)) continue;
        const double u = k(0, 2) + s[0] + (x - k(0, 2)) * scale;
        const double v = k(1, 2) + s[1] + (y - k(1, 2)) * scale;
        const cv::Vec2f got = sampleBilinear(b, u, v);
        ASSERT_LE(cv::norm(got - expected), 0.06) << x << "," << y;
      }
    }
  }
}

TEST(FusedRectifyMap, ApplyWritesIntoPresizedDstWithoutReallocating) {
  const RigAligner aligner = makeAligner();
  std::unique_ptr<MapSet> maps = aligner.buildMaps(10.0);
  ASSERT_TRUE(maps);
  const FusedRectifyMap& map = maps->maps[1];
  EXPECT_EQ(map.xy().type(), CV_16SC2);
  EXPECT_EQ(map.fraction().type(), CV_16UC1);
  EXPECT_EQ(map.outputSize(), aligner.outputSize());
  EXPECT_EQ(map.sourceSize(), aligner.calibration().imageSize);

  for (int type : {CV_8UC1, CV_16UC1, CV_8UC3}) {
    SCOPED_TRACE(type);
    cv::Mat src(aligner.calibration().imageSize, type, cv::Scalar::all(100));
    cv::Mat dst(map.outputSize(), type, cv::Scalar::all(7));
    const uchar* before = dst.data;
    ASSERT_TRUE(map.apply(src, dst));
    ASSERT_TRUE(map.apply(src, dst));
    EXPECT_EQ(dst.data, before);
    EXPECT_EQ(dst.size(), map.outputSize());
    // It really remapped: the valid area is the source's value.
    cv::Mat inside = dst(map.validRect()).reshape(1);
    double lo = 0.0, hi = 0.0;
    cv::minMaxLoc(inside, &lo, &hi);
    EXPECT_EQ(lo, 100.0);
    EXPECT_EQ(hi, 100.0);
  }
}

TEST(FusedRectifyMap, ApplyRefusesWrongDstInsteadOfAllocating) {
  GTEST_FLAG_SET(death_test_style, "threadsafe");
  const RigAligner aligner = makeAligner();
  std::unique_ptr<MapSet> maps = aligner.buildMaps(0.0);
  ASSERT_TRUE(maps);
  const FusedRectifyMap& map = maps->maps[0];
  const cv::Mat src(aligner.calibration().imageSize, CV_8UC1, cv::Scalar(50));
  cv::Mat small(map.outputSize() / 2, CV_8UC1, cv::Scalar(9));
  cv::Mat wrongType(map.outputSize(), CV_16UC1, cv::Scalar(9));
  const uchar* smallData = small.data;
  const uchar* wrongData = wrongType.data;
  // A programming error: fatal in debug builds, refused (false) in release.
  EXPECT_DEBUG_DEATH(EXPECT_FALSE(map.apply(src, small)), "mismatch");
  EXPECT_DEBUG_DEATH(EXPECT_FALSE(map.apply(src, wrongType)), "mismatch");
  EXPECT_EQ(small.data, smallData);
  EXPECT_EQ(small.size(), map.outputSize() / 2);
  EXPECT_EQ(small.at<uchar>(0, 0), 9);
  EXPECT_EQ(wrongType.data, wrongData);
  EXPECT_EQ(wrongType.type(), CV_16UC1);
  FusedRectifyMap empty;
  cv::Mat dst(map.outputSize(), CV_8UC1);
  EXPECT_TRUE(empty.empty());
  EXPECT_DEBUG_DEATH(EXPECT_FALSE(empty.apply(src, dst)), "mismatch");
}

// validRect: nothing inside samples outside the source, and it cannot grow.
// alpha 0 (only valid pixels for cameras 0 and 1) and alpha 1 (all source
// pixels kept, black corners for every camera).
class ValidRect : public ::testing::TestWithParam<double> {};

TEST_P(ValidRect, IsInsideAndMaximal) {
  Result<RigAligner> created = RigAligner::create(makeRig(3), RectifyOptions{GetParam()});
  ASSERT_TRUE(created) << created.message();
  const RigAligner& aligner = created.value();
  const cv::Size source = aligner.calibration().imageSize;
  const cv::Mat white(source, CV_8UC1, cv::Scalar(255));
  for (double d : {0.0, 25.0}) {
    std::unique_ptr<MapSet> maps = aligner.buildMaps(d);
    ASSERT_TRUE(maps);
    cv::Rect overlap(cv::Point(0, 0), aligner.outputSize());
    for (int i = 0; i < aligner.cameraCount(); ++i) {
      SCOPED_TRACE("d " + std::to_string(d) + " camera " + std::to_string(i));
      const FusedRectifyMap& map = maps->maps[i];
      const cv::Rect r = map.validRect();
      overlap &= r;
      ASSERT_GT(r.area(), source.area() / 2);
      const cv::Mat xy = floatMap(map);
      auto valid = [&](int x, int y) { return insideSource(xy.at<cv::Vec2f>(y, x), source); };
      for (int y = r.y; y < r.br().y; ++y) {
        for (int x = r.x; x < r.br().x; ++x) ASSERT_TRUE(valid(x, y)) << x << "," << y;
      }
      // Growing any side by one pixel leaves the output image or takes in an
      // output pixel whose source is outside.
      const cv::Size out = map.outputSize();
      auto columnBlocked = [&](int x) {
        if (x < 0 || x >= out.width) return true;
        for (int y = r.y; y < r.br().y; ++y) {
          if (!valid(x, y)) return true;
        }
        return false;
      };
      auto rowBlocked = [&](int y) {
        if (y < 0 || y >= out.height) return true;
        for (int x = r.x; x < r.br().x; ++x) {
          if (!valid(x, y)) return true;
        }
        return false;
      };
      EXPECT_TRUE(columnBlocked(r.x - 1));
      EXPECT_TRUE(columnBlocked(r.br().x));
      EXPECT_TRUE(rowBlocked(r.y - 1));
      EXPECT_TRUE(rowBlocked(r.br().y));

      // End to end: a white source remaps to pure white over the rectangle
      // (no border fill blended in).
      cv::Mat out8(out, CV_8UC1);
      ASSERT_TRUE(map.apply(white, out8));
      double lo = 0.0;
      cv::minMaxLoc(out8(r), &lo);
      EXPECT_EQ(lo, 255.0);
      if (GetParam() == 1.0) {  // black corners: the rectangle is not everything
        EXPECT_LT(r.area(), out.area());
        cv::minMaxLoc(out8, &lo);
        EXPECT_EQ(lo, 0.0);
      }
    }
    EXPECT_EQ(maps->validOverlap, overlap);
    EXPECT_GT(maps->validOverlap.area(), source.area() / 3);
  }
}

INSTANTIATE_TEST_SUITE_P(Alpha, ValidRect, ::testing::Values(0.0, 1.0));

TEST(FusedRectifyMap, BuildRejectsBadInputWithEmptyMap) {
  const RigCalibration cal = makeRig();
  CameraIntrinsics bad = cal.cameras[0];
  bad.D = cv::Mat::zeros(1, 3, CV_64F);  // OpenCV accepts 4, 5, 8, 12 or 14
  const FusedRectifyMap map =
      FusedRectifyMap::build(bad, cv::Matx33d::eye(), cal.cameras[0].K, cal.imageSize);
  EXPECT_TRUE(map.empty());
}

}  // namespace
}  // namespace alignd
