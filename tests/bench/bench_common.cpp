#include "tests/bench/bench_common.h"

#include <malloc.h>

#include <cstdio>
#include <cstring>
#include <vector>

#include <opencv2/core/utility.hpp>

#include "tools/simulate/ground_scene.h"
#include "tools/simulate/reference_rig.h"

namespace alignd::bench {
namespace {

std::string& mallocModeStorage() {
  static std::string mode = "default";
  return mode;
}

}  // namespace

int useThreads(int setting) {
  const int n = setting == kAllThreads ? cv::getNumberOfCPUs() : setting;
  cv::setNumThreads(n);
  return n;
}

void sizesAndThreads(benchmark::internal::Benchmark* b) {
  b->ArgNames({"w", "h", "threads"});
  for (const auto& wh : {std::pair{1280, 1024}, std::pair{2048, 2048}}) {
    for (const int t : {1, kAllThreads}) b->Args({wh.first, wh.second, t});
  }
  // Work runs on OpenCV's worker threads: wall time is the figure, and the CPU
  // column is the whole process's (what the payload pays in power).
  b->UseRealTime()->MeasureProcessCPUTime()->Unit(benchmark::kMillisecond);
}

RigCalibration benchRig(cv::Size size) {
  return sim::referenceRig(size);
}

cv::Mat groundImage(cv::Size size, int type, unsigned seed) {
  const sim::GroundScene scene(seed);
  constexpr double kSpacingM = 0.01;
  cv::Mat albedo(size, CV_32FC1);
  const double x0 = 37.0 * seed, y0 = -11.0 * seed;
  cv::parallel_for_(cv::Range(0, size.height), [&](const cv::Range& rows) {
    for (int y = rows.start; y < rows.end; ++y) {
      float* row = albedo.ptr<float>(y);
      for (int x = 0; x < size.width; ++x) {
        row[x] =
            static_cast<float>(scene.albedo(-1, x0 + x * kSpacingM, y0 + y * kSpacingM, kSpacingM));
      }
    }
  });
  const double top = type == CV_8UC1 ? 255.0 : 65535.0;
  cv::Mat noise(size, CV_32FC1);
  cv::RNG rng(seed);
  rng.fill(noise, cv::RNG::NORMAL, 0.0, 1.5 * top / 255.0);
  cv::Mat img;
  cv::Mat(albedo * top + noise).convertTo(img, type);
  return img;
}

const std::string& mallocMode() {
  return mallocModeStorage();
}

}  // namespace alignd::bench

// --malloc=retain tells glibc to keep freed memory (no mmap for large blocks,
// no trimming of the heap top), so OpenCV's temporaries do not fault their
// pages in again on every call. --malloc=default leaves glibc's own dynamic
// thresholds. Everything else goes to Google Benchmark.
int main(int argc, char** argv) {
  std::vector<char*> rest;
  for (int i = 0; i < argc; ++i) {
    if (i > 0 && std::strncmp(argv[i], "--malloc=", 9) == 0) {
      const std::string mode = argv[i] + 9;
      if (mode == "retain") {
        if (mallopt(M_MMAP_THRESHOLD, 32 << 20) != 1 || mallopt(M_TRIM_THRESHOLD, 512 << 20) != 1) {
          std::fprintf(stderr, "mallopt failed\n");
          return 2;
        }
      } else if (mode != "default") {
        std::fprintf(stderr, "--malloc must be 'default' or 'retain', not '%s'\n", mode.c_str());
        return 2;
      }
      alignd::bench::mallocModeStorage() = mode;
      continue;
    }
    rest.push_back(argv[i]);
  }
  int n = static_cast<int>(rest.size());
  rest.push_back(nullptr);
  benchmark::Initialize(&n, rest.data());
  if (benchmark::ReportUnrecognizedArguments(n, rest.data())) return 1;
  benchmark::AddCustomContext("malloc", alignd::bench::mallocMode());
  benchmark::AddCustomContext("opencv", CV_VERSION);
  benchmark::AddCustomContext("cpus", std::to_string(cv::getNumberOfCPUs()));
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
