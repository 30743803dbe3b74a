#pragma once

#include <opencv2/core.hpp>

#include "daemon/core/status.h"
#include "daemon/remap/remapper.h"

namespace alignd::detail {

// The checks every remapper applies to src and dst before touching them.
Status checkRemapArgs(const Remapper& remapper, const cv::Mat& src, const cv::Mat& dst);

}  // namespace alignd::detail
