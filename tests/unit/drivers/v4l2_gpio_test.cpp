// Host tests of the V4L2 and GPIO driver logic that needs no kernel driver:
// pixel unpacking, the trigger log, the config sections, and the errors of
// opening what is not a device. The drivers themselves are tested against
// vivid and gpio-sim in tests/integration/vm.
#include <fcntl.h>
#include <unistd.h>

#include <atomic>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include <yaml-cpp/yaml.h>

#include "daemon/core/yaml_reader.h"
#include "drivers/gpio/trigger_log.h"
#include "drivers/source_registry.h"
#include "drivers/v4l2/pixel_unpack.h"
#include "drivers/v4l2/v4l2_source.h"
#ifdef ALIGND_HAVE_GPIO_DRIVER
#include "drivers/gpio/gpio_config.h"
#include "drivers/gpio/gpio_trigger.h"
#endif

namespace alignd {
namespace {

TEST(PixelUnpack, NamesRoundTrip) {
  for (const char* name : {"GREY", "Y10", "Y12", "Y16", "YUYV", "UYVY"}) {
    PixelLayout l{};
    ASSERT_TRUE(parsePixelLayout(name, &l)) << name;
    EXPECT_STREQ(toString(l), name);
    EXPECT_NE(fourccOf(l), 0u);
  }
  PixelLayout l{};
  EXPECT_FALSE(parsePixelLayout("RGB3", &l));
  EXPECT_FALSE(parsePixelLayout("grey", &l));
}

TEST(PixelUnpack, GreyHonoursBytesPerLine) {
  // 3x2 image, rows 5 bytes apart (2 bytes of padding each).
  const std::vector<std::uint8_t> src = {1, 2, 3, 99, 99, 4, 5, 6};
  cv::Mat dst(2, 3, CV_8UC1, cv::Scalar(0));
  ASSERT_TRUE(unpackImage(PixelLayout::kGrey, src.data(), src.size(), 5, dst));
  EXPECT_EQ(cv::countNonZero(dst != (cv::Mat_<std::uint8_t>(2, 3) << 1, 2, 3, 4, 5, 6)), 0);
}

TEST(PixelUnpack, Y10AndY12AreLittleEndianLsbAlignedAndMasked) {
  // Pixels 0x0123, 0x03ff, and one with stray padding bits set (0xfc05).
  const std::vector<std::uint8_t> src = {0x23, 0x01, 0xff, 0x03, 0x05, 0xfc};
  cv::Mat dst(1, 3, CV_16UC1, cv::Scalar(0));
  ASSERT_TRUE(unpackImage(PixelLayout::kY10, src.data(), src.size(), 6, dst));
  EXPECT_EQ(dst.at<std::uint16_t>(0, 0), 0x0123);
  EXPECT_EQ(dst.at<std::uint16_t>(0, 1), 0x03ff);
  EXPECT_EQ(dst.at<std::uint16_t>(0, 2), 0x0005);
  ASSERT_TRUE(unpackImage(PixelLayout::kY12, src.data(), src.size(), 6, dst));
  EXPECT_EQ(dst.at<std::uint16_t>(0, 2), 0x0c05);
  ASSERT_TRUE(unpackImage(PixelLayout::kY16, src.data(), src.size(), 6, dst));
  EXPECT_EQ(dst.at<std::uint16_t>(0, 2), 0xfc05);
  EXPECT_EQ(cvTypeOf(PixelLayout::kY10), CV_16UC1);
}

TEST(PixelUnpack, YuyvAndUyvyGiveTheLuma) {
  // Two rows of 4 pixels, 4:2:2 packed, rows 10 bytes apart.
  const std::vector<std::uint8_t> yuyv = {10, 128, 11,  129, 12,  130, 13,  131, 0,
                                          0,  20,  140, 21,  141, 22,  142, 23,  143};
  cv::Mat dst(2, 4, CV_8UC1, cv::Scalar(0));
  ASSERT_TRUE(unpackImage(PixelLayout::kYuyv, yuyv.data(), yuyv.size(), 10, dst));
  EXPECT_EQ(
      cv::countNonZero(dst != (cv::Mat_<std::uint8_t>(2, 4) << 10, 11, 12, 13, 20, 21, 22, 23)), 0);
  const std::vector<std::uint8_t> uyvy = {128, 10,  129, 11,  130, 12,  131, 13,  0,
                                          0,   140, 20,  141, 21,  142, 22,  143, 23};
  dst.setTo(0);
  ASSERT_TRUE(unpackImage(PixelLayout::kUyvy, uyvy.data(), uyvy.size(), 10, dst));
  EXPECT_EQ(
      cv::countNonZero(dst != (cv::Mat_<std::uint8_t>(2, 4) << 10, 11, 12, 13, 20, 21, 22, 23)), 0);
}

TEST(PixelUnpack, ShortBufferOrNarrowStrideIsRefused) {
  std::vector<std::uint8_t> src(2 * 8 - 1, 0);  // one byte short of 2 rows of 4 YUYV pixels
  cv::Mat dst(2, 4, CV_8UC1);
  EXPECT_FALSE(unpackImage(PixelLayout::kYuyv, src.data(), src.size(), 8, dst));
  src.push_back(0);
  EXPECT_TRUE(unpackImage(PixelLayout::kYuyv, src.data(), src.size(), 8, dst));
  EXPECT_FALSE(unpackImage(PixelLayout::kYuyv, src.data(), src.size(), 7, dst));
}

TEST(TriggerLog, ClosestWithinTolerance) {
  TriggerLog log(16);
  EXPECT_EQ(log.closest(100, 1'000'000).id, -1);
  EXPECT_EQ(log.latest().id, -1);
  for (int i = 0; i < 5; ++i) EXPECT_EQ(log.record(1'000 + i * 100), i);
  EXPECT_EQ(log.closest(1'000, 0).id, 0);
  EXPECT_EQ(log.closest(1'140, 50).id, 1);
  EXPECT_EQ(log.closest(1'160, 50).id, 2);
  EXPECT_EQ(log.closest(1'150, 10).id, -1);   // 50 from both neighbours
  EXPECT_EQ(log.closest(900, 100).id, 0);     // before the first
  EXPECT_EQ(log.closest(1'499, 100).id, 4);   // after the last
  EXPECT_EQ(log.closest(1'601, 100).id, -1);  // too far after the last
  EXPECT_EQ(log.latest().id, 4);
  EXPECT_EQ(log.latest().monotonicNs, 1'400);
}

TEST(TriggerLog, OldEdgesAreForgottenAfterWrap) {
  TriggerLog log(4);
  for (int i = 0; i < 10; ++i) log.record(i * 1'000);
  EXPECT_EQ(log.count(), 10);
  EXPECT_EQ(log.at(2).id, -1) << "overwritten";
  EXPECT_EQ(log.at(9).monotonicNs, 9'000);
  EXPECT_EQ(log.closest(2'000, 10).id, -1);
  EXPECT_EQ(log.closest(8'100, 500).id, 8);
  EXPECT_EQ(log.closest(9'400, 500).id, 9);
}

// One writer, readers at the same time: every answer is a real edge of the
// right time (edge n is at n * 1000), never a torn slot. The writer starts
// only when every reader runs and goes on until each has found edges while it
// writes, so that the reads really overlap the writes (a bare loop of records
// can finish before a reader thread is even scheduled).
TEST(TriggerLog, ConcurrentReadersSeeConsistentEdges) {
  constexpr int kReaders = 2;
  constexpr long kHitsPerReader = 1000;
  constexpr std::int64_t kMinRecords = 200'000;
  constexpr std::int64_t kMaxRecords = 50'000'000;
  TriggerLog log(64);
  std::atomic<bool> done{false};
  std::atomic<int> running{0};
  std::atomic<long> bad{0};
  std::vector<std::atomic<long>> found(kReaders);
  std::vector<std::thread> readers;
  for (int r = 0; r < kReaders; ++r) {
    readers.emplace_back([&, r] {
      running.fetch_add(1);
      while (!done.load()) {
        const std::int64_t n = log.count();
        if (n == 0) continue;
        const std::int64_t t = (n - 1) * 1'000 + 200;
        const TriggerEvent e = log.closest(t, 400);
        if (e.id >= 0) {
          found[static_cast<std::size_t>(r)].fetch_add(1);
          if (e.monotonicNs != e.id * 1'000) bad.fetch_add(1);
        }
        const TriggerEvent a = log.at(n - 1);
        if (a.id >= 0 && a.monotonicNs != a.id * 1'000) bad.fetch_add(1);
      }
    });
  }
  while (running.load() < kReaders) std::this_thread::yield();
  auto allFound = [&] {
    for (const auto& f : found) {
      if (f.load() < kHitsPerReader) return false;
    }
    return true;
  };
  std::int64_t i = 0;
  for (; i < kMaxRecords && (i < kMinRecords || !allFound()); ++i) log.record(i * 1'000);
  done = true;
  for (auto& t : readers) t.join();
  EXPECT_EQ(bad.load(), 0);
  for (int r = 0; r < kReaders; ++r) {
    EXPECT_GE(found[static_cast<std::size_t>(r)].load(), kHitsPerReader)
        << "reader " << r << " found too few edges in " << i << " records";
  }
}

TEST(V4l2SourceErrors, MissingDeviceNamesThePath) {
  V4l2Options o;
  o.device = "/nonexistent/video7";
  V4l2Source s(o);
  const Status st = s.open();
  ASSERT_FALSE(st);
  EXPECT_NE(st.message().find("/nonexistent/video7"), std::string::npos) << st.message();
  EXPECT_NE(st.message().find("No such file"), std::string::npos) << st.message();
}

TEST(V4l2SourceErrors, CharacterDeviceThatIsNotV4l2) {
  V4l2Options o;
  o.device = "/dev/null";
  V4l2Source s(o);
  const Status st = s.open();
  ASSERT_FALSE(st);
  EXPECT_NE(st.message().find("not a V4L2 device"), std::string::npos) << st.message();
}

TEST(V4l2SourceErrors, RegularFileIsNotADevice) {
  const std::string path =
      (std::filesystem::temp_directory_path() / ("alignd-v4l2-" + std::to_string(getpid())))
          .string();
  {
    std::FILE* f = std::fopen(path.c_str(), "w");
    ASSERT_NE(f, nullptr);
    std::fclose(f);
  }
  V4l2Options o;
  o.device = path;
  V4l2Source s(o);
  const Status st = s.open();
  std::filesystem::remove(path);
  ASSERT_FALSE(st);
  EXPECT_NE(st.message().find("not a character device"), std::string::npos) << st.message();
}

TEST(V4l2SourceErrors, BadOptionsNameTheField) {
  V4l2Options o;
  o.device = "/dev/null";
  o.bufferCount = 1;
  const Status a = V4l2Source(o).open();
  EXPECT_NE(a.message().find("buffer_count"), std::string::npos) << a.message();
  o.bufferCount = 4;
  o.width = 640;
  const Status b = V4l2Source(o).open();
  EXPECT_NE(b.message().find("width/height"), std::string::npos) << b.message();
}

TEST(V4l2SourceErrors, StartBeforeOpenIsRefused) {
  class NullSink final : public FrameSink {
   public:
    Frame* acquire() override { return nullptr; }
    void deliver(Frame*) override {}
    void discard(Frame*) override {}
    void endOfStream(const std::string&, bool) override {}
  } sink;
  V4l2Source s(V4l2Options{});
  EXPECT_FALSE(s.start(sink));
  s.stop();  // harmless
}

#ifdef ALIGND_HAVE_GPIO_DRIVER
TEST(GpioTriggerErrors, MissingChipNamesIt) {
  GpioTriggerOptions o;
  o.chip = "/dev/gpiochip-none";
  o.lineOffset = 0;
  GpioTrigger t(o);
  const Status st = t.open();
  ASSERT_FALSE(st);
  EXPECT_NE(st.message().find("/dev/gpiochip-none"), std::string::npos) << st.message();
  EXPECT_FALSE(t.start());
}

TEST(GpioTriggerErrors, BadOptionsNameTheField) {
  GpioTriggerOptions o;
  o.chip = "gpiochip0";
  EXPECT_NE(GpioTrigger(o).open().message().find("line"), std::string::npos);
  o.lineOffset = 0;
  o.rateHz = 0;
  EXPECT_NE(GpioTrigger(o).open().message().find("rate_hz"), std::string::npos);
  o.rateHz = 100;
  o.pulseWidthNs = 10'000'000;  // == the period
  EXPECT_NE(GpioTrigger(o).open().message().find("pulse_width_ns"), std::string::npos);
}
#endif

// ---- config sections ----

struct Parsed {
  std::unique_ptr<FrameSource> source;
  std::vector<std::string> errors;
};

Parsed parseV4l2(const std::string& yaml, const TriggerLog* triggers = nullptr) {
  auto errors = std::make_shared<std::vector<std::string>>();
  YamlSection section(YAML::Load(yaml), "cameras[0].v4l2", errors);
  SourceContext ctx;
  ctx.camera = 1;
  ctx.triggers = triggers;
  Parsed p;
  p.source = SourceRegistry::builtin().create("v4l2", section, ctx);
  p.errors = *errors;
  return p;
}

std::string joined(const std::vector<std::string>& v) {
  std::string s;
  for (const auto& e : v) s += e + "\n";
  return s;
}

TEST(V4l2Config, RegisteredAndBuildsASource) {
  ASSERT_TRUE(SourceRegistry::builtin().has("v4l2"));
  const Parsed p = parseV4l2(
      "device: /dev/video9\ninput: 3\ndv_timings: {width: 1280, height: 1024, fps: 60}\n"
      "pixel_format: Y12\nbuffer_count: 6\npoll_timeout_ms: 250\n");
  ASSERT_TRUE(p.source) << joined(p.errors);
  EXPECT_TRUE(p.errors.empty()) << joined(p.errors);
  EXPECT_EQ(p.source->name(), "v4l2:/dev/video9");
  EXPECT_EQ(p.source->frameType(), CV_16UC1);
  // Opening shows the device path: the options reached the source.
  const Status st = p.source->open();
  ASSERT_FALSE(st);
  EXPECT_NE(st.message().find("/dev/video9"), std::string::npos) << st.message();
}

TEST(V4l2Config, ErrorsNameTheField) {
  struct Case {
    const char* yaml;
    const char* field;
  };
  for (const Case& c : {
           Case{"input: 3\n", "cameras[0].v4l2.device"},
           Case{"device: /dev/video0\npixel_format: RGB3\n", "cameras[0].v4l2.pixel_format"},
           Case{"device: /dev/video0\nbuffer_count: 1\n", "cameras[0].v4l2.buffer_count"},
           Case{"device: /dev/video0\nwidth: 640\n", "cameras[0].v4l2.width"},
           Case{"device: /dev/video0\ndv_timings: {width: 1280}\n",
                "cameras[0].v4l2.dv_timings.height"},
           Case{"device: /dev/video0\ndv_timings_index: 3\ndv_timings: {width: 1, height: 1}\n",
                "cameras[0].v4l2.dv_timings"},
           Case{"device: /dev/video0\nbufer_count: 4\n", "cameras[0].v4l2.bufer_count"},
       }) {
    const Parsed p = parseV4l2(c.yaml);
    EXPECT_FALSE(p.source) << c.yaml;
    EXPECT_NE(joined(p.errors).find(c.field), std::string::npos)
        << c.yaml << " gave: " << joined(p.errors);
  }
}

#ifdef ALIGND_HAVE_GPIO_DRIVER
std::optional<GpioTriggerOptions> parseTrigger(const std::string& yaml, std::string* errors) {
  auto list = std::make_shared<std::vector<std::string>>();
  YamlSection section(YAML::Load(yaml), "trigger", list);
  auto o = parseGpioTriggerSection(section);
  *errors = joined(*list);
  return o;
}

TEST(GpioConfig, MasterAndSlave) {
  std::string errors;
  auto m = parseTrigger(
      "mode: master\nchip: gpiochip2\nline: 7\nrate_hz: 5\npulse_width_us: 2000\n", &errors);
  ASSERT_TRUE(m) << errors;
  EXPECT_EQ(m->mode, GpioTriggerOptions::Mode::kMaster);
  EXPECT_EQ(m->chip, "gpiochip2");
  EXPECT_EQ(m->lineOffset, 7);
  EXPECT_TRUE(m->lineName.empty());
  EXPECT_DOUBLE_EQ(m->rateHz, 5.0);
  EXPECT_EQ(m->pulseWidthNs, 2'000'000);
  auto s =
      parseTrigger("mode: slave\nline: CAM0_STROBE\nedge: falling\nactive_low: true\n", &errors);
  ASSERT_TRUE(s) << errors;
  EXPECT_EQ(s->mode, GpioTriggerOptions::Mode::kSlave);
  EXPECT_EQ(s->lineOffset, -1);
  EXPECT_EQ(s->lineName, "CAM0_STROBE");
  EXPECT_FALSE(s->risingEdge);
  EXPECT_TRUE(s->activeLow);
}

TEST(GpioConfig, ErrorsNameTheField) {
  struct Case {
    const char* yaml;
    const char* field;
  };
  for (const Case& c : {
           Case{"mode: master\n", "trigger.line"},
           Case{"mode: both\nline: 1\n", "trigger.mode"},
           Case{"line: 1\nrate_hz: 100\npulse_width_us: 10000\n", "trigger.pulse_width_us"},
           Case{"line: 1\nrate_hz: 0\n", "trigger.rate_hz"},
           Case{"mode: slave\nline: 1\nedge: both\n", "trigger.edge"},
           Case{"line: 1\nchips: gpiochip0\n", "trigger.chips"},
       }) {
    std::string errors;
    EXPECT_FALSE(parseTrigger(c.yaml, &errors)) << c.yaml;
    EXPECT_NE(errors.find(c.field), std::string::npos) << c.yaml << " gave: " << errors;
  }
}
#endif

}  // namespace
}  // namespace alignd
