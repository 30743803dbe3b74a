#include "daemon/telemetry/pose_history.h"

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <memory>
#include <new>
#include <numbers>
#include <random>
#include <thread>
#include <vector>

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include "daemon/telemetry/boot_clock.h"
#include "drivers/mavlink/mavlink_transport.h"
#include "tests/unit/telemetry/mavlink_frames.h"

// Counts the allocations of the thread that asks (the readers' promise).
// Not under the sanitizers, whose own allocators replace these.
namespace {
thread_local bool countAllocations = false;
thread_local int allocations = 0;
}  // namespace
#if !defined(__SANITIZE_THREAD__) && !defined(__SANITIZE_ADDRESS__)
extern "C" void* __libc_malloc(std::size_t);
extern "C" void __libc_free(void*);
void* operator new(std::size_t n) {
  if (countAllocations) ++allocations;
  if (void* p = __libc_malloc(n ? n : 1)) return p;
  throw std::bad_alloc();
}
void operator delete(void* p) noexcept {
  __libc_free(p);
}
void operator delete(void* p, std::size_t) noexcept {
  __libc_free(p);
}
#endif

namespace alignd {
namespace {

using mavlink::Message;
constexpr std::int64_t kMs = 1'000'000;

Message position(std::int64_t receiptNs, std::uint32_t bootMs, double latDeg, double lonDeg,
                 double relM) {
  mavlink::GlobalPositionInt p;
  p.timeBootMs = bootMs;
  p.lat = static_cast<std::int32_t>(std::lround(latDeg * 1e7));
  p.lon = static_cast<std::int32_t>(std::lround(lonDeg * 1e7));
  p.alt = static_cast<std::int32_t>(std::lround((relM + 400) * 1000));
  p.relativeAlt = static_cast<std::int32_t>(std::lround(relM * 1000));
  p.vx = 1500;
  Message m;
  m.receiptNs = receiptNs;
  m.payload = p;
  return m;
}

Message attitude(std::int64_t receiptNs, std::uint32_t bootMs, float roll, float yaw) {
  mavlink::Attitude a;
  a.timeBootMs = bootMs;
  a.roll = roll;
  a.yaw = yaw;
  Message m;
  m.receiptNs = receiptNs;
  m.payload = a;
  return m;
}

// The link of the ArduPilot log: position every 240 ms by boot time,
// delivered four at a time within 30 ms, then nothing for about a second.
std::int64_t burstyReceipt(std::uint32_t i, std::int64_t offsetNs, std::mt19937& rng) {
  const std::uint32_t burst = i / 4;
  const std::int64_t burstEnd = offsetNs + (std::int64_t{burst} * 4 + 3) * 240 * kMs;
  std::uniform_int_distribution<int> jitter(0, 10);
  return burstEnd + (2 + jitter(rng) + static_cast<int>(i % 4) * 8) * kMs;
}

TEST(BootClock, MinimumOfReceiptMinusBootOverTheWindow) {
  const std::int64_t offset = 5'000'000'000'123;
  std::mt19937 rng(1);
  BootClock clock(20'000 * kMs);
  for (std::uint32_t i = 0; i < 400; ++i) {
    const std::int64_t boot = std::int64_t{i} * 240 * kMs;
    clock.observe(burstyReceipt(i, offset, rng), boot);
  }
  // The last packet of a burst waited least: 2..12 ms + 24 ms, never less than 26 ms.
  EXPECT_GE(clock.offsetNs() - offset, 26 * kMs);
  EXPECT_LE(clock.offsetNs() - offset, 36 * kMs);
  EXPECT_EQ(clock.toHost(1000 * kMs), 1000 * kMs + clock.offsetNs());
}

TEST(BootClock, FollowsDriftAndStartsAgainAfterAReboot) {
  BootClock clock(2'000 * kMs);
  for (std::int64_t i = 0; i < 1000; ++i)
    clock.observe(i * 20 * kMs + 7 * kMs + i * 1000, i * 20 * kMs);
  // 1 µs per packet of drift: the window's oldest packet (2 s = 100 packets back) is the least.
  EXPECT_NEAR(static_cast<double>(clock.offsetNs()), 7e6 + 900 * 1000.0, 2000.0);
  clock.observe(1000 * 20 * kMs, 50 * kMs);  // the autopilot rebooted
  EXPECT_EQ(clock.resets(), 1u);
  EXPECT_EQ(clock.offsetNs(), 1000 * 20 * kMs - 50 * kMs);
}

TEST(PoseHistory, InterpolatesAtTheSamplesOwnBootTimesNotTheirReceipt) {
  const std::int64_t offset = 3'000'000'000'000;
  std::mt19937 rng(2);
  PoseHistory history;
  for (std::uint32_t i = 0; i < 40; ++i) {
    const std::uint32_t bootMs = i * 240;
    const std::int64_t receipt = burstyReceipt(i, offset, rng);
    history.onMessage(position(receipt, bootMs, 47.0 + i * 1e-5, 8.0 - i * 1e-5, 10.0 + i));
    history.onMessage(attitude(receipt, bootMs, 0.01f * static_cast<float>(i), 0.0f));
  }
  const std::int64_t mapped = history.stats().clockOffsetNs.load();
  ASSERT_GE(mapped - offset, 26 * kMs);
  // Half way between samples 10 and 11 by boot time.
  const std::int64_t query = (10 * 240 + 120) * kMs + mapped;
  const Pose pose = history.poseAt(query);
  ASSERT_TRUE(pose.hasPosition);
  ASSERT_TRUE(pose.hasAttitude);
  EXPECT_NEAR(pose.latDeg, 47.0 + 10.5e-5, 1e-9);
  EXPECT_NEAR(pose.lonDeg, 8.0 - 10.5e-5, 1e-9);
  EXPECT_NEAR(pose.altRelativeM, 20.5, 1e-6);
  EXPECT_NEAR(pose.altMslM, 420.5, 1e-6);
  EXPECT_NEAR(pose.velocityNorthMs, 15.0, 1e-6);
  EXPECT_NEAR(pose.rollRad, 0.105, 1e-6);
  EXPECT_EQ(pose.positionAgeNs, 120 * kMs);
  // Past the newest sample: held, with its age.
  const Pose late = history.poseAt(39 * 240 * kMs + mapped + 500 * kMs);
  EXPECT_NEAR(late.latDeg, 47.0 + 39e-5, 1e-9);
  EXPECT_EQ(late.positionAgeNs, 500 * kMs);
  EXPECT_EQ(history.lastSampleAgeNs(39 * 240 * kMs + mapped + 500 * kMs), 500 * kMs);
  // Before the oldest: nothing.
  EXPECT_FALSE(history.poseAt(mapped - kMs).hasPosition);
}

TEST(PoseHistory, YawInterpolatesAcrossTheWrap) {
  PoseHistory history;
  history.onMessage(attitude(1000 * kMs, 0, 0, 3.1f));
  history.onMessage(attitude(1100 * kMs, 100, 0, -3.1f));
  const double yaw = history.poseAt(1050 * kMs).yawRad;
  EXPECT_NEAR(std::abs(yaw), std::numbers::pi, 1e-6);
}

TEST(PoseHistory, HeightsFromEachSourceAndTheOnesSetAside) {
  PoseHistory history;
  mavlink::DistanceSensor d;
  d.minDistance = 20;
  d.maxDistance = 4000;
  d.orientation = mavlink::kOrientationDownward;
  Message m;
  for (std::uint32_t i = 0; i < 3; ++i) {
    d.timeBootMs = i * 100;
    d.currentDistance = static_cast<std::uint16_t>(1000 + 100 * i);
    m.receiptNs = (i * 100 + 5) * kMs;
    m.payload = d;
    history.onMessage(m);
  }
  d.orientation = 0;  // forward
  m.payload = d;
  history.onMessage(m);
  d.orientation = mavlink::kOrientationDownward;
  d.currentDistance = 5000;  // beyond max
  m.payload = d;
  history.onMessage(m);
  mavlink::Altitude alt;
  alt.timeUs = 150'000;
  alt.bottomClearance = 12.5f;
  m.payload = alt;
  history.onMessage(m);
  mavlink::TerrainReport terrain;
  terrain.currentHeight = 11.0f;
  m.receiptNs = 205 * kMs;
  m.payload = terrain;
  history.onMessage(m);
  const Pose pose = history.poseAt(255 * kMs);  // boot 250 ms
  ASSERT_TRUE(pose.hasRangefinder);
  EXPECT_NEAR(pose.rangefinderM, 12.0, 1e-9);
  EXPECT_EQ(pose.rangefinderAgeNs, 50 * kMs);
  ASSERT_TRUE(pose.hasBottomClearance);
  EXPECT_NEAR(pose.bottomClearanceM, 12.5, 1e-6);
  ASSERT_TRUE(pose.hasTerrainHeight);
  EXPECT_NEAR(pose.terrainHeightM, 11.0, 1e-6);
  EXPECT_EQ(history.stats().notDownward.load(), 1u);
  EXPECT_EQ(history.stats().rangefinderOutOfRange.load(), 1u);
}

TEST(PoseHistory, AutopilotUtcAndItsDifferenceToTheHost) {
  PoseHistory::Options options;
  options.receiptIsUtc = true;  // as read from a .tlog
  PoseHistory history(options);
  const std::int64_t hostUtcNs = 1'700'000'000'000'000'000;
  history.onMessage(position(hostUtcNs + 3 * kMs, 1000, 47, 8, 10));
  mavlink::SystemTime s;
  s.timeBootMs = 1000;
  s.timeUnixUs = 1'700'000'015'000'000;  // 15 s ahead, as in the log
  Message m;
  m.receiptNs = hostUtcNs + 3 * kMs;
  m.payload = s;
  history.onMessage(m);
  const AutopilotUtc utc = history.utc();
  ASSERT_TRUE(utc.valid);
  EXPECT_EQ(utc.bootNs, 1000 * kMs);
  EXPECT_EQ(utc.minusHostUs, 15'000'000 - 3'000);
}

// Times no clock can have (found by the fuzzer: the arithmetic overflowed).
TEST(PoseHistory, ImplausibleUtcTimesAreSetAside) {
  PoseHistory history;
  history.onMessage(position(1000 * kMs, 1000, 47, 8, 10));
  mavlink::SystemTime s;
  s.timeBootMs = 1000;
  s.timeUnixUs = UINT64_MAX;
  Message m;
  m.receiptNs = 1000 * kMs;
  m.payload = s;
  history.onMessage(m);
  EXPECT_FALSE(history.utc().valid);
  s.timeUnixUs = 1'700'000'000'000'000;
  m.payload = s;
  history.onMessage(m);
  ASSERT_TRUE(history.utc().valid);
  mavlink::Altitude alt;
  alt.bottomClearance = 10;
  for (std::uint64_t t : {UINT64_MAX, std::uint64_t{68950219149423656},
                          std::uint64_t{1'700'000'000'000'000 + 2 * 86'400'000'000}}) {
    alt.timeUs = t;
    m.payload = alt;
    history.onMessage(m);
  }
  EXPECT_EQ(history.stats().untimed.load(), 4u);
  EXPECT_EQ(history.stats().bottomClearance.load(), 0u);
  alt.timeUs = 1'700'000'000'500'000;  // 0.5 s after SYSTEM_TIME: boot 1.5 s
  m.payload = alt;
  history.onMessage(m);
  const Pose pose = history.poseAt(1500 * kMs);
  ASSERT_TRUE(pose.hasBottomClearance);
  EXPECT_EQ(pose.bottomClearanceAgeNs, 0);
}

TEST(PoseHistory, ReadersSeeWholeSamplesWhileTheWriterRunsAndNeverAllocate) {
  PoseHistory history;
  std::atomic<bool> done{false};
  std::atomic<std::uint32_t> written{0};
  constexpr std::uint32_t kSamples = 20'000;
  std::thread writer([&] {
    for (std::uint32_t i = 1; i <= kSamples; ++i) {
      // lat and lon and roll all encode the same i: a torn read would mix two.
      history.onMessage(position(std::int64_t{i} * kMs, i, i * 1e-4, -(i * 1e-4), i * 0.01));
      history.onMessage(attitude(std::int64_t{i} * kMs, i, static_cast<float>(i * 1e-4), 0));
      written.store(i, std::memory_order_relaxed);
      // About the 50 Hz of a real link would take minutes: 100 µs per 8 samples.
      if (i % 8 == 0) std::this_thread::sleep_for(std::chrono::microseconds(100));
    }
    done.store(true);
  });
  std::vector<std::thread> readers;
  std::atomic<int> bad{0}, readerAllocations{0};
  std::atomic<std::uint64_t> reads{0};
  for (int r = 0; r < 2; ++r) {
    readers.emplace_back([&, r] {
      countAllocations = true;
      std::mt19937 rng(static_cast<unsigned>(r));
      while (!done.load()) {
        const std::uint32_t w = written.load(std::memory_order_relaxed);
        if (w < 2) continue;
        std::uniform_int_distribution<std::uint32_t> pick(w > 200 ? w - 200 : 1, w);
        const std::uint32_t i = pick(rng);
        const Pose p = history.poseAt(std::int64_t{i} * kMs);  // offset is 0 here
        if (!p.hasPosition) continue;
        const double k = p.latDeg / 1e-4;
        if (std::abs(k + p.lonDeg / 1e-4) > 1e-6 || std::abs(k * 0.01 - p.altRelativeM) > 1e-6) {
          bad.fetch_add(1);
        }
        // At a sample's own time: that sample, exactly.
        if (std::abs(k - i) > 1e-6 || (p.hasAttitude && std::abs(p.rollRad - p.latDeg) > 1e-6)) {
          bad.fetch_add(1);
        }
        reads.fetch_add(1, std::memory_order_relaxed);
      }
      readerAllocations.fetch_add(allocations);
    });
  }
  writer.join();
  for (auto& t : readers) t.join();
  EXPECT_EQ(bad.load(), 0);
  EXPECT_EQ(readerAllocations.load(), 0);
  EXPECT_GT(reads.load(), 0u);
  EXPECT_EQ(history.stats().positions.load(), kSamples);
}

// The telemetry thread's promise: after start, no allocation per packet, from
// the socket through the parser into the history. The sink turns counting on
// on the transport's thread at the first message and publishes the count.
TEST(PoseHistory, TransportParserAndHistoryAllocateNothingPerPacket) {
  struct Counting : mavlink::MessageSink {
    void onMessage(const mavlink::Message& m) override {
      if (!countAllocations) {
        countAllocations = true;
        allocations = 0;
      }
      history.onMessage(m);
      seen.fetch_add(1, std::memory_order_relaxed);
      counted.store(allocations, std::memory_order_release);
    }
    PoseHistory history;
    std::atomic<int> seen{0}, counted{0};
  };
  auto sink = std::make_unique<Counting>();
  mavlink::Transport transport(mavlink::parseEndpoint("udp:127.0.0.1:0"));
  transport.start(*sink);
  const int fd = socket(AF_INET, SOCK_DGRAM, 0);
  sockaddr_in to{};
  to.sin_family = AF_INET;
  to.sin_port = htons(static_cast<std::uint16_t>(transport.boundPort()));
  inet_pton(AF_INET, "127.0.0.1", &to.sin_addr);
  int sent = 0;
  const auto send = [&](const std::vector<std::uint8_t>& f) {
    sendto(fd, f.data(), f.size(), 0, reinterpret_cast<sockaddr*>(&to), sizeof to);
    ++sent;
    // Paced: every datagram is read, none dropped.
    while (sink->seen.load() < sent) std::this_thread::yield();
  };
  using namespace mavlink::test;
  send(frame(0, heartbeatPayload()));
  for (std::uint32_t i = 0; i < 500; ++i) {
    const std::uint32_t t = 1000 + 20 * i;
    send(frame(33, positionPayload(t, 473977418, 85455939, 500000, 40000)));
    send(frame(30, attitudePayload(t, 0.1f, 0.2f, 0.3f), {.sign = i % 3 == 0}));
    send(frame(132, distancePayload(t, 1234), {.version = 1}));
  }
  transport.stop();
  close(fd);
  EXPECT_EQ(sink->seen.load(), 1501);
#if !defined(__SANITIZE_THREAD__) && !defined(__SANITIZE_ADDRESS__)
  EXPECT_EQ(sink->counted.load(), 0);
#endif
}

}  // namespace
}  // namespace alignd
