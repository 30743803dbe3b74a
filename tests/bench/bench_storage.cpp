// Writing one frame per storage format through SessionWriter (temporary file,
// encode, rename, index row), at 1280x1024 and 2048x2048, 8 and 16 bit, with
// the bytes each frame takes. The output directory defaults to /dev/shm (a
// tmpfs: this measures encoding and copying into the page cache, not a
// device); ALIGND_BENCH_DIR chooses another. The image is the simulator's
// ground with sensor noise, so compression ratios are those of real texture.
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <string>

#include <benchmark/benchmark.h>
#include <opencv2/core.hpp>

#include "daemon/core/frame.h"
#include "daemon/core/frame_set.h"
#include "daemon/storage/session_writer.h"
#include "tests/bench/bench_common.h"

namespace alignd::bench {
namespace {

std::filesystem::path benchRoot() {
  const char* dir = std::getenv("ALIGND_BENCH_DIR");
  return std::filesystem::path(dir != nullptr ? dir : "/dev/shm") /
         ("alignd-bench-storage-" + std::to_string(::getpid()));
}

struct Format {
  ImageFormat format;
  TiffCodec codec = TiffCodec::kNone;
  int level = 1;  // PNG level, or TIFF codec level
};

void BM_WriteFrame(benchmark::State& state, Format fmt) {
  const cv::Size size(static_cast<int>(state.range(0)), static_cast<int>(state.range(1)));
  const int type = state.range(2) == 8 ? CV_8UC1 : CV_16UC1;
  useThreads(1);
  Frame frame;
  frame.image = groundImage(size, type, 21);
  FrameSet set;
  set.cameras = 1;
  set.frames[0] = &frame;

  StorageOptions opt;
  opt.root = benchRoot();
  opt.cameras = 1;
  opt.format = fmt.format;
  opt.tiffCodec = fmt.codec;
  opt.pngLevel = fmt.level;
  opt.tiffLevel = fmt.level;
  opt.minFreeBytes = 0;
  opt.freeCheckIntervalMs = 1 << 30;
  opt.fsync = FsyncPolicy::kNone;
  std::filesystem::create_directories(opt.root);

  // A session holds at most kPerSession frames, then is deleted (untimed), so
  // the tmpfs never fills.
  constexpr int kPerSession = 32;
  std::uint64_t frames = 0, bytes = 0;
  std::unique_ptr<SessionWriter> writer;
  const auto retire = [&] {
    if (!writer) return;
    const StorageCounters c = writer->counters();
    frames += c.setsWritten;
    bytes += c.bytesWritten;
    (void)writer->close();
    const auto dir = writer->sessionDir();
    writer.reset();
    std::filesystem::remove_all(dir);
  };
  int inSession = kPerSession;
  for (auto _ : state) {
    if (inSession == kPerSession) {
      state.PauseTiming();
      retire();
      auto opened = SessionWriter::open(opt);
      if (!opened) {
        state.SkipWithError(opened.message().c_str());
        state.ResumeTiming();
        break;
      }
      writer = std::move(opened.value());
      inSession = 0;
      state.ResumeTiming();
    }
    set.seq = frames + static_cast<std::uint64_t>(inSession);
    if (Status s = writer->write(set); !s) {
      state.SkipWithError(s.message().c_str());
      break;
    }
    ++inSession;
  }
  retire();
  std::filesystem::remove_all(opt.root);
  if (frames > 0) {
    const double perFrame = static_cast<double>(bytes) / static_cast<double>(frames);
    state.counters["bytes_per_frame"] = perFrame;
    state.counters["ratio"] =
        static_cast<double>(frame.image.total() * frame.image.elemSize()) / perFrame;
  }
  state.SetBytesProcessed(static_cast<std::int64_t>(frame.image.total() * frame.image.elemSize()) *
                          state.iterations());
}

void storageSizes(benchmark::internal::Benchmark* b) {
  b->ArgNames({"w", "h", "bits"});
  for (const int bits : {8, 16}) b->Args({1280, 1024, bits})->Args({2048, 2048, bits});
  b->UseRealTime()->MeasureProcessCPUTime()->Unit(benchmark::kMillisecond);
}

BENCHMARK_CAPTURE(BM_WriteFrame, pgm, Format{ImageFormat::kPgm})->Apply(storageSizes);
BENCHMARK_CAPTURE(BM_WriteFrame, tiff, Format{ImageFormat::kTiff})->Apply(storageSizes);
BENCHMARK_CAPTURE(BM_WriteFrame, tiff_zstd1, Format{ImageFormat::kTiff, TiffCodec::kZstd, 1})
    ->Apply(storageSizes);
BENCHMARK_CAPTURE(BM_WriteFrame, tiff_deflate1, Format{ImageFormat::kTiff, TiffCodec::kDeflate, 1})
    ->Apply(storageSizes);
BENCHMARK_CAPTURE(BM_WriteFrame, png1, Format{ImageFormat::kPng, TiffCodec::kNone, 1})
    ->Apply(storageSizes);
// zlib's default level (6); OpenCV's own PNG default is level 1, measured above.
BENCHMARK_CAPTURE(BM_WriteFrame, png6_zlib_default, Format{ImageFormat::kPng, TiffCodec::kNone, 6})
    ->Apply(storageSizes);

}  // namespace
}  // namespace alignd::bench
