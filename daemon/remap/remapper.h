#pragma once

#include <memory>
#include <string_view>

#include <opencv2/core.hpp>

#include "daemon/core/status.h"
#include "daemon/remap/remap_offset.h"

namespace alignd {

// What a remapper is built from: OpenCV's fixed-point bilinear map (the one
// cv::initUndistortRectifyMap / cv::convertMaps give for CV_16SC2) and the
// source image it will be applied to.
//
// xy:       CV_16SC2, output size; integer source coordinates (x, y).
// fraction: CV_16UC1, output size; interpolation table index fy * 32 + fx
//           (cv::INTER_BITS = 5), only the low 10 bits are used.
// The remapper copies what it needs; the caller keeps ownership of the mats.
struct RemapSpec {
  cv::Mat xy;
  cv::Mat fraction;
  cv::Size sourceSize;  // size of every src given to remap()
  int sourceType = 0;   // CV_8UC1 or CV_16UC1
  // ∂src/∂d per offset block (remap_offset.h: CV_32FC2, one per 32 output
  // columns and row), for remap() with a disparity offset; empty: the map
  // does not move with the disparity and an offset leaves it as it is.
  cv::Mat dSrcDd;
};

// One bilinear remap with a map fixed at construction:
//   dst(x, y) = src sampled at xy(x, y) + fraction(x, y) / 32,
// INTER_LINEAR, BORDER_CONSTANT 0, the result of
//   cv::remap(src, dst, xy, fraction, INTER_LINEAR, BORDER_CONSTANT, 0).
//
// Thread safety: immutable after construction; remap() may be called from
// any thread, concurrently, on different dst images. remap() borrows src and
// dst for the call; it runs across OpenCV's worker threads (cv::parallel_for_,
// so cv::setNumThreads applies), never allocates and never throws: a src or
// dst of the wrong size or type is an error value and dst is left untouched.
class Remapper {
 public:
  virtual ~Remapper() = default;
  Remapper() = default;
  Remapper(const Remapper&) = delete;
  Remapper& operator=(const Remapper&) = delete;

  // dst must be pre-sized: outputSize(), sourceType.
  Status remap(const cv::Mat& src, cv::Mat& dst) const { return remap(src, dst, {}); }
  // The same with the map shifted by a disparity offset (remap_offset.h); a
  // zero offset is the call above, bit for bit. Both remappers give the same
  // result for the same offset.
  virtual Status remap(const cv::Mat& src, cv::Mat& dst, const DisparityOffset& offset) const = 0;

  virtual std::string_view name() const = 0;
  virtual cv::Size outputSize() const = 0;
  virtual cv::Size sourceSize() const = 0;
  virtual int sourceType() const = 0;
};

// Names accepted by makeRemapper().
inline constexpr std::string_view kOpenCvRemapperName = "opencv";  // cv::remap
inline constexpr std::string_view kFastRemapperName = "fast";      // SIMD kernel, same result

// Builds the remapper called `name` ("opencv" or "fast") from `spec`. Off the
// frame path: the "fast" one derives its compact map here (a few ms per
// megapixel). Errors name the field and the reason.
Result<std::unique_ptr<Remapper>> makeRemapper(std::string_view name, const RemapSpec& spec);

// Checks a spec (types, sizes); used by the factory and by both remappers.
Status validateRemapSpec(const RemapSpec& spec);

}  // namespace alignd
