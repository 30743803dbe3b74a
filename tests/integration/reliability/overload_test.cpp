// Overload: a writer slower than capture. The real `alignd replay` runs paced
// like live cameras (--rate, --overflow drop_newest: capture never waits) while
// the writer thread sleeps kWriteDelayMs before each set. That sleep
// (--inject-write-delay-ms, a fault-injection hook) stands in for a slow
// storage device: no throttled block device (dm-delay) is available where the
// test suite runs.
//
// What must hold (the overflow policy, docs/reliability.md): the newest set
// is dropped where it finds no room — with a slow writer that is the aligned
// frame pool in front of the writer ("no free aligned buffer") — and counted;
// the source delivers every frame of the flight (none waits, none is skipped);
// capture-to-written latency stays bounded by what can queue in front of the
// writer; and the counters add up exactly (captured = written + dropped per
// cause; the index has exactly `written` rows, every one complete).

#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cstdint>
#include <filesystem>
#include <string>

#include "daemon/pipeline/pipeline.h"
#include "tests/integration/reliability/reliability_support.h"
#include "tests/integration/reliability/replay_run.h"
#include "tests/support/process.h"

namespace alignd {
namespace {

namespace fs = std::filesystem;
using test::TempDir;

constexpr int kWidth = 320;
constexpr int kHeight = 256;
constexpr int kRendered = 50;
constexpr int kLoops = 6;  // 300 sets
constexpr int kRateFps = 100;
// The writer manages at most 1000 / kWriteDelayMs sets/s: a fifth of kRateFps.
constexpr int kWriteDelayMs = 50;

TEST(Overload, ASlowWriterCostsCountedDropsNeverAStalledCameraAndLatencyStaysBounded) {
  const fs::path f =
      test::cachedFlight({"--frames", std::to_string(kRendered), "--altitude", "80", "--width",
                          std::to_string(kWidth), "--height", std::to_string(kHeight),
                          "--supersample", "1", "--seed", "21", "--format", "pgm"});
  TempDir work("alignd-overload");
  const fs::path out = work / "out";
  const fs::path socket = work / "alignd.sock";
  test::Process p;
  // --fsync none: the periodic syncfs() of the default policy would add this
  // machine's disk latency to the latency bound; durability is tested elsewhere.
  ASSERT_TRUE(
      p.start(test::replayArgv(f, out, socket,
                               {"--rate", std::to_string(kRateFps), "--overflow", "drop_newest",
                                "--inject-write-delay-ms", std::to_string(kWriteDelayMs), "--fsync",
                                "none", "--loop", std::to_string(kLoops)}),
              work.path()));
  const auto samples =
      test::monitorRun(p, socket, std::chrono::milliseconds(50), std::chrono::minutes(5));
  ASSERT_EQ(p.wait(std::chrono::minutes(2)), 0) << p.err();
  const std::string summary = p.out();
  const auto s = test::parseSummary(summary);
  ASSERT_TRUE(s) << summary;
  const std::uint64_t total = kRendered * kLoops;

  // Capture never stalled: every frame of the flight was delivered to the
  // pipeline or counted at its pool, and sets were dropped rather than waited
  // for (a capture that waited for the writer would drop nothing).
  test::expectCountersAddUp(*s, total, summary);
  EXPECT_GT(test::setsDroppedAfterPairing(*s), 0u) << summary;
  EXPECT_GT(s->noAlignedBuffer, 0u) << "the documented drop point\n" << summary;
  EXPECT_LT(s->written, total) << summary;
  EXPECT_GT(s->written, 0u) << summary;

  // Every written set is in the index, complete; nothing else is on disk.
  ASSERT_EQ(test::sessions(out).size(), 1u);
  const test::SessionCheck check =
      test::checkSession(*test::sessions(out).begin(), kWidth, kHeight);
  EXPECT_EQ(check.rows, s->written) << summary;
  EXPECT_EQ(check.unnamed, 0u);
  EXPECT_EQ(check.temporary, 0u);

  // Latency bound from the configuration: a set that got aligned buffers has
  // at most alignedSets - 1 sets ahead of it at the writer, each costing the
  // injected delay plus its write (allowed as much again: the margin), and it
  // waited at most the pairing wait (two frame periods) before the align stage.
  // The median set is within that bound. The p99 of a run this short (about
  // 60 sets written) is in effect its slowest set, which one stall of the
  // machine (page-cache writeback, descheduling) can hold up by a few hundred
  // ms: it is allowed twice the bound, 840 ms. Measured (the line printed
  // below): p99 201-222 ms in 28 runs at a load average of 2-8, 276-364 ms
  // in 7 beside stress-ng --cpu 2 --io 1 --vm 1 (load 15-17): 2.3x under
  // the allowance at worst. A writer queue that grew without bound (sets
  // waiting for the writer instead of being dropped) passes neither: with 64
  // aligned sets and a 64-deep writer queue (broken on purpose) p50 was
  // 2566 ms and p99 3272 ms, climbing towards the length of the run.
  const PipelinePlumbing defaults;  // what `alignd replay` runs with
  const double periodMs = 1000.0 / kRateFps;
  const double boundMs =
      static_cast<double>(defaults.alignedSets) * (kWriteDelayMs + kWriteDelayMs) + 2 * periodMs;
  EXPECT_LE(s->latencyP50Ms, boundMs) << summary;
  EXPECT_LE(s->latencyP99Ms, 2 * boundMs) << summary;
  ASSERT_FALSE(samples.empty()) << "the health socket never answered\n" << p.err();
  bool reported = false;
  double worstP50 = 0.0;
  double worstP99 = 0.0;
  for (const auto& sample : samples) {
    if (sample.latencySamples > 0) worstP50 = std::max(worstP50, sample.latencyP50Ms);
    if (sample.latencySamples > 0) worstP99 = std::max(worstP99, sample.latencyP99Ms);
    for (const auto& reason : sample.reasons) {
      reported = reported || reason.find("no free aligned buffer") != std::string::npos;
    }
  }
  EXPECT_LE(worstP50, boundMs) << "health latency_ms.p50 over the run";
  EXPECT_LE(worstP99, 2 * boundMs) << "health latency_ms.p99 over the run";
  EXPECT_TRUE(reported) << "health never named the drops in its reasons";
  std::printf(
      "written %llu of %llu; capture->written p50 %.1f ms, p99 %.1f ms (health worst %.1f), "
      "bound %.1f (p99: %.1f)\n",
      static_cast<unsigned long long>(s->written), static_cast<unsigned long long>(total),
      s->latencyP50Ms, s->latencyP99Ms, worstP99, boundMs, 2 * boundMs);
}

}  // namespace
}  // namespace alignd
