// Zero allocation on the frame path after warm-up.
//
// The real Pipeline runs in-process over two real ReplaySources (a flight
// made by the real simulator, converted once to PGM and cycled through by
// links) and writes a real session with the real SessionWriter. This binary
// replaces the global allocation functions: every operator new/new[] (plain,
// aligned, nothrow) and the C allocator (malloc, calloc, realloc,
// posix_memalign, aligned_alloc, memalign, valloc, pvalloc), so that OpenCV's
// cv::fastMalloc and C libraries (libdeflate, libzstd, libpng, zlib) are
// counted as well as C++ code.
//
// Which threads count: every thread except the test's own (control) thread,
// which is marked exempt with a thread_local flag. The stage threads are made
// inside Pipeline and the capture threads inside ReplaySource; they are not
// marked, so they count: pairing, align, writer, map builder and each source's
// capture thread (its file read and decode included). The control thread's
// own allocations (snapshot() copies strings and vectors) are therefore not
// counted, without having to subtract anything. The window is the steady state:
// it opens after the first kWarmupSets sets are written and closes before the
// sources reach the end of the recording (the end-of-stream message allocates,
// once, by design).

#include <execinfo.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <new>
#include <opencv2/calib3d.hpp>
#include <opencv2/core/utility.hpp>
#include <opencv2/imgcodecs.hpp>
#include <string>
#include <thread>
#include <vector>

#include "daemon/align/calibration.h"
#include "daemon/align/rig_aligner.h"
#include "daemon/pipeline/pipeline.h"
#include "daemon/remap/remapper.h"
#include "daemon/storage/session_writer.h"
#include "drivers/replay/replay_source.h"
#include "tests/support/process.h"

// --- counting allocation functions -------------------------------------------

extern "C" {
void* __libc_malloc(std::size_t size);
void* __libc_calloc(std::size_t n, std::size_t size);
void* __libc_realloc(void* p, std::size_t size);
void* __libc_memalign(std::size_t alignment, std::size_t size);
void __libc_free(void* p);
}

namespace {

constexpr int kMaxTraces = 12;
constexpr int kTraceDepth = 16;

std::atomic<bool> gArmed{false};
std::atomic<std::uint64_t> gCount{0};
std::atomic<std::uint64_t> gBytes{0};
std::atomic<std::uint64_t> gTraceBase{~0ull};  // stacks of allocations gTraceBase.. are kept
void* gTraces[kMaxTraces][kTraceDepth];
int gTraceLen[kMaxTraces];
std::size_t gTraceSize[kMaxTraces];

thread_local bool tlExempt = false;  // the control thread
thread_local bool tlInHook = false;  // backtrace() itself may allocate

void noteAllocation(std::size_t size) {
  if (tlExempt || tlInHook || !gArmed.load(std::memory_order_relaxed)) return;
  tlInHook = true;
  const std::uint64_t k = gCount.fetch_add(1, std::memory_order_relaxed);
  gBytes.fetch_add(size, std::memory_order_relaxed);
  const std::uint64_t base = gTraceBase.load(std::memory_order_relaxed);
  if (k >= base && k - base < kMaxTraces) {
    gTraceSize[k - base] = size;
    gTraceLen[k - base] = backtrace(gTraces[k - base], kTraceDepth);
  }
  tlInHook = false;
}

void* alignedOrNull(std::size_t alignment, std::size_t size) {
  noteAllocation(size);
  return __libc_memalign(alignment, size);
}

void* newOrThrow(std::size_t size) {
  noteAllocation(size);
  void* p = __libc_malloc(size == 0 ? 1 : size);
  if (p == nullptr) throw std::bad_alloc();
  return p;
}

void* alignedNewOrThrow(std::size_t size, std::align_val_t alignment) {
  void* p = alignedOrNull(static_cast<std::size_t>(alignment), size == 0 ? 1 : size);
  if (p == nullptr) throw std::bad_alloc();
  return p;
}

}  // namespace

