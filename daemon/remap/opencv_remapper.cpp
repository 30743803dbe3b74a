#include "daemon/remap/opencv_remapper.h"

#include <opencv2/imgproc.hpp>

#include "daemon/remap/remap_args.h"

namespace alignd {

OpenCvRemapper::OpenCvRemapper(const RemapSpec& spec)
    : xy_(spec.xy.clone()),
      fraction_(spec.fraction.clone()),
      dSrcDd_(spec.dSrcDd.clone()),
      sourceSize_(spec.sourceSize),
      sourceType_(spec.sourceType) {}

Status OpenCvRemapper::remap(const cv::Mat& src, cv::Mat& dst,
                             const DisparityOffset& offset) const {
  if (Status s = detail::checkRemapArgs(*this, src, dst); !s) return s;
  if (!offset.isZero() && !dSrcDd_.empty()) {
    remapOpenCvWithOffset(src, dst, xy_, fraction_, dSrcDd_, offset);
    return Status::ok();
  }
  // dst already has the right size and type, so cv::remap does not reallocate it.
  cv::remap(src, dst, xy_, fraction_, cv::INTER_LINEAR, cv::BORDER_CONSTANT, cv::Scalar());
  return Status::ok();
}

}  // namespace alignd
