#include "daemon/align/fused_map.h"

#include <cassert>
#include <cstdint>
#include <string>
#include <utility>
#include <vector>

#include <opencv2/calib3d.hpp>
#include <opencv2/imgproc.hpp>

namespace alignd {
namespace {

// Largest rectangle of output pixels whose source lies inside the source
// image. One pass over the map: per row, the run length of valid pixels
// above each column forms a histogram, and the largest rectangle under a
// histogram is found with a stack (O(width) per row). Exact, not a bound.
cv::Rect largestValidRect(const cv::Mat& xy, const cv::Mat& fraction, cv::Size source) {
  constexpr int kTab = cv::INTER_TAB_SIZE;  // 1/32 pixel steps
  const int maxX = (source.width - 1) * kTab;
  const int maxY = (source.height - 1) * kTab;
  const int w = xy.cols;
  std::vector<int> height(static_cast<std::size_t>(w), 0);
  std::vector<int> stack;
  stack.reserve(static_cast<std::size_t>(w));
  std::int64_t bestArea = 0;
  cv::Rect best;
  for (int y = 0; y < xy.rows; ++y) {
    const cv::Vec2s* p = xy.ptr<cv::Vec2s>(y);
    const std::uint16_t* f = fraction.ptr<std::uint16_t>(y);
    for (int x = 0; x < w; ++x) {
      // Source position in 1/32 px: integer part * 32 + table index bits
      // (OpenCV packs the index as fy * 32 + fx).
      const int sx = p[x][0] * kTab + (f[x] & (kTab - 1));
      const int sy = p[x][1] * kTab + (f[x] >> cv::INTER_BITS);
      const bool inside = sx >= 0 && sx <= maxX && sy >= 0 && sy <= maxY;
      height[x] = inside ? height[x] + 1 : 0;
    }
    stack.clear();
    for (int x = 0; x <= w; ++x) {
      const int h = x < w ? height[x] : 0;
      while (!stack.empty() && height[stack.back()] >= h) {
        const int top = height[stack.back()];
        stack.pop_back();
        const int left = stack.empty() ? 0 : stack.back() + 1;
        const std::int64_t area = static_cast<std::int64_t>(top) * (x - left);
        if (area > bestArea) {
          bestArea = area;
          best = cv::Rect(left, y - top + 1, x - left, top);
        }
      }
      if (x < w) stack.push_back(x);
    }
  }
  return best;
}

}  // namespace

FusedRectifyMap FusedRectifyMap::build(const CameraIntrinsics& intrinsics,
                                       const cv::Matx33d& rectRotation,
                                       const cv::Matx33d& newCamera, cv::Size outputSize,
                                       cv::Size sourceSize) {
  FusedRectifyMap map;
  map.sourceSize_ = sourceSize.empty() ? outputSize : sourceSize;
  try {
    cv::initUndistortRectifyMap(cv::Mat(intrinsics.K), intrinsics.D, cv::Mat(rectRotation),
                                cv::Mat(newCamera), outputSize, CV_16SC2, map.xy_, map.fraction_);
  } catch (const cv::Exception&) {
    return {};
  }
  map.valid_ = largestValidRect(map.xy_, map.fraction_, map.sourceSize_);
  return map;
}

FusedRectifyMap FusedRectifyMap::fromFixedPoint(cv::Mat xy, cv::Mat fraction, cv::Size sourceSize) {
  if (xy.empty() || xy.type() != CV_16SC2 || fraction.type() != CV_16UC1 ||
      fraction.size() != xy.size() || sourceSize.width <= 0 || sourceSize.height <= 0) {
    return {};
  }
  FusedRectifyMap map;
  map.xy_ = std::move(xy);
  map.fraction_ = std::move(fraction);
  map.sourceSize_ = sourceSize;
  map.valid_ = largestValidRect(map.xy_, map.fraction_, map.sourceSize_);
  return map;
}

FusedRectifyMap FusedRectifyMap::passthrough(cv::Size size) {
  FusedRectifyMap map;
  if (size.width <= 0 || size.height <= 0) return map;
  map.passthrough_ = true;
  map.sourceSize_ = size;
  map.valid_ = cv::Rect(cv::Point(0, 0), size);
  return map;
}

Status FusedRectifyMap::useRemapper(std::string_view name, int pixelType) {
  if (passthrough_) {
    // Nothing to resample; the name is still checked so that a typo is caught here.
    if (name != kOpenCvRemapperName && name != kFastRemapperName) {
      return Status::error("remapper: unknown name '" + std::string(name) +
                           "' (expected 'opencv' or 'fast')");
    }
    if (pixelType != CV_8UC1 && pixelType != CV_16UC1) {
      return Status::error(
          "remap map: field 'sourceType': only CV_8UC1 and CV_16UC1 are supported");
    }
    return Status::ok();
  }
  if (xy_.empty()) return Status::error("remapper: the map is empty");
  auto made = makeRemapper(name, {xy_, fraction_, sourceSize_, pixelType, dSrcDd_});
  if (!made) return made.status();
  remapper_ = std::move(made.value());
  return Status::ok();
}

Status FusedRectifyMap::setDisparityDerivative(cv::Mat dSrcDd) {
  if (passthrough_ || xy_.empty()) return Status::error("disparity derivative: the map is empty");
  if (Status s = validateDisparityDerivative(dSrcDd, xy_.size()); !s) return s;
  dSrcDd_ = std::move(dSrcDd);
  remapper_.reset();  // made again by useRemapper() with the derivative
  return Status::ok();
}

bool FusedRectifyMap::apply(const cv::Mat& src, cv::Mat& dst, const DisparityOffset& offset) const {
  // One comparison per frame; cv::remap would silently reallocate a dst of the
  // wrong size or type, which the frame pool must never see.
  const bool fits = !empty() && src.size() == sourceSize_ && dst.size() == outputSize() &&
                    dst.type() == src.type() && dst.data != src.data;
  assert(fits && "FusedRectifyMap::apply: src/dst size or type mismatch");
  if (!fits) return false;
  if (passthrough_) {
    src.copyTo(dst);  // same size and type: copies into dst's buffer, never reallocates
    return true;
  }
  const bool shifted = !offset.isZero() && !dSrcDd_.empty();
  if (remapper_) return remapper_->remap(src, dst, offset).isOk();  // checks type, never throws
  try {
    if (shifted) {
      remapOpenCvWithOffset(src, dst, xy_, fraction_, dSrcDd_, offset);
      return true;
    }
    cv::remap(src, dst, xy_, fraction_, cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar());
  } catch (const cv::Exception&) {
    return false;  // unsupported pixel type; keeps exceptions off the frame path
  }
  return true;
}

}  // namespace alignd
