#pragma once

// Test-side MAVLink frame building: payloads laid out by hand from the
// message definitions, framed as v1 or v2 with the checksum.

#include <cstdint>
#include <cstring>
#include <vector>

#include "drivers/mavlink/mavlink_crc.h"
#include "drivers/mavlink/mavlink_messages.h"

namespace alignd::mavlink::test {

class PayloadWriter {
 public:
  template <typename T>
  PayloadWriter& put(T value) {
    std::uint8_t b[sizeof(T)];
    std::memcpy(b, &value, sizeof(T));            // the test hosts are little-endian
    for (std::uint8_t x : b) bytes.push_back(x);  // not insert: see frame()
    return *this;
  }
  std::vector<std::uint8_t> bytes;
};

struct FrameOptions {
  int version = 2;
  std::uint8_t system = 1;
  std::uint8_t component = 1;
  std::uint8_t sequence = 0;
  bool sign = false;
  bool truncate = true;  // v2: trailing zeros removed, as senders do
  std::uint8_t extraIncompat = 0;
  int crcExtra = -1;  // -1: the message's own
};

inline std::vector<std::uint8_t> frame(std::uint32_t id, std::vector<std::uint8_t> payload,
                                       const FrameOptions& o = {}) {
  const MessageInfo* info = findMessage(id);
  std::uint8_t extra =
      o.crcExtra >= 0 ? static_cast<std::uint8_t>(o.crcExtra) : (info ? info->crcExtra : 0);
  if (o.version == 2 && o.truncate) {
    while (payload.size() > 1 && payload.back() == 0) payload.pop_back();
  }
  // Built byte by byte: GCC 12 at -O3 reports false -Warray-bounds and
  // -Wstringop-overflow for vector inserts here.
  std::vector<std::uint8_t> f;
  f.reserve(300);
  const auto len = static_cast<std::uint8_t>(payload.size());
  if (o.version == 1) {
    for (std::uint8_t b : {std::uint8_t{0xFE}, len, o.sequence, o.system, o.component,
                           static_cast<std::uint8_t>(id)}) {
      f.push_back(b);
    }
  } else {
    for (std::uint8_t b :
         {std::uint8_t{0xFD}, len, static_cast<std::uint8_t>((o.sign ? 1 : 0) | o.extraIncompat),
          std::uint8_t{0}, o.sequence, o.system, o.component, static_cast<std::uint8_t>(id),
          static_cast<std::uint8_t>(id >> 8), static_cast<std::uint8_t>(id >> 16)}) {
      f.push_back(b);
    }
  }
  for (std::uint8_t b : payload) f.push_back(b);
  std::uint16_t crc = crcAccumulate({f.data() + 1, f.size() - 1}, kCrcInit);
  crc = crcAccumulate(extra, crc);
  f.push_back(static_cast<std::uint8_t>(crc));
  f.push_back(static_cast<std::uint8_t>(crc >> 8));
  if (o.sign) {
    for (std::uint8_t i = 0; i < 13; ++i) f.push_back(static_cast<std::uint8_t>(0xA0 + i));
  }
  return f;
}

inline std::vector<std::uint8_t> heartbeatPayload(std::uint8_t autopilot = 3) {
  return PayloadWriter{}
      .put<std::uint32_t>(4)
      .put<std::uint8_t>(2)
      .put<std::uint8_t>(autopilot)
      .put<std::uint8_t>(81)
      .put<std::uint8_t>(4)
      .put<std::uint8_t>(3)
      .bytes;
}

inline std::vector<std::uint8_t> positionPayload(std::uint32_t bootMs, std::int32_t lat,
                                                 std::int32_t lon, std::int32_t altMm,
                                                 std::int32_t relMm) {
  return PayloadWriter{}
      .put(bootMs)
      .put(lat)
      .put(lon)
      .put(altMm)
      .put(relMm)
      .put<std::int16_t>(150)
      .put<std::int16_t>(-20)
      .put<std::int16_t>(5)
      .put<std::uint16_t>(9000)
      .bytes;
}

inline std::vector<std::uint8_t> attitudePayload(std::uint32_t bootMs, float roll, float pitch,
                                                 float yaw) {
  return PayloadWriter{}
      .put(bootMs)
      .put(roll)
      .put(pitch)
      .put(yaw)
      .put(0.01f)
      .put(0.02f)
      .put(0.03f)
      .bytes;
}

inline std::vector<std::uint8_t> distancePayload(std::uint32_t bootMs, std::uint16_t cm,
                                                 std::uint8_t orientation = 25) {
  return PayloadWriter{}
      .put(bootMs)
      .put<std::uint16_t>(20)
      .put<std::uint16_t>(4000)
      .put(cm)
      .put<std::uint8_t>(0)
      .put<std::uint8_t>(1)
      .put(orientation)
      .put<std::uint8_t>(0)
      .bytes;
}

inline void append(std::vector<std::uint8_t>& to, const std::vector<std::uint8_t>& bytes) {
  for (std::uint8_t b : bytes) to.push_back(b);
}

}  // namespace alignd::mavlink::test
