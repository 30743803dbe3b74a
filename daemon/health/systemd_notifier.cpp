#include "daemon/health/systemd_notifier.h"

#include <systemd/sd-daemon.h>

#include <cstdint>
#include <cstdlib>
#include <string>
#include <system_error>

namespace alignd {

bool SystemdNotifier::enabled() {
  const char* socket = std::getenv("NOTIFY_SOCKET");
  return socket != nullptr && socket[0] != '\0';
}

Status SystemdNotifier::send(std::string_view message) {
  if (!enabled()) return Status::ok();
  const std::string text(message);
  const int rc = sd_notify(0, text.c_str());
  if (rc < 0) {
    return Status::error("sd_notify(" + text.substr(0, text.find('=')) + ") to NOTIFY_SOCKET '" +
                         std::getenv("NOTIFY_SOCKET") +
                         "': " + std::error_code(-rc, std::system_category()).message());
  }
  return Status::ok();
}

Status SystemdNotifier::ready() const {
  return send("READY=1");
}

Status SystemdNotifier::status(std::string_view text) const {
  std::string line = "STATUS=";
  line.reserve(line.size() + text.size());
  for (char c : text) line.push_back(c == '\n' || c == '\r' ? ' ' : c);
  return send(line);
}

Status SystemdNotifier::watchdog() const {
  return send("WATCHDOG=1");
}

Status SystemdNotifier::stopping() const {
  return send("STOPPING=1");
}

std::optional<std::chrono::microseconds> SystemdNotifier::watchdogInterval() {
  std::uint64_t usec = 0;
  if (sd_watchdog_enabled(0, &usec) > 0 && usec > 0) {
    return std::chrono::microseconds(static_cast<std::int64_t>(usec));
  }
  return std::nullopt;
}

}  // namespace alignd
