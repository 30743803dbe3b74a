#include "daemon/pipeline/frame_pairer.h"

#include <deque>
#include <random>
#include <vector>

#include <gtest/gtest.h>

namespace alignd {
namespace {

constexpr std::int64_t kPeriod = 200'000'000;  // 5 FPS

// Frames are plain objects here: pairing looks only at FrameInfo.
struct Recorder : PairingOutput {
  std::vector<std::vector<FrameInfo>> sets;
  std::vector<std::int64_t> setCaptureNs;  // FrameSet::captureNs of each set
  std::vector<FrameInfo> unmatched;
  void onSet(const FrameSet& set) override {
    std::vector<FrameInfo> s;
    for (int c = 0; c < set.cameras; ++c) s.push_back(set.frames[c]->info);
    sets.push_back(s);
    setCaptureNs.push_back(set.captureNs);
  }
  void onUnmatched(Frame* f) override { unmatched.push_back(f->info); }
};

struct Feed {
  std::deque<Frame> storage;  // stable addresses
  // A frame captured at t (the capture clock); its UTC stamp for the files is
  // t plus `utcOffset`.
  Frame* make(int cam, std::int64_t t, std::int64_t trigger = -1, std::int64_t utcOffset = 0) {
    storage.emplace_back();
    Frame& f = storage.back();
    f.info.camera = cam;
    f.info.captureNs = t;
    f.info.timestampNs = t + utcOffset;
    f.info.triggerId = trigger;
    return &f;
  }
};

PairingOptions opts(int cameras) {
  PairingOptions o;
  o.cameras = cameras;
  o.toleranceNs = kPeriod / 4;
  return o;
}

// Every set holds one frame per camera, in camera order, of one trigger instant.
void expectCoherent(const Recorder& r, int cameras, std::int64_t tolerance) {
  for (const auto& s : r.sets) {
    ASSERT_EQ(static_cast<int>(s.size()), cameras);
    for (int c = 0; c < cameras; ++c) {
      EXPECT_EQ(s[c].camera, c);
      EXPECT_LE(std::abs(s[c].captureNs - s[0].captureNs), tolerance);
      EXPECT_EQ(s[c].sequence, s[0].sequence) << "frames of different instants paired";
    }
  }
}

TEST(FramePairer, InterleavedJitteredFramesOfThreeCamerasAllPair) {
  Feed feed;
  Recorder rec;
  FramePairer pairer(opts(3));
  std::mt19937 rng(1);
  std::uniform_int_distribution<std::int64_t> jitter(-20'000'000, 20'000'000);  // ±20 ms
  std::uniform_int_distribution<int> order(0, 5);
  const int perms[6][3] = {{0, 1, 2}, {0, 2, 1}, {1, 0, 2}, {1, 2, 0}, {2, 0, 1}, {2, 1, 0}};
  for (int i = 0; i < 100; ++i) {
    const auto& p = perms[order(rng)];
    for (int k = 0; k < 3; ++k) {
      Frame* f = feed.make(p[k], i * kPeriod + jitter(rng));
      f->info.sequence = static_cast<std::uint64_t>(i);
      pairer.add(f, rec);
    }
  }
  EXPECT_EQ(rec.sets.size(), 100u);
  EXPECT_TRUE(rec.unmatched.empty());
  expectCoherent(rec, 3, kPeriod / 4);
}

TEST(FramePairer, ASetsCaptureTimeIsTheReferencesAndWithinTheToleranceOfEachFrame) {
  Feed feed;
  Recorder rec;
  FramePairer pairer(opts(3));
  std::mt19937 rng(7);
  std::uniform_int_distribution<std::int64_t> jitter(-24'000'000, 24'000'000);
  for (int i = 0; i < 200; ++i) {
    for (int c : {2, 0, 1})
      pairer.add(feed.make(c, 5'000'000'000 + i * kPeriod + jitter(rng)), rec);
  }
  ASSERT_EQ(rec.sets.size(), 200u);
  ASSERT_EQ(rec.setCaptureNs.size(), 200u);
  for (std::size_t k = 0; k < rec.sets.size(); ++k) {
    SCOPED_TRACE("set " + std::to_string(k));
    EXPECT_EQ(rec.setCaptureNs[k], rec.sets[k][0].captureNs);
    for (const FrameInfo& f : rec.sets[k]) {
      EXPECT_LE(std::abs(rec.setCaptureNs[k] - f.captureNs), kPeriod / 4);
    }
    if (k > 0) {
      EXPECT_GT(rec.setCaptureNs[k], rec.setCaptureNs[k - 1]);
    }
  }
}

// Pairing is on the capture clock, never on the UTC stamps: a wall clock step
// seen by one camera's UTC stamps (GPS time arriving mid-flight, a source that
// took its UTC offset at start beside one that follows CLOCK_REALTIME) parts
// nothing, and UTC stamps that agree do not pair frames captured apart.
TEST(FramePairer, PairsByCaptureTimeNotByUtc) {
  Feed feed;
  Recorder rec;
  FramePairer pairer(opts(2));
  for (int i = 0; i < 20; ++i) {
    const std::int64_t step = i >= 10 ? 37'000'000'000 : 0;  // camera 1's UTC jumps by 37 s
    pairer.add(feed.make(0, i * kPeriod, -1, 1'000'000'000'000), rec);
    pairer.add(feed.make(1, i * kPeriod + 3'000'000, -1, 1'000'000'000'000 + step), rec);
  }
  EXPECT_EQ(rec.sets.size(), 20u);
  EXPECT_EQ(pairer.unmatched(0) + pairer.unmatched(1), 0u);
  expectCoherent(rec, 2, kPeriod / 4);

  Recorder apart;
  FramePairer second(opts(2));
  // The same UTC stamp, captures half a period apart: never one set.
  second.add(feed.make(0, 0, -1, 500), apart);
  second.add(feed.make(1, kPeriod / 2, -1, 500 - kPeriod / 2), apart);
  second.flush(apart);
  EXPECT_TRUE(apart.sets.empty());
  EXPECT_EQ(second.unmatched(0) + second.unmatched(1), 2u);
}

TEST(FramePairer, MissingFramesAreCountedAgainstTheirCameraAndNeverMispaired) {
  Feed feed;
  Recorder rec;
  FramePairer pairer(opts(2));
  // Camera 1 misses instants 3 and 7; camera 0 misses instant 5.
  for (int i = 0; i < 10; ++i) {
    if (i != 5) {
      Frame* f = feed.make(0, i * kPeriod);
      f->info.sequence = static_cast<std::uint64_t>(i);
      pairer.add(f, rec);
    }
    if (i != 3 && i != 7) {
      Frame* f = feed.make(1, i * kPeriod + 5'000'000);
      f->info.sequence = static_cast<std::uint64_t>(i);
      pairer.add(f, rec);
    }
  }
  pairer.flush(rec);
  EXPECT_EQ(rec.sets.size(), 7u);  // 10 instants minus 3, 5, 7
  expectCoherent(rec, 2, kPeriod / 4);
  ASSERT_EQ(rec.unmatched.size(), 3u);
  EXPECT_EQ(pairer.unmatched(0), 2u);  // its frames of instants 3 and 7
  EXPECT_EQ(pairer.unmatched(1), 1u);  // its frame of instant 5
  EXPECT_EQ(pairer.setsMade(), 7u);
}

TEST(FramePairer, DuplicatedFrameIsDroppedOnce) {
  Feed feed;
  Recorder rec;
  FramePairer pairer(opts(2));
  for (int i = 0; i < 5; ++i) {
    pairer.add(feed.make(0, i * kPeriod), rec);
    if (i == 2) pairer.add(feed.make(0, i * kPeriod), rec);  // delivered twice
    pairer.add(feed.make(1, i * kPeriod + 1'000'000), rec);
  }
  pairer.flush(rec);
  EXPECT_EQ(rec.sets.size(), 5u);
  EXPECT_EQ(pairer.unmatched(0), 1u);
  EXPECT_EQ(pairer.unmatched(1), 0u);
}

TEST(FramePairer, FramesBeyondTheToleranceNeverPair) {
  Feed feed;
  Recorder rec;
  FramePairer pairer(opts(2));
  pairer.add(feed.make(0, 0), rec);
  pairer.add(feed.make(1, kPeriod / 4 + 1), rec);  // just outside
  EXPECT_TRUE(rec.sets.empty());
  EXPECT_EQ(pairer.unmatched(0), 1u);
  pairer.add(feed.make(0, kPeriod / 4 + 2), rec);  // partner of the waiting one
  ASSERT_EQ(rec.sets.size(), 1u);
}

TEST(FramePairer, TriggerIdsWinOverTimestamps) {
  Feed feed;
  Recorder rec;
  FramePairer pairer(opts(2));
  // Camera clocks disagree by far more than the tolerance, ids say the truth;
  // camera 1 lost trigger 2.
  for (int id = 0; id < 6; ++id) {
    pairer.add(feed.make(0, id * kPeriod, id), rec);
    if (id != 2) pairer.add(feed.make(1, 900'000'000'000 + id * kPeriod + 70'000'000, id), rec);
  }
  pairer.flush(rec);
  ASSERT_EQ(rec.sets.size(), 5u);
  for (const auto& s : rec.sets) EXPECT_EQ(s[0].triggerId, s[1].triggerId);
  EXPECT_EQ(pairer.unmatched(0), 1u);
  EXPECT_EQ(pairer.unmatched(1), 0u);
}

TEST(FramePairer, ACameraThatStopsDoesNotHoldTheOthersForever) {
  Feed feed;
  Recorder rec;
  PairingOptions o = opts(2);
  o.maxWaitNs = 2 * kPeriod;
  FramePairer pairer(o);
  for (int i = 0; i < 10; ++i) pairer.add(feed.make(0, i * kPeriod), rec);  // camera 1 silent
  EXPECT_TRUE(rec.sets.empty());
  // Only the last frames (within maxWait of the newest) are still waiting.
  EXPECT_LE(pairer.pending(0), 3u);
  EXPECT_EQ(pairer.unmatched(0) + pairer.pending(0), 10u);
}

TEST(FramePairer, BacklogIsBoundedWithoutATimeLimit) {
  Feed feed;
  Recorder rec;
  FramePairer pairer(opts(2));  // maxWait infinite (replay as fast as possible)
  for (int i = 0; i < 100; ++i) pairer.add(feed.make(0, i * kPeriod), rec);
  EXPECT_EQ(pairer.pending(0), FramePairer::kMaxPending);
  EXPECT_EQ(pairer.unmatched(0), 100u - FramePairer::kMaxPending);
}

}  // namespace
}  // namespace alignd
