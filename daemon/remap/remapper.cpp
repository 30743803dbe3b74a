#include "daemon/remap/remapper.h"

#include <string>

#include "daemon/remap/fast_remapper.h"
#include "daemon/remap/opencv_remapper.h"
#include "daemon/remap/remap_args.h"

namespace alignd {

Status validateRemapSpec(const RemapSpec& spec) {
  if (spec.xy.empty() || spec.xy.type() != CV_16SC2) {
    return Status::error("remap map: field 'xy': must be a non-empty CV_16SC2 matrix");
  }
  if (spec.fraction.type() != CV_16UC1 || spec.fraction.size() != spec.xy.size()) {
    return Status::error("remap map: field 'fraction': must be CV_16UC1 with the size of 'xy' (" +
                         std::to_string(spec.xy.cols) + "x" + std::to_string(spec.xy.rows) + ")");
  }
  if (spec.sourceSize.width <= 0 || spec.sourceSize.height <= 0) {
    return Status::error("remap map: field 'sourceSize': must be positive");
  }
  if (spec.sourceType != CV_8UC1 && spec.sourceType != CV_16UC1) {
    return Status::error("remap map: field 'sourceType': only CV_8UC1 and CV_16UC1 are supported");
  }
  return validateDisparityDerivative(spec.dSrcDd, spec.xy.size());
}

Result<std::unique_ptr<Remapper>> makeRemapper(std::string_view name, const RemapSpec& spec) {
  if (Status s = validateRemapSpec(spec); !s) return s;
  if (name == kOpenCvRemapperName) {
    return std::unique_ptr<Remapper>(std::make_unique<OpenCvRemapper>(spec));
  }
  if (name == kFastRemapperName) {
    return std::unique_ptr<Remapper>(std::make_unique<FastRemapper>(spec));
  }
  return Status::error("remapper: unknown name '" + std::string(name) +
                       "' (expected 'opencv' or 'fast')");
}

namespace detail {

Status checkRemapArgs(const Remapper& r, const cv::Mat& src, const cv::Mat& dst) {
  if (src.type() != r.sourceType() || src.size() != r.sourceSize()) {
    return Status::error("remap: src is " + std::to_string(src.cols) + "x" +
                         std::to_string(src.rows) + " type " + std::to_string(src.type()) +
                         ", the map was built for " + std::to_string(r.sourceSize().width) + "x" +
                         std::to_string(r.sourceSize().height) + " type " +
                         std::to_string(r.sourceType()));
  }
  if (dst.type() != r.sourceType() || dst.size() != r.outputSize()) {
    return Status::error("remap: dst must be pre-sized to " + std::to_string(r.outputSize().width) +
                         "x" + std::to_string(r.outputSize().height) + " type " +
                         std::to_string(r.sourceType()));
  }
  if (dst.datastart < src.dataend && src.datastart < dst.dataend) {
    return Status::error("remap: dst shares memory with src (in-place remap is not possible)");
  }
  return Status::ok();
}

}  // namespace detail
}  // namespace alignd
