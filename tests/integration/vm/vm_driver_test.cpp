// Tests of the V4L2 source and the GPIO trigger against the kernel's own
// drivers: vivid (virtual video capture) and gpio-sim (simulated GPIO chip).
// run_vm_test.sh runs this binary as the init of a small VM that has both
// drivers loaded and says where they are through the environment:
//   ALIGND_VM_VIDEO       space-separated capture nodes ("/dev/video0 /dev/video1")
//   ALIGND_VM_GPIO_CHIP   the gpio-sim chip ("gpiochip0")
//   ALIGND_VM_GPIO_SYSFS  its sysfs directory holding sim_gpioN/{value,pull}
// Without them every test skips. The DeviceRemoval* tests take the devices
// down and must run last, by themselves.
#include <chrono>
#include <condition_variable>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <memory>
#include <mutex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include "daemon/core/clock.h"
#include "daemon/core/frame_pool.h"
#include "drivers/gpio/gpio_trigger.h"
#include "drivers/v4l2/v4l2_source.h"

namespace alignd {
namespace {

using namespace std::chrono_literals;

std::string env(const char* name) {
  const char* v = std::getenv(name);
  return v != nullptr ? v : "";
}

std::vector<std::string> videoNodes() {
  std::istringstream in(env("ALIGND_VM_VIDEO"));
  std::vector<std::string> nodes;
  for (std::string s; in >> s;) nodes.push_back(s);
  return nodes;
}

// vivid's HDMI input and its 1280x1024p60 DV timings (v4l2-ctl -i 3
// --set-dv-bt-timings index=48).
constexpr int kVividHdmiInput = 3;
constexpr int kVivid1280x1024p60 = 48;

V4l2Options hdmiOptions(const std::string& node, PixelLayout layout) {
  V4l2Options o;
  o.device = node;
  o.input = kVividHdmiInput;
  o.dvTimingsIndex = kVivid1280x1024p60;
  o.pixelFormat = layout;
  o.bufferCount = 4;
  return o;
}

// A sink over a real FramePool that keeps every delivered frame's info and
// checks its image, then returns the frame to the pool.
class RecordingSink final : public FrameSink {
 public:
  RecordingSink(cv::Size size, int type) : pool_(6, size, type) {}
  Frame* acquire() override { return refuse_ ? nullptr : pool_.tryAcquire(); }
  void deliver(Frame* frame) override {
    // Read first: how many edges the log held when the source had labelled
    // this frame (it labels just before delivering).
    const std::int64_t logged = edges_ != nullptr ? edges_->count() : -1;
    double lo = 0, hi = 0;
    cv::minMaxLoc(frame->image, &lo, &hi);
    {
      std::lock_guard<std::mutex> lock(mutex_);
      infos_.push_back(frame->info);
      loggedAtDelivery_.push_back(logged);
      minValue_ = std::min(minValue_, lo);
      maxValue_ = std::max(maxValue_, hi);
      if (lo == hi) ++flatImages_;
      if (frame->image.size() != pool_.size() || frame->image.type() != pool_.type()) ++badShape_;
    }
    pool_.release(frame);
  }
  void discard(Frame* frame) override { pool_.release(frame); }
  void endOfStream(const std::string& reason, bool error) override {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      ended_ = true;
      endError_ = error;
      endReason_ = reason;
    }
    endedCv_.notify_all();
  }
  // Waits until the source ended the stream; false when it did not within `limit`.
  bool waitEnded(std::chrono::milliseconds limit) {
    std::unique_lock<std::mutex> lock(mutex_);
    return endedCv_.wait_for(lock, limit, [this] { return ended_; });
  }
  bool ended() {
    std::lock_guard<std::mutex> lock(mutex_);
    return ended_;
  }

