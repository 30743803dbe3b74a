// TriggerMatcher against a simulated software-triggered camera: firings sent
// every period, a camera that answers each after a command latency with its
// own clock, and a host that stamps each frame's leader packet when it
// receives it. No camera is involved: the rules are checked on exact
// schedules, including the ones a real rig produces only now and then (a
// camera not ready for its first firings, a receive thread held off).
#include "drivers/aravis/trigger_matcher.h"

#include <cstdint>
#include <random>
#include <set>
#include <vector>

#include <gtest/gtest.h>

namespace alignd {
namespace {

constexpr std::int64_t kMs = 1'000'000;
constexpr std::int64_t kPeriod = 200 * kMs;             // 5 FPS
constexpr std::int64_t kCameraEpoch = 7'000'000 * kMs;  // the camera's clock: host + this
constexpr std::int64_t kReadout = 12 * kMs;             // exposure start to leader sent

struct Frame {
  std::int64_t firing;  // the firing it truly answers
  std::int64_t deviceNs;
  std::int64_t leaderNs;  // host stamp of its leader packet
};

// Firings k = 0..n-1 sent at k * period (+ up to 2 ms of scheduling jitter);
// the camera polls its trigger every 40 ms (as arv-fake-gv-camera does), so
// it exposes 0-40 ms after a firing.
class Rig {
 public:
  explicit Rig(int firings, unsigned seed = 1) : rng_(seed) {
    std::uniform_int_distribution<std::int64_t> jitter(0, 2 * kMs);
    for (int k = 0; k < firings; ++k) sent_.push_back(k * kPeriod + jitter(rng_));
  }
  std::int64_t sent(std::int64_t k) const { return sent_[static_cast<std::size_t>(k)]; }
  std::size_t firings() const { return sent_.size(); }

  // The frame answering firing k, received `delay` after it was sent.
  Frame frame(std::int64_t k, std::int64_t delay = 0) {
    std::uniform_int_distribution<std::int64_t> poll(1 * kMs, 40 * kMs);
    const std::int64_t exposure = sent(k) + poll(rng_);
    return {k, exposure + kCameraEpoch, exposure + kReadout + delay};
  }

 private:
  std::vector<std::int64_t> sent_;
  std::mt19937 rng_;
};

// What AravisSource does around the matcher: offers the unanswered firings
// sent before the leader, consumes up to the one chosen.
class Camera {
 public:
  explicit Camera(const Rig& rig) : rig_(rig) {}

  // The id assigned to the frame (-1: no firing before it).
  std::int64_t receive(const Frame& f) {
    std::vector<std::int64_t> offered;
    std::int64_t end = consumed_;
    while (end < static_cast<std::int64_t>(rig_.firings()) && rig_.sent(end) <= f.leaderNs) {
      offered.push_back(rig_.sent(end));
      ++end;
    }
    if (offered.empty()) return -1;
    const auto choice = matcher.choose(offered.data(), offered.size(), f.leaderNs, f.deviceNs);
    const std::int64_t id = consumed_ + static_cast<std::int64_t>(choice.index);
    consumed_ = id + 1;
    return id;
  }

  TriggerMatcher matcher;