extern "C" {
void* malloc(std::size_t size) {
  noteAllocation(size);
  return __libc_malloc(size);
}
void* calloc(std::size_t n, std::size_t size) {
  noteAllocation(n * size);
  return __libc_calloc(n, size);
}
void* realloc(void* p, std::size_t size) {
  noteAllocation(size);
  return __libc_realloc(p, size);
}
void free(void* p) {
  __libc_free(p);
}
int posix_memalign(void** out, std::size_t alignment, std::size_t size) {
  void* p = alignedOrNull(alignment, size);
  if (p == nullptr) return ENOMEM;
  *out = p;
  return 0;
}
void* aligned_alloc(std::size_t alignment, std::size_t size) {
  return alignedOrNull(alignment, size);
}
void* memalign(std::size_t alignment, std::size_t size) {
  return alignedOrNull(alignment, size);
}
void* valloc(std::size_t size) {
  return alignedOrNull(static_cast<std::size_t>(sysconf(_SC_PAGESIZE)), size);
}
void* pvalloc(std::size_t size) {
  const auto page = static_cast<std::size_t>(sysconf(_SC_PAGESIZE));
  return alignedOrNull(page, (size + page - 1) / page * page);
}
}

void* operator new(std::size_t size) {
  return newOrThrow(size);
}
void* operator new[](std::size_t size) {
  return newOrThrow(size);
}
void* operator new(std::size_t size, const std::nothrow_t&) noexcept {
  noteAllocation(size);
  return __libc_malloc(size == 0 ? 1 : size);
}
void* operator new[](std::size_t size, const std::nothrow_t&) noexcept {
  noteAllocation(size);
  return __libc_malloc(size == 0 ? 1 : size);
}
void* operator new(std::size_t size, std::align_val_t a) {
  return alignedNewOrThrow(size, a);
}
void* operator new[](std::size_t size, std::align_val_t a) {
  return alignedNewOrThrow(size, a);
}
void* operator new(std::size_t size, std::align_val_t a, const std::nothrow_t&) noexcept {
  return alignedOrNull(static_cast<std::size_t>(a), size == 0 ? 1 : size);
}
void* operator new[](std::size_t size, std::align_val_t a, const std::nothrow_t&) noexcept {
  return alignedOrNull(static_cast<std::size_t>(a), size == 0 ? 1 : size);
}
void operator delete(void* p) noexcept {
  __libc_free(p);
}
void operator delete[](void* p) noexcept {
  __libc_free(p);
}
void operator delete(void* p, std::size_t) noexcept {
  __libc_free(p);
}
void operator delete[](void* p, std::size_t) noexcept {
  __libc_free(p);
}
void operator delete(void* p, std::align_val_t) noexcept {
  __libc_free(p);
}
void operator delete[](void* p, std::align_val_t) noexcept {
  __libc_free(p);
}
void operator delete(void* p, std::size_t, std::align_val_t) noexcept {
  __libc_free(p);
}
void operator delete[](void* p, std::size_t, std::align_val_t) noexcept {
  __libc_free(p);
}

// --- the test -----------------------------------------------------------------

