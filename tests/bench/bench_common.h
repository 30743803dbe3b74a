#pragma once

#include <string>

#include <benchmark/benchmark.h>
#include <opencv2/core.hpp>

#include "daemon/align/calibration.h"

namespace alignd::bench {

// The two image sizes every alignment benchmark runs at, and the thread
// settings: 1, or 0 for "all" (cv::getNumberOfCPUs()).
inline constexpr int kAllThreads = 0;

// Applies the thread setting of a benchmark (cv::setNumThreads) and returns
// the thread count in use.
int useThreads(int setting);

// Width, height, threads for each size x {1 thread, all threads}.
void sizesAndThreads(benchmark::internal::Benchmark* b);

// The disparity the benchmarks align at (pixels, fractional on purpose).
inline constexpr double kBenchDisparityPx = 23.7;

// The reference rig of the simulator at `size` (alignd-simulate's cameras).
RigCalibration benchRig(cv::Size size);

// A nadir view of the simulator's procedural ground at 1 cm per pixel, with
// Gaussian sensor noise (sigma 1.5 DN at 8 bit, scaled for 16 bit): realistic
// texture for compression ratios. CV_8UC1 or CV_16UC1; `seed` picks the patch.
cv::Mat groundImage(cv::Size size, int type, unsigned seed);

// Allocator mode chosen on the command line (--malloc=default|retain), for the
// context line of the report.
const std::string& mallocMode();

}  // namespace alignd::bench
