#include "drivers/mavlink/mavlink_transport.h"

#include <arpa/inet.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <pty.h>
#include <sys/socket.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <thread>
#include <vector>

#include "drivers/mavlink/tlog_reader.h"
#include "tests/unit/telemetry/mavlink_frames.h"

namespace alignd::mavlink {
namespace {

using namespace std::chrono_literals;
using test::append;
using test::frame;

struct Collect : MessageSink {
  void onMessage(const Message& m) override {
    std::lock_guard lock(mutex);
    messages.push_back(m);
    count.store(messages.size());
  }
  bool waitFor(std::size_t n) const {
    for (int i = 0; i < 500 && count.load() < n; ++i) std::this_thread::sleep_for(10ms);
    return count.load() >= n;
  }
  std::mutex mutex;
  std::vector<Message> messages;
  std::atomic<std::size_t> count{0};
};

std::vector<std::uint8_t> someTelemetry(int n) {
  std::vector<std::uint8_t> bytes;
  append(bytes, frame(0, test::heartbeatPayload()));
  for (int i = 0; i < n; ++i) {
    const auto t = static_cast<std::uint32_t>(1000 + 20 * i);
    append(bytes, frame(33, test::positionPayload(t, 473977418 + i, 85455939, 500000, 40000)));
    append(bytes, frame(30, test::attitudePayload(t, 0.01f * static_cast<float>(i), 0, 1)));
  }
  return bytes;
}

TEST(MavlinkEndpoint, ParsesUdpAndSerialAndNamesWhatIsWrong) {
  const Endpoint udp = parseEndpoint("udp:0.0.0.0:14550");
  EXPECT_EQ(udp.kind, Endpoint::Kind::kUdp);
  EXPECT_EQ(udp.host, "0.0.0.0");
  EXPECT_EQ(udp.port, 14550);
  const Endpoint serial = parseEndpoint("serial:/dev/ttyS1:921600");
  EXPECT_EQ(serial.kind, Endpoint::Kind::kSerial);
  EXPECT_EQ(serial.device, "/dev/ttyS1");
  EXPECT_EQ(serial.baud, 921600);
  EXPECT_THROW(parseEndpoint("tcp:1.2.3.4:5"), std::invalid_argument);
  EXPECT_THROW(parseEndpoint("udp:localhost:5"), std::invalid_argument);
  EXPECT_THROW(parseEndpoint("udp:0.0.0.0:70000"), std::invalid_argument);
  EXPECT_THROW(parseEndpoint("serial:/dev/ttyS1:12345"), std::invalid_argument);
  EXPECT_THROW(parseEndpoint("serial:/dev/ttyS1"), std::invalid_argument);
  try {
    parseEndpoint("serial:/dev/ttyS1:fast");
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("fast"), std::string::npos);
  }
}

TEST(MavlinkTransport, UdpDatagramsReachTheSinkAndStopWakesTheThread) {
  Transport transport(parseEndpoint("udp:127.0.0.1:0"));
  Collect sink;
  transport.start(sink);
  ASSERT_GT(transport.boundPort(), 0);
  const int fd = socket(AF_INET, SOCK_DGRAM, 0);
  sockaddr_in to{};
  to.sin_family = AF_INET;
  to.sin_port = htons(static_cast<std::uint16_t>(transport.boundPort()));
  inet_pton(AF_INET, "127.0.0.1", &to.sin_addr);
  const auto bytes = someTelemetry(50);
  // Datagrams of a few frames each, as a router sends them.
  for (std::size_t at = 0; at < bytes.size(); at += 200) {
    const std::size_t n = std::min<std::size_t>(200, bytes.size() - at);
    ASSERT_EQ(sendto(fd, bytes.data() + at, n, 0, reinterpret_cast<sockaddr*>(&to), sizeof to),
              static_cast<ssize_t>(n));
  }
  close(fd);
  ASSERT_TRUE(sink.waitFor(101));
  const auto t0 = std::chrono::steady_clock::now();
  transport.stop();
  EXPECT_LT(std::chrono::steady_clock::now() - t0, 1s);
  EXPECT_FALSE(transport.running());
  EXPECT_EQ(transport.parserStats().packets.load(), 101u);
  EXPECT_EQ(transport.parserStats().bytes.load(), bytes.size());
  EXPECT_GT(transport.stats().lastReceiptNs.load(), 0);
  EXPECT_GT(sink.messages.back().receiptNs, 0);
}

// A flood the socket cannot hold while the thread is busy: every datagram is
// either parsed or counted as dropped by the kernel, none vanishes unseen.
TEST(MavlinkTransport, UdpFloodIsParsedOrCountedAsDropped) {
  struct SlowFirst : Collect {
    void onMessage(const Message& m) override {
      if (count.load() == 0) std::this_thread::sleep_for(200ms);
      Collect::onMessage(m);
    }
  };
  Transport transport(parseEndpoint("udp:127.0.0.1:0"));
  SlowFirst sink;
  transport.start(sink);
  const int fd = socket(AF_INET, SOCK_DGRAM, 0);
  sockaddr_in to{};
  to.sin_family = AF_INET;
  to.sin_port = htons(static_cast<std::uint16_t>(transport.boundPort()));
  inet_pton(AF_INET, "127.0.0.1", &to.sin_addr);
  const auto send = [&](const std::vector<std::uint8_t>& f) {
    sendto(fd, f.data(), f.size(), 0, reinterpret_cast<sockaddr*>(&to), sizeof to);
  };
  send(frame(0, test::heartbeatPayload()));
  std::this_thread::sleep_for(20ms);  // the thread is now in the slow sink
  // 20 times the seven messages at 50 Hz for a second, at once.
  constexpr int kFlood = 20 * 7 * 50;
  for (int i = 0; i < kFlood; ++i) {
    send(frame(30, test::attitudePayload(static_cast<std::uint32_t>(i), 0, 0, 0)));
  }
  std::this_thread::sleep_for(400ms);
  // One more after the queue drained: it carries the final drop count.
  send(frame(30, test::attitudePayload(999999, 0, 0, 0)));
  const auto dropped = [&] { return transport.stats().droppedDatagrams.load(); };
  for (int i = 0; i < 300 && sink.count.load() + dropped() < kFlood + 2u; ++i) {
    std::this_thread::sleep_for(10ms);
  }
  transport.stop();
  close(fd);
  std::printf("flood of %d: %zu parsed, %llu dropped by the kernel\n", kFlood + 2,
              sink.count.load(), static_cast<unsigned long long>(dropped()));
  EXPECT_GT(dropped(), 0u);
  EXPECT_EQ(sink.count.load() + dropped(), kFlood + 2u);
  EXPECT_EQ(transport.parserStats().crcErrors.load(), 0u);
}

TEST(MavlinkTransport, SerialPortInRawModeThroughAPseudoTerminal) {
  int master = -1, slave = -1;
  char name[128];
  ASSERT_EQ(openpty(&master, &slave, name, nullptr, nullptr), 0);
  Transport transport(parseEndpoint(std::string("serial:") + name + ":921600"));
  Collect sink;
  transport.start(sink);
  const auto bytes = someTelemetry(50);
  // A serial line delivers arbitrary pieces: 7 bytes at a time. Raw mode
  // passes 0x0A, 0x0D, 0x11, 0x13 and 0x7F unchanged, as MAVLink needs.
  for (std::size_t at = 0; at < bytes.size(); at += 7) {
    const std::size_t n = std::min<std::size_t>(7, bytes.size() - at);
    ASSERT_EQ(write(master, bytes.data() + at, n), static_cast<ssize_t>(n));
  }
  ASSERT_TRUE(sink.waitFor(101));
  transport.stop();
  EXPECT_EQ(transport.parserStats().crcErrors.load(), 0u);
  EXPECT_EQ(transport.parserStats().bytes.load(), bytes.size());
  close(master);
  close(slave);
}

TEST(MavlinkTransport, StartFailsWithTheEndpointNamed) {
  Transport transport(parseEndpoint("serial:/nonexistent/ttyX:57600"));
  Collect sink;
  try {
    transport.start(sink);
    FAIL() << "started on a missing device";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent/ttyX"), std::string::npos);
  }
  EXPECT_FALSE(transport.running());
}

TEST(TlogReader, EachRecordsTimeStampBecomesItsReceiptTime) {
  const auto path =
      std::filesystem::temp_directory_path() / ("alignd-tlog-" + std::to_string(getpid()));
  std::vector<std::uint8_t> file;
  const auto record = [&](std::int64_t utcUs, const std::vector<std::uint8_t>& f) {
    for (int i = 7; i >= 0; --i) file.push_back(static_cast<std::uint8_t>(utcUs >> (8 * i)));
    append(file, f);
  };
  const std::int64_t t0 = 1'700'000'000'000'000;
  record(t0, frame(0, test::heartbeatPayload()));
  record(t0 + 100, frame(33, test::positionPayload(5000, 1, 2, 3, 4), {.version = 1}));
  file.push_back(0x42);  // a torn byte between records
  record(INT64_MAX, frame(30, test::attitudePayload(5005, 0, 0, 0)));  // past 2262: not a time
  record(t0 + 200, frame(30, test::attitudePayload(5010, 0, 0, 0), {.sign = true}));
  std::ofstream(path, std::ios::binary)
      .write(reinterpret_cast<const char*>(file.data()), static_cast<std::streamsize>(file.size()));
  TlogReader reader;
  Collect sink;
  const TlogStats stats = reader.read(path, sink);
  std::filesystem::remove(path);
  EXPECT_EQ(stats.records, 3u);
  EXPECT_GT(stats.resyncBytes, 8u);
  EXPECT_EQ(stats.firstUtcUs, t0);
  EXPECT_EQ(stats.lastUtcUs, t0 + 200);
  ASSERT_EQ(sink.messages.size(), 3u);
  EXPECT_EQ(sink.messages[1].receiptNs, (t0 + 100) * 1000);
  EXPECT_TRUE(sink.messages[2].isSigned);
  EXPECT_THROW(reader.read("/nonexistent.tlog", sink), std::runtime_error);
}

}  // namespace
}  // namespace alignd::mavlink
