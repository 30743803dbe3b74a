#pragma once

#include <array>
#include <cstdint>
#include <nlohmann/json.hpp>

#include "daemon/telemetry/pose_history.h"
#include "drivers/mavlink/mavlink_parser.h"
#include "drivers/mavlink/mavlink_transport.h"

namespace alignd {

// The `telemetry` section of the health status document: the link's and the
// parser's counters, each message's rate since the previous snapshot, the
// followed system, the newest sample's age and whether it is stale, the
// boot-to-host clock offset, and the autopilot's UTC against the host's.
//
// Thread safety: snapshot() from one thread (the health server's); it only
// reads the counters and the history, which the telemetry thread writes.
class TelemetryStatus {
 public:
  explicit TelemetryStatus(std::int64_t staleAfterNs = 2'000'000'000)
      : staleAfterNs_(staleAfterNs) {}

  // transport may be null (a .tlog read). nowNs: the host clock the history's
  // samples are on.
  nlohmann::json snapshot(const mavlink::ParserStats& parser,
                          const mavlink::TransportStats* transport, const PoseHistory& history,
                          std::int64_t nowNs);

 private:
  std::int64_t staleAfterNs_;
  std::int64_t lastNs_ = 0;
  std::array<std::uint64_t, mavlink::kMessageKinds> lastCounts_{};
};

}  // namespace alignd
