#pragma once

#include <cstdint>
#include <string_view>
#include <vector>

#include <opencv2/core.hpp>

#include "daemon/remap/remap_plan.h"
#include "daemon/remap/remapper.h"

namespace alignd {

// The fast bilinear remap: the same result as cv::remap on the same
// fixed-point map (bit for bit, see remap_plan.h), several times faster for
// rectification-like maps.
//
// A rectification map moves each output row along a nearly straight source
// line, so at construction the map is cut into chunks of a few 128-bit blocks
// whose source pixels lie in one short window of one or two source rows. Each
// such chunk is then computed with contiguous loads and in-register byte
// shuffles instead of per-pixel gathers, reading a 2-byte code per pixel
// instead of OpenCV's 6 bytes of map. Chunks the fast path cannot take (image
// edges, steep or scattered maps) fall back to exact scalar code on the
// original map, so any map is correct; only speed depends on its shape.
// The SIMD code is Google Highway with runtime dispatch (SSE4/AVX2/AVX-512 on
// x86-64, NEON on arm64).
//
// Thread safety and ownership: as Remapper; owns its plan and a copy of the map.
class FastRemapper final : public Remapper {
 public:
  // spec must be valid (validateRemapSpec); the factory checks it.
  explicit FastRemapper(const RemapSpec& spec);

  using Remapper::remap;
  Status remap(const cv::Mat& src, cv::Mat& dst, const DisparityOffset& offset) const override;
  std::string_view name() const override { return kFastRemapperName; }
  cv::Size outputSize() const override { return plan_.outputSize; }
  cv::Size sourceSize() const override { return plan_.sourceSize; }
  int sourceType() const override { return sourceType_; }

  // How the map was cut (for tests and benchmarks).
  const RemapPlan& plan() const { return plan_; }
  // Name of the SIMD target the dispatcher picks on this machine ("AVX3", ...).
  static std::string_view simdTarget();

 private:
  RemapPlan plan_;
  int sourceType_;
};

}  // namespace alignd
