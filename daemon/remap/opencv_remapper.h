#pragma once

#include <string_view>

#include <opencv2/core.hpp>

#include "daemon/remap/remapper.h"

namespace alignd {

// The reference remapper: cv::remap on the fixed-point map, INTER_LINEAR,
// BORDER_CONSTANT 0. The fallback when the fast kernel is not wanted, and the
// definition of the result the fast kernel must reproduce.
//
// Thread safety and ownership: as Remapper; owns a copy of the map.
class OpenCvRemapper final : public Remapper {
 public:
  // spec must be valid (validateRemapSpec); the factory checks it.
  explicit OpenCvRemapper(const RemapSpec& spec);

  using Remapper::remap;
  Status remap(const cv::Mat& src, cv::Mat& dst, const DisparityOffset& offset) const override;
  std::string_view name() const override { return kOpenCvRemapperName; }
  cv::Size outputSize() const override { return xy_.size(); }
  cv::Size sourceSize() const override { return sourceSize_; }
  int sourceType() const override { return sourceType_; }

 private:
  cv::Mat xy_;
  cv::Mat fraction_;
  cv::Mat dSrcDd_;
  cv::Size sourceSize_;
  int sourceType_;
};

}  // namespace alignd
