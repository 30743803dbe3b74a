// Alignment cost per image and per pair, at 1280x1024 and 2048x2048, on one
// thread and on all: the published path (two float-map cv::remap, then a
// separate cv::warpAffine shift), alignd's fused path (one fixed-point remap
// per camera, shift folded into the map) through cv::remap and through the
// fast kernel, single remaps at 8 and 16 bit, a memcpy of the same bytes as
// the floor, fresh (first-touch) against pre-faulted output buffers, the
// reference-geometry mode (one remap per pair, or two with an undistorted
// reference) through both kernels, every pair path interleaved in one loop
// for its ratio to the published one (BM_PairRatios), and map building,
// disparity estimation (DisparityTracker) and quality scoring (SsimMeter).
// Outputs are pre-sized unless the name says "Fresh".
#include <sys/mman.h>
#include <time.h>

#include <algorithm>
#include <cstring>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <utility>
#include <vector>

#include <benchmark/benchmark.h>
#include <opencv2/calib3d.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "daemon/align/disparity_tracker.h"
#include "daemon/align/quality.h"
#include "daemon/align/rig_aligner.h"
#include "daemon/remap/fast_remapper.h"
#include "daemon/remap/remapper.h"
#include "tests/bench/bench_common.h"

namespace alignd::bench {
namespace {

// Everything one image size needs, built once (rendering and map building are
// not what the alignment benchmarks measure).
struct Rig {
  cv::Size size;
  std::unique_ptr<RigAligner> aligner;
  std::unique_ptr<MapSet> fused;
  cv::Mat floatX[2], floatY[2];  // the published path's rectification maps
  cv::Matx23d shift;             // the published path's separate shift of camera 1
  cv::Mat src8[2], src16[2];
  std::unique_ptr<FastRemapper> fast8[2], fast16[2];
  // Reference-geometry mode: [0] the reference passed through (its lens kept,
  // one remap per pair), [1] the reference undistorted (the simulator's lens
  // moves pixels by ~2 px: two remaps per pair); [k][kernel] with kernel 0
  // cv::remap and 1 the fast kernel behind FusedRectifyMap::apply.
  std::unique_ptr<MapSet> reference[2][2];
};

const Rig& rig(cv::Size size) {
  static std::map<std::pair<int, int>, std::unique_ptr<Rig>> cache;
  auto& slot = cache[{size.width, size.height}];
  if (slot) return *slot;
  auto r = std::make_unique<Rig>();
  r->size = size;
  auto created = RigAligner::create(benchRig(size));
  if (!created) {
    std::fprintf(stderr, "bench rig: %s\n", created.message().c_str());
    std::abort();
  }
  r->aligner = std::make_unique<RigAligner>(std::move(created.value()));
  r->fused = r->aligner->buildMaps(kBenchDisparityPx);
  const RigCalibration& cal = r->aligner->calibration();
  for (int c = 0; c < 2; ++c) {
    cv::initUndistortRectifyMap(
        cv::Mat(cal.cameras[c].K), cal.cameras[c].D, cv::Mat(r->aligner->rectRotation(c)),
        cv::Mat(r->aligner->newCamera(c)), size, CV_32FC1, r->floatX[c], r->floatY[c]);
    r->src8[c] = groundImage(size, CV_8UC1, 11u + static_cast<unsigned>(c));
    r->src16[c] = groundImage(size, CV_16UC1, 11u + static_cast<unsigned>(c));
    const FusedRectifyMap& m = r->fused->maps[static_cast<std::size_t>(c)];
    r->fast8[c] =
        std::make_unique<FastRemapper>(RemapSpec{m.xy(), m.fraction(), size, CV_8UC1, {}});
    r->fast16[c] =
        std::make_unique<FastRemapper>(RemapSpec{m.xy(), m.fraction(), size, CV_16UC1, {}});
  }
  const cv::Vec2d s = r->aligner->shiftPerPixel(1) * kBenchDisparityPx;
  r->shift = cv::Matx23d(1, 0, s[0], 0, 1, s[1]);
  for (int k = 0; k < 2; ++k) {
    RectifyOptions o;
    o.mode = AlignMode::kReference;
    o.referencePassthroughMaxPx = k == 0 ? 1e6 : 0.0;
    auto ref = RigAligner::create(benchRig(size), o);
    if (!ref) {
      std::fprintf(stderr, "bench rig (reference mode): %s\n", ref.message().c_str());
      std::abort();
    }
    for (int kernel = 0; kernel < 2; ++kernel) {
      auto maps = ref->buildMaps(kBenchDisparityPx);
      for (auto& m : maps->maps) {
        if (!m.useRemapper(kernel == 0 ? "opencv" : "fast", CV_8UC1)) std::abort();
      }
      r->reference[k][kernel] = std::move(maps);
    }
  }
  slot = std::move(r);
  return *slot;
}

cv::Size sizeOf(const benchmark::State& state) {
  return {static_cast<int>(state.range(0)), static_cast<int>(state.range(1))};
}

void setCounters(benchmark::State& state, int threads, double pixelsPerIteration) {
  state.counters["threads"] = threads;
  state.counters["Mpx/s"] = benchmark::Counter(pixelsPerIteration / 1e6 * state.iterations(),
                                               benchmark::Counter::kIsRate);
}

// ---- per pair -------------------------------------------------------------

// The published implementation: rectify both with float maps, then shift
// camera 1 by the disparity with a second resampling.
void BM_PairPublished(benchmark::State& state) {
  const Rig& r = rig(sizeOf(state));
  const int threads = useThreads(static_cast<int>(state.range(2)));
  cv::Mat out0(r.size, CV_8UC1), rect1(r.size, CV_8UC1), out1(r.size, CV_8UC1);
  for (auto _ : state) {
    cv::remap(r.src8[0], out0, r.floatX[0], r.floatY[0], cv::INTER_LINEAR, cv::BORDER_CONSTANT);
    cv::remap(r.src8[1], rect1, r.floatX[1], r.floatY[1], cv::INTER_LINEAR, cv::BORDER_CONSTANT);
    cv::warpAffine(rect1, out1, r.shift, r.size, cv::INTER_LINEAR, cv::BORDER_CONSTANT);
    benchmark::DoNotOptimize(out1.data);
  }
  setCounters(state, threads, 2.0 * r.size.area());
}

// The published path as a script would run it: every call returns a new image.
void BM_PairPublishedFresh(benchmark::State& state) {
  const Rig& r = rig(sizeOf(state));
  const int threads = useThreads(static_cast<int>(state.range(2)));
  for (auto _ : state) {
    cv::Mat out0, rect1, out1;
    cv::remap(r.src8[0], out0, r.floatX[0], r.floatY[0], cv::INTER_LINEAR, cv::BORDER_CONSTANT);
    cv::remap(r.src8[1], rect1, r.floatX[1], r.floatY[1], cv::INTER_LINEAR, cv::BORDER_CONSTANT);
    cv::warpAffine(rect1, out1, r.shift, r.size, cv::INTER_LINEAR, cv::BORDER_CONSTANT);
    benchmark::DoNotOptimize(out1.data);
  }
  setCounters(state, threads, 2.0 * r.size.area());
}

// alignd's rectified mode: one fixed-point cv::remap per camera (FusedRectifyMap::apply).
void BM_PairFusedOpenCv(benchmark::State& state) {
  const Rig& r = rig(sizeOf(state));
  const int threads = useThreads(static_cast<int>(state.range(2)));
  cv::Mat out[2] = {cv::Mat(r.size, CV_8UC1), cv::Mat(r.size, CV_8UC1)};
  for (auto _ : state) {
    for (int c = 0; c < 2; ++c) {
      if (!r.fused->maps[static_cast<std::size_t>(c)].apply(r.src8[c], out[c])) {
        state.SkipWithError("apply failed");
      }
    }
    benchmark::DoNotOptimize(out[1].data);
  }
  setCounters(state, threads, 2.0 * r.size.area());
}

// The same fused maps, output buffers allocated (first-touched) every time.
void BM_PairFusedOpenCvFresh(benchmark::State& state) {
  const Rig& r = rig(sizeOf(state));
  const int threads = useThreads(static_cast<int>(state.range(2)));
  for (auto _ : state) {
    cv::Mat out[2] = {cv::Mat(r.size, CV_8UC1), cv::Mat(r.size, CV_8UC1)};
    for (int c = 0; c < 2; ++c) {
      if (!r.fused->maps[static_cast<std::size_t>(c)].apply(r.src8[c], out[c])) {
        state.SkipWithError("apply failed");
      }
    }
    benchmark::DoNotOptimize(out[1].data);
  }
  setCounters(state, threads, 2.0 * r.size.area());
}

// The fused maps through the fast kernel (bit-identical output).
void BM_PairFusedFast(benchmark::State& state) {
  const Rig& r = rig(sizeOf(state));
  const int threads = useThreads(static_cast<int>(state.range(2)));
  cv::Mat out[2] = {cv::Mat(r.size, CV_8UC1), cv::Mat(r.size, CV_8UC1)};
  for (auto _ : state) {
    for (int c = 0; c < 2; ++c) {
      if (!r.fast8[c]->remap(r.src8[c], out[c])) state.SkipWithError("remap failed");
    }
    benchmark::DoNotOptimize(out[1].data);
  }
  setCounters(state, threads, 2.0 * r.size.area());
}

// Reference-geometry mode (daemon/align/reference_geometry.h) through
// FusedRectifyMap::apply, as the frame path runs it. variant 0: the reference
// passed through (a copy) and one remap of camera 1; variant 1: the reference
// undistorted too (two remaps). kernel 0: cv::remap, 1: the fast kernel.
void BM_PairReference(benchmark::State& state, int variant, int kernel) {
  const Rig& r = rig(sizeOf(state));
  const int threads = useThreads(static_cast<int>(state.range(2)));
  const MapSet& maps = *r.reference[variant][kernel];
  cv::Mat out[2] = {cv::Mat(r.size, CV_8UC1), cv::Mat(r.size, CV_8UC1)};
  for (auto _ : state) {
    for (int c = 0; c < 2; ++c) {
      if (!maps.maps[static_cast<std::size_t>(c)].apply(r.src8[c], out[c])) {
        state.SkipWithError("apply failed");
      }
    }
    benchmark::DoNotOptimize(out[1].data);
  }
  setCounters(state, threads, 2.0 * r.size.area());
  state.counters["remaps"] = maps.maps[0].isPassthrough() ? 1 : 2;
}
BENCHMARK_CAPTURE(BM_PairReference, passthrough_cv, 0, 0)->Apply(sizesAndThreads);
BENCHMARK_CAPTURE(BM_PairReference, passthrough_fast, 0, 1)->Apply(sizesAndThreads);
BENCHMARK_CAPTURE(BM_PairReference, undistort_cv, 1, 0)->Apply(sizesAndThreads);
BENCHMARK_CAPTURE(BM_PairReference, undistort_fast, 1, 1)->Apply(sizesAndThreads);

// The pair paths above in one loop: each iteration runs every path once (in
// an order rotated per iteration) timed on the process CPU clock, and the
// counters are the medians over the iterations of each path's time over the
// published path's of the same iteration ("<path>/published"), and of each
// path's time ("<path>_ms"). Separate benchmarks move by up to 20 % with the
// shared machine's drift; within one iteration numerator and denominator
// drift alike.
double processCpuMs() {
  timespec ts{};
  clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) * 1e3 + static_cast<double>(ts.tv_nsec) * 1e-6;
}

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0.0 : v[v.size() / 2];
}

