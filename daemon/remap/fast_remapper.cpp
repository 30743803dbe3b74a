#include "daemon/remap/fast_remapper.h"

#include <algorithm>

#include "daemon/remap/remap_args.h"
#include "daemon/remap/remap_kernel.h"

namespace alignd {
namespace {

// Rows per parallel stripe follow cv::remap's choice (about 64 K pixels per
// stripe), so both remappers split work the same way.
class RemapBody final : public cv::ParallelLoopBody {
 public:
  RemapBody(const RemapPlan& plan, const cv::Mat& src, cv::Mat& dst, const DisparityOffset* offset)
      : plan_(plan), src_(src), dst_(dst), offset_(offset) {}
  void operator()(const cv::Range& rows) const override {
    remapRows(plan_, src_, dst_, rows.start, rows.end, offset_);
  }

 private:
  const RemapPlan& plan_;
  const cv::Mat& src_;
  cv::Mat& dst_;
  const DisparityOffset* offset_;
};

}  // namespace

FastRemapper::FastRemapper(const RemapSpec& spec)
    : plan_(RemapPlan::build(spec.xy, spec.fraction, spec.sourceSize,
                             static_cast<int>(CV_ELEM_SIZE(spec.sourceType)), spec.dSrcDd)),
      sourceType_(spec.sourceType) {}

Status FastRemapper::remap(const cv::Mat& src, cv::Mat& dst, const DisparityOffset& offset) const {
  if (Status s = detail::checkRemapArgs(*this, src, dst); !s) return s;
  const double stripes = std::max(1.0, static_cast<double>(dst.total()) / 65536.0);
  cv::parallel_for_(cv::Range(0, dst.rows),
                    RemapBody(plan_, src, dst, offset.isZero() ? nullptr : &offset), stripes);
  return Status::ok();
}

std::string_view FastRemapper::simdTarget() {
  return remapKernelTarget();
}

}  // namespace alignd
