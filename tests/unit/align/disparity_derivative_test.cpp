// A map's derivative with respect to the disparity (disparity_derivative.h,
// RigAligner::buildMaps): maps at base + Δ through the offset against maps
// built directly at base + Δ by OpenCV, in both modes and for a camera beyond
// the second (which moves in two dimensions).
#include <cmath>
#include <cstdint>
#include <iostream>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "daemon/align/disparity_derivative.h"
#include "daemon/align/rig_aligner.h"
#include "daemon/remap/remap_offset.h"
#include "tests/unit/align/test_rig.h"

namespace alignd {
namespace {

// Source positions (x, y) of every output pixel from a fixed-point map, in px.
cv::Mat positions(const cv::Mat& xy, const cv::Mat& fraction) {
  cv::Mat p(xy.size(), CV_64FC2);
  for (int y = 0; y < xy.rows; ++y) {
    for (int x = 0; x < xy.cols; ++x) {
      const cv::Vec2s s = xy.at<cv::Vec2s>(y, x);
      const std::uint16_t f = fraction.at<std::uint16_t>(y, x);
      p.at<cv::Vec2d>(y, x) = cv::Vec2d(s[0] + (f & 31) / 32.0, s[1] + ((f >> 5) & 31) / 32.0);
    }
  }
  return p;
}

struct Worst {
  double px = 0.0;  // the largest |shifted - direct| over both coordinates, in px
  double mean = 0.0;
};

// The offset map (base maps shifted by Δ, as the kernels apply it) against
// the map built at base + Δ, over the pixels whose source lies inside.
Worst compare(const FusedRectifyMap& base, const FusedRectifyMap& direct, double delta) {
  const cv::Size size = base.outputSize();
  cv::Mat xy(size, CV_16SC2), fraction(size, CV_16UC1);
  shiftedMapRows(base.xy(), base.fraction(), base.disparityDerivative(), {delta, 0, 0}, 0,
                 size.height, xy, fraction);
  const cv::Mat a = positions(xy, fraction), b = positions(direct.xy(), direct.fraction());
  Worst w;
  double sum = 0.0;
  std::int64_t n = 0;
  for (int y = 0; y < size.height; ++y) {
    for (int x = 0; x < size.width; ++x) {
      const cv::Vec2d p = a.at<cv::Vec2d>(y, x), q = b.at<cv::Vec2d>(y, x);
      if (q[0] < 0 || q[1] < 0 || q[0] > base.sourceSize().width - 1 ||
          q[1] > base.sourceSize().height - 1) {
        continue;
      }
      const double e = std::max(std::fabs(p[0] - q[0]), std::fabs(p[1] - q[1]));
      w.px = std::max(w.px, e);
      sum += std::hypot(p[0] - q[0], p[1] - q[1]);
      ++n;
    }
  }
  w.mean = n > 0 ? sum / static_cast<double>(n) : 0.0;
  return w;
}

// Float source positions of camera i at disparity d from OpenCV itself
// (initUndistortRectifyMap in the rectified mode), to check the linearisation
// without the maps' 1/32 px steps.
cv::Mat floatMap(const RigAligner& a, int i, double d) {
  cv::Matx33d cam = a.newCamera(i);
  cam(0, 2) += d * a.shiftPerPixel(i)[0];
  cam(1, 2) += d * a.shiftPerPixel(i)[1];
  cam(0, 0) += d * a.focalPerPixel(i);
  cam(1, 1) += d * a.focalPerPixel(i);
  cv::Mat map;
  cv::Mat unused;
  const CameraIntrinsics& lens = a.calibration().cameras[static_cast<std::size_t>(i)];
  cv::initUndistortRectifyMap(cv::Mat(lens.K), lens.D, cv::Mat(a.rectRotation(i)), cv::Mat(cam),
                              a.outputSize(), CV_32FC2, map, unused);
  return map;
}

TEST(DisparityDerivative, OffsetMapsMatchMapsBuiltAtBasePlusDelta) {
  for (const AlignMode mode : {AlignMode::kRectified, AlignMode::kReference}) {
    RectifyOptions o;
    o.mode = mode;
    auto aligner = RigAligner::create(test::makeRig(3), o);
    ASSERT_TRUE(aligner.isOk()) << aligner.message();
    const double basePx = 40.0;
    auto base = aligner->buildMaps(basePx);
    ASSERT_TRUE(base);
    EXPECT_TRUE(base->maps[0].disparityDerivative().empty());  // the reference does not move
    // Measured, not assumed: at least a pixel either way for this rig.
    std::cout << "[ offset   ] mode " << (mode == AlignMode::kReference ? "reference" : "rectified")
              << ": linear to 0.01 px over |delta| <= " << base->offsetRangePx << " px\n";
    EXPECT_GE(base->offsetRangePx, 1.0);
    for (int i = 1; i < 3; ++i) {
      ASSERT_FALSE(base->maps[static_cast<std::size_t>(i)].disparityDerivative().empty()) << i;
      for (const double delta : {0.4, -1.3, base->offsetRangePx, -base->offsetRangePx}) {
        auto direct = aligner->buildMaps(basePx + delta, false);
        ASSERT_TRUE(direct);
        const Worst w = compare(base->maps[static_cast<std::size_t>(i)],
                                direct->maps[static_cast<std::size_t>(i)], delta);
        // Both round to the maps' 1/32 px: one step apart at most.
        EXPECT_LE(w.px, 1.0 / 32.0 + 1e-9) << "camera " << i << " delta " << delta;
        EXPECT_LT(w.mean, 0.02) << "camera " << i << " delta " << delta;
      }
    }
    // The camera beyond the second moves in both dimensions.
    const cv::Vec2f d2 = base->maps[2].disparityDerivative().at<cv::Vec2f>(200, 10);
    EXPECT_GT(std::fabs(d2[1]), 0.5) << d2[0] << "," << d2[1];
  }
}

TEST(DisparityDerivative, LinearWithinTheMeasuredRangeOnOpenCvsOwnMaps) {
  auto aligner = RigAligner::create(test::makeRig(3));
  ASSERT_TRUE(aligner.isOk()) << aligner.message();
  const double basePx = 40.0;
  auto base = aligner->buildMaps(basePx);
  ASSERT_TRUE(base);
  const double range = base->offsetRangePx;
  for (int i = 1; i < 3; ++i) {
    const cv::Mat& d = base->maps[static_cast<std::size_t>(i)].disparityDerivative();
    const cv::Mat at0 = floatMap(aligner.value(), i, basePx);
    for (const double delta : {range, -range, 0.5 * range, 2.5 * range}) {
      const cv::Mat at = floatMap(aligner.value(), i, basePx + delta);
      double worst = 0.0;
      for (int y = 0; y < at.rows; ++y) {
        for (int x = 0; x < at.cols; ++x) {
          const cv::Vec2f j = d.at<cv::Vec2f>(y, x / kOffsetBlockPx);
          const cv::Vec2f p = at0.at<cv::Vec2f>(y, x), q = at.at<cv::Vec2f>(y, x);
          worst =
              std::max(worst, std::hypot(p[0] + delta * j[0] - q[0], p[1] + delta * j[1] - q[1]));
        }
      }
      std::cout << "[ offset   ] camera " << i << " delta " << delta << ": worst " << worst
                << " px\n";
      // Float maps hold about 1e-4 px at these coordinates.
      if (std::fabs(delta) <= range) {
        EXPECT_LE(worst, kOffsetTolerancePx + 2e-4) << "camera " << i << " delta " << delta;
      }
    }
  }
}

TEST(DisparityDerivative, WithoutDerivativeNoOffsetRange) {
  auto aligner = RigAligner::create(test::makeRig(2));
  ASSERT_TRUE(aligner.isOk());
  auto maps = aligner->buildMaps(12.0, false);
  ASSERT_TRUE(maps);
  EXPECT_EQ(maps->offsetRangePx, 0.0);
  EXPECT_TRUE(maps->maps[1].disparityDerivative().empty());
}

}  // namespace
}  // namespace alignd
