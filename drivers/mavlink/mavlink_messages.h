#pragma once

#include <cstddef>
#include <cstdint>
#include <variant>

// The MAVLink messages alignd decodes, with their wire sizes and CRC_EXTRA
// seeds, written from the public definitions (message_definitions/v1.0:
// minimal.xml for HEARTBEAT, standard.xml for GLOBAL_POSITION_INT, common.xml
// for the rest). Field order on the wire is the definition's order sorted by
// element size, largest first (stable), extension fields appended unsorted;
// values are little-endian. Units are the definition's unless a comment says.
namespace alignd::mavlink {

// MAV_AUTOPILOT_INVALID: a heartbeat from something that is not an autopilot
// (a ground station, a gimbal, a companion computer).
inline constexpr std::uint8_t kAutopilotInvalid = 8;
// MAV_SENSOR_ROTATION_PITCH_270: a distance sensor facing down.
inline constexpr std::uint8_t kOrientationDownward = 25;

// HEARTBEAT (0).
struct Heartbeat {
  static constexpr std::uint32_t kId = 0;
  std::uint32_t customMode = 0;
  std::uint8_t type = 0;
  std::uint8_t autopilot = 0;
  std::uint8_t baseMode = 0;
  std::uint8_t systemStatus = 0;
  std::uint8_t mavlinkVersion = 0;
};

// SYSTEM_TIME (2): the autopilot's UTC (0 while it has none) at its boot time.
struct SystemTime {
  static constexpr std::uint32_t kId = 2;
  std::uint64_t timeUnixUs = 0;
  std::uint32_t timeBootMs = 0;
};

// ATTITUDE (30): radians, radians per second.
struct Attitude {
  static constexpr std::uint32_t kId = 30;
  std::uint32_t timeBootMs = 0;
  float roll = 0, pitch = 0, yaw = 0;
  float rollSpeed = 0, pitchSpeed = 0, yawSpeed = 0;
};

// GLOBAL_POSITION_INT (33): degE7, mm (alt is MSL), cm/s (north, east, down),
// centi-degrees (65535 when unknown).
struct GlobalPositionInt {
  static constexpr std::uint32_t kId = 33;
  std::uint32_t timeBootMs = 0;
  std::int32_t lat = 0, lon = 0;
  std::int32_t alt = 0, relativeAlt = 0;
  std::int16_t vx = 0, vy = 0, vz = 0;
  std::uint16_t hdg = 0;
};

// DISTANCE_SENSOR (132): cm; quaternion all zero when not given.
struct DistanceSensor {
  static constexpr std::uint32_t kId = 132;
  std::uint32_t timeBootMs = 0;
  std::uint16_t minDistance = 0, maxDistance = 0, currentDistance = 0;
  std::uint8_t type = 0, id = 0, orientation = 0, covariance = 0;
  // Extensions (zero when the sender's definition predates them).
  float horizontalFov = 0, verticalFov = 0;
  float quaternion[4] = {0, 0, 0, 0};
  std::uint8_t signalQuality = 0;
};

// TERRAIN_REPORT (136): degE7, m. No timestamp of its own.
struct TerrainReport {
  static constexpr std::uint32_t kId = 136;
  std::int32_t lat = 0, lon = 0;
  std::uint16_t spacing = 0;
  float terrainHeight = 0, currentHeight = 0;
  std::uint16_t pending = 0, loaded = 0;
};

// ALTITUDE (141): m; time_usec is since boot or UNIX epoch (the receiver tells
// them apart by magnitude).
struct Altitude {
  static constexpr std::uint32_t kId = 141;
  std::uint64_t timeUs = 0;
  float altitudeMonotonic = 0, altitudeAmsl = 0, altitudeLocal = 0;
  float altitudeRelative = 0, altitudeTerrain = 0, bottomClearance = 0;
};

using Payload = std::variant<Heartbeat, SystemTime, Attitude, GlobalPositionInt, DistanceSensor,
                             TerrainReport, Altitude>;

// The index of each message in Payload (and in the per-message counters).
enum class MessageKind : std::uint8_t {
  kHeartbeat,
  kSystemTime,
  kAttitude,
  kGlobalPositionInt,
  kDistanceSensor,
  kTerrainReport,
  kAltitude,
};
inline constexpr std::size_t kMessageKinds = 7;

// What the parser knows of each message: its id, its payload length without
// and with the extension fields, and its CRC_EXTRA seed.
struct MessageInfo {
  std::uint32_t id;
  const char* name;
  std::uint8_t baseLength;
  std::uint8_t fullLength;
  std::uint8_t crcExtra;
};

// The seven messages in MessageKind order. The CRC_EXTRA values are the ones
// the definitions yield (tests/unit/telemetry recomputes them from the field
// lists).
inline constexpr MessageInfo kMessages[kMessageKinds] = {
    {0, "HEARTBEAT", 9, 9, 50},           {2, "SYSTEM_TIME", 12, 12, 137},
    {30, "ATTITUDE", 28, 28, 39},         {33, "GLOBAL_POSITION_INT", 28, 28, 104},
    {132, "DISTANCE_SENSOR", 14, 39, 85}, {136, "TERRAIN_REPORT", 22, 22, 1},
    {141, "ALTITUDE", 32, 32, 47},
};

// The entry for a message id, nullptr for a message alignd does not decode.
constexpr const MessageInfo* findMessage(std::uint32_t id) {
  for (const MessageInfo& m : kMessages) {
    if (m.id == id) return &m;
  }
  return nullptr;
}

// A decoded packet: its header and its payload.
struct Message {
  std::int64_t receiptNs = 0;  // the caller's clock when the bytes arrived
  std::uint8_t version = 2;    // 1 or 2
  std::uint8_t sequence = 0;
  std::uint8_t systemId = 0;
  std::uint8_t componentId = 0;
  bool isSigned = false;  // v2 signature present (not verified)
  Payload payload;
};

}  // namespace alignd::mavlink
