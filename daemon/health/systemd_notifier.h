#pragma once

#include <chrono>
#include <optional>
#include <string_view>

#include "daemon/core/status.h"

namespace alignd {

// Tells systemd (Type=notify) how the daemon is doing, through sd_notify(3):
// READY=1 once the pipeline runs, STATUS=<one line> for `systemctl status`,
// WATCHDOG=1 keep-alives, STOPPING=1 on the way out. Every call is a no-op
// returning ok when NOTIFY_SOCKET is not set (started by hand, in tests).
// When WATCHDOG=1 may be sent is decided by WatchdogPolicy, not here.
//
// Thread safety: every method may be called from any thread (each
// sd_notify() call uses its own datagram). The environment is read at each
// call, not cached, and never unset.
class SystemdNotifier {
 public:
  // True when NOTIFY_SOCKET is set: the messages go somewhere.
  static bool enabled();

  Status ready() const;
  // A newline in `text` would start a new assignment: it becomes a blank.
  Status status(std::string_view text) const;
  Status watchdog() const;
  Status stopping() const;

  // The watchdog interval systemd expects keep-alives within (WATCHDOG_USEC,
  // checked against WATCHDOG_PID by sd_watchdog_enabled()), or std::nullopt
  // when the service has no watchdog.
  static std::optional<std::chrono::microseconds> watchdogInterval();

 private:
  static Status send(std::string_view message);
};

}  // namespace alignd