void BM_PairRatios(benchmark::State& state) {
  const Rig& r = rig(sizeOf(state));
  const int threads = useThreads(static_cast<int>(state.range(2)));
  cv::Mat out[2] = {cv::Mat(r.size, CV_8UC1), cv::Mat(r.size, CV_8UC1)};
  cv::Mat rect1(r.size, CV_8UC1);
  bool failed = false;
  auto apply = [&](const MapSet& maps) {
    for (int c = 0; c < 2; ++c)
      failed |= !maps.maps[static_cast<std::size_t>(c)].apply(r.src8[c], out[c]);
  };
  struct Path {
    const char* name;
    std::function<void()> run;
    std::vector<double> ms;
  };
  std::vector<Path> paths = {
      {"published",
       [&] {
         cv::remap(r.src8[0], out[0], r.floatX[0], r.floatY[0], cv::INTER_LINEAR,
                   cv::BORDER_CONSTANT);
         cv::remap(r.src8[1], rect1, r.floatX[1], r.floatY[1], cv::INTER_LINEAR,
                   cv::BORDER_CONSTANT);
         cv::warpAffine(rect1, out[1], r.shift, r.size, cv::INTER_LINEAR, cv::BORDER_CONSTANT);
       },
       {}},
      {"fused_cv", [&] { apply(*r.fused); }, {}},
      {"fused_fast",
       [&] {
         for (int c = 0; c < 2; ++c) failed |= !r.fast8[c]->remap(r.src8[c], out[c]);
       },
       {}},
      {"ref_pass_cv", [&] { apply(*r.reference[0][0]); }, {}},
      {"ref_pass_fast", [&] { apply(*r.reference[0][1]); }, {}},
      {"ref_undist_cv", [&] { apply(*r.reference[1][0]); }, {}},
      {"ref_undist_fast", [&] { apply(*r.reference[1][1]); }, {}},
  };
  std::size_t first = 0;
  for (auto _ : state) {
    for (std::size_t k = 0; k < paths.size(); ++k) {
      Path& p = paths[(first + k) % paths.size()];
      const double t0 = processCpuMs();
      p.run();
      p.ms.push_back(processCpuMs() - t0);
    }
    first = (first + 1) % paths.size();
    benchmark::DoNotOptimize(out[1].data);
  }
  if (failed) state.SkipWithError("a path failed");
  setCounters(state, threads, 2.0 * r.size.area() * static_cast<double>(paths.size()));
  const std::vector<double>& published = paths[0].ms;
  for (const Path& p : paths) {
    std::vector<double> ratio(p.ms.size());
    for (std::size_t i = 0; i < p.ms.size(); ++i) ratio[i] = p.ms[i] / published[i];
    state.counters[std::string(p.name) + "_ms"] = median(p.ms);
    if (&p != &paths[0]) state.counters[std::string(p.name) + "/published"] = median(ratio);
  }
}
BENCHMARK(BM_PairRatios)->Apply(sizesAndThreads);

