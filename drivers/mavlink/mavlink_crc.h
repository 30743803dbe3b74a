#pragma once

#include <cstddef>
#include <cstdint>
#include <span>

namespace alignd::mavlink {

// The MAVLink checksum: CRC-16/MCRF4XX (the spec's "X.25" accumulate, poly
// 0x1021 reflected, initial value 0xFFFF, no final xor).
inline constexpr std::uint16_t kCrcInit = 0xFFFF;

constexpr std::uint16_t crcAccumulate(std::uint8_t byte, std::uint16_t crc) {
  std::uint8_t tmp = static_cast<std::uint8_t>(byte ^ (crc & 0xFF));
  tmp = static_cast<std::uint8_t>(tmp ^ (tmp << 4));
  return static_cast<std::uint16_t>((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4));
}

constexpr std::uint16_t crcAccumulate(std::span<const std::uint8_t> bytes, std::uint16_t crc) {
  for (std::uint8_t b : bytes) crc = crcAccumulate(b, crc);
  return crc;
}

}  // namespace alignd::mavlink
