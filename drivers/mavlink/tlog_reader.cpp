#include "drivers/mavlink/tlog_reader.h"

#include <cstring>
#include <fstream>
#include <iterator>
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

}  // namespace

TlogStats TlogReader::read(const std::filesystem::path& path, MessageSink& sink) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot open telemetry log " + path.string());
  // A log is read once, off the frame path: the whole file in memory.
  const std::vector<std::uint8_t> data((std::istreambuf_iterator<char>(in)),
                                       std::istreambuf_iterator<char>());
  TlogStats stats;
  std::size_t pos = 0;
  while (pos + 8 < data.size()) {
    const std::uint8_t* record = data.data() + pos;
    const std::size_t frame = frameLength(record + 8, data.size() - pos - 8);
    if (frame == 0 || pos + 8 + frame > data.size()) {
      ++pos;
      ++stats.resyncBytes;
      continue;
    }
    std::int64_t utcUs = 0;
    for (std::size_t i = 0; i < 8; ++i) utcUs = (utcUs << 8) | record[i];
    if (stats.records == 0) stats.firstUtcUs = utcUs;
    stats.lastUtcUs = utcUs;
    ++stats.records;
    parser_.feed({record + 8, frame}, utcUs * 1000, sink, /*endsFrame=*/true);
    parser_.flush();
    pos += 8 + frame;
  }
  return stats;
}

}  // namespace alignd::mavlink