// A disparity offset at remap time (remap_offset.h) against the map as built:
// camera 1's fused map with its derivative, the fast kernel and cv::remap, at
// offsets 0, +0.3 and -2.7 px, interleaved in one loop; each path's median
// time and its ratio to the fast kernel at offset 0 (range(3): 8 or 16 bit).
void BM_RemapOffsetRatios(benchmark::State& state) {
  const Rig& r = rig(sizeOf(state));
  const int threads = useThreads(static_cast<int>(state.range(2)));
  const int type = state.range(3) == 16 ? CV_16UC1 : CV_8UC1;
  const FusedRectifyMap& m = r.fused->maps[1];
  const RemapSpec spec{m.xy(), m.fraction(), r.size, type, m.disparityDerivative()};
  auto fast = makeRemapper("fast", spec);
  auto cv = makeRemapper("opencv", spec);
  if (!fast || !cv || m.disparityDerivative().empty()) {
    state.SkipWithError("no remapper with a derivative");
    return;
  }
  const cv::Mat& src = type == CV_8UC1 ? r.src8[1] : r.src16[1];
  cv::Mat out(r.size, type);
  bool failed = false;
  struct Path {
    const char* name;
    const Remapper* remapper;
    DisparityOffset offset;
    std::vector<double> ms;
  };
  std::vector<Path> paths = {{"fast_0", fast.value().get(), {}, {}},
                             {"fast_+0.3", fast.value().get(), {0.3, 0, 0}, {}},
                             {"fast_-2.7", fast.value().get(), {-2.7, 0, 0}, {}},
                             {"cv_0", cv.value().get(), {}, {}},
                             {"cv_+0.3", cv.value().get(), {0.3, 0, 0}, {}}};
  std::size_t first = 0;
  for (auto _ : state) {
    for (std::size_t k = 0; k < paths.size(); ++k) {
      Path& p = paths[(first + k) % paths.size()];
      const double t0 = processCpuMs();
      failed |= !p.remapper->remap(src, out, p.offset);
      p.ms.push_back(processCpuMs() - t0);
    }
    first = (first + 1) % paths.size();
    benchmark::DoNotOptimize(out.data);
  }
  if (failed) state.SkipWithError("a remap failed");
  setCounters(state, threads,
              static_cast<double>(r.size.area()) * static_cast<double>(paths.size()));
  for (const Path& p : paths) {
    std::vector<double> ratio(p.ms.size());
    for (std::size_t i = 0; i < p.ms.size(); ++i) ratio[i] = p.ms[i] / paths[0].ms[i];
    state.counters[std::string(p.name) + "_ms"] = median(p.ms);
    if (&p != &paths[0]) state.counters[std::string(p.name) + "/fast_0"] = median(ratio);
  }
  state.SetLabel(std::string(FastRemapper::simdTarget()));
}
BENCHMARK(BM_RemapOffsetRatios)
    ->ArgsProduct({{1280}, {1024}, {1}, {8, 16}})
    ->ArgNames({"w", "h", "threads", "bits"});

