#pragma once

#include <opencv2/core.hpp>

#include "daemon/remap/remap_plan.h"

namespace alignd {

// Computes output rows [y0, y1) of dst from src with the plan, on the best
// SIMD target of this CPU. src and dst are checked by the caller (sizes, type
// matching plan.elemSize). May run concurrently on disjoint row ranges.
void remapRows(const RemapPlan& plan, const cv::Mat& src, cv::Mat& dst, int y0, int y1);

// Name of the target remapRows() dispatches to.
const char* remapKernelTarget();

}  // namespace alignd
