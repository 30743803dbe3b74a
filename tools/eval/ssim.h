#pragma once

#include <opencv2/core.hpp>

namespace alignd::eval {

// Mean structural similarity (Wang et al. 2004: 11x11 Gaussian window,
// sigma 1.5, K1 = 0.01, K2 = 0.03, dynamic range from the depth: 255 for
// 8-bit, 65535 for 16-bit) of two single-channel images of one size and type
// over `roi`. Only windows that lie wholly inside the roi count, so nothing
// outside it (black borders of aligned images) takes part. Returns NaN when
// the inputs differ in size or type, are not 8/16-bit mono, or the roi is
// smaller than one window.
double ssim(const cv::Mat& a, const cv::Mat& b, cv::Rect roi);

}  // namespace alignd::eval
