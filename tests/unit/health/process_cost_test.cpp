// ProcessCostMeter against this test process's own /proc/self: threads named
// with pthread_setname_np that burn CPU or sleep, memory that is touched; and
// against stat files written here for what /proc may hold.
#include "daemon/health/process_cost.h"

#include <pthread.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <memory>
#include <mutex>
#include <string>
#include <thread>

#include <gtest/gtest.h>

#include "daemon/core/clock.h"

namespace alignd {
namespace {

using namespace std::chrono_literals;

const ThreadCost* threadNamed(const ProcessCost& cost, const std::string& name) {
  for (const ThreadCost& t : cost.threads) {
    if (t.name == name) return &t;
  }
  return nullptr;
}

// A thread with a name that either spins until told to stop or waits.
class NamedThread {
 public:
  NamedThread(const char* name, bool spin) : spin_(spin) {
    thread_ = std::thread([this, name] {
      pthread_setname_np(pthread_self(), name);
      {
        std::lock_guard lock(mutex_);
        named_ = true;
      }
      wake_.notify_all();
      if (spin_) {
        volatile std::uint64_t x = 0;
        while (!stop_.load(std::memory_order_relaxed)) {
          for (int i = 0; i < 100'000; ++i) x = x + 1;
          timespec ts{};
          clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
          cpuNs_.store(static_cast<std::int64_t>(ts.tv_sec) * 1'000'000'000 + ts.tv_nsec,
                       std::memory_order_relaxed);
        }
      } else {
        std::unique_lock lock(mutex_);
        wake_.wait(lock, [this] { return stop_.load(); });
      }
    });
    std::unique_lock lock(mutex_);
    wake_.wait(lock, [this] { return named_; });
  }
  // The CPU time the thread has used, as it measures it itself (spin only).
  std::int64_t cpuNs() const { return cpuNs_.load(std::memory_order_relaxed); }
  ~NamedThread() {
    {
      std::lock_guard lock(mutex_);
      stop_.store(true);
    }
    wake_.notify_all();
    thread_.join();
  }

 private:
  const bool spin_;
  std::atomic<bool> stop_{false};
  std::atomic<std::int64_t> cpuNs_{0};
  std::mutex mutex_;
  std::condition_variable wake_;
  bool named_ = false;
  std::thread thread_;
};

TEST(ProcessCost, AThreadThatWorksGrowsAndOneThatWaitsDoesNot) {
  ProcessCostMeter meter("/proc/self", 0);
  NamedThread idle("cost-idle", false);
  const ProcessCost before = meter.sample(monotonicNs());
  ASSERT_TRUE(before.error.empty()) << before.error;
  EXPECT_EQ(before.windowS, 0.0);  // nothing to take a rate over yet
  ASSERT_NE(threadNamed(before, "cost-idle"), nullptr);
  const double idleBefore = threadNamed(before, "cost-idle")->cpuS;
  {
    NamedThread spin("cost-spin", true);
    // However loaded the machine: until the thread has used 300 ms of CPU by
    // its own clock.
    const auto deadline = std::chrono::steady_clock::now() + 60s;
    while (spin.cpuNs() < 300'000'000 && std::chrono::steady_clock::now() < deadline) {
      std::this_thread::sleep_for(10ms);
    }
    ASSERT_GE(spin.cpuNs(), 300'000'000);
    const ProcessCost during = meter.sample(monotonicNs());
    ASSERT_TRUE(during.error.empty()) << during.error;
    const ThreadCost* s = threadNamed(during, "cost-spin");
    ASSERT_NE(s, nullptr);
    EXPECT_GT(s->tid, 0);
    // Started within the window: its whole CPU time falls in it (kernel
    // accounting in clock ticks of 1/CLK_TCK s).
    EXPECT_GE(s->cpuS, 0.25);
    EXPECT_NEAR(s->cpuPercent, 100.0 * s->cpuS / during.windowS, 1e-6);
    EXPECT_GT(s->cpuPercent, 0.0);
    EXPECT_LE(s->cpuPercent, 101.0);
    const ThreadCost* i = threadNamed(during, "cost-idle");
    ASSERT_NE(i, nullptr);
    EXPECT_LE(i->cpuS - idleBefore, 0.02);
    EXPECT_LT(i->cpuPercent, s->cpuPercent / 10);
    // The process's CPU holds at least the spinning thread's (the process and
    // each thread are rounded to ticks on their own).
    EXPECT_GE(during.cpuS - before.cpuS, s->cpuS - 0.05);
  }
  // The spinning thread has ended: it is gone from the next sample.
  const ProcessCost after = meter.sample(monotonicNs());
  EXPECT_EQ(threadNamed(after, "cost-spin"), nullptr);
  EXPECT_NE(threadNamed(after, "cost-idle"), nullptr);
}

TEST(ProcessCost, ResidentMemoryFollowsTouchedPages) {
  ProcessCostMeter meter("/proc/self", 0);
  const std::uint64_t before = meter.sample(monotonicNs()).rssBytes;
  EXPECT_GT(before, 0u);
  constexpr std::size_t kBytes = 64u << 20;
  auto block = std::make_unique<char[]>(kBytes);
  std::memset(block.get(), 1, kBytes);  // resident only once touched
  const ProcessCost grown = meter.sample(monotonicNs());
  EXPECT_GE(grown.rssBytes, before + kBytes * 9 / 10);
  EXPECT_EQ(block[kBytes - 1], 1);
}

TEST(ProcessCost, ASecondCallWithinTheIntervalReturnsTheSameSample) {
  ProcessCostMeter meter("/proc/self", 1'000'000'000);
  const std::int64_t t0 = monotonicNs();
  meter.sample(t0);
  const ProcessCost first = meter.sample(t0 + 1'500'000'000);
  EXPECT_NEAR(first.windowS, 1.5, 1e-9);
  const ProcessCost soon = meter.sample(t0 + 1'900'000'000);  // 0.4 s later: no new window
  EXPECT_EQ(soon.windowS, first.windowS);
  EXPECT_EQ(soon.cpuS, first.cpuS);
  const ProcessCost later = meter.sample(t0 + 2'600'000'000);
  EXPECT_NEAR(later.windowS, 1.1, 1e-9);
}

class ProcessCostFiles : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = std::filesystem::temp_directory_path() /
           ("alignd-cost-" + std::to_string(getpid()) + "-" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    std::filesystem::remove_all(dir_);
    std::filesystem::create_directories(dir_ / "task");
  }
  void TearDown() override { std::filesystem::remove_all(dir_); }
  static void write(const std::filesystem::path& path, const std::string& text) {
    std::ofstream(path) << text;
  }
  // A stat line with utime, stime and rss at their fields (14, 15, 24).
  static std::string stat(const std::string& comm, int utime, int stime, int rss) {
    std::string line = "77 (" + comm + ") S";
    for (int field = 4; field <= 52; ++field) {
      const int v = field == 14 ? utime : field == 15 ? stime : field == 24 ? rss : field;
      line += " " + std::to_string(v);
    }
    return line + "\n";
  }
  std::filesystem::path dir_;
};

TEST_F(ProcessCostFiles, ANameWithSpacesAndParenthesesIsParsedFromTheLastOne) {
  const long tick = sysconf(_SC_CLK_TCK);
  const long page = sysconf(_SC_PAGESIZE);
  write(dir_ / "stat", stat("alignd", 0, 0, 10));
  std::filesystem::create_directories(dir_ / "task" / "78");
  write(dir_ / "task" / "78" / "stat", stat("a) (b c", 0, 0, 10));
  write(dir_ / "task" / "78" / "comm", "a) (b c\n");
  ProcessCostMeter meter(dir_, 0);
  meter.sample(0);
  write(dir_ / "stat", stat("alignd", 3 * tick, tick, 10));
  write(dir_ / "task" / "78" / "stat", stat("a) (b c", tick, tick, 10));
  const ProcessCost cost = meter.sample(2'000'000'000);
  ASSERT_TRUE(cost.error.empty()) << cost.error;
  EXPECT_DOUBLE_EQ(cost.cpuS, 4.0);
  EXPECT_DOUBLE_EQ(cost.cpuPercent, 200.0);  // 4 s of CPU in 2 s: two cores
  EXPECT_EQ(cost.rssBytes, static_cast<std::uint64_t>(10 * page));
  ASSERT_EQ(cost.threads.size(), 1u);
  EXPECT_EQ(cost.threads[0].tid, 78);
  EXPECT_EQ(cost.threads[0].name, "a) (b c");
  EXPECT_DOUBLE_EQ(cost.threads[0].cpuS, 2.0);
  EXPECT_DOUBLE_EQ(cost.threads[0].cpuPercent, 100.0);
  const nlohmann::json doc = toJson(cost);
  EXPECT_EQ(doc["threads"][0]["name"], "a) (b c");
  EXPECT_EQ(doc["rss_bytes"], 10 * page);
  EXPECT_DOUBLE_EQ(doc["window_s"].get<double>(), 2.0);
}

TEST_F(ProcessCostFiles, AnUnreadableOrTruncatedStatIsAnErrorNamingTheFile) {
  ProcessCostMeter missing(dir_ / "nope", 0);
  const ProcessCost a = missing.sample(0);
  EXPECT_NE(a.error.find((dir_ / "nope" / "stat").string()), std::string::npos) << a.error;
  EXPECT_NE(a.error.find("cannot be read"), std::string::npos) << a.error;
  EXPECT_EQ(toJson(a)["error"], a.error);

  write(dir_ / "stat", "77 (alignd) S 1 2 3\n");
  ProcessCostMeter truncated(dir_, 0);
  const ProcessCost b = truncated.sample(0);
  EXPECT_NE(b.error.find("not a stat line"), std::string::npos) << b.error;
  // Readable again: the next sample is whole.
  write(dir_ / "stat", stat("alignd", 1, 1, 1));
  EXPECT_TRUE(truncated.sample(1).error.empty());
}

TEST_F(ProcessCostFiles, AThreadWithoutItsFilesIsLeftOut) {
  write(dir_ / "stat", stat("alignd", 1, 1, 1));
  std::filesystem::create_directories(dir_ / "task" / "80");  // ended: no stat, no comm
  std::filesystem::create_directories(dir_ / "task" / "81");
  write(dir_ / "task" / "81" / "stat", stat("w", 1, 1, 1));
  write(dir_ / "task" / "81" / "comm", "alignd-writer\n");
  ProcessCostMeter meter(dir_, 0);
  const ProcessCost cost = meter.sample(0);
  ASSERT_EQ(cost.threads.size(), 1u);
  EXPECT_EQ(cost.threads[0].name, "alignd-writer");
}

}  // namespace
}  // namespace alignd
