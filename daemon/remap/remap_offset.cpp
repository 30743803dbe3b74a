#include "daemon/remap/remap_offset.h"

#include <algorithm>
#include <cstdint>
#include <string>

#include <opencv2/imgproc.hpp>

namespace alignd {

Status validateDisparityDerivative(const cv::Mat& dSrcDd, cv::Size outputSize) {
  if (dSrcDd.empty()) return Status::ok();
  if (dSrcDd.type() != CV_32FC2 || dSrcDd.rows != outputSize.height ||
      dSrcDd.cols != offsetBlocksPerRow(outputSize.width)) {
    return Status::error("remap map: field 'dSrcDd': must be CV_32FC2 of " +
                         std::to_string(offsetBlocksPerRow(outputSize.width)) + "x" +
                         std::to_string(outputSize.height) +
                         " (one per block of 32 output columns and row)");
  }
  return Status::ok();
}

void shiftedMapRows(const cv::Mat& xy, const cv::Mat& fraction, const cv::Mat& dSrcDd,
                    const DisparityOffset& offset, int y0, int y1, cv::Mat& xyOut,
                    cv::Mat& fractionOut) {
  const int width = xy.cols;
  const int blocks = offsetBlocksPerRow(width);
  for (int y = y0; y < y1; ++y) {
    const cv::Vec2s* pxy = xy.ptr<cv::Vec2s>(y);
    const std::uint16_t* pf = fraction.ptr<std::uint16_t>(y);
    const cv::Vec2f* pd = dSrcDd.ptr<cv::Vec2f>(y);
    cv::Vec2s* oxy = xyOut.ptr<cv::Vec2s>(y - y0);
    std::uint16_t* of = fractionOut.ptr<std::uint16_t>(y - y0);
    for (int b = 0; b < blocks; ++b) {
      const Shift32 s = shift32(offset, pd[b], b, y, width);
      const int x1 = std::min(width, (b + 1) * kOffsetBlockPx);
      for (int x = b * kOffsetBlockPx; x < x1; ++x) {
        const std::int64_t px = std::int64_t{pxy[x][0]} * 32 + (pf[x] & 31u) + s.x;
        const std::int64_t py = std::int64_t{pxy[x][1]} * 32 + ((pf[x] >> 5) & 31u) + s.y;
        const std::int64_t ix = px >> 5;  // floor: arithmetic shift
        const std::int64_t iy = py >> 5;
        oxy[x] = cv::Vec2s(static_cast<short>(std::clamp<std::int64_t>(ix, -32768, 32767)),
                           static_cast<short>(std::clamp<std::int64_t>(iy, -32768, 32767)));
        of[x] = static_cast<std::uint16_t>(((py & 31) << 5) | (px & 31));
      }
    }
  }
}

void remapOpenCvWithOffset(const cv::Mat& src, cv::Mat& dst, const cv::Mat& xy,
                           const cv::Mat& fraction, const cv::Mat& dSrcDd,
                           const DisparityOffset& offset) {
  // 8192 pixels of shifted map per step (48 KiB on the stack); a row wider
  // than that goes one row at a time in pieces of it.
  constexpr int kBufferPx = 8192;
  alignas(16) cv::Vec2s xyBuffer[kBufferPx];
  alignas(16) std::uint16_t fractionBuffer[kBufferPx];
  const int width = xy.cols;
  if (width > kBufferPx) {
    for (int y = 0; y < xy.rows; ++y) {
      for (int x0 = 0; x0 < width; x0 += kBufferPx) {
        const int n = std::min(kBufferPx, width - x0);
        // shiftedMapRows works on whole rows; shift this row's piece through a
        // one-row view that starts at x0 (blocks stay aligned: kBufferPx is a
        // multiple of kOffsetBlockPx).
        cv::Mat xyPart(1, n, CV_16SC2, xyBuffer);
        cv::Mat fractionPart(1, n, CV_16UC1, fractionBuffer);
        const int b0 = x0 / kOffsetBlockPx;
        const int b1 = offsetBlocksPerRow(x0 + n);
        const cv::Mat xyRow = xy(cv::Rect(x0, y, n, 1));
        const cv::Mat fractionRow = fraction(cv::Rect(x0, y, n, 1));
        const cv::Mat dRow = dSrcDd(cv::Rect(b0, y, b1 - b0, 1));
        // The offset is evaluated in the full image's columns and row.
        DisparityOffset local = offset;
        local.px = offset.at(x0, y);
        local.perRowPx = 0.0;
        shiftedMapRows(xyRow, fractionRow, dRow, local, 0, 1, xyPart, fractionPart);
        cv::Mat out = dst(cv::Rect(x0, y, n, 1));
        cv::remap(src, out, xyPart, fractionPart, cv::INTER_LINEAR, cv::BORDER_CONSTANT,
                  cv::Scalar());
      }
    }
    return;
  }
  const int rowsPerStep = std::max(1, kBufferPx / std::max(1, width));
  for (int y0 = 0; y0 < xy.rows; y0 += rowsPerStep) {
    const int y1 = std::min(xy.rows, y0 + rowsPerStep);
    cv::Mat xyPart(y1 - y0, width, CV_16SC2, xyBuffer);
    cv::Mat fractionPart(y1 - y0, width, CV_16UC1, fractionBuffer);
    shiftedMapRows(xy, fraction, dSrcDd, offset, y0, y1, xyPart, fractionPart);
    cv::Mat out = dst.rowRange(y0, y1);
    cv::remap(src, out, xyPart, fractionPart, cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar());
  }
}

}  // namespace alignd
