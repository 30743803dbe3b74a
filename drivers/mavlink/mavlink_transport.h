#pragma once

#include <sys/types.h>

#include <atomic>
#include <cstdint>
#include <string>
#include <string_view>
#include <thread>

#include "drivers/mavlink/mavlink_parser.h"

namespace alignd::mavlink {

// Where the telemetry comes from: `udp:HOST:PORT` (a socket bound there, the
// autopilot or a router sends to it) or `serial:/dev/ttyX:BAUD` (raw termios).
struct Endpoint {
  enum class Kind { kUdp, kSerial };
  Kind kind = Kind::kUdp;
  std::string host;    // udp: the address to bind (0.0.0.0 for any)
  int port = 0;        // udp: 0 picks a free port (boundPort() tells which)
  std::string device;  // serial
  int baud = 0;        // serial
};

// Parses an endpoint string; throws std::invalid_argument naming what is wrong.
Endpoint parseEndpoint(std::string_view text);

// The transport's own counters (beside the parser's).
struct TransportStats {
  std::atomic<std::uint64_t> reads{0};         // datagrams or read() calls that returned data
  std::atomic<std::uint64_t> readErrors{0};    // failed reads (the loop goes on)
  std::atomic<std::int64_t> lastReceiptNs{0};  // CLOCK_MONOTONIC of the latest data, 0 before
  // udp: datagrams the kernel dropped because the socket's receive buffer was
  // full (SO_RXQ_OVFL, as of the latest datagram received).
  std::atomic<std::uint64_t> droppedDatagrams{0};
};

// Reads MAVLink from an endpoint on a thread of its own and hands each message
// of the followed system to a sink on that thread.
//
// States: stopped -> (start) -> running -> (stop) -> stopped. start() opens
// the endpoint (throws std::runtime_error naming it on failure) and starts the
// thread; stop() wakes the thread through an eventfd and joins it; the
// destructor stops. The sink is borrowed: it must outlive the running state.
// Receipt times are CLOCK_MONOTONIC, taken when a read returns. The thread is
// named alignd-mavlink.
//
// Thread safety: start()/stop() from one controlling thread; stats() and
// parserStats() from any thread. The thread allocates nothing after start.
class Transport {
 public:
  explicit Transport(Endpoint endpoint, int followSystem = -1);
  ~Transport();
  Transport(const Transport&) = delete;
  Transport& operator=(const Transport&) = delete;

  void start(MessageSink& sink);
  void stop();
  bool running() const { return thread_.joinable(); }

  // The UDP port bound (after start), 0 for a serial endpoint.
  int boundPort() const { return boundPort_; }
  const TransportStats& stats() const { return stats_; }
  const ParserStats& parserStats() const { return parser_.stats(); }

 private:
  void run(MessageSink* sink);
  ssize_t receiveDatagram(std::uint8_t* data, std::size_t size);
  void openUdp();
  void openSerial();
  void closeAll();

  Endpoint endpoint_;
  Parser parser_;
  TransportStats stats_;
  int fd_ = -1;
  int wakeFd_ = -1;
  int boundPort_ = 0;
  std::thread thread_;
};

}  // namespace alignd::mavlink
