#include "drivers/replay/replay_source.h"

#include <sys/types.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdlib>
#include <deque>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "daemon/core/clock.h"
#include "daemon/core/frame_pool.h"

namespace alignd {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;

// A FrameSink over a real FramePool. deliver() queues the frame; a consumer
// thread copies it out and returns it to the pool, optionally slowly, so that a
// small pool really runs out. Blocking mode waits in acquire() for a free frame
// (the fast-replay contract); otherwise acquire() never waits.
class PoolSink : public FrameSink {
 public:
  struct Delivered {
    FrameInfo info;
    cv::Mat image;
  };

  PoolSink(std::size_t frames, cv::Size size, int type, bool blocking,
           std::chrono::microseconds consumeDelay = 0us, bool holdFrames = false)
      : pool_(frames, size, type),
        blocking_(blocking),
        delay_(consumeDelay),
        hold_(holdFrames),
        consumer_([this] { consume(); }) {}

  ~PoolSink() override {
    {
      std::lock_guard<std::mutex> lock(mu_);
      quit_ = true;
    }
    cv_.notify_all();
    consumer_.join();
    for (Frame* f : held_) pool_.release(f);
  }

  Frame* acquire() override {
    for (;;) {
      Frame* f = pool_.tryAcquire();
      if (f != nullptr || !blocking_) return f;
      if (stopping_.load()) return nullptr;
      std::this_thread::sleep_for(200us);
    }
  }
  void deliver(Frame* frame) override {
    {
      std::lock_guard<std::mutex> lock(mu_);
      pending_.push_back(frame);
    }
    cv_.notify_all();
  }
  void discard(Frame* frame) override {
    discards_.fetch_add(1);
    pool_.release(frame);
  }
  void endOfStream(const std::string& reason, bool error) override {
    {
      std::lock_guard<std::mutex> lock(mu_);
      ++endCalls_;
      endReason_ = reason;
      endError_ = error;
    }
    cv_.notify_all();
  }

  // Waits until endOfStream() came and every delivered frame was consumed.
  bool waitForEnd(std::chrono::seconds timeout = 30s) {
    std::unique_lock<std::mutex> lock(mu_);
    return cv_.wait_for(lock, timeout, [&] { return endCalls_ > 0 && pending_.empty(); });
  }
  bool waitForFrames(std::size_t n, std::chrono::seconds timeout = 30s) {
    std::unique_lock<std::mutex> lock(mu_);
    return cv_.wait_for(lock, timeout, [&] { return delivered_.size() >= n; });
  }
  void setStopping() { stopping_.store(true); }

  std::vector<Delivered> delivered() {
    std::lock_guard<std::mutex> lock(mu_);
    return delivered_;
  }
  int endCalls() {
    std::lock_guard<std::mutex> lock(mu_);
    return endCalls_;
  }
  std::string endReason() {
    std::lock_guard<std::mutex> lock(mu_);
    return endReason_;
  }
  bool endError() {
    std::lock_guard<std::mutex> lock(mu_);
    return endError_;
  }
  int discards() const { return discards_.load(); }

 private:
  void consume() {
    std::unique_lock<std::mutex> lock(mu_);
    for (;;) {
      cv_.wait(lock, [&] { return quit_ || !pending_.empty(); });
      if (pending_.empty()) return;
      Frame* f = pending_.front();
      lock.unlock();
      if (delay_ > 0us) std::this_thread::sleep_for(delay_);
      Delivered d{f->info, f->image.clone()};
      lock.lock();
      delivered_.push_back(std::move(d));
      if (hold_) {
        held_.push_back(f);
      } else {
        pool_.release(f);
      }
      pending_.pop_front();
      cv_.notify_all();
    }
  }

  FramePool pool_;
  const bool blocking_;
  const std::chrono::microseconds delay_;
  const bool hold_;
  std::atomic<bool> stopping_{false};
  std::atomic<int> discards_{0};
  std::mutex mu_;
  std::condition_variable cv_;
  std::deque<Frame*> pending_;
  std::vector<Frame*> held_;
  std::vector<Delivered> delivered_;
  int endCalls_ = 0;
  std::string endReason_;
  bool endError_ = false;
  bool quit_ = false;
  std::thread consumer_;  // last: starts after everything it uses
};

class ReplayTest : public ::testing::Test {
 protected:
  void SetUp() override {
    std::string tmpl = (fs::temp_directory_path() / "alignd_replay_XXXXXX").string();
    ASSERT_NE(mkdtemp(tmpl.data()), nullptr);
    dir_ = tmpl;
  }
  void TearDown() override { fs::remove_all(dir_); }

  static cv::Mat noise(cv::Size size, int type, int seed) {
    cv::Mat m(size, type);
    cv::RNG rng(static_cast<std::uint64_t>(seed) + 1);
    rng.fill(m, cv::RNG::UNIFORM, 0, type == CV_16UC1 ? 65536 : 256);
    return m;
  }

