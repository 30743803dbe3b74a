#include "drivers/mavlink/mavlink_parser.h"

#include <algorithm>
#include <cstring>

#include "drivers/mavlink/mavlink_crc.h"

namespace alignd::mavlink {
namespace {

constexpr std::uint8_t kMagicV1 = 0xFE;
constexpr std::uint8_t kMagicV2 = 0xFD;
constexpr std::size_t kHeaderV1 = 6;  // magic, len, seq, sys, comp, msg
constexpr std::size_t kHeaderV2 = 10;
constexpr std::size_t kChecksum = 2;
constexpr std::size_t kSignature = 13;
constexpr std::uint8_t kIncompatSigned = 0x01;

// Single writer: a plain load and store, no locked read-modify-write.
void bump(std::atomic<std::uint64_t>& counter, std::uint64_t n = 1) {
  counter.store(counter.load(std::memory_order_relaxed) + n, std::memory_order_relaxed);
}

template <typename T>
T load(const std::uint8_t* p) {
  // Little-endian on the wire, whatever the host.
  std::uint64_t v = 0;
  for (std::size_t i = 0; i < sizeof(T); ++i) v |= std::uint64_t{p[i]} << (8 * i);
  if constexpr (std::is_same_v<T, float>) {
    const auto bits = static_cast<std::uint32_t>(v);
    float f;
    std::memcpy(&f, &bits, sizeof f);
    return f;
  } else {
    return static_cast<T>(v);
  }
}

std::size_t kindIndex(const MessageInfo* info) {
  return static_cast<std::size_t>(info - kMessages);
}

}  // namespace

Payload decodePayload(MessageKind kind, const std::uint8_t* p) {
  switch (kind) {
    case MessageKind::kHeartbeat: {
      Heartbeat m;
      m.customMode = load<std::uint32_t>(p);
      m.type = p[4];
      m.autopilot = p[5];
      m.baseMode = p[6];
      m.systemStatus = p[7];
      m.mavlinkVersion = p[8];
      return m;
    }
    case MessageKind::kSystemTime: {
      SystemTime m;
      m.timeUnixUs = load<std::uint64_t>(p);
      m.timeBootMs = load<std::uint32_t>(p + 8);
      return m;
    }
    case MessageKind::kAttitude: {
      Attitude m;
      m.timeBootMs = load<std::uint32_t>(p);
      m.roll = load<float>(p + 4);
      m.pitch = load<float>(p + 8);
      m.yaw = load<float>(p + 12);
      m.rollSpeed = load<float>(p + 16);
      m.pitchSpeed = load<float>(p + 20);
      m.yawSpeed = load<float>(p + 24);
      return m;
    }
    case MessageKind::kGlobalPositionInt: {
      GlobalPositionInt m;
      m.timeBootMs = load<std::uint32_t>(p);
      m.lat = load<std::int32_t>(p + 4);
      m.lon = load<std::int32_t>(p + 8);
      m.alt = load<std::int32_t>(p + 12);
      m.relativeAlt = load<std::int32_t>(p + 16);
      m.vx = load<std::int16_t>(p + 20);
      m.vy = load<std::int16_t>(p + 22);
      m.vz = load<std::int16_t>(p + 24);
      m.hdg = load<std::uint16_t>(p + 26);
      return m;
    }
    case MessageKind::kDistanceSensor: {
      DistanceSensor m;
      m.timeBootMs = load<std::uint32_t>(p);
      m.minDistance = load<std::uint16_t>(p + 4);
      m.maxDistance = load<std::uint16_t>(p + 6);
      m.currentDistance = load<std::uint16_t>(p + 8);
      m.type = p[10];
      m.id = p[11];
      m.orientation = p[12];
      m.covariance = p[13];
      m.horizontalFov = load<float>(p + 14);
      m.verticalFov = load<float>(p + 18);
      for (std::size_t i = 0; i < 4; ++i) m.quaternion[i] = load<float>(p + 22 + 4 * i);
      m.signalQuality = p[38];
      return m;
    }
    case MessageKind::kTerrainReport: {
      TerrainReport m;
      m.lat = load<std::int32_t>(p);
      m.lon = load<std::int32_t>(p + 4);
      m.terrainHeight = load<float>(p + 8);
      m.currentHeight = load<float>(p + 12);
      m.spacing = load<std::uint16_t>(p + 16);
      m.pending = load<std::uint16_t>(p + 18);
      m.loaded = load<std::uint16_t>(p + 20);
      return m;
    }
    case MessageKind::kAltitude: {
      Altitude m;
      m.timeUs = load<std::uint64_t>(p);
      m.altitudeMonotonic = load<float>(p + 8);
      m.altitudeAmsl = load<float>(p + 12);
      m.altitudeLocal = load<float>(p + 16);
      m.altitudeRelative = load<float>(p + 20);
      m.altitudeTerrain = load<float>(p + 24);
      m.bottomClearance = load<float>(p + 28);
      return m;
    }
  }
  return Heartbeat{};
}

Parser::Parser(int followSystem) {
  if (followSystem >= 0 && followSystem <= 255) stats_.followedSystem.store(followSystem);
}

void Parser::feed(std::span<const std::uint8_t> bytes, std::int64_t receiptNs, MessageSink& sink,
                  bool endsFrame) {
  bump(stats_.bytes, bytes.size());
  while (!bytes.empty()) {
    const std::size_t n = std::min(bytes.size(), buffer_.size() - size_);
    std::memcpy(buffer_.data() + size_, bytes.data(), n);
    size_ += n;
    bytes = bytes.subspan(n);
    parseBuffer(endsFrame && bytes.empty(), receiptNs, sink);
  }
}

void Parser::flush() {
  bump(stats_.skippedBytes, size_);
  size_ = 0;
}

void Parser::parseBuffer(bool endsFrame, std::int64_t receiptNs, MessageSink& sink) {
  std::size_t pos = 0;
  while (pos < size_) {
    const std::uint8_t magic = buffer_[pos];
    if (magic != kMagicV1 && magic != kMagicV2) {
      ++pos;
      bump(stats_.skippedBytes);
      continue;
    }
    const std::size_t avail = size_ - pos;
    const bool v2 = magic == kMagicV2;
    if (avail < (v2 ? 3u : 2u)) break;
    const std::size_t length = buffer_[pos + 1];
    const bool isSigned = v2 && (buffer_[pos + 2] & kIncompatSigned);
    const std::size_t frame =
        (v2 ? kHeaderV2 : kHeaderV1) + length + kChecksum + (isSigned ? kSignature : 0);
    if (avail < frame) break;
    const FrameResult result =
        handleFrame(buffer_.data() + pos, frame, avail, endsFrame, receiptNs, sink);
    if (result == FrameResult::kWait) break;
    if (result == FrameResult::kConsumed) {
      pos += frame;
    } else {
      ++pos;
      bump(stats_.skippedBytes);
    }
  }
  // The frame buffer holds two frames: what is left is less than one.
  size_ -= pos;
  if (size_ > 0 && pos > 0) std::memmove(buffer_.data(), buffer_.data() + pos, size_);
}

Parser::FrameResult Parser::handleFrame(const std::uint8_t* f, std::size_t size, std::size_t avail,
                                        bool endsFrame, std::int64_t receiptNs, MessageSink& sink) {
  const bool v2 = f[0] == kMagicV2;
  const std::size_t header = v2 ? kHeaderV2 : kHeaderV1;
  const std::size_t length = f[1];
  const std::uint32_t id =
      v2 ? (std::uint32_t{f[7]} | std::uint32_t{f[8]} << 8 | std::uint32_t{f[9]} << 16) : f[5];
  const MessageInfo* info = findMessage(id);
  if (info == nullptr) {
    // Cannot be checked without its CRC_EXTRA. Taken as a frame (and skipped
    // whole) when the next frame's magic follows it, or when it ends data
    // that ends on a frame boundary (a tlog record); otherwise it is a false
    // start in noise or inside another frame, and only its magic byte is
    // dropped: a false start never swallows a good frame.
    if (size == avail && !endsFrame) return FrameResult::kWait;
    const bool framed = size == avail || f[size] == kMagicV1 || f[size] == kMagicV2;
    if (!framed) return FrameResult::kRejected;
    bump(stats_.unknownMessages);
    bump(stats_.packets);
    bump(v2 ? stats_.packetsV2 : stats_.packetsV1);
    return FrameResult::kConsumed;
  }
  std::uint16_t crc = crcAccumulate({f + 1, header - 1 + length}, kCrcInit);
  crc = crcAccumulate(info->crcExtra, crc);
  const std::uint16_t wire =
      static_cast<std::uint16_t>(f[header + length] | (f[header + length + 1] << 8));
  if (crc != wire) {
    bump(stats_.crcErrors);
    return FrameResult::kRejected;
  }
  bump(stats_.packets);
  bump(v2 ? stats_.packetsV2 : stats_.packetsV1);
  if (v2 && (f[2] & ~kIncompatSigned) != 0) {
    bump(stats_.incompatible);
    return FrameResult::kConsumed;
  }
  // v1 carries the base fields exactly; v2 may truncate trailing zeros and may
  // carry the extensions, never more than the full message.
  if ((!v2 && length != info->baseLength) || (v2 && length > info->fullLength)) {
    bump(stats_.lengthErrors);
    return FrameResult::kConsumed;
  }
  Message message;
  message.receiptNs = receiptNs;
  message.version = v2 ? 2 : 1;
  message.sequence = v2 ? f[4] : f[2];
  message.systemId = v2 ? f[5] : f[3];
  message.componentId = v2 ? f[6] : f[4];
  message.isSigned = v2 && (f[2] & kIncompatSigned);
  if (message.isSigned) bump(stats_.signedNotVerified);
  std::memcpy(payload_.data(), f + header, length);
  std::memset(payload_.data() + length, 0, info->fullLength - length);
  const auto kind = static_cast<MessageKind>(kindIndex(info));
  message.payload = decodePayload(kind, payload_.data());
  deliver(message, kind, sink);
  return FrameResult::kConsumed;
}

void Parser::deliver(const Message& message, MessageKind kind, MessageSink& sink) {
  int followed = stats_.followedSystem.load(std::memory_order_relaxed);
  if (followed < 0) {
    const auto* hb = std::get_if<Heartbeat>(&message.payload);
    if (hb == nullptr || hb->autopilot == kAutopilotInvalid) {
      bump(stats_.beforeHeartbeat);
      return;
    }
    followed = message.systemId;
    stats_.followedSystem.store(followed, std::memory_order_relaxed);
  }
  if (message.systemId != followed) {
    bump(stats_.otherSystem);
    return;
  }
  bump(stats_.perMessage[static_cast<std::size_t>(kind)]);
  sink.onMessage(message);
}

}  // namespace alignd::mavlink
