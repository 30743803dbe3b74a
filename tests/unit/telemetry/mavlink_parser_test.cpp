#include "drivers/mavlink/mavlink_parser.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <random>
#include <string>
#include <vector>

#include "drivers/mavlink/mavlink_crc.h"
#include "tests/unit/telemetry/mavlink_frames.h"

namespace alignd::mavlink {
namespace {

using test::append;
using test::frame;
using test::FrameOptions;

struct Collect : MessageSink {
  void onMessage(const Message& m) override { messages.push_back(m); }
  std::vector<Message> messages;
};

// A field of a message definition as the XML gives it.
struct Field {
  const char* type;
  const char* name;
  int arrayLength = 0;
  bool extension = false;
};

int typeSize(const std::string& t) {
  if (t == "uint64_t" || t == "int64_t" || t == "double") return 8;
  if (t == "uint32_t" || t == "int32_t" || t == "float") return 4;
  if (t == "uint16_t" || t == "int16_t") return 2;
  return 1;
}

// CRC_EXTRA as the protocol specification defines it: the checksum of the
// message name and of each base field's type and name (wire order, each
// followed by a space; an array's length as one byte), folded to 8 bits.
std::uint8_t crcExtraOf(const std::string& name, std::vector<Field> fields) {
  std::vector<Field> base;
  for (const Field& f : fields) {
    if (!f.extension) base.push_back(f);
  }
  std::stable_sort(base.begin(), base.end(), [](const Field& a, const Field& b) {
    return typeSize(a.type) > typeSize(b.type);
  });
  std::uint16_t crc = kCrcInit;
  const auto add = [&](const std::string& s) {
    for (char c : s) crc = crcAccumulate(static_cast<std::uint8_t>(c), crc);
  };
  add(name + " ");
  for (const Field& f : base) {
    std::string type = f.type;
    if (type == "uint8_t_mavlink_version") type = "uint8_t";
    add(type + " ");
    add(std::string(f.name) + " ");
    if (f.arrayLength > 0) crc = crcAccumulate(static_cast<std::uint8_t>(f.arrayLength), crc);
  }
  return static_cast<std::uint8_t>((crc & 0xFF) ^ (crc >> 8));
}

int payloadLength(const std::vector<Field>& fields, bool withExtensions) {
  int n = 0;
  for (const Field& f : fields) {
    if (f.extension && !withExtensions) continue;
    n += typeSize(f.type) * std::max(1, f.arrayLength);
  }
  return n;
}

TEST(MavlinkCrc, CheckValueOfCrc16Mcrf4xx) {
  const std::string s = "123456789";
  EXPECT_EQ(crcAccumulate({reinterpret_cast<const std::uint8_t*>(s.data()), s.size()}, kCrcInit),
            0x6F91);
}

// The field lists of minimal.xml, standard.xml and common.xml, in definition order.
TEST(MavlinkMessages, CrcExtraAndLengthsFollowFromTheDefinitions) {
  struct Definition {
    const char* name;
    std::vector<Field> fields;
  };
  const std::vector<Definition> definitions = {
      {"HEARTBEAT",
       {{"uint8_t", "type"},
        {"uint8_t", "autopilot"},
        {"uint8_t", "base_mode"},
        {"uint32_t", "custom_mode"},
        {"uint8_t", "system_status"},
        {"uint8_t_mavlink_version", "mavlink_version"}}},
      {"SYSTEM_TIME", {{"uint64_t", "time_unix_usec"}, {"uint32_t", "time_boot_ms"}}},
      {"ATTITUDE",
       {{"uint32_t", "time_boot_ms"},
        {"float", "roll"},
        {"float", "pitch"},
        {"float", "yaw"},
        {"float", "rollspeed"},
        {"float", "pitchspeed"},
        {"float", "yawspeed"}}},
      {"GLOBAL_POSITION_INT",
       {{"uint32_t", "time_boot_ms"},
        {"int32_t", "lat"},
        {"int32_t", "lon"},
        {"int32_t", "alt"},
        {"int32_t", "relative_alt"},
        {"int16_t", "vx"},
        {"int16_t", "vy"},
        {"int16_t", "vz"},
        {"uint16_t", "hdg"}}},
      {"DISTANCE_SENSOR",
       {{"uint32_t", "time_boot_ms"},
        {"uint16_t", "min_distance"},
        {"uint16_t", "max_distance"},
        {"uint16_t", "current_distance"},
        {"uint8_t", "type"},
        {"uint8_t", "id"},
        {"uint8_t", "orientation"},
        {"uint8_t", "covariance"},
        {"float", "horizontal_fov", 0, true},
        {"float", "vertical_fov", 0, true},
        {"float", "quaternion", 4, true},
        {"uint8_t", "signal_quality", 0, true}}},
      {"TERRAIN_REPORT",
       {{"int32_t", "lat"},
        {"int32_t", "lon"},
        {"uint16_t", "spacing"},
        {"float", "terrain_height"},
        {"float", "current_height"},
        {"uint16_t", "pending"},
        {"uint16_t", "loaded"}}},
      {"ALTITUDE",
       {{"uint64_t", "time_usec"},
        {"float", "altitude_monotonic"},
        {"float", "altitude_amsl"},
        {"float", "altitude_local"},
        {"float", "altitude_relative"},
        {"float", "altitude_terrain"},
        {"float", "bottom_clearance"}}},
  };
  ASSERT_EQ(definitions.size(), kMessageKinds);
  for (std::size_t i = 0; i < kMessageKinds; ++i) {
    SCOPED_TRACE(definitions[i].name);
    EXPECT_STREQ(kMessages[i].name, definitions[i].name);
    EXPECT_EQ(kMessages[i].crcExtra, crcExtraOf(definitions[i].name, definitions[i].fields));
    EXPECT_EQ(kMessages[i].baseLength, payloadLength(definitions[i].fields, false));
    EXPECT_EQ(kMessages[i].fullLength, payloadLength(definitions[i].fields, true));
  }
}

TEST(MavlinkParser, DecodesV1AndV2AndFollowsTheFirstAutopilot) {
  Parser parser;
  Collect sink;
  std::vector<std::uint8_t> bytes;
  append(bytes, frame(33, test::positionPayload(1000, 1, 2, 3, 4), {.version = 2}));  // before
  append(bytes, frame(0, test::heartbeatPayload(8), {.system = 255}));  // a ground station
  append(bytes, frame(0, test::heartbeatPayload(3), {.version = 1, .system = 7}));
  append(bytes, frame(33, test::positionPayload(1200, 473977418, 85455939, 500123, 40250),
                      {.version = 1, .system = 7, .sequence = 9}));
  append(bytes, frame(30, test::attitudePayload(1210, 0.1f, -0.2f, 3.0f), {.system = 7}));
  append(bytes, frame(30, test::attitudePayload(1220, 0.1f, -0.2f, 3.0f), {.system = 8}));
  parser.feed(bytes, 42, sink);

  const ParserStats& s = parser.stats();
  EXPECT_EQ(s.bytes.load(), bytes.size());
  EXPECT_EQ(s.packets.load(), 6u);
  EXPECT_EQ(s.packetsV1.load(), 2u);
  EXPECT_EQ(s.beforeHeartbeat.load(), 2u);
  EXPECT_EQ(s.otherSystem.load(), 1u);
  EXPECT_EQ(s.followedSystem.load(), 7);
  EXPECT_EQ(s.crcErrors.load(), 0u);
  EXPECT_EQ(s.skippedBytes.load(), 0u);
  ASSERT_EQ(sink.messages.size(), 3u);
  EXPECT_EQ(sink.messages[0].version, 1);
  const auto& pos = std::get<GlobalPositionInt>(sink.messages[1].payload);
  EXPECT_EQ(sink.messages[1].sequence, 9);
  EXPECT_EQ(sink.messages[1].receiptNs, 42);
  EXPECT_EQ(pos.timeBootMs, 1200u);
  EXPECT_EQ(pos.lat, 473977418);
  EXPECT_EQ(pos.lon, 85455939);
  EXPECT_EQ(pos.alt, 500123);
  EXPECT_EQ(pos.relativeAlt, 40250);
  EXPECT_EQ(pos.vx, 150);
  EXPECT_EQ(pos.vy, -20);
  EXPECT_EQ(pos.vz, 5);
  EXPECT_EQ(pos.hdg, 9000);
  const auto& att = std::get<Attitude>(sink.messages[2].payload);
  EXPECT_EQ(att.timeBootMs, 1210u);
  EXPECT_FLOAT_EQ(att.roll, 0.1f);
  EXPECT_FLOAT_EQ(att.pitch, -0.2f);
  EXPECT_FLOAT_EQ(att.yaw, 3.0f);
  EXPECT_FLOAT_EQ(att.yawSpeed, 0.03f);
  EXPECT_EQ(s.perMessage[static_cast<std::size_t>(MessageKind::kAttitude)].load(), 1u);
  EXPECT_EQ(s.perMessage[static_cast<std::size_t>(MessageKind::kHeartbeat)].load(), 1u);
}

TEST(MavlinkParser, ByteByByteEqualsAllAtOnce) {
  std::vector<std::uint8_t> bytes;
  append(bytes, frame(0, test::heartbeatPayload()));
  for (std::uint32_t i = 0; i < 20; ++i) {
    append(bytes, frame(33, test::positionPayload(i * 100, 1, 2, 3, 4), {.sign = i % 3 == 0}));
    append(bytes, frame(132, test::distancePayload(i * 100, 1234),
                        {.version = static_cast<int>(1 + i % 2)}));
  }
  Parser whole, single;
  Collect a, b;
  whole.feed(bytes, 0, a);
  for (std::uint8_t byte : bytes) single.feed({&byte, 1}, 0, b);
  EXPECT_EQ(a.messages.size(), 41u);
  EXPECT_EQ(b.messages.size(), 41u);
  EXPECT_EQ(whole.stats().signedNotVerified.load(), 7u);
  EXPECT_EQ(single.stats().signedNotVerified.load(), 7u);
  EXPECT_EQ(single.stats().crcErrors.load(), 0u);
}

TEST(MavlinkParser, TruncatedV2PayloadIsZeroExtended) {
  Parser parser;
  Collect sink;
  parser.feed(frame(0, test::heartbeatPayload()), 0, sink);
  // Position with zero velocity and heading: the sender drops the trailing zeros.
  auto payload = test::PayloadWriter{}
                     .put<std::uint32_t>(5)
                     .put<std::int32_t>(10)
                     .put<std::int32_t>(20)
                     .put<std::int32_t>(0)
                     .put<std::int32_t>(0)
                     .put<std::int16_t>(0)
                     .put<std::int16_t>(0)
                     .put<std::int16_t>(0)
                     .put<std::uint16_t>(0)
                     .bytes;
  const auto f = frame(33, payload);
  EXPECT_EQ(f[1], 9u);  // truncated after the low byte of lon
  parser.feed(f, 0, sink);
  // DISTANCE_SENSOR with its extensions: the full 39 bytes are accepted.
  auto ext = test::distancePayload(7, 321);
  test::PayloadWriter w;
  w.bytes = ext;
  w.put(0.5f).put(0.25f).put(1.0f).put(0.0f).put(0.0f).put(0.0f).put<std::uint8_t>(90);
  parser.feed(frame(132, w.bytes), 0, sink);
  ASSERT_EQ(sink.messages.size(), 3u);
  const auto& pos = std::get<GlobalPositionInt>(sink.messages[1].payload);
  EXPECT_EQ(pos.lat, 10);
  EXPECT_EQ(pos.lon, 20);
  EXPECT_EQ(pos.alt, 0);
  EXPECT_EQ(pos.hdg, 0);
  const auto& d = std::get<DistanceSensor>(sink.messages[2].payload);
  EXPECT_EQ(d.currentDistance, 321);
  EXPECT_FLOAT_EQ(d.horizontalFov, 0.5f);
  EXPECT_FLOAT_EQ(d.quaternion[0], 1.0f);
  EXPECT_EQ(d.signalQuality, 90);
}

TEST(MavlinkParser, BadFramesAreCountedAndTheNextGoodOneIsFound) {
  Parser parser;
  Collect sink;
  std::vector<std::uint8_t> bytes;
  append(bytes, frame(0, test::heartbeatPayload()));
  auto corrupt = frame(33, test::positionPayload(1, 2, 3, 4, 5));
  corrupt[15] ^= 0x40;
  append(bytes, corrupt);                                                           // crc
  append(bytes, frame(33, test::positionPayload(2, 2, 3, 4, 5), {.crcExtra = 0}));  // crc
  append(bytes, frame(33, test::positionPayload(3, 2, 3, 4, 5), {.extraIncompat = 4}));
  auto oversized = test::positionPayload(4, 2, 3, 4, 5);
  oversized.resize(60, 0x11);
  append(bytes, frame(33, oversized));  // length
  append(bytes, frame(33, test::positionPayload(5, 2, 3, 4, 5), {.version = 1, .truncate = false}));
  append(bytes, frame(33, {1, 2, 3}, {.version = 1}));  // v1 short
  append(bytes, {0x00, 0xFD, 0x13});                    // noise
  append(bytes, frame(77, {1, 2, 3, 4, 5}));            // unknown
  append(bytes, frame(30, test::attitudePayload(6, 0, 0, 0)));
  auto cut = frame(30, test::attitudePayload(7, 0, 0, 0));
  cut.resize(cut.size() - 5);
  append(bytes, cut);  // truncated frame at the end
  parser.feed(bytes, 0, sink);
  parser.flush();
  const ParserStats& s = parser.stats();
  EXPECT_EQ(s.crcErrors.load(), 2u);
  EXPECT_EQ(s.incompatible.load(), 1u);
  EXPECT_EQ(s.lengthErrors.load(), 2u);
  EXPECT_EQ(s.unknownMessages.load(), 1u);  // id 77 (the false start in the noise is not framed)
  ASSERT_EQ(sink.messages.size(), 3u);
  EXPECT_EQ(std::get<GlobalPositionInt>(sink.messages[1].payload).timeBootMs, 5u);
  EXPECT_EQ(std::get<Attitude>(sink.messages[2].payload).timeBootMs, 6u);
}

TEST(MavlinkParser, RandomBytesNeverCrashAndGoodFramesAfterThemAreFound) {
  std::mt19937 rng(16);
  std::uniform_int_distribution<int> byte(0, 255);
  Parser parser;
  Collect sink;
  parser.feed(frame(0, test::heartbeatPayload()), 0, sink);
  std::vector<std::uint8_t> noise(1 << 20);
  for (auto& b : noise) b = static_cast<std::uint8_t>(byte(rng));
  parser.feed(noise, 0, sink);
  const std::size_t afterNoise = sink.messages.size();
  // A burst of good frames after the noise: at most the first ones are lost
  // to a false frame start that swallows them.
  std::vector<std::uint8_t> good;
  for (std::uint32_t i = 0; i < 100; ++i)
    append(good, frame(30, test::attitudePayload(i, 0, 0, 0)));
  parser.feed(good, 0, sink);
  EXPECT_GE(sink.messages.size() - afterNoise, 98u);
  EXPECT_GT(parser.stats().skippedBytes.load(), 0u);
}

TEST(MavlinkParser, FloodOfTwentyTimesTheRateIsCountedExactly) {
  Parser parser;
  Collect sink;
  std::vector<std::uint8_t> second;
  for (std::uint32_t i = 0; i < 20 * 50; ++i) {
    append(second, frame(30, test::attitudePayload(i, 0, 0, 0),
                         {.sequence = static_cast<std::uint8_t>(i)}));
  }
  parser.feed(frame(0, test::heartbeatPayload()), 0, sink);
  for (int s = 0; s < 10; ++s) parser.feed(second, s, sink);
  EXPECT_EQ(sink.messages.size(), 1u + 10 * 1000);
  EXPECT_EQ(parser.stats().perMessage[static_cast<std::size_t>(MessageKind::kAttitude)].load(),
            10'000u);
}

}  // namespace
}  // namespace alignd::mavlink
