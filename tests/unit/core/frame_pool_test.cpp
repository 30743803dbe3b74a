#include "daemon/core/frame_pool.h"

#include <atomic>
#include <set>
#include <thread>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

namespace alignd {
namespace {

TEST(FramePool, HandsOutEveryFrameOnceThenReportsExhaustion) {
  FramePool pool(3, cv::Size(64, 48), CV_8UC1);
  std::set<Frame*> seen;
  for (int i = 0; i < 3; ++i) {
    Frame* f = pool.tryAcquire();
    ASSERT_NE(f, nullptr);
    EXPECT_EQ(f->image.size(), cv::Size(64, 48));
    EXPECT_EQ(f->image.type(), CV_8UC1);
    EXPECT_TRUE(seen.insert(f).second) << "the same frame was handed out twice";
  }
  EXPECT_EQ(pool.inUse(), 3u);
  EXPECT_EQ(pool.tryAcquire(), nullptr);
  EXPECT_EQ(pool.exhausted(), 1u);
  pool.release(*seen.begin());
  EXPECT_EQ(pool.tryAcquire(), *seen.begin());
}

TEST(FramePool, FramesDoNotOverlapAndKeepTheirMemory) {
  FramePool pool(4, cv::Size(100, 10), CV_16UC1);
  std::vector<Frame*> frames;
  for (int i = 0; i < 4; ++i) frames.push_back(pool.tryAcquire());
  for (int i = 0; i < 4; ++i) frames[i]->image.setTo(i + 1);
  for (int i = 0; i < 4; ++i) {
    double lo = 0, hi = 0;
    cv::minMaxLoc(frames[i]->image, &lo, &hi);
    EXPECT_EQ(lo, i + 1);
    EXPECT_EQ(hi, i + 1);
  }
  const uchar* data = frames[0]->image.data;
  // What a source writes into a frame's info: all of it is reset for the next.
  frames[0]->info.camera = 1;
  frames[0]->info.sequence = 42;
  frames[0]->info.deviceTimestampNs = 7;
  frames[0]->info.hostMonotonicNs = 8;
  frames[0]->info.hostRealtimeNs = 9;
  frames[0]->info.timestampNs = 10;
  frames[0]->info.triggerId = 11;
  frames[0]->info.status = FrameStatus::kIncomplete;
  pool.release(frames[0]);
  Frame* again = pool.tryAcquire();
  ASSERT_EQ(again, frames[0]);
  EXPECT_EQ(again->image.data, data);
  const FrameInfo fresh;
  EXPECT_EQ(again->info.camera, fresh.camera);
  EXPECT_EQ(again->info.sequence, fresh.sequence);
  EXPECT_EQ(again->info.deviceTimestampNs, fresh.deviceTimestampNs);
  EXPECT_EQ(again->info.hostMonotonicNs, fresh.hostMonotonicNs);
  EXPECT_EQ(again->info.hostRealtimeNs, fresh.hostRealtimeNs);
  EXPECT_EQ(again->info.timestampNs, fresh.timestampNs);
  EXPECT_EQ(again->info.triggerId, fresh.triggerId);
  EXPECT_EQ(again->info.status, fresh.status);
}

TEST(FramePool, ConcurrentAcquireReleaseNeverSharesAFrame) {
  // Two threads fill the frames they hold with their own mark and check it is
  // still intact before release: a frame handed to both would be overwritten
  // (and ThreadSanitizer would report the race).
  FramePool pool(3, cv::Size(32, 32), CV_8UC1);
  std::atomic<int> corrupted{0};
  auto worker = [&](uchar mark) {
    for (int i = 0; i < 20000; ++i) {
      Frame* f = pool.tryAcquire();
      if (f == nullptr) continue;
      f->image.setTo(mark);
      std::this_thread::yield();
      if (cv::countNonZero(f->image != mark) != 0) corrupted.fetch_add(1);
      pool.release(f);
    }
  };
  std::thread a(worker, 1), b(worker, 2);
  a.join();
  b.join();
  EXPECT_EQ(corrupted.load(), 0);
  EXPECT_EQ(pool.inUse(), 0u);
}

}  // namespace
}  // namespace alignd
