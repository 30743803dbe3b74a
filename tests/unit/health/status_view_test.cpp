// alignctl's human view of the status document: the full example of
// daemon/health/README.md, and documents with members missing or mistyped.
#include "tools/alignctl/status_view.h"

#include <string>

#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

namespace alignd::ctl {
namespace {

const char* kExample = R"({"state":"degraded","reasons":["camera 1: no frame for 2.0 s"],
 "uptime_s":3723.4,
 "cameras":[{"index":0,"source":"replay:/data/flight/cam0","connected":true,"frames":60,
   "rate_hz":5.0,"dropped":{"no_buffer":0,"queue_full":1,"unmatched":0,"incomplete":0},
   "last_frame_age_s":0.1},
  {"index":1,"source":"aravis:Fake_1","connected":false,"frames":58,"rate_hz":0.0,
   "dropped":{"no_buffer":2,"queue_full":0,"unmatched":3,"incomplete":0},"last_frame_age_s":2.0}],
 "pairs":{"made":58,"unmatched":2},
 "queues":[{"name":"cam0->pairing","depth":0,"capacity":8,"dropped":0,"high_water":2}],
 "align_ms":{"p50":9.1,"p99":12.0},"latency_ms":{"p50":30,"p99":45},
 "disparity":{"px":14.15,"source":"altitude","altitude_m":100.0},
 "storage":{"session":"/var/lib/alignd/20261213T042200Z-1","sets_written":58,
   "bytes_written":1572864,"free_bytes":456,"write_errors":0},
 "health":{"requests":3,"clients":1},
 "process":{"cpu_percent":41.25,"cpu_s":3600.5,"rss_bytes":125829120,"window_s":1.02,
   "threads":[{"name":"alignd-align","tid":4242,"cpu_percent":22.5,"cpu_s":1800.25},
              {"name":"alignd-writer","tid":4243,"cpu_percent":0.0,"cpu_s":12.0}]}})";

bool contains(const std::string& text, const std::string& part) {
  return text.find(part) != std::string::npos;
}

TEST(StatusView, ShowsEverySectionOfTheFullDocument) {
  const std::string view = formatStatus(nlohmann::json::parse(kExample));
  SCOPED_TRACE(view);
  EXPECT_TRUE(contains(view, "alignd: degraded"));
  EXPECT_TRUE(contains(view, "up 1h 02m 03s"));
  EXPECT_TRUE(contains(view, "camera 1: no frame for 2.0 s"));
  EXPECT_TRUE(contains(view, "replay:/data/flight/cam0"));
  EXPECT_TRUE(contains(view, "DOWN"));
  EXPECT_TRUE(contains(view, "5.00 Hz"));
  EXPECT_TRUE(contains(view, "queue_full=1"));
  EXPECT_TRUE(contains(view, "unmatched=3"));
  EXPECT_TRUE(contains(view, "made 58  unmatched 2"));
  EXPECT_TRUE(contains(view, "cam0->pairing"));
  EXPECT_TRUE(contains(view, "depth 0/8"));
  EXPECT_TRUE(contains(view, "p50 9.1 ms  p99 12 ms"));
  EXPECT_TRUE(contains(view, "p50 30 ms  p99 45 ms"));
  EXPECT_TRUE(contains(view, "14.15 px (altitude 100.0 m)"));
  EXPECT_TRUE(contains(view, "/var/lib/alignd/20261213T042200Z-1"));
  EXPECT_TRUE(contains(view, "written 1.5 MiB"));
  EXPECT_TRUE(contains(view, "free 456 B"));
  EXPECT_TRUE(contains(view, "requests 3"));
  EXPECT_TRUE(contains(view, "cpu 41.2 % over 1.0 s  cpu time 3600.5 s  rss 120.0 MiB"));
  EXPECT_TRUE(contains(view, "alignd-align      4242     22.5 %    1800.25 s"));
  EXPECT_TRUE(contains(view, "alignd-writer     4243     0.0 %     12.00 s"));
}

TEST(StatusView, AProcessCostErrorIsShownAsSuch) {
  const std::string view = formatStatus(nlohmann::json::parse(
      R"({"state":"running","process":{"error":"/proc/self/stat: cannot be read"}})"));
  EXPECT_TRUE(contains(view, "process:   ! /proc/self/stat: cannot be read")) << view;
}

TEST(StatusView, PrintsWhatExistsOfASparseOrMistypedDocument) {
  const auto doc = nlohmann::json::parse(
      R"({"state":"starting","cameras":[{"frames":"many"},{}],"pairs":[],"queues":{},
          "disparity":{"source":"fixed"},"storage":{"free_bytes":2048},"latency_ms":7})");
  const std::string view = formatStatus(doc);
  SCOPED_TRACE(view);
  EXPECT_TRUE(contains(view, "alignd: starting"));
  EXPECT_TRUE(contains(view, "cameras:"));
  EXPECT_TRUE(contains(view, "disparity: (fixed)"));
  EXPECT_TRUE(contains(view, "storage:   free 2.0 KiB"));
  EXPECT_FALSE(contains(view, "latency"));
  EXPECT_FALSE(contains(view, "pairs"));
}

TEST(StatusView, EmptyAndNonObjectDocumentsDoNotThrow) {
  EXPECT_EQ(formatStatus(nlohmann::json::object()), "alignd: ?\n");
  EXPECT_TRUE(contains(formatStatus(nlohmann::json::array({1, 2})), "unexpected status document"));
  EXPECT_TRUE(contains(formatStatus(nlohmann::json()), "unexpected status document"));
}

TEST(StatusView, BytesAndDurations) {
  EXPECT_EQ(formatBytes(0), "0 B");
  EXPECT_EQ(formatBytes(1023), "1023 B");
  EXPECT_EQ(formatBytes(1536), "1.5 KiB");
  EXPECT_EQ(formatBytes(5.0 * 1024 * 1024 * 1024), "5.0 GiB");
  EXPECT_EQ(formatDuration(12.34), "12.3 s");
  EXPECT_EQ(formatDuration(61), "1m 01s");
  EXPECT_EQ(formatDuration(3723.4), "1h 02m 03s");
  EXPECT_EQ(formatDuration(-1), "-");
}

}  // namespace
}  // namespace alignd::ctl