// ---- one image -------------------------------------------------------------

enum class Kernel { kCvFloat, kCvFixed, kFast };

void BM_Remap(benchmark::State& state, Kernel kernel, int type) {
  const Rig& r = rig(sizeOf(state));
  const int threads = useThreads(static_cast<int>(state.range(2)));
  const cv::Mat& src = type == CV_8UC1 ? r.src8[1] : r.src16[1];
  const FusedRectifyMap& map = r.fused->maps[1];
  const FastRemapper& fast = type == CV_8UC1 ? *r.fast8[1] : *r.fast16[1];
  cv::Mat out(r.size, type);
  for (auto _ : state) {
    switch (kernel) {
      case Kernel::kCvFloat:
        cv::remap(src, out, r.floatX[1], r.floatY[1], cv::INTER_LINEAR, cv::BORDER_CONSTANT);
        break;
      case Kernel::kCvFixed:
        cv::remap(src, out, map.xy(), map.fraction(), cv::INTER_LINEAR, cv::BORDER_CONSTANT);
        break;
      case Kernel::kFast:
        if (!fast.remap(src, out)) state.SkipWithError("remap failed");
        break;
    }
    benchmark::DoNotOptimize(out.data);
  }
  setCounters(state, threads, static_cast<double>(r.size.area()));
  if (kernel == Kernel::kFast) {
    const RemapPlan& p = fast.plan();
    state.counters["slow_chunk_%"] =
        100.0 * static_cast<double>(p.slowChunks) /
        static_cast<double>(p.fastChunks + p.slowChunks + p.zeroChunks);
    state.SetLabel(std::string(FastRemapper::simdTarget()));
  }
}
BENCHMARK_CAPTURE(BM_Remap, cvFloat_u8, Kernel::kCvFloat, CV_8UC1)->Apply(sizesAndThreads);
BENCHMARK_CAPTURE(BM_Remap, cvFixed_u8, Kernel::kCvFixed, CV_8UC1)->Apply(sizesAndThreads);
BENCHMARK_CAPTURE(BM_Remap, fast_u8, Kernel::kFast, CV_8UC1)->Apply(sizesAndThreads);
BENCHMARK_CAPTURE(BM_Remap, cvFixed_u16, Kernel::kCvFixed, CV_16UC1)->Apply(sizesAndThreads);
BENCHMARK_CAPTURE(BM_Remap, fast_u16, Kernel::kFast, CV_16UC1)->Apply(sizesAndThreads);

