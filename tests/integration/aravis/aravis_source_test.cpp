// AravisSource against two real arv-fake-gv-camera-0.8 processes (GigE Vision
// control and stream protocols over UDP) on 127.0.0.1 and 127.0.0.2, built
// from config sections through the source registry as alignd builds them.
// The pipeline's side is a recording FrameSink over a real FramePool; pairs
// are made by the real FramePairer from the frames in arrival order.
#include <algorithm>
#include <iterator>
#include <map>
#include <memory>
#include <mutex>
#include <set>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <yaml-cpp/yaml.h>

#include "daemon/core/clock.h"
#include "daemon/core/frame_pool.h"
#include "daemon/core/yaml_reader.h"
#include "daemon/pipeline/frame_pairer.h"
#include "drivers/aravis/aravis_source.h"
#include "drivers/source_registry.h"
#include "tests/integration/aravis/fake_gige_rig.h"

namespace alignd {
namespace {

using namespace std::chrono_literals;
using test::eventually;
using test::FakeCamera;

const auto* const kEnvironment = ::testing::AddGlobalTestEnvironment(new test::FakeGigeEnvironment);

#define SKIP_WITHOUT_FAKE_CAMERAS()                                      \
  do {                                                                   \
    (void)kEnvironment;                                                  \
    if (!test::skipReason().empty()) GTEST_SKIP() << test::skipReason(); \
  } while (0)

struct Record {
  FrameInfo info;
  double mean = 0.0;  // of the image, to see that pixels were copied
};

// Every camera's frames, in the order they arrived.
class Recorder {
 public:
  void add(const Record& r) {
    std::lock_guard lock(mutex_);
    records_.push_back(r);
  }
  std::vector<Record> all() const {
    std::lock_guard lock(mutex_);
    return records_;
  }
  std::vector<Record> of(int camera) const {
    std::vector<Record> out;
    for (const Record& r : all()) {
      if (r.info.camera == camera) out.push_back(r);
    }
    return out;
  }
  std::size_t count(int camera) const { return of(camera).size(); }

 private:
  mutable std::mutex mutex_;
  std::vector<Record> records_;
};

// The pipeline's hand-off, reduced to a pool and a record of what came.
class RecordingSink final : public FrameSink {
 public:
  RecordingSink(cv::Size size, int type, Recorder& recorder)
      : pool_(8, size, type), recorder_(recorder) {}
  Frame* acquire() override { return pool_.tryAcquire(); }
  void deliver(Frame* frame) override {
    recorder_.add({frame->info, cv::mean(frame->image)[0]});
    pool_.release(frame);
  }
  void discard(Frame* frame) override { pool_.release(frame); }
  void endOfStream(const std::string& reason, bool /*error*/) override { ended_ = reason; }

 private:
  FramePool pool_;
  Recorder& recorder_;
  std::string ended_;
};

// Builds a source from an `aravis:` section as alignd does; errors collected.
std::unique_ptr<FrameSource> makeSource(const std::string& yaml, int camera,
                                        std::vector<std::string>* errors = nullptr) {
  auto list = std::make_shared<std::vector<std::string>>();
  YamlSection section(YAML::Load(yaml), "cameras[" + std::to_string(camera) + "].aravis", list);
  SourceContext ctx;
  ctx.camera = camera;
  auto source = SourceRegistry::builtin().create("aravis", section, ctx);
  if (errors != nullptr) *errors = *list;
  return source;
}

std::string describe(const FrameSource& s) {
  std::string out = s.name() + ":";
  for (const auto& [key, value] : s.counters()) {
    if (value != 0) out += " " + key + "=" + std::to_string(value);
  }
  return out;
}

AravisSource& aravis(std::unique_ptr<FrameSource>& s) {
  return static_cast<AravisSource&>(*s);
}

std::uint64_t counter(const FrameSource& s, const std::string& key) {
  const SourceCounters c = s.counters();
  auto it = c.find(key);
  return it == c.end() ? ~0ull : it->second;
}

// Two sources on the two fake cameras, opened and started with recording sinks.
class TwoCameras {
 public:
  TwoCameras(const std::string& section0, const std::string& section1) {
    sources[0] = makeSource(section0, 0);
    sources[1] = makeSource(section1, 1);
  }
  ~TwoCameras() { stop(); }

