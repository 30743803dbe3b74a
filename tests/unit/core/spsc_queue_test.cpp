#include "daemon/core/spsc_queue.h"

#include <atomic>
#include <cstdint>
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

TEST(SpscQueue, BlockWaitsForSpaceAndCloseReleasesTheProducer) {
  SpscQueue<int> q(1, OverflowPolicy::kBlock);
  using R = SpscQueue<int>::PushResult;
  ASSERT_EQ(q.push(1), R::kPushed);
  std::atomic<bool> returned{false};
  R result = R::kPushed;
  std::thread producer([&] {
    result = q.push(2);
    returned = true;
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(20));
  EXPECT_FALSE(returned.load()) << "push into a full kBlock queue must wait";
  q.close();
  producer.join();
  EXPECT_EQ(result, R::kClosed);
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