// The floor: copying the output bytes of one image (one thread).
void BM_Memcpy(benchmark::State& state, int type) {
  const Rig& r = rig(sizeOf(state));
  useThreads(1);
  const cv::Mat& src = type == CV_8UC1 ? r.src8[1] : r.src16[1];
  cv::Mat out(r.size, type);
  const std::size_t bytes = src.total() * src.elemSize();
  for (auto _ : state) {
    std::memcpy(out.data, src.data, bytes);
    benchmark::DoNotOptimize(out.data);
    benchmark::ClobberMemory();
  }
  state.SetBytesProcessed(static_cast<std::int64_t>(bytes) * state.iterations());
}
void memcpySizes(benchmark::internal::Benchmark* b) {
  b->ArgNames({"w", "h", "threads"})->Args({1280, 1024, 1})->Args({2048, 2048, 1});
  b->UseRealTime()->Unit(benchmark::kMillisecond);
}
BENCHMARK_CAPTURE(BM_Memcpy, u8, CV_8UC1)->Apply(memcpySizes);
BENCHMARK_CAPTURE(BM_Memcpy, u16, CV_16UC1)->Apply(memcpySizes);

// First touch: a freshly allocated image buffer written once (page faults
// unless the allocator hands back memory it kept).
void BM_FirstTouch(benchmark::State& state) {
  const cv::Size size = sizeOf(state);
  useThreads(1);
  for (auto _ : state) {
    cv::Mat m(size, CV_8UC1);
    std::memset(m.data, 1, m.total());
    benchmark::DoNotOptimize(m.data);
    benchmark::ClobberMemory();
  }
}
BENCHMARK(BM_FirstTouch)->Apply(memcpySizes);

