#include "daemon/telemetry/telemetry_status.h"

#include <gtest/gtest.h>

#include "tests/unit/telemetry/mavlink_frames.h"

namespace alignd {
namespace {

using mavlink::test::append;
using mavlink::test::frame;
constexpr std::int64_t kS = 1'000'000'000;

TEST(TelemetryStatus, CountersRatesAgeAndStaleness) {
  mavlink::Parser parser;
  PoseHistory history;
  TelemetryStatus status(2 * kS);
  nlohmann::json doc = status.snapshot(parser.stats(), nullptr, history, 10 * kS);
  EXPECT_EQ(doc["state"], "none");
  EXPECT_TRUE(doc["system_id"].is_null());
  EXPECT_TRUE(doc["messages"]["attitude"]["rate_hz"].is_null());

  // One second of attitude at 50 Hz, received at boot + 3 s.
  std::vector<std::uint8_t> bytes;
  append(bytes, frame(0, mavlink::test::heartbeatPayload(), {.system = 42}));
  for (std::uint32_t i = 0; i < 50; ++i) {
    append(bytes,
           frame(30, mavlink::test::attitudePayload(7000 + 20 * i, 0, 0, 0), {.system = 42}));
  }
  append(bytes, frame(30, mavlink::test::attitudePayload(1, 0, 0, 0), {.system = 9}));
  parser.feed(bytes, 10 * kS, history);
  doc = status.snapshot(parser.stats(), nullptr, history, 11 * kS);
  EXPECT_EQ(doc["system_id"], 42);
  EXPECT_EQ(doc["other_system"], 1);
  EXPECT_EQ(doc["messages"]["attitude"]["count"], 50);
  EXPECT_DOUBLE_EQ(doc["messages"]["attitude"]["rate_hz"].get<double>(), 50.0);
  EXPECT_DOUBLE_EQ(doc["messages"]["heartbeat"]["rate_hz"].get<double>(), 1.0);
  // All arrived at once at 10 s: the newest (boot 7.98 s) waited least, so
  // the offset is 10 - 7.98 s and that sample is 1 s old at 11 s.
  EXPECT_NEAR(doc["clock_offset_ms"].get<double>(), 2020.0, 1e-6);
  EXPECT_NEAR(doc["last_sample_age_ms"].get<double>(), 1000.0, 1e-6);
  EXPECT_EQ(doc["state"], "ok");
  EXPECT_FALSE(doc.contains("reads"));

  mavlink::TransportStats transport;
  doc = status.snapshot(parser.stats(), &transport, history, 14 * kS);
  EXPECT_EQ(doc["state"], "stale");
  EXPECT_DOUBLE_EQ(doc["messages"]["attitude"]["rate_hz"].get<double>(), 0.0);
  EXPECT_EQ(doc["dropped_datagrams"], 0);
}

}  // namespace
}  // namespace alignd
