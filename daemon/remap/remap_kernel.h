#pragma once

#include <opencv2/core.hpp>

#include "daemon/remap/remap_offset.h"
#include "daemon/remap/remap_plan.h"

namespace alignd {

// Computes output rows [y0, y1) of dst from src with the plan, on the best
// SIMD target of this CPU. src and dst are checked by the caller (sizes, type
// matching plan.elemSize). May run concurrently on disjoint row ranges.
// offset: nullptr, zero, or a plan without dSrcDd: the map as built; else the
// map shifted by it (remap_offset.h), bit-exact with remapOpenCvWithOffset().
void remapRows(const RemapPlan& plan, const cv::Mat& src, cv::Mat& dst, int y0, int y1,
               const DisparityOffset* offset = nullptr);

// Name of the target remapRows() dispatches to.
const char* remapKernelTarget();

}  // namespace alignd
