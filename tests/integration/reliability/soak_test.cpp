// Soak: the real `alignd replay` over many frame sets (a rendered flight of
// kRendered frames played again and again with --loop), watched from outside
// through its real health socket and /proc/<pid>/status.
//
//  - Full speed with the blocking policy (--fast, the consumer keeps up): not
//    one frame set is lost — index rows == frames in == the counters.
//  - Paced above what the writer manages with the live-camera policy
//    (--overflow drop_newest, --inject-write-delay-ms standing in for slow
//    storage): every drop is counted, captured = written + dropped per cause.
//  - In both, resident memory stays flat: VmRSS (and the peak, VmHWM) at the
//    end of the run is within 2 MiB per 9,000 sets (the figure) of
//    what it was after the first 10% of the sets.
//
// Short form (the test command): ALIGND_SOAK_SETS (default 2000) sets of
// ALIGND_SOAK_WIDTH x ALIGND_SOAK_HEIGHT (default 320x256). Long form (see
// tests/integration/reliability/README.md): 20000 sets at 1280x1024.

#include <gtest/gtest.h>
#include <sys/statvfs.h>

#include <chrono>
#include <cstdint>
#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <string>
#include <vector>

#include "daemon/storage/session_writer.h"
#include "tests/integration/reliability/replay_run.h"
#include "tests/support/process.h"

