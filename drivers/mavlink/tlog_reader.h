#pragma once

#include <cstdint>
#include <filesystem>

#include "drivers/mavlink/mavlink_parser.h"

namespace alignd::mavlink {

// What reading a .tlog found.
struct TlogStats {
  std::uint64_t records = 0;      // time stamps followed by a frame
  std::uint64_t resyncBytes = 0;  // bytes skipped to find the next record
  std::int64_t firstUtcUs = 0;    // the first and last record's time stamps
  std::int64_t lastUtcUs = 0;
};

// Reads a ground station's telemetry log: each MAVLink packet preceded by the
// time it was received, 8 bytes big-endian, microseconds since the UNIX epoch.
// Each message reaches the sink with receiptNs = that time in nanoseconds.
// A record whose frame does not follow its time stamp (a torn write) is
// skipped a byte at a time until a time stamp and a frame line up again.
// The file is read through a 64 KiB window, whatever its size.
//
// Thread safety: one reader per object; the parser's stats are its own.
class TlogReader {
 public:
  explicit TlogReader(int followSystem = -1) : parser_(followSystem) {}

  // Reads the whole file; throws std::runtime_error if it cannot be opened.
  TlogStats read(const std::filesystem::path& path, MessageSink& sink);

  const ParserStats& parserStats() const { return parser_.stats(); }

 private:
  Parser parser_;
};

}  // namespace alignd::mavlink
