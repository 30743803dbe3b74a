// A disparity offset applied at remap time (remap_offset.h): the fast kernel
// against cv::remap on the shifted map, bit for bit, at both depths; a zero
// offset is the map as built; whole and 1/32 px shifts are the map moved.
#include <cstdint>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <hwy/targets.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "daemon/remap/fast_remapper.h"
#include "daemon/remap/remap_offset.h"
#include "daemon/remap/remapper.h"
#include "tests/unit/remap/test_maps.h"

namespace alignd {
namespace {

using test::Maps;
using test::randomMaps;
using test::rectificationMaps;

cv::Mat texture(cv::Size size, int type, std::uint32_t seed) {
  cv::Mat img(size, type);
  cv::RNG rng(seed);
  rng.fill(img, cv::RNG::UNIFORM, 0.0, type == CV_8UC1 ? 256.0 : 65536.0);
  return img;
}

// A smooth 2-D derivative like a camera's: mostly along the rows, a vertical
// part and a scale change across the image.
cv::Mat smoothDerivative(cv::Size size) {
  cv::Mat d(size.height, offsetBlocksPerRow(size.width), CV_32FC2);
  for (int y = 0; y < d.rows; ++y) {
    for (int b = 0; b < d.cols; ++b) {
      const double u = (b + 0.5) / d.cols - 0.5, v = (y + 0.5) / d.rows - 0.5;
      d.at<cv::Vec2f>(y, b) = cv::Vec2f(static_cast<float>(-1.0 + 0.004 * u - 0.002 * v),
                                        static_cast<float>(0.03 + 0.004 * v));
    }
  }
  return d;
}

cv::Mat randomDerivative(cv::Size size, std::uint32_t seed, double spread) {
  cv::Mat d(size.height, offsetBlocksPerRow(size.width), CV_32FC2);
  cv::RNG rng(seed);
  rng.fill(d, cv::RNG::UNIFORM, -spread, spread);
  return d;
}

cv::Mat remapWith(const std::string& name, const Maps& m, const cv::Mat& dSrcDd, const cv::Mat& src,
                  const DisparityOffset& offset) {
  auto r = makeRemapper(name, {m.xy, m.fraction, src.size(), src.type(), dSrcDd});
  EXPECT_TRUE(r.isOk()) << r.message();
  cv::Mat out(m.xy.size(), src.type(), cv::Scalar(123));
  const Status s = r.value()->remap(src, out, offset);
  EXPECT_TRUE(s.isOk()) << s.message();
  return out;
}

double maxDiff(const cv::Mat& a, const cv::Mat& b) {
  return cv::norm(a, b, cv::NORM_INF);
}

class OffsetDepth : public ::testing::TestWithParam<int> {};

TEST_P(OffsetDepth, ZeroOffsetIsTheMapAsBuilt) {
  const int type = GetParam();
  const cv::Size size(1280, 1024);
  const Maps m = rectificationMaps(size, 23.7);
  const cv::Mat src = texture(size, type, 3);
  const cv::Mat d = smoothDerivative(size);
  cv::Mat plain(size, type);
  cv::remap(src, plain, m.xy, m.fraction, cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar());
  for (const char* name : {"fast", "opencv"}) {
    EXPECT_EQ(maxDiff(remapWith(name, m, d, src, {}), plain), 0.0) << name;
    EXPECT_EQ(maxDiff(remapWith(name, m, cv::Mat(), src, {}), plain), 0.0) << name;
    // A map without a derivative does not move with the disparity.
    EXPECT_EQ(maxDiff(remapWith(name, m, cv::Mat(), src, {3.7, 0, 0}), plain), 0.0) << name;
  }
}

TEST_P(OffsetDepth, FastKernelMatchesOpenCvOnTheShiftedMap) {
  const int type = GetParam();
  const cv::Size size(1280, 1024);
  const Maps m = rectificationMaps(size, 23.7);
  const cv::Mat src = texture(size, type, 5);
  const cv::Mat d = smoothDerivative(size);
  // Sub-pixel and whole shifts both ways, a fraction at every carry, beyond
  // the image's edges, and a plane.
  const std::vector<DisparityOffset> offsets = {
      {1.0 / 64.0, 0, 0}, {0.3, 0, 0},   {-0.7, 0, 0},        {1.5, 0, 0},        {-3.25, 0, 0},
      {11.9, 0, 0},       {-40.3, 0, 0}, {31.0 / 32.0, 0, 0}, {0.4, 1e-3, -2e-3}, {700.0, 0, 0}};
  for (const DisparityOffset& o : offsets) {
    const cv::Mat want = remapWith("opencv", m, d, src, o);
    const cv::Mat got = remapWith("fast", m, d, src, o);
    EXPECT_EQ(maxDiff(want, got), 0.0) << "offset " << o.px << " type " << type;
    if (o.px > 0.1) {
      EXPECT_GT(maxDiff(want, remapWith("opencv", m, d, src, {})), 0.0);
    }
  }
}

TEST_P(OffsetDepth, HostileMapsAndDerivativesMatchOpenCv) {
  const int type = GetParam();
  // Odd sizes (a row tail, a partial last block), random positions around
  // every edge and random large derivatives.
  const cv::Size out(203, 77), srcSize(190, 81);
  const Maps m = randomMaps(out, srcSize, 11);
  const cv::Mat src = texture(srcSize, type, 9);
  for (std::uint32_t seed = 1; seed <= 4; ++seed) {
    const cv::Mat d = randomDerivative(out, seed, 3.0);
    for (const double px : {0.37, -1.9, 6.02}) {
      const DisparityOffset o{px, 0.01, -0.02};
      EXPECT_EQ(maxDiff(remapWith("opencv", m, d, src, o), remapWith("fast", m, d, src, o)), 0.0)
          << "seed " << seed << " offset " << px;
    }
  }
}

TEST_P(OffsetDepth, WholeAndStepShiftsAreTheMapMovedByThem) {
  const int type = GetParam();
  const cv::Size size(640, 480);
  const Maps m = rectificationMaps(size, 5.0);
  const cv::Mat src = texture(size, type, 7);
  // dsrc/dd = (0.5, 0.25): an offset of 4 px moves every source by (2, 1).
  const cv::Mat d(size.height, offsetBlocksPerRow(size.width), CV_32FC2, cv::Scalar(0.5, 0.25));
  Maps moved;
  moved.xy = m.xy + cv::Scalar(2, 1);
  moved.fraction = m.fraction.clone();
  cv::Mat direct(size, type);
  cv::remap(src, direct, moved.xy, moved.fraction, cv::INTER_LINEAR, cv::BORDER_CONSTANT,
            cv::Scalar());
  for (const char* name : {"fast", "opencv"}) {
    EXPECT_EQ(maxDiff(remapWith(name, m, d, src, {4.0, 0, 0}), direct), 0.0) << name;
  }
  // 3/32 px along x (offset 0.1875 at dsrc/dd 0.5): every pixel's fraction
  // carried into its position by hand.
  cv::Mat xy = m.xy.clone(), fraction = m.fraction.clone();
  for (int y = 0; y < size.height; ++y) {
    for (int x = 0; x < size.width; ++x) {
      cv::Vec2s& p = xy.at<cv::Vec2s>(y, x);
      std::uint16_t& f = fraction.at<std::uint16_t>(y, x);
      int fx = (f & 31) + 3;
      p[0] = static_cast<short>(p[0] + fx / 32);
      f = static_cast<std::uint16_t>((f & (31 << 5)) | (fx % 32));
    }
  }
  cv::remap(src, direct, xy, fraction, cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar());
  const cv::Mat dx(size.height, offsetBlocksPerRow(size.width), CV_32FC2, cv::Scalar(0.5, 0.0));
  for (const char* name : {"fast", "opencv"}) {
    EXPECT_EQ(maxDiff(remapWith(name, m, dx, src, {0.1875, 0, 0}), direct), 0.0) << name;
  }
}

INSTANTIATE_TEST_SUITE_P(Depths, OffsetDepth, ::testing::Values(CV_8UC1, CV_16UC1));

TEST(RemapOffset, EverySimdTargetBuiltHereMatchesOpenCv) {
  // As remap_test's target check, with offsets: each target this CPU runs.
  const cv::Size size(640, 512);
  const Maps m = rectificationMaps(size, -17.3);
  const cv::Mat d = smoothDerivative(size);
  int targets = 0;
  for (const std::int64_t target : hwy::SupportedAndGeneratedTargets()) {
    hwy::SetSupportedTargetsForTest(target);
    ++targets;
    for (const int type : {CV_8UC1, CV_16UC1}) {
      const cv::Mat src = texture(size, type, 21);
      for (const double px : {0.45, -3.8, 17.2}) {
        const DisparityOffset o{px, 0.0, 1e-3};
        EXPECT_EQ(maxDiff(remapWith("opencv", m, d, src, o), remapWith("fast", m, d, src, o)), 0.0)
            << FastRemapper::simdTarget() << " type " << type << " offset " << px;
      }
    }
  }
  hwy::SetSupportedTargetsForTest(0);
  EXPECT_GE(targets, 1);
}

TEST(RemapOffset, DerivativeOfTheWrongSizeIsRefused) {
  const Maps m = rectificationMaps({320, 240}, 0.0);
  const cv::Mat wrong(240, 9, CV_32FC2, cv::Scalar(1, 0));  // 10 blocks per row expected
  auto r = makeRemapper("fast", {m.xy, m.fraction, {320, 240}, CV_8UC1, wrong});
  ASSERT_FALSE(r.isOk());
  EXPECT_NE(r.message().find("dSrcDd"), std::string::npos) << r.message();
  const cv::Mat wrongType(240, 10, CV_64FC2, cv::Scalar(1, 0));
  EXPECT_FALSE(makeRemapper("opencv", {m.xy, m.fraction, {320, 240}, CV_8UC1, wrongType}).isOk());
}

}  // namespace
}  // namespace alignd