  // Writes `n` noise images name%06d.ext into `sub` and returns them.
  std::vector<cv::Mat> writeImages(const fs::path& sub, int n, cv::Size size, int type,
                                   const std::string& ext) {
    fs::create_directories(sub);
    std::vector<cv::Mat> out;
    for (int i = 0; i < n; ++i) {
      out.push_back(noise(size, type, i));
      char name[32];
      std::snprintf(name, sizeof name, "%06d.%s", i, ext.c_str());
      EXPECT_TRUE(cv::imwrite((sub / name).string(), out.back())) << name;
    }
    return out;
  }

  static std::unique_ptr<PoolSink> sinkFor(const ReplaySource& src, bool blocking = true) {
    return std::make_unique<PoolSink>(4, src.frameSize(), src.frameType(), blocking);
  }

  // Runs a source to its end in fast mode and returns the sink.
  static std::unique_ptr<PoolSink> runToEnd(ReplaySource& src) {
    auto sink = sinkFor(src);
    EXPECT_TRUE(src.start(*sink).isOk());
    EXPECT_TRUE(sink->waitForEnd()) << "no end of stream";
    src.stop();
    return sink;
  }

  static ReplayOptions fastOptions(const fs::path& path) {
    ReplayOptions o;
    o.path = path.string();
    o.fast = true;
    o.epochRealtimeNs = 1'700'000'000'000'000'000;
    return o;
  }