  ::testing::AssertionResult start() {
    for (int c = 0; c < 2; ++c) {
      if (!sources[c]) return ::testing::AssertionFailure() << "camera " << c << ": config";
      Status s = sources[c]->open();
      if (!s) return ::testing::AssertionFailure() << s.message();
      sinks[c] = std::make_unique<RecordingSink>(sources[c]->frameSize(), sources[c]->frameType(),
                                                 recorder);
    }
    for (int c = 0; c < 2; ++c) {
      Status s = sources[c]->start(*sinks[c]);
      if (!s) return ::testing::AssertionFailure() << s.message();
    }
    return ::testing::AssertionSuccess();
  }
  void stop() {
    for (auto& s : sources) {
      if (s) s->stop();
    }
  }

  std::unique_ptr<FrameSource> sources[2];
  std::unique_ptr<RecordingSink> sinks[2];
  Recorder recorder;
};

// The fake camera's sensor is 2048x2048; its default region 512x512 is kept
// (0 would mean the whole sensor).
std::string section(const std::string& address, const std::string& extra) {
  return "address: " + address + "\nregion: {width: 512, height: 512}\n" + extra;
}

TEST(AravisConfig, ErrorsNameTheFieldAndTheReason) {
  std::vector<std::string> errors;
  EXPECT_EQ(makeSource("pixel_format: Mono8\n", 0, &errors), nullptr);
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_EQ(errors[0],
            "field 'cameras[0].aravis.address': one of address, device_id or serial is required");

  EXPECT_EQ(makeSource("address: camera-1\n", 0, &errors), nullptr);
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_NE(errors[0].find("'cameras[0].aravis.address': 'camera-1' is not an IPv4 address"),
            std::string::npos)
      << errors[0];

  EXPECT_EQ(makeSource("address: 10.0.0.1\npixel_format: RGB8\nexposure: 10\n", 1, &errors),
            nullptr);
  ASSERT_EQ(errors.size(), 2u);
  EXPECT_NE(errors[0].find("'cameras[1].aravis.pixel_format': expected one of Mono8"),
            std::string::npos)
      << errors[0];
  EXPECT_NE(errors[1].find("cameras[1].aravis.exposure"), std::string::npos) << errors[1];

  EXPECT_EQ(makeSource("address: 10.0.0.1\ntrigger: {mode: software}\n", 0, &errors), nullptr);
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_NE(errors[0].find("'cameras[0].aravis.trigger.rate': missing"), std::string::npos)
      << errors[0];

  EXPECT_EQ(makeSource("address: 10.0.0.1\nframe_rate: 5\ntrigger: {mode: software, rate: 5}\n", 0,
                       &errors),
            nullptr);
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_NE(errors[0].find("'cameras[0].aravis.frame_rate': not with trigger mode software"),
            std::string::npos)
      << errors[0];

  EXPECT_EQ(makeSource("address: 10.0.0.1\ntrigger: {mode: free_run, source: Line1}\n", 0, &errors),
            nullptr);
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_NE(errors[0].find("'cameras[0].aravis.trigger.source': only with mode: hardware"),
            std::string::npos)
      << errors[0];

  // The rig is fired together: one rate for all its software-triggered cameras.
  auto first = makeSource("address: 10.0.0.1\ntrigger: {mode: software, rate: 5}\n", 0, &errors);
  ASSERT_NE(first, nullptr);
  EXPECT_EQ(makeSource("address: 10.0.0.2\ntrigger: {mode: software, rate: 4}\n", 1, &errors),
            nullptr);
  ASSERT_EQ(errors.size(), 1u);
  EXPECT_NE(errors[0].find("'cameras[1].aravis.trigger.rate': must be the same"), std::string::npos)
      << errors[0];
}

TEST(AravisSource, FreeRunFramesArriveFromBothCamerasWithTheirMetadata) {
  SKIP_WITHOUT_FAKE_CAMERAS();
  FakeCamera cam0(test::kAddress0, "ALIGND0");
  FakeCamera cam1(test::kAddress1, "ALIGND1");
  ASSERT_TRUE(cam0.start());
  ASSERT_TRUE(cam1.start());
  TwoCameras rig(section(test::kAddress0, "serial: ALIGND0\nframe_rate: 10\n"),
                 section(test::kAddress1, "frame_rate: 10\nexposure_us: 5000\ngain: 2\n"));
  const std::int64_t startedRealtime = realtimeNs();
  const std::int64_t startedMonotonic = monotonicNs();
  ASSERT_TRUE(rig.start());
  EXPECT_EQ(rig.sources[0]->name(), "aravis:127.0.0.1");
  EXPECT_EQ(rig.sources[0]->frameSize(), cv::Size(test::kFakeWidth, test::kFakeHeight));
  EXPECT_EQ(rig.sources[0]->frameType(), CV_8UC1);
  EXPECT_NEAR(static_cast<double>(rig.sources[1]->framePeriodNs()), 1e8, 1e6);
  ASSERT_TRUE(
      eventually([&] { return rig.recorder.count(0) >= 10 && rig.recorder.count(1) >= 10; }, 30s));
  rig.stop();
  const std::int64_t stoppedRealtime = realtimeNs();

  for (int c = 0; c < 2; ++c) {
    SCOPED_TRACE("camera " + std::to_string(c));
    const auto records = rig.recorder.of(c);
    for (std::size_t i = 0; i < records.size(); ++i) {
      const FrameInfo& f = records[i].info;
      EXPECT_EQ(f.camera, c);
      EXPECT_EQ(f.status, FrameStatus::kOk);
      EXPECT_EQ(f.triggerId, -1);
      EXPECT_GT(f.deviceTimestampNs, 0);
      EXPECT_GT(f.hostMonotonicNs, 0);
      EXPECT_GE(f.hostRealtimeNs, startedRealtime);
      EXPECT_LE(f.hostRealtimeNs, stoppedRealtime);
      // UTC for the files: host receive time of the image, before it was popped.
      EXPECT_GE(f.timestampNs, startedRealtime);
      EXPECT_LE(f.timestampNs, f.hostRealtimeNs + 1000);
      // The capture clock without a trigger: the same receipt on CLOCK_MONOTONIC.
      EXPECT_GE(f.captureNs, startedMonotonic);
      EXPECT_LE(f.captureNs, f.hostMonotonicNs + 1000);
      EXPECT_NEAR(static_cast<double>(f.hostRealtimeNs - f.timestampNs),
                  static_cast<double>(f.hostMonotonicNs - f.captureNs), 1e6);
      EXPECT_GT(records[i].mean, 0.0);  // the fake camera's pattern, copied
      if (i > 0) {
        const FrameInfo& prev = records[i - 1].info;
        EXPECT_GT(f.sequence, prev.sequence);
        EXPECT_GT(f.deviceTimestampNs, prev.deviceTimestampNs);
        EXPECT_GT(f.hostMonotonicNs, prev.hostMonotonicNs);
      }
    }
    const FrameSource& s = *rig.sources[c];
    EXPECT_EQ(counter(s, "frames"), records.size());
    EXPECT_EQ(counter(s, "connected"), 0u);  // stopped
    EXPECT_EQ(counter(s, "drop_missing_packets"), 0u);
    EXPECT_GE(counter(s, "stream_completed_buffers"), records.size());
    EXPECT_EQ(counter(s, "stream_failures"), 0u);
    EXPECT_GT(counter(s, "stream_received_packets"), 0u);
  }
}

TEST(AravisSource, ASerialThatDoesNotMatchTheAddressIsAnError) {
  SKIP_WITHOUT_FAKE_CAMERAS();
  FakeCamera cam1(test::kAddress1, "ALIGND1");
  ASSERT_TRUE(cam1.start());
  auto source = makeSource(section(test::kAddress1, "serial: ALIGND0\n"), 1);
  ASSERT_NE(source, nullptr);
  Status s = source->open();
  ASSERT_FALSE(s);
  EXPECT_EQ(s.message(),
            "aravis:127.0.0.2: serial is 'ALIGND1', the configuration expects 'ALIGND0'");
}

TEST(AravisSource, ARegionIsAppliedAndKept) {
  SKIP_WITHOUT_FAKE_CAMERAS();
  FakeCamera cam0(test::kAddress0, "ALIGND0");
  ASSERT_TRUE(cam0.start());
  auto source =
      makeSource("address: 127.0.0.1\nregion: {x: 16, y: 8, width: 320, height: 240}\n", 0);
  ASSERT_NE(source, nullptr);
  Status s = source->open();
  ASSERT_TRUE(s) << s.message();
  EXPECT_EQ(source->frameSize(), cv::Size(320, 240));
  Recorder recorder;
  RecordingSink sink(source->frameSize(), source->frameType(), recorder);
  ASSERT_TRUE(source->start(sink));
  ASSERT_TRUE(eventually([&] { return recorder.count(0) >= 3; }, 30s));
  source->stop();
  EXPECT_EQ(counter(*source, "dropped_format_mismatch"), 0u);
}

// The pairs the real pairer makes of the frames in the order they arrived.
struct Pairing {
  std::vector<std::array<FrameInfo, 2>> sets;
  std::vector<std::int64_t> captureNs;  // each set's (FrameSet::captureNs)
  std::uint64_t unmatched[2] = {0, 0};
};

Pairing pairInArrivalOrder(const std::vector<Record>& records, std::int64_t periodNs) {
  class Collect final : public PairingOutput {
   public:
    explicit Collect(Pairing& p) : p_(p) {}
    void onSet(const FrameSet& set) override {
      p_.sets.push_back({set.frames[0]->info, set.frames[1]->info});
      p_.captureNs.push_back(set.captureNs);
    }
    void onUnmatched(Frame* frame) override { ++p_.unmatched[frame->info.camera]; }

   private:
    Pairing& p_;
  };
  Pairing result;
  Collect out(result);
  PairingOptions options;
  options.cameras = 2;
  options.toleranceNs = periodNs / 4;
  options.maxWaitNs = 2 * periodNs;
  FramePairer pairer(options);
  std::vector<Frame> frames(records.size());
  for (std::size_t i = 0; i < records.size(); ++i) {
    frames[i].info = records[i].info;
    pairer.add(&frames[i], out);
  }
  pairer.flush(out);
  return result;
}

TEST(AravisSource, SoftwareTriggerGivesBothCamerasTheSameTriggerIds) {
  SKIP_WITHOUT_FAKE_CAMERAS();
  FakeCamera cam0(test::kAddress0, "ALIGND0");
  FakeCamera cam1(test::kAddress1, "ALIGND1");
  ASSERT_TRUE(cam0.start());
  ASSERT_TRUE(cam1.start());
  const std::string trigger = "trigger: {mode: software, rate: 10}\n";
  TwoCameras rig(section(test::kAddress0, trigger), section(test::kAddress1, trigger));
  ASSERT_TRUE(rig.start());
  EXPECT_EQ(rig.sources[0]->framePeriodNs(), 100'000'000);
  ASSERT_TRUE(
      eventually([&] { return rig.recorder.count(0) >= 30 && rig.recorder.count(1) >= 30; }, 60s));
  rig.stop();

  std::vector<std::int64_t> ids[2];
  for (int c = 0; c < 2; ++c) {
    for (const Record& r : rig.recorder.of(c)) ids[c].push_back(r.info.triggerId);
    ASSERT_FALSE(ids[c].empty());
    EXPECT_EQ(ids[c].front(), 0) << "camera " << c << " missed the first firing";
    for (std::size_t i = 1; i < ids[c].size(); ++i) EXPECT_GT(ids[c][i], ids[c][i - 1]);
    EXPECT_EQ(counter(*rig.sources[c], "trigger_unmatched"), 0u);
    EXPECT_EQ(counter(*rig.sources[c], "frames"), ids[c].size());
    EXPECT_GE(counter(*rig.sources[c], "triggers_sent"), ids[c].size());
  }
  // Both cameras answered the same firings. The fake camera polls its
  // trigger register every 40 ms, so on a loaded machine it can miss a firing
  // now and then: such a firing must be counted by that camera as skipped,
  // and only then may its partner's frame of that firing stay unmatched.
  std::vector<std::int64_t> only[2];
  std::set_difference(ids[0].begin(), ids[0].end(), ids[1].begin(), ids[1].end(),
                      std::back_inserter(only[0]));
  std::set_difference(ids[1].begin(), ids[1].end(), ids[0].begin(), ids[0].end(),
                      std::back_inserter(only[1]));
  const std::uint64_t skipped[2] = {counter(*rig.sources[0], "trigger_skipped"),
                                    counter(*rig.sources[1], "trigger_skipped")};
  EXPECT_LE(only[1].size(), skipped[0]) << describe(*rig.sources[0]);
  EXPECT_LE(only[0].size(), skipped[1]) << describe(*rig.sources[1]);
  EXPECT_LE(only[0].size() + only[1].size(), ids[0].size() / 10)
      << "more than one firing in ten missed: " << describe(*rig.sources[0]) << "\n"
      << describe(*rig.sources[1]);

  const Pairing pairing = pairInArrivalOrder(rig.recorder.all(), 100'000'000);
  EXPECT_EQ(pairing.sets.size(), ids[0].size() - only[0].size());
  EXPECT_EQ(pairing.unmatched[0], static_cast<std::uint64_t>(only[0].size()));
  EXPECT_EQ(pairing.unmatched[1], static_cast<std::uint64_t>(only[1].size()));
  // One firing: received close together (the fake camera looks at its
  // trigger register every 40 ms, so up to ~40 ms apart plus scheduling on a
  // loaded machine). Frames of different firings given one id would be a
  // period (100 ms) apart in every set: the median gap is under half a
  // period, and no set's reaches one and a half.
  std::vector<std::int64_t> gaps;
  for (const auto& set : pairing.sets) {
    EXPECT_EQ(set[0].triggerId, set[1].triggerId);
    gaps.push_back(std::abs(set[0].timestampNs - set[1].timestampNs));
    EXPECT_LT(gaps.back(), 150'000'000) << "trigger " << set[0].triggerId;
  }
  ASSERT_FALSE(gaps.empty());
  std::nth_element(gaps.begin(), gaps.begin() + gaps.size() / 2, gaps.end());
  EXPECT_LT(gaps[gaps.size() / 2], 50'000'000) << "median gap between the cameras";
}

// A software-triggered frame's capture time is the firing's (CLOCK_MONOTONIC,
// taken just before the command went out), not its receipt: the fake camera
// looks at its trigger register every 40 ms, so receipts trail the firing by
// 0-40 ms plus the transfer, while the firings keep the group's grid and the
// two cameras' firings of one id leave together.
TEST(AravisSource, SoftwareTriggeredFramesCarryTheFiringTime) {
  SKIP_WITHOUT_FAKE_CAMERAS();
  FakeCamera cam0(test::kAddress0, "ALIGND0");
  FakeCamera cam1(test::kAddress1, "ALIGND1");
  ASSERT_TRUE(cam0.start());
  ASSERT_TRUE(cam1.start());
  constexpr std::int64_t kPeriod = 100'000'000;
  const std::string trigger = "trigger: {mode: software, rate: 10}\n";
  TwoCameras rig(section(test::kAddress0, trigger), section(test::kAddress1, trigger));
  const std::int64_t startedMonotonic = monotonicNs();
  ASSERT_TRUE(rig.start());
  ASSERT_TRUE(
      eventually([&] { return rig.recorder.count(0) >= 30 && rig.recorder.count(1) >= 30; }, 60s));
  rig.stop();

  auto median = [](std::vector<std::int64_t> v) {
    std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(v.size() / 2), v.end());
    return v[v.size() / 2];
  };
  std::map<std::int64_t, std::int64_t> firedAt[2];  // trigger id -> capture time
  for (int c = 0; c < 2; ++c) {
    SCOPED_TRACE("camera " + std::to_string(c));
    const auto records = rig.recorder.of(c);
    std::vector<std::int64_t> offGrid;  // how far each step is from the ids' steps
    std::vector<std::int64_t> delay;    // receipt (pop) minus capture time
    for (std::size_t i = 0; i < records.size(); ++i) {
      const FrameInfo& f = records[i].info;
      ASSERT_GE(f.triggerId, 0);
      firedAt[c][f.triggerId] = f.captureNs;
      EXPECT_GE(f.captureNs, startedMonotonic);
      EXPECT_LT(f.captureNs, f.hostMonotonicNs) << "a firing after the frame came";
      delay.push_back(f.hostMonotonicNs - f.captureNs);
      if (i == 0) continue;
      const FrameInfo& prev = records[i - 1].info;
      EXPECT_GT(f.captureNs, prev.captureNs);
      offGrid.push_back(
          std::abs((f.captureNs - prev.captureNs) - (f.triggerId - prev.triggerId) * kPeriod));
    }
    ASSERT_GE(offGrid.size(), 20u);
    EXPECT_LT(median(offGrid), 5'000'000) << "the firings' steps are the group's period";
    EXPECT_GT(median(delay), 0);
  }
  // One firing, both cameras: their capture times lie within the pairing
  // tolerance of each other, and the set's is the reference camera's.
  const Pairing pairing = pairInArrivalOrder(rig.recorder.all(), kPeriod);
  ASSERT_GE(pairing.sets.size(), 20u);
  std::vector<std::int64_t> apart;
  for (std::size_t k = 0; k < pairing.sets.size(); ++k) {
    const auto& set = pairing.sets[k];
    EXPECT_EQ(set[0].triggerId, set[1].triggerId);
    EXPECT_EQ(pairing.captureNs[k], set[0].captureNs);
    EXPECT_EQ(set[0].captureNs, firedAt[0][set[0].triggerId]);
    EXPECT_LE(std::abs(pairing.captureNs[k] - set[1].captureNs), kPeriod / 4)
        << "trigger " << set[0].triggerId;
    apart.push_back(std::abs(set[0].captureNs - set[1].captureNs));
    if (k > 0) {
      EXPECT_GT(pairing.captureNs[k], pairing.captureNs[k - 1]);
    }
  }
  EXPECT_LT(median(apart), 5'000'000) << "the cameras' firings of one id go out together";
}

TEST(AravisSource, ALostCameraReconnectsWhileTheOtherKeepsStreaming) {
  SKIP_WITHOUT_FAKE_CAMERAS();
  FakeCamera cam0(test::kAddress0, "ALIGND0");
  FakeCamera cam1(test::kAddress1, "ALIGND1");
  ASSERT_TRUE(cam0.start());
  ASSERT_TRUE(cam1.start());
  const std::string extra =
      "trigger: {mode: software, rate: 10}\nreconnect: {initial_ms: 100, max_ms: 400}\n";
  TwoCameras rig(section(test::kAddress0, extra), section(test::kAddress1, extra));
  ASSERT_TRUE(rig.start());
  AravisSource& lost = aravis(rig.sources[1]);
  ASSERT_TRUE(eventually([&] { return rig.recorder.count(1) >= 5; }, 30s));

  const std::size_t atUnplug = rig.recorder.count(0);
  cam1.kill(SIGKILL);  // unplugged
  ASSERT_TRUE(eventually([&] { return !lost.connected(); }, 30s));
  EXPECT_EQ(counter(lost, "connection_lost"), 1u);
  // Until it was found lost (its trigger command went unanswered through the
  // GVCP retries, about 2.5 s: 25 firings) the other camera was fired on.
  EXPECT_GE(rig.recorder.count(0), atUnplug + 5);
  // The other camera keeps streaming while this one is away.
  const std::size_t before = rig.recorder.count(0);
  const std::size_t lostFrames = rig.recorder.count(1);
  ASSERT_TRUE(eventually([&] { return rig.recorder.count(0) >= before + 10; }, 30s));
  EXPECT_FALSE(lost.connected());
  EXPECT_EQ(rig.recorder.count(1), lostFrames);
  EXPECT_TRUE(aravis(rig.sources[0]).connected());
  EXPECT_TRUE(eventually([&] { return counter(lost, "reconnect_attempts") >= 1; }, 30s));

  ASSERT_TRUE(cam1.start());  // plugged in again
  ASSERT_TRUE(eventually([&] { return lost.connected(); }, 60s));
  EXPECT_EQ(counter(lost, "reconnects"), 1u);
  // One more than the 10 pairs asked for below: stopping the rig may cut the
  // last firing after one camera's frame arrived and before the other's.
  ASSERT_TRUE(eventually([&] { return rig.recorder.count(1) >= lostFrames + 11; }, 30s));
  rig.stop();

  // Pairs resume: the frames after the reconnection answer firings that the
  // other camera answered too (up to the last firing camera 0 delivered).
  std::set<std::int64_t> ids0;
  for (const Record& r : rig.recorder.of(0)) ids0.insert(r.info.triggerId);
  const std::int64_t last0 = ids0.empty() ? -1 : *ids0.rbegin();
  const auto after = rig.recorder.of(1);
  std::size_t resumed = 0;
  std::size_t answerable = 0;
  // A frame that answers none of the firings sent (more frames than firings)
  // is delivered with id -1, counted, and pairs by time. Seen once, in a CI
  // run (a frame right after the reconnection; not in 50 runs here, four at a
  // time beside two busy loops). Allowed once here, and only when counted.
  std::size_t unattributed = 0;
  for (std::size_t i = lostFrames; i < after.size(); ++i) {
    if (after[i].info.triggerId < 0) {
      ++unattributed;
      continue;
    }
    if (after[i].info.triggerId > last0) continue;
    ++answerable;
    resumed += ids0.count(after[i].info.triggerId);
  }
  EXPECT_LE(unattributed, 1u);
  EXPECT_LE(unattributed, counter(lost, "trigger_unmatched"));
  EXPECT_GE(answerable + unattributed + 1, after.size() - lostFrames);
  // A firing camera 0 missed (its 40 ms trigger poll, on a loaded machine)
  // leaves camera 1's frame of it alone: such a firing must be counted by
  // camera 0 as skipped, and there are at most one or two of them.
  const std::size_t missed = answerable - resumed;
  EXPECT_LE(missed, counter(*rig.sources[0], "trigger_skipped")) << describe(*rig.sources[0]);
  EXPECT_LE(missed, 1 + answerable / 10) << describe(*rig.sources[0]);
  const Pairing pairing = pairInArrivalOrder(rig.recorder.all(), 100'000'000);
  std::size_t setsAfter = 0;
  for (const auto& set : pairing.sets) {
    if (set[0].triggerId < 0 || set[1].triggerId < 0) continue;  // paired by time (above)
    EXPECT_EQ(set[0].triggerId, set[1].triggerId);
    if (set[1].triggerId > after[lostFrames - 1].info.triggerId) ++setsAfter;
  }
  EXPECT_GE(setsAfter + missed + unattributed, 10u);
  EXPECT_GT(pairing.unmatched[0], 0u);  // camera 0's frames while camera 1 was away
}

TEST(AravisSource, FramesWithLostPacketsAreCountedAndNeverDelivered) {
  SKIP_WITHOUT_FAKE_CAMERAS();
  FakeCamera cam0(test::kAddress0, "ALIGND0", /*lostPerThousand=*/5);
  ASSERT_TRUE(cam0.start());
  auto source = makeSource(section(test::kAddress0, "frame_rate: 20\npacket_resend: false\n"), 0);
  ASSERT_NE(source, nullptr);
  Status s = source->open();
  ASSERT_TRUE(s) << s.message();
  Recorder recorder;
  RecordingSink sink(source->frameSize(), source->frameType(), recorder);
  ASSERT_TRUE(source->start(sink));
  ASSERT_TRUE(eventually(
      [&] { return counter(*source, "drop_missing_packets") >= 5 && recorder.count(0) >= 5; },
      60s));
  source->stop();

  const std::uint64_t delivered = counter(*source, "frames");
  const std::uint64_t incomplete = counter(*source, "drop_missing_packets");
  EXPECT_EQ(delivered, recorder.count(0));
  for (const Record& r : recorder.all()) EXPECT_EQ(r.info.status, FrameStatus::kOk);
  // Aravis' own statistics agree: its failures are the frames dropped here.
  EXPECT_GE(counter(*source, "stream_failures"), incomplete);
  EXPECT_GT(counter(*source, "stream_missing_packets"), 0u);
  EXPECT_EQ(counter(*source, "stream_resent_packets"), 0u);
  EXPECT_GE(counter(*source, "stream_completed_buffers"), delivered);
  // Lost whole frames never reach the sink: sequences skip them.
  const auto records = recorder.all();
  std::uint64_t gaps = 0;
  for (std::size_t i = 1; i < records.size(); ++i) {
    gaps += records[i].info.sequence - records[i - 1].info.sequence - 1;
  }
  EXPECT_GE(gaps, 1u);
}

// The fake camera does not answer resend requests: with resend on, Aravis
// asks for the lost packets, waits, and fails the frame all the same.
TEST(AravisSource, LostPacketsAreRequestedAgainWhenResendIsOn) {
  SKIP_WITHOUT_FAKE_CAMERAS();
  FakeCamera cam0(test::kAddress0, "ALIGND0", /*lostPerThousand=*/5);
  ASSERT_TRUE(cam0.start());
  auto source = makeSource(section(test::kAddress0, "frame_rate: 20\n"), 0);
  ASSERT_NE(source, nullptr);
  Status s = source->open();
  ASSERT_TRUE(s) << s.message();
  Recorder recorder;
  RecordingSink sink(source->frameSize(), source->frameType(), recorder);
  ASSERT_TRUE(source->start(sink));
  ASSERT_TRUE(eventually(
      [&] {
        return counter(*source, "drop_missing_packets") + counter(*source, "drop_timeout") >= 3 &&
               recorder.count(0) >= 3;
      },
      60s))
      << describe(*source);
  source->stop();
  EXPECT_GT(counter(*source, "stream_resend_requests"), 0u);
  EXPECT_EQ(counter(*source, "frames"), recorder.count(0));
  for (const Record& r : recorder.all()) EXPECT_EQ(r.info.status, FrameStatus::kOk);
}

}  // namespace
}  // namespace alignd
