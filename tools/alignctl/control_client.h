#pragma once

#include <chrono>
#include <filesystem>
#include <string>
#include <string_view>

namespace alignd::ctl {

// alignctl's exit codes (documented in daemon/health/README.md).
enum class ExitCode : int {
  kOk = 0,
  kDaemonError = 1,  // the daemon answered {"ok":false,...}
  kUsage = 2,        // bad command line
  kUnreachable = 3,  // no connection to the socket (missing, refused, denied, ...)
  kProtocol = 4,     // connected, but no reply line in time, or not JSON
};

// One request and its reply line (without '\n'), or why there is none.
struct Exchange {
  ExitCode code = ExitCode::kOk;  // kOk, kUnreachable or kProtocol
  std::string reply;
  std::string error;  // names the socket path and the reason
};

// Connects to the daemon's socket, sends `request` and a '\n', reads one
// reply line. Every step (connect, send, receive) shares one deadline of
// `timeout` from the call, so a hung daemon cannot hang the caller.
// Thread safety: none needed (no shared state).
Exchange requestOnce(const std::filesystem::path& socketPath, std::string_view request,
                     std::chrono::milliseconds timeout);

}  // namespace alignd::ctl
