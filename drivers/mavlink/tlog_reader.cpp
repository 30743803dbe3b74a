#include "drivers/mavlink/tlog_reader.h"

#include <cstdint>
#include <cstring>
#include <fstream>
#include <stdexcept>
#include <vector>

namespace alignd::mavlink {
namespace {

// The length of the frame that starts at p (enough bytes of it given), 0 if p
// holds no frame start.
std::size_t frameLength(const std::uint8_t* p, std::size_t avail) {
  if (avail < 3) return 0;
  if (p[0] == 0xFE) return 8 + std::size_t{p[1]};
  if (p[0] == 0xFD) return 12 + std::size_t{p[1]} + ((p[2] & 0x01) ? 13 : 0);
  return 0;
}

constexpr std::uint64_t kMaxStampUs = INT64_MAX / 1000;

}  // namespace

TlogStats TlogReader::read(const std::filesystem::path& path, MessageSink& sink) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot open telemetry log " + path.string());
  // Read through a fixed window: a record is at most 8 + 280 bytes, so a
  // window holding more than that always holds the next record whole.
  constexpr std::size_t kRecord = 8 + Parser::kMaxFrame;
  std::vector<std::uint8_t> window(64 * 1024);
  std::size_t begin = 0, end = 0;
  bool eof = false;
  TlogStats stats;
  for (;;) {
    if (end - begin < kRecord && !eof) {
      std::memmove(window.data(), window.data() + begin, end - begin);
      end -= begin;
      begin = 0;
      in.read(reinterpret_cast<char*>(window.data() + end),
              static_cast<std::streamsize>(window.size() - end));
      const auto n = static_cast<std::size_t>(in.gcount());
      end += n;
      if (n == 0 || !in) eof = true;
    }
    if (end - begin <= 8) break;
    const std::uint8_t* record = window.data() + begin;
    const std::size_t avail = end - begin;
    const std::size_t frame = frameLength(record + 8, avail - 8);
    if (frame == 0 || 8 + frame > avail) {
      ++begin;
      ++stats.resyncBytes;
      continue;
    }
    std::uint64_t stamp = 0;
    for (std::size_t i = 0; i < 8; ++i) stamp = (stamp << 8) | record[i];
    // A time stamp past the year 2262 (out of range in ns) is not one.
    if (stamp > kMaxStampUs) {
      ++begin;
      ++stats.resyncBytes;
      continue;
    }
    const auto utcUs = static_cast<std::int64_t>(stamp);
    if (stats.records == 0) stats.firstUtcUs = utcUs;
    stats.lastUtcUs = utcUs;
    ++stats.records;
    parser_.feed({record + 8, frame}, utcUs * 1000, sink, /*endsFrame=*/true);
    parser_.flush();
    begin += 8 + frame;
  }
  return stats;
}

}  // namespace alignd::mavlink
