// alignd's MAVLink parser, transport and .tlog reader against a peer written
// elsewhere: node-mavlink (npm), installed by `tools/install-deps test` into
// build/node-mavlink. Its peer script (node/peer.mjs) sends telemetry over UDP
// and writes the same packets as a .tlog; node-mavlink's own decoding of each
// packet is what alignd's must equal, field by field. The real ArduPilot
// flight log node-mavlink ships (examples/vtol.tlog) is read by both.
// Without node or node-mavlink the tests skip.

#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <string>
#include <thread>
#include <vector>

#include "daemon/telemetry/pose_history.h"
#include "drivers/mavlink/mavlink_transport.h"
#include "drivers/mavlink/tlog_reader.h"
#include "tests/support/paths.h"
#include "tests/support/process.h"

namespace alignd::mavlink {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;
using nlohmann::json;

const fs::path kNodeModules = ALIGND_NODE_MODULES;
const fs::path kPeer = fs::path(ALIGND_SOURCE_DIR) / "tests/integration/telemetry/node/peer.mjs";

// node, with node-mavlink where it can find it; empty when either is missing.
std::vector<std::string> nodeCommand() {
  const std::string node = ALIGND_NODE;
  if (node.empty() || !fs::exists(kNodeModules / "node-mavlink/package.json")) return {};
  return {"/usr/bin/env", "NODE_PATH=" + kNodeModules.string(), node, kPeer.string()};
}

#define REQUIRE_NODE_MAVLINK()                                                                \
  const auto node = nodeCommand();                                                            \
  if (node.empty()) {                                                                         \
    GTEST_SKIP() << "node or node-mavlink missing (tools/install-deps test installs them in " \
                 << kNodeModules << ")";                                                      \
  }

// A decoded message as node-mavlink names its fields.
json fields(const Message& m) {
  return std::visit(
      [](const auto& p) -> json {
        using T = std::decay_t<decltype(p)>;
        if constexpr (std::is_same_v<T, Heartbeat>) {
          return {{"type", p.type},
                  {"autopilot", p.autopilot},
                  {"baseMode", p.baseMode},
                  {"customMode", p.customMode},
                  {"systemStatus", p.systemStatus},
                  {"mavlinkVersion", p.mavlinkVersion}};
        } else if constexpr (std::is_same_v<T, SystemTime>) {
          return {{"timeUnixUsec", p.timeUnixUs}, {"timeBootMs", p.timeBootMs}};
        } else if constexpr (std::is_same_v<T, Attitude>) {
          return {{"timeBootMs", p.timeBootMs}, {"roll", p.roll},
                  {"pitch", p.pitch},           {"yaw", p.yaw},
                  {"rollspeed", p.rollSpeed},   {"pitchspeed", p.pitchSpeed},
                  {"yawspeed", p.yawSpeed}};
        } else if constexpr (std::is_same_v<T, GlobalPositionInt>) {
          return {{"timeBootMs", p.timeBootMs},
                  {"lat", p.lat},
                  {"lon", p.lon},
                  {"alt", p.alt},
                  {"relativeAlt", p.relativeAlt},
                  {"vx", p.vx},
                  {"vy", p.vy},
                  {"vz", p.vz},
                  {"hdg", p.hdg}};
        } else if constexpr (std::is_same_v<T, DistanceSensor>) {
          return {
              {"timeBootMs", p.timeBootMs},
              {"minDistance", p.minDistance},
              {"maxDistance", p.maxDistance},
              {"currentDistance", p.currentDistance},
              {"type", p.type},
              {"id", p.id},
              {"orientation", p.orientation},
              {"covariance", p.covariance},
              {"horizontalFov", p.horizontalFov},
              {"verticalFov", p.verticalFov},
              {"quaternion", {p.quaternion[0], p.quaternion[1], p.quaternion[2], p.quaternion[3]}},
              {"signalQuality", p.signalQuality}};
        } else if constexpr (std::is_same_v<T, TerrainReport>) {
          return {{"lat", p.lat},
                  {"lon", p.lon},
                  {"spacing", p.spacing},
                  {"terrainHeight", p.terrainHeight},
                  {"currentHeight", p.currentHeight},
                  {"pending", p.pending},
                  {"loaded", p.loaded}};
        } else {
          return {{"timeUsec", p.timeUs},
                  {"altitudeMonotonic", p.altitudeMonotonic},
                  {"altitudeAmsl", p.altitudeAmsl},
                  {"altitudeLocal", p.altitudeLocal},
                  {"altitudeRelative", p.altitudeRelative},
                  {"altitudeTerrain", p.altitudeTerrain},
                  {"bottomClearance", p.bottomClearance}};
        }
      },
      m.payload);
}

std::uint32_t idOf(const Message& m) {
  return std::visit([](const auto& p) { return std::decay_t<decltype(p)>::kId; }, m.payload);
}

std::vector<json> readJsonLines(const fs::path& path) {
  std::vector<json> out;
  std::ifstream in(path);
  for (std::string line; std::getline(in, line);) {
    if (!line.empty()) out.push_back(json::parse(line));
  }
  return out;
}

struct Collect : MessageSink {
  void onMessage(const Message& m) override {
    std::lock_guard lock(mutex);
    messages.push_back(m);
  }
  std::size_t size() {
    std::lock_guard lock(mutex);
    return messages.size();
  }
  std::mutex mutex;
  std::vector<Message> messages;
};

// Every message alignd passed on equals node-mavlink's decoding of the same
// packet (its header and each field; NaN equals NaN). Returns the mismatches.
int compare(const std::vector<json>& expected, const std::vector<Message>& got) {
  int mismatches = 0;
  const std::size_t n = std::min(expected.size(), got.size());
  for (std::size_t i = 0; i < n; ++i) {
    const json& e = expected[i];
    const Message& m = got[i];
    const json mine = fields(m);
    bool same = e["msgid"] == idOf(m) && e["sysid"] == m.systemId && e["compid"] == m.componentId &&
                e["seq"] == m.sequence && e["version"] == m.version && e["signed"] == m.isSigned;
    for (const auto& [key, value] : e["fields"].items()) {
      if (!mine.contains(key)) {
        same = false;
      } else if (value.is_number_float() || mine[key].is_number_float()) {
        const double a = value.get<double>(), b = mine[key].get<double>();
        same = same && (a == b || (std::isnan(a) && std::isnan(b)));
      } else if (value != mine[key]) {
        same = false;
      }
    }
    if (!same && mismatches++ < 5) {
      ADD_FAILURE() << "packet " << i << ": node-mavlink " << e.dump() << "\nalignd "
                    << json{{"msgid", idOf(m)}, {"seq", m.sequence}, {"fields", mine}}.dump();
    }
  }
  return mismatches;
}

// The packets node-mavlink decoded that alignd should pass on: those of
// system 1 (the first autopilot), after its first heartbeat.
std::vector<json> followed(const std::vector<json>& all, int system) {
  std::vector<json> out;
  bool seen = false;
  for (const json& r : all) {
    if (r["sysid"] != system) continue;
    if (r["msgid"] == 0 && r["fields"]["autopilot"] != kAutopilotInvalid) seen = true;
    if (seen) out.push_back(r);
  }
  return out;
}

TEST(NodeMavlink, CrcExtraAgreesWithNodeMavlinks) {
  REQUIRE_NODE_MAVLINK();
  test::TempDir dir("alignd-node-mavlink");
  auto argv = node;
  argv.push_back("crc-extra");
  const test::RunResult r = test::run(argv, 60s);
  ASSERT_EQ(r.code, 0) << r.err;
  const json theirs = json::parse(r.out);
  for (const MessageInfo& m : kMessages) {
    EXPECT_EQ(theirs[std::to_string(m.id)], m.crcExtra) << m.name;
  }
}

TEST(NodeMavlink, TelemetrySentOverUdpAndItsTlogDecodeAsNodeMavlinkDecodesThem) {
  REQUIRE_NODE_MAVLINK();
  test::TempDir dir("alignd-node-mavlink");
  Transport transport(parseEndpoint("udp:127.0.0.1:0"));
  Collect udp;
  transport.start(udp);
  auto argv = node;
  argv.insert(argv.end(), {"send", std::to_string(transport.boundPort()),
                           (dir / "sent.tlog").string(), (dir / "sent.jsonl").string()});
  const test::RunResult r = test::run(argv, 120s);
  ASSERT_EQ(r.code, 0) << r.out << r.err;
  std::printf("%s", r.out.c_str());
  const std::vector<json> all = readJsonLines(dir / "sent.jsonl");
  const std::vector<json> expected = followed(all, 1);
  ASSERT_GT(expected.size(), 800u);
  for (int i = 0; i < 300 && udp.size() < expected.size(); ++i) std::this_thread::sleep_for(10ms);
  transport.stop();

  const ParserStats& s = transport.parserStats();
  EXPECT_EQ(udp.messages.size(), expected.size());
  EXPECT_EQ(compare(expected, udp.messages), 0);
  EXPECT_EQ(s.crcErrors.load(), 0u);
  EXPECT_EQ(s.followedSystem.load(), 1);
  EXPECT_EQ(s.beforeHeartbeat.load(), 1u);  // the ground station's heartbeat
  std::size_t secondSystem = 0, signedCount = 0;
  for (const json& e : all) secondSystem += e["sysid"] == 2;
  for (const json& e : expected) signedCount += e["signed"] == true;
  EXPECT_EQ(s.otherSystem.load(), secondSystem);
  EXPECT_EQ(s.signedNotVerified.load(), signedCount);
  EXPECT_GT(signedCount, 0u);

  // The pose history of what arrived: each position node-mavlink encoded,
  // looked up at its own boot time on the host clock, is that position; the
  // forward-facing rangefinder samples are set aside.
  PoseHistory history;
  for (const Message& m : udp.messages) history.onMessage(m);
  const std::int64_t offset = history.stats().clockOffsetNs.load();
  std::size_t positions = 0, forward = 0;
  for (const json& e : expected) {
    if (e["msgid"] == 132 && e["fields"]["orientation"] != kOrientationDownward) ++forward;
    if (e["msgid"] != 33) continue;
    const Pose pose =
        history.poseAt(e["fields"]["timeBootMs"].get<std::int64_t>() * 1'000'000 + offset);
    ASSERT_TRUE(pose.hasPosition);
    EXPECT_EQ(pose.positionAgeNs, 0);
    EXPECT_NEAR(pose.latDeg, e["fields"]["lat"].get<double>() * 1e-7, 1e-12);
    EXPECT_NEAR(pose.lonDeg, e["fields"]["lon"].get<double>() * 1e-7, 1e-12);
    EXPECT_NEAR(pose.altRelativeM, e["fields"]["relativeAlt"].get<double>() * 1e-3, 1e-9);
    ++positions;
  }
  EXPECT_EQ(positions, 200u);
  EXPECT_EQ(history.stats().notDownward.load(), forward);
  EXPECT_GT(forward, 0u);

  // The same packets from the .tlog node-mavlink's peer wrote.
  TlogReader reader;
  Collect tlog;
  const TlogStats ts = reader.read(dir / "sent.tlog", tlog);
  EXPECT_EQ(ts.records, all.size() + 0u);
  EXPECT_EQ(ts.resyncBytes, 0u);
  EXPECT_EQ(tlog.messages.size(), expected.size());
  EXPECT_EQ(compare(expected, tlog.messages), 0);
  EXPECT_EQ(ts.firstUtcUs, 1'700'000'000'000'000);
}

// The ArduPilot log in node-mavlink's package: every message of the seven
// that node-mavlink decodes, alignd decodes the same, with the same time
// stamp; and the pose history built from it interpolates back to each
// position sample at its own time.
TEST(NodeMavlink, ShippedArduPilotLogReadsAsNodeMavlinkReadsIt) {
  REQUIRE_NODE_MAVLINK();
  const fs::path log = kNodeModules / "node-mavlink/examples/vtol.tlog";
  if (!fs::exists(log)) GTEST_SKIP() << log << " is not in this node-mavlink";
  test::TempDir dir("alignd-node-mavlink");
  auto argv = node;
  argv.insert(argv.end(), {"decode", log.string(), (dir / "vtol.jsonl").string()});
  const test::RunResult r = test::run(argv, 120s);
  ASSERT_EQ(r.code, 0) << r.out << r.err;
  std::printf("node-mavlink: %s", r.out.c_str());
  const std::vector<json> all = readJsonLines(dir / "vtol.jsonl");
  const std::vector<json> expected = followed(all, 1);

  TlogReader reader;
  Collect got;
  const TlogStats ts = reader.read(log, got);
  const ParserStats& s = reader.parserStats();
  std::printf(
      "alignd: %llu records, %llu resync bytes, %llu packets, %llu crc errors, %llu unknown\n",
      static_cast<unsigned long long>(ts.records), static_cast<unsigned long long>(ts.resyncBytes),
      static_cast<unsigned long long>(s.packets.load()),
      static_cast<unsigned long long>(s.crcErrors.load()),
      static_cast<unsigned long long>(s.unknownMessages.load()));
  // Pair the two in order by (msgid, seq, time stamp): a message only alignd
  // decoded is set aside and shown; every one node-mavlink decoded must be
  // among alignd's, equal field by field.
  std::vector<Message> paired;
  std::vector<std::size_t> onlyAlignd;
  std::size_t e = 0;
  for (std::size_t i = 0; i < got.messages.size(); ++i) {
    const Message& m = got.messages[i];
    if (e < expected.size() && expected[e]["msgid"] == idOf(m) &&
        expected[e]["seq"] == m.sequence && expected[e]["tlogMs"] == m.receiptNs / 1'000'000) {
      paired.push_back(m);
      ++e;
    } else {
      onlyAlignd.push_back(i);
    }
  }
  EXPECT_EQ(paired.size(), expected.size()) << "node-mavlink decoded messages alignd did not";
  EXPECT_EQ(compare(expected, paired), 0);
  for (std::size_t i : onlyAlignd) {
    const Message& m = got.messages[i];
    std::printf("only alignd: #%zu msgid %u seq %u at %lld ms: %s\n", i, idOf(m), m.sequence,
                static_cast<long long>(m.receiptNs / 1'000'000), fields(m).dump().c_str());
  }
  // What node-mavlink's splitter counted invalid is all alignd may add.
  EXPECT_LE(onlyAlignd.size(), json::parse(r.out)["invalid"].get<std::size_t>());
  std::map<std::uint32_t, int> counts;
  for (const Message& m : got.messages) ++counts[idOf(m)];
  for (const auto& [id, n] : counts) std::printf("  msgid %u: %d\n", id, n);

  // The pose history of the flight, on the log's own (UTC) clock.
  PoseHistory::Options options;
  options.receiptIsUtc = true;
  PoseHistory history(options);
  std::vector<Message> positions;
  for (const Message& m : got.messages) {
    history.onMessage(m);
    if (std::holds_alternative<GlobalPositionInt>(m.payload)) positions.push_back(m);
  }
  ASSERT_GT(positions.size(), 100u);
  const std::int64_t offset = history.stats().clockOffsetNs.load();
  // The last positions (still in the ring): interpolated at their own boot
  // time, mapped to the log's clock, each is itself.
  int checked = 0;
  for (std::size_t i = positions.size() - 100; i < positions.size(); ++i) {
    const auto& p = std::get<GlobalPositionInt>(positions[i].payload);
    const Pose pose = history.poseAt(std::int64_t{p.timeBootMs} * 1'000'000 + offset);
    ASSERT_TRUE(pose.hasPosition);
    EXPECT_NEAR(pose.latDeg, p.lat * 1e-7, 1e-9);
    EXPECT_NEAR(pose.lonDeg, p.lon * 1e-7, 1e-9);
    EXPECT_EQ(pose.positionAgeNs, 0);
    ++checked;
  }
  EXPECT_EQ(checked, 100);
  // Receipt − boot of each position: how much later than the least each was received.
  std::int64_t worst = 0;
  for (const Message& m : positions) {
    const auto& p = std::get<GlobalPositionInt>(m.payload);
    worst = std::max(worst, m.receiptNs - std::int64_t{p.timeBootMs} * 1'000'000 - offset);
  }
  const AutopilotUtc utc = history.utc();
  std::printf(
      "clock: offset %.3f s (log UTC - boot), worst receipt delay over it %.0f ms, "
      "autopilot UTC - log UTC %.3f s\n",
      static_cast<double>(offset) * 1e-9, static_cast<double>(worst) * 1e-6,
      utc.valid ? static_cast<double>(utc.minusHostUs) * 1e-6 : 0.0);
  EXPECT_TRUE(utc.valid);
}

}  // namespace
}  // namespace alignd::mavlink