 private:
  const Rig& rig_;
  std::int64_t consumed_ = 0;
};

TEST(TriggerMatcher, EveryFrameOfASteadyStreamGetsItsOwnFiring) {
  Rig rig(300);
  Camera cam(rig);
  for (int k = 0; k < 300; ++k) ASSERT_EQ(cam.receive(rig.frame(k, (k * 7 % 30) * kMs)), k);
  EXPECT_EQ(cam.matcher.reanchors(), 0u);
}

TEST(TriggerMatcher, AFrameLostWholeCostsThatFrameOnly) {
  Rig rig(100);
  Camera cam(rig);
  for (int k = 0; k < 100; ++k) {
    if (k == 40 || k == 41 || k == 70) continue;  // never arrive
    ASSERT_EQ(cam.receive(rig.frame(k)), k);
  }
  EXPECT_EQ(cam.matcher.reanchors(), 0u);
}

TEST(TriggerMatcher, TwoFiringsAnsweredByOneFrameCostOneId) {
  // The camera was busy through firing 30: at its next poll it sees the latch
  // of 30 and 31 and takes one frame, after 31 was sent.
  Rig rig(60);
  Camera cam(rig);
  for (int k = 0; k < 60; ++k) {
    if (k == 30) continue;
    Frame f = rig.frame(k);
    if (k == 31) {
      f.deviceNs = rig.sent(31) + 5 * kMs + kCameraEpoch;
      f.leaderNs = rig.sent(31) + 5 * kMs + kReadout;
    }
    ASSERT_EQ(cam.receive(f), k);
  }
}

TEST(TriggerMatcher, AFirstFrameMoreThanAPeriodLateStillGetsItsOwnFiring) {
  Rig rig(40);
  Camera cam(rig);
  ASSERT_EQ(cam.receive(rig.frame(0, kPeriod + 50 * kMs)), 0);
  for (int k = 1; k < 40; ++k) ASSERT_EQ(cam.receive(rig.frame(k)), k);
}

TEST(TriggerMatcher, ReceiveDelaysOfMoreThanAPeriodDoNotMoveTheMatch) {
  Rig rig(300);
  Camera cam(rig);
  for (int k = 0; k < 300; ++k) {
    std::int64_t delay = 0;
    if (k >= 50 && k < 54) delay = 3 * kPeriod / 2;    // a receive thread held off
    if (k >= 150 && k < 190) delay = 6 * kPeriod / 5;  // 8 s of backlog
    ASSERT_EQ(cam.receive(rig.frame(k, delay)), k) << "frame " << k;
  }
  EXPECT_EQ(cam.matcher.reanchors(), 0u);
}

TEST(TriggerMatcher, AStreamWhoseFirstFiringsWentUnansweredIsMatchedAgain) {
  // A reconnected camera not yet ready for the first three firings: without
  // rule 3 every later frame would carry the id of the firing three before its
  // own, and none would pair with the other cameras' frames.
  Rig rig(100);
  Camera cam(rig);
  std::vector<std::int64_t> wrong;
  for (int k = 3; k < 100; ++k) {
    if (cam.receive(rig.frame(k)) != k) wrong.push_back(k);
  }
  EXPECT_EQ(cam.matcher.reanchors(), 1u);
  ASSERT_FALSE(wrong.empty());
  EXPECT_LE(wrong.size(), TriggerMatcher::kMinWindow);
  EXPECT_EQ(wrong.back(), wrong.front() + static_cast<std::int64_t>(wrong.size()) - 1)
      << "the wrong ids are the stream's first frames, in a row";
}

TEST(TriggerMatcher, ResetStartsAgainFromTheFirstFiringOffered) {
  Rig rig(60);
  Camera cam(rig);
  for (int k = 0; k < 20; ++k) ASSERT_EQ(cam.receive(rig.frame(k)), k);
  cam.matcher.reset();  // e.g. the camera's clock jumped: its time means nothing now
  for (int k = 20; k < 60; ++k) {
    Frame f = rig.frame(k);
    f.deviceNs += 3600 * 1000 * kMs;
    ASSERT_EQ(cam.receive(f), k);
  }
  EXPECT_EQ(cam.matcher.reanchors(), 0u);
}

TEST(TriggerMatcher, WithoutCameraTimeEachFrameAnswersTheFirstUnansweredFiring) {
  Rig rig(30);
  Camera cam(rig);
  for (int k = 0; k < 30; ++k) {
    Frame f = rig.frame(k);
    f.deviceNs = 0;
    ASSERT_EQ(cam.receive(f), k);
  }
}

}  // namespace
}  // namespace alignd
