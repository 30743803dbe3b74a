#pragma once

#include <functional>
#include <vector>

#include <opencv2/core.hpp>

namespace alignd {

// Where one camera's source image shows a fixed list of output points, as a
// function of the disparity: out[k] is the source position of points[k] at
// disparity d (double precision, what the map holds to 1/32 px). False if a
// point has no source position (ground behind a camera).
using SourcePositions = std::function<bool(double d, std::vector<cv::Point2d>& out)>;
// Makes the SourcePositions of a list of output points (the geometry's own
// per-point work, e.g. the reference rays, is done once here).
using SourceProbe = std::function<SourcePositions(const std::vector<cv::Point2d>& points)>;

// The linearisation tolerance of a disparity offset: 0.01 px of source
// position against maps built at base + Δ (a third of the maps' own 1/32 px).
inline constexpr double kOffsetTolerancePx = 0.01;

// A map's derivative with respect to the disparity, and how far it holds.
struct DisparityDerivative {
  // ∂src/∂d per offset block (remap_offset.h): CV_32FC2, one per 32 output
  // columns and row, at the block's centre (central difference, ±0.5 px).
  cv::Mat dSrcDd;
  // The largest |Δ| (both signs, at most kMaxOffsetRangePx) for which
  // base + Δ·dSrcDd(block) stays within `tolerancePx` of the exact source
  // position at disparity base + Δ, for every pixel of a sample (each
  // block's first and last column, every 16th row and the last): measured,
  // not a bound. 0 if not even 1/16 px holds.
  double rangePx = 0.0;
};

inline constexpr double kMaxOffsetRangePx = 64.0;

// Measures the derivative of a map of `outputSize` at disparity `basePx`.
// Off the frame path (a few ms per megapixel). An empty result (empty
// dSrcDd) if the probe fails.
DisparityDerivative measureDisparityDerivative(cv::Size outputSize, double basePx,
                                               const SourceProbe& probe,
                                               double tolerancePx = kOffsetTolerancePx);

}  // namespace alignd