namespace alignd {
namespace {

namespace fs = std::filesystem;
using test::TempDir;

constexpr int kRendered = 50;  // frames rendered once; the replay loops over them
// The figure: RSS after 10,000 sets within 2 MB of RSS after 1,000,
// i.e. 2 MiB per 9,000 sets. Checked here between 10% of the sets and the end
// of the run, in proportion to the sets between the two samples: the short
// form's 1,800 sets may grow 410 KiB, not the whole 2 MiB (five times the
// rate).
constexpr long kRssBoundKiB = 2048;
constexpr long kRssBoundSets = 9000;
// The overload half: the writer sleeps kWriteDelayMs per set (at most 100
// sets/s) while the replay delivers kRateFps, twice that.
constexpr int kWriteDelayMs = 10;
constexpr int kRateFps = 200;

struct SoakSize {
  long sets = 0;  // rounded up to whole loops over the rendered frames
  long width = 0;
  long height = 0;
  long loops() const { return (sets + kRendered - 1) / kRendered; }
  long total() const { return loops() * kRendered; }
};

SoakSize soakSize() {
  SoakSize s;
  s.sets = test::envNumber("ALIGND_SOAK_SETS", 2000);
  s.width = test::envNumber("ALIGND_SOAK_WIDTH", 320);
  s.height = test::envNumber("ALIGND_SOAK_HEIGHT", 256);
  return s;
}

fs::path soakFlight(const SoakSize& s) {
  return test::cachedFlight({"--frames", std::to_string(kRendered), "--altitude", "80", "--width",
                             std::to_string(s.width), "--height", std::to_string(s.height),
                             "--supersample", "1", "--seed", "21", "--format", "pgm"});
}

// Output of a run: two PGM files per set plus the index, with room to spare
// (the default --min-free-mb of 300 stays free as well).
void expectRoomFor(const fs::path& dir, const SoakSize& s, long sets) {
  struct statvfs st {};
  ASSERT_EQ(statvfs(dir.c_str(), &st), 0) << dir;
  const double need =
      2.0 * static_cast<double>(s.width * s.height) * static_cast<double>(sets) * 1.1 +
      400.0 * (1 << 20);
  const double free = static_cast<double>(st.f_bavail) * static_cast<double>(st.f_frsize);
  ASSERT_GT(free, need) << dir << ": " << sets << " sets of " << s.width << "x" << s.height
                        << " need about " << need / (1 << 30) << " GiB, " << free / (1 << 30)
                        << " GiB free";
}

// The memory samples at 10% of the sets and at the end of the run.
void expectFlatMemory(const std::vector<test::RunSample>& samples, long total) {
  const test::RunSample* early = nullptr;
  for (const auto& s : samples) {
    if (static_cast<long>(s.written) * 10 >= total) {
      early = &s;
      break;
    }
  }
  ASSERT_NE(early, nullptr) << "no sample after 10% of the sets (" << samples.size() << " samples)";
  const test::RunSample& late = samples.back();
  // The end of the run: the last sample before the process ended, at least
  // half the run after the early one.
  ASSERT_GE(static_cast<long>(late.written - early->written) * 2, total)
      << "the last sample (" << late.written << " sets) came too early";
  const long grewKiB = late.memory.rssKiB - early->memory.rssKiB;
  const long peakGrewKiB = late.memory.hwmKiB - early->memory.hwmKiB;
  const long boundKiB =
      kRssBoundKiB * static_cast<long>(late.written - early->written) / kRssBoundSets;
  std::printf("RSS after %llu sets: %ld KiB (peak %ld); after %llu sets: %ld KiB (peak %ld)\n",
              static_cast<unsigned long long>(early->written), early->memory.rssKiB,
              early->memory.hwmKiB, static_cast<unsigned long long>(late.written),
              late.memory.rssKiB, late.memory.hwmKiB);
  EXPECT_LE(grewKiB, boundKiB) << "VmRSS grew by " << grewKiB << " KiB from set " << early->written
                               << " to set " << late.written << " (bound " << boundKiB << " KiB)";
  EXPECT_LE(peakGrewKiB, boundKiB)
      << "VmHWM grew by " << peakGrewKiB << " KiB from set " << early->written << " to set "
      << late.written << " (bound " << boundKiB << " KiB)";
}

// The index of the run's one session: rows with strictly increasing sequence
// numbers and per-camera timestamps (monotonic across the replay's loops).
std::vector<IndexRow> sessionIndex(const fs::path& out) {
  std::vector<fs::path> sessions;
  for (const auto& e : fs::directory_iterator(out)) {
    if (e.is_directory()) sessions.push_back(e.path());
  }
  EXPECT_EQ(sessions.size(), 1u) << out;
  if (sessions.size() != 1) return {};
  auto rows = readIndex(sessions[0] / "index.csv");
  EXPECT_TRUE(rows) << rows.message();
  if (!rows) return {};
  for (std::size_t i = 1; i < rows->size(); ++i) {
    const IndexRow& a = rows.value()[i - 1];
    const IndexRow& b = rows.value()[i];
    EXPECT_GT(b.seq, a.seq) << "row " << i;
    for (std::size_t c = 0; c < b.timestampsNs.size() && c < a.timestampsNs.size(); ++c) {
      EXPECT_GT(b.timestampsNs[c], a.timestampsNs[c]) << "row " << i << " camera " << c;
    }
    if (::testing::Test::HasFailure()) break;  // one message, not thousands
  }
  return std::move(rows).value();
}

// Every 97th row's files (and the last row's) decode to the full frame, and
// each camera directory holds exactly one file per row.
void expectFilesOf(const fs::path& out, const std::vector<IndexRow>& rows, const SoakSize& s) {
  const fs::path session = fs::directory_iterator(out)->path();
  std::vector<std::size_t> picks;
  for (std::size_t i = 0; i < rows.size(); i += 97) picks.push_back(i);
  if (!rows.empty()) picks.push_back(rows.size() - 1);
  for (const std::size_t i : picks) {
    for (const std::string& file : rows[i].files) {
      const cv::Mat img = cv::imread((session / file).string(), cv::IMREAD_UNCHANGED);
      ASSERT_FALSE(img.empty()) << session / file;
      EXPECT_EQ(img.cols, s.width);
      EXPECT_EQ(img.rows, s.height);
    }
  }
  for (const char* cam : {"cam0", "cam1"}) {
    std::size_t files = 0;
    for (const auto& e : fs::directory_iterator(session / cam)) files += e.is_regular_file();
    EXPECT_EQ(files, rows.size()) << session / cam;
  }
}

TEST(Soak, FullSpeedReplayLosesNoFrameSetAndItsMemoryStaysFlat) {
  const SoakSize size = soakSize();
  const fs::path f = soakFlight(size);
  TempDir work("alignd-soak");
  const long total = size.total();
  ASSERT_NO_FATAL_FAILURE(expectRoomFor(work.path(), size, total));
  const fs::path out = work / "out";
  const fs::path socket = work / "alignd.sock";
  test::Process p;
  ASSERT_TRUE(
      p.start(test::replayArgv(f, out, socket, {"--fast", "--loop", std::to_string(size.loops())}),
              work.path()));
  const auto samples =
      test::monitorRun(p, socket, std::chrono::milliseconds(20), std::chrono::minutes(120));
  ASSERT_EQ(p.wait(std::chrono::minutes(2)), 0) << p.err();
  const std::string summary = p.out();
  const auto s = test::parseSummary(summary);
  ASSERT_TRUE(s) << summary;

  // Not one frame set lost: frames in == pairs == aligned == written == rows.
  const auto n = static_cast<std::uint64_t>(total);
  EXPECT_EQ(s->paired, n) << summary;
  EXPECT_EQ(s->aligned, n) << summary;
  EXPECT_EQ(s->written, n) << summary;
  EXPECT_EQ(s->notStored, 0u) << summary;
  EXPECT_EQ(s->noAlignedBuffer, 0u) << summary;
  ASSERT_EQ(s->cameras.size(), 2u) << summary;
  for (const auto& cam : s->cameras) {
    EXPECT_EQ(cam.frames, n) << summary;
    EXPECT_EQ(cam.unmatched + cam.dropped, 0u) << summary;
  }
  for (const auto& [name, q] : s->queues) EXPECT_EQ(q.dropped, 0u) << name << "\n" << summary;
  test::expectCountersAddUp(*s, n, summary);
  const std::vector<IndexRow> rows = sessionIndex(out);
  EXPECT_EQ(rows.size(), n);
  for (std::size_t i = 0; i < rows.size(); ++i) {
    if (rows[i].seq != i) {
      ADD_FAILURE() << "row " << i << " has sequence " << rows[i].seq << ": a set is missing";
      break;
    }
  }
  expectFilesOf(out, rows, size);

  // Health agreed while it ran, and memory stayed flat.
  ASSERT_FALSE(samples.empty()) << "the health socket never answered\n" << p.err();
  for (std::size_t i = 1; i < samples.size(); ++i) {
    EXPECT_GE(samples[i].written, samples[i - 1].written);
  }
  EXPECT_LE(samples.back().written, n);
  expectFlatMemory(samples, total);
}

TEST(Soak, WriterSlowerThanCaptureCountsEveryDropAndItsMemoryStaysFlat) {
  const SoakSize size = soakSize();
  const fs::path f = soakFlight(size);
  TempDir work("alignd-soak-drop");
  const long total = size.total();
  ASSERT_NO_FATAL_FAILURE(expectRoomFor(work.path(), size, total));
  const fs::path out = work / "out";
  const fs::path socket = work / "alignd.sock";
  test::Process p;
  ASSERT_TRUE(
      p.start(test::replayArgv(f, out, socket,
                               {"--rate", std::to_string(kRateFps), "--overflow", "drop_newest",
                                "--inject-write-delay-ms", std::to_string(kWriteDelayMs), "--loop",
                                std::to_string(size.loops())}),
              work.path()));
  const auto samples =
      test::monitorRun(p, socket, std::chrono::milliseconds(50), std::chrono::minutes(120));
  ASSERT_EQ(p.wait(std::chrono::minutes(2)), 0) << p.err();
  const std::string summary = p.out();
  const auto s = test::parseSummary(summary);
  ASSERT_TRUE(s) << summary;

  // The writer cannot keep up, and what it could not take is counted.
  const auto n = static_cast<std::uint64_t>(total);
  EXPECT_LT(s->written, n) << summary;
  EXPECT_GT(s->written, 0u) << summary;
  test::expectCountersAddUp(*s, n, summary);
  const std::vector<IndexRow> rows = sessionIndex(out);
  EXPECT_EQ(rows.size(), s->written) << summary;
  expectFilesOf(out, rows, size);

  ASSERT_FALSE(samples.empty()) << "the health socket never answered\n" << p.err();
  expectFlatMemory(samples, static_cast<long>(s->written));
}

}  // namespace
}  // namespace alignd
