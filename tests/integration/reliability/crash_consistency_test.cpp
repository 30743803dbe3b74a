// Crash consistency: the real alignd replay is killed with SIGKILL at random
// moments of a recording. After each kill the session on disk is consistent
// (see checkSession) and the next start opens a new session without changing a
// byte of the earlier ones.

#include <gtest/gtest.h>
#include <signal.h>

#include <chrono>
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <map>
#include <random>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "tests/integration/reliability/reliability_support.h"
#include "tests/support/process.h"

namespace alignd {
namespace {

namespace fs = std::filesystem;
using test::TempDir;

constexpr int kWidth = 640;
constexpr int kHeight = 512;
constexpr int kFrames = 24;
constexpr int kRateFps = 10;  // ~2.4 s per recording
constexpr int kKills = 20;

fs::path flight() {
  static const fs::path dir = test::cachedFlight(
      {"--frames", std::to_string(kFrames), "--altitude", "80", "--width", std::to_string(kWidth),
       "--height", std::to_string(kHeight), "--supersample", "1", "--seed", "11"});
  return dir;
}

// Path (relative to `dir`) -> size and modification time of every regular
// file under it: after each kill, a change to an earlier session is caught by
// this (cheap) listing; the bytes of every earlier session are compared once,
// after the last run.
std::map<std::string, std::pair<std::uintmax_t, fs::file_time_type>> listing(const fs::path& dir) {
  std::map<std::string, std::pair<std::uintmax_t, fs::file_time_type>> files;
  for (const auto& e : fs::recursive_directory_iterator(dir)) {
    if (!e.is_regular_file()) continue;
    files[fs::relative(e.path(), dir).string()] = {e.file_size(), e.last_write_time()};
  }
  return files;
}

std::vector<std::string> replayArgs(const fs::path& out, const std::string& fsync) {
  const fs::path f = flight();
  return {test::alignd(),  "replay",
          "--calibration", (f / "calibration.yml").string(),
          "--camera",      (f / "cam0").string(),
          "--camera",      (f / "cam1").string(),
          "--out",         out.string(),
          "--altitude",    "80",
          "--rate",        std::to_string(kRateFps),
          "--min-free-mb", "0",
          "--fsync",       fsync};
}

TEST(CrashConsistency, SigkillAtRandomMomentsLeavesEverySessionReadableAndUntouched) {
  // ALIGND_TEST_SEED replays a failing sequence.
  const char* seedEnv = std::getenv("ALIGND_TEST_SEED");
  const unsigned seed = seedEnv != nullptr
                            ? static_cast<unsigned>(std::strtoul(seedEnv, nullptr, 10))
                            : std::random_device{}();
  std::printf("crash consistency seed: %u (ALIGND_TEST_SEED=%u reruns it)\n", seed, seed);
  RecordProperty("seed", std::to_string(seed));
  std::mt19937 rng(seed);
  // From "before the first set" to "near the end of the recording".
  std::uniform_int_distribution<int> killAfterMs(0, kFrames * 1000 / kRateFps - 200);
  const std::vector<std::string> policies = {"none", "index", "every_frame"};

  TempDir out("alignd-crash");
  TempDir logs("alignd-crash-logs");
  std::map<fs::path, std::map<std::string, std::string>> before;  // earlier sessions' bytes
  std::map<fs::path, std::map<std::string, std::pair<std::uintmax_t, fs::file_time_type>>> listed;
  std::size_t totalRows = 0, killedWithRows = 0;
  for (int i = 0; i < kKills; ++i) {
    const int delayMs = killAfterMs(rng);
    const std::string policy = policies[static_cast<std::size_t>(i) % policies.size()];
    SCOPED_TRACE("kill " + std::to_string(i) + " after " + std::to_string(delayMs) +
                 " ms, --fsync " + policy + ", seed " + std::to_string(seed));
    const auto sessionsBefore = test::sessions(out.path());
    test::Process p;
    ASSERT_TRUE(p.start(replayArgs(out.path(), policy), logs.path()));
    std::this_thread::sleep_for(std::chrono::milliseconds(delayMs));
    ASSERT_TRUE(p.running()) << "alignd ended before the kill (" << p.wait(std::chrono::seconds(1))
                             << "): " << p.out() << p.err();
    p.signal(SIGKILL);
    ASSERT_EQ(p.wait(std::chrono::seconds(30)), 128 + SIGKILL);

    // At most one new session, and it is consistent.
    const auto sessionsAfter = test::sessions(out.path());
    ASSERT_GE(sessionsAfter.size(), sessionsBefore.size());
    ASSERT_LE(sessionsAfter.size(), sessionsBefore.size() + 1);
    for (const fs::path& s : sessionsAfter) {
      if (sessionsBefore.count(s) != 0) continue;
      const test::SessionCheck c = test::checkSession(s, kWidth, kHeight);
      totalRows += c.rows;
      killedWithRows += c.rows > 0 ? 1 : 0;
      before[s] = test::snapshot(s);
      listed[s] = listing(s);
    }
    // The earlier sessions' files are what they were (sizes and times here,
    // bytes after the last run).
    for (const auto& [s, files] : listed) {
      if (sessionsBefore.count(s) == 0) continue;
      EXPECT_EQ(listing(s), files) << s << " changed after a later start";
    }
  }
  // The kills landed during recording, not only before the first set.
  std::printf("%d kills: %zu sessions with rows, %zu rows in all\n", kKills, killedWithRows,
              totalRows);
  EXPECT_GT(killedWithRows, 0u);

  // A final, complete run opens yet another session and leaves the others as they were.
  const auto sessionsBefore = test::sessions(out.path());
  const test::RunResult r = test::run(replayArgs(out.path(), "index"));
  ASSERT_EQ(r.code, 0) << r.err;
  const auto sessionsAfter = test::sessions(out.path());
  ASSERT_EQ(sessionsAfter.size(), sessionsBefore.size() + 1);
  for (const fs::path& s : sessionsAfter) {
    if (sessionsBefore.count(s) != 0) {
      EXPECT_EQ(test::snapshot(s), before[s]) << s;
      continue;
    }
    const test::SessionCheck c = test::checkSession(s, kWidth, kHeight);
    EXPECT_EQ(c.rows, static_cast<std::size_t>(kFrames));
    EXPECT_EQ(c.unnamed, 0u);
    EXPECT_EQ(c.temporary, 0u);
  }
}

}  // namespace
}  // namespace alignd
