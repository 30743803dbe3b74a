// MAVLink telemetry: the frame parser's throughput on a stream shaped like an
// ArduPilot link (the seven decoded messages among as many others it does not
// decode, v1 and v2, some signed), whole datagrams and 16-byte serial pieces;
// the parser feeding the pose history; a pose lookup; and the UDP transport's
// own thread CPU per packet over loopback (syscalls included).
#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <atomic>
#include <cstdint>
#include <ctime>
#include <vector>

#include <benchmark/benchmark.h>

#include "daemon/telemetry/pose_history.h"
#include "drivers/mavlink/mavlink_parser.h"
#include "drivers/mavlink/mavlink_transport.h"
#include "tests/unit/telemetry/mavlink_frames.h"

namespace alignd::mavlink {
namespace {

using test::append;
using test::frame;

struct Discard : MessageSink {
  void onMessage(const Message& m) override {
    benchmark::DoNotOptimize(&m);
    ++count;
  }
  std::uint64_t count = 0;
};

// One second of a link at `rate` Hz: per tick one each of the seven messages'
// periodic ones and as many frames of ids alignd does not decode.
std::vector<std::uint8_t> linkSecond(std::uint32_t rate, std::uint32_t* packets) {
  std::vector<std::uint8_t> bytes;
  append(bytes, frame(0, test::heartbeatPayload()));
  *packets = 1;
  for (std::uint32_t i = 0; i < rate; ++i) {
    const std::uint32_t t = 1000 + i * (1000 / rate);
    const bool v1 = i % 4 == 3;
    const test::FrameOptions o{
        .version = v1 ? 1 : 2, .sequence = static_cast<std::uint8_t>(i), .sign = !v1 && i % 7 == 0};
    append(bytes, frame(33,
                        test::positionPayload(t, 473977418 + static_cast<std::int32_t>(i), 85455939,
                                              500000, 40000),
                        o));
    append(bytes, frame(30, test::attitudePayload(t, 0.1f, -0.02f, 1.5f), o));
    append(bytes, frame(132, test::distancePayload(t, 4000), o));
    // Ids alignd does not decode (AHRS 163, VFR_HUD 74, SYS_STATUS 1, RC_CHANNELS 65).
    append(bytes, frame(163, std::vector<std::uint8_t>(28, 0x11), {.sequence = 1}));
    append(bytes, frame(74, std::vector<std::uint8_t>(20, 0x22), {.sequence = 2}));
    append(bytes, frame(1, std::vector<std::uint8_t>(31, 0x33), {.sequence = 3}));
    append(bytes, frame(65, std::vector<std::uint8_t>(42, 0x44), {.sequence = 4}));
    *packets += 7;
  }
  return bytes;
}

void BM_ParseDatagrams(benchmark::State& state) {
  std::uint32_t packets = 0;
  const auto bytes = linkSecond(50, &packets);
  Parser parser;
  Discard sink;
  for (auto _ : state) parser.feed(bytes, 0, sink);
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations()) * packets);
  state.SetBytesProcessed(static_cast<std::int64_t>(state.iterations() * bytes.size()));
  state.counters["decoded_per_iter"] = static_cast<double>(sink.count) / state.iterations();
  if (parser.stats().crcErrors.load() != 0) state.SkipWithError("crc errors");
}
BENCHMARK(BM_ParseDatagrams);

void BM_ParseSerialPieces(benchmark::State& state) {
  std::uint32_t packets = 0;
  const auto bytes = linkSecond(50, &packets);
  const auto piece = static_cast<std::size_t>(state.range(0));
  Parser parser;
  Discard sink;
  for (auto _ : state) {
    for (std::size_t at = 0; at < bytes.size(); at += piece) {
      parser.feed({bytes.data() + at, std::min(piece, bytes.size() - at)}, 0, sink);
    }
  }
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations()) * packets);
  state.SetBytesProcessed(static_cast<std::int64_t>(state.iterations() * bytes.size()));
}
BENCHMARK(BM_ParseSerialPieces)->Arg(16)->Arg(1);

void BM_ParseIntoPoseHistory(benchmark::State& state) {
  std::uint32_t packets = 0;
  const auto bytes = linkSecond(50, &packets);
  Parser parser;
  PoseHistory history;
  std::int64_t t = 0;
  for (auto _ : state) parser.feed(bytes, t += 1'000'000'000, history);
  state.SetItemsProcessed(static_cast<std::int64_t>(state.iterations()) * packets);
}
BENCHMARK(BM_ParseIntoPoseHistory);

void BM_PoseAt(benchmark::State& state) {
  std::uint32_t packets = 0;
  const auto bytes = linkSecond(50, &packets);
  Parser parser;
  PoseHistory history;
  parser.feed(bytes, 5'000'000'000, history);
  const std::int64_t offset = history.stats().clockOffsetNs.load();
  std::int64_t t = 1200 * 1'000'000 + offset;
  for (auto _ : state) {
    benchmark::DoNotOptimize(history.poseAt(t));
    t = t > 1900 * 1'000'000 + offset ? 1200 * 1'000'000 + offset : t + 3'000'000;
  }
}
BENCHMARK(BM_PoseAt);

// The transport thread's CPU time (CLOCK_THREAD_CPUTIME_ID, read on that
// thread) per packet: one packet per datagram, a poll wakeup each, as a link
// at a low rate delivers them. The sender is this thread.
struct ThreadCpu : MessageSink {
  void onMessage(const Message&) override {
    timespec ts{};
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    cpuNs.store(std::int64_t{ts.tv_sec} * 1'000'000'000 + ts.tv_nsec, std::memory_order_relaxed);
    count.fetch_add(1, std::memory_order_release);
  }
  std::atomic<std::int64_t> cpuNs{0};
  std::atomic<std::uint64_t> count{0};
};

void BM_UdpTransportThreadCpu(benchmark::State& state) {
  Transport transport(parseEndpoint("udp:127.0.0.1:0"));
  ThreadCpu sink;
  transport.start(sink);
  const int fd = socket(AF_INET, SOCK_DGRAM, 0);
  sockaddr_in to{};
  to.sin_family = AF_INET;
  to.sin_port = htons(static_cast<std::uint16_t>(transport.boundPort()));
  inet_pton(AF_INET, "127.0.0.1", &to.sin_addr);
  auto hb = frame(0, test::heartbeatPayload());
  sendto(fd, hb.data(), hb.size(), 0, reinterpret_cast<sockaddr*>(&to), sizeof to);
  while (sink.count.load() < 1) usleep(100);
  const auto packet = frame(30, test::attitudePayload(1, 0.1f, 0.2f, 0.3f));
  const std::int64_t cpu0 = sink.cpuNs.load();
  std::uint64_t sent = 0;
  for (auto _ : state) {
    sendto(fd, packet.data(), packet.size(), 0, reinterpret_cast<sockaddr*>(&to), sizeof to);
    ++sent;
    // Wait for it, so that each datagram is its own wakeup.
    while (sink.count.load(std::memory_order_acquire) < sent + 1) {
    }
  }
  const std::int64_t cpu1 = sink.cpuNs.load();
  transport.stop();
  close(fd);
  state.counters["thread_cpu_ns_per_packet"] =
      static_cast<double>(cpu1 - cpu0) / static_cast<double>(sent);
  state.SetItemsProcessed(static_cast<std::int64_t>(sent));
}
BENCHMARK(BM_UdpTransportThreadCpu)->UseRealTime();

}  // namespace
}  // namespace alignd::mavlink

BENCHMARK_MAIN();
