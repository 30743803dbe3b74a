#include "daemon/core/spsc_queue.h"

#include <sys/syscall.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdint>
#include <fstream>
#include <string>
#include <thread>

#include <gtest/gtest.h>

namespace alignd {
namespace {

TEST(SpscQueue, DropNewestRefusesBeyondCapacityAndCounts) {
  SpscQueue<int> q(3, OverflowPolicy::kDropNewest);
  using R = SpscQueue<int>::PushResult;
  EXPECT_EQ(q.push(1), R::kPushed);
  EXPECT_EQ(q.push(2), R::kPushed);
  EXPECT_EQ(q.push(3), R::kPushed);
  EXPECT_EQ(q.push(4), R::kDropped);
  EXPECT_EQ(q.push(5), R::kDropped);
  auto c = q.counters();
  EXPECT_EQ(c.pushed, 3u);
  EXPECT_EQ(c.dropped, 2u);
  EXPECT_EQ(c.depth, 3u);
  EXPECT_EQ(c.highWater, 3u);
  EXPECT_EQ(c.capacity, 3u);
  int v = 0;
  ASSERT_TRUE(q.tryPop(v));
  EXPECT_EQ(v, 1);  // FIFO; the newest, not the oldest, were dropped
  EXPECT_EQ(q.push(6), R::kPushed);
  ASSERT_TRUE(q.tryPop(v));
  EXPECT_EQ(v, 2);
  ASSERT_TRUE(q.tryPop(v));
  EXPECT_EQ(v, 3);
  ASSERT_TRUE(q.tryPop(v));
  EXPECT_EQ(v, 6);
  EXPECT_FALSE(q.tryPop(v));
  EXPECT_EQ(q.depth(), 0u);
}

// Waits (up to 10 s) until thread `tid` of this process sleeps (state S in
// /proc: a blocked push() sleeps on a futex). False if it never did or ended.
bool waitUntilSleeping(pid_t tid) {
  const std::string stat = "/proc/self/task/" + std::to_string(tid) + "/stat";
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(10);
  while (std::chrono::steady_clock::now() < deadline) {
    std::ifstream in(stat);
    if (!in) return false;  // the thread ended
    std::string line;
    std::getline(in, line);
    const auto close = line.rfind(')');  // the name may hold blanks
    if (close != std::string::npos && close + 2 < line.size() && line[close + 2] == 'S') {
      return true;
    }
    std::this_thread::yield();
  }
  return false;
}

// Waits (up to 10 s) until `value` reaches `at_least`.
bool waitUntilAtLeast(const std::atomic<int>& value, int at_least) {
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(10);
  while (value.load() < at_least) {
    if (std::chrono::steady_clock::now() >= deadline) return false;
    std::this_thread::yield();
  }
  return true;
}

// A push into a full kBlock queue returns only after the consumer freed a
// slot or the queue was closed: when push() returns, the producer checks that
// the event releasing it had already happened (no sleep decides it).
TEST(SpscQueue, BlockWaitsForSpaceAndCloseReleasesTheProducer) {
  SpscQueue<int> q(1, OverflowPolicy::kBlock);
  using R = SpscQueue<int>::PushResult;
  ASSERT_EQ(q.push(1), R::kPushed);
  std::atomic<pid_t> producerTid{0};
  std::atomic<int> releases{0};  // 1: the pop is under way; 2: close() is
  std::atomic<int> returned{0};  // push() calls of the producer that returned
  std::atomic<int> early{0};     // of them, before their release
  R first = R::kClosed, second = R::kPushed;
  std::thread producer([&] {
    producerTid = static_cast<pid_t>(::syscall(SYS_gettid));
    first = q.push(2);
    if (releases.load() < 1) early.fetch_add(1);
    returned = 1;
    second = q.push(3);
    if (releases.load() < 2) early.fetch_add(1);
    returned = 2;
  });
  while (producerTid.load() == 0) std::this_thread::yield();
  // The producer asleep in push(2). Not what decides the test (a slow start
  // only lets the push find the queue full later), but what makes it test
  // the wait.
  EXPECT_TRUE(waitUntilSleeping(producerTid.load())) << "push(2) did not wait";
  int v = 0;
  releases = 1;
  ASSERT_TRUE(q.tryPop(v));
  EXPECT_EQ(v, 1);
  // push(2) went in; push(3) waits on the full queue until close().
  EXPECT_TRUE(waitUntilAtLeast(returned, 1)) << "push(2) not released by the pop";
  EXPECT_TRUE(waitUntilSleeping(producerTid.load())) << "push(3) did not wait";
  releases = 2;
  q.close();
  producer.join();
  EXPECT_EQ(early.load(), 0) << "push into a full kBlock queue must wait";
  EXPECT_EQ(first, R::kPushed);
  EXPECT_EQ(second, R::kClosed);
  ASSERT_TRUE(q.tryPop(v));
  EXPECT_EQ(v, 2);
  EXPECT_FALSE(q.tryPop(v));
  EXPECT_EQ(q.counters().dropped, 0u);
}

TEST(SpscQueue, TwoThreadStressDeliversInOrderAndCountsEveryDrop) {
  // Producer pushes 0..N-1 without ever blocking; the consumer must see a
  // strictly increasing subsequence, and received + dropped == N.
  constexpr std::uint64_t kN = 200000;
  SpscQueue<std::uint64_t> q(8, OverflowPolicy::kDropNewest);
  std::atomic<bool> done{false};
  std::uint64_t received = 0;
  bool ordered = true;
  std::thread consumer([&] {
    std::uint64_t last = 0;
    bool first = true;
    std::uint64_t v = 0;
    for (;;) {
      if (q.tryPop(v)) {
        if (!first && v <= last) ordered = false;
        first = false;
        last = v;
        ++received;
      } else if (done.load(std::memory_order_acquire)) {
        if (!q.tryPop(v)) break;
        if (!first && v <= last) ordered = false;
        last = v;
        ++received;
      }
    }
  });
  for (std::uint64_t i = 0; i < kN; ++i) q.push(i);
  done.store(true, std::memory_order_release);
  consumer.join();
  const auto c = q.counters();
  EXPECT_TRUE(ordered);
  EXPECT_EQ(c.pushed, received);
  EXPECT_EQ(c.pushed + c.dropped, kN);
  EXPECT_LE(c.highWater, 8u);
}

TEST(SpscQueue, BlockingStressLosesNothing) {
  constexpr std::uint64_t kN = 100000;
  Wakeup wake;
  SpscQueue<std::uint64_t> q(4, OverflowPolicy::kBlock, &wake);
  std::uint64_t sum = 0, count = 0;
  std::thread consumer([&] {
    std::uint64_t v = 0;
    while (count < kN) {
      const auto seen = wake.epoch();
      if (q.tryPop(v)) {
        sum += v;
        ++count;
      } else {
        wake.waitFor(seen, std::chrono::milliseconds(50));
      }
    }
  });
  for (std::uint64_t i = 0; i < kN; ++i)
    ASSERT_EQ(q.push(i), SpscQueue<std::uint64_t>::PushResult::kPushed);
  consumer.join();
  EXPECT_EQ(count, kN);
  EXPECT_EQ(sum, kN * (kN - 1) / 2);
  EXPECT_EQ(q.counters().dropped, 0u);
}

}  // namespace
}  // namespace alignd