namespace alignd {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;

constexpr int kRendered = 6;
constexpr int kSets = 400;
constexpr std::uint64_t kWarmupSets = 30;
constexpr std::uint64_t kWindowSets = 300;
constexpr int kWidth = 640;
constexpr int kHeight = 512;
constexpr double kAltitudeM = 80.0;

// The simulator's flight, converted once to PGM (here, on the control thread)
// and extended to kSets sets by links cycling through the rendered frames, with
// timestamps 200 ms apart shared by both cameras.
fs::path pgmFlight(const fs::path& work) {
  const fs::path rendered = test::cachedFlight(
      {"--frames", std::to_string(kRendered), "--altitude", "80", "--width", std::to_string(kWidth),
       "--height", std::to_string(kHeight), "--noise", "1", "--seed", "5"});
  const fs::path flight = work / "flight";
  for (const char* cam : {"cam0", "cam1"}) {
    std::vector<fs::path> pngs;
    for (const auto& e : fs::directory_iterator(rendered / cam)) {
      if (e.path().extension() == ".png") pngs.push_back(e.path());
    }
    std::sort(pngs.begin(), pngs.end());
    EXPECT_EQ(pngs.size(), static_cast<std::size_t>(kRendered)) << (rendered / cam);
    fs::create_directories(work / "pgm" / cam);
    fs::create_directories(flight / cam);
    std::vector<fs::path> pgms;
    for (const fs::path& png : pngs) {
      const cv::Mat img = cv::imread(png.string(), cv::IMREAD_UNCHANGED);
      EXPECT_FALSE(img.empty()) << png;
      pgms.push_back(work / "pgm" / cam / png.filename().replace_extension(".pgm"));
      EXPECT_TRUE(cv::imwrite(pgms.back().string(), img)) << pgms.back();
    }
    std::ofstream ts(flight / cam / "timestamps.csv");
    ts << "frame,timestamp_ns\n";
    for (int i = 0; i < kSets; ++i) {
      char name[32];
      std::snprintf(name, sizeof name, "%06d.pgm", i);
      fs::create_symlink(pgms[static_cast<std::size_t>(i) % pgms.size()], flight / cam / name);
      ts << i << ',' << 1'700'000'000'000'000'000LL + 200'000'000LL * i << '\n';
    }
  }
  fs::copy_file(rendered / "calibration.yml", flight / "calibration.yml");
  return flight;
}

void printTraces(std::uint64_t count) {
  const auto n = std::min<std::uint64_t>(count, kMaxTraces);
  for (std::uint64_t k = 0; k < n; ++k) {
    std::fprintf(stderr, "--- allocation %llu of %zu bytes:\n", static_cast<unsigned long long>(k),
                 gTraceSize[k]);
    backtrace_symbols_fd(gTraces[k], gTraceLen[k], STDERR_FILENO);
  }
}

struct Param {
  ImageFormat format;
  TiffCodec codec;
  bool quality;  // per-set SSIM (AlignmentSettings::quality)
  bool tracker;  // disparity tracking (AlignmentSettings::trackDisparity)
  const char* name;
  bool raw = false;  // storage.raw: the raw frames kept until written and stored too
  int level = 1;     // PNG level, or the TIFF codec's level
};

class FramePathAllocation : public ::testing::TestWithParam<Param> {};

TEST(AllocationCounter, CountsAllocationsOnOtherThreadsOnly) {
  // The counter itself: an allocation on another thread counts (C++ and C),
  // one on the exempt control thread does not.
  tlExempt = true;
  gCount.store(0);
  gBytes.store(0);
  gArmed.store(true);
  auto* mine = new std::vector<int>(100);
  std::thread([] {
    auto* p = new int(1);
    delete p;
    void* q = std::malloc(64);
    std::free(q);
  }).join();
  gArmed.store(false);
  delete mine;
  EXPECT_EQ(gCount.load(), 2u);
}

// A disparity offset at remap time allocates nothing in the fast kernel (the
// daemon's default, align.remap: fast) once it has run once: it shifts in
// registers. The cv::remap path makes its shifted map on the stack; what it
// counts is cv::remap's own allocations per call, printed beside the plain
// call's for comparison.
TEST(AllocationCounter, RemapWithADisparityOffsetAllocatesNothing) {
  tlExempt = true;
  const cv::Size size(1280, 1024);
  const cv::Matx33d k(1800, 0, 640, 0, 1800, 512, 0, 0, 1);
  const cv::Mat dist = (cv::Mat_<double>(1, 5) << -0.1, 0.02, 0, 0, 0);
  cv::Matx33d p = k;
  p(0, 2) += 20.0;
  cv::Mat xy, fraction;
  cv::initUndistortRectifyMap(k, dist, cv::Matx33d::eye(), p, size, CV_16SC2, xy, fraction);
  const cv::Mat derivative(size.height, alignd::offsetBlocksPerRow(size.width), CV_32FC2,
                           cv::Scalar(-1.0, 0.01));
  for (const int type : {CV_8UC1, CV_16UC1}) {
    for (const char* name : {"fast", "opencv"}) {
      auto r = alignd::makeRemapper(name, {xy, fraction, size, type, derivative});
      ASSERT_TRUE(r.isOk()) << r.message();
      cv::Mat src(size, type, cv::Scalar(100)), dst(size, type);
      std::uint64_t counted = 0, plain = 0;
      std::thread([&] {
        bool ok = r.value()->remap(src, dst, {0.7, 0, 0}).isOk();  // warm-up
        ok &= r.value()->remap(src, dst).isOk();
        gCount.store(0);
        gArmed.store(true);
        for (const double px : {0.3, -2.7, 5.1})
          ok &= r.value()->remap(src, dst, {px, 0, 0}).isOk();
        gArmed.store(false);
        counted = gCount.load();
        gCount.store(0);
        gArmed.store(true);
        for (int i = 0; i < 3; ++i) ok &= r.value()->remap(src, dst).isOk();
        gArmed.store(false);
        plain = gCount.load();
        EXPECT_TRUE(ok);
      }).join();
      std::printf(
          "[ alloc    ] %s type %d: 3 remaps with an offset %llu allocations, without %llu\n", name,
          type, static_cast<unsigned long long>(counted), static_cast<unsigned long long>(plain));
      if (std::string(name) == "fast") {
        EXPECT_EQ(counted, 0u) << name << " type " << type;
        EXPECT_EQ(plain, 0u) << name << " type " << type;
      }
    }
  }
}

// OpenCV allocates a pool thread's thread-local data (its RNG state) the
// first time that thread runs a parallel body: once per thread, not per set.
// Which pool thread first joins the fast remap's parallel rows depends on the
// scheduler, so every pool thread is made to run one body before counting.
void warmEveryPoolThread() {
  const int threads = std::max(1, cv::getNumThreads());
  std::atomic<int> entered{0};
  cv::parallel_for_(
      cv::Range(0, threads),
      [&](const cv::Range&) {
        entered.fetch_add(1);
        // Hold this stripe until every stripe has a thread (or 2 s passed).
        const auto until = std::chrono::steady_clock::now() + std::chrono::seconds(2);
        while (entered.load() < threads && std::chrono::steady_clock::now() < until) {
          std::this_thread::sleep_for(std::chrono::milliseconds(1));
        }
      },
      threads);
}

// A pose for every capture time, made up from the time itself: what the
// pipeline looks up once per set (no allocation, like the telemetry's).
class CaptureTimePose final : public PoseLookup {
 public:
  SetPose poseAt(std::int64_t captureNs) const override {
    const double t = static_cast<double>(captureNs % 1'000'000'000'000) * 1e-9;  // s
    SetPose p;
    p.latDeg = 47.0 + t * 1e-5;
    p.lonDeg = 8.0 - t * 1e-5;
    p.altMslM = 480.0 + t;
    p.altAglM = 80.0;
    p.rollDeg = 1.0;
    p.pitchDeg = -1.0;
    p.yawDeg = std::fmod(t * 10.0, 360.0);
    p.telemetryAgeMs = 10.0;
    return p;
  }
};

TEST_P(FramePathAllocation, NothingAllocatesPerFrameSetAfterWarmUp) {
  tlExempt = true;
  void* warm[4];
  backtrace(warm, 4);  // loads the unwinder before the window
  warmEveryPoolThread();

  test::TempDir work("alignd-alloc");
  const fs::path flight = pgmFlight(work.path());
  ASSERT_FALSE(::testing::Test::HasFailure());

  auto calibration = loadCalibration((flight / "calibration.yml").string());
  ASSERT_TRUE(calibration) << calibration.message();
  auto aligner = RigAligner::create(calibration.value());
  ASSERT_TRUE(aligner) << aligner.message();

  std::vector<std::unique_ptr<FrameSource>> sources;
  for (int c = 0; c < 2; ++c) {
    ReplayOptions o;
    o.camera = c;
    o.path = (flight / ("cam" + std::to_string(c))).string();
    o.fast = true;
    auto src = std::make_unique<ReplaySource>(o);
    ASSERT_TRUE(src->open());
    ASSERT_EQ(src->frameSize(), cv::Size(kWidth, kHeight));
    sources.push_back(std::move(src));
  }
  PipelineOptions options;
  options.plumbing.overflow = OverflowPolicy::kBlock;
  options.alignment.remapper = "fast";
  options.alignment.quality.enabled = GetParam().quality;
  options.alignment.trackDisparity = GetParam().tracker;
  StorageOptions storage;
  storage.root = work / "out";
  fs::create_directories(storage.root);
  storage.cameras = 2;
  storage.format = GetParam().format;
  storage.tiffCodec = GetParam().codec;
  storage.tiffLevel = GetParam().level;
  storage.pngLevel = GetParam().level;
  storage.minFreeBytes = 0;
  storage.fsync = FsyncPolicy::kIndex;
  storage.rawEnabled = GetParam().raw;
  storage.rawFormat = GetParam().format;
  // TIFF: every metadata tag a camera can have (EXIF, XMP), built per file.
  for (int c = 0; c < 2; ++c) {
    FrameTags& t = storage.frameTags[static_cast<std::size_t>(c)];
    t.make = "Example Optics";
    t.model = "NIR-1280";
    t.band = c == 0 ? "NIR850" : "NIR940";
    t.wavelengthNm = c == 0 ? 850.0 : 940.0;
    t.rigName = "alloc-rig";
    t.rigCameraIndex = c;
    t.focalLengthMm = 8.0;
    t.focalPlaneXPerMm = t.focalPlaneYPerMm = 1000.0 / 4.8;
  }

  // Every set gets a pose (index columns, TIFF GPS IFD and XMP attitude),
  // a function of its capture time.
  storage.poseColumns = true;
  const CaptureTimePose poses;

  auto maps = aligner->buildMaps(aligner->disparityForAltitude(kAltitudeM));
  Pipeline pipeline(options, std::move(sources), aligner.value(), std::move(maps),
                    DisparitySource::kAltitude, storage);
  pipeline.setPoseLookup(&poses);
  // Counting from start(): the warm-up's allocations are reported, not judged.
  gCount.store(0);
  gBytes.store(0);
  gArmed.store(true);
  ASSERT_TRUE(pipeline.start());

  auto waitForWritten = [&](std::uint64_t n) {
    // A liveness bound, not a timing assertion.
    const auto deadline = std::chrono::steady_clock::now() + 5min;
    std::uint64_t written = 0;
    while ((written = pipeline.snapshot().write.written.load()) < n &&
           std::chrono::steady_clock::now() < deadline) {
      std::this_thread::sleep_for(200us);
    }
    return written;
  };
  const std::uint64_t opened = waitForWritten(kWarmupSets);
  const std::uint64_t warmUp = gCount.load();
  const std::uint64_t warmUpBytes = gBytes.load();
  gTraceBase.store(warmUp);
  const std::uint64_t measuredAtOpen = pipeline.snapshot().planner.measurements;
  const std::uint64_t closed = waitForWritten(kWarmupSets + kWindowSets);
  const std::uint64_t inWindow = gCount.load() - warmUp;
  const std::uint64_t measuredInWindow = pipeline.snapshot().planner.measurements - measuredAtOpen;
  gArmed.store(false);
  const RunOutcome outcome = pipeline.wait();
  const PipelineSnapshot s = pipeline.snapshot();

  EXPECT_FALSE(outcome.sourceError) << outcome.message;
  EXPECT_EQ(s.write.written.load(), static_cast<std::uint64_t>(kSets));
  // Each row carries the pose looked up at its set's capture time (a replay's
  // recorded time, the row's t_cam0_ns).
  auto rows = readIndex(fs::path(s.sessionDir) / "index.csv");
  ASSERT_TRUE(rows) << rows.message();
  ASSERT_EQ(rows->size(), static_cast<std::size_t>(kSets));
  for (const IndexRow& row : rows.value()) {
    const SetPose want = poses.poseAt(row.timestampsNs.at(0));
    EXPECT_NEAR(row.pose.latDeg, want.latDeg, 1e-9) << "seq " << row.seq;
    EXPECT_NEAR(row.pose.lonDeg, want.lonDeg, 1e-9) << "seq " << row.seq;
    EXPECT_NEAR(row.pose.yawDeg, want.yawDeg, 1e-4) << "seq " << row.seq;
  }
  if (GetParam().raw) {
    // Every set's raw frames were stored too (read back by the raw test of tests/unit/app).
    for (const char* cam : {"raw/cam0", "raw/cam1"}) {
      const fs::path d = fs::path(s.sessionDir) / cam;
      ASSERT_TRUE(fs::is_directory(d)) << d;
      const auto n = std::distance(fs::directory_iterator(d), fs::directory_iterator());
      EXPECT_EQ(n, kSets) << d;
    }
  }
  ASSERT_GE(opened, kWarmupSets);
  ASSERT_GE(closed, kWarmupSets + kWindowSets);
  ASSERT_LT(closed, static_cast<std::uint64_t>(kSets)) << "the window reached the end of the run";
  std::printf(
      "%s: warm-up (start + %llu sets): %llu allocations, %llu bytes; steady window: "
      "%llu sets, %llu allocations\n",
      GetParam().name, static_cast<unsigned long long>(opened),
      static_cast<unsigned long long>(warmUp), static_cast<unsigned long long>(warmUpBytes),
      static_cast<unsigned long long>(closed - opened), static_cast<unsigned long long>(inWindow));
  if (GetParam().tracker) {
    // The tracker measured inside the window (every everyNFrames-th set), so
    // its measurements are counted, not skipped.
    std::printf("%s: tracker measurements in the window: %llu\n", GetParam().name,
                static_cast<unsigned long long>(measuredInWindow));
    EXPECT_GE(
        measuredInWindow,
        (closed - opened) / static_cast<std::uint64_t>(options.alignment.tracker.everyNFrames) / 2);
    EXPECT_GT(s.planner.valid, 0u) << "the tracker never found enough ground tiles";
  } else {
    EXPECT_EQ(measuredInWindow, 0u);
  }
  EXPECT_EQ(inWindow, 0u) << "allocations on the frame path during " << (closed - opened)
                          << " frame sets after warm-up (first stacks on stderr)";
  if (inWindow != 0) printTraces(inWindow);
}

std::string nameOf(const ::testing::TestParamInfo<Param>& p) {
  return p.param.name;
}

// The frame path as the daemon runs it: replay (PGM), pairing, the fast
// remap, writing PGM, TIFF (uncompressed, deflate, zstd: written without
// libtiff, the codecs' state reset per image) or PNG (libpng and zlib on the
// encoder's arena), with raw frames, with the per-set SSIM (the default), and
// with disparity tracking (`disparity: auto`: AlignmentSettings::trackDisparity,
// the tracker measuring every tracker.every_n_frames-th set on the quality
// thread).
INSTANTIATE_TEST_SUITE_P(
    Writers, FramePathAllocation,
    ::testing::Values(Param{ImageFormat::kPgm, TiffCodec::kNone, false, false, "pgm"},
                      Param{ImageFormat::kTiff, TiffCodec::kNone, false, false, "tiff"},
                      Param{ImageFormat::kTiff, TiffCodec::kZstd, false, false, "tiff_zstd"},
                      Param{ImageFormat::kTiff, TiffCodec::kDeflate, false, false, "tiff_deflate"},
                      Param{ImageFormat::kPng, TiffCodec::kNone, false, false, "png1", false, 1},
                      Param{ImageFormat::kPgm, TiffCodec::kNone, false, false, "pgm_raw", true},
                      Param{ImageFormat::kPgm, TiffCodec::kNone, true, false, "pgm_quality"},
                      Param{ImageFormat::kPgm, TiffCodec::kNone, false, true, "pgm_tracker"}),
    nameOf);

// PNG at level 6 takes the same path as level 1 at about three times the
// time (0 allocations in a 300-set window when run with
// --gtest_also_run_disabled_tests).
INSTANTIATE_TEST_SUITE_P(DISABLED_Slow, FramePathAllocation,
                         ::testing::Values(Param{ImageFormat::kPng, TiffCodec::kNone, false, false,
                                                 "png6", false, 6}),
                         nameOf);

}  // namespace
}  // namespace alignd
