#pragma once

// Maps the remap tests share: a payload-like rectification map and hostile
// random maps, in OpenCV's fixed-point form (CV_16SC2 + CV_16UC1).

#include <cstdint>
#include <random>

#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>

namespace alignd::test {

struct Maps {
  cv::Mat xy;
  cv::Mat fraction;
};

// A rectification map like the payload's: 1280x1024-class sensor, f about 9434 px,
// mild distortion, a small rotation, and the principal point moved by `shiftPx`
// (the disparity shift that the fused map carries).
inline Maps rectificationMaps(cv::Size size, double shiftPx, double rotDeg = 0.4) {
  const double f = 9434.0;
  const cv::Matx33d k(f, 0, size.width / 2.0 - 3.5, 0, f * 1.0004, size.height / 2.0 + 2.25, 0, 0,
                      1);
  const cv::Matx<double, 1, 5> dist(-0.21, 0.9, 0.0004, -0.0003, 0.0);
  cv::Vec3d rvec(0.3 * CV_PI / 180.0, -0.2 * CV_PI / 180.0, rotDeg * CV_PI / 180.0);
  cv::Matx33d r;
  cv::Rodrigues(rvec, r);
  cv::Matx33d p = k;
  p(0, 2) += shiftPx;
  Maps m;
  cv::initUndistortRectifyMap(k, dist, r, p, size, CV_16SC2, m.xy, m.fraction);
  return m;
}

// Coordinates anywhere in and around the source (beyond every edge), any
// fraction value including the unused high bits.
inline Maps randomMaps(cv::Size out, cv::Size src, std::uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_int_distribution<int> dx(-40, src.width + 40);
  std::uniform_int_distribution<int> dy(-40, src.height + 40);
  std::uniform_int_distribution<int> df(0, 65535);
  Maps m;
  m.xy.create(out, CV_16SC2);
  m.fraction.create(out, CV_16UC1);
  for (int y = 0; y < out.height; ++y) {
    for (int x = 0; x < out.width; ++x) {
      m.xy.at<cv::Vec2s>(y, x) =
          cv::Vec2s(static_cast<short>(dx(rng)), static_cast<short>(dy(rng)));
      m.fraction.at<std::uint16_t>(y, x) = static_cast<std::uint16_t>(df(rng));
    }
  }
  return m;
}

}  // namespace alignd::test
