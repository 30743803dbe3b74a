// libFuzzer target: the MAVLink frame parser and the pose history behind it.
// The first byte chooses how the rest arrives: as a byte stream cut into
// pieces of 1..64 bytes (a serial port), as one tlog record, or whole. It must
// never crash or read out of bounds, every decoded message must come from the
// followed system, and the counters must add up: no more frames than bytes.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <span>

#include "daemon/telemetry/pose_history.h"
#include "drivers/mavlink/mavlink_parser.h"

namespace {

struct Check : alignd::mavlink::MessageSink {
  explicit Check(const alignd::mavlink::Parser& p) : parser(p) {}
  void onMessage(const alignd::mavlink::Message& m) override {
    if (m.systemId != parser.stats().followedSystem.load()) std::abort();
    if (m.version != 1 && m.version != 2) std::abort();
    history.onMessage(m);
    ++messages;
  }
  const alignd::mavlink::Parser& parser;
  alignd::PoseHistory history;
  std::uint64_t messages = 0;
};

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  if (size == 0) return 0;
  const std::uint8_t mode = data[0];
  std::span<const std::uint8_t> rest(data + 1, size - 1);
  alignd::mavlink::Parser parser;
  Check local(parser);
  std::int64_t t = 0;
  if (mode % 3 == 0) {
    const std::size_t piece = 1 + mode / 3 % 64;
    while (!rest.empty()) {
      const std::size_t n = rest.size() < piece ? rest.size() : piece;
      parser.feed(rest.first(n), t += 1'000'000, local);
      rest = rest.subspan(n);
    }
  } else {
    parser.feed(rest, 0, local, /*endsFrame=*/mode % 3 == 1);
  }
  parser.flush();
  const auto& s = parser.stats();
  if (s.bytes.load() != size - 1) std::abort();
  if (s.packets.load() * 8 > s.bytes.load()) std::abort();  // a frame is at least 8 bytes
  if (local.messages > s.packets.load()) std::abort();
  // Readers of whatever the history holds.
  const alignd::Pose pose = local.history.poseAt(t);
  if (pose.hasPosition && (pose.latDeg < -215 || pose.latDeg > 215)) std::abort();
  (void)local.history.utc();
  (void)local.history.lastSampleAgeNs(t);
  return 0;
}
