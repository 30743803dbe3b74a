#pragma once

#include <atomic>
#include <chrono>
#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <memory>
#include <string>
#include <string_view>
#include <thread>
#include <vector>

#include <nlohmann/json.hpp>

#include "daemon/core/status.h"
#include "daemon/health/health_provider.h"

namespace alignd {

struct HealthServerOptions {
  std::filesystem::path socketPath = "/run/alignd/alignd.sock";
  // Connections served at once; one more is accepted, told why and closed.
  int maxClients = 32;
  // A request line longer than this (without its '\n') is an error and closes
  // the connection.
  std::size_t maxRequestBytes = 4096;
  // Replies queued for one client beyond what its socket takes. A client that
  // lets this fill (it sends requests but never reads) is dropped.
  std::size_t maxOutputBytes = 64 * 1024;
  // A client that neither sends nor receives anything for this long is closed.
  std::chrono::milliseconds idleTimeout{30'000};
};

// One request line as the server reads it (without its '\n' and a trailing
// '\r'): its words (split at spaces and tabs) and, when it is refused before
// it reaches the provider, why ("" when it is well formed).
struct RequestLine {
  std::vector<std::string> words;
  std::string error;
};
RequestLine parseRequestLine(std::string_view line);

// Counters of the server, for the status document ("health" member).
struct HealthCounters {
  std::uint64_t requests = 0;         // request lines answered
  std::uint64_t errors = 0;           // of which answered {"ok":false,...}
  std::uint64_t clientsNow = 0;       // connections being served
  std::uint64_t clientsAccepted = 0;  // connections served since start
  std::uint64_t clientsRejected = 0;  // turned away: too many clients
  std::uint64_t clientsDropped = 0;   // closed: output buffer full (never reads)
  std::uint64_t clientsTimedOut = 0;  // closed: idle too long
};
// {"requests":..,"errors":..,"clients":..,"clients_accepted":..,
//  "clients_rejected":..,"clients_dropped":..,"clients_timed_out":..}
nlohmann::json toJson(const HealthCounters& counters);

// Serves the health and control protocol on a Unix domain stream socket: one
// request line in ('\n'-terminated), one JSON line out, as many requests per
// connection as the client likes (protocol in daemon/health/README.md).
//
// One thread (epoll) serves every client; every descriptor is non-blocking
// and the server never waits on a client: a client that does not read is
// dropped when its bounded output buffer fills, a client that goes silent is
// closed after the idle timeout, an overlong line is refused. The socket file
// is made mode 0660 (owner and group of the daemon only).
//
// When the provider's status document is an object without a "health" member,
// the server adds one with its counters.
//
// State machine: created -> running (start() ok) -> stopped (stop()). start()
// is accepted once; stop() is idempotent and also run by the destructor.
//
// Thread safety: start(), stop() and the destructor from one owning thread;
// counters() and socketPath() from any thread. The provider is borrowed and
// called only on the server's thread; it must outlive stop().
class HealthServer {
 public:
  HealthServer(HealthServerOptions options, HealthProvider& provider);
  ~HealthServer();
  HealthServer(const HealthServer&) = delete;
  HealthServer& operator=(const HealthServer&) = delete;

  // Creates the parent directory if missing (mode 0750), replaces a stale
  // socket file (one nobody listens on), refuses to take over a live one or
  // any other kind of file, binds, sets mode 0660 and starts the thread.
  Status start();
  // Wakes the thread, joins it, closes every connection and removes the
  // socket file.
  void stop();

  HealthCounters counters() const;
  const std::filesystem::path& socketPath() const { return options_.socketPath; }

 private:
  struct Impl;
  HealthServerOptions options_;
  HealthProvider& provider_;
  std::unique_ptr<Impl> impl_;
};

}  // namespace alignd