  std::vector<FrameInfo> infos() {
    std::lock_guard<std::mutex> lock(mutex_);
    return infos_;
  }
  // Per frame in infos(): the count of `edges_` at its delivery (-1 without).
  std::vector<std::int64_t> loggedAtDelivery() {
    std::lock_guard<std::mutex> lock(mutex_);
    return loggedAtDelivery_;
  }
  const TriggerLog* edges_ = nullptr;  // set before start, to note its count per frame
  bool refuse_ = false;                // set before start: every acquire() fails
  double minValue_ = 1e9;
  double maxValue_ = -1;
  int flatImages_ = 0;
  int badShape_ = 0;
  bool ended_ = false;
  bool endError_ = false;
  std::string endReason_;

 private:
  FramePool pool_;
  std::mutex mutex_;
  std::condition_variable endedCv_;
  std::vector<FrameInfo> infos_;
  std::vector<std::int64_t> loggedAtDelivery_;
};

void expectWellFormedStream(const V4l2Source& source, RecordingSink& sink) {
  const auto infos = sink.infos();
  const auto c = source.counters();
  SCOPED_TRACE(source.name());
  EXPECT_FALSE(sink.ended()) << sink.endReason_;
  ASSERT_GE(infos.size(), 5u) << "too few frames arrived";
  EXPECT_EQ(c.at("frames"), infos.size());
  EXPECT_EQ(c.at("incomplete"), 0u);
  EXPECT_EQ(c.at("dropped_no_buffer"), 0u);
  EXPECT_EQ(sink.badShape_, 0);
  EXPECT_EQ(sink.flatImages_, 0) << "a frame with a single value: the copy did not happen";
  EXPECT_EQ(source.timestampClock(), "monotonic");
  EXPECT_EQ(c.at("timestamp_monotonic"), infos.size());
  EXPECT_EQ(source.timestampSource(), "end_of_frame") << "vivid stamps the end of frame";
  EXPECT_EQ(c.at("timestamp_end_of_frame"), infos.size());
  // Every sequence number from the first to the last is a frame or a gap; a
  // number that did not advance (vivid fills two buffers in one frame slot
  // when its thread runs late) is counted as a repeat.
  const std::uint64_t span = infos.back().sequence - infos.front().sequence + 1;
  EXPECT_EQ(span, infos.size() - c.at("sequence_repeats") + c.at("dropped_sequence_gap"));
  std::uint64_t repeats = 0;
  int badFrames = 0;  // reported up to a few: the serial console is slow
  for (std::size_t i = 0; i < infos.size() && badFrames < 5; ++i) {
    const FrameInfo& f = infos[i];
    std::string why;
    if (f.status != FrameStatus::kOk) why += " status not ok;";
    if (f.deviceTimestampNs <= 0) why += " no device timestamp;";
    // On the host's CLOCK_MONOTONIC: vivid stamps the nominal end of the frame
    // it starts filling, which may lie up to one frame period after the host
    // dequeued it, never more.
    if (f.deviceTimestampNs > f.hostMonotonicNs + source.framePeriodNs()) {
      why += " device stamp " + std::to_string(f.deviceTimestampNs) + " > host receive " +
             std::to_string(f.hostMonotonicNs) + " + one period;";
    }
    if (f.timestampNs - f.deviceTimestampNs != source.realtimeOffsetNs()) {
      why += " timestampNs is not the device stamp moved to CLOCK_REALTIME;";
    }
    // No trigger: the capture time is the driver's CLOCK_MONOTONIC stamp.
    if (f.captureNs != f.deviceTimestampNs) why += " captureNs is not the device stamp;";
    if (i > 0) {
      const FrameInfo& p = infos[i - 1];
      if (f.deviceTimestampNs <= p.deviceTimestampNs) why += " device stamp not increasing;";
      if (f.sequence < p.sequence) why += " sequence going back;";
      if (f.sequence == p.sequence) ++repeats;
    }
    if (!why.empty()) {
      ++badFrames;
      ADD_FAILURE() << "frame " << i << " (sequence " << f.sequence << "):" << why;
    }
  }
  EXPECT_EQ(repeats, c.at("sequence_repeats"));
  std::printf(
      "%s: %zu frames, %llu sequence gaps, %llu repeats, %llu poll timeouts, stamps %s/%s\n",
      source.name().c_str(), infos.size(),
      static_cast<unsigned long long>(c.at("dropped_sequence_gap")),
      static_cast<unsigned long long>(c.at("sequence_repeats")),
      static_cast<unsigned long long>(c.at("poll_timeouts")), source.timestampClock().c_str(),
      source.timestampSource().c_str());
}

// Waits until `counter` of the source reaches `n`; false when it did not
// within `limit` (a bound for a broken stream, not a timing check).
bool waitCounter(const V4l2Source& source, const char* counter, std::uint64_t n,
                 std::chrono::seconds limit) {
  const std::int64_t end = monotonicNs() + std::chrono::nanoseconds(limit).count();
  while (source.counters().at(counter) < n) {
    if (monotonicNs() > end) return false;
    std::this_thread::sleep_for(10ms);
  }
  return true;
}

class VividTest : public ::testing::Test {
 protected:
  void SetUp() override {
    nodes_ = videoNodes();
    if (nodes_.size() < 2) GTEST_SKIP() << "ALIGND_VM_VIDEO does not name two vivid nodes";
  }
  std::vector<std::string> nodes_;
};

TEST_F(VividTest, TwoNodesStreamGrey1280x1024FromHdmiInput) {
  std::vector<std::unique_ptr<V4l2Source>> sources;
  std::vector<std::unique_ptr<RecordingSink>> sinks;
  for (int cam = 0; cam < 2; ++cam) {
    auto o = hdmiOptions(nodes_[static_cast<std::size_t>(cam)], PixelLayout::kGrey);
    o.camera = cam;
    auto s = std::make_unique<V4l2Source>(o);
    const Status st = s->open();
    ASSERT_TRUE(st) << st.message();
    EXPECT_EQ(s->driverName(), "vivid");
    EXPECT_EQ(s->frameSize(), cv::Size(1280, 1024));
    EXPECT_EQ(s->frameType(), CV_8UC1);
    EXPECT_EQ(s->bufferCountGranted(), 0) << "buffers are mapped by start()";
    // 1280x1024p60 (VESA DMT): 108 MHz over 1688 x 1066.
    EXPECT_NEAR(static_cast<double>(s->framePeriodNs()), 1e9 * 1688 * 1066 / 108e6, 1000.0);
    sinks.push_back(std::make_unique<RecordingSink>(s->frameSize(), s->frameType()));
    sources.push_back(std::move(s));
  }
  for (int cam = 0; cam < 2; ++cam) {
    const Status st =
        sources[static_cast<std::size_t>(cam)]->start(*sinks[static_cast<std::size_t>(cam)]);
    ASSERT_TRUE(st) << st.message();
    EXPECT_GE(sources[static_cast<std::size_t>(cam)]->bufferCountGranted(), 4);
  }
  for (auto& s : sources) EXPECT_TRUE(waitCounter(*s, "frames", 60, 60s)) << s->name();
  for (auto& s : sources) s->stop();
  for (int cam = 0; cam < 2; ++cam) {
    expectWellFormedStream(*sources[static_cast<std::size_t>(cam)],
                           *sinks[static_cast<std::size_t>(cam)]);
    for (const auto& f : sinks[static_cast<std::size_t>(cam)]->infos()) EXPECT_EQ(f.camera, cam);
  }
}

TEST_F(VividTest, DvTimingsChosenByWidthHeightAndRate) {
  V4l2Options o = hdmiOptions(nodes_[0], PixelLayout::kGrey);
  o.dvTimingsIndex = -1;
  o.dvWidth = 1280;
  o.dvHeight = 1024;
  o.dvFps = 60;
  V4l2Source s(o);
  const Status st = s.open();
  ASSERT_TRUE(st) << st.message();
  EXPECT_EQ(s.frameSize(), cv::Size(1280, 1024));
  EXPECT_NEAR(static_cast<double>(s.framePeriodNs()), 1e9 / 60.02, 20000.0);

  V4l2Options bad = o;
  bad.device = nodes_[1];
  bad.dvFps = 37;
  V4l2Source none(bad);
  const Status err = none.open();
  ASSERT_FALSE(err);
  EXPECT_NE(err.message().find("1280x1024"), std::string::npos) << err.message();
}

TEST_F(VividTest, DvTimingsOnAWebcamInputIsAClearError) {
  V4l2Options o = hdmiOptions(nodes_[0], PixelLayout::kGrey);
  o.input = 0;  // vivid's webcam input has no DV timings
  V4l2Source s(o);
  const Status st = s.open();
  ASSERT_FALSE(st);
  EXPECT_NE(st.message().find("dv_timings_index 48"), std::string::npos) << st.message();
  EXPECT_NE(st.message().find(nodes_[0]), std::string::npos) << st.message();
}

struct FormatCase {
  PixelLayout layout;
  int cvType;
  double maxAllowed;
};

class VividFormatTest : public VividTest, public ::testing::WithParamInterface<FormatCase> {};

// On the webcam input (no DV timings) at a size set through VIDIOC_S_FMT,
// with the frame period from VIDIOC_G_PARM.
TEST_P(VividFormatTest, StreamsAndUnpacks) {
  const FormatCase fc = GetParam();
  V4l2Options o;
  o.device = nodes_[1];
  o.input = 0;
  o.pixelFormat = fc.layout;
  o.width = 640;
  o.height = 360;
  o.bufferCount = 3;
  V4l2Source s(o);
  const Status st = s.open();
  ASSERT_TRUE(st) << st.message();
  EXPECT_EQ(s.frameSize(), cv::Size(640, 360));
  EXPECT_EQ(s.frameType(), fc.cvType);
  EXPECT_GE(s.bytesPerLine(), packedRowBytes(fc.layout, 640));
  EXPECT_GT(s.framePeriodNs(), 0) << "VIDIOC_G_PARM gave no frame period";
  RecordingSink sink(s.frameSize(), s.frameType());
  ASSERT_TRUE(s.start(sink));
  EXPECT_EQ(s.bufferCountGranted(), 3);
  EXPECT_TRUE(waitCounter(s, "frames", 10, 60s));
  s.stop();
  expectWellFormedStream(s, sink);
  EXPECT_LE(sink.maxValue_, fc.maxAllowed);
  // The test pattern (colour bars) spans more than a narrow band of values.
  EXPECT_GT(sink.maxValue_ - sink.minValue_, fc.maxAllowed / 4);
}

INSTANTIATE_TEST_SUITE_P(Formats, VividFormatTest,
                         ::testing::Values(FormatCase{PixelLayout::kGrey, CV_8UC1, 255},
                                           FormatCase{PixelLayout::kY10, CV_16UC1, 1023},
                                           FormatCase{PixelLayout::kY12, CV_16UC1, 4095},
                                           FormatCase{PixelLayout::kY16, CV_16UC1, 65535},
                                           FormatCase{PixelLayout::kYuyv, CV_8UC1, 255},
                                           FormatCase{PixelLayout::kUyvy, CV_8UC1, 255}),
                         [](const auto& param) {
                           return std::string(toString(param.param.layout));
                         });

TEST_F(VividTest, NoFreePoolFrameIsCountedAsDropped) {
  V4l2Source s(hdmiOptions(nodes_[0], PixelLayout::kGrey));
  ASSERT_TRUE(s.open());
  RecordingSink sink(s.frameSize(), s.frameType());
  sink.refuse_ = true;
  ASSERT_TRUE(s.start(sink));
  EXPECT_TRUE(waitCounter(s, "dropped_no_buffer", 5, 60s));
  s.stop();
  const auto c = s.counters();
  EXPECT_EQ(c.at("frames"), 0u);
  EXPECT_GT(c.at("dropped_no_buffer"), 0u);
  EXPECT_TRUE(sink.infos().empty());
  // The source restarts after stop(), with fresh buffers.
  sink.refuse_ = false;
  ASSERT_TRUE(s.start(sink));
  EXPECT_TRUE(waitCounter(s, "frames", 5, 60s));
  s.stop();
  EXPECT_GT(s.counters().at("frames"), 0u);
}

// ---- GPIO through gpio-sim ----

class GpioSimTest : public ::testing::Test {
 protected:
  void SetUp() override {
    chip_ = env("ALIGND_VM_GPIO_CHIP");
    sysfs_ = env("ALIGND_VM_GPIO_SYSFS");
    if (chip_.empty() || sysfs_.empty()) GTEST_SKIP() << "no gpio-sim chip in the environment";
  }
  std::string simFile(int line, const char* what) const {
    return sysfs_ + "/sim_gpio" + std::to_string(line) + "/" + what;
  }
  int readValue(int line) const {
    std::ifstream in(simFile(line, "value"));
    int v = -1;
    in >> v;
    return v;
  }
  void setPull(int line, const char* pull) const {
    std::ofstream out(simFile(line, "pull"));
    out << pull;
    out.flush();
    ASSERT_TRUE(out.good()) << "writing " << simFile(line, "pull");
  }
  std::string chip_;
  std::string sysfs_;
};

TEST_F(GpioSimTest, MasterDrivesTheLineAtTheRate) {
  GpioTriggerOptions o;
  o.mode = GpioTriggerOptions::Mode::kMaster;
  o.chip = chip_;
  o.lineName = "trigger_out";  // found by name; gpio-sim line 0
  o.rateHz = 20.0;
  o.pulseWidthNs = 25'000'000;
  GpioTrigger trigger(o);
  const Status st = trigger.open();
  ASSERT_TRUE(st) << st.message();
  EXPECT_EQ(trigger.periodNs(), 50'000'000);
  EXPECT_EQ(readValue(0), 0);
  ASSERT_TRUE(trigger.start());
  // Watch the simulated line from the other side while it toggles.
  int rises = 0;
  int last = readValue(0);
  bool sawHigh = false;
  const std::int64_t end = monotonicNs() + 2'000'000'000;
  while (monotonicNs() < end) {
    const int v = readValue(0);
    if (v == 1) sawHigh = true;
    if (last == 0 && v == 1) ++rises;
    last = v;
    std::this_thread::sleep_for(2ms);
  }
  trigger.stop();
  EXPECT_EQ(readValue(0), 0) << "the line is left inactive after stop()";
  EXPECT_TRUE(sawHigh);
  EXPECT_GE(rises, 5) << "edges seen on the line from sysfs";

  const auto c = trigger.counters();
  const auto& log = trigger.log();
  const std::int64_t n = log.count();
  EXPECT_EQ(static_cast<std::uint64_t>(n), c.at("pulses"));
  EXPECT_EQ(c.at("set_errors"), 0u);
  ASSERT_GE(n, 10);
  EXPECT_GE(n, rises);
  for (std::int64_t id = 0; id < n; ++id) {
    const TriggerEvent e = log.at(id);
    EXPECT_EQ(e.id, id);
    if (id > 0) {
      EXPECT_GT(e.monotonicNs, log.at(id - 1).monotonicNs);
    }
    // The lookup finds each pulse from a time near it.
    EXPECT_EQ(log.closest(e.monotonicNs + 3'000'000, 10'000'000).id, id);
  }
  // Pulses sit on a 50 ms grid: the span over n pulses is (n - 1 + skipped
  // slots) periods, give or take one wake-up latency at each end.
  const double span = static_cast<double>(log.at(n - 1).monotonicNs - log.at(0).monotonicNs);
  const double slots = static_cast<double>(n - 1) + static_cast<double>(c.at("missed_slots"));
  EXPECT_NEAR(span / slots, 50e6, 2.5e6);
  std::printf("master: %lld pulses, %llu missed slots, mean interval %.3f ms, %d rises seen\n",
              static_cast<long long>(n), static_cast<unsigned long long>(c.at("missed_slots")),
              span / slots / 1e6, rises);
}

TEST_F(GpioSimTest, SlaveRecordsKernelTimestampsOfStrobeEdges) {
  setPull(1, "pull-down");
  GpioTriggerOptions o;
  o.mode = GpioTriggerOptions::Mode::kSlave;
  o.chip = "/dev/" + chip_;  // by path this time
  o.lineOffset = 1;
  GpioTrigger trigger(o);
  const Status st = trigger.open();
  ASSERT_TRUE(st) << st.message();
  ASSERT_TRUE(trigger.start());
  constexpr int kEdges = 10;
  std::vector<std::int64_t> before(kEdges), fallAt(kEdges);
  for (int i = 0; i < kEdges; ++i) {
    before[static_cast<std::size_t>(i)] = monotonicNs();
    setPull(1, "pull-up");
    std::this_thread::sleep_for(20ms);
    fallAt[static_cast<std::size_t>(i)] = monotonicNs();
    setPull(1, "pull-down");  // falling edges are not requested: no events
    std::this_thread::sleep_for(20ms);
  }
  for (int i = 0; i < 200 && trigger.log().count() < kEdges; ++i) std::this_thread::sleep_for(10ms);
  trigger.stop();
  const auto c = trigger.counters();
  EXPECT_EQ(c.at("events"), static_cast<std::uint64_t>(kEdges));
  EXPECT_EQ(c.at("read_errors"), 0u);
  EXPECT_EQ(c.at("realtime_stamps"), 0u) << "Linux >= 5.7 stamps line events on CLOCK_MONOTONIC";
  ASSERT_EQ(trigger.log().count(), kEdges);
  for (int i = 0; i < kEdges; ++i) {
    const TriggerEvent e = trigger.log().at(i);
    EXPECT_EQ(e.id, i);
    // The kernel stamped the edge after we raised the pull and before we dropped it.
    EXPECT_GE(e.monotonicNs, before[static_cast<std::size_t>(i)]) << "edge " << i;
    EXPECT_LE(e.monotonicNs, fallAt[static_cast<std::size_t>(i)]) << "edge " << i;
  }
  std::printf("slave: %lld events, first edge %lld ns after the pull-up write\n",
              static_cast<long long>(trigger.log().count()),
              static_cast<long long>(trigger.log().at(0).monotonicNs - before[0]));
}

TEST_F(GpioSimTest, UnknownLineNameIsAClearError) {
  GpioTriggerOptions o;
  o.chip = chip_;
  o.lineName = "no_such_line";
  GpioTrigger trigger(o);
  const Status st = trigger.open();
  ASSERT_FALSE(st);
  EXPECT_NE(st.message().find("no such GPIO line"), std::string::npos) << st.message();
  EXPECT_NE(st.message().find(chip_), std::string::npos) << st.message();
}

// The two parts together: a master trigger's pulses label the frames of a V4L2
// source. vivid is not triggered by the line, so the labels are simply the
// nearest pulses, which is what is checked. A frame is labelled when it is
// dequeued, before the next pulse exists, so the tolerance is two trigger
// periods: the previous pulse is always within it, even with the pulse jitter
// of an emulated VM.
TEST_F(GpioSimTest, V4l2FramesAreLabelledWithTheNearestPulse) {
  const auto nodes = videoNodes();
  if (nodes.empty()) GTEST_SKIP() << "no vivid node";
  GpioTriggerOptions go;
  go.chip = chip_;
  go.lineOffset = 0;
  go.rateHz = 20.0;
  go.pulseWidthNs = 10'000'000;
  GpioTrigger trigger(go);
  ASSERT_TRUE(trigger.open());
  V4l2Options vo = hdmiOptions(nodes[0], PixelLayout::kGrey);
  vo.triggers = &trigger.log();
  constexpr std::int64_t kTolerance = 100'000'000;  // two periods at 20 Hz
  vo.triggerToleranceNs = kTolerance;
  V4l2Source source(vo);
  ASSERT_TRUE(source.open());
  RecordingSink sink(source.frameSize(), source.frameType());
  sink.edges_ = &trigger.log();
  ASSERT_TRUE(trigger.start());
  std::this_thread::sleep_for(200ms);  // the first pulses
  ASSERT_TRUE(source.start(sink));
  std::this_thread::sleep_for(2s);
  source.stop();
  trigger.stop();
  const auto infos = sink.infos();
  const auto logged = sink.loggedAtDelivery();
  ASSERT_GE(infos.size(), 5u);
  ASSERT_EQ(logged.size(), infos.size());
  int labelled = 0;
  for (std::size_t i = 0; i < infos.size(); ++i) {
    const FrameInfo& f = infos[i];
    if (f.triggerId < 0) {
      EXPECT_EQ(f.captureNs, f.deviceTimestampNs);  // vivid stamps CLOCK_MONOTONIC
      continue;
    }
    ++labelled;
    const TriggerEvent got = trigger.log().at(f.triggerId);
    ASSERT_EQ(got.id, f.triggerId);
    EXPECT_LE(std::abs(got.monotonicNs - f.deviceTimestampNs), kTolerance);
    // The capture time is the edge's, not the driver's stamp.
    EXPECT_EQ(f.captureNs, got.monotonicNs);
    // The nearest pulse now, unless that one was not yet in the log when the
    // frame was labelled. Told by the log's count at delivery, not by the
    // edge's time: the trigger thread stamps an edge before it logs it, and
    // under an emulated VM's load it can log it 100 ms and more later.
    const TriggerEvent nearest = trigger.log().closest(f.deviceTimestampNs, kTolerance);
    if (nearest.id != f.triggerId) {
      EXPECT_GE(nearest.id, logged[i])
          << "pulse " << nearest.id << " was nearer and logged (" << logged[i]
          << " edges) when frame " << f.sequence << " got pulse " << f.triggerId;
    }
  }
  // Only frames dequeued in a gap of more than two periods in the pulse train
  // (a descheduled trigger thread) may go unlabelled.
  EXPECT_GE(labelled * 10, static_cast<int>(infos.size()) * 9)
      << labelled << " of " << infos.size() << " frames labelled";
}

// ---- devices that go away under a running source ----
// They take the devices down for good: run_vm_test.sh runs them after all
// others (--gtest_filter=DeviceRemoval*).

bool writeSysfs(const std::string& path, const std::string& value) {
  std::ofstream out(path);
  out << value;
  out.flush();
  return out.good();
}

TEST(DeviceRemovalTest, V4l2SourceReportsAnUnboundDeviceAndStopsCleanly) {
  const auto nodes = videoNodes();
  if (nodes.empty()) GTEST_SKIP() << "no vivid node";
  const std::string node = nodes.back();
  // /sys/class/video4linux/videoN/device -> .../vivid.M: the platform device.
  const std::filesystem::path link =
      "/sys/class/video4linux/" + std::filesystem::path(node).filename().string() + "/device";
  std::error_code ec;
  const std::string platformDevice = std::filesystem::read_symlink(link, ec).filename().string();
  ASSERT_FALSE(ec) << link << ": " << ec.message();
  ASSERT_EQ(platformDevice.rfind("vivid.", 0), 0u) << platformDevice;

  auto source = std::make_unique<V4l2Source>(hdmiOptions(node, PixelLayout::kGrey));
  ASSERT_TRUE(source->open());
  RecordingSink sink(source->frameSize(), source->frameType());
  ASSERT_TRUE(source->start(sink));
  for (int i = 0; i < 500 && source->counters().at("frames") < 5; ++i)
    std::this_thread::sleep_for(10ms);
  ASSERT_GE(source->counters().at("frames"), 5u) << "the stream did not start";

  // Unbind the driver from the device while it streams: the node goes away
  // under the open file, as when a USB camera is unplugged.
  ASSERT_TRUE(writeSysfs("/sys/bus/platform/drivers/vivid/unbind", platformDevice));
  ASSERT_TRUE(sink.waitEnded(10s)) << "the source did not notice the device going away";
  EXPECT_TRUE(sink.endError_);
  EXPECT_NE(sink.endReason_.find(node), std::string::npos) << sink.endReason_;
  std::printf("v4l2 after unbind: %s (%llu frames before)\n", sink.endReason_.c_str(),
              static_cast<unsigned long long>(source->counters().at("frames")));
  const std::uint64_t frames = source->counters().at("frames");
  source->stop();
  EXPECT_EQ(source->counters().at("frames"), frames);
  source.reset();  // closes the file of the removed node

  // Opening it again is a clear error, not a crash.
  V4l2Source again(hdmiOptions(node, PixelLayout::kGrey));
  const Status st = again.open();
  ASSERT_FALSE(st);
  EXPECT_NE(st.message().find(node), std::string::npos) << st.message();
}

class DeviceRemovalGpioTest : public GpioSimTest {};

TEST_F(DeviceRemovalGpioTest, TriggerReportsAChipTakenDownUnderIt) {
  const std::string live = "/sys/kernel/config/gpio-sim/chip0/live";
  if (!std::filesystem::exists(live)) GTEST_SKIP() << live << " missing";
  GpioTriggerOptions mo;
  mo.chip = chip_;
  mo.lineOffset = 0;
  mo.rateHz = 50.0;
  mo.pulseWidthNs = 5'000'000;
  GpioTrigger master(mo);
  GpioTriggerOptions so;
  so.mode = GpioTriggerOptions::Mode::kSlave;
  so.chip = chip_;
  so.lineOffset = 1;
  GpioTrigger slave(so);
  ASSERT_TRUE(master.open());
  ASSERT_TRUE(slave.open());
  ASSERT_TRUE(master.start());
  ASSERT_TRUE(slave.start());
  for (int i = 0; i < 500 && master.log().count() < 3; ++i) std::this_thread::sleep_for(10ms);
  ASSERT_GE(master.log().count(), 3);
  EXPECT_FALSE(master.lost());
  EXPECT_FALSE(slave.lost());

  // Take the simulated chip down while both lines are requested.
  ASSERT_TRUE(writeSysfs(live, "0"));
  for (int i = 0; i < 1000 && !(master.lost() && slave.lost()); ++i) {
    std::this_thread::sleep_for(10ms);
  }
  EXPECT_TRUE(master.lost()) << "master pulses: " << master.log().count();
  EXPECT_TRUE(slave.lost());
  EXPECT_EQ(master.counters().at("lost"), 1u);
  EXPECT_GE(master.counters().at("set_errors"), 1u);
  std::printf("gpio after the chip went: master '%s', slave '%s'\n", master.lostReason().c_str(),
              slave.lostReason().c_str());
  const std::int64_t pulses = master.log().count();
  master.stop();
  slave.stop();
  EXPECT_EQ(master.log().count(), pulses);
  const Status again = master.start();
  EXPECT_FALSE(again);
  EXPECT_NE(again.message().find("gone"), std::string::npos) << again.message();
}

}  // namespace
}  // namespace alignd
