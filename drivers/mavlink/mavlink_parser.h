#pragma once

#include <array>
#include <atomic>
#include <cstddef>
#include <cstdint>
#include <span>

#include "drivers/mavlink/mavlink_messages.h"

namespace alignd::mavlink {

// Receives the decoded messages of the followed system.
class MessageSink {
 public:
  virtual ~MessageSink() = default;
  // Called on the parser's thread, once per packet; must not block.
  virtual void onMessage(const Message& message) = 0;
};

// The parser's counters. Written by the parser's thread only, read from any
// thread (relaxed atomics: each counter on its own is exact, a set of them
// read together may be a packet apart).
struct ParserStats {
  std::atomic<std::uint64_t> bytes{0};    // every byte fed
  std::atomic<std::uint64_t> packets{0};  // frames with a good checksum
  std::atomic<std::uint64_t> packetsV1{0};
  std::atomic<std::uint64_t> packetsV2{0};
  std::atomic<std::uint64_t> crcErrors{0};        // frames of a known id whose checksum failed
  std::atomic<std::uint64_t> unknownMessages{0};  // frames of an id alignd does not decode
  std::atomic<std::uint64_t> lengthErrors{0};     // good checksum, payload length not the message's
  std::atomic<std::uint64_t> incompatible{0};     // v2 incompatibility flags alignd does not know
  std::atomic<std::uint64_t> signedNotVerified{0};  // v2 signed: signature skipped, not verified
  std::atomic<std::uint64_t> otherSystem{0};        // decoded, from a system id not followed
  std::atomic<std::uint64_t> beforeHeartbeat{0};    // decoded before any autopilot's heartbeat
  std::atomic<std::uint64_t> skippedBytes{0};       // bytes outside any frame (noise, resync)
  std::array<std::atomic<std::uint64_t>, kMessageKinds> perMessage{};  // followed system only
  std::atomic<int> followedSystem{-1};  // -1 until an autopilot's heartbeat
};

// A MAVLink v1/v2 frame parser for a byte stream (serial) or datagrams (UDP),
// written from the protocol specification.
//
// Frames: v1 `FE len seq sys comp msg payload crc`, v2 `FD len incompat compat
// seq sys comp msg[3] payload crc [signature 13]`. The checksum covers every
// byte after the magic and then the message's CRC_EXTRA. A failed checksum
// drops only the magic byte, and the search for the next frame starts on the
// byte after it: a false frame start in noise never swallows a good frame
// behind it. An id alignd does not decode cannot be checked: it counts as an
// unknown message and is skipped whole when the next magic byte follows it
// (or it ends a tlog record), else only its magic byte is dropped. v2 payloads may come truncated
// (trailing zeros removed): they are zero-extended to the message's length.
// A v2 frame whose incompatibility flags have any bit but "signed" set is
// dropped. Signatures are skipped and counted, never verified.
//
// The followed system is the first one whose HEARTBEAT says it is an
// autopilot (or the one given to the constructor); packets of other systems
// are counted and not passed on, and so is everything before that heartbeat.
//
// Thread safety: feed() and flush() from one thread; stats() from any.
// No allocation after construction: one fixed frame buffer.
class Parser {
 public:
  // The longest frame: v2 header 10 + payload 255 + checksum 2 + signature 13.
  static constexpr std::size_t kMaxFrame = 280;

  // followSystem: a system id to follow from the start, -1 to take the first
  // autopilot's.
  explicit Parser(int followSystem = -1);
  Parser(const Parser&) = delete;
  Parser& operator=(const Parser&) = delete;

  // Parses `bytes` (the continuation of what came before), calling `sink` for
  // each message of the followed system. A frame cut at the end waits in the
  // parser for the next call. endsFrame: the bytes end on a frame boundary
  // (one tlog record), so a frame of an unknown id that ends them is whole.
  void feed(std::span<const std::uint8_t> bytes, std::int64_t receiptNs, MessageSink& sink,
            bool endsFrame = false);
  // Drops a frame left incomplete (the end of a tlog record, of a file).
  void flush();

  const ParserStats& stats() const { return stats_; }

 private:
  enum class FrameResult { kConsumed, kRejected, kWait };
  // Parses whatever complete frames buffer_ holds.
  void parseBuffer(bool endsFrame, std::int64_t receiptNs, MessageSink& sink);
  // frame: `size` bytes of a frame, `avail` bytes buffered from its start.
  FrameResult handleFrame(const std::uint8_t* frame, std::size_t size, std::size_t avail,
                          bool endsFrame, std::int64_t receiptNs, MessageSink& sink);
  void deliver(const Message& message, MessageKind kind, MessageSink& sink);

  ParserStats stats_;
  std::array<std::uint8_t, 2 * kMaxFrame> buffer_{};
  std::size_t size_ = 0;
  // The payload zero-extended to its message's full length.
  std::array<std::uint8_t, 256> payload_{};
};

// Decodes a payload (zero-extended to info.fullLength) into its message.
Payload decodePayload(MessageKind kind, const std::uint8_t* payload);

}  // namespace alignd::mavlink
