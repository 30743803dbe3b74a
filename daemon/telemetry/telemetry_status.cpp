#include "daemon/telemetry/telemetry_status.h"

#include <cctype>
#include <string>

namespace alignd {
namespace {

std::string lowerName(const char* name) {
  std::string s(name);
  for (char& c : s) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

}  // namespace

nlohmann::json TelemetryStatus::snapshot(const mavlink::ParserStats& parser,
                                         const mavlink::TransportStats* transport,
                                         const PoseHistory& history, std::int64_t nowNs) {
  const auto load = [](const auto& counter) { return counter.load(std::memory_order_relaxed); };
  nlohmann::json messages = nlohmann::json::object();
  const double dt = lastNs_ > 0 ? static_cast<double>(nowNs - lastNs_) * 1e-9 : 0.0;
  for (std::size_t i = 0; i < mavlink::kMessageKinds; ++i) {
    const std::uint64_t count = load(parser.perMessage[i]);
    nlohmann::json entry{{"count", count}};
    entry["rate_hz"] = dt > 0 ? nlohmann::json(static_cast<double>(count - lastCounts_[i]) / dt)
                              : nlohmann::json(nullptr);
    messages[lowerName(mavlink::kMessages[i].name)] = entry;
    lastCounts_[i] = count;
  }
  lastNs_ = nowNs;

  const int followed = parser.followedSystem.load(std::memory_order_relaxed);
  const std::int64_t age = history.lastSampleAgeNs(nowNs);
  const char* state = age < 0 ? "none" : age > staleAfterNs_ ? "stale" : "ok";
  nlohmann::json doc{
      {"state", state},
      {"system_id", followed >= 0 ? nlohmann::json(followed) : nlohmann::json(nullptr)},
      {"last_sample_age_ms",
       age >= 0 ? nlohmann::json(static_cast<double>(age) * 1e-6) : nlohmann::json(nullptr)},
      {"bytes", load(parser.bytes)},
      {"packets", load(parser.packets)},
      {"packets_v1", load(parser.packetsV1)},
      {"packets_v2", load(parser.packetsV2)},
      {"crc_errors", load(parser.crcErrors)},
      {"unknown_messages", load(parser.unknownMessages)},
      {"length_errors", load(parser.lengthErrors)},
      {"incompatible", load(parser.incompatible)},
      {"signed_not_verified", load(parser.signedNotVerified)},
      {"other_system", load(parser.otherSystem)},
      {"before_heartbeat", load(parser.beforeHeartbeat)},
      {"skipped_bytes", load(parser.skippedBytes)},
      {"messages", messages},
      {"clock_offset_ms",
       static_cast<double>(history.stats().clockOffsetNs.load(std::memory_order_relaxed)) * 1e-6},
      {"clock_resets", load(history.stats().clockResets)},
      {"rangefinder_not_downward", load(history.stats().notDownward)},
      {"rangefinder_out_of_range", load(history.stats().rangefinderOutOfRange)},
  };
  const AutopilotUtc utc = history.utc();
  doc["autopilot_utc_minus_host_ms"] =
      utc.valid ? nlohmann::json(static_cast<double>(utc.minusHostUs) * 1e-3)
                : nlohmann::json(nullptr);
  if (transport != nullptr) {
    doc["reads"] = load(transport->reads);
    doc["read_errors"] = load(transport->readErrors);
    doc["dropped_datagrams"] = load(transport->droppedDatagrams);
  }
  return doc;
}

}  // namespace alignd