// The same with memory fresh from the kernel every time (mmap/munmap): what a
// buffer costs when the allocator has returned it to the system, or on its
// first use; a pre-faulted pool pays this once at start.
void BM_FirstTouchFreshPages(benchmark::State& state) {
  const cv::Size size = sizeOf(state);
  useThreads(1);
  const std::size_t bytes = static_cast<std::size_t>(size.area());
  for (auto _ : state) {
    void* p = ::mmap(nullptr, bytes, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
    if (p == MAP_FAILED) {
      state.SkipWithError("mmap failed");
      break;
    }
    std::memset(p, 1, bytes);
    benchmark::DoNotOptimize(p);
    benchmark::ClobberMemory();
    ::munmap(p, bytes);
  }
  state.counters["s_per_4k_page"] = benchmark::Counter(
      static_cast<double>(state.iterations()) * static_cast<double>((bytes + 4095) / 4096),
      benchmark::Counter::kIsRate | benchmark::Counter::kInvert);
}
BENCHMARK(BM_FirstTouchFreshPages)->Apply(memcpySizes);

// ---- map building (off the frame path: a new disparity) --------------------

// Both cameras' fused fixed-point maps (RigAligner::buildMaps, includes the
// valid-rectangle search).
void BM_BuildFusedMaps(benchmark::State& state) {
  const Rig& r = rig(sizeOf(state));
  const int threads = useThreads(static_cast<int>(state.range(2)));
  double d = kBenchDisparityPx;
  for (auto _ : state) {
    auto maps = r.aligner->buildMaps(d);
    if (!maps) state.SkipWithError("buildMaps failed");
    benchmark::DoNotOptimize(maps.get());
    d += 0.01;
  }
  state.counters["threads"] = threads;
}

// Reference-geometry maps for both cameras (ReferenceGeometry::buildMaps:
// a projection per pixel, the fixed-point conversion, the valid rectangle).
void BM_BuildReferenceMaps(benchmark::State& state) {
  const Rig& r = rig(sizeOf(state));
  const int threads = useThreads(static_cast<int>(state.range(2)));
  RectifyOptions o;
  o.mode = AlignMode::kReference;
  o.referencePassthroughMaxPx = 1e6;
  auto ref = RigAligner::create(r.aligner->calibration(), o);
  double d = kBenchDisparityPx;
  for (auto _ : state) {
    auto maps = ref->buildMaps(d);
    if (!maps) state.SkipWithError("buildMaps failed");
    benchmark::DoNotOptimize(maps.get());
    d += 0.01;
  }
  state.counters["threads"] = threads;
}

// The fast kernel's plans for both cameras, from fused maps already built.
void BM_BuildFastPlans(benchmark::State& state) {
  const Rig& r = rig(sizeOf(state));
  const int threads = useThreads(static_cast<int>(state.range(2)));
  for (auto _ : state) {
    for (int c = 0; c < 2; ++c) {
      const FusedRectifyMap& m = r.fused->maps[static_cast<std::size_t>(c)];
      auto made = makeRemapper("fast", {m.xy(), m.fraction(), r.size, CV_8UC1, {}});
      if (!made) state.SkipWithError("makeRemapper failed");
      benchmark::DoNotOptimize(made.value().get());
    }
  }
  state.counters["threads"] = threads;
}

// The published path's float maps for both cameras.
void BM_BuildPublishedMaps(benchmark::State& state) {
  const Rig& r = rig(sizeOf(state));
  const int threads = useThreads(static_cast<int>(state.range(2)));
  const RigCalibration& cal = r.aligner->calibration();
  for (auto _ : state) {
    cv::Mat x, y;
    for (int c = 0; c < 2; ++c) {
      cv::initUndistortRectifyMap(cv::Mat(cal.cameras[c].K), cal.cameras[c].D,
                                  cv::Mat(r.aligner->rectRotation(c)),
                                  cv::Mat(r.aligner->newCamera(c)), r.size, CV_32FC1, x, y);
    }
    benchmark::DoNotOptimize(x.data);
  }
  state.counters["threads"] = threads;
}

BENCHMARK(BM_PairPublished)->Apply(sizesAndThreads);
BENCHMARK(BM_PairPublishedFresh)->Apply(sizesAndThreads);
BENCHMARK(BM_PairFusedOpenCv)->Apply(sizesAndThreads);
BENCHMARK(BM_PairFusedOpenCvFresh)->Apply(sizesAndThreads);
BENCHMARK(BM_PairFusedFast)->Apply(sizesAndThreads);
BENCHMARK(BM_BuildFusedMaps)->Apply(sizesAndThreads);
BENCHMARK(BM_BuildReferenceMaps)->Apply(sizesAndThreads);
BENCHMARK(BM_BuildFastPlans)->Apply(sizesAndThreads);
BENCHMARK(BM_BuildPublishedMaps)->Apply(sizesAndThreads);

// ---- per-set analysis on the aligned images --------------------------------

// An aligned pair as the frame path hands it on: the reference's ground and the
// same ground 0.4 px further along the baseline (a residual disparity to find),
// with the valid overlap of the fused maps.
struct AlignedPair {
  cv::Mat reference, other;
  cv::Rect overlap;
};

AlignedPair alignedPair(const Rig& r) {
  AlignedPair p;
  p.reference = r.src8[0];
  const cv::Vec2d s = r.aligner->shiftPerPixel(1) * (0.4 / cv::norm(r.aligner->shiftPerPixel(1)));
  cv::warpAffine(p.reference, p.other, cv::Matx23d(1, 0, s[0], 0, 1, s[1]), r.size,
                 cv::INTER_LINEAR, cv::BORDER_REFLECT);
  p.overlap = r.fused->validOverlap;
  return p;
}

// w, h, threads, downscale: both sizes and thread settings at the default
// downscale (2), and 1 and 4 at 1280x1024 on one thread.
void sizesThreadsScales(benchmark::internal::Benchmark* b) {
  b->ArgNames({"w", "h", "threads", "scale"});
  for (const auto& wh : {std::pair{1280, 1024}, std::pair{2048, 2048}}) {
    for (const int t : {1, kAllThreads}) b->Args({wh.first, wh.second, t, 2});
  }
  b->Args({1280, 1024, 1, 1})->Args({1280, 1024, 1, 4});
  b->UseRealTime()->MeasureProcessCPUTime()->Unit(benchmark::kMillisecond);
}

// One SSIM score of a pair over the valid overlap (SsimMeter::measure: shrink,
// Gaussian moments, average), what the frame path runs per set per camera.
void BM_QualitySsim(benchmark::State& state) {
  const Rig& r = rig(sizeOf(state));
  const int threads = useThreads(static_cast<int>(state.range(2)));
  const AlignedPair p = alignedPair(r);
  QualityOptions o;
  o.downscale = static_cast<int>(state.range(3));
  auto meter = SsimMeter::create(o, r.size, CV_8UC1);
  if (!meter) {
    state.SkipWithError(meter.message().c_str());
    return;
  }
  double score = 0.0;
  for (auto _ : state) {
    score = meter->measure(p.reference, p.other, p.overlap);
    benchmark::DoNotOptimize(score);
  }
  state.counters["threads"] = threads;
  state.counters["ssim"] = score;
}

// The same score through OpenCV: cv::resize (INTER_AREA) of the overlap and
// ssim() (five cv::GaussianBlur calls on CV_32F images), as SsimMeter did
// before its separable kernel; the reference the meter's tests compare with.
void BM_QualitySsimOpenCv(benchmark::State& state) {
  const Rig& r = rig(sizeOf(state));
  const int threads = useThreads(static_cast<int>(state.range(2)));
  const AlignedPair p = alignedPair(r);
  const int k = static_cast<int>(state.range(3));
  double score = 0.0;
  cv::Mat sa, sb;
  for (auto _ : state) {
    const cv::Mat a = p.reference(p.overlap);
    const cv::Mat b = p.other(p.overlap);
    if (k == 1) {
      score = ssim(a, b);
    } else {
      cv::resize(a, sa, cv::Size(a.cols / k, a.rows / k), 0, 0, cv::INTER_AREA);
      cv::resize(b, sb, cv::Size(b.cols / k, b.rows / k), 0, 0, cv::INTER_AREA);
      score = ssim(sa, sb);
    }
    benchmark::DoNotOptimize(score);
  }
  state.counters["threads"] = threads;
  state.counters["ssim"] = score;
}

// One disparity measurement of a pair (DisparityTracker::measure: band,
// pyramid, per-tile phase correlation with two refinements, ground cluster),
// what the frame path runs on every TrackerOptions::everyNFrames-th set.
void BM_DisparityMeasure(benchmark::State& state) {
  const Rig& r = rig(sizeOf(state));
  const int threads = useThreads(static_cast<int>(state.range(2)));
  const AlignedPair p = alignedPair(r);
  TrackerOptions o;
  o.downscale = static_cast<int>(state.range(3));
  auto tracker =
      DisparityTracker::create(o, r.size, CV_8UC1, r.aligner->shiftPerPixel(1), kBenchDisparityPx);
  if (!tracker) {
    state.SkipWithError(tracker.message().c_str());
    return;
  }
  DisparityMeasurement m;
  for (auto _ : state) {
    m = tracker->measure(p.reference, p.other, p.overlap, kBenchDisparityPx);
    benchmark::DoNotOptimize(m);
  }
  state.counters["threads"] = threads;
  state.counters["valid"] = m.valid ? 1 : 0;
  state.counters["ground_tiles"] = m.groundTiles;
  state.counters["residual_px"] = m.residualPx;
}

BENCHMARK(BM_QualitySsim)->Apply(sizesThreadsScales);
BENCHMARK(BM_QualitySsimOpenCv)->Apply(sizesThreadsScales);
BENCHMARK(BM_DisparityMeasure)->Apply(sizesThreadsScales);

}  // namespace
}  // namespace alignd::bench
