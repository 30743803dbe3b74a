#include "daemon/health/watchdog_policy.h"

#include <chrono>
#include <cstdint>
#include <thread>

#include <gtest/gtest.h>

namespace alignd {
namespace {

using std::chrono::milliseconds;
using std::chrono::seconds;

constexpr std::int64_t kSec = 1'000'000'000;

TEST(WatchdogPolicy, PingsWhilePairsFlowAndWithholdsWhenTheyStop) {
  WatchdogPolicy policy(seconds(10), 0);
  policy.onPairWritten(1 * kSec);
  EXPECT_TRUE(policy.shouldPing(2 * kSec));
  policy.onPairWritten(5 * kSec);
  EXPECT_TRUE(policy.shouldPing(14 * kSec));
  EXPECT_TRUE(policy.shouldPing(15 * kSec));  // exactly the limit still counts
  EXPECT_FALSE(policy.shouldPing(15 * kSec + 1));
  EXPECT_FALSE(policy.shouldPing(60 * kSec));
  EXPECT_EQ(policy.stalledNs(60 * kSec), 55 * kSec);
  // Pairs again: pinging again.
  policy.onPairWritten(61 * kSec);
  EXPECT_TRUE(policy.shouldPing(62 * kSec));
  EXPECT_EQ(policy.pings(), 4u);
  EXPECT_EQ(policy.withheld(), 2u);
}

TEST(WatchdogPolicy, StartupHasOneStallLimitOfGraceNotForever) {
  WatchdogPolicy policy(seconds(3), 100 * kSec);
  EXPECT_TRUE(policy.shouldPing(101 * kSec));
  EXPECT_TRUE(policy.shouldPing(103 * kSec));
  EXPECT_FALSE(policy.shouldPing(104 * kSec));  // no pair ever came: stop pinging
}

TEST(WatchdogPolicy, ArmRestartsTheGrace) {
  WatchdogPolicy policy(seconds(3), 0);
  EXPECT_FALSE(policy.shouldPing(10 * kSec));
  policy.arm(10 * kSec);
  EXPECT_TRUE(policy.shouldPing(12 * kSec));
  EXPECT_FALSE(policy.shouldPing(14 * kSec));
}

TEST(WatchdogPolicy, ALateOlderTimestampDoesNotMoveTheLastPairBack) {
  WatchdogPolicy policy(seconds(1), 0);
  policy.onPairWritten(50 * kSec);
  policy.onPairWritten(40 * kSec);  // taken earlier on another thread, stored later
  EXPECT_EQ(policy.lastPairNs(), 50 * kSec);
  EXPECT_TRUE(policy.shouldPing(51 * kSec));
  // A pair stamped after "now" (clock read before the store) is fresh, not negative age.
  EXPECT_EQ(policy.stalledNs(49 * kSec), 0);
  EXPECT_TRUE(policy.shouldPing(49 * kSec));
}

TEST(WatchdogPolicy, PingPeriodIsAThirdOfTheInterval) {
  EXPECT_EQ(WatchdogPolicy::pingPeriod(seconds(9)), seconds(3));
  EXPECT_EQ(WatchdogPolicy::pingPeriod(milliseconds(10'000)),
            std::chrono::nanoseconds(3'333'333'333));
}

TEST(WatchdogPolicy, ConcurrentWritersAndThePeriodicCheckKeepTheNewestPair) {
  WatchdogPolicy policy(seconds(1), 0);
  constexpr std::int64_t kPairs = 200'000;
  // Two writers with interleaved, each increasing, timestamps; one checker.
  std::thread a([&] {
    for (std::int64_t i = 0; i < kPairs; ++i) policy.onPairWritten(2 * i);
  });
  std::thread b([&] {
    for (std::int64_t i = 0; i < kPairs; ++i) policy.onPairWritten(2 * i + 1);
  });
  std::int64_t previous = 0;
  bool monotonic = true;
  for (int i = 0; i < 100'000; ++i) {
    const std::int64_t seen = policy.lastPairNs();
    monotonic = monotonic && seen >= previous;
    previous = seen;
    (void)policy.shouldPing(seen);
  }
  a.join();
  b.join();
  EXPECT_TRUE(monotonic);
  EXPECT_EQ(policy.lastPairNs(), 2 * kPairs - 1);
}

}  // namespace
}  // namespace alignd