  fs::path dir_;
};

void expectSameFrames(const std::vector<PoolSink::Delivered>& got,
                      const std::vector<cv::Mat>& want) {
  ASSERT_EQ(got.size(), want.size());
  for (std::size_t i = 0; i < got.size(); ++i) {
    EXPECT_EQ(got[i].info.sequence, i);
    ASSERT_EQ(got[i].image.size(), want[i].size()) << "frame " << i;
    ASSERT_EQ(got[i].image.type(), want[i].type()) << "frame " << i;
    EXPECT_EQ(cv::norm(got[i].image, want[i], cv::NORM_INF), 0.0) << "frame " << i;
  }
}

struct DirCase {
  const char* ext;
  int type;
};

class ReplayDirFormats : public ReplayTest, public ::testing::WithParamInterface<DirCase> {};

TEST_P(ReplayDirFormats, LoadsSizeTypeAndExactValues) {
  const DirCase c = GetParam();
  const cv::Size size(61, 37);  // odd width: no stride assumptions
  const auto images = writeImages(dir_ / "seq", 5, size, c.type, c.ext);
  ReplaySource src(fastOptions(dir_ / "seq"));
  ASSERT_TRUE(src.open().isOk()) << src.open().message();
  EXPECT_EQ(src.frameSize(), size);
  EXPECT_EQ(src.frameType(), c.type);
  EXPECT_EQ(src.frameCount(), 5);
  auto sink = runToEnd(src);
  expectSameFrames(sink->delivered(), images);
  EXPECT_FALSE(sink->endError()) << sink->endReason();
  EXPECT_NE(sink->endReason().find("end of recording after 5 frames"), std::string::npos)
      << sink->endReason();
  EXPECT_EQ(sink->endCalls(), 1);
  EXPECT_EQ(src.counters().at("frames"), 5u);
  EXPECT_EQ(src.counters().at("read_errors"), 0u);
}

INSTANTIATE_TEST_SUITE_P(Formats, ReplayDirFormats,
                         ::testing::Values(DirCase{"pgm", CV_8UC1}, DirCase{"pgm", CV_16UC1},
                                           DirCase{"png", CV_8UC1}, DirCase{"png", CV_16UC1},
                                           DirCase{"tif", CV_16UC1}, DirCase{"tiff", CV_8UC1}),
                         [](const auto& p) {
                           return std::string(p.param.ext) +
                                  (p.param.type == CV_16UC1 ? "16" : "8");
                         });

TEST_F(ReplayTest, ColourImagesBecomeMono) {
  fs::create_directories(dir_ / "rgb");
  std::vector<cv::Mat> want;
  for (int i = 0; i < 3; ++i) {
    const cv::Mat bgr = noise(cv::Size(32, 24), CV_8UC3, i);
    ASSERT_TRUE(cv::imwrite((dir_ / "rgb" / ("f" + std::to_string(i) + ".png")).string(), bgr));
    cv::Mat grey;
    cv::cvtColor(bgr, grey, cv::COLOR_BGR2GRAY);
    want.push_back(grey);
  }
  ReplaySource src(fastOptions(dir_ / "rgb"));
  ASSERT_TRUE(src.open().isOk());
  EXPECT_EQ(src.frameType(), CV_8UC1);
  auto sink = runToEnd(src);
  expectSameFrames(sink->delivered(), want);
}

TEST_F(ReplayTest, TakesFilesInLexicographicNameOrder) {
  fs::create_directories(dir_ / "order");
  // Values tell the files apart; "10" sorts between "1" and "2" byte-wise.
  const std::vector<std::string> names = {"2.png", "10.png", "1.png"};
  for (std::size_t k = 0; k < names.size(); ++k) {
    cv::Mat m(8, 8, CV_8UC1, cv::Scalar(std::stoi(names[k])));
    ASSERT_TRUE(cv::imwrite((dir_ / "order" / names[k]).string(), m));
  }
  std::ofstream(dir_ / "order" / "notes.txt") << "not an image\n";
  std::ofstream(dir_ / "order" / ".hidden.png") << "not an image either\n";
  ReplaySource src(fastOptions(dir_ / "order"));
  ASSERT_TRUE(src.open().isOk()) << src.open().message();
  EXPECT_EQ(src.frameCount(), 3);
  auto sink = runToEnd(src);
  const auto got = sink->delivered();
  ASSERT_EQ(got.size(), 3u);
  EXPECT_EQ(got[0].image.at<std::uint8_t>(0, 0), 1);
  EXPECT_EQ(got[1].image.at<std::uint8_t>(0, 0), 10);
  EXPECT_EQ(got[2].image.at<std::uint8_t>(0, 0), 2);
}

TEST_F(ReplayTest, UsesTimestampsCsvWhenPresent) {
  writeImages(dir_ / "ts", 4, cv::Size(16, 16), CV_8UC1, "pgm");
  const std::vector<std::int64_t> ts = {1000, 34'000'000, 67'000'123, 101'000'000};
  {
    std::ofstream csv(dir_ / "ts" / "timestamps.csv");
    csv << "frame,timestamp_ns,exposure_us\n";
    for (std::size_t i = 0; i < ts.size(); ++i) csv << i << "," << ts[i] << ",900\n";
  }
  ReplaySource src(fastOptions(dir_ / "ts"));
  ASSERT_TRUE(src.open().isOk()) << src.open().message();
  EXPECT_EQ(src.framePeriodNs(), (ts[3] - ts[0]) / 3);
  auto sink = runToEnd(src);
  const auto got = sink->delivered();
  ASSERT_EQ(got.size(), 4u);
  for (std::size_t i = 0; i < ts.size(); ++i) {
    EXPECT_EQ(got[i].info.timestampNs, ts[i]);
    EXPECT_EQ(got[i].info.deviceTimestampNs, ts[i]);
    EXPECT_EQ(got[i].info.captureNs, ts[i]);  // the recording's clock
    EXPECT_EQ(got[i].info.status, FrameStatus::kOk);
    EXPECT_GT(got[i].info.hostMonotonicNs, 0);
  }
}

TEST_F(ReplayTest, WithoutTimestampsFramesFollowTheEpochAtTheNominalPeriod) {
  writeImages(dir_ / "nots", 3, cv::Size(16, 16), CV_8UC1, "png");
  auto o = fastOptions(dir_ / "nots");
  o.rateFps = 10.0;
  o.camera = 3;
  ReplaySource src(o);
  ASSERT_TRUE(src.open().isOk());
  EXPECT_EQ(src.framePeriodNs(), 100'000'000);
  auto sink = runToEnd(src);
  const auto got = sink->delivered();
  ASSERT_EQ(got.size(), 3u);
  for (std::size_t i = 0; i < 3; ++i) {
    EXPECT_EQ(got[i].info.timestampNs,
              o.epochRealtimeNs + static_cast<std::int64_t>(i) * 100'000'000);
    EXPECT_EQ(got[i].info.camera, 3);
  }
}

TEST_F(ReplayTest, TimestampsCsvWithTooFewRowsIsAnErrorNamingTheFileAndLine) {
  writeImages(dir_ / "few", 4, cv::Size(8, 8), CV_8UC1, "pgm");
  std::ofstream(dir_ / "few" / "timestamps.csv") << "timestamp_ns\n1\n2\n3\n";
  ReplaySource src(fastOptions(dir_ / "few"));
  const Status s = src.open();
  ASSERT_FALSE(s.isOk());
  EXPECT_NE(s.message().find("timestamps.csv"), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("3 rows for 4 frames"), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("line 5"), std::string::npos) << s.message();
}

TEST_F(ReplayTest, NonNumericTimestampIsAnErrorNamingTheLine) {
  writeImages(dir_ / "nn", 3, cv::Size(8, 8), CV_8UC1, "pgm");
  std::ofstream(dir_ / "nn" / "timestamps.csv") << "frame,timestamp_ns\n0,10\n1,abc\n2,30\n";
  ReplaySource src(fastOptions(dir_ / "nn"));
  const Status s = src.open();
  ASSERT_FALSE(s.isOk());
  EXPECT_NE(s.message().find("timestamps.csv' line 3"), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("'abc'"), std::string::npos) << s.message();
}

TEST_F(ReplayTest, CsvWithoutTimestampColumnIsAnError) {
  writeImages(dir_ / "nocol", 2, cv::Size(8, 8), CV_8UC1, "pgm");
  std::ofstream(dir_ / "nocol" / "timestamps.csv") << "frame,time\n0,1\n1,2\n";
  ReplaySource src(fastOptions(dir_ / "nocol"));
  const Status s = src.open();
  ASSERT_FALSE(s.isOk());
  EXPECT_NE(s.message().find("timestamp_ns"), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("line 1"), std::string::npos) << s.message();
}

TEST_F(ReplayTest, MissingAndEmptyDirectoriesFailToOpenNamingThePath) {
  ReplaySource missing(fastOptions(dir_ / "does_not_exist"));
  Status s = missing.open();
  ASSERT_FALSE(s.isOk());
  EXPECT_NE(s.message().find((dir_ / "does_not_exist").string()), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("does not exist"), std::string::npos) << s.message();

  fs::create_directories(dir_ / "empty");
  std::ofstream(dir_ / "empty" / "readme.txt") << "no images here\n";
  ReplaySource empty(fastOptions(dir_ / "empty"));
  s = empty.open();
  ASSERT_FALSE(s.isOk());
  EXPECT_NE(s.message().find((dir_ / "empty").string()), std::string::npos) << s.message();
  EXPECT_NE(s.message().find("no image files"), std::string::npos) << s.message();

  PoolSink sink(1, cv::Size(8, 8), CV_8UC1, false);
  EXPECT_FALSE(empty.start(sink).isOk()) << "start() without a successful open()";
}

TEST_F(ReplayTest, UnreadableFirstImageAndUnsupportedDepthFailToOpen) {
  fs::create_directories(dir_ / "garbage");
  std::ofstream(dir_ / "garbage" / "000000.png") << "this is not a PNG";
  ReplaySource g(fastOptions(dir_ / "garbage"));
  Status s = g.open();
  ASSERT_FALSE(s.isOk());
  EXPECT_NE(s.message().find("000000.png"), std::string::npos) << s.message();

  fs::create_directories(dir_ / "float");
  ASSERT_TRUE(cv::imwrite((dir_ / "float" / "000000.tif").string(),
                          cv::Mat(8, 8, CV_32FC1, cv::Scalar(0.5))));
  ReplaySource f(fastOptions(dir_ / "float"));
  s = f.open();
  ASSERT_FALSE(s.isOk());
  EXPECT_NE(s.message().find("32F"), std::string::npos) << s.message();
}

TEST_F(ReplayTest, CorruptImageInTheMiddleEndsWithAnErrorNamingTheFile) {
  const auto images = writeImages(dir_ / "corrupt", 6, cv::Size(20, 10), CV_8UC1, "png");
  std::ofstream(dir_ / "corrupt" / "000003.png", std::ios::trunc) << "\x89PNG garbage bytes";
  ReplaySource src(fastOptions(dir_ / "corrupt"));
  ASSERT_TRUE(src.open().isOk());
  auto sink = runToEnd(src);
  EXPECT_TRUE(sink->endError());
  EXPECT_NE(sink->endReason().find("000003.png"), std::string::npos) << sink->endReason();
  EXPECT_NE(sink->endReason().find("frame 3 of 6"), std::string::npos) << sink->endReason();
  expectSameFrames(sink->delivered(), {images.begin(), images.begin() + 3});
  EXPECT_EQ(sink->endCalls(), 1);
  EXPECT_EQ(src.counters().at("read_errors"), 1u);
}

TEST_F(ReplayTest, ImageRemovedAfterOpenEndsWithAnErrorNamingTheFile) {
  writeImages(dir_ / "gone", 4, cv::Size(20, 10), CV_16UC1, "png");
  ReplaySource src(fastOptions(dir_ / "gone"));
  ASSERT_TRUE(src.open().isOk());
  fs::remove(dir_ / "gone" / "000002.png");
  auto sink = runToEnd(src);
  EXPECT_TRUE(sink->endError());
  EXPECT_NE(sink->endReason().find("000002.png"), std::string::npos) << sink->endReason();
  EXPECT_EQ(sink->delivered().size(), 2u);
}

TEST_F(ReplayTest, FrameOfAnotherSizeEndsWithAnErrorNamingTheFile) {
  const auto images = writeImages(dir_ / "sizes", 5, cv::Size(20, 10), CV_8UC1, "pgm");
  ASSERT_TRUE(cv::imwrite((dir_ / "sizes" / "000002.pgm").string(), noise({21, 10}, CV_8UC1, 9)));
  ReplaySource src(fastOptions(dir_ / "sizes"));
  ASSERT_TRUE(src.open().isOk());
  auto sink = runToEnd(src);
  EXPECT_TRUE(sink->endError());
  EXPECT_NE(sink->endReason().find("000002.pgm"), std::string::npos) << sink->endReason();
  EXPECT_NE(sink->endReason().find("21x10"), std::string::npos) << sink->endReason();
  expectSameFrames(sink->delivered(), {images.begin(), images.begin() + 2});
}

TEST_F(ReplayTest, FastModeLosesNothingWithASlowBlockingSink) {
  const auto images = writeImages(dir_ / "fast", 30, cv::Size(32, 32), CV_8UC1, "pgm");
  ReplaySource src(fastOptions(dir_ / "fast"));
  ASSERT_TRUE(src.open().isOk());
  // Two frames and a slow consumer: the source must wait, not drop.
  PoolSink sink(2, src.frameSize(), src.frameType(), true, 2ms);
  ASSERT_TRUE(src.start(sink).isOk());
  ASSERT_TRUE(sink.waitForEnd());
  src.stop();
  expectSameFrames(sink.delivered(), images);
  EXPECT_EQ(src.counters().at("dropped_no_buffer"), 0u);
  EXPECT_FALSE(sink.endError());
}

TEST_F(ReplayTest, PacedModeCountsFramesWithoutABufferAsDropped) {
  writeImages(dir_ / "drop", 10, cv::Size(16, 16), CV_8UC1, "pgm");
  ReplayOptions o = fastOptions(dir_ / "drop");
  o.fast = false;
  o.rateFps = 200.0;
  ReplaySource src(o);
  ASSERT_TRUE(src.open().isOk());
  // One frame, kept by the sink: every later frame finds no buffer.
  PoolSink sink(1, src.frameSize(), src.frameType(), false, 0us, true);
  ASSERT_TRUE(src.start(sink).isOk());
  ASSERT_TRUE(sink.waitForEnd());
  src.stop();
  EXPECT_EQ(sink.delivered().size(), 1u);
  EXPECT_EQ(src.counters().at("frames"), 1u);
  EXPECT_EQ(src.counters().at("dropped_no_buffer"), 9u);
  EXPECT_FALSE(sink.endError()) << sink.endReason();
}

TEST_F(ReplayTest, PacedModeDeliversAtTheRequestedRate) {
  writeImages(dir_ / "paced", 10, cv::Size(16, 16), CV_8UC1, "pgm");
  ReplayOptions o = fastOptions(dir_ / "paced");
  o.fast = false;
  o.rateFps = 20.0;
  ReplaySource src(o);
  ASSERT_TRUE(src.open().isOk());
  EXPECT_EQ(src.framePeriodNs(), 50'000'000);
  PoolSink sink(4, src.frameSize(), src.frameType(), false);
  const std::int64_t before = monotonicNs();
  ASSERT_TRUE(src.start(sink).isOk());
  ASSERT_TRUE(sink.waitForEnd());
  src.stop();
  const auto got = sink.delivered();
  ASSERT_EQ(got.size(), 10u);
  for (std::size_t i = 1; i < got.size(); ++i) {
    EXPECT_EQ(got[i].info.timestampNs - got[i - 1].info.timestampNs, 50'000'000);
    // The capture time is the recorded one whatever the pace: a paced replay
    // and one as fast as possible pair and track alike.
    EXPECT_EQ(got[i].info.captureNs, got[i].info.timestampNs);
    // Absolute deadlines: frame i is never delivered before start + i * 50 ms.
    EXPECT_GE(got[i].info.hostMonotonicNs - before, static_cast<std::int64_t>(i) * 50'000'000);
  }
  // It really slept (frame 9 is due 450 ms after start).
  EXPECT_GE(got.back().info.hostMonotonicNs - before, 400'000'000);
}

TEST_F(ReplayTest, PacedModeFollowsRecordedTimestamps) {
  writeImages(dir_ / "rec", 4, cv::Size(16, 16), CV_8UC1, "pgm");
  const std::int64_t t0 = 1'700'000'000'000'000'000;
  const std::vector<std::int64_t> offsets = {0, 30'000'000, 150'000'000, 180'000'000};
  {
    std::ofstream csv(dir_ / "rec" / "timestamps.csv");
    csv << "timestamp_ns\n";
    for (auto off : offsets) csv << t0 + off << "\n";
  }
  ReplayOptions o = fastOptions(dir_ / "rec");
  o.fast = false;
  ReplaySource src(o);
  ASSERT_TRUE(src.open().isOk());
  PoolSink sink(4, src.frameSize(), src.frameType(), false);
  const std::int64_t before = monotonicNs();
  ASSERT_TRUE(src.start(sink).isOk());
  ASSERT_TRUE(sink.waitForEnd());
  src.stop();
  const auto got = sink.delivered();
  ASSERT_EQ(got.size(), 4u);
  for (std::size_t i = 0; i < got.size(); ++i) {
    EXPECT_EQ(got[i].info.timestampNs, t0 + offsets[i]);
    EXPECT_GE(got[i].info.hostMonotonicNs - before, offsets[i]);
  }
}

TEST_F(ReplayTest, StopMidSleepReturnsPromptlyWithoutEndOfStream) {
  writeImages(dir_ / "slow", 5, cv::Size(16, 16), CV_8UC1, "pgm");
  ReplayOptions o = fastOptions(dir_ / "slow");
  o.fast = false;
  o.rateFps = 0.1;  // 10 s between frames
  ReplaySource src(o);
  ASSERT_TRUE(src.open().isOk());
  PoolSink sink(2, src.frameSize(), src.frameType(), false);
  ASSERT_TRUE(src.start(sink).isOk());
  ASSERT_TRUE(sink.waitForFrames(1));
  const auto t = std::chrono::steady_clock::now();
  src.stop();
  // Far less than the 10 s period: stop() did not wait out the sleep.
  EXPECT_LT(std::chrono::steady_clock::now() - t, 3s);
  EXPECT_EQ(sink.delivered().size(), 1u);
  EXPECT_EQ(sink.endCalls(), 0);
  src.stop();  // a second stop does nothing
}

TEST_F(ReplayTest, FastModeEndsWhenTheSinkStopsHandingOutFrames) {
  writeImages(dir_ / "halt", 20, cv::Size(16, 16), CV_8UC1, "pgm");
  ReplaySource src(fastOptions(dir_ / "halt"));
  ASSERT_TRUE(src.open().isOk());
  PoolSink sink(2, src.frameSize(), src.frameType(), true, 0us, true);  // keeps both frames
  ASSERT_TRUE(src.start(sink).isOk());
  ASSERT_TRUE(sink.waitForFrames(2));
  sink.setStopping();  // acquire() now returns nullptr
  ASSERT_TRUE(sink.waitForEnd());
  src.stop();
  EXPECT_EQ(sink.endCalls(), 1);
  EXPECT_FALSE(sink.endError());
  EXPECT_EQ(sink.delivered().size(), 2u);
}

// ---- video ----

// Writes noise frames with OpenCV's FFmpeg writer; falls back to the ffmpeg CLI
// from PGM frames. Returns false when neither works.
bool writeVideo(const fs::path& path, const char* fourcc, const std::vector<cv::Mat>& frames,
                double fps) {
  {
    cv::VideoWriter w(path.string(), cv::CAP_FFMPEG,
                      cv::VideoWriter::fourcc(fourcc[0], fourcc[1], fourcc[2], fourcc[3]), fps,
                      frames[0].size(), false);
    if (w.isOpened()) {
      for (const auto& f : frames) w.write(f);
      w.release();
      if (fs::exists(path) && fs::file_size(path) > 0) return true;
    }
  }
  const fs::path tmp = path.parent_path() / (path.filename().string() + ".frames");
  fs::create_directories(tmp);
  for (std::size_t i = 0; i < frames.size(); ++i) {
    char name[32];
    std::snprintf(name, sizeof name, "%06zu.pgm", i);
    cv::imwrite((tmp / name).string(), frames[i]);
  }
  const std::string codec = std::string(fourcc) == "FFV1" ? "ffv1" : "mjpeg";
  const std::string cmd = "ffmpeg -v error -y -framerate " + std::to_string(fps) + " -i '" +
                          (tmp / "%06d.pgm").string() + "' -c:v " + codec + " -pix_fmt gray '" +
                          path.string() + "'";
  const int rc = std::system(cmd.c_str());
  fs::remove_all(tmp);
  return rc == 0 && fs::exists(path);
}

std::vector<cv::Mat> noiseFrames(int n, cv::Size size) {
  std::vector<cv::Mat> out;
  for (int i = 0; i < n; ++i) {
    cv::Mat m(size, CV_8UC1);
    cv::RNG rng(static_cast<std::uint64_t>(i) + 100);
    rng.fill(m, cv::RNG::UNIFORM, 0, 256);
    out.push_back(m);
  }
  return out;
}

TEST_F(ReplayTest, LosslessVideoReadsBackExactly) {
  for (const char* name : {"cam0.mkv", "cam0.avi"}) {
    SCOPED_TRACE(name);
    const auto frames = noiseFrames(12, cv::Size(64, 48));
    const fs::path path = dir_ / name;
    if (!writeVideo(path, "FFV1", frames, 25.0)) {
      GTEST_SKIP() << "neither OpenCV's FFmpeg writer nor the ffmpeg CLI wrote FFV1 " << name;
    }
    ReplaySource src(fastOptions(path));
    ASSERT_TRUE(src.open().isOk()) << src.open().message();
    EXPECT_EQ(src.frameSize(), cv::Size(64, 48));
    EXPECT_EQ(src.frameType(), CV_8UC1);
    EXPECT_EQ(src.frameCount(), 12);
    EXPECT_EQ(src.framePeriodNs(), 40'000'000);
    auto sink = runToEnd(src);
    expectSameFrames(sink->delivered(), frames);
    EXPECT_FALSE(sink->endError()) << sink->endReason();
    EXPECT_NE(sink->endReason().find("end of recording after 12 frames"), std::string::npos)
        << sink->endReason();
  }
}

TEST_F(ReplayTest, LossyAviReadsBackClose) {
  std::vector<cv::Mat> frames;
  for (int i = 0; i < 6; ++i) {
    cv::Mat m(48, 64, CV_8UC1);
    for (int y = 0; y < m.rows; ++y) {
      for (int x = 0; x < m.cols; ++x)
        m.at<std::uint8_t>(y, x) = static_cast<std::uint8_t>(2 * x + y + i);
    }
    frames.push_back(m);
  }
  const fs::path path = dir_ / "lossy.avi";
  if (!writeVideo(path, "MJPG", frames, 10.0)) GTEST_SKIP() << "no MJPEG writer";
  ReplaySource src(fastOptions(path));
  ASSERT_TRUE(src.open().isOk()) << src.open().message();
  auto sink = runToEnd(src);
  const auto got = sink->delivered();
  ASSERT_EQ(got.size(), frames.size());
  for (std::size_t i = 0; i < got.size(); ++i) {
    EXPECT_LT(
        cv::norm(got[i].image, frames[i], cv::NORM_L1) / static_cast<double>(frames[i].total()),
        4.0)
        << "frame " << i << ": mean absolute error too large for a smooth image";
  }
}

TEST_F(ReplayTest, TruncatedVideoEndsWithAnErrorNamingTheFrame) {
  const auto frames = noiseFrames(40, cv::Size(64, 48));
  const fs::path path = dir_ / "cut.mkv";
  if (!writeVideo(path, "FFV1", frames, 10.0)) GTEST_SKIP() << "cannot write FFV1";
  fs::resize_file(path, fs::file_size(path) / 2);
  ReplaySource src(fastOptions(path));
  ASSERT_TRUE(src.open().isOk()) << src.open().message();
  ASSERT_EQ(src.frameCount(), 40) << "the container header should still give the count";
  auto sink = runToEnd(src);
  const auto got = sink->delivered();
  ASSERT_GT(got.size(), 0u);
  ASSERT_LT(got.size(), 40u);
  EXPECT_TRUE(sink->endError());
  const std::string want = "frame " + std::to_string(got.size()) + " of 40 unreadable";
  EXPECT_NE(sink->endReason().find(want), std::string::npos) << sink->endReason();
  EXPECT_NE(sink->endReason().find("cut.mkv"), std::string::npos) << sink->endReason();
  expectSameFrames(got, {frames.begin(), frames.begin() + static_cast<long>(got.size())});
  EXPECT_EQ(src.counters().at("read_errors"), 1u);
}

TEST_F(ReplayTest, VideoUsesItsCsvBesideIt) {
  const auto frames = noiseFrames(3, cv::Size(32, 16));
  const fs::path path = dir_ / "cam1.mkv";
  if (!writeVideo(path, "FFV1", frames, 10.0)) GTEST_SKIP() << "cannot write FFV1";
  std::ofstream(dir_ / "cam1.mkv.csv") << "frame,timestamp_ns\n0,5\n1,105\n2,205\n3,305\n";
  ReplaySource src(fastOptions(path));
  ASSERT_TRUE(src.open().isOk()) << src.open().message();
  auto sink = runToEnd(src);
  const auto got = sink->delivered();
  ASSERT_EQ(got.size(), 3u);
  EXPECT_EQ(got[2].info.timestampNs, 205);
}

TEST_F(ReplayTest, NotAVideoFailsToOpenNamingThePath) {
  std::ofstream(dir_ / "junk.mkv") << "definitely not matroska";
  ReplaySource src(fastOptions(dir_ / "junk.mkv"));
  const Status s = src.open();
  ASSERT_FALSE(s.isOk());
  EXPECT_NE(s.message().find("junk.mkv"), std::string::npos) << s.message();
}

TEST_F(ReplayTest, LoopingPlaysTheRecordingAgainWithMonotonicTimestampsAndSequence) {
  const auto images = writeImages(dir_ / "loop", 3, cv::Size(16, 16), CV_8UC1, "pgm");
  const std::vector<std::int64_t> ts = {1'000, 100'001'000, 200'001'000};
  {
    std::ofstream csv(dir_ / "loop" / "timestamps.csv");
    csv << "frame,timestamp_ns\n";
    for (std::size_t i = 0; i < ts.size(); ++i) csv << i << "," << ts[i] << "\n";
  }
  auto o = fastOptions(dir_ / "loop");
  o.loops = 3;
  ReplaySource src(o);
  ASSERT_TRUE(src.open().isOk()) << src.open().message();
  ASSERT_EQ(src.framePeriodNs(), 100'000'000);
  auto sink = runToEnd(src);
  const auto got = sink->delivered();
  ASSERT_EQ(got.size(), 9u);
  for (std::size_t i = 0; i < got.size(); ++i) {
    // Pass k: the recorded timestamps shifted by k * (span + one period).
    const auto pass = static_cast<std::int64_t>(i / 3);
    EXPECT_EQ(got[i].info.sequence, i);
    EXPECT_EQ(got[i].info.timestampNs, ts[i % 3] + pass * 300'000'000) << "frame " << i;
    EXPECT_EQ(cv::norm(got[i].image, images[i % 3], cv::NORM_INF), 0.0) << "frame " << i;
  }
  EXPECT_FALSE(sink->endError()) << sink->endReason();
  EXPECT_NE(sink->endReason().find("end of recording after 9 frames (3 loops)"), std::string::npos)
      << sink->endReason();

  o.loops = 0;
  ReplaySource bad(o);
  const Status s = bad.open();
  ASSERT_FALSE(s.isOk());
  EXPECT_NE(s.message().find("loops must be >= 1"), std::string::npos) << s.message();
}

TEST_F(ReplayTest, LoopingAVideoReopensItForEachPass) {
  const auto frames = noiseFrames(4, cv::Size(32, 24));
  const fs::path path = dir_ / "loop.mkv";
  if (!writeVideo(path, "FFV1", frames, 25.0)) {
    GTEST_SKIP() << "neither OpenCV's FFmpeg writer nor the ffmpeg CLI wrote FFV1";
  }
  auto o = fastOptions(path);
  o.loops = 2;
  ReplaySource src(o);
  ASSERT_TRUE(src.open().isOk()) << src.open().message();
  auto sink = runToEnd(src);
  const auto got = sink->delivered();
  ASSERT_EQ(got.size(), 8u) << sink->endReason();
  for (std::size_t i = 0; i < got.size(); ++i) {
    EXPECT_EQ(got[i].info.sequence, i);
    EXPECT_EQ(got[i].info.timestampNs,
              o.epochRealtimeNs + static_cast<std::int64_t>(i) * 40'000'000);
    EXPECT_EQ(cv::norm(got[i].image, frames[i % 4], cv::NORM_INF), 0.0) << "frame " << i;
  }
  EXPECT_FALSE(sink->endError()) << sink->endReason();
}

// ---- the decoder module ----

bool decoderModuleMapped() {
  std::ifstream maps("/proc/self/maps");
  std::string line;
  while (std::getline(maps, line)) {
    if (line.find("alignd-replay-decode.so") != std::string::npos) return true;
  }
  return false;
}

// PGM is read without the decoder module; the first PNG loads it. (The module
// stays loaded for the life of the process: ctest runs each test in a process
// of its own.)
TEST_F(ReplayTest, PgmRecordingsNeverLoadTheDecoderModule) {
  if (decoderModuleMapped()) GTEST_SKIP() << "an earlier test of this process loaded the module";
  for (int type : {CV_8UC1, CV_16UC1}) {
    const fs::path sub = dir_ / ("pgm" + std::to_string(type));
    const auto images = writeImages(sub, 4, cv::Size(24, 16), type, "pgm");
    ReplaySource src(fastOptions(sub));
    ASSERT_TRUE(src.open().isOk()) << src.open().message();
    auto sink = runToEnd(src);
    expectSameFrames(sink->delivered(), images);
    EXPECT_FALSE(sink->endError()) << sink->endReason();
  }
  EXPECT_FALSE(decoderModuleMapped());

  const auto images = writeImages(dir_ / "png", 2, cv::Size(24, 16), CV_8UC1, "png");
  ReplaySource src(fastOptions(dir_ / "png"));
  ASSERT_TRUE(src.open().isOk()) << src.open().message();
  EXPECT_TRUE(decoderModuleMapped()) << "a PNG recording loads it";
  auto sink = runToEnd(src);
  expectSameFrames(sink->delivered(), images);
}

TEST_F(ReplayTest, TruncatedPgmInTheMiddleEndsNamingTheFileAndTheShortfall) {
  const auto images = writeImages(dir_ / "cut", 4, cv::Size(20, 10), CV_16UC1, "pgm");
  const fs::path victim = dir_ / "cut" / "000002.pgm";
  fs::resize_file(victim, fs::file_size(victim) - 100);
  ReplaySource src(fastOptions(dir_ / "cut"));
  ASSERT_TRUE(src.open().isOk());
  auto sink = runToEnd(src);
  EXPECT_TRUE(sink->endError());
  EXPECT_NE(sink->endReason().find("000002.pgm"), std::string::npos) << sink->endReason();
  EXPECT_NE(sink->endReason().find("truncated (300 of 400 pixel bytes)"), std::string::npos)
      << sink->endReason();
  expectSameFrames(sink->delivered(), {images.begin(), images.begin() + 2});
}

TEST_F(ReplayTest, PgmWithAnotherMaxvalAndAMixedDirectoryAreDecoded) {
  // maxval 4095 (12-bit): left to OpenCV's decoder in the module, like before.
  fs::create_directories(dir_ / "mixed");
  cv::Mat a(4, 6, CV_16UC1);
  cv::RNG(2).fill(a, cv::RNG::UNIFORM, 0, 4096);
  {
    std::ofstream out(dir_ / "mixed" / "000000.pgm", std::ios::binary);
    out << "P5\n6 4\n4095\n";
    for (int y = 0; y < a.rows; ++y) {
      for (int x = 0; x < a.cols; ++x) {
        const auto v = a.at<std::uint16_t>(y, x);
        out.put(static_cast<char>(v >> 8)).put(static_cast<char>(v & 0xFF));
      }
    }
  }
  const cv::Mat b = noise({6, 4}, CV_16UC1, 3);
  ASSERT_TRUE(cv::imwrite((dir_ / "mixed" / "000001.png").string(), b));
  const cv::Mat c = noise({6, 4}, CV_16UC1, 4);
  ASSERT_TRUE(cv::imwrite((dir_ / "mixed" / "000002.pgm").string(), c));
  const cv::Mat first = cv::imread((dir_ / "mixed" / "000000.pgm").string(), cv::IMREAD_UNCHANGED);
  ASSERT_EQ(first.type(), CV_16UC1);
  ReplaySource src(fastOptions(dir_ / "mixed"));
  ASSERT_TRUE(src.open().isOk()) << src.open().message();
  auto sink = runToEnd(src);
  expectSameFrames(sink->delivered(), {first, b, c});
  EXPECT_FALSE(sink->endError()) << sink->endReason();
}

TEST_F(ReplayTest, AFileNamedPgmThatIsNotOneIsRefusedNamingIt) {
  writeImages(dir_ / "fake", 3, cv::Size(8, 8), CV_8UC1, "pgm");
  std::ofstream(dir_ / "fake" / "000001.pgm", std::ios::trunc) << "GIF89a, not a PGM";
  ReplaySource src(fastOptions(dir_ / "fake"));
  ASSERT_TRUE(src.open().isOk());
  auto sink = runToEnd(src);
  EXPECT_TRUE(sink->endError());
  EXPECT_NE(sink->endReason().find("000001.pgm' is not a PGM image"), std::string::npos)
      << sink->endReason();
  EXPECT_EQ(sink->delivered().size(), 1u);
}

}  // namespace
}  // namespace alignd
