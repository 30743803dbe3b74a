#include "daemon/align/disparity_derivative.h"

#include <algorithm>
#include <cmath>

#include "daemon/remap/remap_offset.h"

namespace alignd {
namespace {

constexpr double kStepPx = 0.5;  // central difference step of the derivative

// The worst linearisation error over the sample at base + delta.
double worstError(const SourcePositions& at, double basePx, double delta,
                  const std::vector<cv::Point2d>& base, const std::vector<cv::Vec2f>& slope,
                  std::vector<cv::Point2d>& scratch) {
  if (!at(basePx + delta, scratch)) return HUGE_VAL;
  double worst = 0.0;
  for (std::size_t k = 0; k < base.size(); ++k) {
    const double ex = scratch[k].x - (base[k].x + delta * slope[k][0]);
    const double ey = scratch[k].y - (base[k].y + delta * slope[k][1]);
    worst = std::max(worst, std::hypot(ex, ey));
  }
  return worst;
}

// The largest |delta| on one side (sign) whose error stays within tolerance.
double rangeOneSide(const SourcePositions& at, double basePx, double sign,
                    const std::vector<cv::Point2d>& base, const std::vector<cv::Vec2f>& slope,
                    double tolerancePx) {
  std::vector<cv::Point2d> scratch;
  double good = 0.0;
  double bad = kMaxOffsetRangePx;
  for (double d = 1.0 / 16.0; d <= kMaxOffsetRangePx; d *= 2.0) {
    if (worstError(at, basePx, sign * d, base, slope, scratch) > tolerancePx) {
      bad = d;
      break;
    }
    good = d;
  }
  if (good == kMaxOffsetRangePx) return good;
  for (int i = 0; i < 10; ++i) {
    const double mid = 0.5 * (good + bad);
    if (worstError(at, basePx, sign * mid, base, slope, scratch) > tolerancePx) {
      bad = mid;
    } else {
      good = mid;
    }
  }
  return good;
}

}  // namespace

DisparityDerivative measureDisparityDerivative(cv::Size outputSize, double basePx,
                                               const SourceProbe& probe, double tolerancePx) {
  DisparityDerivative result;
  const int blocks = offsetBlocksPerRow(outputSize.width);
  if (blocks <= 0 || outputSize.height <= 0) return result;

  // The derivative at every block centre.
  std::vector<cv::Point2d> centres;
  centres.reserve(static_cast<std::size_t>(blocks) * static_cast<std::size_t>(outputSize.height));
  for (int y = 0; y < outputSize.height; ++y) {
    for (int b = 0; b < blocks; ++b) {
      centres.emplace_back(offsetBlockCentreX(b, outputSize.width), y);
    }
  }
  const SourcePositions atCentres = probe(centres);
  std::vector<cv::Point2d> plus, minus;
  if (!atCentres || !atCentres(basePx + kStepPx, plus) || !atCentres(basePx - kStepPx, minus)) {
    return result;
  }
  cv::Mat d(outputSize.height, blocks, CV_32FC2);
  for (int y = 0; y < outputSize.height; ++y) {
    cv::Vec2f* row = d.ptr<cv::Vec2f>(y);
    for (int b = 0; b < blocks; ++b) {
      const std::size_t k = static_cast<std::size_t>(y) * static_cast<std::size_t>(blocks) +
                            static_cast<std::size_t>(b);
      row[b] = cv::Vec2f(static_cast<float>((plus[k].x - minus[k].x) / (2.0 * kStepPx)),
                         static_cast<float>((plus[k].y - minus[k].y) / (2.0 * kStepPx)));
    }
  }

  // The sample: each block's first and last column, on every 16th row and the
  // last, with the derivative of its block (what the kernel applies there).
  std::vector<cv::Point2d> sample;
  std::vector<cv::Vec2f> slope;
  for (int y = 0;; y = std::min(y + 16, outputSize.height - 1)) {
    for (int b = 0; b < blocks; ++b) {
      const int x0 = b * kOffsetBlockPx;
      const int x1 = std::min(outputSize.width, x0 + kOffsetBlockPx) - 1;
      for (int x : {x0, x1}) {
        sample.emplace_back(x, y);
        slope.push_back(d.at<cv::Vec2f>(y, b));
      }
    }
    if (y == outputSize.height - 1) break;
  }
  const SourcePositions atSample = probe(sample);
  std::vector<cv::Point2d> base;
  if (!atSample || !atSample(basePx, base)) return result;
  result.dSrcDd = d;
  result.rangePx = std::min(rangeOneSide(atSample, basePx, +1.0, base, slope, tolerancePx),
                            rangeOneSide(atSample, basePx, -1.0, base, slope, tolerancePx));
  return result;
}

}  // namespace alignd
