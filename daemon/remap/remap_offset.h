#pragma once

#include <cmath>
#include <cstdint>

#include <opencv2/core.hpp>

#include "daemon/core/status.h"

namespace alignd {

// A disparity offset applied on top of a map at remap time: the map was built
// for a base disparity d0, the image is resampled as if it had been built for
// d0 + Δ(x, y), without building anything.
//
// A change Δ of the disparity moves each output pixel's source position by
// Δ·∂src/∂d. That derivative is a 2-D vector (a camera beyond the second moves
// in two dimensions and changes scale; the reference-geometry mode is a
// homography), kept per offset block of the output when the maps are built
// (RemapSpec::dSrcDd). At remap time block b of row y moves its source by
//   shift32(b, y) = round(32·Δ(cx_b, y)·∂src/∂d(b, y))
// in the map's own 1/32 px steps, added to every pixel of the block before it
// is split into the integer source position and OpenCV's table index. Both
// remappers compute exactly this (shift32 below), so they stay bit-exact with
// each other and with cv::remap on the shifted map; Δ = 0 is the map as built.
//
// The field: a plane Δ(x, y) = px + perColumnPx·x + perRowPx·y over output
// pixels (x, y from the top-left pixel's centre). Constant when the slopes are
// 0; a per-pixel field (parallax) is to come and will take its own path.
struct DisparityOffset {
  double px = 0.0;
  double perColumnPx = 0.0;
  double perRowPx = 0.0;

  bool isZero() const { return px == 0.0 && perColumnPx == 0.0 && perRowPx == 0.0; }
  double at(double x, double y) const { return px + perColumnPx * x + perRowPx * y; }
};

// Output columns per offset block: one block per row of 32 pixels (the fast
// kernel's 8-bit chunk, two of its 16-bit chunks), the last one of a row
// possibly narrower.
inline constexpr int kOffsetBlockPx = 32;

inline int offsetBlocksPerRow(int width) {
  return (width + kOffsetBlockPx - 1) / kOffsetBlockPx;
}

// The column where a block's offset is evaluated: the centre of its pixels.
inline double offsetBlockCentreX(int block, int width) {
  const int x0 = block * kOffsetBlockPx;
  const int n = width - x0 < kOffsetBlockPx ? width - x0 : kOffsetBlockPx;
  return x0 + 0.5 * (n - 1);
}

// A block's source move in 1/32 px. `dSrcDd` is the block's ∂src/∂d; the
// result is saturated far outside any image (|shift| <= 2^20 px).
struct Shift32 {
  std::int32_t x = 0;
  std::int32_t y = 0;
};
inline Shift32 shift32(const DisparityOffset& offset, const cv::Vec2f& dSrcDd, int block, int y,
                       int width) {
  constexpr double kMax = 32.0 * (1 << 20);
  const double d = offset.at(offsetBlockCentreX(block, width), y);
  const auto one = [&](float j) {
    double v = 32.0 * d * static_cast<double>(j);
    if (!(v == v)) v = kMax;  // NaN: far outside, reads as 0
    v = v < -kMax ? -kMax : (v > kMax ? kMax : v);
    return static_cast<std::int32_t>(std::lrint(v));
  };
  return {one(dSrcDd[0]), one(dSrcDd[1])};
}

// Checks a derivative for a map of `outputSize`: CV_32FC2 of
// offsetBlocksPerRow(width) columns and height rows, or empty (the map does
// not move with the disparity: the reference camera).
Status validateDisparityDerivative(const cv::Mat& dSrcDd, cv::Size outputSize);

// cv::remap of src through the map (xy, fraction) shifted by `offset` per
// block (dSrcDd as above, not empty). The shifted map is made a few rows at a
// time in a buffer on the stack: no allocation; dst pre-sized, as cv::remap's
// contract in remapper.h. The definition the fast kernel's offset path matches.
void remapOpenCvWithOffset(const cv::Mat& src, cv::Mat& dst, const cv::Mat& xy,
                           const cv::Mat& fraction, const cv::Mat& dSrcDd,
                           const DisparityOffset& offset);

// Rows [y0, y1) of the shifted map, columns [0, width): the integer positions
// into `xyOut` (CV_16SC2, saturated) and the table index into `fractionOut`
// (CV_16UC1), each of (y1 - y0) rows and the map's width.
void shiftedMapRows(const cv::Mat& xy, const cv::Mat& fraction, const cv::Mat& dSrcDd,
                    const DisparityOffset& offset, int y0, int y1, cv::Mat& xyOut,
                    cv::Mat& fractionOut);

}  // namespace alignd
